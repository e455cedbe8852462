#!/usr/bin/env python3
"""Writes a fibernet network file as a LAMMPS data and input file, and reads LAMMPS's answer back.

    fibernet2lammps.py convert NETWORK.json DIR [--ftol 1e-10] [--maxiter N] [--maxeval M] [--steps S]
    fibernet2lammps.py result NETWORK.json DIR        # after `lmp -in in.lmp` ran in DIR: JSON on stdout

Python 3 standard library only.

The mapping (checked by benches/lammps/check.py on a 3-atom case and a small network):
- node n -> atom n+1 (atom_style angle, 2D, z = 0); clamped nodes are atom type 2, free ones type 1;
- bond [i, j, rest, k] with E = k/2 (r - rest)^2 -> bond_style harmonic, E = K (r - r0)^2, K = k/2;
  one bond type per distinct (k, initial length L0, rest); after protocol step s of S the rest
  length is L0 + (rest - L0) s/S (exactly rest at s = S), fibernet's linear ramp, set with bond_coeff
  for every type whose rest differs from its L0;
- triplet [j, i, k, c] with E = c (1 - cos deflection), i the middle node -> angle_style cosine,
  E = K (1 + cos theta), theta the angle j-i-k (= pi - deflection), K = c; one angle type per c;
- no pair interactions (pair_style none); the clamped group is held by fix setforce 0 0 0 during
  every minimize (velocities are zero and minimize never integrates them), fix enforce2d;
- each protocol step: min_style cg, minimize 0.0 FTOL MAXITER MAXEVAL (etol 0: only the force
  criterion, LAMMPS's 2-norm of the global force vector of the free atoms, absolute);
- at the end the setforce is unfixed and `run 0` dumps every atom's force; D_far = -sum over
  clamped nodes of f_i . r_i (f_i the force the network exerts on clamped node i).
"""
import json
import math
import re
import sys


def load(path):
    with open(path) as f:
        net = json.load(f)
    nodes = [(float(x), float(y)) for x, y in net["nodes"]]
    fixed = sorted({int(i) for i in net["fixed"]})
    bonds = [(int(i), int(j), float(r), float(k)) for i, j, r, k in net["bonds"]]
    trips = [(int(j), int(i), int(k), float(c)) for j, i, k, c in net["triplets"]]
    steps = int(net.get("protocol", {}).get("steps", 10))
    return nodes, fixed, bonds, trips, steps


def length(nodes, i, j):
    dx = nodes[j][0] - nodes[i][0]
    dy = nodes[j][1] - nodes[i][1]
    return math.sqrt(dx * dx + dy * dy)


def force_scale(nodes, bonds):
    """fibernet's force scale: max over bonds of k |L0 - rest| (0.1 for the paper's dipoles)."""
    s = max((k * abs(length(nodes, i, j) - r) for i, j, r, k in bonds), default=0.0)
    return s if s > 0 else max([k for *_, k in bonds] + [1.0])


def bond_types(nodes, bonds):
    """Distinct (k, L0, rest), in first-seen order, and the type (1-based) of each bond."""
    types, index, of_bond = [], {}, []
    for i, j, r, k in bonds:
        key = (k, length(nodes, i, j), r)
        if key not in index:
            index[key] = len(types) + 1
            types.append(key)
        of_bond.append(index[key])
    return types, of_bond


def rest_at(l0, rest, s, steps):
    """fibernet's schedule (src/model/energy.rs rest_at): l + (r - l) s/S, exactly r at s = S."""
    if s == steps:
        return rest
    return l0 + (rest - l0) * (s / steps)


