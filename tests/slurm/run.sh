#!/usr/bin/env bash
# docs/slurm-array.sh on a real one-node Slurm (Debian's slurm-wlm and munge), started here without
# systemd: munged, slurmctld and slurmd with a slurm.conf written below (the node's CPUs from
# nproc, private sockets, state and ports), stopped on exit. On a small scene it checks:
#   A  `sbatch docs/slurm-array.sh` submits the array and the merge, and the merged summary.json,
#      summary.csv and fits.csv are byte-identical to the unsharded sweep's; --cpus reaches the
#      tasks, and a --cpus above the node's CPUs is refused instead of pending for ever;
#   B  `bash docs/slurm-array.sh` with SBATCH_ARRAY_INX, SBATCH_CONSTRAINT and FIBERNET_CPUS set and
#      OUT/merged already there: the CPUs come from the environment, the merge is one job (not an
#      array), and it replaces OUT/merged with an identical merge;
#   C  the caller's own array (`sbatch --array=0-3 docs/slurm-array.sh --shards 4`): one merge;
#   D  a task requeued while it runs (killed mid-sweep, rerun): its shard holds every realization
#      once and the merge is identical again;
#   E  a task cancelled while pending and a task that fails: the merge runs, names both, merges
#      nothing and fails; OUT/merged stays the last good merge;
#   F  the failed shard repaired (`check-folder --repair`) and the cancelled task resubmitted
#      alone (--tasks 2, N from --shards): the merge is identical again.
# Needs root (apt-get, daemons). Run by .ci/run; alone: bash tests/slurm/run.sh. KEEP=1 keeps the
# work folder.
set -euo pipefail
cd "$(dirname "$0")/../.."
REPO=$PWD
T0=$SECONDS

((EUID == 0)) || { echo "tests/slurm/run.sh: needs root (it installs Slurm and starts its daemons)" >&2; exit 2; }
export DEBIAN_FRONTEND=noninteractive
if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
  apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null ||
    { apt-get update -qq && apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null; }
fi
FIBERNET=${FIBERNET:-$REPO/target/release/fibernet}
[[ -x $FIBERNET ]] || cargo build --release --quiet
export FIBERNET PATH="$(dirname "$FIBERNET"):$PATH"

W=$(mktemp -d /tmp/fibernet-slurm.XXXXXX)
chmod 755 "$W"
export SLURM_CONF=$W/slurm.conf
stop() {
  local rc=$?
  for p in slurmd slurmctld; do
    [[ -f $W/$p.pid ]] && kill "$(cat "$W/$p.pid")" 2>/dev/null || true
  done
  [[ -f $W/munge/pid ]] && kill "$(cat "$W/munge/pid")" 2>/dev/null || true
  sleep 1
  if ((rc != 0)); then
    echo "--- slurmctld.log (tail)"; tail -n 30 "$W/slurmctld.log" 2>/dev/null || true
    echo "--- slurmd.log (tail)"; tail -n 30 "$W/slurmd.log" 2>/dev/null || true
  fi
  [[ -n ${KEEP:-} ]] && echo "kept $W" || rm -rf "$W"
  echo "slurm test: $([[ $rc == 0 ]] && echo passed || echo FAILED) in $((SECONDS - T0)) s"
}
trap stop EXIT

fail() { echo "FAIL: $*" >&2; exit 1; }
ok() { echo "ok: $*"; }

# munge: a fresh key, a private socket.
mkdir -p "$W/munge" "$W/key" "$W/state" "$W/spool"
chmod 700 "$W/key"
dd if=/dev/urandom of="$W/key/munge.key" bs=1024 count=1 status=none
chmod 400 "$W/key/munge.key"
munged --force --socket="$W/munge/sock" --key-file="$W/key/munge.key" \
  --log-file="$W/munge/log" --pid-file="$W/munge/pid" --seed-file="$W/munge/seed"

HOST=$(hostname -s)
PORT=$((20000 + RANDOM % 20000))
cat >"$SLURM_CONF" <<EOF
ClusterName=fibernet-ci
SlurmctldHost=$HOST(127.0.0.1)
SlurmctldPort=$PORT
SlurmdPort=$((PORT + 1))
AuthType=auth/munge
AuthInfo=socket=$W/munge/sock
CredType=cred/munge
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$W/state
SlurmdSpoolDir=$W/spool
SlurmctldPidFile=$W/slurmctld.pid
SlurmdPidFile=$W/slurmd.pid
SlurmctldLogFile=$W/slurmctld.log
SlurmdLogFile=$W/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
MpiDefault=none
ReturnToService=2
MinJobAge=3600
KillWait=5
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=ci Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
slurmctld
slurmd -N "$HOST"
for ((k = 0; k < 60; k++)); do
  [[ $(sinfo -h -o %T 2>/dev/null) == idle ]] && break
  sleep 0.5
