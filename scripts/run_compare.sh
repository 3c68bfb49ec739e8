#!/usr/bin/env bash
# Paired controller comparisons on the same draws (experiments/compare/): runs every
# experiments/compare/{tracking,setpoint}_<controller.type>.ini with `atc sweep`, then
# analysis/compare.py over each case. Writes a NEW folder results/compare-<UTC time>/ (nothing
# earlier is overwritten, nothing outside it is written; results/compare-latest points to it):
#   tracking/<type>.h5, setpoint/<type>.h5   the sweeps (and <type>.log: atc's summary)
#   tracking/compare.md, setpoint/compare.md the tables (also printed), beside the figures (ECDFs,
#                                            the failure map; PDF and PNG) and compare_failures.csv
#   configs/                                 copies of the INI files used
#
#   scripts/run_compare.sh [atc sweep options...]
#   scripts/run_compare.sh --sweep.runs=50 --solver.t_final=2    # a small run
#   scripts/run_compare.sh --threads 1 --output.save=full        # trajectories too (~240 MB per
#                                                                # 1000-run file; compare.py then
#                                                                # also draws error_vs_time)
# Every option is passed to every `atc sweep` (the same options as atc sweep; --threads defaults
# to nproc). ATC=path/to/atc picks the executable (default build/bin/atc of this tree);
# ATC_PYTHONPATH the Python package atc (default: python/ beside the folder of ATC, which the
# build stages); PYTHON the interpreter with numpy/scipy/h5py/matplotlib (default
# /usr/bin/python3); OUT_ROOT the folder of the results (default results); FIGURE_OPTIONS is
# passed to compare.py (e.g. "--format pdf --no-title").
# The first file of each case (yih_wu_2020, the paper's law) is the reference of the paired
# differences. Controller types the binary does not know (`atc run --help`) are skipped with a
# note. Exit 3, 4 or 5 of atc sweep (some runs failed / a run failed a Lyapunov check / runs not
# judged) is a result recorded in the file, not an error. Exit status: 0, or 1 if a sweep or compare.py failed
# otherwise (the others still run).
set -euo pipefail
cd "$(dirname "$0")/.."
ATC="${ATC:-build/bin/atc}"
PYTHON="${PYTHON:-/usr/bin/python3}"
OUT_ROOT="${OUT_ROOT:-results}"
ORDER=(yih_wu_2020 cheah_liu_slotine_2006 slotine_li_known_kinematics transpose_jacobian_adaptive)

if [[ ! -x "$ATC" ]]; then
  echo "run_compare.sh: $ATC not found or not executable (build first, or set ATC=)" >&2
  exit 1
fi
pydir="${ATC_PYTHONPATH:-$(dirname "$ATC")/../python}"
if [[ ! -f "$pydir/atc/study.py" ]]; then
  echo "run_compare.sh: no Python package atc in $pydir (cmake --build build stages it; or set ATC_PYTHONPATH=)" >&2
  exit 1
fi
export PYTHONPATH="$pydir${PYTHONPATH:+:$PYTHONPATH}"
read -r -a figure_options <<<"${FIGURE_OPTIONS:-}"
threads=(--threads "$(nproc)")  # unless the caller gives --threads
for a in "$@"; do
  case "$a" in --threads | --threads=*) threads=() ;; esac
done

# controller types this binary knows: the names listed under "controller types" in atc run --help
mapfile -t known < <("$ATC" run --help 2>&1 |
  awk '/^controller types/ {f = 1; next} f && /^  [A-Za-z0-9_]+( \(default\))?$/ {print $1}')
if [[ ${#known[@]} -eq 0 ]]; then
  echo "run_compare.sh: could not read the controller types from '$ATC run --help'" >&2
  exit 1
fi
is_known() { local t; for t in "${known[@]}"; do [[ "$t" == "$1" ]] && return 0; done; return 1; }

mkdir -p "$OUT_ROOT"
stamp="$(date -u +%Y%m%dT%H%M%SZ)"
out="$OUT_ROOT/compare-$stamp"
n=1
until mkdir "$out" 2>/dev/null; do  # never reuse a folder
  n=$((n + 1))
  out="$OUT_ROOT/compare-$stamp-$n"
  [[ $n -gt 100 ]] && { echo "run_compare.sh: cannot create $OUT_ROOT/compare-$stamp*" >&2; exit 1; }
done
mkdir "$out/configs"
echo "run_compare.sh: $out (atc: $ATC; knows: ${known[*]}; options: ${threads[*]} $*)"

status=0
for kind in tracking setpoint; do
  mkdir "$out/$kind"
  files=()
  for type in "${ORDER[@]}"; do
    ini="experiments/compare/${kind}_${type}.ini"
    [[ -f "$ini" ]] || continue
    if ! is_known "$type"; then
      echo "  $kind/$type: SKIPPED: $ATC does not know controller.type = $type yet"
      continue
    fi
    cp "$ini" "$out/configs/"
    h5="$out/$kind/$type.h5"
    rc=0
    "$ATC" sweep --config "$ini" --output "$h5" "${threads[@]}" "$@" >"$out/$kind/$type.log" 2>&1 || rc=$?
    case $rc in
      0) note="all runs ok" ;;
      3) note="some runs failed (a result, see the table)" ;;
      4) note="a run failed a Lyapunov check (a result, see the log)" ;;
      5) note="no run failed a check, some were not judged (outside the theory, or nothing judged: a result, see the log)" ;;
      *) note="FAILED (exit $rc): $(grep -m1 -i 'error' "$out/$kind/$type.log" || tail -n1 "$out/$kind/$type.log")"
         status=1 ;;
    esac
    echo "  $kind/$type: exit $rc, $note"
    if [[ $rc -eq 0 || $rc -eq 3 || $rc -eq 4 || $rc -eq 5 ]]; then files+=("$h5"); fi
  done
  if [[ ${#files[@]} -eq 0 ]]; then
    echo "  $kind: no sweep to compare"
    continue
  fi
  echo
  echo "== $kind =="
  "$PYTHON" analysis/compare.py "${files[@]}" --outdir "$out/$kind" "${figure_options[@]}" 2>"$out/$kind/compare.log" ||
    { rc=$?; echo "run_compare.sh: compare.py failed on $kind (exit $rc):" >&2; cat "$out/$kind/compare.log" >&2; status=1; }
  grep -h 'note:' "$out/$kind/compare.log" || true
  echo
done

ln -sfn "$(basename "$out")" "$OUT_ROOT/compare-latest"
echo "results: $out (tracking/ and setpoint/: HDF5 files, compare.md, figures)"
exit "$status"
