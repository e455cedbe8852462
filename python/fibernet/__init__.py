"""fibernet from Python: relax disordered elastic fiber networks with contractile force dipoles.

The model is that of Kumar, Quint & Dasbiswas, *Cooperative effect of local active stresses on
the macroscopic contractility of elastic fiber networks*: a triangular lattice disk of radius
``r2`` (lattice spacings, r0 = 1) clamped on its rim, diluted with bond probability ``p``, with
``nd`` contractile hexagons inside ``r1`` whose radial bonds shorten to ``rest`` over ``steps``
equal steps, the energy minimised after each. Lengths are in lattice spacings r0, stiffnesses in
units of the bond stiffness mu = 1, energies and dipoles (``d_far``, ``d_loc``) in mu r0^2.

Every function calls the Rust library directly, with the names and defaults of the
``fibernet`` command line:

* :func:`run` -- one realization of a scene, its record as a dict (what ``fibernet run`` prints);
* :func:`build` -- the network of a scene as numpy arrays; :func:`export` -- as a network file;
* :func:`relax` -- relax a network (arrays, a network-file dict or a file): record and positions;
* :func:`sweep` -- an ensemble into a folder, resumable (``fibernet sweep``);
* :func:`read` -- a sweep folder's records (a pandas DataFrame when pandas is installed) and
  summary.

Bad input raises :class:`ValueError` naming the field and what is allowed.

>>> import fibernet
>>> rec = fibernet.run(nd=2, r2=8, r1=4)
>>> rec["converged"], rec["d_far"] > 0
(True, True)
"""

import inspect
import json
import operator
import os
import subprocess
import sys
import tempfile
import time
from collections import namedtuple

import numpy as np

from . import _native

__version__ = _native.__version__
__all__ = ["run", "build", "export", "relax", "sweep", "read", "network_file", "Sweep"]

# The scene keywords (their defaults are run's own, which tests/test_run.py checks against the
# library's).
_SCENE_FIELDS = ("r2", "r1", "dr", "p", "kappa", "model", "nd", "rest", "steps", "seed",
                 "inner", "placement", "annulus", "rules")
_FLOATS = ("r2", "r1", "dr", "p", "kappa", "rest", "accuracy")
_U32 = ("model", "steps")
_INTS = ("model", "nd", "steps", "seed", "inner", "placement", "annulus", "max_iter", "threads")
_BOOLS = ("predictor", "step_control")
_STRS = ("rules", "method", "precision", "backend")
_OPT_STRS = ("stop", "presolve", "factorization", "check_against")


def _checked(kw):
    """The keyword arguments converted to the types the library takes; ValueError names a bad one."""
    out = {}
    for name, v in kw.items():
        if name in _FLOATS:
            try:
                out[name] = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"invalid {name} = {v!r}: must be a number") from None
        elif name in _INTS:
            try:
                i = operator.index(v)
            except TypeError:
                raise ValueError(f"invalid {name} = {v!r}: must be an integer") from None
            hi = 2**32 - 1 if name in _U32 else 2**64 - 1
            if not 0 <= i <= hi:
                raise ValueError(f"invalid {name} = {i}: must be an integer in [0, {hi}]")
            out[name] = i
        elif name in _STRS or name in _OPT_STRS:
            if v is None and name in _OPT_STRS:
                out[name] = None
            elif isinstance(v, str):
                out[name] = v
            else:
                raise ValueError(f"invalid {name} = {v!r}: must be a string")
        elif name in _BOOLS:
            if not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"invalid {name} = {v!r}: must be True or False")
            out[name] = bool(v)
        else:
            raise ValueError(f"unknown option {name!r}")
    return out


