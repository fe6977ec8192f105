#!/usr/bin/env bash
# Without Snakemake: one Slurm array task per shard, then a merge job that waits for all of them.
#
#   EXPERIMENT=experiments/scaling_cip.toml SHARDS=16 THREADS=4 bash workflow/sbatch_array.sh
#
# A failed task can be resubmitted alone (sbatch --array=<i> ...): its finished points are kept.
set -euo pipefail
EXPERIMENT=${EXPERIMENT:-experiments/scaling_cip.toml}
SHARDS=${SHARDS:-4}
THREADS=${THREADS:-2}
SPINDLE=${SPINDLE:-target/release/spindle}
NAME=$(basename "$EXPERIMENT" .toml)
OUT=${OUT:-runs/$NAME}
mkdir -p "$OUT/logs"
"$SPINDLE" plan "$EXPERIMENT" --shards "$SHARDS" | head -n $((SHARDS + 1))
array=$(sbatch --parsable --array=0-$((SHARDS - 1)) --cpus-per-task="$THREADS" \
  --job-name="$NAME" --output="$OUT/logs/shard%a.log" \
  --wrap "$SPINDLE run $EXPERIMENT --shard \${SLURM_ARRAY_TASK_ID}/$SHARDS --out $OUT/shard\${SLURM_ARRAY_TASK_ID} --threads $THREADS")
dirs=$(for i in $(seq 0 $((SHARDS - 1))); do printf '%s ' "$OUT/shard$i"; done)
sbatch --dependency=afterok:"$array" --job-name="$NAME-merge" --output="$OUT/logs/merge.log" \
  --wrap "$SPINDLE merge $dirs --out $OUT/merged"
echo "submitted array $array ($SHARDS shards) and its merge"
