#!/usr/bin/env bash
# The robustness studies (experiments/robustness/, docs/robustness.md and docs/effects.md): the
# camera sweeps (camera.ini with gentle gains, camera_paper_gains.ini with the paper's; fps x
# latency frames x pixel noise x innovation, 100 draws per grid point) and the torque grid
# (torque_grid.ini: tau_max 30, 45, 60 N m per joint, 20 draws per grid point) with `atc sweep`,
# the single runs torque.ini, torque_paper_gains.ini and friction_payload.ini with `atc run`, then
# analysis/robustness.py on each sweep: for a camera sweep one map per pixel noise value
# (--where camera.pixel_noise=V), x = camera.fps, y = camera.latency_frames, one panel per
# camera.innovation, with the table of the latency at which success falls below 90 %; for the
# torque grid one map, x = actuator.tau_max[0], y = actuator.tau_max[1]. Every map shows per cell
# the success fraction and the Lyapunov verdicts (pass / fail / not judged).
# Writes a NEW folder results/robustness/<UTC time>/ (results/robustness/latest points to it) and
# nothing outside it:
#   <study>.h5, <study>.log                    the sweeps and runs, atc's summaries
#   <camera study>/pixel_noise_<V>/            robustness.md (also printed), robustness.json, the
#   torque_grid/                               maps robustness_success and robustness_median_error
#                                              (PDF and PNG), robustness.log (its notes)
#   configs/                                   copies of the INI files used
#
#   scripts/run_robustness.sh [--small] [--update-docs] [atc options...]
#   scripts/run_robustness.sh --small        # a small run (about 30 s on 2 cores): every sweep with
#                                            # 1 draw per grid point and every run to t = 1 s (the
#                                            # payload of friction_payload.ini at t = 0.5 s)
# --small adds --sweep.runs=1 (sweeps), --solver.t_final=1 and, for friction_payload,
# --robot.payload_time=0.5, unless the same key is given. --update-docs also copies the success maps
# (PNG) into the figures of the manual, which are tracked files: docs/robustness_camera_success.png
# (camera.ini, the first pixel noise value), docs/robustness_camera_success_pixel_noise_<V>.png
# (the other values), docs/robustness_camera_paper_gains_success.png (camera_paper_gains.ini, the
# first value) and docs/figures/robustness_torque_grid_success.png. Without it nothing under docs/
# is written.
# Options --SECTION.KEY=VALUE go to every atc command; the others (--threads, --runs, --seed,
# ...) to atc sweep only; --threads defaults to nproc. A run shorter than robot.payload_time (5 s
# in friction_payload.ini) is refused by atc: give --robot.payload_time=T below --solver.t_final
# too, or use --small. Environment: ATC (default build/bin/atc), ATC_PYTHONPATH (the Python
# package atc; default: python/ beside the folder of ATC, which the build stages), PYTHON (default
# /usr/bin/python3), STUDY (the INI folder, default experiments/robustness), OUT_ROOT (default
# results/robustness), DOCS (default docs, with --update-docs), SUCCESS_PX (default 5),
# FIGURE_OPTIONS (passed to robustness.py, e.g. "--format pdf --no-title"), CAMERA_X / CAMERA_Y /
# CAMERA_FACET / CAMERA_SPLIT (default camera.fps, camera.latency_frames, camera.innovation,
# camera.pixel_noise: the camera maps' axes, their panels, and the key with one map per value; a
# CAMERA_SPLIT that is not a grid key of the sweep gives one map).
# A study whose INI is missing is skipped. Exit 3, 4 or 5 of atc (some runs failed / a run failed
# a Lyapunov check / runs not judged) is a result recorded in the file, not an error. Exit
# status: 0, or 1 if an atc command or robustness.py failed otherwise (the others still run).
set -euo pipefail
cd "$(dirname "$0")/.."
ATC="${ATC:-build/bin/atc}"
PYTHON="${PYTHON:-/usr/bin/python3}"
STUDY="${STUDY:-experiments/robustness}"
OUT_ROOT="${OUT_ROOT:-results/robustness}"
DOCS="${DOCS:-docs}"
SUCCESS_PX="${SUCCESS_PX:-5}"
CAMERA_X="${CAMERA_X:-camera.fps}"
CAMERA_Y="${CAMERA_Y:-camera.latency_frames}"
CAMERA_FACET="${CAMERA_FACET:-camera.innovation}"
CAMERA_SPLIT="${CAMERA_SPLIT:-camera.pixel_noise}"
SWEEPS=(camera camera_paper_gains torque_grid)
RUNS=(torque torque_paper_gains friction_payload)

