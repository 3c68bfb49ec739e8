#!/usr/bin/env bash
# analysis/compare.py on small paired sweeps of the built atc:
#   tests/cli/compare_test.sh ATC PYTHON SOURCE_DIR
# - tracking (experiments/compare/tracking_*.ini, 12 runs, t_final 1 s): yih_wu_2020 against
#   slotine_li_known_kinematics and every other tracking type the binary knows; compare.py
#   exits 0, writes every figure (PDF and PNG) and compare.md, prints the same table on stdout, and its
#   median final |x - x_d| equals the one of atc sweep's own summary (same quantile definition);
#   where each law fails (the matrix, the patterns, compare_failures.csv, the mutual information
#   that picks the failure map's two draw columns) equals what check_compare_failures.py
#   computes from /runs and /sweep with h5py and SciPy alone;
# - set-point (experiments/compare/setpoint_*.ini): every set-point type the binary knows;
# - save = full: compare.py also draws error_vs_time; with --format svg --no-title --tmin 0.5 it
#   writes SVG only, without titles, error_vs_time from t = 0.5 s;
# - a draw only one file has (appended to the spec list) is noted and not compared (exit 0);
# - refusals, exit 2 with exactly one line on stderr naming the difference and nothing written:
#   a different seed, a different trajectory, a different run count, a file named twice, a
#   missing file.
# Types the binary does not know yet (`atc run --help`) are skipped with a note. The temporary
# folder is removed on exit.
set -euo pipefail
if [[ $# -ne 3 ]]; then
  echo "usage: $0 ATC PYTHON SOURCE_DIR" >&2
  exit 2
fi
ATC="$(realpath "$1")"
PYTHON="$2"
SRC="$(realpath "$3")"
COMPARE="$SRC/analysis/compare.py"
tmp="$(mktemp -d "${TMPDIR:-/tmp}/atc_compare_test.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
fails=0
fail() { echo "FAIL: $*" >&2; fails=$((fails + 1)); }
pass() { echo "ok: $*"; }

SMALL=(--sweep.runs=12 --solver.t_final=1 --threads 2)
mapfile -t known < <("$ATC" run --help 2>&1 |
  awk '/^controller types/ {f = 1; next} f && /^  [A-Za-z0-9_]+( \(default\))?$/ {print $1}')
is_known() { local t; for t in "${known[@]}"; do [[ "$t" == "$1" ]] && return 0; done; return 1; }
for t in yih_wu_2020 slotine_li_known_kinematics; do
  is_known "$t" || { echo "FAIL: $ATC does not list controller type $t" >&2; exit 1; }
done
echo "controller types of $ATC: ${known[*]}"

# sweep NAME INI [atc options...]: a small sweep into $tmp/NAME.h5; exit 3/4 are results
sweep() {
  local name="$1" ini="$2" rc=0
  shift 2
  "$ATC" sweep --config "$ini" --output "$tmp/$name.h5" "${SMALL[@]}" "$@" >"$tmp/$name.log" 2>&1 || rc=$?
  if [[ $rc -ne 0 && $rc -ne 3 && $rc -ne 4 && $rc -ne 5 ]]; then
    fail "atc sweep $name exited $rc: $(tail -n1 "$tmp/$name.log")"
    return 1
  fi
}

# the files of one case, yih_wu_2020 first
case_files() {  # CASE -> prints h5 paths, runs the sweeps
  local kind="$1" t ini
  for t in yih_wu_2020 cheah_liu_slotine_2006 slotine_li_known_kinematics transpose_jacobian_adaptive; do
    ini="$SRC/experiments/compare/${kind}_$t.ini"
    [[ -f "$ini" ]] || continue
    if ! is_known "$t"; then
      echo "note: $kind/$t skipped: the binary does not know it yet" >&2
      continue
    fi
    sweep "${kind}_$t" "$ini" && echo "$tmp/${kind}_$t.h5"
  done
}

FIGS=(ecdf_final_position_error.png ecdf_convergence_time.png ecdf_theta_k_rel_error.png
      ecdf_peak_tau.png ecdf_control_effort.png failure_map.png)
CHECK="$SRC/tests/cli/check_compare_failures.py"

# check_outputs DIR STDOUT FILES...: every figure is a PNG, compare.md is there and was printed
check_outputs() {
  local dir="$1" out="$2" f
  shift 2
  for f in "${FIGS[@]}"; do
    if [[ -s "$dir/$f" ]] && [[ "$(head -c 8 "$dir/$f" | od -An -tx1 | tr -d ' \n')" == 89504e470d0a1a0a ]]; then
      :
    else
      fail "$dir/$f missing or not a PNG"
    fi
    [[ "$(head -c 4 "$dir/${f%.png}.pdf" 2>/dev/null)" == "%PDF" ]] || fail "$dir/${f%.png}.pdf missing or not a PDF"
  done
  [[ -s "$dir/compare.md" ]] || fail "$dir/compare.md missing"
  cmp -s "$dir/compare.md" "$out" || fail "stdout of compare.py differs from $dir/compare.md"
  for f in "## Outcomes" "## Over the successful runs" "## Paired against yih_wu_2020"; do
    grep -qF "$f" "$dir/compare.md" || fail "$dir/compare.md lacks '$f'"
  done
  for f in "$@"; do
    local c
    c="$("$PYTHON" -c 'import h5py,sys; print(h5py.File(sys.argv[1],"r").attrs["controller"])' "$f" 2>/dev/null)" || c="?"
    grep -q "^| $c |" "$dir/compare.md" || fail "$dir/compare.md has no row for $c"
  done
}

# --- tracking
mapfile -t tracking < <(case_files tracking)
if [[ ${#tracking[@]} -ge 2 ]]; then
  rc=0
  "$PYTHON" "$COMPARE" "${tracking[@]}" --outdir "$tmp/out_tracking" >"$tmp/tracking.md" 2>"$tmp/tracking.err" || rc=$?
  if [[ $rc -eq 0 ]]; then
    check_outputs "$tmp/out_tracking" "$tmp/tracking.md" "${tracking[@]}"
    # the median final |x - x_d| of yih_wu_2020: atc's summary (%.3g) and compare.md's cell
    atc_med="$(awk '/final \|x - x_d\|/ {print $6; exit}' "$tmp/tracking_yih_wu_2020.log")"
    md_med="$(awk -F'|' '$2 == " yih_wu_2020 " && $3 ~ / \/ / {split($3, a, " "); print a[1]; exit}' "$tmp/tracking.md")"
    if [[ -n "$atc_med" && "$atc_med" == "$md_med" ]]; then
      pass "tracking: ${#tracking[@]} controllers; median final error $md_med px as atc sweep's summary"
    else
      fail "median final |x - x_d|: atc sweep says '$atc_med', compare.md '$md_med'"
    fi
    if "$PYTHON" "$CHECK" "$tmp/out_tracking" "${tracking[@]}"; then
      pass "tracking: where each law fails agrees with /runs and /sweep"
    else
      fail "tracking: where each law fails disagrees with /runs and /sweep"
    fi
  else
    fail "compare.py on tracking exited $rc: $(cat "$tmp/tracking.err")"
  fi
else
  fail "fewer than two tracking sweeps"
fi

# --- set-point
mapfile -t setpoint < <(case_files setpoint)
rc=0
"$PYTHON" "$COMPARE" "${setpoint[@]}" --outdir "$tmp/out_setpoint" >"$tmp/setpoint.md" 2>"$tmp/setpoint.err" || rc=$?
if [[ $rc -eq 0 ]]; then
  check_outputs "$tmp/out_setpoint" "$tmp/setpoint.md" "${setpoint[@]}"
  pass "set-point: ${#setpoint[@]} controllers"
  "$PYTHON" "$CHECK" "$tmp/out_setpoint" "${setpoint[@]}" && pass "set-point: where each law fails agrees" ||
    fail "set-point: where each law fails disagrees with /runs and /sweep"
else
  fail "compare.py on set-point exited $rc: $(cat "$tmp/setpoint.err")"
fi

# --- save = full: the trajectory figure as well
T="$SRC/experiments/compare/tracking"
sweep full_yw "${T}_yih_wu_2020.ini" --output.save=full
sweep full_sl "${T}_slotine_li_known_kinematics.ini" --output.save=full
rc=0
"$PYTHON" "$COMPARE" "$tmp/full_yw.h5" "$tmp/full_sl.h5" --outdir "$tmp/out_full" >"$tmp/full.md" 2>"$tmp/full.err" || rc=$?
if [[ $rc -eq 0 && -s "$tmp/out_full/error_vs_time.png" ]]; then
  check_outputs "$tmp/out_full" "$tmp/full.md" "$tmp/full_yw.h5" "$tmp/full_sl.h5"
  pass "save = full: error_vs_time.png"
else
  fail "save = full: compare.py exited $rc or no error_vs_time.png: $(cat "$tmp/full.err")"
fi
rc=0
"$PYTHON" "$COMPARE" "$tmp/full_yw.h5" "$tmp/full_sl.h5" --outdir "$tmp/out_svg" --format svg --no-title --tmin 0.5 \
  >/dev/null 2>"$tmp/svg.err" || rc=$?
if [[ $rc -eq 0 && -s "$tmp/out_svg/error_vs_time.svg" && -z "$(ls "$tmp/out_svg" | grep -E '\.(png|pdf)$')" ]] &&
   ! grep -q "over each controller's ok runs -->" "$tmp/out_svg/error_vs_time.svg" &&
   ! grep -q "ECDF of" "$tmp/out_svg/ecdf_peak_tau.svg"; then
  pass "--format svg --no-title --tmin 0.5: SVG only, no titles"
else
  fail "--format svg --no-title: exit $rc: $(cat "$tmp/svg.err"; ls "$tmp/out_svg" 2>/dev/null | tr '\n' ' ')"
fi

# --- a draw only one file has: noted, not compared (solver.* sorts after initial.*, so the
# common draws stay the same)
sweep extra_key "${T}_yih_wu_2020.ini" "--sweep.solver.max_steps=uniform 900000 1000000"
rc=0
"$PYTHON" "$COMPARE" "$tmp/tracking_yih_wu_2020.h5" "$tmp/extra_key.h5" --outdir "$tmp/out_extra" >/dev/null 2>"$tmp/extra.err" || rc=$?
if [[ $rc -eq 0 ]] && grep -q "solver.max_steps is only in" "$tmp/extra.err"; then
  pass "a draw only one file has is noted and not compared"
else
  fail "extra draw key: exit $rc, stderr: $(cat "$tmp/extra.err")"
fi

# --- refusals: exit 2, one line naming the difference, nothing written
sweep seed "${T}_slotine_li_known_kinematics.ini" --sweep.seed=2021
sweep radius "${T}_slotine_li_known_kinematics.ini" "--trajectory.radius=100 150"
# (10 runs in SMALL itself: --runs with SMALL's --sweep.runs on one command line is refused)
small=("${SMALL[@]}")
SMALL=("${SMALL[@]/--sweep.runs=12/--sweep.runs=10}")
sweep runs "${T}_slotine_li_known_kinematics.ini"
SMALL=("${small[@]}")
refuse() {  # WHAT PATTERN FILES...
  local what="$1" pattern="$2" rc=0
  shift 2
  "$PYTHON" "$COMPARE" "$@" --outdir "$tmp/refused" >"$tmp/refused.out" 2>"$tmp/refused.err" || rc=$?
  local lines
  lines="$(wc -l <"$tmp/refused.err")"
  if [[ $rc -eq 2 && $lines -eq 1 && ! -s "$tmp/refused.out" && ! -e "$tmp/refused" ]] &&
     grep -q -- "$pattern" "$tmp/refused.err"; then
    pass "refuses $what: $(cat "$tmp/refused.err")"
  else
    fail "$what: exit $rc (want 2), $lines stderr lines (want 1), pattern '$pattern': $(cat "$tmp/refused.err")"
  fi
  rm -rf "$tmp/refused"
}
A="$tmp/tracking_yih_wu_2020.h5"
refuse "a different seed" "draws differ" "$A" "$tmp/seed.h5"
refuse "a different trajectory" "trajectory.radius" "$A" "$tmp/radius.h5"
refuse "a different run count" "10 runs" "$A" "$tmp/runs.h5"
refuse "a different run count (third file)" "10 runs" "$A" "$tmp/tracking_slotine_li_known_kinematics.h5" "$tmp/runs.h5"
refuse "a file named twice" "named twice" "$A" "$A"
refuse "a missing file" "no such file" "$A" "$tmp/missing.h5"

if [[ $fails -ne 0 ]]; then
  echo "$fails check(s) failed" >&2
  exit 1
fi
echo "all compare.py checks passed"
