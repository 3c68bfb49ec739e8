#!/usr/bin/env bash
# scripts/slurm/ with a stand-in sbatch (tests/slurm/fake_sbatch: runs the jobs at once and
# expands --output's %-patterns as sbatch does), so that the identity rules and the escaping of
# paths are tested on every machine (tests/slurm/slurm_array_test.sh runs the real Slurm, as root):
#   - OUT.h5 in a folder named with %-patterns ("res %j 50%x%%"): the logs land in that very
#     folder, and the merged file equals the single-process sweep bit for bit;
#   - submitting again changes nothing (complete shards skipped, the merged file kept);
#   - after the configuration or an atc option changed, submit.sh submits nothing and exits 2
#     naming both identities; an array task or the merge run by hand on the old files refuses
#     too (exit 2), so the dependent merge never runs;
#   - another sweep's interrupted parts are refused; --force starts over and gives the new sweep;
#   - a path with a backslash is refused with one line.
#   bash tests/slurm/slurm_scripts_test.sh ATC PYTHON SOURCE_DIR
set -euo pipefail
atc=$1 python=$2 src=$3
submit="$src/scripts/slurm/submit.sh"
fail() { echo "FAILED: Slurm scripts test: $*"; exit 1; }
dir=$(mktemp -d /tmp/atc-slurm-scripts.XXXXXX)
trap '[ -n "${KEEP:-}" ] || rm -rf "$dir"' EXIT
mkdir -p "$dir/bin"
cp "$src/tests/slurm/fake_sbatch" "$dir/bin/sbatch"
chmod +x "$dir/bin/sbatch"
export PATH="$dir/bin:$PATH" FAKE_SLURM_DIR="$dir/slurm"
state() { cat "$FAKE_SLURM_DIR/jobs/$1"; }

cat >"$dir/mc.ini" <<'INI'
[solver]
t_final = 0.5
[output]
rate_hz = 20
[sweep]
runs = 6
seed = 2020
initial.theta_d_hat = factor uniform 0.5 1.5
INI
sed 's/t_final = 0.5/t_final = 0.6/' "$dir/mc.ini" >"$dir/changed.ini"
ref() { local code=0; "$atc" sweep -q --threads 1 --config "$1" -o "$2" "${@:3}" || code=$?; [ $code -le 5 ] && [ $code -ne 1 ] && [ $code -ne 2 ] || fail "reference sweep exited $code"; }  # 3, 4, 5: results
ref "$dir/mc.ini" "$dir/ref.h5"
ref "$dir/changed.ini" "$dir/ref_changed.h5"

# ---- a folder whose name sbatch would expand
folder="$dir/res %j 50%x%%"
mkdir -p "$folder"
out="$folder/mc.h5"
ATC="$atc" bash "$submit" "$dir/mc.ini" "$out" 3 >"$dir/submit.log" 2>&1 || { cat "$dir/submit.log"; fail "submit.sh exited non-zero"; }
array=$(awk '$1 == "array" {print $2}' "$dir/submit.log")
merge=$(awk '$1 == "merge" {print $2}' "$dir/submit.log")
for i in 0 1 2; do
  [ "$(state "${array}_$i")" = "COMPLETED 0:0" ] || fail "array task $i: $(state "${array}_$i") ($(cat "$FAKE_SLURM_DIR/slurmd.log" 2>/dev/null))"
  [ -f "$out.shards/logs/sweep-${array}_$i.out" ] || fail "the log of task $i is not in '$out.shards/logs' (sbatch expanded the folder's name)"
done
[ "$(state "$merge")" = "COMPLETED 0:0" ] || fail "merge: $(state "$merge")"
[ -f "$out.shards/logs/merge-$merge.out" ] || fail "the merge's log is not in the folder"
"$python" "$src/tests/slurm/same_sweep.py" "$dir/ref.h5" "$out" >/dev/null || fail "the merged file differs from the single-process sweep"
echo "ok: a folder named '$(basename "$folder")' holds the logs; the merged file equals the single-process sweep"

# ---- the same submission again: every shard and the merged file are kept
sums() { sha256sum "$out" "$out.shards"/shard-*.h5; }
before=$(sums)
ATC="$atc" bash "$submit" "$dir/mc.ini" "$out" 3 >"$dir/resubmit.log" 2>&1 || { cat "$dir/resubmit.log"; fail "resubmission failed"; }
array2=$(awk '$1 == "array" {print $2}' "$dir/resubmit.log")
merge2=$(awk '$1 == "merge" {print $2}' "$dir/resubmit.log")
for i in 0 1 2; do
  grep -q "is this sweep's and complete; nothing to do" "$out.shards/logs/sweep-${array2}_$i.out" || fail "task $i did not skip its complete shard"
done
grep -q "is this sweep's finished file; nothing to do" "$out.shards/logs/merge-$merge2.out" || fail "the merge did not keep the finished file"
[ "$before" = "$(sums)" ] || fail "the resubmission changed a file"
echo "ok: submitting again keeps every shard and the merged file"

