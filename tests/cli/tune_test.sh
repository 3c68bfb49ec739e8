#!/usr/bin/env bash
# atc tune on a small problem (the paper's run for 0.3 s, kp and kv, 3 training draws, 2 held out):
#   tests/cli/tune_test.sh ATC ATC_MPI PYTHON SOURCE_DIR      (ATC_MPI "" when not built)
# - the history (/tune/history: every evaluation's p, u, cost, gradient, constraints, failed
#   draws; not the CPU seconds) has the same bits on 1 and 2 threads, and on 1 and 2 MPI ranks;
# - a tune stopped after 3 evaluations (its journal kept) and resumed (--resume) has the same
#   history as the uninterrupted one;
# - the outputs: T.h5 is a sweep file of the held-out runs that atc analyze verifies (exit 0),
#   T.ini runs with atc run, --json has the issue's shape, lambda_min(A) matches (25) at the result;
# - bad [tune] input, exit 2 with one line on stderr naming the setting and nothing written:
#   an unknown key (in the file and on the command line), bounds that do not bracket the start,
#   empty bounds, a refused effect (camera.quantize), a parameter that is not differentiable, a
#   cost name that is not a cost, torque without a torque limit, no [sweep] section, a bad optimizer.
set -euo pipefail
if [[ $# -ne 4 ]]; then
  echo "usage: $0 ATC ATC_MPI PYTHON SOURCE_DIR" >&2
  exit 2
fi
ATC="$(realpath "$1")"
ATC_MPI="$2"
PYTHON="$3"
SRC="$(realpath "$4")"
tmp="$(mktemp -d "${TMPDIR:-/tmp}/atc_tune_test.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
fails=0
fail() { echo "FAIL: $*" >&2; fails=$((fails + 1)); }
pass() { echo "ok: $*"; }

cat > "$tmp/small.ini" <<'EOF'
[solver]
t_final = 0.3
[output]
rate_hz = 100
[sweep]
runs = 3
seed = 11
initial.theta_k_hat = factor uniform 0.8 1.2
[tune]
parameters = controller.kp controller.kv
lower = 0.1 0.01
upper = 10 1
weights = tracking_ise 1 effort 0.1
gain_margin = 0.05
draws = 3
holdout = 2
holdout_seed = 12
optimizer = slsqp
max_evals = 6
EOF

# tune NAME [atc tune options...]
tune() {
  local name="$1"; shift
  "$ATC" tune --config "$tmp/small.ini" --output "$tmp/$name.h5" --json "$tmp/$name.json" --quiet "$@"
}
# same_history A B: /tune/history of two files, bit for bit (every dataset but cpu_seconds)
same_history() {
  "$PYTHON" - "$1" "$2" <<'EOF'
import sys, h5py, numpy as np
a, b = (h5py.File(p, "r") for p in sys.argv[1:3])
ha, hb = a["tune/history"], b["tune/history"]
assert set(ha) == set(hb), (set(ha), set(hb))
n = 0
for k in ha:
    if k == "cpu_seconds":
        continue
    x, y = ha[k][()], hb[k][()]
    assert x.shape == y.shape, (k, x.shape, y.shape)
    if x.dtype.kind == "f":
        assert np.array_equal(x.view(np.uint64), y.view(np.uint64)), f"/tune/history/{k} differs"
    else:
        assert list(x) == list(y), f"/tune/history/{k} differs"
    n += x.size
for k in ("result", "start"):
    assert np.array_equal(a["tune"][k][()].view(np.uint64), b["tune"][k][()].view(np.uint64)), k
assert len(ha["cost"]) >= 3, "too few evaluations to compare"
print(f"{len(ha['cost'])} evaluations, {n} numbers the same")
EOF
}

tune t1 --threads 1 || fail "atc tune --threads 1 exited $?"
tune t2 --threads 2 || fail "atc tune --threads 2 exited $?"
if same_history "$tmp/t1.h5" "$tmp/t2.h5"; then pass "history on 1 and 2 threads: the same bits"; else fail "history differs between 1 and 2 threads"; fi

if [[ -n "$ATC_MPI" ]] && command -v mpirun > /dev/null; then
  # Without LeakSanitizer in the ranks (a sanitized build): it reports OpenMPI's own allocations
  # at exit and aborts the rank, as for the sweep's MPI tests (tests/cli/atc_sweep_test.cc).
  if ASAN_OPTIONS="${ASAN_OPTIONS:+$ASAN_OPTIONS:}detect_leaks=0" mpirun --allow-run-as-root --oversubscribe -n 2 "$ATC_MPI" tune --config "$tmp/small.ini" --output "$tmp/m2.h5" --quiet; then
    if same_history "$tmp/t1.h5" "$tmp/m2.h5"; then pass "history on 1 and 2 MPI ranks: the same bits"; else fail "history differs between 1 process and 2 MPI ranks"; fi
  else
    fail "mpirun -n 2 atc-mpi tune failed"
  fi
else
  echo "note: atc-mpi or mpirun not available: the MPI case is not run"
fi

# Interrupted after 3 evaluations, then resumed.
if tune r --threads 2 --testing-stop-after 3 2> "$tmp/stop.err"; then
  fail "--testing-stop-after 3 did not stop the tune"
else
  [[ -f "$tmp/r.h5.tune/journal" ]] || fail "the stopped tune left no journal"
  [[ ! -e "$tmp/r.h5" ]] || fail "the stopped tune wrote its output"
  lines=$(($(wc -l < "$tmp/r.h5.tune/journal") - 1))
  [[ $lines -eq 3 ]] || fail "the journal holds $lines evaluations, expected 3"
  if tune r --threads 1 --resume; then
    if same_history "$tmp/t1.h5" "$tmp/r.h5"; then pass "stopped after 3 evaluations and resumed: the same history"; else fail "the resumed history differs"; fi
    [[ ! -e "$tmp/r.h5.tune" ]] || fail "the finished tune left its work folder"
  else
    fail "atc tune --resume exited $?"
  fi
fi
# A tune whose folder is left is refused without --resume or --force.
mkdir "$tmp/x.h5.tune"
if tune x 2> "$tmp/x.err"; then fail "a left work folder was not refused"; else
  [[ $(wc -l < "$tmp/x.err") -eq 1 ]] && grep -q -- "--resume" "$tmp/x.err" && pass "a left work folder: one line naming --resume" || fail "left folder: $(cat "$tmp/x.err")"
fi

# The outputs.
"$ATC" analyze "$tmp/t1.h5" --quiet > "$tmp/analyze.out" 2>&1 && pass "atc analyze verifies the held-out runs of T.h5" || fail "atc analyze T.h5 exited $?: $(tail -3 "$tmp/analyze.out")"
[[ -f "$tmp/t1.ini" ]] || fail "no T.ini beside T.h5"
"$ATC" run --config "$tmp/t1.ini" --output "$tmp/one.h5" --quiet && pass "atc run --config T.ini runs" || fail "atc run --config T.ini exited $?"
"$PYTHON" - "$tmp/t1.json" "$tmp/t1.h5" "$tmp/t1.ini" <<'EOF' && pass "--json shape, T.ini's gains, lambda_min(A) of (25)" || fail "the outputs' contents"
import json, sys, h5py, numpy as np
j = json.load(open(sys.argv[1]))
assert j["parameters"] == ["controller.kp", "controller.kv"], j["parameters"]
for k in ("start", "result"):
    assert set(("values", "train_cost", "holdout_cost")) <= set(j[k]), j[k]
    assert len(j[k]["values"]) == 2
assert set(("with_gradient", "value_only")) <= set(j["evaluations"])
assert j["evaluations"]["with_gradient"] >= 1
f = h5py.File(sys.argv[2], "r")
t = f["tune"]
assert np.allclose(t["result"][()], j["result"]["values"], rtol=0, atol=0)
assert j["result"]["train_cost"] <= j["start"]["train_cost"], "the result costs more than the start"
kp, kv = j["result"]["values"]
alpha, lam = 10.0, 4.0
A = np.array([[alpha * kp, 0, -lam * kp / 2], [0, kv, -lam * kv / 2], [-lam * kp / 2, -lam * kv / 2, lam]])
lmin = np.linalg.eigvalsh(A)[0]
assert abs(lmin - t.attrs["lambda_min_result"]) <= 1e-12 * max(1, abs(lmin)), (lmin, t.attrs["lambda_min_result"])
ini = open(sys.argv[3]).read()
assert f"kp = {kp!r}" in ini.replace("kp = %.17g" % kp, f"kp = {kp!r}") or ("%.17g" % kp) in ini
assert len(f["runs"]) == 2 and f.attrs["kind"] in (b"sweep", "sweep")
assert len(t["holdout/draw"]) == 2
EOF

# Bad [tune] input: exit 2, one line naming the setting, nothing written.
bad() {
  local name="$1" want="$2"; shift 2
  rm -f "$tmp/bad.h5" "$tmp/bad.ini" "$tmp/bad.json"
  set +e
  "$ATC" tune --output "$tmp/bad.h5" --json "$tmp/bad.json" --quiet "$@" > "$tmp/bad.out" 2> "$tmp/bad.err"
  local code=$?
  set -e
  local lines
  lines=$(wc -l < "$tmp/bad.err")
  if [[ $code -ne 2 || $lines -ne 1 ]] || ! grep -q -- "$want" "$tmp/bad.err"; then
    fail "$name: exit $code, $lines line(s): $(cat "$tmp/bad.err")"
  elif [[ -e "$tmp/bad.h5" || -e "$tmp/bad.ini" || -e "$tmp/bad.json" || -e "$tmp/bad.h5.tune" ]]; then
    fail "$name: wrote output"
  else
    pass "$name: $(cat "$tmp/bad.err")"
  fi
}
variant() {  # variant NAME SED-EXPRESSION: a copy of small.ini
  sed -e "$2" "$tmp/small.ini" > "$tmp/$1.ini"
}
variant unknown 's/^max_evals = 6/max_evals = 6\nmax_eval = 3/'
bad "unknown key in [tune]" "unknown key 'tune.max_eval'" --config "$tmp/unknown.ini"
bad "unknown key on the command line" "unknown key 'tune.optimiser'" --config "$tmp/small.ini" --tune.optimiser=cobyla
variant bracket 's/^lower = 0.1 0.01/lower = 2 0.01/'
bad "bounds that do not bracket the start" "do not bracket the start controller.kp" --config "$tmp/bracket.ini"
bad "bounds that do not bracket the start (command line)" "do not bracket the start controller.kv" --config "$tmp/small.ini" --tune.upper="10 0.05"
bad "empty bounds" "are empty" --config "$tmp/small.ini" --tune.lower="0.1 0.01" --tune.upper="10 0.01"
bad "a refused effect: camera.quantize" "camera.quantize" --config "$tmp/small.ini" --camera.fps=250 --camera.quantize=true
bad "a parameter that is not differentiable" "is not a differentiable parameter" --config "$tmp/small.ini" --tune.parameters="controller.kp solver.rtol"
bad "a weight that is not a cost" "is not a cost" --config "$tmp/small.ini" --tune.weights="tracking_ise 1 speed 2"
bad "torque without a torque limit" "needs a torque limit" --config "$tmp/small.ini" --tune.torque=constraint
bad "an unknown optimizer" "allowed: slsqp" --config "$tmp/small.ini" --tune.optimizer=nelder_mead
bad "bounds-only optimizer with constraints" "takes bounds only" --config "$tmp/small.ini" --tune.optimizer=lbfgs
variant nosweep '/^\[sweep\]/,/^initial.theta_k_hat/d'
bad "no [sweep] section" "no" --config "$tmp/nosweep.ini"
bad "a bad draws count" "tune.draws" --config "$tmp/small.ini" --tune.draws=0
bad "log bounds through zero" "log needs lower > 0" --config "$tmp/small.ini" --tune.lower="0 0.01"

if [[ $fails -ne 0 ]]; then
  echo "$fails failure(s)" >&2
  exit 1
fi
echo "all passed"