def write_data(path, nodes, fixed, bonds, trips, btypes, of_bond, atypes, of_trip):
    xs = [x for x, _ in nodes]
    ys = [y for _, y in nodes]
    pad = 2.0
    isfixed = set(fixed)
    with open(path, "w") as f:
        f.write("fibernet network (fibernet2lammps.py)\n\n")
        f.write(f"{len(nodes)} atoms\n{len(bonds)} bonds\n{len(trips)} angles\n\n")
        f.write(f"2 atom types\n{len(btypes)} bond types\n{max(len(atypes), 1)} angle types\n\n")
        f.write(f"{min(xs) - pad!r} {max(xs) + pad!r} xlo xhi\n")
        f.write(f"{min(ys) - pad!r} {max(ys) + pad!r} ylo yhi\n")
        f.write("-0.5 0.5 zlo zhi\n\n")
        f.write("Masses\n\n1 1.0\n2 1.0\n\n")
        f.write("Atoms # angle\n\n")
        for n, (x, y) in enumerate(nodes):
            f.write(f"{n + 1} 1 {2 if n in isfixed else 1} {x!r} {y!r} 0.0\n")
        f.write("\nBonds\n\n")
        for b, (i, j, _, _) in enumerate(bonds):
            f.write(f"{b + 1} {of_bond[b]} {i + 1} {j + 1}\n")
        if trips:
            f.write("\nAngles\n\n")
            for t, (j, i, k, _) in enumerate(trips):
                f.write(f"{t + 1} {of_trip[t]} {j + 1} {i + 1} {k + 1}\n")


def angle_types(trips):
    types, index, of_trip = [], {}, []
    for *_, c in trips:
        if c not in index:
            index[c] = len(types) + 1
            types.append(c)
        of_trip.append(index[c])
    return types, of_trip


def write_input(path, btypes, atypes, steps, ftol, maxiter, maxeval, run0_only=False):
    ramped = [t for t, (_, l0, r) in enumerate(btypes, 1) if l0 != r]
    with open(path, "w") as f:
        f.write("# fibernet network relaxed by LAMMPS (fibernet2lammps.py)\n")
        f.write("units lj\ndimension 2\nboundary s s p\natom_style angle\natom_modify map array\n")
        f.write("bond_style harmonic\nangle_style cosine\npair_style none\n")
        f.write("read_data data.lmp\n")
        for t, (k, l0, _) in enumerate(btypes, 1):
            f.write(f"bond_coeff {t} {k / 2!r} {l0!r}\n")
        for t, c in enumerate(atypes, 1):
            f.write(f"angle_coeff {t} {c!r}\n")
        if not atypes:
            f.write("angle_coeff 1 0.0\n")
        f.write("group clamped type 2\ngroup free type 1\n")
        f.write("velocity all set 0.0 0.0 0.0\n")
        f.write("fix hold clamped setforce 0.0 0.0 0.0\nfix twod all enforce2d\n")
        f.write("thermo_style custom step pe ebond eangle fnorm fmax\n")
        f.write("thermo_modify format float %.17g norm no\nthermo 0\n")
        f.write("min_style cg\n")
        if run0_only:
            # the convention check: the final rest lengths at the data file's positions
            for t in ramped:
                k, _, r = btypes[t - 1]
                f.write(f"bond_coeff {t} {k / 2!r} {r!r}\n")
            f.write("unfix hold\n")
        else:
            for s in range(1, steps + 1):
                f.write(f"# protocol step {s} of {steps}\n")
                for t in ramped:
                    k, l0, r = btypes[t - 1]
                    f.write(f"bond_coeff {t} {k / 2!r} {rest_at(l0, r, s, steps)!r}\n")
                f.write(f'print "PROTOCOL_STEP {s}"\n')
                f.write(f"minimize 0.0 {ftol!r} {maxiter} {maxeval}\n")
            f.write("unfix hold\n")
        f.write("dump forces all custom 1 forces.dump id type x y fx fy\n")
        f.write("dump_modify forces format float %.17g sort id\n")
        f.write("run 0\n")


