#!/usr/bin/env bash
# fibernet against LAMMPS (Debian's `lammps` package, serial, conjugate gradient) on the same
# networks, the same energy and the same 10-step contraction protocol, timed in the same run.
#
#   benches/lammps.sh            # convention checks, then the bench -> results/bench/lammps.md
#   benches/lammps.sh --check    # the convention checks only (3 atoms, an R2 = 6 network)
#
# Environment:
#   FIBERNET=path        fibernet binary (default target/release/fibernet)
#   FIBERNET_COMMIT=rev  the commit the binary was built from, for the report (default: HEAD here)
#   LMP=path             LAMMPS binary (default lmp, from `apt-get install lammps`)
#   NETWORKS_DIR=dir     holds hard-dr01-nd10.json and hard-dr01-nd1.json (default tests/data/networks, copies of the independent generator's files)
#   LAMMPS_FTOL=1e-10 LAMMPS_MAXITER=200000 LAMMPS_MAXEVAL=400000   minimize's ftol and caps, per step
#   LAMMPS_TIGHT_FTOL=1e-13   also an untimed LAMMPS run per network at this ftol (off by default),
#                        to see where LAMMPS's D_far goes when it is converged further
#   FIBERNET_SAME_JOB="--no-step-control --stop force:1e-9"   the flags of fibernet's second
#                        timed setting, LAMMPS's job: the plain 10-step protocol (no step
#                        control) and a stop at LAMMPS's force level (ftol 1e-10 absolute bounds
#                        the largest free-node force by 1e-10, 1e-9 of the force scale 0.1);
#                        empty: the defaults only
#   BENCH_NETS="W hard-dr01-nd10 hard-dr01-nd1"   which networks
#   OUT=results/bench/lammps.md  WORK=target/lammps-bench
#
# W is `fibernet export --nd 20` with every other option at its default (R2 = 25, p = 0.55,
# kappa 1e-6, model 1, seed 0, inner 0, placement 0, annulus 0). Each network: fibernet, then LAMMPS,
# then fibernet again, each on one thread (RAYON_NUM_THREADS=1, OMP_NUM_THREADS=1); fibernet
# runs its defaults and the same-job setting each time.
set -euo pipefail
cd "$(dirname "$0")/.."
here=benches/lammps
FIBERNET=${FIBERNET:-target/release/fibernet}
LMP=${LMP:-lmp}
NETWORKS_DIR=${NETWORKS_DIR:-tests/data/networks}
LAMMPS_FTOL=${LAMMPS_FTOL:-1e-10}
LAMMPS_MAXITER=${LAMMPS_MAXITER:-200000}
LAMMPS_MAXEVAL=${LAMMPS_MAXEVAL:-400000}
LAMMPS_TIGHT_FTOL=${LAMMPS_TIGHT_FTOL:-}
FIBERNET_SAME_JOB=${FIBERNET_SAME_JOB-"--no-step-control --stop force:1e-9"}
BENCH_NETS=${BENCH_NETS:-W hard-dr01-nd10 hard-dr01-nd1}
OUT=${OUT:-results/bench/lammps.md}
WORK=${WORK:-target/lammps-bench}

die() { echo "benches/lammps.sh: $*" >&2; exit 1; }
command -v "$LMP" > /dev/null ||
    die "LAMMPS ('$LMP') not found: apt-get install -y --no-install-recommends lammps, or set LMP=path"
[ -x "$FIBERNET" ] || die "fibernet binary '$FIBERNET' not found: cargo build --release, or set FIBERNET=path"
command -v python3 > /dev/null || die "python3 not found"
ncpu=$(getconf _NPROCESSORS_ONLN)
export OMP_NUM_THREADS=1 RAYON_NUM_THREADS=1
FIBERNET=$(realpath "$FIBERNET")
LMP=$(command -v "$LMP")
if [ -e "$WORK" ]; then
    [ -z "$(ls -A "$WORK")" ] || [ -e "$WORK/check.json" ] ||
        die "WORK=$WORK exists and is not an earlier bench folder; give an empty or new one"
    rm -rf "$WORK"
fi
mkdir -p "$WORK"
WORK=$(realpath "$WORK")

echo "== convention checks" >&2
python3 $here/check.py "$LMP" "$FIBERNET" "$WORK/check" > "$WORK/check.json" ||
    die "convention check failed (see above; details in $WORK/check.json)"
[ "${1:-}" = --check ] && exit 0

now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.3f", b - a }'; }
# fib NETWORK OUTFILE [FLAGS...]: one fibernet run, its record plus the whole-process wall time
fib() {
    local t0 t1 net=$1 out=$2
    shift 2
    t0=$(now)
    "$FIBERNET" run --network "$net" "$@" > "$out.rec"
    t1=$(now)
    python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); r["process_s"]=float(sys.argv[2]); print(json.dumps(r))' \
        "$out.rec" "$(elapsed "$t0" "$t1")" > "$out"
}
# both fibernet settings, as run N (1 before LAMMPS, 2 after)
fib_both() {
    fib "$1" "$2/fibernet-$3.json"
    [ -n "$FIBERNET_SAME_JOB" ] || return 0
    # shellcheck disable=SC2086 # the same-job flags are words
    fib "$1" "$2/same-job-$3.json" $FIBERNET_SAME_JOB
}