def run(
    *,
    r2=25.0,
    r1=12.0,
    dr=0.5,
    p=0.55,
    kappa=1e-6,
    model=1,
    nd=1,
    rest=0.9,
    steps=10,
    seed=0,
    inner=0,
    placement=0,
    annulus=0,
    rules="paper",
    method="newton",
    precision="f64",
    stop=None,
    max_iter=2_000_000,
    predictor=True,
    step_control=True,
    presolve=None,
    factorization=None,
    accuracy=1e-6,
    check_against=None,
    backend="auto",
):
    """Build one realization of a scene, relax it through the protocol, return its record.

    The record is the JSON object ``fibernet run`` prints for the same options, as a dict with
    the same keys and values (only ``wall_s``, the wall time, differs between runs); the keys
    are documented in the README's "Records" table.

    Parameters (the ``fibernet run`` flags, same defaults; ``--no-predictor`` is
    ``predictor=False``, ``--no-step-control`` is ``step_control=False``)
    ----------
    r2 : float
        Outer radius of the disk, lattice spacings; nodes with r2 - dr <= |r| < r2 + dr are
        clamped. In [3, 400].
    r1 : float
        Radius holding the dipole centres, lattice spacings; < r2 - 1.
    dr : float
        Half-width of the clamped ring, lattice spacings, in (0, 1).
    p : float
        Bond occupation probability, in [0, 1].
    kappa : float
        Reduced bending stiffness kappa / (mu r0^2), >= 0.
    model : int
        Dipole model: 1 transverse bonds removed, 2 each kept with probability p, 3 all kept.
    nd : int
        Number of dipoles N_d.
    rest : float
        Final rest length of the radial dipole bonds, fraction of r0, in (0, 2].
    steps : int
        Equal rest-length steps of the contraction protocol, in [1, 10000].
    seed, inner, placement, annulus : int
        Master seed and the indices of the inner network, dipole placement and outer annulus.
    rules : str
        ``"paper"``, ``"authors-code"`` or rule names joined by ``+`` (docs/rules.md).
    method : str
        ``"newton"`` (f64 only), ``"cg"`` or ``"fire"``.
    precision : str
        ``"f64"`` or ``"f32"``.
    stop : str or None
        ``"force:TOL"`` (largest free-node force below TOL times the dipole force scale) or
        ``"energy-rel:TOL"``; None: the default (force:1e-12 for newton in f64).
    max_iter : int
        Iteration cap per protocol step.
    predictor, step_control : bool
        Newton's tangent predictor and protocol step control (ignored by cg and fire).
    presolve : str or None
        Newton only: a loose stage before Newton, e.g. ``"fire:force:1e-4"``.
    factorization : str or None
        Newton only: the CPU's factorisation, e.g. ``"node-block-supernodal"``; None: the
        default (``"node-block-auto"``). They give the same minimum and round differently; the
        record's ``factorization`` names the one used.
    accuracy : float
        Relative D_far accuracy target of the ``usable`` verdict, in (0, 1].
    check_against : str or None
        ``"newton"``: also solve with the f64 Newton reference and record ``d_far_check``.
    backend : str
        ``"auto"`` (a hardware GPU for cg and fire when there is one, else the CPU), ``"gpu"``
        or ``"cpu"``.

    Returns
    -------
    dict
        The record: ``d_far`` (far-field dipole, mu r0^2, positive for contraction), ``d_loc``,
        ``e_stretch``, ``e_bend`` (mu r0^2), ``converged``, ``usable``, ``iterations``, ...

    Raises
    ------
    ValueError
        A bad option, naming it and what is allowed, e.g. ``invalid p = 1.5: must lie in [0, 1]``.

    Examples
    --------
    >>> rec = fibernet.run(nd=2, r2=8, r1=4)
    >>> rec["n_dipoles"], rec["usable"]
    (2, True)
    """
    kw = _checked({k: v for k, v in locals().items()})
    return json.loads(_native.run(**kw))


_SCENE = {
    k: v.default for k, v in inspect.signature(run).parameters.items() if k in _SCENE_FIELDS
}


def _scene_kw(kw):
    unknown = set(kw) - set(_SCENE)
    if unknown:
        name = sorted(unknown)[0]
        raise ValueError(f"unknown scene field {name!r}: allowed are {', '.join(_SCENE)}")
    return _checked({**_SCENE, **kw})


def export(**scene):
    """The network of a scene as a network-file dict: what ``fibernet export`` writes, parsed.

    Keys ``nodes`` ([x, y] reference positions, lattice spacings), ``fixed`` (clamped node
    indices), ``bonds`` ([i, j, rest, k]: rest length in r0, stiffness in mu), ``triplets``
    ([j, i, k, c]: i the middle node, c the bending stiffness in mu r0^2), ``dipoles``
    ({center, outer, bonds}), ``protocol`` ({steps}), ``info``, ``rules``, ``centre``, ``ring``
    (format: src/model/netjson.rs). Keyword arguments: the scene fields of :func:`run`.

    >>> net = fibernet.export(nd=1, r2=6, r1=3)
    >>> len(net["dipoles"])
    1
    """
    return json.loads(_native.build(**_scene_kw(scene)))