def convert(net_path, out, ftol=1e-10, maxiter=1000000, maxeval=2000000, steps=None,
            run0_only=False, positions=None):
    nodes, fixed, bonds, trips, file_steps = load(net_path)
    steps = steps or file_steps
    btypes, of_bond = bond_types(nodes, bonds)
    atypes, of_trip = angle_types(trips)
    # the bond types keep the reference lengths; `positions` (for the convention check) only moves atoms
    write_data(f"{out}/data.lmp", positions or nodes, fixed, bonds, trips, btypes, of_bond,
               atypes, of_trip)
    write_input(f"{out}/in.lmp", btypes, atypes, steps, ftol, maxiter, maxeval, run0_only)
    return {"bond_types": len(btypes), "ramped_types": sum(l0 != r for _, l0, r in btypes),
            "angle_types": len(atypes), "steps": steps}


def read_dump(path):
    with open(path) as f:
        lines = f.read().split("\n")
    at = lines.index("ITEM: ATOMS id type x y fx fy")
    rows = {}
    for line in lines[at + 1:]:
        if line.strip():
            a, t, x, y, fx, fy = line.split()
            rows[int(a) - 1] = (int(t), float(x), float(y), float(fx), float(fy))
    return rows


def parse_log(path):
    """Per minimize: iterations, force evaluations, stopping criterion, final fnorm/fmax, loop time."""
    with open(path) as f:
        text = f.read()
    mins = []
    for block in re.split(r"PROTOCOL_STEP \d+\n", text)[1:]:
        it = re.search(r"Iterations, force evaluations = (\d+) (\d+)", block)
        crit = re.search(r"Stopping criterion = (.+)", block)
        norm = re.search(r"Force two-norm initial, final = (\S+) (\S+)", block)
        fmax = re.search(r"Force max component initial, final = (\S+) (\S+)", block)
        loop = re.search(r"Loop time of (\S+)", block)
        mins.append({"iterations": int(it.group(1)), "force_evals": int(it.group(2)),
                     "criterion": crit.group(1).strip(), "fnorm": float(norm.group(2)),
                     "fmax": float(fmax.group(2)), "loop_s": float(loop.group(1))})
    return mins


def result(net_path, out):
    nodes, fixed, bonds, _, _ = load(net_path)
    rows = read_dump(f"{out}/forces.dump")
    isfixed = set(fixed)
    d_far = -sum(rows[n][3] * nodes[n][0] + rows[n][4] * nodes[n][1] for n in fixed)
    scale = force_scale(nodes, bonds)
    resid = max((math.hypot(r[3], r[4]) for n, r in rows.items() if n not in isfixed), default=0.0)
    moved = max(math.hypot(rows[n][1] - nodes[n][0], rows[n][2] - nodes[n][1]) for n in fixed)
    mins = parse_log(f"{out}/log.lammps")
    with open(f"{out}/log.lammps") as f:
        text = f.read()
    energy = re.findall(r"^\s*\d+\s+(\S+)\s+(\S+)\s+(\S+)\s+\S+\s+\S+\s*$", text, re.M)
    e = [float(v) for v in energy[-1]] if energy else [math.nan] * 3
    return {"d_far": d_far, "residual": resid / scale, "force_scale": scale,
            "clamped_moved": moved, "e_total": e[0], "e_stretch": e[1], "e_bend": e[2],
            "iterations": [m["iterations"] for m in mins],
            "force_evals": [m["force_evals"] for m in mins],
            "criteria": [m["criterion"] for m in mins],
            "fnorm": [m["fnorm"] for m in mins], "fmax": [m["fmax"] for m in mins],
            "minimize_s": sum(m["loop_s"] for m in mins)}


def main(argv):
    if len(argv) >= 3 and argv[0] == "convert":
        opts = {"--ftol": 1e-10, "--maxiter": 1000000, "--maxeval": 2000000, "--steps": None}
        rest = argv[3:]
        for a, v in zip(rest[::2], rest[1::2]):
            if a not in opts:
                sys.exit(f"fibernet2lammps.py: unknown option {a}")
            opts[a] = float(v) if a == "--ftol" else int(v)
        info = convert(argv[1], argv[2], opts["--ftol"], opts["--maxiter"], opts["--maxeval"],
                       opts["--steps"])
        print(json.dumps(info))
    elif len(argv) == 3 and argv[0] == "result":
        print(json.dumps(result(argv[1], argv[2])))
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main(sys.argv[1:])
