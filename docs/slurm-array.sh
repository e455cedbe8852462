#!/usr/bin/env bash
# Run one fibernet sweep as a Slurm job array: task i of N runs the deterministic shard i/N
# (`fibernet sweep --shard i/N`) into OUT/shard-i; a merge job, started when every task has
# ended, checks that every shard is complete and merges them into OUT/merged.
#
#   bash docs/slurm-array.sh [OPTIONS] SCENE.json OUT [-- SWEEP FLAGS]    submits array and merge
#   sbatch docs/slurm-array.sh [OPTIONS] SCENE.json OUT [-- SWEEP FLAGS]  the same, from a small job
#   sbatch --array=0-15 docs/slurm-array.sh --shards 16 SCENE.json OUT    your own array: each task
#                                            runs its shard, the first to start submits the merge
#
# Options (the environment variable in brackets is read when the flag is absent):
#   --shards N      [FIBERNET_SHARDS, 16] N of --shard i/N; it fixes which realizations a task runs
#   --tasks LIST    [FIBERNET_TASKS, 0-(N-1)] the shards to submit, e.g. 3 or 3,7 to resubmit those
#   --cpus C        [FIBERNET_CPUS, 8, at most the largest node's] CPUs (sweep threads) per task
#   --time T        [FIBERNET_TIME, 04:00:00] time limit per task
#   --mem M         [FIBERNET_MEM] memory per task
#   --partition P   [FIBERNET_PARTITION]      --account A   [FIBERNET_ACCOUNT]
#   --fibernet BIN  [FIBERNET, fibernet]      the binary, found on PATH when submitting
# Every job is submitted with these options, whatever started the script; the submissions see none
# of the caller's SBATCH_* variables except account, partition, QoS, reservation, clusters and
# wckey (so SBATCH_ARRAY_INX, say, cannot turn the merge into an array), nor SLURM_* job variables.
#
# What happens when a task fails: each task is resumable; a requeued or resubmitted task skips
# the realizations already in OUT/shard-i/records.jsonl. The merge runs after every task has
# ended (dependency afterany), whatever their outcome: it checks each task of its submission
# (OUT/.slurm/RUN/task-i says submitted, running or its exit code) and each shard folder
# (`fibernet check-folder --complete`), and if one is missing, failed or incomplete it merges
# nothing, names the shards, prints the command that resubmits only them, and fails. Otherwise
# it merges into a fresh folder OUT/merged.RUN and points the symlink OUT/merged at it (an atomic
# rename), so a rerun or a grown sample replaces the merge, and OUT/merged is never half written.
# Logs: OUT/logs/task-i-JOB.out and OUT/logs/merge-JOB.out.
#
#SBATCH --job-name=fibernet-submit
#SBATCH --cpus-per-task=1
#SBATCH --time=00:10:00
set -euo pipefail

die() { echo "slurm-array.sh: $*" >&2; exit 2; }
usage="usage: [bash|sbatch] docs/slurm-array.sh [OPTIONS] SCENE.json OUT [-- SWEEP FLAGS] (see the file's header)"

SHARDS=${FIBERNET_SHARDS:-16}
TASKS=${FIBERNET_TASKS:-}
CPUS=${FIBERNET_CPUS:-}
TIME=${FIBERNET_TIME:-04:00:00}
MEM=${FIBERNET_MEM:-}
PARTITION=${FIBERNET_PARTITION:-}
ACCOUNT=${FIBERNET_ACCOUNT:-}
FIBERNET=${FIBERNET:-fibernet}
ROLE=""
RUN=""
POS=()
SWEEP=()
while (($#)); do
  case $1 in
    --shards) SHARDS=${2:?$usage}; shift 2 ;;
    --tasks) TASKS=${2:?$usage}; shift 2 ;;
    --cpus) CPUS=${2:?$usage}; shift 2 ;;
    --time) TIME=${2:?$usage}; shift 2 ;;
    --mem) MEM=${2:?$usage}; shift 2 ;;
    --partition) PARTITION=${2:?$usage}; shift 2 ;;
    --account) ACCOUNT=${2:?$usage}; shift 2 ;;
    --fibernet) FIBERNET=${2:?$usage}; shift 2 ;;
    --role) ROLE=${2:?$usage}; shift 2 ;; # task or merge: how the script submits itself
    --run) RUN=${2:?$usage}; shift 2 ;;
    --) shift; SWEEP=("$@"); break ;;
    -h|--help) sed -n '2,/^#SBATCH/p' "$0" | grep -v '^#SBATCH' | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) die "unknown option $1; $usage" ;;
    *) POS+=("$1"); shift ;;
  esac
