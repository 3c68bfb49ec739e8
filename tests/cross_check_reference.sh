#!/usr/bin/env bash
# Cross-check against an independent implementation: analysis/reference_closed_loop.py was written
# from the equations of docs/model.md and docs/controllers.md alone (numpy + SciPy's Radau at
# rtol 1e-10) and shares no code with the C++. Each run, 2 s, must agree block by block to 1e-5
# relative.
#
#   cross_check_reference.sh ATC PYTHON SRC                      yih_wu_2020, circle and setpoint
#   cross_check_reference.sh ATC PYTHON SRC TYPE [TRAJECTORY...] controller.type=TYPE: first the
#       reference's own V' self-check for TYPE (`selfcheck TYPE`), then `atc run` over 2 s for each
#       trajectory type (default circle setpoint; setpoint only for transpose_jacobian_adaptive,
#       a set-point law) and `compare`.
set -euo pipefail
atc=$1; python=$2; src=$3
ref="$src/analysis/reference_closed_loop.py"
dir=$(mktemp -d); trap 'rm -rf "$dir"' EXIT
if [ $# -lt 4 ]; then
  for type in circle setpoint; do
    "$atc" run -q --output "$dir/$type.h5" --trajectory.type=$type --solver.t_final=2
    "$python" "$ref" compare "$dir/$type.h5"
  done
  exit 0
fi
controller=$4; shift 4
trajectories=("$@")
if [ ${#trajectories[@]} -eq 0 ]; then
  case $controller in
    transpose_jacobian_adaptive) trajectories=(setpoint) ;;
    *) trajectories=(circle setpoint) ;;
  esac
fi
"$python" "$ref" selfcheck "$controller"
for type in "${trajectories[@]}"; do
  "$atc" run -q --output "$dir/$controller-$type.h5" --controller.type="$controller" \
    --trajectory.type="$type" --solver.t_final=2
  "$python" "$ref" compare "$dir/$controller-$type.h5"
done