if [[ ! -x "$ATC" ]]; then
  echo "run_robustness.sh: $ATC not found or not executable (build first, or set ATC=)" >&2
  exit 1
fi
pydir="${ATC_PYTHONPATH:-$(dirname "$ATC")/../python}"
if [[ ! -f "$pydir/atc/study.py" ]]; then
  echo "run_robustness.sh: no Python package atc in $pydir (cmake --build build stages it; or set ATC_PYTHONPATH=)" >&2
  exit 1
fi
export PYTHONPATH="$pydir${PYTHONPATH:+:$PYTHONPATH}"
threads=(--threads "$(nproc)")
keys=()       # --section.key=value: every command
sweep_opts=() # the rest: atc sweep only
small=0
update_docs=0
for a in "$@"; do
  case "$a" in
    --small) small=1 ;;
    --update-docs) update_docs=1 ;;
    --threads | --threads=*) threads=(); sweep_opts+=("$a") ;;
    --*.*=*) keys+=("$a") ;;
    *) sweep_opts+=("$a") ;;
  esac
done
given() {  # given KEY: whether --KEY=... is among the options
  local k
  for k in "${keys[@]}"; do [[ "$k" == "--$1="* ]] && return 0; done
  return 1
}
sweep_keys=() payload_keys=()
if [[ $small -eq 1 ]]; then
  given sweep.runs || sweep_keys+=(--sweep.runs=1)
  given solver.t_final || keys+=(--solver.t_final=1)
  given robot.payload_time || payload_keys+=(--robot.payload_time=0.5)
fi
read -r -a figure_options <<<"${FIGURE_OPTIONS:-}"
mkdir -p "$OUT_ROOT"
stamp="$(date -u +%Y%m%dT%H%M%SZ)"
out="$OUT_ROOT/$stamp"
n=1
until mkdir "$out" 2>/dev/null; do  # never reuse a folder
  n=$((n + 1))
  out="$OUT_ROOT/$stamp-$n"
  [[ $n -gt 100 ]] && { echo "run_robustness.sh: cannot create $OUT_ROOT/$stamp*" >&2; exit 1; }
done
mkdir "$out/configs"
echo "run_robustness.sh: $out (atc: $ATC; studies: $STUDY; options: ${threads[*]} $*)"

status=0
# run_atc NAME COMMAND [options...]: atc COMMAND on $STUDY/NAME.ini into $out/NAME.h5
run_atc() {
  local name="$1" cmd="$2" ini="$STUDY/$1.ini" rc=0 note start
  shift 2
  if [[ ! -f "$ini" ]]; then
    echo "  $name: SKIPPED: no $ini"
    return 1
  fi
  cp "$ini" "$out/configs/"
  start=$(date +%s)
  "$ATC" "$cmd" --config "$ini" --output "$out/$name.h5" "$@" >"$out/$name.log" 2>&1 || rc=$?
  case $rc in
    0) note="all runs ok" ;;
    3) note="some runs failed (a result, see the table)" ;;
    4) note="a run failed a Lyapunov check (a result, see the log)" ;;
    5) note="no run failed a check, some were not judged (outside the theory, or nothing judged: a result, see the log)" ;;
    *) note="FAILED (exit $rc): $(grep -m1 -i 'error' "$out/$name.log" || tail -n1 "$out/$name.log")"
       status=1 ;;
  esac
  echo "  $name ($cmd): exit $rc, $note ($(($(date +%s) - start)) s)"
  [[ $rc -eq 0 || $rc -eq 3 || $rc -eq 4 || $rc -eq 5 ]]
}

