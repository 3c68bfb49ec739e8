#!/usr/bin/env bash
# The merge after a Slurm job array of `atc sweep --shard I/K` (scripts/slurm/array.sh),
# submitted by scripts/slurm/submit.sh with --dependency=afterok:<array job>.
#   sbatch merge.sh ATC OUT.h5 SHARD_DIR K
# Joins SHARD_DIR/shard-{0..K-1}-of-K.h5 into OUT.h5. atc merge checks that the shards share the
# configuration hash and seed and hold every run exactly once, and writes nothing otherwise.
# Exit 3/4/5 (some runs failed / failed a check / were not judged) are results: the job exits 0 and says so.
#SBATCH --job-name=atc-merge
set -euo pipefail
if [ $# -ne 4 ]; then
  echo "usage: sbatch merge.sh ATC OUT.h5 SHARD_DIR K" >&2
  exit 2
fi
atc=$1 out=$2 shard_dir=$3 k=$4
shards=()
for ((i = 0; i < k; i++)); do shards+=("$shard_dir/shard-$i-of-$k.h5"); done
echo "atc-merge: ${#shards[@]} shards of $shard_dir -> $out"
if [ -e "$out" ]; then
  echo "atc-merge: $out exists already; nothing to do"
  exit 0
fi
code=0
"$atc" merge "$out" "${shards[@]}" || code=$?
case $code in
  0) ;;
  3 | 4 | 5) echo "atc-merge: atc exited $code (some runs failed or were not judged; $out is complete and records why)" ;;
  *) echo "atc-merge: atc exited $code" >&2; exit "$code" ;;
esac
