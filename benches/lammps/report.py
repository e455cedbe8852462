#!/usr/bin/env python3
"""Writes results/bench/lammps.md from the files benches/lammps.sh left in WORK.

    report.py WORK NAME...      # markdown on stdout
"""
import json
import os
import sys

# Independent references (tests/data/networks/README.md: a damped Newton and LAMMPS CG at
# ftol 1e-10 on the same files) and their own relative spread. Inputs, not results of this run.
REFERENCES = {
    "hard-dr01-nd10": (1.36662e-5, 3e-5),
    "hard-dr01-nd1": (8.4567e-7, 7e-4),
}


def load(path):
    with open(path) as f:
        return json.load(f)


def g(x, d=4):
    return f"{x:.{d}g}"


def main():
    work, names = sys.argv[1], sys.argv[2:]
    env = dict(line.rstrip("\n").split("=", 1) for line in open(f"{work}/env.txt"))
    checks = load(f"{work}/check.json")
    out = []
    w = out.append
    w("# fibernet against LAMMPS")
    w("")
    w("Made by `benches/lammps.sh` (every number below comes from that run):")
    w("")
    w("```sh")
    w(env["command"])
    w("```")
    w("")
    w(f"- date {env['date']}; host load average at the end {env['host_load']} (the machine is "
      "shared: timings are noisy; fibernet and LAMMPS are timed interleaved in the same run)")
    w(f"- CPU: {env['cpu']}; each program on one thread (RAYON_NUM_THREADS=1, OMP_NUM_THREADS=1, "
      "serial LAMMPS, no mpirun)")
    w(f"- fibernet: `{env['fibernet_version']}`, binary `{env['fibernet_bin']}` (sha256 "
      f"{env['fibernet_sha256'][:16]}...), commit {env['fibernet_commit']}; Newton, the defaults "
      "of `fibernet run --network FILE` (force stop 1e-12 of the force scale, tangent predictor, "
      "step control)" + (f", and the same job as LAMMPS, `fibernet run --network FILE {env['same_job']}` "
                         "(the plain protocol without step control, stopped at LAMMPS's force level)"
                         if env.get("same_job") else ""))
    w(f"- LAMMPS: {env['lammps_version']} (`{env['lammps_bin']}`, {env['lammps_package']}); "
      f"{env['settings']}")
    w("")
    w("## What is compared")
    w("")
    w("`benches/lammps/fibernet2lammps.py` writes each network file as a LAMMPS data and input "
      "file: atom_style angle, 2D; `bond_style harmonic` with K = k/2 and one bond type per "
      "distinct (k, initial length, rest), so the ramped bonds get their rest length "
      "L0 + (rest - L0) s/10 by `bond_coeff` before step s (fibernet's schedule, exactly); "
      "`angle_style cosine`, E = K (1 + cos theta) with theta the angle j-i-k, which is "
      "c (1 - cos deflection) with K = c; `pair_style none`; the clamped nodes held by "
      "`fix setforce 0 0 0` (zero velocity; `clamped nodes moved` below is how far they got); "
      "`fix enforce2d`. Each step: `min_style cg` (Polak-Ribiere, LAMMPS's default quadratic "
      "line search, dmax 0.1), `minimize 0.0 FTOL MAXITER MAXEVAL`. At the end the setforce is "
      "unfixed, `run 0` dumps the forces, and D_far = -sum over clamped nodes of f_i . r_i.")
    w("")
    ftol = float(env["ftol"])
    w("The stop rules differ. fibernet stops when the largest force on a free node is below "
      "1e-12 of the force scale 0.1, i.e. 1e-13 absolute. LAMMPS's ftol bounds the 2-norm of the "
      f"whole free-atom force vector, absolute: ftol {g(ftol)} allows a largest free-node force up "
      f"to {g(ftol)} ({g(ftol / 0.1)} of the force scale, {g(ftol / 1e-13)} times fibernet's), "
      "but the 2-norm also sums the forces on every other node. "
      "The `residual` rows give each program's final largest free-node force in fibernet's "
      "units, both measured at the final state (LAMMPS's from the dump of `run 0`).")
    w("")
    w("## Convention checks (`benches/lammps.sh --check`)")
    w("")
    w("| case | atoms | what | result |")
    w("|---|---:|---|---|")
    for c in checks:
        if "force_err_rel" in c:
            what = (f"run 0: E_stretch {g(c['e_stretch'], 10)} (LAMMPS {g(c['e_stretch_lammps'], 10)}), "
                    f"E_bend {g(c['e_bend'], 10)} (LAMMPS {g(c['e_bend_lammps'], 10)}); "
                    f"largest force error {g(c['force_err_rel'], 2)} of the largest force")
            if "fd_err_rel" in c:
                what += f" (the formulas' forces against central differences: {g(c['fd_err_rel'], 2)})"
            rel = f"energy rel. diff {g(c['e_stretch_rel'], 2)} / {g(c['e_bend_rel'], 2)}"
        else:
            what = (f"D_far fibernet {g(c['d_far_fibernet'], 12)}, LAMMPS {g(c['d_far_lammps'], 12)}; "
                    f"final residuals {g(c['fibernet_residual'], 2)} / {g(c['lammps_residual'], 2)}; "
                    f"LAMMPS stopped on {', '.join(c['lammps_criteria'])}")
            rel = (f"D_far rel. diff {g(c['d_far_rel'], 2)}; E_stretch {g(c['e_stretch_rel'], 2)}, "
                   f"E_bend {g(c['e_bend_rel'], 2)}")
        w(f"| {c['case']} | {c['atoms']} | {what} | {'ok' if c['ok'] else 'FAIL'}: {rel} |")
    w("")
    w("The R2 = 6 network is `fibernet export --r2 6 --r1 3 --nd 2 --p 0.8 --kappa 1e-4` "
      "(well conditioned, so LAMMPS converges far below the bench's ftol); the displaced case moves "
      "every node by up to 0.05 at random (seed 1). "
      + ("Energies, forces and the sign and value of D_far agree: the conventions match."
         if all(c["ok"] for c in checks) else "**A check failed: the numbers below are suspect.**"))
    w("")
    verdicts = []
    for name in names:
        d = f"{work}/{name}"
        f1, f2 = load(f"{d}/fibernet-1.json"), load(f"{d}/fibernet-2.json")
        lm = load(f"{d}/lammps.json")
        conv = load(f"{d}/convert.json")
        fw = max(f1["wall_s"], f2["wall_s"])
        fp = max(f1["process_s"], f2["process_s"])
        ratio_p = lm["process_s"] / fp
        ratio_w = lm["minimize_s"] / fw
        if name == "W":
            ref = load(f"{d}/reference.json")
            rv, spread = ref["d_far"], None
            refdesc = (f"fibernet on an 8x finer protocol (80 steps, same network; converged "
                       f"{ref['converged']}, residual {g(ref['residual'], 2)}, {g(ref['wall_s'], 3)} s)")
        else:
            rv, spread = REFERENCES[name]
            refdesc = ("the independent references of `tests/data/networks/README.md` "
                       f"(their own spread about {g(spread, 1)} relative)")
        ef = abs(f1["d_far"] - rv) / abs(rv)
        el = abs(lm["d_far"] - rv) / abs(rv)
        caps = sum(c != "force tolerance" for c in lm["criteria"])
        w(f"## {name}")
        w("")
        if name == "W":
            w("`fibernet export --nd 20` with every other option at its default (R2 = 25, p = 0.55, "
              "kappa 1e-6, model 1, seed 0, inner 0, placement 0, annulus 0).")
        else:
            w(f"`{name}.json` from `tests/data/networks/` (an independent generator; dr = 0.1).")
        w(f"{f1['n_nodes']} nodes, {f1['n_bonds']} bonds, {f1['n_triplets']} hinges, "
          f"{f1['n_dipoles']} dipoles; {conv['bond_types']} LAMMPS bond types, "
          f"{conv['ramped_types']} of them ramped.")
        w("")
        w("| | fibernet | LAMMPS CG | ratio LAMMPS/fibernet |")
        w("|---|---:|---:|---:|")
        w(f"| whole process, s | {g(f1['process_s'], 3)}, {g(f2['process_s'], 3)} (before, after "
          f"LAMMPS) | {g(lm['process_s'], 4)} | **{ratio_p:.1f}x** (against the slower fibernet run) |")
        w(f"| solver only, s (fibernet `wall_s`; LAMMPS minimize loop times) | {g(f1['wall_s'], 3)}, "
          f"{g(f2['wall_s'], 3)} | {g(lm['minimize_s'], 4)} | {ratio_w:.1f}x |")
        w(f"| D_far | {f1['d_far']:.10e} | {lm['d_far']:.10e} | difference {lm['d_far'] - f1['d_far']:.3e} "
          f"({g(abs(lm['d_far'] - f1['d_far']) / abs(f1['d_far']), 3)} rel.) |")
        w(f"| D_far - reference, relative | {g(ef, 3)} | {g(el, 3)} | reference {rv:.10e} |")
        w(f"| final residual (largest free-node force / {g(lm['force_scale'], 3)}) | "
          f"{g(f1['residual'], 3)} | {g(lm['residual'], 3)} | |")
        w(f"| E_stretch, E_bend | {g(f1['e_stretch'], 10)}, {g(f1['e_bend'], 10)} | "
          f"{g(lm['e_stretch'], 10)}, {g(lm['e_bend'], 10)} | |")
        w(f"| converged | {f1['converged']} ({f1['status']}) | {len(lm['criteria']) - caps} of "
          f"{len(lm['criteria'])} steps on the force tolerance; caps hit: {caps} | |")
        w(f"| iterations per step | {' '.join(map(str, f1['iterations']))} | "
          f"{' '.join(map(str, lm['iterations']))} | |")
        w(f"| force evaluations | {f1['force_evals']} | {sum(lm['force_evals'])} | |")
        w(f"| LAMMPS final force 2-norm per step (max) | | {g(max(lm['fnorm']), 3)} | |")
        w(f"| clamped nodes moved (largest distance) | | {g(lm['clamped_moved'], 3)} | |")
        sj = None
        if os.path.exists(f"{d}/same-job-1.json"):
            s1, s2 = load(f"{d}/same-job-1.json"), load(f"{d}/same-job-2.json")
            sp = max(s1["process_s"], s2["process_s"])
            es = abs(s1["d_far"] - rv) / abs(rv)
            sj = (lm["process_s"] / sp, lm["minimize_s"] / max(s1["wall_s"], s2["wall_s"]), es)
            w(f"| same job as LAMMPS (`{env['same_job']}`): whole process, s | {g(s1['process_s'], 3)}, "
              f"{g(s2['process_s'], 3)} | | **{sj[0]:.1f}x** (solver only {sj[1]:.1f}x) |")
            w(f"| same job: D_far, minus the reference (relative) | {s1['d_far']:.10e}, {g(es, 3)} | | |")
            w(f"| same job: iterations per step, residual, verdict | {' '.join(map(str, s1['iterations']))}; "
              f"{g(s1['residual'], 3)}; {s1['status']}, usable {s1.get('usable')} | | |")
        if os.path.exists(f"{d}/lammps-tight.json"):
            lt = load(f"{d}/lammps-tight.json")
            caps_t = sum(c != "force tolerance" for c in lt["criteria"])
            w(f"| LAMMPS at ftol {env['tight_ftol']} (untimed): D_far | | {lt['d_far']:.10e} | "
              f"minus fibernet's {g((lt['d_far'] - f1['d_far']) / abs(f1['d_far']), 3)} rel.; "
              f"minus the reference {g((lt['d_far'] - rv) / abs(rv), 3)} rel. |")
            w(f"| LAMMPS at ftol {env['tight_ftol']}: residual, iterations per step | | "
              f"{g(lt['residual'], 3)}; {' '.join(map(str, lt['iterations']))} | "
              f"stopping criteria: {', '.join(sorted(set(lt['criteria'])))}; caps hit {caps_t} |")
        w("")
        w(f"Reference: {refdesc}.")
        if set(lm["criteria"]) != {"force tolerance"}:
            w(f"LAMMPS stopping criteria: {', '.join(lm['criteria'])}.")
        w("")
        if spread is not None and max(ef, el) < spread:
            acc = (f"both within the references' own spread ({g(spread, 1)}): {g(ef, 2)} and "
                   f"{g(el, 2)}; this run cannot rank their D_far errors")
        elif ef <= el:
            acc = (f"fibernet's is {'equal or ' if ef == el else ''}smaller: {g(ef, 2)} against "
                   f"LAMMPS's {g(el, 2)}")
            if spread is not None and ef < spread:
                acc += f" (fibernet's within the references' spread {g(spread, 1)}, LAMMPS's {el / spread:.1f}x it)"
            elif el > 0:
                acc += f" ({el / max(ef, 1e-300):.3g}x)"
        else:
            acc = f"**LAMMPS's is smaller**: {g(el, 2)} against fibernet's {g(ef, 2)}"
        verdicts.append((name, ratio_p, ratio_w, acc, ef, el, sj))
    w("## Verdict (target: fibernet at least 50x LAMMPS at equal or better D_far error)")
    w("")
    w("Whole-process times of this run. `defaults`: `fibernet run --network FILE`; `same job`: "
      f"`{env.get('same_job', '')}`, LAMMPS's plain 10-step protocol and its force level. Errors "
      "against each network's reference, as in the tables above.")
    w("")
    w("| network | defaults | D_far error (defaults) | same job | D_far error (same job) | LAMMPS's D_far error |")
    w("|---|---:|---|---:|---|---|")
    for name, rp, rw, acc, ef, el, sj in verdicts:
        sjr = f"{sj[0]:.1f}x" if sj else "not run"
        sje = (f"{g(sj[2], 2)} ({'equal or better' if sj[2] <= el else '**worse**'})" if sj else "")
        w(f"| {name} | {rp:.1f}x | {acc} | {sjr} | {sje} | {g(el, 2)} |")
    w("")
    target = [v for v in verdicts if v[0] in ("W", "hard-dr01-nd10")]
    if len(target) == 2:
        def met(i):
            rows = [(v[1], v[4]) if i == 0 else (v[6][0], v[6][2]) if v[6] else (0.0, 1.0)
                    for v in target]
            return all(rp >= 50 and e <= v[5] for (rp, e), v in zip(rows, target))
        w("Target (W and hard-dr01-nd10, this run): by the defaults "
          f"**{'met' if met(0) else 'not met'}**; by the same job "
          f"**{'met' if met(1) else 'not met'}**.")
        w("")
    print("\n".join(out))


if __name__ == "__main__":
    main()
