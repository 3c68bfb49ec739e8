#!/usr/bin/env bash
# atc sens against the independent reference: central differences (Richardson) of the Python
# implementations of the loop (analysis/reference_sensitivities.py; SciPy's Radau at rtol 1e-11),
# which share no code with the C++.
#   1. The stored reference (tests/data/sensitivity_reference.json: the paper's run over 1 s,
#      every cost, kp kv alpha lambda and initial.theta_k_hat[0], without and with a torque
#      clamp of 600/300 N m; made by the command in its "command" field): atc sens at the
#      default rtol (1e-8) within 1e-5 relative.
#   2. The script re-run on a subset (kp only, 0.2 s, rtol 1e-9), against atc sens at rtol 1e-10:
#      within 1e-5 (the re-run's own noise is about rtol / step = 1e-6).
#   sens_reference_test.sh ATC PYTHON SRC
set -euo pipefail
atc=$1; python=$2; src=$3
ref="$src/tests/data/sensitivity_reference.json"
script="$src/analysis/reference_sensitivities.py"
dir=$(mktemp -d); trap 'rm -rf "$dir"' EXIT
costs=tracking_ise,final_error,effort,torque_excess,det_margin
params=$("$python" -c "import json, sys; print(','.join(json.load(open(sys.argv[1]))['params']))" "$ref")
d0=$("$python" -c "import json, sys; print(json.load(open(sys.argv[1]))['d0'])" "$ref")
tf=$("$python" -c "import json, sys; print(json.load(open(sys.argv[1]))['t_final'])" "$ref")
"$atc" sens -q --params "$params" --costs $costs --det-d0 "$d0" --solver.t_final="$tf" --json "$dir/ideal.json"
"$python" "$script" compare "$ref" "$dir/ideal.json" --scenario ideal --tol 1e-5
"$atc" sens -q --params "$params" --costs $costs --det-d0 "$d0" --solver.t_final="$tf" --actuator.tau_max=600,300 \
  --json "$dir/clamp.json"
"$python" "$script" compare "$ref" "$dir/clamp.json" --scenario clamp --tol 1e-5
"$python" "$script" compute --scenario ideal --t-final 0.2 --rtol 1e-9 --params controller.kp --d0 "$d0" --out "$dir/sub.json"
"$atc" sens -q --params controller.kp --costs $costs --det-d0 "$d0" --solver.t_final=0.2 --solver.rtol=1e-10 \
  --solver.atol=1e-10 --json "$dir/sub_atc.json"
"$python" "$script" compare "$dir/sub.json" "$dir/sub_atc.json" --scenario ideal --tol 1e-5