# ---- the configuration, or an atc option, changed: nothing is submitted
next=$(cat "$FAKE_SLURM_DIR/next_id")
for case in config option; do
  if [ $case = config ]; then args=("$dir/changed.ini" "$out" 3); else args=("$dir/mc.ini" "$out" 3 -- --seed 7); fi
  code=0
  ATC="$atc" bash "$submit" "${args[@]}" >"$dir/refused.log" 2>&1 || code=$?
  [ $code = 2 ] || { cat "$dir/refused.log"; fail "changed $case: submit.sh exited $code, not 2"; }
  grep -q "belongs to another sweep" "$dir/refused.log" || { cat "$dir/refused.log"; fail "changed $case: the refusal does not say why"; }
  [ "$(cat "$FAKE_SLURM_DIR/next_id")" = "$next" ] || fail "changed $case: jobs were submitted"
done
[ "$before" = "$(sums)" ] || fail "a refused submission changed a file"
echo "ok: a changed configuration or seed is refused before anything is submitted: $(grep -m1 'atc: error' "$dir/refused.log" | cut -c1-150)..."

# ---- the tasks and the merge refuse on their own (a task resubmitted by hand, sbatch --array=1)
code=0
a3=$(sbatch --parsable --array=1 --output="$dir/task.out" "$src/scripts/slurm/array.sh" "$atc" "$dir/changed.ini" "$out.shards" 3)
[ "$(state "${a3}_1")" = "FAILED 2:0" ] || fail "an array task on another sweep's shard: $(state "${a3}_1"), not FAILED 2"
grep -q "belongs to another sweep" "$dir/task.out" || fail "the task's log does not say why"
m3=$(sbatch --parsable --dependency="afterok:$a3" --kill-on-invalid-dep=yes "$src/scripts/slurm/merge.sh" "$atc" "$out" "$out.shards" 3 "$dir/changed.ini")
[ "$(state "$m3")" = "CANCELLED -" ] || fail "the merge ran after a refused task: $(state "$m3")"
m4=$(sbatch --parsable --output="$dir/merge.out" "$src/scripts/slurm/merge.sh" "$atc" "$out" "$out.shards" 3 "$dir/changed.ini")
[ "$(state "$m4")" = "FAILED 2:0" ] || fail "the merge of another sweep's files: $(state "$m4")"
grep -q "belongs to another sweep" "$dir/merge.out" || fail "the merge's log does not say why"
[ "$before" = "$(sums)" ] || fail "a refused task or merge changed a file"
echo "ok: a task and the merge given another sweep's files refuse (exit 2), and the dependent merge is cancelled"

# ---- an interrupted shard of another sweep: its parts are refused
other="$dir/other/mc.h5"
mkdir -p "$other.shards/shard-0-of-2.h5.parts"
"$atc" sweep -q --threads 1 --config "$dir/changed.ini" --shard 0/2 -o "$dir/other-shard.h5" >/dev/null 2>&1 || true
cp "$dir/other-shard.h5" "$other.shards/shard-0-of-2.h5.parts/batch-r0-000001.h5"
code=0
ATC="$atc" bash "$submit" "$dir/mc.ini" "$other" 2 >"$dir/parts.log" 2>&1 || code=$?
[ $code = 2 ] && grep -q "belongs to another sweep" "$dir/parts.log" || { cat "$dir/parts.log"; fail "another sweep's parts: exit $code"; }
echo "ok: another sweep's interrupted parts are refused"

# ---- --force starts the changed sweep over
ATC="$atc" bash "$submit" "$dir/changed.ini" "$out" 3 -- --force >"$dir/force.log" 2>&1 || { cat "$dir/force.log"; fail "--force failed"; }
merge5=$(awk '$1 == "merge" {print $2}' "$dir/force.log")
[ "$(state "$merge5")" = "COMPLETED 0:0" ] || fail "--force: merge $(state "$merge5")"
"$python" "$src/tests/slurm/same_sweep.py" "$dir/ref_changed.h5" "$out" >/dev/null || fail "--force did not give the changed sweep"
echo "ok: --force recomputes the shards and the merged file of the changed sweep"

# ---- a backslash: refused, one line
code=0
ATC="$atc" bash "$submit" "$dir/mc.ini" "$dir/back\\slash/mc.h5" 2 >"$dir/back.log" 2>&1 || code=$?
[ $code = 2 ] && [ "$(wc -l <"$dir/back.log")" = 1 ] && grep -q backslash "$dir/back.log" || { cat "$dir/back.log"; fail "a backslash: exit $code"; }
[ ! -e "$dir/back\\slash" ] || fail "a refused path was created"
echo "ok: a path with a backslash is refused: $(cat "$dir/back.log" | cut -c1-120)..."
echo "PASSED: Slurm scripts test"
