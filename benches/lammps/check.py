#!/usr/bin/env python3
"""Convention checks of the fibernet -> LAMMPS mapping (fibernet2lammps.py); exits 1 on a failure.

    check.py LMP FIBERNET WORKDIR        # prints a JSON summary on stdout, the verdicts on stderr

1. Three atoms, two bonds (different k and rest), one hinge: LAMMPS `run 0` energy (ebond, eangle)
   and per-atom forces against fibernet's formulas, E_bond = k/2 (r - rest)^2 and
   E_triplet = c (1 - cos deflection), evaluated here (analytic forces, themselves checked against
   central differences of the energy).
2. A small fibernet network (R2 = 6), every node displaced at random: the same comparison on every
   atom, which also shows that no non-bonded force appears (pair_style none).
3. The same small network through the whole protocol, LAMMPS CG at a tight ftol, against
   `fibernet run --network`: D_far (sign convention and value), E_stretch and E_bend.
"""
import json
import math
import os
import random
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import fibernet2lammps as f2l  # noqa: E402


def energy_forces(pos, bonds, trips):
    """fibernet's energy and forces (minus the gradient) at positions pos, bonds at their final rest."""
    n = len(pos)
    F = [[0.0, 0.0] for _ in range(n)]
    es = eb = 0.0
    for i, j, r, k in bonds:
        dx, dy = pos[j][0] - pos[i][0], pos[j][1] - pos[i][1]
        L = math.hypot(dx, dy)
        es += 0.5 * k * (L - r) ** 2
        g = k * (L - r) / L  # dE/dx_j = g (dx, dy)
        F[j][0] -= g * dx
        F[j][1] -= g * dy
        F[i][0] += g * dx
        F[i][1] += g * dy
    for j, i, k, c in trips:
        a = (pos[i][0] - pos[j][0], pos[i][1] - pos[j][1])
        b = (pos[k][0] - pos[i][0], pos[k][1] - pos[i][1])
        la, lb = math.hypot(*a), math.hypot(*b)
        cos = (a[0] * b[0] + a[1] * b[1]) / (la * lb)
        eb += c * (1.0 - cos)
        # dE/da = -c dcos/da, dcos/da = b/(la lb) - cos a/la^2 (same with a, b swapped)
        ga = [-c * (b[m] / (la * lb) - cos * a[m] / la ** 2) for m in (0, 1)]
        gb = [-c * (a[m] / (la * lb) - cos * b[m] / lb ** 2) for m in (0, 1)]
        for m in (0, 1):  # a = x_i - x_j, b = x_k - x_i; F = -grad
            F[i][m] -= ga[m] - gb[m]
            F[j][m] += ga[m]
            F[k][m] -= gb[m]
    return es, eb, F


def fd_forces(pos, bonds, trips, h=1e-6):
    F = []
    for n in range(len(pos)):
        row = []
        for m in (0, 1):
            p1 = [list(p) for p in pos]
            p2 = [list(p) for p in pos]
            p1[n][m] += h
            p2[n][m] -= h
            e1 = sum(energy_forces(p1, bonds, trips)[:2])
            e2 = sum(energy_forces(p2, bonds, trips)[:2])
            row.append(-(e1 - e2) / (2 * h))
        F.append(row)
    return F


def run_lammps(lmp, d):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    subprocess.run([lmp, "-in", "in.lmp", "-screen", "none", "-log", "log.lammps"], cwd=d,
                   env=env, check=True)


def thermo_last(d):
    """pe, ebond, eangle of the last thermo line in d/log.lammps."""
    import re
    with open(f"{d}/log.lammps") as f:
        rows = re.findall(r"^\s*\d+\s+(\S+)\s+(\S+)\s+(\S+)\s+\S+\s+\S+\s*$", f.read(), re.M)
    return [float(v) for v in rows[-1]]