done
[[ $(sinfo -h -o %T) == idle ]] || fail "the node did not come up: $(sinfo 2>&1)"
ok "one-node Slurm up ($(nproc) CPUs) after $((SECONDS - T0)) s"

# Waits until the queue is empty (at most $1 seconds); requeued tasks are started at once.
drain() {
  local end=$((SECONDS + $1)) j
  while [[ -n $(squeue -h -o %i) ]]; do
    ((SECONDS < end)) || { squeue; fail "jobs still queued after $1 s"; }
    for j in $(squeue -h -t PD -o '%i %r' | awk '$2 == "BeginTime" {print $1}'); do
      scontrol update jobid="$j" StartTime=now 2>/dev/null || true
    done
    sleep 0.5
  done
}
job() { scontrol show job "$1"; }
same_as_reference() {
  local f
  for f in summary.json summary.csv fits.csv; do
    cmp -s "$W/ref/$f" "$1/merged/$f" || fail "$1/merged/$f differs from the unsharded sweep's"
  done
}
# The job ids "submitted array J ... and merge M" from a submission's output ($1).
ids() { sed -n 's/.*submitted array \([0-9]*\) .* merge \([0-9]*\) .*/\1 \2/p' <<<"$1"; }

SCRIPT=$REPO/docs/slurm-array.sh
SCENE=$W/scene.json
echo '{"p": [0.6, 1.0], "nd": [1, 2], "sizes": [[3.0, 6.0]], "placements": 2, "annuli": 3}' >"$SCENE"
"$FIBERNET" sweep "$SCENE" --out "$W/ref" --quiet 2>/dev/null
cd "$W"

# --- A: started by sbatch.
O=$W/a
sub=$(sbatch --parsable --output="$W/submit-%j.out" "$SCRIPT" --shards 4 --cpus 1 "$SCENE" "$O")
drain 90
out=$(cat "$W/submit-$sub.out")
read -r jid mid <<<"$(ids "$out")"
[[ -n $mid ]] || fail "A: the submitting job did not submit array and merge: $out"
job "$mid" | grep -q "JobState=COMPLETED" || fail "A: merge $mid: $(job "$mid" | head -3)"
same_as_reference "$O"
job "${jid}_0" | grep -q "CPUs/Task=1 " || fail "A: --cpus 1 did not reach the tasks"
ok "A: sbatch docs/slurm-array.sh: array $jid and merge $mid, merged summary identical"
if err=$(bash "$SCRIPT" --shards 4 --cpus 999 "$SCENE" "$W/too-big" 2>&1); then
  fail "A: --cpus 999 was accepted: $err"
fi
[[ $err == *"--cpus 999"*"has $(nproc) CPUs"* ]] || fail "A: unclear refusal: $err"
ok "A: --cpus above the node's CPUs refused: $err"

# --- B: bash, with SBATCH_* and FIBERNET_CPUS in the environment, OUT/merged there. Both
# variables change a plain submission here, so the checks below can fail.
SBATCH_CONSTRAINT=no-such-feature sbatch --wrap true >/dev/null 2>&1 && fail "B: SBATCH_CONSTRAINT ignored"
probe=$(SBATCH_ARRAY_INX=0-1 sbatch --parsable --hold --wrap true)
job "$probe" | grep -q "ArrayJobId" || fail "B: SBATCH_ARRAY_INX ignored"
scancel "$probe"
before=$(readlink "$O/merged")
out=$(SBATCH_ARRAY_INX=0-3 SBATCH_CONSTRAINT=no-such-feature FIBERNET_CPUS=2 bash "$SCRIPT" --shards 4 "$SCENE" "$O")
read -r jid mid <<<"$(ids "$out")"
drain 90
job "$mid" | grep -q "ArrayJobId" && fail "B: the merge became an array: $(job "$mid" | head -2)"
job "$mid" | grep -q "JobState=COMPLETED" || fail "B: merge $mid: $(job "$mid" | head -3)"
job "${jid}_3" | grep -q "CPUs/Task=2 " || fail "B: FIBERNET_CPUS=2 did not reach the tasks"
[[ $(readlink "$O/merged") != "$before" && ! -e $O/$before ]] || fail "B: OUT/merged not replaced"
same_as_reference "$O"
ok "B: bash with SBATCH_ARRAY_INX and SBATCH_CONSTRAINT set, OUT/merged there: one merge job, merged replaced, identical"

