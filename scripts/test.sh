#!/usr/bin/env bash
# Sets up (Debian packages), builds and runs every test with ctest. Exits non-zero on any failure.
#   scripts/test.sh              Release build in build/, whole suite
#   ATC_SANITIZE=1 scripts/test.sh   also builds build-asan/ with ASan+UBSan and runs the suite there
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build_sundials.sh .deps/sundials-opt  # CVODE at -O3 from Debian's source (~15 s, once)
jobs=$(nproc)

cmake -S . -B build -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build -j"$jobs"
(cd build && ctest --output-on-failure -j"$jobs")

if [ "${ATC_SANITIZE:-0}" = 1 ]; then
  cmake -S . -B build-asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DATC_SANITIZE=ON >/dev/null
  cmake --build build-asan -j"$jobs"
  (cd build-asan && ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
     ctest --output-on-failure -j"$jobs")
fi
