#!/usr/bin/env bash
# Run one fibernet sweep as a Slurm job array: task i of N runs the deterministic shard i/N into
# its own folder; a final job (afterok dependency) merges the shards and summarises.
#
#   bash docs/slurm-array.sh scene.json runs/m1   # submits the array (this file) and the merge job
#
# Each task is resumable: if Slurm requeues or you resubmit after a time-out, the same command
# skips the realizations already recorded in runs/m1/shard-<i>/records.jsonl.
#
#SBATCH --job-name=fibernet
#SBATCH --array=0-15
#SBATCH --cpus-per-task=8
#SBATCH --time=04:00:00
#SBATCH --output=fibernet-%A_%a.out
set -euo pipefail

SCENE=${1:?usage: sbatch docs/slurm-array.sh SCENE.json OUTDIR}
OUT=${2:?usage: sbatch docs/slurm-array.sh SCENE.json OUTDIR}
FIBERNET=${FIBERNET:-fibernet}

if [[ -z "${SLURM_ARRAY_TASK_ID:-}" ]]; then
  # Not inside the array: submit it, then the merge.
  jid=$(sbatch --parsable "$0" "$SCENE" "$OUT")
  sbatch --dependency=afterok:"${jid}" --job-name=fibernet-merge --cpus-per-task=2 \
    --wrap "$FIBERNET merge $OUT/shard-* --out $OUT/merged"
  echo "submitted array $jid and its merge into $OUT/merged"
  exit 0
fi

N=${SLURM_ARRAY_TASK_COUNT:-16}
I=${SLURM_ARRAY_TASK_ID}
mkdir -p "$OUT"
# --quiet: no progress bar in the job log; --no-summary: the merge summarises the whole sweep.
"$FIBERNET" sweep "$SCENE" --out "$OUT/shard-$I" --shard "$I/$N" \
  --threads "${SLURM_CPUS_PER_TASK:-1}" --quiet --no-summary
