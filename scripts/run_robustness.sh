#!/usr/bin/env bash
# The robustness studies of issue 12 (experiments/robustness/, docs/robustness.md and
# docs/effects.md): the camera sweeps (camera.ini with gentle gains, camera_paper_gains.ini with the
# paper's; fps x latency frames x pixel noise x innovation, 100 draws per grid point) with
# `atc sweep`, the single runs torque.ini, torque_paper_gains.ini and friction_payload.ini with
# `atc run`, then analysis/robustness.py on each camera sweep: one map per pixel noise value
# (--where camera.pixel_noise=V), x = camera.fps, y = camera.latency_frames, one panel per
# camera.innovation, with the table of the latency at which success falls below 90 %.
# Writes a NEW folder results/robustness/<UTC time>/ (results/robustness/latest points to it):
#   <study>.h5, <study>.log                    the sweeps and runs, atc's summaries
#   <camera study>/pixel_noise_<V>/            robustness.md (also printed), robustness.json,
#                                              robustness_success.png, robustness_median_error.png,
#                                              robustness.log (its notes)
#   configs/                                   copies of the INI files used
# and the figures for the docs:
#   docs/robustness_camera_success.png         camera.ini, the first pixel noise value (0)
#   docs/robustness_camera_success_pixel_noise_<V>.png   camera.ini, the other values
#   docs/robustness_camera_paper_gains_success.png       camera_paper_gains.ini, the first value
#
#   scripts/run_robustness.sh [atc options...]
#   scripts/run_robustness.sh --sweep.runs=10 --solver.t_final=2     # a small run
# Options --SECTION.KEY=VALUE go to every atc command; the others (--threads, --runs, --seed,
# ...) to atc sweep only; --threads defaults to nproc. Environment: ATC (default build/bin/atc),
# PYTHON (default /usr/bin/python3), STUDY (the INI folder, default experiments/robustness),
# OUT_ROOT (default results/robustness), DOCS (default docs), SUCCESS_PX (default 5),
# CAMERA_X / CAMERA_Y / CAMERA_FACET / CAMERA_SPLIT (default camera.fps, camera.latency_frames,
# camera.innovation, camera.pixel_noise: the map's axes, its panels, and the key with one map
# per value; a CAMERA_SPLIT that is not a grid key of the sweep gives one map).
# A study whose INI is missing is skipped. Exit 3, 4 or 5 of atc (some runs failed / a run failed a
# Lyapunov check) is a result recorded in the file, not an error. Exit status: 0, or 1 if an atc
# command or robustness.py failed otherwise (the others still run).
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
SWEEPS=(camera camera_paper_gains)
RUNS=(torque torque_paper_gains friction_payload)

if [[ ! -x "$ATC" ]]; then
  echo "run_robustness.sh: $ATC not found or not executable (build first, or set ATC=)" >&2
  exit 1
fi
threads=(--threads "$(nproc)")
keys=()       # --section.key=value: every command
sweep_opts=() # the rest: atc sweep only
for a in "$@"; do
  case "$a" in
    --threads | --threads=*) threads=(); sweep_opts+=("$a") ;;
    --*.*=*) keys+=("$a") ;;
    *) sweep_opts+=("$a") ;;
  esac
done
mkdir -p "$OUT_ROOT" "$DOCS"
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
    5) note="no run failed a check, some were not judged (outside the theory: a result, see the log)" ;;
    *) note="FAILED (exit $rc): $(grep -m1 -i 'error' "$out/$name.log" || tail -n1 "$out/$name.log")"
       status=1 ;;
  esac
  echo "  $name ($cmd): exit $rc, $note ($(($(date +%s) - start)) s)"
  [[ $rc -eq 0 || $rc -eq 3 || $rc -eq 4 || $rc -eq 5 ]]
}

# grid_values FILE KEY: the values of the grid key KEY in the [sweep] section of FILE's /config
grid_values() {
  "$PYTHON" - "$1" "$2" <<'EOF'
import sys
import h5py
with h5py.File(sys.argv[1], "r") as f:
    config = f["/config"][()]
config = config.decode() if isinstance(config, bytes) else str(config)
section = None
for line in config.splitlines():
    line = line.strip()
    if line.startswith("["):
        section = line.strip("[]")
    elif section == "sweep" and "=" in line:
        key, _, spec = line.partition("=")
        tokens = spec.split()
        if tokens and tokens[0] == "factor":
            tokens = tokens[1:]
        if key.strip() == sys.argv[2] and tokens and tokens[0] == "grid":
            print("\n".join(tokens[1:]))
EOF
}

camera_files=()
for s in "${SWEEPS[@]}"; do
  if run_atc "$s" sweep "${threads[@]}" "${sweep_opts[@]}" "${keys[@]}"; then camera_files+=("$s"); fi
done
for r in "${RUNS[@]}"; do
  run_atc "$r" run "${keys[@]}" || true
done

for s in "${camera_files[@]}"; do
  h5="$out/$s.h5"
  mapfile -t values < <(grid_values "$h5" "$CAMERA_SPLIT")
  if [[ ${#values[@]} -eq 0 ]]; then
    echo "  $s: $CAMERA_SPLIT is not a grid key: one map"
    values=("")
  fi
  first=1
  for v in "${values[@]}"; do
    where=()
    dir="$out/$s"
    title="$s"
    if [[ -n "$v" ]]; then
      where=(--where "$CAMERA_SPLIT=$v")
      dir="$out/$s/${CAMERA_SPLIT##*.}_$v"
    fi
    echo
    echo "== $s${v:+, $CAMERA_SPLIT = $v} =="
    mkdir -p "$dir"
    rc=0
    "$PYTHON" analysis/robustness.py "$h5" --x "$CAMERA_X" --y "$CAMERA_Y" --facet "$CAMERA_FACET" \
      "${where[@]}" --success-px "$SUCCESS_PX" --threshold-table --title "$title" --out "$dir" \
      2>"$dir/robustness.log" || rc=$?
    if [[ $rc -ne 0 ]]; then
      echo "run_robustness.sh: robustness.py failed on $s${v:+ ($CAMERA_SPLIT = $v)} (exit $rc):" >&2
      cat "$dir/robustness.log" >&2
      status=1
      first=0
      continue
    fi
    grep -h 'note:' "$dir/robustness.log" || true
    doc=""
    if [[ $s == camera && $first -eq 1 ]]; then
      doc="$DOCS/robustness_camera_success.png"
    elif [[ $s == camera ]]; then
      doc="$DOCS/robustness_camera_success_${CAMERA_SPLIT##*.}_$v.png"
    elif [[ $first -eq 1 ]]; then
      doc="$DOCS/robustness_${s}_success.png"
    fi
    if [[ -n "$doc" ]]; then
      cp "$dir/robustness_success.png" "$doc"
      echo "  figure: $doc"
    fi
    first=0
  done
done

ln -sfn "$(basename "$out")" "$OUT_ROOT/latest"
echo "results: $out"
exit "$status"
