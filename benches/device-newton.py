#!/usr/bin/env python3
"""Summarises benches/gpu-run.sh's device-Newton stage: DIR holds cpu-N.jsonl, gpu-N.jsonl (the
records of `fibernet run --backend cpu|gpu --method newton ... --count N`, the device on its
default sparse factor), gpu-band-N.jsonl (the same with --gpu-factor band), gpu-refill-N.jsonl
and gpu-norefill-N.jsonl (a quarter of N in slots, refilled or in batches), gpu-wide-N.jsonl
(N in one batch, more than any CPU run: the rate against the largest CPU run's) and times.txt
(backend, N, exit code, wall seconds). Prints a Markdown table: realizations per second on each
backend, their ratio, usable records, and the largest D_far difference between the two runs of
the same networks (relative to |D_far|, floored at 1e-3 of the force scale 0.1)."""
import json
import sys

d, device = sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "?"
times = {}
for line in open(f"{d}/times.txt"):
    be, n, rc, s = line.split()
    times[(be, int(n))] = (int(rc), float(s))


def records(be, n):
    try:
        return [json.loads(l) for l in open(f"{d}/{be}-{n}.jsonl") if l.strip()]
    except OSError:
        return []


print(f"## Newton on the device against all-core CPU Newton ({device})\n")
print("Made by the device-Newton stage of `benches/gpu-run.sh` (whole-process wall time per run; the")
print("same networks on both backends).\n")
print("| realizations | factor | CPU s | GPU s | CPU /s | GPU /s | GPU / CPU | usable CPU, GPU | largest D_far difference |")
print("|---:|---|---:|---:|---:|---:|---:|---|---:|")
for n, gname in sorted({(k[1], k[0]) for k in times if k[0] in ("gpu", "gpu-band")}):
    c, g = records("cpu", n), records(gname, n)
    tc, tg = times.get(("cpu", n), (1, float("nan"))), times.get((gname, n), (1, float("nan")))
    worst = 0.0
    for a, b in zip(c, g):
        worst = max(worst, abs(a["d_far"] - b["d_far"]) / max(abs(a["d_far"]), 1e-4))
    rc, rg = len(c) / tc[1] if c else 0, len(g) / tg[1] if g else 0
    ratio = rg / rc if rc else float("nan")
    uc = sum(r.get("usable", False) for r in c)
    ug = sum(r.get("usable", False) for r in g)
    gb = {r.get("backend") for r in g}
    factor = "band" if gname == "gpu-band" else "sparse"
    print(f"| {n} | {factor} | {tc[1]:.1f} (exit {tc[0]}) | {tg[1]:.1f} (exit {tg[0]}) | {rc:.2f} | {rg:.2f} | {ratio:.2f} | {uc}, {ug} (backends {','.join(sorted(gb))}) | {worst:.1e} |")

def run_of(be, n):
    """A device run's wall time (exit code, seconds), realizations per second and largest D_far
    difference to the CPU run of the same networks."""
    v, c = records(be, n), records("cpu", n)
    tv = times[(be, n)]
    rv = len(v) / tv[1] if v and tv[1] > 0 else 0
    worst = max((abs(a["d_far"] - b["d_far"]) / max(abs(a["d_far"]), 1e-4) for a, b in zip(c, v)), default=float("nan"))
    return tv, rv, worst


def occupancy(be, n):
    """The device's occupancy from the run's stderr line ("slots busy X %"), or "?"."""
    try:
        for line in open(f"{d}/{be}-{n}.err"):
            if "slots busy" in line:
                return line.split("slots busy")[1].split("%")[0].strip() + " %"
    except OSError:
        pass
    return "?"


refill = sorted(k for k in times if k[0] in ("gpu-refill", "gpu-norefill"))
if refill:
    print("\nRefill (the sparse factor, a quarter of the realizations in slots at once): each slot")
    print("taking the next realization as its own finishes, against batches one after another:\n")
    print("| run | realizations | GPU s | GPU /s | occupancy | largest D_far difference to CPU |")
    print("|---|---:|---:|---:|---:|---:|")
    for be, n in refill:
        tv, rv, worst = run_of(be, n)
        print(f"| {be[4:]} | {n} | {tv[1]:.1f} (exit {tv[0]}) | {rv:.2f} | {occupancy(be, n)} | {worst:.1e} |")

variants = sorted(k for k in times if k[0].startswith("gpu-kb"))
if variants:
    print("\nThe band factorisation's panel (`FIBERNET_GPU_PANEL_KB`; the default is 24 KiB, 0 is the")
    print("column path), against the band's default run and CPU Newton of the same networks:\n")
    print("| panel | realizations | GPU s | GPU /s | against the 24 KiB default | largest D_far difference to CPU |")
    print("|---|---:|---:|---:|---:|---:|")
    for be, n in variants:
        tv, rv, worst = run_of(be, n)
        tg = times.get(("gpu-band", n), (1, float("nan")))
        rg = len(records("gpu-band", n)) / tg[1] if tg[1] == tg[1] and tg[1] > 0 else float("nan")
        print(f"| {be[6:]} KiB | {n} | {tv[1]:.1f} (exit {tv[0]}) | {rv:.2f} | {rv / rg if rg == rg and rg else float('nan'):.2f} | {worst:.1e} |")

wide = sorted(k for k in times if k[0] == "gpu-wide")
if wide:
    ncpu = max((k[1] for k in times if k[0] == "cpu"), default=None)
    tc = times.get(("cpu", ncpu), (1, float("nan")))
    rc = len(records("cpu", ncpu)) / tc[1] if ncpu and tc[1] > 0 else float("nan")
    print("\nResidency (the sparse factor, all the realizations in one batch): the rate against the")
    print(f"sparse run at the largest CPU batch and against CPU Newton there ({ncpu} realizations):\n")
    print("| realizations | GPU s | GPU /s | against the sparse run at the largest CPU batch | GPU / CPU | occupancy |")
    print("|---:|---:|---:|---:|---:|---:|")
    for be, n in wide:
        tv = times[(be, n)]
        v = records(be, n)
        rv = len(v) / tv[1] if v and tv[1] > 0 else 0
        tg = times.get(("gpu", ncpu), (1, float("nan")))
        rg = len(records("gpu", ncpu)) / tg[1] if ncpu and tg[1] > 0 else float("nan")
        print(f"| {n} | {tv[1]:.1f} (exit {tv[0]}) | {rv:.2f} | {rv / rg if rg == rg and rg else float('nan'):.2f} | {rv / rc if rc == rc and rc else float('nan'):.2f} | {occupancy(be, n)} |")