done
((${#POS[@]} == 2)) || die "$usage"
SCENE=${POS[0]}
OUT=${POS[1]}
[[ $SHARDS =~ ^[1-9][0-9]*$ ]] || die "--shards $SHARDS: expected a positive number"
META="$OUT/.slurm"

# The shard numbers of a task list such as 0-3,7 (a %throttle suffix is allowed).
expand() {
  local part a b i
  for part in ${1//,/ }; do
    part=${part%%%*}
    if [[ $part =~ ^([0-9]+)-([0-9]+)$ ]]; then a=${BASH_REMATCH[1]}; b=${BASH_REMATCH[2]}
    elif [[ $part =~ ^([0-9]+)$ ]]; then a=$part; b=$part
    else die "--tasks $1: expected shard numbers such as 0-15 or 3,7"; fi
    for ((i = a; i <= b; i++)); do echo "$i"; done
  done
}

# sbatch without the caller's job-shaping SBATCH_* variables and without SLURM_* job variables.
submit() {
  local keep='^SBATCH_(ACCOUNT|PARTITION|QOS|RESERVATION|CLUSTERS|WCKEY)$' v drop=()
  for v in $(compgen -e); do
    if [[ $v == SBATCH_* && ! $v =~ $keep ]] || [[ $v == SLURM_* && $v != SLURM_CONF ]]; then
      drop+=(-u "$v")
    fi
  done
  env "${drop[@]}" sbatch --parsable "$@"
}

# Options every job gets.
common() {
  [[ -n $PARTITION ]] && echo "--partition=$PARTITION"
  [[ -n $ACCOUNT ]] && echo "--account=$ACCOUNT"
  return 0
}

# Submits the merge of run $RUN after job $1 (all its tasks) has ended.
submit_merge() {
  local opts
  mapfile -t opts < <(common)
  submit --job-name=fibernet-merge --dependency="afterany:$1" --cpus-per-task=1 \
    --time=01:00:00 --output="$OUT/logs/merge-%j.out" "${opts[@]}" \
    "$SELF" --role merge --run "$RUN" --shards "$SHARDS" --fibernet "$FIBERNET" "$SCENE" "$OUT"
}

run_task() {
  local i=$SLURM_ARRAY_TASK_ID rc=0
  ((i < SHARDS)) || die "array task $i is not a shard of --shards $SHARDS"
  mkdir -p "$META/$RUN"
  echo "running as job ${SLURM_JOB_ID:-?} on $(hostname)" >"$META/$RUN/task-$i"
  # --quiet: no progress bar in the job log; --no-summary: the merge summarises the whole sweep.
  "$FIBERNET" sweep "$SCENE" --out "$OUT/shard-$i" --shard "$i/$SHARDS" \
    --threads "${SLURM_CPUS_PER_TASK:-1}" --quiet --no-summary "${SWEEP[@]}" || rc=$?
  echo "exit $rc" >"$META/$RUN/task-$i"
  exit "$rc"
}

run_merge() {
  local failed=() f i state report list
  declare -A seen=()
  for f in "$META/$RUN"/task-*; do
    [[ -e $f ]] || continue
    i=${f##*task-}
    state=$(cat "$f")
    case $state in
      "exit 0") continue ;;
      exit*) failed+=("$i: the task failed ($state; log $OUT/logs/task-$i-*.out)") ;;
      submitted) failed+=("$i: the task never ran (cancelled while pending?)") ;;
      *) failed+=("$i: the task did not finish: cancelled, timed out or killed ($state)") ;;
    esac
    seen[$i]=1
  done
  for ((i = 0; i < SHARDS; i++)); do
    if [[ -n ${seen[$i]:-} ]]; then
      continue
    elif [[ ! -d $OUT/shard-$i ]]; then
      failed+=("$i: no folder $OUT/shard-$i")
    elif [[ $(cat "$OUT/shard-$i/shard.txt" 2>/dev/null) != "$i/$SHARDS" ]]; then
      failed+=("$i: $OUT/shard-$i holds shard $(cat "$OUT/shard-$i/shard.txt" 2>/dev/null), not $i/$SHARDS")
    elif ! report=$("$FIBERNET" check-folder "$OUT/shard-$i" --complete 2>&1); then
      failed+=("$i: check-folder: $(echo "$report" | tail -n +2 | tr -s ' \n' ' ')")
    fi
  done
  if ((${#failed[@]})); then
    list=$(printf '%s\n' "${failed[@]}" | cut -d: -f1 | sort -n | paste -sd, -)
    {
      echo "fibernet merge of $OUT: not merging; $OUT/merged is left as it was. Shards:"
      printf '  %s\n' "${failed[@]}"
      echo "resubmit only those (with your resource options): bash docs/slurm-array.sh --shards $SHARDS --tasks $list $SCENE $OUT"
    } >&2
    exit 1
  fi
  local dirs=() new="merged.$RUN" old=""
  for ((i = 0; i < SHARDS; i++)); do dirs+=("$OUT/shard-$i"); done
  rm -rf "${OUT:?}/$new" # a requeued merge starts afresh
  "$FIBERNET" merge "${dirs[@]}" --out "$OUT/$new"
  if [[ -L $OUT/merged ]]; then
    old=$(readlink "$OUT/merged")
  elif [[ -e $OUT/merged ]]; then
    mv "$OUT/merged" "$OUT/merged.before-$RUN"
    echo "moved the earlier $OUT/merged (a folder) to $OUT/merged.before-$RUN"
  fi
  ln -sfn "$new" "$OUT/.merged-$RUN"
  mv -T "$OUT/.merged-$RUN" "$OUT/merged"
  if [[ -n $old && $old != "$new" && $old == merged.* ]]; then rm -rf "${OUT:?}/$old"; fi
  echo "merged $SHARDS shards into $OUT/merged (-> $new)"
}

case $ROLE in
  task) run_task ;;
  merge) run_merge; exit 0 ;;
  "") ;;
  *) die "--role $ROLE: expected task or merge" ;;
