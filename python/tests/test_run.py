"""fibernet.run: the command line's record, its defaults, its errors, the GIL."""

import inspect
import json
import signal
import threading
import time

import fibernet
import pytest
from conftest import cli_record, flags, without_wall

SCENES = [
    dict(nd=2, r2=8, r1=4),
    dict(nd=3, r2=9, r1=5, p=0.7, kappa=1e-4, model=3, seed=3, placement=2, annulus=1),
    dict(nd=1, r2=7, r1=3, model=2, steps=4, rest=0.8, rules="authors-code"),
    dict(nd=2, r2=8, r1=4, method="cg", stop="force:1e-9", backend="cpu"),
    dict(nd=2, r2=8, r1=4, check_against="newton", accuracy=1e-3, max_iter=500),
]


@pytest.mark.parametrize("scene", SCENES, ids=lambda s: ",".join(f"{k}={v}" for k, v in s.items()))
def test_the_record_is_the_command_lines(cli, scene):
    rec = fibernet.run(**scene)
    ref = cli_record(cli, "run", *flags(**scene))
    assert list(rec) == list(ref), "the same keys in the same order"
    assert without_wall(rec) == without_wall(ref)
    assert isinstance(rec["d_far"], float) and isinstance(rec["converged"], bool)


def test_the_defaults_are_the_command_lines(cli):
    """No arguments at all: the paper's base point at R2 = 25, as `fibernet run` without flags."""
    rec = fibernet.run(backend="cpu")
    ref = cli_record(cli, "run", "--backend", "cpu")
    assert without_wall(rec) == without_wall(ref)
    assert rec["r2"] == 25.0 and rec["p"] == 0.55 and rec["method"] == "newton"


def test_the_keyword_defaults_are_the_librarys():
    lib = json.loads(fibernet._native.defaults())
    sig = inspect.signature(fibernet.run).parameters
    for name, value in lib.items():
        assert sig[name].default == value, name
    rel = inspect.signature(fibernet.relax).parameters
    for name in ("method", "precision", "stop", "max_iter", "predictor", "step_control",
                 "factorization", "accuracy"):
        assert rel[name].default == lib[name], name


BAD = [
    (dict(p=1.5), "p = 1.5", "[0, 1]"),
    (dict(kappa=-1e-6), "kappa", ">= 0"),
    (dict(r2=float("nan")), "r2", "finite"),
    (dict(r1=24, r2=25), "r1 = 24", "R2 - 1"),
    (dict(model=4), "model = 4", "1, 2 or 3"),
    (dict(nd=-1), "nd = -1", "integer"),
    (dict(nd=50, r2=8, r1=4), "N_d = 50", "at most"),
    (dict(steps=0), "steps = 0", "[1, 10000]"),
    (dict(method="lbfgs"), "method = lbfgs", "fire, cg, newton"),
    (dict(precision="f16", method="cg"), "precision = f16", "f32, f64"),
    (dict(precision="f32"), "precision = f32", "f64"),
    (dict(stop="energy:1"), "stop = energy:1", "force:TOL"),
    (dict(presolve="fire:force:1e-4", method="cg"), "presolve", "newton"),
    (dict(max_iter=0), "max_iter = 0", ">= 1"),
    (dict(factorization="lu"), "factorization = lu", "node-block-auto"),
    (dict(accuracy=2.0), "accuracy = 2", "(0, 1]"),
    (dict(rules="paper+nope"), "rules", "second-shell"),
    (dict(backend="tpu"), "backend = tpu", "auto, gpu, cpu"),
    (dict(check_against="cg"), "check_against = cg", "newton"),
    (dict(p="half"), "p = 'half'", "number"),
    (dict(predictor="no"), "predictor = 'no'", "True or False"),
]


@pytest.mark.parametrize("kw,field,allowed", BAD, ids=[b[1] for b in BAD])
def test_bad_input_raises_value_error_naming_the_field(kw, field, allowed):
    with pytest.raises(ValueError) as e:
        fibernet.run(**kw)
    assert field in str(e.value) and allowed in str(e.value), str(e.value)


def test_unknown_scene_fields_are_named():
    with pytest.raises(ValueError, match="'kapa'.*allowed are"):
        fibernet.build(kapa=1e-6)
    with pytest.raises(TypeError):
        fibernet.run(kapa=1e-6)


def test_other_threads_run_while_it_solves():
    ticks = []
    stop = threading.Event()

    def tick():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.002)

    t = threading.Thread(target=tick)
    t.start()
    time.sleep(0.05)
    t0 = time.perf_counter()
    fibernet.run(nd=20, backend="cpu")
    t1 = time.perf_counter()
    stop.set()
    t.join()
    during = [x for x in ticks if t0 < x < t1]
    if t1 - t0 < 0.2:
        pytest.skip(f"the solve took {t1 - t0:.3f} s, too short to tell")
    # With the GIL held for the whole solve the ticking thread could not run at all.
    assert len(during) >= 10, f"{len(during)} ticks in {t1 - t0:.2f} s"


def test_ctrl_c_interrupts_a_solve():
    def interrupt(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGALRM, interrupt)
    try:
        t0 = time.perf_counter()
        full = fibernet.run(nd=20, backend="cpu")["wall_s"]
        signal.setitimer(signal.ITIMER_REAL, min(0.1, full / 4))
        with pytest.raises(KeyboardInterrupt):
            fibernet.run(nd=20, backend="cpu")
        waited = time.perf_counter() - t0 - full
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert waited < full, f"interrupted after {waited:.2f} s, the solve takes {full:.2f} s"


def test_the_gpu_backend_gives_the_command_lines_record(cli):
    """On any adapter, lavapipe included (CI sets FIBERNET_REQUIRE_GPU=1: no adapter fails)."""
    import os

    scene = dict(nd=2, r2=8, r1=4, method="cg", stop="force:1e-6", precision="f32", backend="gpu")
    try:
        rec = fibernet.run(**scene)
    except ValueError as e:
        if os.environ.get("FIBERNET_REQUIRE_GPU") == "1" or "backend = gpu" not in str(e):
            raise
        pytest.skip(f"no GPU adapter: {e}")
    ref = cli_record(cli, "run", *flags(**scene))
    assert rec["backend"] == "gpu" and without_wall(rec) == without_wall(ref)


def test_the_factorisation_is_a_setting_its_record_names():
    rec = fibernet.run(r2=8, r1=4, factorization="node-block-supernodal", backend="cpu")
    assert rec["factorization"] == "node-block-supernodal"
    assert fibernet.run(r2=8, r1=4, backend="cpu")["factorization"] == "node-block-auto"