for name in $BENCH_NETS; do
    d=$WORK/$name
    mkdir -p "$d/lammps"
    if [ "$name" = W ]; then
        net=$d/W.json
        "$FIBERNET" export --nd 20 -o "$net"
        # the reference: the same network through an 8x finer protocol (80 steps)
        python3 -c 'import json,sys; n=json.load(open(sys.argv[1])); n["protocol"]={"steps":80}; json.dump(n,open(sys.argv[2],"w"))' \
            "$net" "$d/W-80steps.json"
    else
        net=$NETWORKS_DIR/$name.json
        [ -r "$net" ] || die "network file $net not found (set NETWORKS_DIR)"
    fi
    python3 $here/fibernet2lammps.py convert "$net" "$d/lammps" --ftol "$LAMMPS_FTOL" \
        --maxiter "$LAMMPS_MAXITER" --maxeval "$LAMMPS_MAXEVAL" > "$d/convert.json"
    echo "== $name: fibernet (defaults, then $FIBERNET_SAME_JOB)" >&2
    fib_both "$net" "$d" 1
    echo "== $name: LAMMPS (ftol $LAMMPS_FTOL, maxiter $LAMMPS_MAXITER per step)" >&2
    t0=$(now)
    (cd "$d/lammps" && "$LMP" -in in.lmp -screen none -log log.lammps) ||
        die "LAMMPS failed on $name (log: $d/lammps/log.lammps)"
    t1=$(now)
    python3 $here/fibernet2lammps.py result "$net" "$d/lammps" |
        python3 -c 'import json,sys; r=json.load(sys.stdin); r["process_s"]=float(sys.argv[1]); print(json.dumps(r))' \
            "$(elapsed "$t0" "$t1")" > "$d/lammps.json"
    echo "== $name: fibernet again" >&2
    fib_both "$net" "$d" 2
    if [ -n "$LAMMPS_TIGHT_FTOL" ]; then
        echo "== $name: LAMMPS at ftol $LAMMPS_TIGHT_FTOL (untimed)" >&2
        mkdir -p "$d/lammps-tight"
        python3 $here/fibernet2lammps.py convert "$net" "$d/lammps-tight" --ftol "$LAMMPS_TIGHT_FTOL" \
            --maxiter $((2 * LAMMPS_MAXITER)) --maxeval $((2 * LAMMPS_MAXEVAL)) > /dev/null
        (cd "$d/lammps-tight" && "$LMP" -in in.lmp -screen none -log log.lammps) ||
            die "LAMMPS failed on $name at ftol $LAMMPS_TIGHT_FTOL (log: $d/lammps-tight/log.lammps)"
        python3 $here/fibernet2lammps.py result "$net" "$d/lammps-tight" > "$d/lammps-tight.json"
    fi
    if [ "$name" = W ]; then
        echo "== W: fibernet on the 80-step protocol (reference)" >&2
        fib "$d/W-80steps.json" "$d/reference.json"
    fi
done

{
    echo "fibernet_bin=$FIBERNET"
    echo "fibernet_sha256=$(sha256sum "$FIBERNET" | cut -d' ' -f1)"
    echo "fibernet_version=$("$FIBERNET" --version)"
    echo "fibernet_commit=${FIBERNET_COMMIT:-$(git rev-parse HEAD) (HEAD of the checkout that ran the bench)}"
    echo "lammps_bin=$LMP"
    echo "lammps_version=$("$LMP" -h | sed -n 's/^Large-scale Atomic\/Molecular Massively Parallel Simulator - //p' | head -1)"
    echo "lammps_package=$(dpkg-query -W -f='${Package} ${Version}' lammps 2>/dev/null || echo 'not a Debian package')"
    echo "cpu=$(sed -n 's/^model name\s*: //p' /proc/cpuinfo | head -1) ($ncpu cores online)"
    echo "date=$(date -u +%Y-%m-%dT%H:%MZ)"
    echo "host_load=$(cut -d' ' -f1-3 /proc/loadavg)"
    echo "command=${BENCH_COMMAND:-FIBERNET=$FIBERNET benches/lammps.sh}"
    echo "ftol=$LAMMPS_FTOL"
    echo "same_job=$FIBERNET_SAME_JOB"
    echo "tight_ftol=$LAMMPS_TIGHT_FTOL"
    echo "settings=LAMMPS_FTOL=$LAMMPS_FTOL LAMMPS_MAXITER=$LAMMPS_MAXITER LAMMPS_MAXEVAL=$LAMMPS_MAXEVAL${LAMMPS_TIGHT_FTOL:+ LAMMPS_TIGHT_FTOL=$LAMMPS_TIGHT_FTOL}"
} > "$WORK/env.txt"
mkdir -p "$(dirname "$OUT")"
python3 $here/report.py "$WORK" $BENCH_NETS > "$OUT"
echo "wrote $OUT" >&2
