#!/usr/bin/env bash
# Sets up (Debian packages), builds atc (Release) and runs the paper's two experiments
# (Yih & Wu 2020, Sections 5.3 and 5.4), writing their HDF5 files and figures into a new folder
# results/paper-<UTC time>/ (results/paper-latest points to it). Nothing existing is overwritten.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build_sundials.sh .deps/sundials-opt  # CVODE at -O3 from Debian's source (~15 s, once)
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build -j"$(nproc)"

out="results/paper-$(date -u +%Y%m%dT%H%M%SZ)"
mkdir -p results
mkdir "$out"  # fails rather than reuse a folder
status=0
for name in paper_tracking paper_setpoint; do
  build/bin/atc run --config "experiments/$name.ini" --output "$out/$name.h5" || status=$?
  /usr/bin/python3 analysis/plot_paper.py "$out/$name.h5" --outdir "$out/figures" >/dev/null
done
ln -sfn "$(basename "$out")" results/paper-latest
echo "results: $out (HDF5 files) and $out/figures (the paper's Figures 2-17 and V(t))"
exit "$status"