def network_arrays(net):
    """A network-file dict as numpy arrays (the form :func:`build` returns)."""
    bonds = np.asarray(net["bonds"], dtype=np.float64).reshape(-1, 4)
    trip = np.asarray(net.get("triplets", []), dtype=np.float64).reshape(-1, 4)
    return {
        "nodes": np.asarray(net["nodes"], dtype=np.float64).reshape(-1, 2),
        "fixed": np.asarray(net["fixed"], dtype=np.int64),
        "bonds": bonds[:, :2].astype(np.int64),
        "rest": bonds[:, 2].copy(),
        "k": bonds[:, 3].copy(),
        "triplets": trip[:, :3].astype(np.int64),
        "c": trip[:, 3].copy(),
        "dipoles": [
            {
                "center": int(d["center"]),
                "outer": np.asarray(d["outer"], dtype=np.int64),
                "bonds": np.asarray(d["bonds"], dtype=np.int64),
            }
            for d in net.get("dipoles", [])
        ],
        "steps": int(net.get("protocol", {}).get("steps", 10)),
        "rules": net.get("rules", "paper"),
        "centre": net.get("centre"),
        "ring": None if net.get("ring") is None else np.asarray(net["ring"], dtype=np.int64),
        "info": net.get("info"),
    }


def build(**scene):
    """The network of a scene as numpy arrays.

    Returns a dict: ``nodes`` (n, 2) float reference positions (lattice spacings), ``fixed``
    (m,) int clamped nodes, ``bonds`` (b, 2) int node pairs with ``rest`` (b,) rest lengths (r0)
    and ``k`` (b,) stiffnesses (mu), ``triplets`` (t, 3) int (j, i, k), i the middle node, with
    ``c`` (t,) bending stiffnesses (mu r0^2), ``dipoles`` (a list of dicts: ``center``,
    ``outer`` and ``bonds`` index arrays), ``steps`` (protocol steps), and ``rules``,
    ``centre``, ``ring``, ``info`` (what the build dropped). :func:`relax` takes it back, edited
    or not. Keyword arguments: the scene fields of :func:`run`.

    >>> net = fibernet.build(nd=1, r2=6, r1=3)
    >>> net["nodes"].shape[1], net["bonds"].shape[1]
    (2, 2)
    """
    return network_arrays(export(**scene))


def _index_list(a, what, ncol=None):
    a = np.asarray(a)
    if a.size == 0:
        return np.zeros((0,) if ncol is None else (0, ncol), dtype=np.int64)
    if a.dtype.kind not in "iu" and not (a.dtype.kind == "f" and np.all(a == np.round(a))):
        raise ValueError(f"{what} must hold node or bond indices (integers)")
    if ncol is not None and (a.ndim != 2 or a.shape[1] != ncol):
        raise ValueError(f"{what} must have shape (n, {ncol}), found {a.shape}")
    return a.astype(np.int64)


def _finite(a, what, shape=None):
    a = np.asarray(a, dtype=np.float64)
    if shape is not None and a.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, found {a.shape}")
    bad = np.flatnonzero(~np.isfinite(a.reshape(-1)))
    if bad.size:
        at = np.unravel_index(bad[0], a.shape)
        where = ", ".join(str(int(i)) for i in at)
        raise ValueError(f"{what}[{where}] must be finite, found {a[at]}")
    return a


