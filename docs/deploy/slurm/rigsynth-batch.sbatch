#!/bin/bash
# rigsynth batch as a Slurm array job: array task I runs shard I of N of the input list
# (`rigsynth batch --shard auto`), writing caches and OUT/.rigsynth-batch/shard-I-of-N.json.
#
#   sbatch --array=0-15 rigsynth-batch.sbatch MODEL OUT INPUT...
#
# MODEL, OUT and the inputs (scan files, folders, or @list.txt) must be on storage every node
# sees, spelled the same for every task. Re-running is safe: finished caches are skipped, what
# a killed task left is cleared. A task that was cancelled or failed can be re-run alone:
#   sbatch --array=2 --export=ALL,RIGSYNTH_SHARDS=16 rigsynth-batch.sbatch MODEL OUT INPUT...
# (RIGSYNTH_SHARDS: the job's shard count, needed when the array is not 0..N-1.)
# Environment: RIGSYNTH_BIN (default: rigsynth on PATH), RIGSYNTH_SHARDS, RIGSYNTH_BATCH_FLAGS
# (more batch flags, e.g. "--formats glb,usda --workers 2").
# Merge the shards' summaries when the array is over: rigsynth-collect.sbatch (submit.sh does both).
#SBATCH --job-name=rigsynth
#SBATCH --requeue
#SBATCH --open-mode=append
# SIGTERM 120 s before the time limit: the scans in flight finish, the summary is written.
#SBATCH --signal=B:TERM@120
#SBATCH --output=rigsynth-%A_%a.log
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
set -euo pipefail
if [ $# -lt 3 ]; then
  echo "usage: sbatch --array=0-(N-1) $0 MODEL OUT INPUT..." >&2
  exit 2
fi
model=$1 out=$2
shift 2
bin=${RIGSYNTH_BIN:-rigsynth}
# One shard's expressions in parallel on the task's CPUs, no more.
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
count=()
if [ -n "${RIGSYNTH_SHARDS:-}" ]; then
  count=(--shard-count "$RIGSYNTH_SHARDS")
fi
echo "== $(date -u +%Y-%m-%dT%H:%M:%SZ) task ${SLURM_ARRAY_JOB_ID:-?}_${SLURM_ARRAY_TASK_ID:-?} on $(hostname) (restart ${SLURM_RESTART_COUNT:-0})"
# exec: Slurm's SIGTERM (scancel, preemption, the time limit) reaches rigsynth, which starts no
# further scan and lets the ones in flight finish before KillWait's SIGKILL.
# shellcheck disable=SC2086
exec "$bin" --log-format json batch --model "$model" --out "$out" --shard auto "${count[@]}" \
  ${RIGSYNTH_BATCH_FLAGS:-} "$@"