def force_check(lmp, d, name, net_path, pos):
    """LAMMPS run 0 at positions pos (bonds at their final rest) against energy_forces."""
    os.makedirs(d, exist_ok=True)
    nodes, fixed, bonds, trips, _ = f2l.load(net_path)
    f2l.convert(net_path, d, run0_only=True, positions=pos)
    run_lammps(lmp, d)
    _, ebond, eangle = thermo_last(d)
    rows = f2l.read_dump(f"{d}/forces.dump")
    es, eb, F = energy_forces(pos, bonds, trips)
    fscale = max(math.hypot(*f) for f in F)
    ferr = max(math.hypot(rows[n][3] - F[n][0], rows[n][4] - F[n][1]) for n in range(len(pos)))
    out = {"case": name, "atoms": len(pos), "e_stretch": es, "e_stretch_lammps": ebond,
           "e_bend": eb, "e_bend_lammps": eangle,
           "e_stretch_rel": abs(ebond - es) / abs(es), "e_bend_rel": abs(eangle - eb) / abs(eb),
           "force_max": fscale, "force_err_rel": ferr / fscale}
    out["ok"] = out["e_stretch_rel"] < 1e-12 and out["e_bend_rel"] < 1e-10 and out["force_err_rel"] < 1e-10
    return out, F


def main():
    lmp, fib, work = sys.argv[1:4]
    os.makedirs(work, exist_ok=True)
    checks = []

    # 1. three atoms
    net3 = {"nodes": [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], "fixed": [0],
            "bonds": [[0, 1, 0.95, 1.3], [1, 2, 1.02, 0.7]], "triplets": [[0, 1, 2, 0.3]],
            "dipoles": [], "protocol": {"steps": 10}}
    p3 = f"{work}/three.json"
    with open(p3, "w") as f:
        json.dump(net3, f)
    pos3 = [[0.0, 0.0], [1.1, 0.05], [1.9, 0.4]]
    c, F = force_check(lmp, f"{work}/three", "3 atoms", p3, pos3)
    Ffd = fd_forces(pos3, [tuple(b) for b in net3["bonds"]], [tuple(t) for t in net3["triplets"]])
    c["fd_err_rel"] = max(math.hypot(F[n][0] - Ffd[n][0], F[n][1] - Ffd[n][1])
                          for n in range(3)) / c["force_max"]
    c["ok"] = c["ok"] and c["fd_err_rel"] < 1e-7
    checks.append(c)

    # 2. small network, displaced
    small = f"{work}/small.json"
    subprocess.run([fib, "export", "--r2", "6", "--r1", "3", "--nd", "2", "--p", "0.8",
                    "--kappa", "1e-4", "-o", small], check=True)
    nodes = f2l.load(small)[0]
    rng = random.Random(1)
    pos = [[x + rng.uniform(-0.05, 0.05), y + rng.uniform(-0.05, 0.05)] for x, y in nodes]
    c, _ = force_check(lmp, f"{work}/small-displaced", "R2 = 6 network, displaced", small, pos)
    checks.append(c)

    # 3. small network, whole protocol
    d = f"{work}/small-protocol"
    os.makedirs(d, exist_ok=True)
    f2l.convert(small, d, ftol=1e-14, maxiter=1000000, maxeval=2000000)
    run_lammps(lmp, d)
    lr = f2l.result(small, d)
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    rec = json.loads(subprocess.run([fib, "run", "--network", small], env=env, check=True,
                                    capture_output=True, text=True).stdout.splitlines()[0])
    c = {"case": "R2 = 6 network, 10-step protocol (LAMMPS ftol 1e-14)",
         "atoms": len(nodes), "d_far_fibernet": rec["d_far"], "d_far_lammps": lr["d_far"],
         "d_far_rel": abs(lr["d_far"] - rec["d_far"]) / abs(rec["d_far"]),
         "e_stretch_rel": abs(lr["e_stretch"] - rec["e_stretch"]) / abs(rec["e_stretch"]),
         "e_bend_rel": abs(lr["e_bend"] - rec["e_bend"]) / abs(rec["e_bend"]),
         "lammps_residual": lr["residual"], "fibernet_residual": rec["residual"],
         "lammps_criteria": sorted(set(lr["criteria"]))}
    c["ok"] = c["d_far_rel"] < 1e-6 and c["e_stretch_rel"] < 1e-6 and c["e_bend_rel"] < 1e-6
    checks.append(c)

    for c in checks:
        print(("ok  " if c["ok"] else "FAIL") + " " + c["case"] + ": " +
              ", ".join(f"{k} {v:.3g}" for k, v in c.items() if k.endswith("_rel")),
              file=sys.stderr)
    print(json.dumps(checks))
    sys.exit(0 if all(c["ok"] for c in checks) else 1)


if __name__ == "__main__":
    main()
