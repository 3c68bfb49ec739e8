#!/usr/bin/env bash
# Every study script's documented small run, as its header (and docs/studies.md) gives it:
#   tests/studies/small_runs_test.sh ATC PYTHON SOURCE_DIR
# - ATC=... scripts/run_paper.sh (an atc given: no setup, no build): exit 0, both paper runs and
#   every figure of plot_paper.py as PDF and PNG;
# - scripts/run_compare.sh --sweep.runs=50 --solver.t_final=2: exit 0, compare.md and the failure
#   map for the tracking and the set-point case;
# - scripts/run_robustness.sh --small: exit 0, the maps of every sweep (camera, camera_paper_gains
#   per pixel noise value, torque_grid), the single runs (friction_payload's payload moved to
#   0.5 s), and nothing written under the manual's figures; with --update-docs and DOCS=DIR the
#   success map is copied into DIR (STUDY=DIR with the torque grid alone);
# - scripts/run_singularity.sh --sweep.runs=40 --solver.t_final=3: exit 0, singularity.md.
# Every script writes into OUT_ROOT (a temporary folder, removed on exit) and nothing else: the
# tracked files under docs/ are byte for byte what they were. 45 s of CPU, so
# within about 45 s on 2 idle cores (ctest -L studies).
set -euo pipefail
if [[ $# -ne 3 ]]; then
  echo "usage: $0 ATC PYTHON SOURCE_DIR" >&2
  exit 2
fi
ATC="$(realpath "$1")"
PYTHON="$2"
SRC="$(realpath "$3")"
tmp="$(mktemp -d "${TMPDIR:-/tmp}/atc_studies_test.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT
fails=0
fail() { echo "FAIL: $*" >&2; fails=$((fails + 1)); }
pass() { echo "ok: $*"; }
export ATC PYTHON
docs_before="$(cd "$SRC" && find docs -type f -print0 | sort -z | xargs -0 sha256sum)"

# study NAME OUT_ROOT SCRIPT ARGS...: runs the script, its output in $tmp/NAME.log; its seconds
study() {
  local name="$1" root="$2" script="$3" rc=0 t0
  shift 3
  t0=$(date +%s%N)
  OUT_ROOT="$root" bash "$SRC/scripts/$script" "$@" >"$tmp/$name.log" 2>&1 || rc=$?
  echo "$name: exit $rc in $(( ($(date +%s%N) - t0) / 1000000 )) ms"
  if [[ $rc -ne 0 ]]; then
    fail "$script $* exited $rc:"
    tail -n 20 "$tmp/$name.log" >&2
    return 1
  fi
}
have() {  # have FILE...: each exists and is not empty
  local f
  for f in "$@"; do [[ -s "$f" ]] || { fail "missing: $f"; return 1; }; done
}

# --- the paper's runs and figures
if study paper "$tmp/paper" run_paper.sh; then
  grep -q "ready in .* (ATC=.* given: no setup, no build)" "$tmp/paper.log" ||
    fail "run_paper.sh did not say it skipped the setup and the build: $(head -n 2 "$tmp/paper.log")"
  p="$tmp/paper/paper-latest"
  figs=()
  for k in task_path position_error velocity_error dynamic_estimates kinematic_estimates \
           observer_position_error observer_velocity_error torques lyapunov; do
    for run in paper_tracking paper_setpoint; do
      figs+=("$p/figures/${run}_$k.pdf" "$p/figures/${run}_$k.png")
    done
  done
  have "$p/paper_tracking.h5" "$p/paper_setpoint.h5" "${figs[@]}" &&
    pass "run_paper.sh: both runs, ${#figs[@]} figure files (PDF and PNG)"
fi

# --- paired comparisons
if study compare "$tmp/compare" run_compare.sh --sweep.runs=50 --solver.t_final=2; then
  c="$tmp/compare/compare-latest"
  have "$c/tracking/compare.md" "$c/setpoint/compare.md" "$c/tracking/failure_map.png" \
       "$c/setpoint/failure_map.pdf" "$c/tracking/compare_failures.csv" &&
    grep -q "^## Where the laws fail" "$c/tracking/compare.md" &&
    pass "run_compare.sh --sweep.runs=50 --solver.t_final=2: both cases, tables and failure maps"
fi

# --- robustness: the small run, nothing under docs/
if study robustness "$tmp/robustness" run_robustness.sh --small; then
  r="$tmp/robustness/latest"
  maps=()
  for d in camera/pixel_noise_0 camera/pixel_noise_0.3 camera_paper_gains/pixel_noise_0 \
           camera_paper_gains/pixel_noise_0.3 torque_grid; do
    maps+=("$r/$d/robustness.md" "$r/$d/robustness_success.pdf" "$r/$d/robustness_success.png")
  done
  have "${maps[@]}" "$r/torque.h5" "$r/torque_paper_gains.h5" "$r/friction_payload.h5" &&
    grep -q "| fail |" "$r/torque_grid/robustness.md" &&
    pass "run_robustness.sh --small: every sweep's maps with verdicts, the single runs"
  ! grep -q "figure: " "$tmp/robustness.log" || fail "run_robustness.sh --small copied figures: $(grep 'figure: ' "$tmp/robustness.log")"
fi
# --update-docs copies the success maps into DOCS (here a temporary folder; the torque grid alone)
mkdir "$tmp/study"
cp "$SRC/experiments/robustness/torque_grid.ini" "$tmp/study/"
if STUDY="$tmp/study" DOCS="$tmp/docs" study robustness_update "$tmp/robustness_update" run_robustness.sh \
     --small --update-docs; then
  have "$tmp/docs/figures/robustness_torque_grid_success.png" &&
    pass "run_robustness.sh --small --update-docs: the torque grid's success map copied into DOCS"
fi

# --- singularity
if study singularity "$tmp/singularity" run_singularity.sh --sweep.runs=40 --solver.t_final=3; then
  have "$tmp/singularity/singularity-latest/singularity.md" \
       "$tmp/singularity/singularity-latest/scatter_initial_estimates.pdf" &&
    pass "run_singularity.sh --sweep.runs=40 --solver.t_final=3: the table and figures"
fi

docs_after="$(cd "$SRC" && find docs -type f -print0 | sort -z | xargs -0 sha256sum)"
[[ "$docs_before" == "$docs_after" ]] && pass "the files under docs/ are unchanged" ||
  fail "a study script changed files under docs/: $(diff <(echo "$docs_before") <(echo "$docs_after") | head -n 5)"

if [[ $fails -ne 0 ]]; then
  echo "$fails check(s) failed" >&2
  exit 1
fi
echo "every study script's small run works"