def network_file(net):
    """A network in any accepted form as a network-file dict (the JSON ``fibernet run --network``
    reads). Accepts the arrays of :func:`build` (``bonds`` of shape (b, 2) with optional
    ``rest``, default the initial lengths, and ``k``, default 1; ``triplets`` (t, 3) with ``c``)
    or a network-file dict (``bonds`` as [i, j, rest, k] rows)."""
    if not isinstance(net, dict):
        raise ValueError("network must be a dict (arrays or network-file form) or a file path")
    for key in ("nodes", "fixed", "bonds"):
        if key not in net:
            raise ValueError(f"network: missing key {key!r}")
    bonds = np.asarray(net["bonds"], dtype=object)
    arrays = bonds.ndim == 2 and bonds.shape[1] == 2 or "rest" in net
    if not arrays:
        # A network-file dict: the library checks it key by key.
        return net
    nodes = _finite(net["nodes"], "nodes")
    if nodes.ndim != 2 or nodes.shape[1] != 2:
        raise ValueError(f"nodes must have shape (n, 2), found {nodes.shape}")
    pairs = _index_list(net["bonds"], "bonds", 2)
    b = len(pairs)
    n = len(nodes)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= n):
        raise ValueError(f"bonds must index the {n} nodes (0..{n - 1})")
    if "rest" in net and net["rest"] is not None:
        rest = _finite(net["rest"], "rest", (b,))
    else:
        d = nodes[pairs[:, 1]] - nodes[pairs[:, 0]] if b else np.zeros((0, 2))
        rest = np.hypot(d[:, 0], d[:, 1])
    k = _finite(net["k"], "k", (b,)) if net.get("k") is not None else np.ones(b)
    trip = _index_list(net.get("triplets", []), "triplets", 3)
    if len(trip) and net.get("c") is None:
        raise ValueError("triplets need c, their bending stiffnesses (mu r0^2), shape (t,)")
    c = _finite(net["c"], "c", (len(trip),)) if len(trip) else np.zeros(0)
    out = {
        "nodes": nodes.tolist(),
        "fixed": _index_list(net["fixed"], "fixed").reshape(-1).tolist(),
        "bonds": [[int(i), int(j), float(r), float(kk)] for (i, j), r, kk in zip(pairs, rest, k)],
        "triplets": [
            [int(j), int(i), int(kk), float(cc)] for (j, i, kk), cc in zip(trip, c)
        ],
        "dipoles": [
            {
                "center": int(d["center"]),
                "outer": _index_list(d["outer"], "dipoles.outer").reshape(-1).tolist(),
                "bonds": _index_list(d["bonds"], "dipoles.bonds").reshape(-1).tolist(),
            }
            for d in net.get("dipoles", []) or []
        ],
        "protocol": {"steps": int(net.get("steps", 10))},
    }
    for key in ("rules", "centre", "info"):
        if net.get(key) is not None:
            out[key] = net[key] if key != "centre" else int(net[key])
    if net.get("ring") is not None:
        out["ring"] = _index_list(net["ring"], "ring").reshape(-1).tolist()
    return out


def relax(
    network,
    *,
    steps=None,
    method="newton",
    precision="f64",
    stop=None,
    max_iter=2_000_000,
    predictor=True,
    step_control=True,
    presolve=None,
    factorization=None,
    accuracy=1e-6,
    check_against=None,
    source=None,
):
    """Relax a network through its contraction protocol on the CPU, as ``fibernet run
    --network`` does.

    Parameters
    ----------
    network : dict, str or os.PathLike
        The arrays of :func:`build` (edited, or made by hand: ``nodes`` (n, 2) positions in
        lattice spacings, ``fixed`` clamped nodes, ``bonds`` (b, 2) node pairs, optional
        ``rest`` (b,) target rest lengths -- a bond whose rest length differs from its length is
        ramped to it over the protocol -- and ``k`` (b,) stiffnesses, ``triplets`` (t, 3) with
        ``c`` (t,), ``dipoles``, ``steps``), a network-file dict (:func:`export`), or the path
        of a network file.
    steps : int or None
        Protocol steps; None: the network's own (a file's ``protocol.steps``, 10 if absent).
    method, precision, stop, max_iter, predictor, step_control, presolve, factorization, accuracy, check_against
        As in :func:`run`.
    source : str or None
        The record's ``source``; default the file's path, or ``"python"`` for a dict.

    Returns
    -------
    record : dict
        As :func:`run` (without the scene keys, which a network does not have).
    positions : numpy.ndarray, shape (n, 2)
        Final node positions, lattice spacings (reference positions plus displacements).

    Examples
    --------
    A free node between two clamped ones, its left bond contracting to 0.9 r0 (a bending
    triplet holds it on the line):

    >>> import numpy as np
    >>> net = {"nodes": np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), "fixed": [0, 2],
    ...        "bonds": np.array([[0, 1], [1, 2]]), "rest": np.array([0.9, 1.0]),
    ...        "triplets": np.array([[0, 1, 2]]), "c": np.array([1e-3])}
    >>> rec, xy = fibernet.relax(net, steps=2)
    >>> round(float(xy[1, 0]), 6)
    0.95
    """
    if isinstance(network, (str, os.PathLike)):
        path = os.fspath(network)
        with open(path, encoding="utf-8") as f:
            text = f.read()
        src = path if source is None else source
    else:
        text = json.dumps(network_file(network), default=_json_default)
        src = "python" if source is None else source
    if steps is not None:
        steps = _checked({"steps": steps})["steps"]
    kw = _checked(
        dict(
            method=method,
            precision=precision,
            stop=stop,
            max_iter=max_iter,
            predictor=predictor,
            step_control=step_control,
            presolve=presolve,
            factorization=factorization,
            accuracy=accuracy,
            check_against=check_against,
        )
    )
    rec, xy = _native.relax(network=text, source=str(src), steps=steps, **kw)
    return json.loads(rec), np.frombuffer(xy, dtype=np.float64).reshape(-1, 2).copy()


