"""Fig. 2(a) of Kumar, Quint & Dasbiswas in small: <D_far> of bending-dominated realizations
against the number of dipoles N_d at p = 0.55 (model 1, R1 = 12, R2 = 25, the paper's size), one
line per reduced bending stiffness, with a dashed line linear in N_d through the first point:
growth faster than linear is the dipoles' cooperativity.

By default 2 x 4 realizations per point (120 in all, about a minute on two cores) instead of the
paper's 10 x 10; ``--full`` runs those (N_d up to 40, 1,500 realizations, tens of minutes). The
sweep is resumable: run the script again and it reuses the folder (``--out``).

    pip install ./python matplotlib
    python python/examples/fig2_panel.py --out runs/fig2a     # -> runs/fig2a/fig2a.png
"""

import argparse
import os
import sys

import fibernet


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/fig2a", help="sweep folder (resumable)")
    ap.add_argument("--threads", type=int, default=0, help="worker threads (0: all cores)")
    ap.add_argument("--full", action="store_true", help="the paper's size and sample")
    a = ap.parse_args()

    kappas = [1e-6, 1e-5, 1e-4]
    scene = {
        "p": [0.55],
        "kappa": kappas,
        "model": [1],
        "nd": [1, 5, 10, 20, 40] if a.full else [1, 2, 5, 10, 20],
        "sizes": [[12, 25]],
        "placements": 10 if a.full else 2,
        "annuli": 10 if a.full else 4,
    }
    records, summary = fibernet.sweep(scene, a.out, threads=a.threads)
    print(f"{len(records)} realizations in {a.out}", file=sys.stderr)

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: pip install matplotlib to draw the panel")
        for q in summary["points"]:
            m = q["bending"] and q["bending"]["d_far"]
            if m:
                print(f"kappa {q['kappa']:g}  N_d {q['nd']:3d}  <D_far> {m['mean']:.4g}")
        return

    fig, ax = plt.subplots(figsize=(4.5, 3.6))
    for i, kappa in enumerate(kappas):
        rows = sorted(
            (q["nd"], q["bending"]["d_far"])
            for q in summary["points"]
            if q["kappa"] == kappa and q["bending"] is not None
        )
        if not rows:
            continue
        x = [nd for nd, _ in rows]
        y = [m["mean"] for _, m in rows]
        err = [[m["mean"] - m["lo"] for _, m in rows], [m["hi"] - m["mean"] for _, m in rows]]
        c = f"C{i}"
        ax.errorbar(x, y, yerr=err, marker="o", color=c, capsize=2, label=f"κ̃ = {kappa:g}")
        ax.plot(x, [y[0] * n / x[0] for n in x], "--", color=c, lw=0.8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("$N_d$")
    ax.set_ylabel(r"$\langle D_\mathrm{far} \rangle$ (bending-dominated), $\mu r_0^2$")
    ax.set_title("p = 0.55, model 1, R2 = 25 (dashed: linear in $N_d$)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = os.path.join(a.out, "fig2a.png")
    fig.savefig(path, dpi=150)
    print(path)


if __name__ == "__main__":
    main()
