#!/usr/bin/env bash
# Joins the shards of deploy/slurm/collect.sbatch into OUT once every array task is done:
#   sbatch --dependency=afterok:$JOB deploy/slurm/merge.sbatch
# Same environment as collect.sbatch (OUT, PLANGUARD). Refuses shards of other collections or
# overlapping shards, and warns about indices no shard holds (a task that did not finish).
#SBATCH --job-name=planguard-dm-merge
#SBATCH --cpus-per-task=1
#SBATCH --mem=2G
#SBATCH --time=01:00:00
#SBATCH --output=logs/planguard-dm-merge-%j.out
set -euo pipefail
PLANGUARD=${PLANGUARD:-planguard}
OUT=${OUT:-runs/dm}
shopt -s nullglob
shards=("$OUT"-shard-*)
[ ${#shards[@]} -gt 0 ] || { echo "error: no shard folders $OUT-shard-*" >&2; exit 1; }
"$PLANGUARD" data merge --shards "${shards[@]}" --out "$OUT"
"$PLANGUARD" data validate "$OUT"