# ---- ensembles -------------------------------------------------------------------------------

Sweep = namedtuple("Sweep", ["records", "summary"])
Sweep.__doc__ = """A sweep folder read back: ``records`` (a pandas DataFrame when pandas is
installed, else a list of dicts) and ``summary`` (the dict ``summary.json`` holds)."""

_LISTS = ("p", "kappa", "model", "nd")


def _scene_file(scene, fields):
    if scene is None:
        spec = {}
    elif isinstance(scene, (str, os.PathLike)):
        with open(os.fspath(scene), encoding="utf-8") as f:
            spec = json.load(f)
    elif isinstance(scene, dict):
        spec = dict(scene)
    else:
        raise ValueError("scene must be a dict in the scene-file format, a file path, or None")
    for k, v in fields.items():
        if k in _LISTS and np.ndim(v) == 0:
            v = [v]
        if k == "sizes" and np.ndim(v) == 1:
            v = [v]
        spec[k] = np.asarray(v).tolist() if isinstance(v, np.ndarray) else v
    try:
        return json.dumps(spec, allow_nan=False, default=_json_default)
    except (TypeError, ValueError) as e:
        raise ValueError(f"scene: {e}") from None


def _json_default(o):
    if isinstance(o, (np.integer, np.floating, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{o!r} is not a JSON value")


class _Progress:
    """Counts the lines of ``records.jsonl`` as the sweep appends them."""

    def __init__(self, path, total, mode):
        self.path, self.offset, self.lines = path, 0, 0
        self.count()
        self.bar = None
        self.tty = False
        if mode is False:
            return
        try:
            from tqdm.auto import tqdm

            self.bar = tqdm(
                total=total, initial=min(self.lines, total or self.lines), unit="realization"
            )
        except ImportError:
            self.tty = bool(mode) or sys.stderr.isatty()
        self.total, self.start = total, self.lines

    def count(self):
        try:
            with open(self.path, "rb") as f:
                f.seek(self.offset)
                chunk = f.read()
        except FileNotFoundError:
            return self.lines
        self.offset += len(chunk)
        self.lines += chunk.count(b"\n")
        return self.lines

    def update(self):
        before = self.lines
        self.count()
        if self.bar is not None:
            if self.bar.total is not None and self.lines > self.bar.total:
                self.bar.total = self.lines
            self.bar.update(self.lines - before)
        elif self.tty:
            sys.stderr.write(f"\r{self.lines}/{self.total or '?'} realizations")
            sys.stderr.flush()

    def close(self):
        if self.bar is not None:
            self.bar.close()
        elif self.tty:
            sys.stderr.write("\n")


def sweep(scene=None, out=None, *, threads=0, shard=None, summary=True, progress=None, **fields):
    """Run an ensemble into the folder ``out``, as ``fibernet sweep`` does; resumable.

    Every realization's record is appended to ``out/records.jsonl`` as it finishes; calling
    again with the same scene skips what is done (also after a kill or Ctrl-C), and a folder
    holding another scene is refused. The summary (``summary.json``, ``summary.csv``,
    ``fits.csv``) is written at the end. The sweep runs in a child process of the library, so
    Ctrl-C stops it at once (records finished so far stay) and other Python threads run on.

    Parameters
    ----------
    scene : dict, str, os.PathLike or None
        The scene file's content (docs/scene-format.md: lists ``p``, ``kappa``, ``model``,
        ``nd``, ``sizes`` as [r1, r2] pairs in lattice spacings; ``inner``, ``placements``,
        ``annuli`` realizations per point; ``method``, ``stop``, ``accuracy``, ...), its path,
        or None for the defaults.
    out : str or os.PathLike
        The sweep folder.
    threads : int
        Worker threads; 0: all cores.
    shard : str or None
        ``"I/N"``: run only that deterministic slice of the realizations.
    summary : bool
        Write the summary at the end.
    progress : bool or None
        A progress bar (tqdm, when installed) on stderr; None: tqdm when installed, else a
        counter when stderr is a terminal.
    **fields
        Scene-file fields that override ``scene``'s; a single value for a list field is a list
        of one (``nd=5`` is ``nd=[5]``, ``sizes=(6, 12)`` is ``sizes=[[6, 12]]``).

    Returns
    -------
    Sweep
        ``(records, summary)`` of the folder afterwards, as :func:`read` returns them.

    Examples
    --------
    >>> recs, summ = fibernet.sweep(None, "runs/small", nd=[1, 2], sizes=(3, 8),
    ...                             placements=2, annuli=1, progress=False)  # doctest: +SKIP
    """
    if out is None:
        raise ValueError("out: a sweep needs an output folder")
    threads = _checked({"threads": threads})["threads"]
    if shard is not None and not isinstance(shard, str):
        raise ValueError(f"invalid shard = {shard!r}: expected 'I/N', e.g. '0/4'")
    text, total = _native.sweep_plan(scene=_scene_file(scene, fields), shard=shard)
    out = os.fspath(out)
    os.makedirs(out, exist_ok=True)
    job = json.dumps(
        {"scene": text, "out": out, "threads": threads, "shard": shard, "summary": bool(summary)}
    )
    # The child finds this package where it normally would, else where this one was imported from.
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    start = f"import sys; sys.path.append({here!r}); from fibernet._sweep_child import main; main()"
    bar = _Progress(os.path.join(out, "records.jsonl"), None if shard else total, progress)
    with tempfile.TemporaryFile() as err:
        child = subprocess.Popen(
            [sys.executable, "-c", start], stdin=subprocess.PIPE, stderr=err
        )
        try:
            child.stdin.write(job.encode())
            child.stdin.close()
            while child.poll() is None:
                time.sleep(0.2)
                bar.update()
            bar.update()
        except BaseException:
            child.terminate()
            child.wait()
            raise
        finally:
            bar.close()
        err.seek(0)
        message = err.read().decode(errors="replace")
    if child.returncode != 0:
        last = message.strip().splitlines()[-1] if message.strip() else ""
        kind, _, text = last.partition(": ")
        exc = {"ValueError": ValueError, "OSError": OSError}.get(kind, RuntimeError)
        raise exc(text if kind in ("ValueError", "OSError", "RuntimeError") else message.strip())
    sys.stderr.write(message)
    return read(out)


def read(folder, *, accuracy=None):
    """A sweep folder's records and summary.

    Parameters
    ----------
    folder : str or os.PathLike
        A folder written by :func:`sweep` or ``fibernet sweep``/``merge``.
    accuracy : float or None
        Judge the records at this relative D_far accuracy target; None: the folder's.

    Returns
    -------
    Sweep
        ``records``: one row per realization with the record keys (a pandas DataFrame when
        pandas is installed, its ``attrs`` holding the folder's ``scene`` and ``shard``; else a
        list of dicts); ``summary``: the dict ``fibernet summarize`` writes to ``summary.json``
        (``points``: per sweep point counts and bootstrap means with 95% intervals of
        ``d_far``, ``d_loc``, ``e_stretch``, ``e_bend`` over bending-dominated (``bending``) and
        all (``all``) usable realizations, mu_m/mu and p_eff; ``fits``: n_c^d).

    Examples
    --------
    >>> recs, summ = fibernet.read("runs/small")  # doctest: +SKIP
    >>> recs.groupby("nd").d_far.mean()  # doctest: +SKIP
    """
    if accuracy is not None:
        accuracy = _checked({"accuracy": accuracy})["accuracy"]
    spec, shard, lines, summ = _native.read(folder=os.fspath(folder), accuracy=accuracy)
    records = [json.loads(line) for line in lines]
    try:
        import pandas as pd
    except ImportError:
        return Sweep(records, json.loads(summ))
    df = pd.DataFrame(records)
    df.attrs["scene"] = json.loads(spec)
    df.attrs["shard"] = shard
    return Sweep(df, json.loads(summ))
