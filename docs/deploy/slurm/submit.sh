#!/bin/bash
# Submits a rigsynth farm job: the batch array over SHARDS shards and, after it (whatever its
# tasks' outcome), the collect job that merges their summaries. Prints both job ids.
#
#   docs/deploy/slurm/submit.sh SHARDS MODEL OUT INPUT...      (extra sbatch flags: SBATCH_FLAGS)
#
# Logs go to OUT/.rigsynth-batch/logs/. The same variables as rigsynth-batch.sbatch apply.
set -euo pipefail
if [ $# -lt 4 ]; then
  echo "usage: $0 SHARDS MODEL OUT INPUT..." >&2
  exit 2
fi
here=$(cd "$(dirname "$0")" && pwd)
shards=$1 model=$2 out=$3
shift 3
logs="$out/.rigsynth-batch/logs"
mkdir -p "$logs"
# shellcheck disable=SC2086
array=$(sbatch --parsable ${SBATCH_FLAGS:-} --array="0-$((shards - 1))" --output="$logs/batch-%A_%a.log" \
  "$here/rigsynth-batch.sbatch" "$model" "$out" "$@")
array=${array%%;*}
# shellcheck disable=SC2086
collect=$(sbatch --parsable ${SBATCH_FLAGS:-} --dependency="afterany:$array" --output="$logs/collect-%j.log" \
  "$here/rigsynth-collect.sbatch" "$out" "$shards")
echo "array $array collect ${collect%%;*}"
