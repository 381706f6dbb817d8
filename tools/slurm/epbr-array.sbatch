#!/usr/bin/env bash
# Composite a manifest with a Slurm job array, one shard per array task:
#
#   sbatch --array=0-(N-1) tools/slurm/epbr-array.sbatch MANIFEST OUTDIR [composite options]
#
# Each task runs `epbr composite --manifest MANIFEST -o OUTDIR --shard auto --skip-existing`
# (its shard from SLURM_ARRAY_TASK_ID and the array's size), so a requeued or resubmitted
# array redoes only the frames that are missing. Per-task logs (one JSON line per frame) go
# to $EPBR_LOG_DIR, default OUTDIR-logs/. The binary is $EPBR, else `epbr` on PATH.
#SBATCH --job-name=epbr
#SBATCH --cpus-per-task=2
#SBATCH --output=epbr-%A_%a.out
# One GPU per task, one warm process per GPU: uncomment on a GPU partition.
##SBATCH --gres=gpu:1
set -euo pipefail
if [ $# -lt 2 ]; then
  echo "usage: sbatch --array=0-(N-1) $0 MANIFEST OUTDIR [composite options]" >&2
  exit 2
fi
manifest=$1
outdir=$2
shift 2
epbr=${EPBR:-epbr}
logdir=${EPBR_LOG_DIR:-${outdir%/}-logs}
mkdir -p "$logdir"
exec "$epbr" composite --manifest "$manifest" -o "$outdir" --shard auto --skip-existing \
  --log "$logdir/task-${SLURM_ARRAY_JOB_ID:-0}_${SLURM_ARRAY_TASK_ID:-0}.jsonl" "$@"
