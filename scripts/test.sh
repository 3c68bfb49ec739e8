#!/usr/bin/env bash
# Sets up (Debian packages), builds and runs every test with ctest. Exits non-zero on any failure.
#   scripts/test.sh      Release build in build/, whole suite (scripts/sanitize.sh: the same under ASan+UBSan)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build_sundials.sh .deps/sundials-opt  # CVODE at -O3 from Debian's source (~15 s, once)
jobs=$(nproc)

cmake -S . -B build -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build -j"$jobs"
(cd build && ctest --output-on-failure -j"$jobs")