# --- C: the caller's own array.
O=$W/c
jid=$(sbatch --parsable --array=0-3 --output="$W/own-%A_%a.out" "$SCRIPT" --shards 4 "$SCENE" "$O")
drain 90
merges=$(find "$O/logs" -name "merge-*.out" | wc -l)
((merges == 1)) || fail "C: $merges merges for array $jid"
same_as_reference "$O"
ok "C: sbatch --array=0-3 docs/slurm-array.sh --shards 4: one merge, identical"

# --- D: a task requeued while it runs. A larger scene, so that a task runs for a while.
S2=$W/scene2.json
echo '{"p": [0.6, 1.0], "nd": [1, 2], "sizes": [[4.0, 8.0]], "placements": 5, "annuli": 4}' >"$S2"
"$FIBERNET" sweep "$S2" --out "$W/ref2" --quiet 2>/dev/null
O=$W/d
out=$(bash "$SCRIPT" --shards 2 --cpus 1 "$S2" "$O")
read -r jid mid <<<"$(ids "$out")"
end=$((SECONDS + 60))
until [[ $(cat "$O/shard-0/records.jsonl" 2>/dev/null | wc -l) -ge 2 ]]; do
  ((SECONDS < end)) || fail "D: task 0 wrote no records"
  sleep 0.05
done
scontrol requeue "${jid}_0"
drain 120
job "${jid}_0" | grep -q "Restarts=1" || fail "D: task 0 was not requeued: $(job "${jid}_0" | grep -E 'Restarts|JobState')"
"$FIBERNET" check-folder "$O/shard-0" --complete >/dev/null || fail "D: shard 0: $("$FIBERNET" check-folder "$O/shard-0" --complete)"
grep -q "is gone (pid .*taking the folder over" "$O"/logs/task-0-*.out ||
  fail "D: the rerun did not take over the killed task's lock: $(cat "$O"/logs/task-0-*.out)"
job "$mid" | grep -q "JobState=COMPLETED" || fail "D: merge $mid: $(job "$mid" | head -3)"
for f in summary.json summary.csv fits.csv; do
  cmp -s "$W/ref2/$f" "$O/merged/$f" || fail "D: merged $f differs from the unsharded sweep's"
done
ok "D: task 0 requeued mid-sweep: its lock taken over, every realization once, merge identical"

# --- E: a task cancelled while pending and a task that fails.
O=$W/a
good=$(readlink "$O/merged")
blocker=$(sbatch --parsable --cpus-per-task="$(nproc)" --output=/dev/null --wrap "sleep 120")
until [[ $(squeue -h -j "$blocker" -o %T) == RUNNING ]]; do sleep 0.2; done
echo '{"spliced": ' >>"$O/shard-3/records.jsonl"
printf '%s\n' '{"not a record": true}' >>"$O/shard-3/records.jsonl"
out=$(bash "$SCRIPT" --shards 4 --cpus 1 "$SCENE" "$O")
read -r jid mid <<<"$(ids "$out")"
scancel "${jid}_2"
scancel "$blocker"
drain 90
log=$(cat "$O/logs/merge-$mid.out")
job "$mid" | grep -q "JobState=FAILED" || fail "E: merge $mid did not fail: $(job "$mid" | head -3)"
[[ $log == *"not merging"* && $log == *"  2: the task never ran"* && $log == *"  3: the task failed (exit 2"* ]] ||
  fail "E: the merge's message does not name shards 2 and 3: $log"
[[ $log == *"--tasks 2,3 "* ]] || fail "E: no resubmission command: $log"
[[ $(readlink "$O/merged") == "$good" ]] || fail "E: OUT/merged changed"
same_as_reference "$O"
ok "E: cancelled task 2 and failed task 3: the merge failed, saying: $(grep -c . <<<"$log") lines, --tasks 2,3"

# --- F: repair shard 3, resubmit task 2 alone.
"$FIBERNET" check-folder "$O/shard-3" --repair >/dev/null
out=$(bash "$SCRIPT" --shards 4 --tasks 2 --cpus 1 "$SCENE" "$O")
read -r jid mid <<<"$(ids "$out")"
drain 90
job "${jid}_2" | grep -q "JobState=COMPLETED" || fail "F: task 2 alone: $(job "${jid}_2" | head -3)"
job "$mid" | grep -q "JobState=COMPLETED" || fail "F: merge $mid: $(cat "$O/logs/merge-$mid.out")"
[[ $(readlink "$O/merged") != "$good" ]] || fail "F: OUT/merged not replaced"
same_as_reference "$O"
ok "F: shard 3 repaired, task 2 resubmitted alone (shard 2/4): merge identical"
