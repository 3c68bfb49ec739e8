#!/usr/bin/env bash
# The verdict corpus: the runs and sweeps whose /runs rows and `atc analyze --json` reports must
# not change when the verifier is rewritten (tests/verdicts/compare_corpus.py compares two of them).
#
#   tests/verdicts/make_corpus.sh ATC OUTDIR [SIMULATED_DIR]
#
# With ATC, simulates every case of the list below into OUTDIR/NAME.h5 (its summary in NAME.log,
# its exit code in NAME.rc), then analyzes each file with ATC (NAME.analyze.json, NAME.analyze.txt,
# NAME.analyze.rc). With SIMULATED_DIR it analyzes that corpus's files instead of its own (so that
# a new binary judges the files the old one wrote), and still simulates its own (so that the /runs
# rows of the new binary can be compared with the old one's). The schema 1 and 2 fixtures
# (tests/data/) are analyzed as they are. About 1-2 min on an idle machine.
set -u
atc=$1 out=$2 judged=${3:-}
src="$(cd "$(dirname "$0")/../.." && pwd)"
mkdir -p "$out"
ex="$src/experiments"
# name | command (after `atc`, without -o)
cases=(
  "paper_tracking|run --config $ex/paper_tracking.ini"
  "paper_setpoint|run --config $ex/paper_setpoint.ini"
  "mc_initial_estimates|sweep --config $ex/mc_initial_estimates.ini --sweep.runs=20 --solver.t_final=4 --threads 2"
  "mc_gains|sweep --config $ex/mc_gains.ini --sweep.runs=10 --solver.t_final=3 --output.save=full --threads 2"
  "mutant_observer|run --controller.mutation=observer_sign --solver.t_final=2"
  "unstable_gains|run --controller.lambda=60 --allow-unstable-gains --solver.t_final=2"
  "hold_100khz_unstable|run --controller.lambda=60 --allow-unstable-gains --solver.t_final=0.5 --actuator.rate_hz=100000"
  "hold_1khz_torque_gains|run --config $ex/robustness/torque.ini --solver.t_final=2 --actuator.rate_hz=1000"
  "hold_60hz_torque_gains|run --config $ex/robustness/torque.ini --solver.t_final=2 --actuator.rate_hz=60"
  "torque|run --config $ex/robustness/torque.ini --solver.t_final=3"
  "torque_paper_gains|run --config $ex/robustness/torque_paper_gains.ini --solver.t_final=3"
  "friction_payload|run --config $ex/robustness/friction_payload.ini --solver.t_final=6"
  "camera|sweep --config $ex/robustness/camera.ini --sweep.runs=1 --solver.t_final=2 --output.save=full --threads 2"
  "camera_paper_gains|sweep --config $ex/robustness/camera_paper_gains.ini --sweep.runs=1 --solver.t_final=1 --output.save=full --threads 2"
  "camera_1khz_samples|run --config $ex/robustness/camera.ini --solver.t_final=1 --output.rate_hz=1000 --camera.fps=60 --camera.latency_frames=1 --camera.pixel_noise=0.3 --camera.quantize=true --camera.innovation=delay_matched --output.save=full"
)
for f in "$ex"/compare/*.ini; do
  cases+=("compare_$(basename "$f" .ini)|sweep --config $f --sweep.runs=20 --solver.t_final=3 --output.save=full --threads 2")
done
for f in "$ex"/singularity/*.ini; do
  cases+=("singularity_$(basename "$f" .ini)|sweep --config $f --sweep.runs=10 --solver.t_final=3 --output.save=full --threads 2")
done
for c in "${cases[@]}"; do
  name=${c%%|*} cmd=${c#*|}
  rm -f "$out/$name.h5"
  # shellcheck disable=SC2086
  "$atc" $cmd -o "$out/$name.h5" >"$out/$name.log" 2>&1
  echo $? >"$out/$name.rc"
done
analyze() {  # analyze NAME FILE
  rm -f "$out/$1.analyze.json"
  "$atc" analyze "$2" --threads 2 --json "$out/$1.analyze.json" >"$out/$1.analyze.txt" 2>&1
  echo $? >"$out/$1.analyze.rc"
}
for c in "${cases[@]}"; do
  name=${c%%|*}
  f="${judged:-$out}/$name.h5"
  [ -e "$f" ] && analyze "$name" "$f"
done
for f in "$src"/tests/data/schema1/*.h5 "$src"/tests/data/schema2/*.h5; do
  analyze "fixture_$(basename "$(dirname "$f")")_$(basename "$f" .h5)" "$f"
done
