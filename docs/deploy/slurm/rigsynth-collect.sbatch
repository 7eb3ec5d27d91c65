#!/bin/bash
# Merges the shard summaries of a rigsynth batch array job into OUT/.rigsynth-batch/report.json
# (`rigsynth batch --collect`); fails (exit 1) when a shard is missing or a scan failed.
#
#   sbatch --dependency=afterany:ARRAY_JOB_ID rigsynth-collect.sbatch OUT SHARDS
#
# Environment: RIGSYNTH_BIN (default: rigsynth on PATH).
#SBATCH --job-name=rigsynth-collect
#SBATCH --output=rigsynth-collect-%j.log
#SBATCH --cpus-per-task=1
#SBATCH --mem=512M
set -euo pipefail
if [ $# -ne 2 ]; then
  echo "usage: sbatch --dependency=afterany:JOB $0 OUT SHARDS" >&2
  exit 2
fi
exec "${RIGSYNTH_BIN:-rigsynth}" batch --collect --out "$1" --shard-count "$2"
