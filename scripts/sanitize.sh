#!/usr/bin/env bash
# Builds the whole project with AddressSanitizer + UndefinedBehaviorSanitizer in build-asan/ and
# runs every test there (ctest). Exits non-zero on any failure or sanitizer report.
#
# Compiler and flags: clang at -O1 -g1, assertions on (Eigen's bounds checks too). g++ 12 with
# the sanitizers at -O2 -g spent 488 s on src/experiment/registry_yih_wu_2020.cc alone (clang
# -O1 -g1: 70 s; g++ -O3 without sanitizers: 60 s), which made this build about 25 minutes;
# with clang it is about 5 (2 cores). Measured with /usr/bin/time on that file, 2026-12-15.
set -euo pipefail
cd "$(dirname "$0")/.."
ATC_SETUP_FUZZ=1 bash scripts/setup.sh   # clang and its sanitizer runtimes
bash scripts/build_sundials.sh .deps/sundials-opt
jobs=$(nproc)
# A build-asan/ configured by an earlier release with g++ cannot switch compilers in place.
if [ -f build-asan/CMakeCache.txt ] && ! grep -q '^CMAKE_CXX_COMPILER:.*clang' build-asan/CMakeCache.txt; then
  echo "sanitize.sh: build-asan/ was configured with another compiler; configuring it afresh" >&2
  rm -rf build-asan
fi
# Without the Python extension: a sanitized shared module cannot be loaded into Debian's
# /usr/bin/python3, which has no ASan runtime (Python.Api runs in scripts/test.sh's build).
cmake -S . -B build-asan -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=Sanitize \
  -DCMAKE_C_FLAGS_SANITIZE="-O1 -g1" -DCMAKE_CXX_FLAGS_SANITIZE="-O1 -g1" -DATC_SANITIZE=ON -DATC_WITH_PYTHON=OFF >/dev/null
cmake --build build-asan -j"$jobs"
cd build-asan
# Left to scripts/test.sh as well: the tests that measure a process's peak memory (ASan's shadow
# memory is in it: 45 MB against a 40 MiB bound) and the one that preloads a fixed-PID shim
# (LD_PRELOAD ahead of the ASan runtime: exit 127).
# Left to scripts/test.sh too: the tests labelled law_module, which compile law modules with
# atc's own compiler and flags (about 30 s each at -O3, several each; the law check of the
# built-in laws runs here).
# Left to scripts/test.sh: the studies whose time is spent in Python and in repeating the same C++
# paths other tests already run here (the NumPy/SciPy cross-checks, the paired comparison study,
# the Slurm scripts, the figure script, the study scripts' small runs): about 400 s of this
# suite's 1100 s under ASan.
# Left to scripts/test.sh as well: five numerical property tests whose paths the others here run
# too, and which cost about 30x their Release time under ASan (Release -> ASan seconds in a
# clean-clone CI of 2026-12-22 whose ASan build also carried libFuzzer's coverage instrumentation,
# on a machine shared with another build): the WrongControllerTest runs of yih_wu_2020's observer_sign (7.9 -> 249) and
# dynamic_update_sign (0.6 -> 46) and of cheah_liu_slotine_2006's feedback_sign (2.5 -> 77), and
# SensitivityEffectsTest's two cameras (3.6 -> 112, 3.3 -> 100). The other mutants of every law
# and the hold's, the limits' and all effects' sensitivity cases still run here.
slow='^Types/WrongControllerTest\.ARunOfAnotherControllerIsCaught/(yih_wu_2020__(observer_sign|dynamic_update_sign)|cheah_liu_slotine_2006__feedback_sign)( |$)'
slow="$slow|^Effects/SensitivityEffectsTest\.GradientsMatchCentralDifferencesOfAtc/camera_(1khz_latency|delay_matched)( |$)"
ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
  LSAN_OPTIONS=suppressions="$PWD/../tests/lsan.supp":print_suppressions=0 \
  ctest --output-on-failure -j"$jobs" -E '^(ReferenceCrossCheck|CompareStudy|Slurm|Studies)\.|FigureScriptWritesTheImages|RowsBeyondTheMemoryBudgetAreRefused|TablesChunkedByRowAreReadInBoundedMemory|LeftoversOfAKilledAtcWithTheSamePid|'"$slow" -LE law_module
