#!/usr/bin/env bash
# Sets up (Debian packages), builds atc (Release) and runs the paper's two experiments
# (Yih & Wu 2020, Sections 5.3 and 5.4), writing their HDF5 files and figures into a new folder
# results/paper-<UTC time>/ (results/paper-latest points to it). Nothing existing is overwritten.
#
#   scripts/run_paper.sh                 # set up, build, run, draw
#   ATC=build/bin/atc scripts/run_paper.sh   # an atc you built: no setup, no build
#
# It builds only what it runs: the targets atc and atc_python (the Python package the figure
# script imports), not the tests. The setup (scripts/setup.sh, scripts/build_sundials.sh) runs
# once: a stamp in the build folder records it with a hash of both scripts, so a later run skips
# them (ATC_SETUP=1 forces them again); the build folder is configured once (CMake re-configures
# by itself when a CMakeLists.txt changes), and an up-to-date build compiles nothing. The
# overhead before the runs start is printed ("ready in ... s").
# Environment: BUILD (the build folder, default build), ATC_SUNDIALS_PREFIX (the SUNDIALS
# prefix, default .deps/sundials-opt, built there when missing), OUT_ROOT (default results),
# PYTHON (default /usr/bin/python3), ATC (use this atc, with the Python package staged beside it
# in ../python or at ATC_PYTHONPATH: no setup and no build).
# Figures: every figure of analysis/plot_paper.py (the paper's Figures 2-9 and 10-17 and V(t)), as
# PDF and a 300 dpi PNG; FIGURE_OPTIONS (e.g. "--no-title --tmax 2") is passed to plot_paper.py.
set -euo pipefail
cd "$(dirname "$0")/.."
start_ns=$(date +%s%N)
BUILD="${BUILD:-build}"
PYTHON="${PYTHON:-/usr/bin/python3}"
OUT_ROOT="${OUT_ROOT:-results}"
what=""
if [[ -n "${ATC:-}" ]]; then
  [[ -x "$ATC" ]] || { echo "run_paper.sh: ATC=$ATC is not an executable" >&2; exit 1; }
  what="ATC=$ATC given: no setup, no build"
else
  prefix="$(realpath -m "${ATC_SUNDIALS_PREFIX:-.deps/sundials-opt}")"
  stamp="$BUILD/.run_paper_setup"
  key="$(cat scripts/setup.sh scripts/build_sundials.sh | sha256sum | cut -c1-16) $prefix"
  if [[ "${ATC_SETUP:-0}" == 1 || ! -f "$stamp" || "$(cat "$stamp")" != "$key" ]]; then
    bash scripts/setup.sh
    bash scripts/build_sundials.sh "$prefix"  # CVODE at -O3 from Debian's source (~15 s, once)
    setup="setup done"
  else
    setup="setup skipped (done before: $stamp)"
  fi
  if [[ ! -f "$BUILD/CMakeCache.txt" ]]; then
    cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=Release -DATC_SUNDIALS_PREFIX="$prefix" >/dev/null
    configured="configured"
  else
    configured="configured before"
  fi
  # The stamp is written once the build folder exists and the setup succeeded.
  echo "$key" >"$stamp"
  log="$BUILD/run_paper_build.log"
  if ! cmake --build "$BUILD" -j"$(nproc)" --target atc atc_python >"$log" 2>&1; then
    tail -n 30 "$log" >&2
    echo "run_paper.sh: the build failed (the whole log: $log)" >&2
    exit 1
  fi
  compiled=$(grep -c "Building CXX object" "$log" || true)
  what="$setup; build folder $BUILD $configured; $compiled files compiled"
  ATC="$BUILD/bin/atc"
fi
export PYTHONPATH="${ATC_PYTHONPATH:-$(dirname "$ATC")/../python}${PYTHONPATH:+:$PYTHONPATH}"

out="$OUT_ROOT/paper-$(date -u +%Y%m%dT%H%M%SZ)"
mkdir -p "$OUT_ROOT"
mkdir "$out"  # fails rather than reuse a folder
ready_ms=$(( ($(date +%s%N) - start_ns) / 1000000 ))
echo "run_paper.sh: ready in $((ready_ms / 1000)).$(printf '%03d' $((ready_ms % 1000))) s ($what)"
status=0
read -r -a figure_options <<<"${FIGURE_OPTIONS:-}"
for name in paper_tracking paper_setpoint; do
  "$ATC" run --config "experiments/$name.ini" --output "$out/$name.h5" || status=$?
  "$PYTHON" analysis/plot_paper.py "$out/$name.h5" --outdir "$out/figures" "${figure_options[@]}" >/dev/null ||
    status=$?
done
ln -sfn "$(basename "$out")" "$OUT_ROOT/paper-latest"
echo "results: $out (HDF5 files) and $out/figures (the paper's Figures 2-17 and V(t), PDF and PNG)"
exit "$status"
