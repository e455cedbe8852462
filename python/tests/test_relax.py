"""fibernet.build, export and relax: the command line's network files and records, and
networks made by hand in numpy."""

import json

import fibernet
import numpy as np
import pytest
from conftest import flags, without_wall

SCENE = dict(nd=2, r2=8, r1=4, kappa=1e-4, seed=5)


def test_export_is_the_command_lines_network_file(cli, tmp_path):
    path = tmp_path / "net.json"
    cli("export", *flags(**SCENE), "--out", path)
    assert fibernet.export(**SCENE) == json.loads(path.read_text())


def test_relax_of_an_exported_network_is_run_network(cli, tmp_path):
    path = tmp_path / "net.json"
    state = tmp_path / "state.json"
    cli("export", *flags(**SCENE), "--out", path)
    ref = json.loads(cli("run", "--network", path, "--save-state", state))
    rec, xy = fibernet.relax(str(path))
    assert list(rec) == list(ref)
    assert without_wall(rec) == without_wall(ref)
    saved = json.loads(state.read_text())["states"][-1]["x"]
    assert xy.shape == (rec["n_nodes"], 2)
    assert np.array_equal(xy, np.array(saved)), "final positions as --save-state writes them"
    # The same network as a dict and as arrays: the same record but for its source.
    for net in (fibernet.export(**SCENE), fibernet.build(**SCENE)):
        r, p = fibernet.relax(net)
        assert r["source"] == "python"
        assert without_wall({**r, "source": ref["source"]}) == without_wall(ref)
        assert np.array_equal(p, xy)


def test_build_gives_arrays_that_describe_the_run():
    net = fibernet.build(**SCENE)
    rec = fibernet.run(**SCENE)
    n, b = len(net["nodes"]), len(net["bonds"])
    assert net["nodes"].shape == (n, 2) and net["nodes"].dtype == np.float64
    assert net["bonds"].shape == (b, 2) and net["bonds"].dtype == np.int64
    assert net["rest"].shape == net["k"].shape == (b,)
    assert net["triplets"].shape[1] == 3 and len(net["c"]) == len(net["triplets"])
    assert (n, b, len(net["triplets"]), len(net["dipoles"])) == (
        rec["n_nodes"],
        rec["n_bonds"],
        rec["n_triplets"],
        rec["n_dipoles"],
    )
    assert net["steps"] == 10 and net["info"]["n_domain"] == rec["n_domain"]
    # Dipole bonds are the ones whose rest length is below their length.
    d = net["nodes"][net["bonds"][:, 1]] - net["nodes"][net["bonds"][:, 0]]
    short = np.flatnonzero(net["rest"] < np.hypot(d[:, 0], d[:, 1]) - 1e-12)
    assert set(short) == {i for dip in net["dipoles"] for i in dip["bonds"]}
    assert np.array_equal(net["fixed"], np.unique(net["fixed"]))
    r = np.hypot(*net["nodes"][net["fixed"]].T)
    assert np.all(r >= SCENE["r2"] - 0.5 - 1e-9)


def test_steps_and_solver_settings_reach_the_solve():
    net = fibernet.build(**SCENE)
    rec, _ = fibernet.relax(net, steps=3, method="cg", stop="force:1e-9")
    assert rec["steps"] == 3 and len(rec["iterations"]) == 3
    assert rec["method"] == "cg" and rec["stop"] == "force:1e-9"
    with pytest.raises(ValueError, match="steps = 0"):
        fibernet.relax(net, steps=0)


def hexagon(radius):
    """A triangular-lattice hexagon of `radius` rings made in numpy: nodes, bonds, straight
    triplets."""
    a = np.array([1.0, 0.0])
    b = np.array([0.5, np.sqrt(3) / 2])
    ij = [(i, j) for i in range(-radius, radius + 1) for j in range(-radius, radius + 1)
          if abs(i + j) <= radius]
    index = {p: n for n, p in enumerate(ij)}
    nodes = np.array([i * a + j * b for i, j in ij])
    steps = [(1, 0), (0, 1), (-1, 1)]
    bonds = [(index[p], index[(p[0] + di, p[1] + dj)]) for p in ij for di, dj in steps
             if (p[0] + di, p[1] + dj) in index]
    triplets = [(index[(p[0] - di, p[1] - dj)], index[p], index[(p[0] + di, p[1] + dj)])
                for p in ij for di, dj in steps
                if (p[0] - di, p[1] - dj) in index and (p[0] + di, p[1] + dj) in index]
    ring = [index[(i, j)] for i, j in ij if max(abs(i), abs(j), abs(i + j)) == radius]
    return nodes, np.array(bonds), np.array(triplets), np.array(ring), index


