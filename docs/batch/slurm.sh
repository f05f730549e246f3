#!/bin/bash
# A Slurm job array over a mirrorball batch: each array task processes one
# shard (every N-th capture of the manifest), so the tasks need no
# coordination. Submit from the folder that holds the manifest:
#
#   sbatch docs/batch/slurm.sh captures.jsonl maps
#
# Re-submitting the same command later redoes only what failed or changed:
# finished captures are skipped (their hash matches), so it is safe to
# re-run after a node failure, a time-out or a fix to a few inputs.
#
#SBATCH --job-name=mirrorball
#SBATCH --array=0-15            # 16 shards; the shard count follows from this line
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=02:00:00
#SBATCH --output=mirrorball-%A_%a.log
set -euo pipefail

manifest=${1:?usage: sbatch slurm.sh MANIFEST OUT}
out=${2:?usage: sbatch slurm.sh MANIFEST OUT}

# 0-based shard index even if the array does not start at 0 (--array=1-16).
index=$((SLURM_ARRAY_TASK_ID - SLURM_ARRAY_TASK_MIN))
count=$SLURM_ARRAY_TASK_COUNT

# Two captures at once on the task's cores; 80 % of the task's memory for the
# captures (SLURM_MEM_PER_NODE is in MB when --mem is given).
srun mirrorball batch "$manifest" --out "$out" \
  --shard "$index/$count" --jobs 2 --threads "$SLURM_CPUS_PER_TASK" \
  --memory-budget-mb $((SLURM_MEM_PER_NODE * 8 / 10))

# The exit status is 1 when a capture of this shard failed, so `sacct` shows
# the task as FAILED; its summary is $out/batch_summary.shard-$index-of-$count.json.