# grid_values FILE KEY: the values of the grid key KEY of FILE's stored [sweep] (atc.study's rule)
grid_values() {
  "$PYTHON" - "$1" "$2" <<'EOF'
import sys
import atc.h5
from atc import study
grid = study.swept_keys(atc.h5.open_file(sys.argv[1]).config).get(sys.argv[2])
if grid is not None and grid.kind == "grid":
    print("\n".join(grid.words or [f"{v:g}" for v in grid.values]))
EOF
}

# robustness DIR TITLE FILE ARGS...: analysis/robustness.py FILE ARGS into DIR; 0 if it wrote the maps
robustness() {
  local dir="$1" title="$2" h5="$3" rc=0
  shift 3
  mkdir -p "$dir"
  "$PYTHON" analysis/robustness.py "$h5" "$@" --success-px "$SUCCESS_PX" --title "$title" --out "$dir" \
    "${figure_options[@]}" 2>"$dir/robustness.log" || rc=$?
  if [[ $rc -ne 0 ]]; then
    echo "run_robustness.sh: robustness.py failed on $title (exit $rc):" >&2
    cat "$dir/robustness.log" >&2
    status=1
    return 1
  fi
  grep -h 'note:' "$dir/robustness.log" || true
}

# to_docs MAP DOC: with --update-docs, copy the map's PNG to the manual's figure DOC
to_docs() {
  [[ $update_docs -eq 1 ]] || return 0
  if [[ ! -f "$1" ]]; then
    echo "run_robustness.sh: no $1 for $2 (FIGURE_OPTIONS without png?)" >&2
    status=1
    return 0
  fi
  mkdir -p "$(dirname "$2")"
  cp "$1" "$2"
  echo "  figure: $2"
}

swept=()
for s in "${SWEEPS[@]}"; do
  if run_atc "$s" sweep "${threads[@]}" "${sweep_opts[@]}" "${keys[@]}" "${sweep_keys[@]}"; then swept+=("$s"); fi
done
for r in "${RUNS[@]}"; do
  extra=()
  [[ $r == friction_payload ]] && extra=("${payload_keys[@]}")
  run_atc "$r" run "${keys[@]}" "${extra[@]}" || true
done

for s in "${swept[@]}"; do
  h5="$out/$s.h5"
  if [[ $s == torque_grid ]]; then
    echo
    echo "== $s =="
    robustness "$out/$s" "$s" "$h5" --x "actuator.tau_max[0]" --y "actuator.tau_max[1]" &&
      to_docs "$out/$s/robustness_success.png" "$DOCS/figures/robustness_torque_grid_success.png"
    continue
  fi
  mapfile -t values < <(grid_values "$h5" "$CAMERA_SPLIT")
  if [[ ${#values[@]} -eq 0 ]]; then
    echo "  $s: $CAMERA_SPLIT is not a grid key: one map"
    values=("")
  fi
  first=1
  for v in "${values[@]}"; do
    where=()
    dir="$out/$s"
    if [[ -n "$v" ]]; then
      where=(--where "$CAMERA_SPLIT=$v")
      dir="$out/$s/${CAMERA_SPLIT##*.}_$v"
    fi
    echo
    echo "== $s${v:+, $CAMERA_SPLIT = $v} =="
    if robustness "$dir" "$s" "$h5" --x "$CAMERA_X" --y "$CAMERA_Y" --facet "$CAMERA_FACET" \
         "${where[@]}" --threshold-table; then
      if [[ $s == camera && $first -eq 1 ]]; then
        to_docs "$dir/robustness_success.png" "$DOCS/robustness_camera_success.png"
      elif [[ $s == camera ]]; then
        to_docs "$dir/robustness_success.png" "$DOCS/robustness_camera_success_${CAMERA_SPLIT##*.}_$v.png"
      elif [[ $first -eq 1 ]]; then
        to_docs "$dir/robustness_success.png" "$DOCS/robustness_${s}_success.png"
      fi
    fi
    first=0
  done
done

ln -sfn "$(basename "$out")" "$OUT_ROOT/latest"
echo "results: $out"
exit "$status"
