#!/usr/bin/env bash
# One short loan of a GPU machine, turned into numbers in at most 8 minutes: the device and its
# limits, the GPU tests, the per-realization sparse factorisation on W (batches of 256 to 4,096)
# against the machine's CPU factorisation, Newton on the device against the machine's all-core CPU Newton on W
# (batches of 64, 256, 1,024), then `fibernet bench --gpu-session` (W with the hybrid and with f64
# FIRE/CG at two tolerances, the machine's own all-core CPU Newton as the baseline and the
# conventional approach, errors against the quasi-static Newton reference computed on that
# machine's CPU, batch sizes 256, 1024, 4096).
#
#   benches/gpu-kit.sh             # here, with network: builds gpu-kit/ (binary + GPU tests)
#   benches/gpu-run.sh [OUT]       # there, no network: uses gpu-kit/ (or builds with --offline
#                                  # when cargo and vendored crates are present)
#   FIBERNET_GPU_RUN_SMALL=1 benches/gpu-run.sh OUT   # the small plan (a software adapter:
#                                  # lavapipe runs the whole kit in about 5 minutes)
#
# OUT (default results/gpu/<device name>) receives device.txt, gpu-tests.txt, bench/
# (speed-vs-error.json/.csv, pareto plot, README.md with the adapter's limits, the batch-size and
# roofline tables) and SUMMARY.md. Each stage has its own time limit so that a slow stage cannot
# starve the next; a failed stage is reported, not fatal. The benchmark rewrites its report after
# every measurement and starts none after its deadline, so a cut run keeps what it measured.
set -u
cd "$(dirname "$0")/.."
export WGPU_BACKEND=${WGPU_BACKEND:-vulkan}
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
export FIBERNET_REQUIRE_GPU=1
small=${FIBERNET_GPU_RUN_SMALL:-0}
device=$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -1)
[ -n "$device" ] || device=$([ "$small" = 1 ] && echo lavapipe || echo unknown-gpu)
out=${1:-results/gpu/$(echo "$device" | tr ' /' '--')}
mkdir -p "$out"
kit=${FIBERNET_KIT:-gpu-kit}
start=$(date +%s)
stamp() { echo "[$(($(date +%s) - start)) s] $*" | tee -a "$out/SUMMARY.md"; }

