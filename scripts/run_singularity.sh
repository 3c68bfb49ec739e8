#!/usr/bin/env bash
# The singularity study (experiments/singularity/): the same 1000 draws of
# experiments/mc_initial_estimates.ini without projection, with the box (+-20 % around the truth),
# with the ratio wedge (rho in [0.9, 1.6], floors 0.2 x truth), and transpose_jacobian_adaptive
# on the set point for reference; then analysis/singularity.py over them. Writes a NEW folder
# results/singularity-<UTC time>/ (results/singularity-latest points to it) and nothing outside it:
#   <case>.h5, <case>.log          the sweeps and atc's summaries
#   singularity.md                 the table (also printed), the runs that still fail and why
#   scatter_initial_estimates, det_margin_over_time   the figures, PDF and PNG
#   configs/                       copies of the INI files used
#
#   scripts/run_singularity.sh [atc sweep options...]
#   scripts/run_singularity.sh --sweep.runs=40 --solver.t_final=3     # a small run
# Every option is passed to every `atc sweep` (--threads defaults to nproc). ATC=path/to/atc
# (default build/bin/atc), ATC_PYTHONPATH (the Python package atc; default: python/ beside the
# folder of ATC, which the build stages), PYTHON (default /usr/bin/python3), OUT_ROOT (default
# results), FIGURE_OPTIONS (passed to singularity.py, e.g. "--format pdf --no-title"). Exit 3, 4 or
# 5 of atc sweep (some runs failed / a run failed a Lyapunov check / runs not judged) is a result
# recorded in the file, not an error. Exit status: 0, or 1 if a sweep or singularity.py failed
# otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."
ATC="${ATC:-build/bin/atc}"
PYTHON="${PYTHON:-/usr/bin/python3}"
CASES=(none box ratio_wedge transpose_setpoint)
OUT_ROOT="${OUT_ROOT:-results}"

if [[ ! -x "$ATC" ]]; then
  echo "run_singularity.sh: $ATC not found or not executable (build first, or set ATC=)" >&2
  exit 1
fi
pydir="${ATC_PYTHONPATH:-$(dirname "$ATC")/../python}"
if [[ ! -f "$pydir/atc/study.py" ]]; then
  echo "run_singularity.sh: no Python package atc in $pydir (cmake --build build stages it; or set ATC_PYTHONPATH=)" >&2
  exit 1
fi
export PYTHONPATH="$pydir${PYTHONPATH:+:$PYTHONPATH}"
read -r -a figure_options <<<"${FIGURE_OPTIONS:-}"
threads=(--threads "$(nproc)")
for a in "$@"; do
  case "$a" in --threads | --threads=*) threads=() ;; esac
done
mkdir -p "$OUT_ROOT"
stamp="$(date -u +%Y%m%dT%H%M%SZ)"
out="$OUT_ROOT/singularity-$stamp"
n=1
until mkdir "$out" 2>/dev/null; do
  n=$((n + 1))
  out="$OUT_ROOT/singularity-$stamp-$n"
  [[ $n -gt 100 ]] && { echo "run_singularity.sh: cannot create $OUT_ROOT/singularity-$stamp*" >&2; exit 1; }
done
mkdir "$out/configs"
echo "run_singularity.sh: $out (atc: $ATC; options: ${threads[*]} $*)"
status=0
files=()
for c in "${CASES[@]}"; do
  ini="experiments/singularity/$c.ini"
  cp "$ini" "$out/configs/"
  rc=0
  start=$(date +%s)
  "$ATC" sweep --config "$ini" --output "$out/$c.h5" "${threads[@]}" "$@" >"$out/$c.log" 2>&1 || rc=$?
  case $rc in
    0) note="all runs ok" ;;
    3) note="some runs failed (a result, see the table)" ;;
    4) note="a run failed a Lyapunov check (a result, see the log)" ;;
    5) note="no run failed a check, some were not judged (outside the theory, or nothing judged: a result, see the log)" ;;
    *) note="FAILED (exit $rc): $(grep -m1 -i 'error' "$out/$c.log" || tail -n1 "$out/$c.log")"; status=1 ;;
  esac
  echo "  $c: exit $rc, $note ($(($(date +%s) - start)) s)"
  if [[ $rc -eq 0 || $rc -eq 3 || $rc -eq 4 || $rc -eq 5 ]]; then files+=("$out/$c.h5"); fi
done
if [[ ${#files[@]} -ge 2 ]]; then
  "$PYTHON" analysis/singularity.py "${files[@]}" --outdir "$out" "${figure_options[@]}" 2>"$out/singularity.log" ||
    { rc=$?; echo "run_singularity.sh: singularity.py failed (exit $rc):" >&2; cat "$out/singularity.log" >&2; status=1; }
  grep -h 'note:' "$out/singularity.log" || true
fi
ln -sfn "$(basename "$out")" "$OUT_ROOT/singularity-latest"
echo "results: $out"
exit "$status"
