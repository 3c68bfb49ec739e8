#!/usr/bin/env bash
# Law modules (atc law new | build, controller.law_path / ATC_LAW_PATH; docs/writing-a-law.md):
#   tests/law/law_module_test.sh ATC PYTHON SOURCE_DIR [ATC_MPI]
# - a module made with `atc law new sl_copy --from slotine_li_known_kinematics` and not edited
#   gives bit for bit the built-in law's run (states, channels, figures, /runs but wall time),
#   its atc sens gradients and its atc tune history, on threads and on 2 MPI ranks (the module's
#   sensitivity model); sens and tune refuse a module built with --no-sensitivities, saying so;
# - it is found through controller.law_path and through ATC_LAW_PATH; atc law check passes it;
# - its sweep is bit for bit the same on 1 and 2 threads (and on 2 MPI ranks if ATC_MPI is given),
#   and bit for bit the built-in law's sweep, and its shards merge into it; analyze passes it; run
#   --from replays it bit for bit;
# - the module's hash is in the file's provenance; analyze and run --from refuse a file whose
#   module is missing or has another hash, by name (--allow-law-mismatch lets the second through);
# - refusals at load, each exit 2 with exactly one line on stderr, no output written, no crash:
#   another atc version, another ABI hash, other flags, another compiler, other features, another
#   info layout, no atc_law_module_info, a symbol atc lacks, a law that throws while registered,
#   a law whose constructor throws (a real module), two modules of one name, a module named as a
#   built-in law, a file whose law has another name; and atc law new/build's bad input.
# The temporary folder is removed on exit.
set -euo pipefail
if [[ $# -lt 3 ]]; then
  echo "usage: $0 ATC PYTHON SOURCE_DIR [ATC_MPI]" >&2
  exit 2
fi
ATC="$(realpath "$1")"
PYTHON="$2"
SRC="$(realpath "$3")"
MPI="${4:-}"
BUILD_TXT="$(dirname "$(dirname "$ATC")")/atc-law-build.txt"
tmp="$(mktemp -d "${TMPDIR:-/tmp}/atc_law_test.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
unset ATC_LAW_PATH
fails=0
fail() { echo "FAIL: $*" >&2; fails=$((fails + 1)); }
pass() { echo "ok: $*"; }
same() { "$PYTHON" "$SRC/tests/law/same_runs.py" "$1" "$2"; }

# refused WHAT PATTERN CMD...: exit 2, one line on stderr matching PATTERN, nothing at $tmp/out.h5.
refused() {
  local what="$1" pattern="$2"
  shift 2
  rm -f "$tmp/out.h5"
  local rc=0
  "$@" >"$tmp/stdout" 2>"$tmp/stderr" || rc=$?
  local lines
  lines=$(wc -l <"$tmp/stderr")
  if [[ $rc -ne 2 ]]; then fail "$what: exit $rc, expected 2 ($(head -c 300 "$tmp/stderr"))"; return; fi
  if [[ $lines -ne 1 ]]; then fail "$what: $lines lines on stderr, expected 1"; cat "$tmp/stderr" >&2; return; fi
  if ! grep -q -- "$pattern" "$tmp/stderr"; then fail "$what: stderr lacks '$pattern': $(cat "$tmp/stderr")"; return; fi
  if [[ -e "$tmp/out.h5" ]]; then fail "$what: an output was written"; return; fi
  pass "$what refused: $(cut -c1-160 "$tmp/stderr")"
}

# ---- The unedited copy of slotine_li_known_kinematics -------------------------------------------
"$ATC" law new sl_copy --dir "$tmp/sl" --from slotine_li_known_kinematics >/dev/null
t0=$(date +%s.%N)
"$ATC" law build "$tmp/sl" | tee "$tmp/build.txt"
t1=$(date +%s.%N)
echo "atc law build of the copy: $(awk -v a="$t0" -v b="$t1" 'BEGIN { print b - a }') s"
[[ -f "$tmp/sl/sl_copy.so" ]] || fail "no sl_copy.so"
grep -q "^sensitivity model: yes" "$tmp/build.txt" && pass "law build reports the copy's sensitivity model" \
  || fail "law build does not report a sensitivity model for the copy"
# The CMakeLists.txt atc law new wrote: configured, it writes the two units atc law build compiled,
# byte for byte (building with it then compiles the same module).
cmake -S "$tmp/sl" -B "$tmp/sl/cmake-build" -DCMAKE_CXX_COMPILER="$(sed -n 's/^cxx = //p' "$BUILD_TXT")" >"$tmp/cmake.txt" 2>&1 ||
  fail "the generated CMakeLists.txt does not configure: $(tail -3 "$tmp/cmake.txt")"
if cmp -s "$tmp/sl/build/sl_copy_module.cc" "$tmp/sl/cmake-build/sl_copy_module.cc" &&
   cmp -s "$tmp/sl/build/sl_copy_sensitivity.cc" "$tmp/sl/cmake-build/sl_copy_sensitivity.cc"; then
  pass "the generated CMakeLists.txt writes atc law build's two units"
else
  fail "the generated CMakeLists.txt writes other units than atc law build"
fi
# Its link line: the libraries after the objects (before them, libgcc_eh resolved nothing and the
# module missed _Unwind_Resume at load), with atc's flags.
link="$tmp/sl/cmake-build/CMakeFiles/sl_copy.dir/link.txt"
if [[ -f "$link" ]] && "$PYTHON" - "$link" "$(sed -n 's/^cxx_flags = //p' "$BUILD_TXT")" <<'PY'
import sys
words = open(sys.argv[1]).read().split()
objects = [i for i, w in enumerate(words) if w.endswith(".o")]
sys.exit(0 if len(objects) == 2 and words.index("-lgcc_eh") > max(objects) and
         all(f in words for f in sys.argv[2].split()) else 1)
PY
then pass "the generated CMakeLists.txt links as atc law build does"; else fail "the generated CMakeLists.txt's link line: $(cat "$link")"; fi

cat >"$tmp/run.ini" <<INI
[solver]
t_final = 3
INI
"$ATC" run --config "$tmp/run.ini" --controller.type=slotine_li_known_kinematics --output "$tmp/builtin.h5" -q
"$ATC" run --config "$tmp/run.ini" --controller.type=sl_copy --controller.law_path="$tmp/sl" --output "$tmp/module.h5" -q
if same "$tmp/builtin.h5" "$tmp/module.h5"; then pass "the unedited copy's run is the built-in law's bit for bit"; else fail "the copy's run differs from the built-in law's"; fi
ATC_LAW_PATH="$tmp/nowhere:$tmp/sl" "$ATC" run --config "$tmp/run.ini" --controller.type=sl_copy --output "$tmp/env.h5" -q
if same "$tmp/builtin.h5" "$tmp/env.h5"; then pass "found through ATC_LAW_PATH"; else fail "ATC_LAW_PATH run differs"; fi
hash=$("$PYTHON" -c "import h5py,sys; f=h5py.File(sys.argv[1],'r'); print(f.attrs['law_module_hash'].decode() if isinstance(f.attrs['law_module_hash'], bytes) else f.attrs['law_module_hash'])" "$tmp/module.h5")
[[ ${#hash} -eq 16 ]] && pass "provenance law_module_hash $hash" || fail "no law_module_hash in the provenance ('$hash')"

# ---- atc law check ---------------------------------------------------------------------------
if "$ATC" law check sl_copy --law-path "$tmp/sl" >"$tmp/check.txt"; then pass "atc law check passes the copy"; else fail "atc law check failed the copy"; cat "$tmp/check.txt" >&2; fi

# ---- atc sens and atc tune: the module's sensitivity model (its second unit) ---------------------
# The same gradients and the same tuning history as the built-in law's, bit for bit.
params=controller.kp,controller.alpha,initial.theta_d_hat[1],robot.m2,camera.x0[0]
"$ATC" sens --config "$tmp/run.ini" --controller.type=sl_copy --controller.law_path="$tmp/sl" --params "$params" \
  --costs tracking_ise,final_error,effort --json "$tmp/sens_m.json" >/dev/null
"$ATC" sens --config "$tmp/run.ini" --controller.type=slotine_li_known_kinematics --params "$params" \
  --costs tracking_ise,final_error,effort --json "$tmp/sens_b.json" >/dev/null
same_json() {  # A B KEYS...: the JSON files A and B hold the same values under KEYS (floats to the bit)
  "$PYTHON" - "$@" <<'PY'
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
keys = sys.argv[3:]
diff = [k for k in keys if k not in a or a.get(k) != b.get(k)]
print("differ:", diff) if diff else None
sys.exit(1 if diff else 0)
PY
}
if same_json "$tmp/sens_m.json" "$tmp/sens_b.json" params values status costs; then pass "atc sens: the copy's gradients are the built-in law's bit for bit"
else fail "atc sens: the copy's gradients differ from the built-in law's"; fi
cat >"$tmp/tune.ini" <<INI
[solver]
t_final = 1
[sweep]
runs = 2
seed = 3
initial.theta_d_hat = factor uniform 0.8 1.2
[tune]
parameters = controller.kp controller.alpha
lower = 0.1 1
upper = 10 100
transform = log
weights = tracking_ise 1
draws = 2
holdout = 2
optimizer = slsqp
max_evals = 3
INI
"$ATC" tune --config "$tmp/tune.ini" --controller.type=sl_copy --controller.law_path="$tmp/sl" --threads 2 --output "$tmp/tm.h5" \
  --json "$tmp/tune_m.json" -q
"$ATC" tune --config "$tmp/tune.ini" --controller.type=slotine_li_known_kinematics --threads 2 --output "$tmp/tb.h5" \
  --json "$tmp/tune_b.json" -q
same_tune() {  # A.h5 B.h5: every dataset of /tune the same (floats to the bit), but the CPU times
  "$PYTHON" - "$@" <<'PY'
import sys
import h5py
import numpy as np
a, b = (h5py.File(p, "r")["tune"] for p in sys.argv[1:3])
names = []
a.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
def same(x, y):
    x, y = x[()], y[()]
    if x.shape != y.shape or x.dtype != y.dtype:
        return False
    return x.tolist() == y.tolist() if x.dtype.kind == "O" else x.tobytes() == y.tobytes()
diff = [n for n in names if n != "history/cpu_seconds" and (n not in b or not same(a[n], b[n]))]
print("differ:", diff) if diff else None
sys.exit(1 if diff or len(names) < 10 else 0)
PY
}
if same_json "$tmp/tune_m.json" "$tmp/tune_b.json" parameters start result optimizer nlopt_status && same_tune "$tmp/tm.h5" "$tmp/tb.h5"; then
  pass "atc tune: the copy's history is the built-in law's bit for bit"
else fail "atc tune: the copy's history differs from the built-in law's"; fi
ATC_LAW_PATH="$tmp/sl" "$ATC" analyze "$tmp/tm.h5" >/dev/null && pass "analyze verifies the module's tuned held-out runs" \
  || fail "analyze of the module's tune output"

# ---- Sweeps: threads, MPI ranks, against the built-in law; analyze; run --from; compare ----------
cat >"$tmp/sweep.ini" <<INI
[solver]
t_final = 1
[sweep]
runs = 6
seed = 7
initial.theta_d_hat = factor uniform 0.5 1.5
INI
"$ATC" sweep --config "$tmp/sweep.ini" --controller.type=sl_copy --controller.law_path="$tmp/sl" --threads 1 --output "$tmp/s1.h5" -q
"$ATC" sweep --config "$tmp/sweep.ini" --controller.type=sl_copy --controller.law_path="$tmp/sl" --threads 2 --output "$tmp/s2.h5" -q
"$ATC" sweep --config "$tmp/sweep.ini" --controller.type=slotine_li_known_kinematics --threads 2 --output "$tmp/sb.h5" -q
same "$tmp/s1.h5" "$tmp/s2.h5" && pass "module sweep: 1 and 2 threads bit for bit" || fail "module sweep differs between 1 and 2 threads"
same "$tmp/s1.h5" "$tmp/sb.h5" && pass "module sweep = built-in sweep bit for bit" || fail "module sweep differs from the built-in law's"
# What the Slurm scripts do: shards (sweep --shard I/K), then atc merge, which finds the module by
# the shards' provenance (no ATC_LAW_PATH, no law_path: the merge has only the files).
for i in 0 1; do
  "$ATC" sweep --config "$tmp/sweep.ini" --controller.type=sl_copy --controller.law_path="$tmp/sl" --shard "$i/2" \
    --output "$tmp/shard$i.h5" -q
done
"$ATC" merge "$tmp/merged.h5" "$tmp/shard0.h5" "$tmp/shard1.h5" -q &&
  same "$tmp/s1.h5" "$tmp/merged.h5" && pass "module shards merged (by their provenance) = the one-process sweep bit for bit" \
  || fail "the module's shards do not merge into the one-process sweep"
if [[ -n "$MPI" && -x "$MPI" ]] && command -v mpirun >/dev/null; then
  OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 mpirun --oversubscribe -n 2 "$MPI" sweep --config "$tmp/sweep.ini" --controller.type=sl_copy \
    --controller.law_path="$tmp/sl" --output "$tmp/smpi.h5" -q
  same "$tmp/s1.h5" "$tmp/smpi.h5" && pass "module sweep on 2 MPI ranks bit for bit" || fail "module sweep differs on 2 MPI ranks"
  OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 mpirun --oversubscribe -n 2 "$MPI" tune --config "$tmp/tune.ini" --controller.type=sl_copy \
    --controller.law_path="$tmp/sl" --output "$tmp/tmpi.h5" -q
  same_tune "$tmp/tmpi.h5" "$tmp/tb.h5" && pass "module tune on 2 MPI ranks: the built-in law's history bit for bit" \
    || fail "module tune differs on 2 MPI ranks"
else
  echo "note: no atc-mpi/mpirun: the 2-rank sweep is not run"
fi
ATC_LAW_PATH="$tmp/sl" "$ATC" analyze "$tmp/s1.h5" >"$tmp/an.txt" && pass "analyze passes the module's sweep" || fail "analyze of the module sweep: $(tail -2 "$tmp/an.txt")"
"$ATC" analyze "$tmp/s1.h5" >/dev/null && pass "analyze finds the module by its recorded path" || fail "analyze did not find the module by its recorded path"
"$ATC" run --from "$tmp/s1.h5" --run 3 --output "$tmp/r3.h5" -q
"$ATC" run --from "$tmp/sb.h5" --run 3 --output "$tmp/rb3.h5" -q
same "$tmp/r3.h5" "$tmp/rb3.h5" && pass "run --from replays the module's run 3 as the built-in law's" || fail "run --from of the module differs"
"$ATC" sweep --config "$tmp/sweep.ini" --controller.type=sl_copy --controller.law_path="$tmp/sl" "--sweep.controller.kp=grid 1 2" \
  --threads 2 --output "$tmp/grid.h5" -q && pass "a grid sweep with the module" || fail "a grid sweep with the module"
if PYTHONPATH="$(dirname "$ATC")/../python" ATC_LAW_PATH="$tmp/sl" "$PYTHON" "$SRC/analysis/compare.py" "$tmp/sb.h5" "$tmp/s1.h5" --outdir "$tmp/cmp" >"$tmp/cmp.txt" 2>&1; then
  pass "analysis/compare.py compares the module's sweep with the built-in law's"
else
  fail "compare.py on the module sweep: $(tail -3 "$tmp/cmp.txt")"
fi

# ---- Provenance: a missing module, another module of the same name -------------------------------
mkdir -p "$tmp/moved" "$tmp/other"
cp "$tmp/sl/sl_copy.so" "$tmp/moved/sl_copy.so"
mv "$tmp/sl/sl_copy.so" "$tmp/sl/sl_copy.so.away"
refused "analyze, the module missing" "sl_copy" "$ATC" analyze "$tmp/s1.h5"
refused "run --from, the module missing" "sl_copy" "$ATC" run --from "$tmp/s1.h5" --run 1 --output "$tmp/out.h5"
refused "merge, the module missing" "sl_copy" "$ATC" merge "$tmp/out.h5" "$tmp/shard0.h5" "$tmp/shard1.h5"
# The same name, other bytes: a module rebuilt from an edited header.
"$ATC" law new sl_copy --dir "$tmp/other" --from slotine_li_known_kinematics >/dev/null
sed -i 's/one line for --help/one line for --help (edited)/; s/knows the camera (theta_d^; 9 states)/knows the camera, edited/' "$tmp/other/sl_copy.h"
"$ATC" law build "$tmp/other" -q --no-sensitivities
refused "analyze, another module of that name" "hash" env ATC_LAW_PATH="$tmp/other" "$ATC" analyze "$tmp/s1.h5"
refused "run --from, another module of that name" "hash" env ATC_LAW_PATH="$tmp/other" "$ATC" run --from "$tmp/s1.h5" --run 1 --output "$tmp/out.h5"
if ATC_LAW_PATH="$tmp/other" "$ATC" analyze "$tmp/s1.h5" --allow-law-mismatch >/dev/null 2>"$tmp/err"; then
  pass "--allow-law-mismatch lets another module of the name through ($(head -c 120 "$tmp/err"))"
else
  fail "--allow-law-mismatch did not let the module through"
fi
mv "$tmp/sl/sl_copy.so.away" "$tmp/sl/sl_copy.so"

# ---- Refusals at load --------------------------------------------------------------------------
CXX=$(sed -n 's/^cxx = //p' "$BUILD_TXT")
FLAGS=$(sed -n 's/^cxx_flags = //p' "$BUILD_TXT")
INCS=$(sed -n 's/^include = /-I/p' "$BUILD_TXT" | tr '\n' ' ')
forge() {  # forge NAME DEFINE...: $tmp/forged_NAME/NAME.so
  local name="$1"
  shift
  mkdir -p "$tmp/forged_$name"
  # shellcheck disable=SC2086
  "$CXX" $FLAGS -fPIC -shared $INCS "-DFORGE_TYPE=\"$name\"" "$@" "$SRC/tests/law/forged_module.cc" -o "$tmp/forged_$name/$name.so"
}
run_with() { "$ATC" run --config "$tmp/run.ini" --controller.type="$1" --controller.law_path="$tmp/forged_$1" --output "$tmp/out.h5" -q; }
forge f_version -DFORGE_VERSION && refused "a module of another atc version" "built against atc" run_with f_version
forge f_hash -DFORGE_HASH && refused "a module with another ABI hash" "ABI hash" run_with f_hash
forge f_flags -DFORGE_FLAGS && refused "a module with other flags" "with the flags" run_with f_flags
forge f_compiler -DFORGE_COMPILER && refused "a module of another compiler" "by the compiler" run_with f_compiler
forge f_features -DFORGE_FEATURES && refused "a module with other features" "with the features" run_with f_features
forge f_magic -DFORGE_MAGIC && refused "a module in another info layout" "layout" run_with f_magic
forge f_noinfo -DFORGE_NO_INFO && refused "a shared object that is no module" "atc_law_module_info" run_with f_noinfo
forge f_undef -DFORGE_UNDEFINED && refused "a module needing a symbol atc lacks" "undefined symbol" run_with f_undef
forge f_throws -DFORGE_THROWS && refused "a module whose registration throws" "threw while it was registered" run_with f_throws
forge f_named && cp "$tmp/forged_f_named/f_named.so" "$tmp/forged_f_named/f_other.so" &&
  refused "a module whose law has another name than its file" "registers controller.type = f_named" \
    "$ATC" run --config "$tmp/run.ini" --controller.type=f_other --controller.law_path="$tmp/forged_f_named" --output "$tmp/out.h5"
mkdir -p "$tmp/two_a" "$tmp/two_b"
cp "$tmp/sl/sl_copy.so" "$tmp/two_a/"
cp "$tmp/other/sl_copy.so" "$tmp/two_b/"
refused "two modules of one name" "two law modules" "$ATC" run --config "$tmp/run.ini" --controller.type=sl_copy \
  --controller.law_path="$tmp/two_a:$tmp/two_b" --output "$tmp/out.h5"
refused "two modules of one name (law_path and ATC_LAW_PATH)" "two law modules" env ATC_LAW_PATH="$tmp/two_b" "$ATC" run \
  --config "$tmp/run.ini" --controller.type=sl_copy --controller.law_path="$tmp/two_a" --output "$tmp/out.h5"
refused "atc sens on a module built --no-sensitivities" "without a sensitivity model" env ATC_LAW_PATH="$tmp/other" "$ATC" sens \
  --config "$tmp/run.ini" --controller.type=sl_copy --params controller.kp --output "$tmp/out.h5"
refused "atc tune on a module built --no-sensitivities" "without a sensitivity model" env ATC_LAW_PATH="$tmp/other" "$ATC" tune \
  --config "$tmp/tune.ini" --controller.type=sl_copy --output "$tmp/out.h5"
refused "no module of that name" "no nothere.so was found" "$ATC" run --config "$tmp/run.ini" --controller.type=nothere \
  --controller.law_path="$tmp/sl" --output "$tmp/out.h5"
# A real module whose law's constructor throws.
"$ATC" law new thrower --dir "$tmp/thrower" --from slotine_li_known_kinematics >/dev/null
"$PYTHON" - "$tmp/thrower/thrower.h" <<'PY'
import sys
p = sys.argv[1]
s = open(p).read()
old = ": gains_(gains), g_(g), theta_k_(theta_k) {}"
assert old in s
s = s.replace(old, ": gains_(gains), g_(g), theta_k_(theta_k) {\n    if (gains.kp > 0) throw std::runtime_error(\"thrower: this law refuses to be made\");\n  }")
s = s.replace("#include <limits>", "#include <limits>\n#include <stdexcept>", 1)
open(p, "w").write(s)
PY
"$ATC" law build "$tmp/thrower" -q --no-sensitivities
refused "a module whose law's constructor throws" "thrower: this law refuses to be made" "$ATC" run --config "$tmp/run.ini" \
  --controller.type=thrower --controller.law_path="$tmp/thrower" --output "$tmp/out.h5"
refused "a sweep with a module whose law's constructor throws" "refuses to be made" "$ATC" sweep --config "$tmp/sweep.ini" \
  --controller.type=thrower --controller.law_path="$tmp/thrower" --output "$tmp/out.h5"
# A module named as a built-in law.
mkdir -p "$tmp/shadow"
cp "$tmp/sl/sl_copy.so" "$tmp/shadow/slotine_li_known_kinematics.so"
"$ATC" run --config "$tmp/run.ini" --controller.type=slotine_li_known_kinematics --controller.law_path="$tmp/shadow" \
  --output "$tmp/shadowed.h5" -q && same "$tmp/builtin.h5" "$tmp/shadowed.h5" >/dev/null &&
  pass "a module file named as a built-in law is not loaded (the built-in law runs)" || fail "a module shadowed a built-in law"

# ---- atc law new / build: bad input ----------------------------------------------------------------
refused "law new of a built-in name" "built-in law" "$ATC" law new yih_wu_2020 --dir "$tmp/x1"
refused "law new of a bad name" "NAME = 'Bad-Name'" "$ATC" law new Bad-Name --dir "$tmp/x2"
refused "law new --from an unknown law" "allowed:" "$ATC" law new okname --dir "$tmp/x3" --from nosuchlaw
refused "law new without --dir" "--dir" "$ATC" law new okname
refused "law new over an existing law" "exists" "$ATC" law new sl_copy --dir "$tmp/sl"
mkdir -p "$tmp/empty"
refused "law build of a folder without a law" "expected one law header" "$ATC" law build "$tmp/empty"
mkdir -p "$tmp/broken"
"$ATC" law new broken --dir "$tmp/broken" >/dev/null
echo "this is not C++;" >>"$tmp/broken/broken.h"
cp "$tmp/sl/sl_copy.so" "$tmp/broken/keep.so"
rc=0
"$ATC" law build "$tmp/broken" >/dev/null 2>"$tmp/err" || rc=$?
[[ $rc -eq 2 && ! -e "$tmp/broken/broken.so" ]] && grep -q "the compiler failed" "$tmp/err" &&
  pass "law build of a header that does not compile: exit 2, no module" || fail "law build of broken C++: exit $rc"

if [[ $fails -gt 0 ]]; then
  echo "$fails check(s) failed" >&2
  exit 1
fi
echo "all law module checks passed"
