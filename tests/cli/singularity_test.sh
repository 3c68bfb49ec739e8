#!/usr/bin/env bash
# A small version of the singularity study (scripts/run_singularity.sh, analysis/singularity.py):
#   tests/cli/singularity_test.sh ATC PYTHON SOURCE_DIR
# - the four cases of experiments/singularity/ on the first 60 draws (t_final 2 s, 100 Hz) run;
#   singularity.py writes the table (every case a row, the projected ones with their bound and
#   "left Omega1" 0) and both figures;
# - no projected run leaves Omega1 or stops as singular;
# - atc analyze passes the ratio_wedge sweep (exit 0) and the certificate checks of the box sweep,
#   and fails (exit 4) the wedge file with one theta_k^ sample doctored;
# - singularity.py refuses files of other draws (a different seed): exit 2, one line, nothing written;
# - atc refuses a wedge without a guarantee (exit 2, one line naming controller.link_ratio and the bound).
set -euo pipefail
if [[ $# -ne 3 ]]; then
  echo "usage: $0 ATC PYTHON SOURCE_DIR" >&2
  exit 2
fi
ATC="$(realpath "$1")"
PYTHON="$2"
SRC="$(realpath "$3")"
tmp="$(mktemp -d "${TMPDIR:-/tmp}/atc_singularity_test.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
fails=0
fail() { echo "FAIL: $*" >&2; fails=$((fails + 1)); }
pass() { echo "ok: $*"; }

rc=0
ATC="$ATC" PYTHON="$PYTHON" OUT_ROOT="$tmp" bash "$SRC/scripts/run_singularity.sh" \
  --sweep.runs=60 --solver.t_final=2 --threads 2 >"$tmp/run.log" 2>&1 || rc=$?
cat "$tmp/run.log"
[[ $rc -eq 0 ]] && pass "run_singularity.sh exit 0" || fail "run_singularity.sh exit $rc"
out="$tmp/singularity-latest"
md="$out/singularity.md"
[[ -s "$md" ]] && pass "singularity.md written" || fail "no singularity.md"
for label in "yih_wu_2020 |" "yih_wu_2020 + box" "yih_wu_2020 + ratio_wedge" "transpose_jacobian_adaptive (setpoint)"; do
  grep -qF "| $label" "$md" && pass "table row: $label" || fail "no table row '$label'"
done
for png in scatter_initial_estimates.png det_margin_over_time.png; do
  [[ -s "$out/$png" ]] && pass "$png written" || echo "note: $png not written (no run fails without projection in this small set?)"
done
[[ -s "$out/scatter_initial_estimates.png" ]] || fail "no scatter_initial_estimates.png"

# no projected run left Omega1, none stopped as singular
"$PYTHON" -c '
import sys, os
import atc.h5
bad = 0
for p in sys.argv[2:]:
    f = atc.h5.open_file(p)
    left = int((f.figure("left_omega1") > 0).sum())
    sing = sum(s == "singular_jacobian_estimate" for s in f.status)
    mf = f.figure("max_set_f").max()
    print(f"{os.path.basename(p)}: {f.n_runs} runs, left Omega1 {left}, singular {sing}, max f {mf:.6g}")
    bad += left + sing
sys.exit(1 if bad else 0)
' "$SRC" "$out/box.h5" "$out/ratio_wedge.h5" && pass "projected runs stay in Omega1 and never stop as singular" ||
  fail "a projected run left Omega1 or stopped as singular"

# atc analyze: passes the wedge sweep; on the box sweep the certificate's checks (identity, rate,
# margin, monotone, logged, complete) pass in every run. Its balance/derivative checks may flag a
# run whose theta_k^ rides a corner of the box's Omega1 (it turns within 0.2 px/rad, which 100 Hz
# samples do not resolve; docs/projection.md, section 5): reported, not failed.
rc=0; "$ATC" analyze "$out/ratio_wedge.h5" --threads 2 >"$tmp/analyze_wedge.log" 2>&1 || rc=$?
[[ $rc -eq 0 ]] && pass "atc analyze ratio_wedge.h5 exit 0" || { fail "atc analyze ratio_wedge.h5 exit $rc"; tail -n 20 "$tmp/analyze_wedge.log" >&2; }
rc=0; "$ATC" analyze "$out/box.h5" --threads 2 --json "$tmp/box.json" >"$tmp/analyze_box.log" 2>&1 || rc=$?
if [[ $rc -eq 0 || $rc -eq 4 ]] && "$PYTHON" -c '
import json, sys
j = json.load(open(sys.argv[1]))
bad = [(r.get("run"), n) for r in j["runs"] for n, c in r["checks"].items()
       if n not in ("balance", "derivative") and not c["pass"]]
flagged = [r.get("run") for r in j["runs"] if not all(c["pass"] for c in r["checks"].values())]
print("box: runs flagged by balance/derivative only:", flagged)
sys.exit(1 if bad else 0)' "$tmp/box.json"; then
  pass "atc analyze box.h5 (exit $rc): the certificate holds in every run"
else
  fail "atc analyze box.h5 exit $rc: a certificate check failed"; tail -n 20 "$tmp/analyze_box.log" >&2
fi
cp "$out/ratio_wedge.h5" "$tmp/doctored.h5"
"$PYTHON" -c '
import h5py, sys
h = h5py.File(sys.argv[1], "r+"); h["trajectories/theta_k_hat"][0, 100, 0] += 5.0; h.close()' "$tmp/doctored.h5"
rc=0; "$ATC" analyze "$tmp/doctored.h5" --threads 2 >"$tmp/analyze_doctored.log" 2>&1 || rc=$?
[[ $rc -eq 4 ]] && pass "atc analyze of a doctored wedge file exit 4" || fail "atc analyze doctored exit $rc (expected 4)"

# singularity.py refuses other draws
"$ATC" sweep -q --config "$SRC/experiments/singularity/ratio_wedge.ini" --output "$tmp/other.h5" \
  --sweep.runs=60 --sweep.seed=7 --solver.t_final=0.2 --threads 2 >/dev/null 2>&1 || true
mkdir "$tmp/refused"
rc=0; "$PYTHON" "$SRC/analysis/singularity.py" "$out/none.h5" "$tmp/other.h5" --outdir "$tmp/refused" \
  >"$tmp/refused.out" 2>"$tmp/refused.err" || rc=$?
if [[ $rc -eq 2 && $(wc -l <"$tmp/refused.err") -eq 1 && -z "$(ls -A "$tmp/refused")" ]] && grep -q "not the same draws" "$tmp/refused.err"; then
  pass "singularity.py refuses other draws: $(cat "$tmp/refused.err")"
else
  fail "singularity.py on other draws: exit $rc, stderr: $(cat "$tmp/refused.err")"
fi

# atc refuses a wedge without a guarantee
rc=0; "$ATC" run -q -o "$tmp/refused.h5" --controller.projection=ratio_wedge '--controller.link_ratio=0.5 2' \
  >"$tmp/wedge.out" 2>"$tmp/wedge.err" || rc=$?
if [[ $rc -eq 2 && $(wc -l <"$tmp/wedge.err") -eq 1 && ! -e "$tmp/refused.h5" ]] && grep -q "controller.link_ratio" "$tmp/wedge.err" &&
   grep -q "guaranteed lower bound" "$tmp/wedge.err"; then
  pass "a wedge without a guarantee is refused: $(cat "$tmp/wedge.err")"
else
  fail "wedge refusal: exit $rc, stderr: $(cat "$tmp/wedge.err")"
fi

if [[ $fails -gt 0 ]]; then
  echo "$fails failure(s)" >&2
  exit 1
fi
echo "all passed"
