#!/usr/bin/env bash
# One task of a Slurm job array: shard SLURM_ARRAY_TASK_ID of K of an `atc sweep`.
# Submitted by scripts/slurm/submit.sh with --array=0-(K-1): atc's shards are numbered from 0
# (`--shard I/K` runs the runs with index % K == I, 0 <= I < K).
#   sbatch --array=0-(K-1) array.sh ATC CONFIG SHARD_DIR K [atc sweep options...]
# Writes SHARD_DIR/shard-I-of-K.h5. K is passed rather than read from SLURM_ARRAY_TASK_COUNT so
# that one shard can be resubmitted alone (sbatch --array=2 array.sh ...) and still be shard 2/K.
# A shard file that exists is complete (atc renames it into place when done): the task skips it.
# An interrupted shard (time limit, node failure, scancel) resumes from its checkpoints.
# Exit 3 (some runs failed), 4 (a run failed a Lyapunov check) and 5 (some runs not judged) are results recorded in the
# file, not job failures: the task exits 0 so that the merge's afterok dependency holds.
#SBATCH --job-name=atc-sweep
set -euo pipefail
if [ $# -lt 4 ]; then
  echo "usage: sbatch --array=0-(K-1) array.sh ATC CONFIG SHARD_DIR K [atc sweep options...]" >&2
  exit 2
fi
atc=$1 config=$2 shard_dir=$3 k=$4
shift 4
i=${SLURM_ARRAY_TASK_ID:?not running as a Slurm array task}
out="$shard_dir/shard-$i-of-$k.h5"
echo "atc-sweep: shard $i/$k on $(hostname -s), job ${SLURM_ARRAY_JOB_ID:-?}_$i (array of ${SLURM_ARRAY_TASK_COUNT:-?} tasks) -> $out"
if [ -e "$out" ]; then
  echo "atc-sweep: $out exists and is complete; nothing to do (delete it to recompute this shard)"
  exit 0
fi
# One thread per allocated CPU (sbatch -c N); atc's default, all the node's cores, would
# oversubscribe a shared node.
code=0
"$atc" sweep --config "$config" --shard "$i/$k" --threads "${SLURM_CPUS_PER_TASK:-1}" \
  --output "$out" --resume "$@" || code=$?
case $code in
  0) ;;
  3 | 4 | 5) echo "atc-sweep: atc exited $code (some runs failed or were not judged; the shard is complete and records why)" ;;
  *) echo "atc-sweep: atc exited $code; resubmit to resume (see docs/slurm.md)" >&2; exit "$code" ;;
esac