{
    echo "# GPU run $(date -u +%Y-%m-%dT%H:%MZ) on $device"
    echo
    echo "Made by \`FIBERNET_GPU_RUN_SMALL=$small benches/gpu-run.sh $out\`."
    echo
} > "$out/SUMMARY.md"
if [ -x "$kit/fibernet" ]; then
    bin="$kit/fibernet"
    sparse="$kit/sparse_factor"
    counts="$kit/device_newton"
    tests=("$kit"/tests/*)
    stamp "using the kit of commit $(tr "\n" " " < "$kit/commit.txt" 2>/dev/null || echo unknown)"
else
    stamp "no kit: building offline"
    timeout 300 cargo build --release --offline >"$out/build.txt" 2>&1 || { stamp "build failed (see build.txt)"; exit 1; }
    bin=target/release/fibernet
    timeout 120 cargo build --release --offline --example sparse_factor --example device_newton >>"$out/build.txt" 2>&1
    sparse=target/release/examples/sparse_factor
    counts=target/release/examples/device_newton
    mapfile -t tests < <(cargo test --release --offline --no-run --message-format=json \
        --test gpu_kernels --test gpu_shaders --test gpu_solve --test gpu_hybrid --test gpu_refill --test gpu_band --test gpu_newton --test gpu_sparse 2>/dev/null |
        python3 -c 'import json,sys
for l in sys.stdin:
    m=json.loads(l)
    if m.get("reason")=="compiler-artifact" and m.get("executable") and m["target"]["kind"]==["test"]: print(m["executable"])')
fi

{
    date -u
    uname -a
    nvidia-smi -L 2>&1
    nvidia-smi --query-gpu=name,memory.total,clocks.max.sm,clocks.max.memory,driver_version --format=csv 2>&1
    echo "cpu cores: $(nproc)"
    vulkaninfo --summary 2>&1 | head -40
} >"$out/device.txt"
stamp "device: $device, $(nproc) CPU cores"

: >"$out/gpu-tests.txt"
for t in "${tests[@]}"; do
    # 90 s a suite on a GPU; 180 s on a software adapter (gpu_newton took 84 s on lavapipe).
    timeout "$([ "$small" = 1 ] && echo 180 || echo 90)" "$t" >>"$out/gpu-tests.txt" 2>&1
    rc=$?
    if [ "$rc" = 0 ]; then
        stamp "tests $(basename "$t"): ok"
    else
        stamp "tests $(basename "$t"): FAILED (exit $rc; see gpu-tests.txt)"
    fi
done

# The device's per-realization sparse factorisation (gpu::sparse, not yet the device Newton's) on
# W at batch sizes 256 to 4,096 against this machine's CPU factorisation of the same matrices
# (a batch over the adapter's binding limit is reported and skipped).
if [ "$small" = 1 ]; then sf_sizes=(4 16); else sf_sizes=(256 1024 2048 4096); fi
timeout 60 "$sparse" "${sf_sizes[@]}" >"$out/sparse-factor.md" 2>"$out/sparse-factor.err"
rc=$?
stamp "sparse factorisation: exit $rc"
[ "$rc" = 0 ] && cat "$out/sparse-factor.md" >>"$out/SUMMARY.md"

# The device Newton's counts on W, 32 realizations in one batch (small plan: 8 of R2 = 10): its
# iterations against CPU Newton's, factorisation attempts, the device's share of the
# evaluations, and the host's CPU time, per realization for the workers and per request for the
# thread that runs the rounds (examples/device_newton.rs).
if [ "$small" = 1 ]; then dc_args=(10 8 2 sparse); else dc_args=(25 32 20 sparse); fi
timeout 90 "$counts" "${dc_args[@]}" >"$out/device-newton-counts.md" 2>"$out/device-newton-counts.err"
rc=$?
stamp "device Newton counts: exit $rc"
[ "$rc" = 0 ] && cat "$out/device-newton-counts.md" >>"$out/SUMMARY.md"

# Newton on the device against this machine's all-core CPU Newton on W, at batch sizes 64 to
# 1,024 (small plan: 4 and 8 realizations of R2 = 10); each pair on the same networks, with the
# records' D_far compared (benches/device-newton.py writes device-newton.md).
if [ "$small" = 1 ]; then dn_sizes=(4 8); dn_scene=(--r2 10 --r1 4 --nd 2); else dn_sizes=(64 256 1024); dn_scene=(--nd 20); fi
# A fresh folder: times.txt is appended to, and a rerun must not mix in an earlier run's rows.
rm -rf "$out/device-newton"
mkdir -p "$out/device-newton"
# dn_run NAME N SLOTS LIMIT_S BACKEND [FLAG...]: one timed device-Newton run of N realizations
# through SLOTS device slots (more fibernet flags after) into device-newton/NAME-N.jsonl, its
# wall time appended to times.txt.
dn_run() {
    local name=$1 n=$2 slots=$3 limit=$4 be=$5 s0 rc ms
    shift 5
    s0=$(date +%s%N)
    timeout "$limit" "$bin" run --backend "$be" --method newton "${dn_scene[@]}" --count "$n" --gpu-slots "$slots" "$@" \
        >"$out/device-newton/$name-$n.jsonl" 2>"$out/device-newton/$name-$n.err"
    rc=$?
    ms=$((($(date +%s%N) - s0) / 1000000))
    echo "$name $n $rc $((ms / 1000)).$(printf %03d $((ms % 1000)))" >>"$out/device-newton/times.txt"
    stamp "device Newton: $name, $n realizations, exit $rc"
}
for n in "${dn_sizes[@]}"; do
    for be in cpu gpu; do dn_run $be "$n" "$n" 150 $be; done
    dn_run gpu-band "$n" "$n" 150 gpu --gpu-factor band
done
# Refill at the middle batch size: a quarter of the realizations in slots at once, refilled as
# they finish, against batches of that many one after another (the sparse factor).
m=${dn_sizes[1]}
dn_run gpu-refill "$m" $((m / 4)) 150 gpu
dn_run gpu-norefill "$m" $((m / 4)) 150 gpu --gpu-no-refill
# The band factorisation's panel, at the middle batch size: the column path (0 KiB) and a
# 40 KiB panel beside the default 24 KiB (gpu::band::PANEL_BYTES_MAX).
for kb in 0 40; do
    FIBERNET_GPU_PANEL_KB=$kb dn_run gpu-kb$kb "$m" "$m" 90 gpu --gpu-factor band
done
# Residency: 2,048 W realizations in one batch (3.6 GB of slots at 1.76 MB, under the 4 GiB
# binding that holds 2,437), 15.5 workgroups an SM on 132 SMs where 1,024 give 7.8: whether the
# rate keeps growing with the realizations in flight, as the model assumes up to the binding's
# slots (results/gpu/README.md), or the SMs no longer hold them all. Sparse factor only; its
# rate is set against the largest CPU run's. Not in the small plan.
[ "$small" = 1 ] || dn_run gpu-wide 2048 2048 150 gpu
python3 benches/device-newton.py "$out/device-newton" "$device" >"$out/device-newton.md" 2>&1 &&
    cat "$out/device-newton.md" >>"$out/SUMMARY.md"
# All of the machine's cores: the CPU baseline is this machine's own Newton throughput.
plan=(--gpu-session --backends gpu)
[ "$small" = 1 ] && plan+=(--small)
# 240 s on a GPU; the small plan on a software adapter gets 480 s (lavapipe on a 2-core machine
# needed more than 240 s for it on 2026-12-22).
timeout "$([ "$small" = 1 ] && echo 480 || echo 240)" "$bin" bench "${plan[@]}" --out "$out/bench" >"$out/bench.txt" 2>&1
rc=$?
if [ "$rc" = 0 ]; then
    stamp "bench: ok"
else
    stamp "bench: FAILED or timed out (exit $rc; see bench.txt)"
fi
[ -f "$out/bench/README.md" ] && cat "$out/bench/README.md" >>"$out/SUMMARY.md"
stamp "done"
