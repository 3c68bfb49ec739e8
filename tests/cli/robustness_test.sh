#!/usr/bin/env bash
# analysis/robustness.py on a tiny grid sweep of the built atc over keys every build has:
#   tests/cli/robustness_test.sh ATC PYTHON SOURCE_DIR
# - `[sweep] runs = 3`, controller.kp = grid 0.5 1, controller.alpha = grid 10 20,
#   solver.method = grid bdf adams (a word grid), theta_k^ drawn, t_final 0.2 s, save = summary;
# - robustness.py --facet solver.method --threshold-table exits 0, writes robustness.md (equal
#   to its stdout), robustness.json and two heat maps (PDF and PNG); its JSON (runs, ok runs,
#   successes, success fraction, runs per Lyapunov verdict, median final error per cell, the
#   threshold table) equals what check_robustness.py computes from /runs and /sweep with h5py alone;
# - without --facet, solver.method is reported as marginalised; --where solver.method=adams
#   keeps its 12 runs;
# - the same file made atc.run/3 with a figure ultimate_bound_px, every run outside the theory
#   and every third run failing a check (verified = 0): that figure is the bound, the runs
#   outside the theory are not judged, a run that failed a check is never a success;
# - the same with a /runs field verdict that contradicts verified: the field is what counts;
# - --format svg --no-title writes SVG maps only, without titles;
# - refusals, exit 2 with one line on stderr and nothing written: a missing key, a file without
#   grids, a non-atc HDF5 file, a file that is not HDF5, a missing file, a --where value no run has.
# About 10 s on an idle machine. The temporary folder is removed on exit.
set -euo pipefail
if [[ $# -ne 3 ]]; then
  echo "usage: $0 ATC PYTHON SOURCE_DIR" >&2
  exit 2
fi
ATC="$(realpath "$1")"
PYTHON="$2"
SRC="$(realpath "$3")"
ROB="$SRC/analysis/robustness.py"
CHECK="$SRC/tests/cli/check_robustness.py"
tmp="$(mktemp -d "${TMPDIR:-/tmp}/atc_robustness_test.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
fails=0
fail() { echo "FAIL: $*" >&2; fails=$((fails + 1)); }
pass() { echo "ok: $*"; }

cat >"$tmp/grid.ini" <<'EOF'
[solver]
t_final = 0.2
[output]
rate_hz = 100
save = summary
[sweep]
runs = 3
seed = 12
controller.kp = grid 0.5 1
controller.alpha = grid 10 20
solver.method = grid bdf adams
initial.theta_k_hat = factor uniform 0.8 1.2
EOF
G="$tmp/grid.h5"
rc=0
"$ATC" sweep --config "$tmp/grid.ini" --output "$G" --threads 2 -q || rc=$?
if [[ $rc -ne 0 && $rc -ne 3 && $rc -ne 4 && $rc -ne 5 ]]; then
  echo "FAIL: atc sweep exited $rc" >&2
  exit 1
fi
# a bound that splits some cells (final |x - x_d| is 55-180 px after 0.2 s)
PX=170
is_png() { [[ -s "$1" ]] && [[ "$(head -c 8 "$1" | od -An -tx1 | tr -d ' \n')" == 89504e470d0a1a0a ]]; }

# --- the facet map and its numbers
out="$tmp/out"
rc=0
"$PYTHON" "$ROB" "$G" --x controller.kp --y controller.alpha --facet solver.method \
  --success-px "$PX" --threshold-table --out "$out" >"$tmp/stdout.md" 2>"$tmp/stderr" || rc=$?
if [[ $rc -eq 0 ]]; then
  for f in robustness_success.png robustness_median_error.png; do
    is_png "$out/$f" || fail "$out/$f missing or not a PNG"
  done
  for f in robustness_success.pdf robustness_median_error.pdf; do
    [[ "$(head -c 4 "$out/$f" 2>/dev/null)" == "%PDF" ]] || fail "$out/$f missing or not a PDF"
  done
  cmp -s "$out/robustness.md" "$tmp/stdout.md" || fail "stdout differs from robustness.md"
  grep -qF "## Smallest controller.alpha with success < 0.9" "$out/robustness.md" ||
    fail "robustness.md has no threshold table"
  grep -q "ultimate bound of .*final_position_error" "$tmp/stderr" ||
    fail "stderr does not say the bound is final_position_error: $(cat "$tmp/stderr")"
  if "$PYTHON" "$CHECK" "$G" "$out/robustness.json" "$PX" 0.9 solver.method; then
    pass "facet map: the JSON agrees with /runs"
  else
    fail "facet map: robustness.json disagrees with /runs"
  fi
else
  fail "robustness.py exited $rc: $(cat "$tmp/stderr")"
fi

# --- without a facet: solver.method marginalised
rc=0
"$PYTHON" "$ROB" "$G" --x controller.kp --y controller.alpha --success-px "$PX" \
  --out "$tmp/marg" >/dev/null 2>"$tmp/stderr" || rc=$?
if [[ $rc -eq 0 ]] && grep -q "^Marginalised (runs pooled over): solver.method (bdf, adams)" "$tmp/marg/robustness.md" &&
   "$PYTHON" "$CHECK" "$G" "$tmp/marg/robustness.json" "$PX" 0.9; then
  pass "without --facet: solver.method marginalised, the JSON agrees with /runs"
else
  fail "without --facet: exit $rc: $(cat "$tmp/stderr")"
fi

# --- --where solver.method=adams: half the runs
rc=0
"$PYTHON" "$ROB" "$G" --x controller.kp --y controller.alpha --where solver.method=adams \
  --out "$tmp/where" >/dev/null 2>"$tmp/stderr" || rc=$?
runs="$("$PYTHON" -c 'import json,sys; print(json.load(open(sys.argv[1]))["runs"])' "$tmp/where/robustness.json" 2>/dev/null || echo '?')"
if [[ $rc -eq 0 && "$runs" == 12 ]]; then
  pass "--where solver.method=adams keeps 12 of 24 runs"
else
  fail "--where: exit $rc, runs $runs (want 12): $(cat "$tmp/stderr")"
fi

# --- an atc.run/3 file with the effects' figure ultimate_bound_px and /runs outside_theory
V3="$tmp/v3.h5"
"$PYTHON" - "$G" "$V3" <<'EOF'
import shutil, sys
import h5py, numpy as np
shutil.copy(sys.argv[1], sys.argv[2])
with h5py.File(sys.argv[2], "r+") as f:
    f.attrs["schema"] = "atc.run/3"
    runs = f["/runs"][()]
    extra = [] if "outside_theory" in runs.dtype.names else [("outside_theory", "<i4")]  # atc writes it since atc.run/3
    dt = np.dtype([(n, runs.dtype[n]) for n in runs.dtype.names] + extra)
    new = np.zeros(runs.shape, dt)
    for n in runs.dtype.names:
        new[n] = runs[n]
    new["outside_theory"] = 1
    new["verified"][::3] = 0  # every third run failed a check
    del f["/runs"]
    f["/runs"] = new
    names = [n.decode() for n in f["/figures/names"][()]] + ["ultimate_bound_px"]
    vals = f["/figures/values"][()]
    vals = np.column_stack([vals, np.linspace(0, 10, vals.shape[0])])
    del f["/figures/names"], f["/figures/values"]
    f["/figures/names"] = np.array(names, dtype=h5py.string_dtype())
    f["/figures/values"] = vals
EOF
rc=0
"$PYTHON" "$ROB" "$V3" --x controller.kp --y controller.alpha --facet solver.method \
  --threshold-table --out "$tmp/v3" >/dev/null 2>"$tmp/stderr" || rc=$?
if [[ $rc -eq 0 ]] && grep -q "ultimate bound of .*figure ultimate_bound_px" "$tmp/stderr" &&
   grep -q "median ult. bound" "$tmp/v3/robustness.md" &&
   "$PYTHON" "$CHECK" "$V3" "$tmp/v3/robustness.json" 5 0.9 solver.method; then
  pass "atc.run/3: the figure ultimate_bound_px is the bound, the JSON agrees"
else
  fail "atc.run/3: exit $rc: $(cat "$tmp/stderr")"
fi
verdicts="$("$PYTHON" -c 'import json,sys; c=json.load(open(sys.argv[1]))["cells"]; print(sum(x["n_pass"] for x in c), sum(x["n_fail"] for x in c), sum(x["n_not_judged"] for x in c))' "$tmp/v3/robustness.json" 2>/dev/null || echo '?')"
[[ "$verdicts" == "0 8 16" ]] && pass "atc.run/3: 0 pass, 8 fail, 16 not judged" ||
  fail "atc.run/3: verdicts (pass fail not_judged) $verdicts, want 0 8 16"

# --- a /runs field verdict wins over verified and outside_theory
VF="$tmp/verdict_field.h5"
"$PYTHON" - "$V3" "$VF" <<'EOF'
import shutil, sys
import h5py, numpy as np
shutil.copy(sys.argv[1], sys.argv[2])
with h5py.File(sys.argv[2], "r+") as f:
    runs = f["/runs"][()]
    dt = np.dtype([(n, runs.dtype[n]) for n in runs.dtype.names] + [("verdict", "S10")])
    new = np.zeros(runs.shape, dt)
    for n in runs.dtype.names:
        new[n] = runs[n]
    new["verdict"] = [b"pass", b"fail"] * (len(runs) // 2)
    del f["/runs"]
    f["/runs"] = new
EOF
rc=0
"$PYTHON" "$ROB" "$VF" --x controller.kp --y controller.alpha --facet solver.method \
  --threshold-table --out "$tmp/vf" >/dev/null 2>"$tmp/stderr" || rc=$?
if [[ $rc -eq 0 ]] && grep -q "verdicts of .*: /runs verdict" "$tmp/stderr" &&
   "$PYTHON" "$CHECK" "$VF" "$tmp/vf/robustness.json" 5 0.9 solver.method; then
  pass "a /runs field verdict is read, the JSON agrees"
else
  fail "/runs verdict: exit $rc: $(cat "$tmp/stderr")"
fi

# --- --format svg --no-title: SVG only, no title text
rc=0
"$PYTHON" "$ROB" "$G" --x controller.kp --y controller.alpha --title "TITLE_MARK" --format svg --no-title \
  --out "$tmp/svg" >/dev/null 2>"$tmp/stderr" || rc=$?
if [[ $rc -eq 0 && -s "$tmp/svg/robustness_success.svg" && ! -e "$tmp/svg/robustness_success.png" ]] &&
   ! grep -q "TITLE_MARK" "$tmp/svg/robustness_success.svg"; then
  pass "--format svg --no-title: SVG maps without the title"
else
  fail "--format svg --no-title: exit $rc: $(cat "$tmp/stderr"; ls "$tmp/svg" 2>/dev/null)"
fi

# --- refusals: exit 2, one line on stderr, nothing written
rc=0
"$ATC" sweep --output "$tmp/nogrid.h5" --runs 2 --solver.t_final=0.05 --output.save=summary -q || rc=$?
[[ $rc -eq 0 || $rc -eq 3 || $rc -eq 4 || $rc -eq 5 ]] || fail "atc sweep without grids exited $rc"
"$PYTHON" -c 'import h5py,sys; h5py.File(sys.argv[1], "w").attrs["schema"] = "other/1"' "$tmp/foreign.h5"
echo "not hdf5" >"$tmp/text.h5"
refuse() {  # WHAT PATTERN ARGS...
  local what="$1" pattern="$2" rc=0 lines
  shift 2
  "$PYTHON" "$ROB" "$@" --out "$tmp/refused" >"$tmp/refused.out" 2>"$tmp/refused.err" || rc=$?
  lines="$(wc -l <"$tmp/refused.err")"
  if [[ $rc -eq 2 && $lines -eq 1 && ! -s "$tmp/refused.out" && ! -e "$tmp/refused" ]] &&
     grep -q -- "$pattern" "$tmp/refused.err"; then
    pass "refuses $what: $(cat "$tmp/refused.err")"
  else
    fail "$what: exit $rc (want 2), $lines stderr lines (want 1), pattern '$pattern': $(cat "$tmp/refused.err")"
  fi
  rm -rf "$tmp/refused"
}
XY=(--x controller.kp --y controller.alpha)
refuse "a missing key" "no key controller.nope" "$G" --x controller.nope --y controller.alpha
refuse "a missing facet key" "no key camera.nope" "$G" "${XY[@]}" --facet camera.nope
refuse "a file without grids" "no grid keys" "$tmp/nogrid.h5" "${XY[@]}"
refuse "a non-atc HDF5 file" "not an atc run file" "$tmp/foreign.h5" "${XY[@]}"
refuse "a file that is not HDF5" "cannot read as HDF5" "$tmp/text.h5" "${XY[@]}"
refuse "a missing file" "no such file" "$tmp/missing.h5" "${XY[@]}"
refuse "a --where value no run has" "no run has that value" "$G" "${XY[@]}" --where solver.method=rk4
refuse "a random draw as an axis" "drawn at random" "$G" --x "initial.theta_k_hat[0]" --y controller.alpha

if [[ $fails -ne 0 ]]; then
  echo "$fails check(s) failed" >&2
  exit 1
fi
echo "all robustness.py checks passed"