esac

if [[ -n ${SLURM_ARRAY_TASK_ID:-} ]]; then
  # Started as a task of the caller's own array: run its shard; the first task to get here
  # submits the merge of the whole array.
  RUN="array-$SLURM_ARRAY_JOB_ID"
  SELF=$(readlink -f "$0")
  SCENE=$(readlink -f "$SCENE")
  OUT=$(readlink -m "$OUT")
  META="$OUT/.slurm"
  mkdir -p "$META/$RUN" "$OUT/logs"
  if mkdir "$META/$RUN/merge" 2>/dev/null; then
    mid=$(submit_merge "$SLURM_ARRAY_JOB_ID") || die "could not submit the merge"
    echo "submitted merge $mid of array $SLURM_ARRAY_JOB_ID"
  fi
  run_task
fi

# Submitting: from a shell, or from the small job that `sbatch docs/slurm-array.sh` started.
command -v sbatch >/dev/null || die "sbatch not found: run this on a Slurm login node"
FIBERNET=$(command -v "$FIBERNET") || die "fibernet binary not found (set --fibernet or FIBERNET)"
[[ -f $SCENE ]] || die "no scene file $SCENE"
SCENE=$(readlink -f "$SCENE")
OUT=$(readlink -m "$OUT")
META="$OUT/.slurm"
SELF=$(readlink -f "$0")
TASKS=${TASKS:-0-$((SHARDS - 1))}
list=$(expand "$TASKS") || exit 2
mapfile -t shards <<<"$list"
for i in "${shards[@]}"; do
  ((i < SHARDS)) || die "--tasks $TASKS: shard $i is not below --shards $SHARDS"
done
# A task asking for more CPUs than any node has would pend for ever: refuse (or, for the
# default, ask for the largest node's).
largest=$(sinfo -h -N ${PARTITION:+-p "$PARTITION"} -o %c 2>/dev/null | tr -dc '0-9\n' | sort -n | tail -1)
if [[ -z $CPUS ]]; then
  CPUS=8
  if [[ -n $largest ]] && ((largest < CPUS)); then CPUS=$largest; fi
elif [[ -n $largest ]] && ((CPUS > largest)); then
  die "--cpus $CPUS: the largest node${PARTITION:+ of partition $PARTITION} has $largest CPUs"
fi
[[ $CPUS =~ ^[1-9][0-9]*$ ]] || die "--cpus $CPUS: expected a positive number"
RUN=$(date +%Y%m%d-%H%M%S)-$$
mkdir -p "$META/$RUN" "$OUT/logs"
for i in "${shards[@]}"; do echo submitted >"$META/$RUN/task-$i"; done
mapfile -t opts < <(common)
[[ -n $MEM ]] && opts+=("--mem=$MEM")
jid=$(submit --job-name=fibernet --array="$TASKS" --cpus-per-task="$CPUS" --time="$TIME" \
  --output="$OUT/logs/task-%a-%A.out" "${opts[@]}" \
  "$SELF" --role task --run "$RUN" --shards "$SHARDS" --fibernet "$FIBERNET" "$SCENE" "$OUT" \
  -- "${SWEEP[@]}") || die "sbatch refused the array"
mid=$(submit_merge "$jid") ||
  die "array $jid submitted, but not its merge: run 'bash $SELF --role merge --run $RUN --shards $SHARDS $SCENE $OUT' when it has ended"
echo "submitted array $jid (shards $TASKS of $SHARDS, $CPUS CPUs each) and merge $mid into $OUT/merged (run $RUN; logs in $OUT/logs)"
