#!/usr/bin/env bash
# One short loan of a GPU machine, turned into numbers: device facts, the GPU tests and the
# GPU-session benchmark, in under 8 minutes, all written to the directory given as argument.
#
#   benches/gpu-kit.sh            # here, with network: builds gpu-kit/ (binary + GPU tests)
#   benches/gpu-run.sh OUT        # there, no network: uses gpu-kit/ (or builds with --offline
#                                 # when cargo and vendored crates are present)
#
# OUT/ receives device.txt, gpu-tests.txt, bench/ (speed-vs-error.json/.csv, pareto-W.svg|png,
# README.md with the batch-size and roofline tables) and SUMMARY.md. Each stage has its own time
# limit so that a slow stage cannot starve the next; a failed stage is reported, not fatal. The
# GPU-session benchmark rewrites its report after every measurement, so a run cut off by its
# limit still leaves everything it measured.
set -u
out=${1:?usage: benches/gpu-run.sh OUT}
cd "$(dirname "$0")/.."
mkdir -p "$out"
export WGPU_BACKEND=${WGPU_BACKEND:-vulkan}
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
export FIBERNET_REQUIRE_GPU=1
kit=${FIBERNET_KIT:-gpu-kit}
start=$(date +%s)
stamp() { echo "[$(($(date +%s) - start)) s] $*" | tee -a "$out/SUMMARY.md"; }

echo "# GPU run $(date -u +%Y-%m-%dT%H:%MZ)" > "$out/SUMMARY.md"
if [ -x "$kit/fibernet" ]; then
    bin="$kit/fibernet"
    tests=("$kit"/tests/*)
    stamp "using the kit of commit $(cat "$kit/commit.txt" 2>/dev/null || echo unknown)"
else
    stamp "no kit: building offline"
    timeout 300 cargo build --release --offline >"$out/build.txt" 2>&1 || { stamp "build failed (see build.txt)"; exit 1; }
    bin=target/release/fibernet
    mapfile -t tests < <(cargo test --release --offline --no-run --message-format=json \
        --test gpu_kernels --test gpu_shaders --test gpu_solve 2>/dev/null |
        python3 -c 'import json,sys
for l in sys.stdin:
    m=json.loads(l)
    if m.get("reason")=="compiler-artifact" and m.get("executable") and m["target"]["kind"]==["test"]: print(m["executable"])')
fi

{
    date -u
    uname -a
    nvidia-smi -L 2>&1
    nvidia-smi --query-gpu=name,memory.total,clocks.max.sm,clocks.max.memory --format=csv 2>&1
    nproc
} >"$out/device.txt"
stamp "device: $(nvidia-smi -L 2>/dev/null | head -1)"

: >"$out/gpu-tests.txt"
for t in "${tests[@]}"; do
    timeout 120 "$t" >>"$out/gpu-tests.txt" 2>&1
    rc=$?
    if [ "$rc" = 0 ]; then
        stamp "tests $(basename "$t"): ok"
    else
        stamp "tests $(basename "$t"): FAILED (exit $rc; see gpu-tests.txt)"
    fi
done

# The CPU side at 2 threads: the ratios against "2 CPU cores" are measured in this same run.
# FIBERNET_GPU_RUN_SMOKE=1 runs the quick plan instead (to try the script on a software adapter).
plan=(--gpu-session --backends both)
[ "${FIBERNET_GPU_RUN_SMOKE:-0}" = 1 ] && plan=(--quick --backends gpu)
RAYON_NUM_THREADS=2 timeout 330 "$bin" bench "${plan[@]}" --out "$out/bench" >"$out/bench.txt" 2>&1
rc=$?
if [ "$rc" = 0 ]; then
    stamp "bench: ok"
else
    stamp "bench: FAILED or timed out (exit $rc; see bench.txt)"
fi
[ -f "$out/bench/README.md" ] && cat "$out/bench/README.md" >>"$out/SUMMARY.md"
stamp "done"
