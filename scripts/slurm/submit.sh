#!/usr/bin/env bash
# Submits an `atc sweep` as a Slurm job array of K shards plus the merge that waits for it.
#   scripts/slurm/submit.sh CONFIG OUT.h5 K [sbatch options...] [-- atc sweep options...]
# e.g.
#   scripts/slurm/submit.sh experiments/mc_initial_estimates.ini mc.h5 16 -p short -t 00:30:00 -c 2
#   scripts/slurm/submit.sh mc.ini mc.h5 4 -- --runs 200 --solver.t_final=2
# The sbatch options (partition, time limit, account, CPUs per task...) go to both jobs; the
# array's tasks run `atc sweep` on as many threads as CPUs per task (-c, default 1).
# Files: OUT.h5 (the merged sweep), OUT.h5.shards/shard-I-of-K.h5 (I = 0..K-1: the array tasks'
# SLURM_ARRAY_TASK_ID), OUT.h5.shards/logs/ (sweep-JOB_I.out, merge-JOB.out).
# Prints the two job ids ("array JOBID" and "merge JOBID") on stdout.
# Run it again with the same arguments to finish a sweep whose tasks failed or were cut off:
# complete shards are skipped, interrupted ones resume from their checkpoints. What is
# "the same sweep" is atc's rule (`atc sweep --check-output`: configuration hash, seed, runs;
# docs/slurm.md): before submitting, every existing shard and OUT.h5 is checked, and if one
# belongs to another sweep (the configuration or the atc options changed) nothing is submitted
# (exit 2, naming both). Pass --force among the atc options to start such a sweep over.
# The log paths are given to sbatch with every '%' written '%%' (sbatch expands %j, %A, %a, %x...
# in them); a path with a backslash is refused (sbatch then drops every backslash and expands
# nothing, so no log name could be given).
# ATC=path/to/atc picks the executable (default: build/bin/atc of this tree).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
if [ $# -lt 3 ]; then
  awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0" >&2
  exit 2
fi
config=$1 out=$2 k=$3
shift 3
case $k in '' | *[!0-9]* | 0*) echo "submit.sh: K = '$k': expected a whole number >= 1" >&2; exit 2 ;; esac
sbatch_opts=()
while [ $# -gt 0 ] && [ "$1" != -- ]; do sbatch_opts+=("$1"); shift; done
[ $# -gt 0 ] && shift  # the --
atc_opts=("$@")
force=0
for o in "${atc_opts[@]}"; do [ "$o" = --force ] && force=1; done

abs() { case $1 in /*) printf '%s\n' "$1" ;; *) printf '%s/%s\n' "$PWD" "$1" ;; esac; }
atc=$(abs "${ATC:-$here/../../build/bin/atc}")
config=$(abs "$config")
out=$(abs "$out")
[ -x "$atc" ] || { echo "submit.sh: $atc is not an executable (build it, or set ATC=...)" >&2; exit 2; }
[ -r "$config" ] || { echo "submit.sh: cannot read $config" >&2; exit 2; }
case $out in *\\*)
  echo "submit.sh: OUT.h5 = '$out': a path with a backslash cannot name the logs (sbatch drops every backslash of an --output path and expands nothing); use another folder" >&2
  exit 2 ;;
esac
shard_dir="$out.shards"

# Is what is already there this sweep's? atc's answer, before anything is submitted.
if [ $force = 0 ]; then
  check() {
    "$atc" sweep --config "$config" --output "$1" --check-output "${@:2}" "${atc_opts[@]}" >/dev/null ||
      { echo "submit.sh: nothing submitted: $1 belongs to another sweep (the configuration or the atc options changed; atc's reason above). Delete it, or pass --force among the atc options to start over" >&2; exit 2; }
  }
  # Something may be there: the file, or its parts folder NAME.parts; for a name of more than
  # 249 bytes atc shortens the folder's name with a hash (io::DerivedName), so ask atc always.
  maybe_there() {
    local base="${1##*/}"
    [ -e "$1" ] || [ -e "$1.parts" ] || [ "$(printf %s "$base" | LC_ALL=C wc -c)" -gt 249 ]
  }
  maybe_there "$out" && check "$out"
  for ((i = 0; i < k; i++)); do
    s="$shard_dir/shard-$i-of-$k.h5"
    maybe_there "$s" && check "$s" --shard "$i/$k"
  done
fi
mkdir -p "$shard_dir/logs"
# sbatch expands %-patterns in --output: the folder's own '%' are written '%%'.
logs=${shard_dir//%/%%}/logs

array=$(sbatch --parsable --array="0-$((k - 1))" --job-name=atc-sweep \
  --output="$logs/sweep-%A_%a.out" "${sbatch_opts[@]}" \
  "$here/array.sh" "$atc" "$config" "$shard_dir" "$k" "${atc_opts[@]}")
array=${array%%;*}  # --parsable prints JOBID[;CLUSTER]
merge=$(sbatch --parsable --dependency="afterok:$array" --kill-on-invalid-dep=yes --job-name=atc-merge \
  --output="$logs/merge-%j.out" "${sbatch_opts[@]}" \
  "$here/merge.sh" "$atc" "$out" "$shard_dir" "$k" "$config" "${atc_opts[@]}")
merge=${merge%%;*}
echo "array $array"
echo "merge $merge"