def test_a_network_built_by_hand_in_numpy_relaxes():
    nodes, bonds, triplets, ring, index = hexagon(4)
    centre = index[(0, 0)]
    # One contractile dipole: the six bonds from the centre node shrink to 0.9 r0.
    radial = np.flatnonzero((bonds == centre).any(axis=1))
    assert len(radial) == 6
    rest = np.ones(len(bonds))
    rest[radial] = 0.9
    outer = np.where(bonds[radial, 0] == centre, bonds[radial, 1], bonds[radial, 0])
    net = {
        "nodes": nodes,
        "fixed": ring,
        "bonds": bonds,
        "rest": rest,
        "triplets": triplets,
        "c": np.full(len(triplets), 1e-3),
        "dipoles": [{"center": centre, "outer": outer, "bonds": radial}],
        "steps": 5,
    }
    rec, xy = fibernet.relax(net)
    assert rec["converged"] and rec["usable"], rec
    assert rec["n_nodes"] == len(nodes) and rec["n_bonds"] == len(bonds)
    assert rec["d_far"] > 0, "a contractile dipole pulls the clamped ring inwards"
    assert np.array_equal(xy[ring], nodes[ring]), "clamped nodes stay"
    # The hexagon is symmetric: its centre stays put and its six neighbours move inwards alike.
    assert np.allclose(xy[centre], 0.0, atol=1e-9)
    r = np.hypot(*xy[outer].T)
    assert np.all(r < 1.0) and np.ptp(r) < 1e-8, r


def test_the_docstring_chain_has_its_analytic_minimum():
    net = {"nodes": np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), "fixed": [0, 2],
           "bonds": np.array([[0, 1], [1, 2]]), "rest": np.array([0.9, 1.0]),
           "triplets": np.array([[0, 1, 2]]), "c": np.array([1e-3])}
    rec, xy = fibernet.relax(net, steps=2)
    assert rec["converged"]
    # Two equal springs between x = 0 and 2 with rest lengths 0.9 and 1: x1 = 0.95.
    assert abs(xy[1, 0] - 0.95) < 1e-10 and abs(xy[1, 1]) < 1e-12


BAD_NETWORKS = [
    (lambda n: n.update(bonds=np.array([[0, 9], [1, 2]])), "bonds must index the 3 nodes"),
    (lambda n: n["nodes"].__setitem__((1, 1), np.nan), "nodes[1, 1] must be finite"),
    (lambda n: n.update(rest=np.array([0.9])), "rest must have shape (2,)"),
    (lambda n: n.update(fixed=[]), "\"fixed\" is empty"),
    (lambda n: n.update(triplets=np.array([[0, 1, 1]])), "triplets[0] repeats a node"),
    (lambda n: n.pop("c"), "triplets need c"),
]


@pytest.mark.parametrize("edit,message", BAD_NETWORKS, ids=[m for _, m in BAD_NETWORKS])
def test_a_bad_network_raises_value_error_naming_the_key(edit, message):
    net = {"nodes": np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), "fixed": [0, 2],
           "bonds": np.array([[0, 1], [1, 2]]), "rest": np.array([0.9, 1.0]),
           "triplets": np.array([[0, 1, 2]]), "c": np.array([1e-3])}
    edit(net)
    with pytest.raises(ValueError) as e:
        fibernet.relax(net)
    assert message in str(e.value), str(e.value)


def test_a_bad_network_file_dict_is_refused_by_the_librarys_checks():
    net = fibernet.export(**SCENE)
    net["bonds"][3][1] = 10_000
    with pytest.raises(ValueError, match=r"bonds\[3\]\[1\] \(j\) = 10000 is out of range"):
        fibernet.relax(net)
