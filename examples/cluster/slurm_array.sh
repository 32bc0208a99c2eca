#!/bin/bash
# A Kirchhoff study spread over a Slurm job array: each task computes one share of the DP
# cost matrices; a dependent job merges them. Submit with `bash slurm_array.sh EXP.toml OUT`
# from the checkout, with `kirchhoff` on the PATH of the compute nodes.
set -euo pipefail
EXP=${1:?experiment file}
OUT=${2:?output directory (on a file system every node sees)}
N=${SHARDS:-8}
mkdir -p "$OUT"

# One task per shard; `--shard auto` reads SLURM_ARRAY_TASK_ID, _MIN and _COUNT.
array=$(sbatch --parsable --array=1-"$N" --cpus-per-task=4 --job-name=kirchhoff-shard \
  --output="$OUT/shard-%a.log" \
  --wrap="kirchhoff run '$EXP' --shard auto --threads \$SLURM_CPUS_PER_TASK --out '$OUT/shard-\$SLURM_ARRAY_TASK_ID'")

# The merge starts when every task has succeeded.
dirs=$(seq -f "$OUT/shard-%g" 1 "$N" | tr '\n' ' ')
sbatch --dependency=afterok:"$array" --cpus-per-task=4 --job-name=kirchhoff-merge \
  --output="$OUT/merge.log" \
  --wrap="kirchhoff merge $dirs --threads \$SLURM_CPUS_PER_TASK --out '$OUT/results'"
echo "submitted array $array ($N shards); results will be in $OUT/results"
