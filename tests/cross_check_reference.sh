#!/usr/bin/env bash
# Cross-check against an independent implementation: analysis/reference_closed_loop.py was written
# from shared/docs/equations.md alone (numpy + SciPy's Radau at rtol 1e-10) and shares no code with
# the C++. Both paper runs, 2 s each, must agree block by block to 1e-5 relative.
set -euo pipefail
atc=$1; python=$2; src=$3
dir=$(mktemp -d); trap 'rm -rf "$dir"' EXIT
for type in circle setpoint; do
  "$atc" run -q --output "$dir/$type.h5" --trajectory.type=$type --solver.t_final=2
  "$python" "$src/analysis/reference_closed_loop.py" compare "$dir/$type.h5"
done
