#!/usr/bin/env bash
# A Slurm job array that runs one planning condition in N shards and merges
# them. Submit with:   sbatch --array=0-7 scripts/slurm-plan.sh
# then, when every task of the array is done:
#   target/release/plannable merge results/L5.shard-*.jsonl --out results/L5.jsonl
#SBATCH --job-name=plannable-plan
#SBATCH --cpus-per-task=4
#SBATCH --time=04:00:00
set -euo pipefail
n=${SLURM_ARRAY_TASK_COUNT:-8}
i=${SLURM_ARRAY_TASK_ID:-0}
mkdir -p results
target/release/plannable plan --critic sim --tasks main16 --episodes 20 \
  --target subgoal --lookahead 5 --horizon 5 \
  --jobs "${SLURM_CPUS_PER_TASK:-4}" --shard "$i/$n" --out "results/L5.shard-$i.jsonl"
