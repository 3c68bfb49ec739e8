#!/usr/bin/env bash
# The merge after a Slurm job array of `atc sweep --shard I/K` (scripts/slurm/array.sh),
# submitted by scripts/slurm/submit.sh with --dependency=afterok:<array job>.
#   sbatch merge.sh ATC OUT.h5 SHARD_DIR K CONFIG [atc sweep options...]
# Joins SHARD_DIR/shard-{0..K-1}-of-K.h5 into OUT.h5. CONFIG and the atc options describe the
# sweep: atc is asked (`atc sweep ... --check-output`, docs/slurm.md) whether OUT.h5 is already
# this sweep's finished file (then nothing is done) and whether every shard is this sweep's and
# complete; another sweep's OUT.h5 or shard is refused (exit 2), unless --force is among the atc
# options (OUT.h5 is then replaced). atc merge itself checks that the shards share the
# configuration hash and seed and hold every run exactly once, and writes nothing otherwise.
# Exit 3/4/5 (some runs failed / failed a check / were not judged) are results: the job exits 0 and says so.
#SBATCH --job-name=atc-merge
set -euo pipefail
if [ $# -lt 5 ]; then
  echo "usage: sbatch merge.sh ATC OUT.h5 SHARD_DIR K CONFIG [atc sweep options...]" >&2
  exit 2
fi
atc=$1 out=$2 shard_dir=$3 k=$4 config=$5
shift 5
force=0
for o in "$@"; do [ "$o" = --force ] && force=1; done
shards=()
for ((i = 0; i < k; i++)); do shards+=("$shard_dir/shard-$i-of-$k.h5"); done
echo "atc-merge: ${#shards[@]} shards of $shard_dir -> $out"
# Asks atc what `file` is for this sweep (with `shard` "I/K", or the whole sweep); exits 2 on
# another sweep's file.
check() {
  local file=$1 shard=$2 state code=0
  shift 2
  local opts=(--config "$config" --output "$file" --check-output)
  [ -n "$shard" ] && opts+=(--shard "$shard")
  state=$("$atc" sweep "${opts[@]}" "$@") || code=$?
  if [ $code -ne 0 ]; then
    echo "atc-merge: $file is not this sweep's (atc exited $code, above); refused. Delete it, or submit with --force among the atc options to start over" >&2
    exit "$code"
  fi
  printf '%s\n' "$state"
}
if [ $force = 0 ]; then
  state=$(check "$out" "" "$@")
  case $state in
    finished) echo "atc-merge: $out is this sweep's finished file; nothing to do"; exit 0 ;;
    absent) ;;
    *) echo "atc-merge: $out: $state (an interrupted atc sweep of this configuration writes it); refused" >&2; exit 2 ;;
  esac
fi
for ((i = 0; i < k; i++)); do
  state=$(check "${shards[$i]}" "$i/$k" "$@")
  [ "$state" = finished ] || { echo "atc-merge: ${shards[$i]}: $state, not a finished shard; resubmit to finish it" >&2; exit 2; }
done
merge_opts=()
[ $force = 1 ] && merge_opts=(--force)
code=0
"$atc" merge "${merge_opts[@]}" "$out" "${shards[@]}" || code=$?
case $code in
  0) ;;
  3 | 4 | 5) echo "atc-merge: atc exited $code (some runs failed or were not judged; $out is complete and records why)" ;;
  *) echo "atc-merge: atc exited $code" >&2; exit "$code" ;;
esac
