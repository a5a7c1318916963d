#!/usr/bin/env bash
# A large D_M as a Slurm array job: array task K of N collects shard K/N of one collection.
#
#   mkdir -p logs
#   JOB=$(sbatch --parsable --array=0-15 deploy/slurm/collect.sbatch)
#   sbatch --dependency=afterok:$JOB deploy/slurm/merge.sbatch
#
# Settings by environment (sbatch passes the submitting shell's environment on):
#   EPISODES (default 10000)  SEED (0)  OUT (runs/dm: shards go to OUT-shard-K)
#   SCENARIO (assets/scenarios/random.toml)  TASK (assets/tasks/pick_place.toml)
#   PLANGUARD (planguard on PATH; `cargo install --path crates/cli` once on a shared disk)
# Episode i depends only on (SEED, i): the shards' union is the collection one machine would
# make, whatever N, and `data merge --shards` writes it byte for byte (docs/collect.md). A
# failed or pre-empted task is resumed by resubmitting it: it simulates only what is missing.
# The same script runs locally (crates/cli/tests/deploy.rs does, with N = 4):
#   SLURM_ARRAY_TASK_ID=0 SLURM_ARRAY_TASK_COUNT=4 EPISODES=8 bash deploy/slurm/collect.sbatch
#SBATCH --job-name=planguard-dm
#SBATCH --cpus-per-task=4
#SBATCH --mem=4G
#SBATCH --time=04:00:00
#SBATCH --output=logs/planguard-dm-%A_%a.out
set -euo pipefail
: "${SLURM_ARRAY_TASK_ID:?run as an array job (sbatch --array=0-15), or set it by hand}"
: "${SLURM_ARRAY_TASK_COUNT:?run as an array job (sbatch --array=0-15), or set it by hand}"
PLANGUARD=${PLANGUARD:-planguard}
OUT=${OUT:-runs/dm}
exec "$PLANGUARD" collect \
    --scenario "${SCENARIO:-assets/scenarios/random.toml}" \
    --task "${TASK:-assets/tasks/pick_place.toml}" \
    --episodes "${EPISODES:-10000}" --seed "${SEED:-0}" \
    --shard "$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT" \
    --jobs "${SLURM_CPUS_PER_TASK:-0}" \
    --out "$OUT-shard-$SLURM_ARRAY_TASK_ID"
