#!/bin/bash
# Fuzzes the configuration parser and validator, the event schedule of the effects, the command-line
# parser and the HDF5 file readers with libFuzzer (fuzz/).
#
#   scripts/fuzz.sh [SECONDS]     each target runs SECONDS (default 60)
#
# Configures build-fuzz/ with clang (the whole project, RelWithDebInfo at -O1 -g1: line tables for
# the triage, the compile time of the sanitizer build's flags; ATC_FUZZ=ON, no tests),
# builds config_fuzzer, overrides_fuzzer, events_fuzzer, args_fuzzer and hdf5_fuzzer, and runs each for SECONDS with the seed
# corpus of fuzz/corpus/<target>/ (read only) and the dictionary fuzz/config.dict (hdf5_fuzzer: no
# dictionary, inputs up to 128 KiB). New corpus entries and
# crash reproducers go to a scratch folder (ATC_FUZZ_WORK, default a new /tmp/atc-fuzz.XXXXXX),
# never into the repository. Prints executions, coverage and crashes per target; exits 1 if a
# target crashed (reproducer: <scratch>/<target>/artifacts/crash-*; replay it with
# build-fuzz/bin/<target>_fuzzer FILE), 2 on a usage or build error.
# Environment: ATC_FUZZ_SEED (libFuzzer's -seed: the same seed, binary and corpus give the same
# inputs in the same order, so a crash found by CI is found again here; default a random seed),
# ATC_FUZZ_JOBS (build parallelism, default 2), ATC_FUZZ_WORK, ATC_FUZZ_KEEP_GOING=1
# (libFuzzer's -fork=1 -ignore_crashes=1: keep fuzzing after a crash and collect every reproducer,
# instead of stopping at the first one).
set -uo pipefail

seconds=${1:-60}
if [ -n "${ATC_FUZZ_SEED:-}" ] && ! [[ $ATC_FUZZ_SEED =~ ^[1-9][0-9]{0,8}$ ]]; then
  echo "fuzz.sh: ATC_FUZZ_SEED = '$ATC_FUZZ_SEED': expected a positive integer below 10^9" >&2
  exit 2
fi
if ! [[ $seconds =~ ^[0-9]+$ ]] || [ "$seconds" -lt 1 ]; then
  echo "usage: scripts/fuzz.sh [SECONDS]   (SECONDS: a positive integer, default 60)" >&2
  exit 2
fi
root=$(cd "$(dirname "$0")/.." && pwd)
build=$root/build-fuzz
jobs=${ATC_FUZZ_JOBS:-2}
ATC_SETUP_FUZZ=1 bash "$root/scripts/setup.sh" || exit 2
bash "$root/scripts/build_sundials.sh" "$root/.deps/sundials-opt" || exit 2
for tool in clang clang++ cmake; do
  command -v $tool >/dev/null || { echo "fuzz.sh: $tool not found (apt-get install clang cmake)" >&2; exit 2; }
done

mkdir -p "$build"
cmake -S "$root" -B "$build" -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ -DATC_FUZZ=ON \
  -DATC_BUILD_TESTS=OFF -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_C_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG" \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG" >"$build/fuzz-configure.log" 2>&1 ||
  { cat "$build/fuzz-configure.log" >&2; echo "fuzz.sh: cmake configure failed" >&2; exit 2; }
cmake --build "$build" -j"$jobs" --target config_fuzzer overrides_fuzzer events_fuzzer args_fuzzer hdf5_fuzzer >"$build/fuzz-build.log" 2>&1 ||
  { tail -50 "$build/fuzz-build.log" >&2; echo "fuzz.sh: build failed (log: $build/fuzz-build.log)" >&2; exit 2; }

work=${ATC_FUZZ_WORK:-$(mktemp -d /tmp/atc-fuzz.XXXXXX)}
mkdir -p "$work"
echo "fuzz.sh: $seconds s per target, seed ${ATC_FUZZ_SEED:-random}; new corpus entries and crashes in $work"
status=0
summary=()
for name in config overrides events args hdf5; do
  target=${name}_fuzzer
  corpus=$work/$name/corpus
  artifacts=$work/$name/artifacts
  mkdir -p "$corpus" "$artifacts"
  log=$work/$name/fuzz.log
  keep_going=()
  [ "${ATC_FUZZ_KEEP_GOING:-0}" = 1 ] && keep_going=(-fork=1 -ignore_crashes=1)
  seeded=()
  [ -n "${ATC_FUZZ_SEED:-}" ] && seeded=(-seed="$ATC_FUZZ_SEED")
  # The first corpus folder receives new entries; the seed corpus is only read.
  options=(-dict="$root/fuzz/config.dict" -max_len=8192)
  # hdf5_fuzzer: libhdf5 1.10.8 itself loops forever or reads out of bounds on some damaged
  # global heaps (docs/reliability.md): atc bounds the loop with a deadline, which the fuzzer
  # cannot use (libFuzzer's -timeout owns SIGALRM), and cannot mend the library. Fork mode keeps
  # fuzzing past them; each reproducer is replayed afterwards and a hang, or a sanitizer report
  # whose faulting frame is inside libhdf5, is counted apart ("known libhdf5 bugs") and does not
  # fail the run. Any other crash (atc's code, an uncaught exception, a leak outside libhdf5) does.
  [ "$name" = hdf5 ] && options=(-max_len=131072 -fork=1 -ignore_timeouts=1 -ignore_crashes=1)
  # libhdf5 leaks buffers on the error paths of damaged files (hdf5_fuzzer): tests/lsan.supp
  # suppresses allocations made inside libhdf5 only, as for scripts/sanitize.sh.
  LSAN_OPTIONS=suppressions="$root/tests/lsan.supp":print_suppressions=0 \
  "$build/bin/$target" "$corpus" "$root/fuzz/corpus/$name" "${options[@]}" \
    -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="$artifacts/" "${keep_going[@]}" "${seeded[@]}" >"$log" 2>&1
  rc=$?
  last=$(grep -E '^#[0-9]+' "$log" | tail -1)
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
  [ -n "$execs" ] || execs=$(sed -n 's/^#\([0-9]*\).*/\1/p' <<<"$last")
  rate=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
  [ -n "$rate" ] || rate=$(sed -n 's/.*exec\/s:\{0,1\} \([0-9]*\).*/\1/p' <<<"$last")
  cov=$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<<"$last")
  ft=$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<<"$last")
  crashes=$(find "$artifacts" -type f | wc -l)
  known=0
  unreproduced=0
  if [ "$name" = hdf5 ]; then
    mkdir -p "$work/$name/known"
    for a in "$artifacts"/*; do
      [ -f "$a" ] || continue
      case $(basename "$a") in
        timeout-*) ;;  # hangs: the loop of libhdf5 (atc's reader deadline is off in the fuzzer)
        *)
          # The first stack frame outside the fuzzer binary's runtime (the sanitizers' interceptors
          # and libFuzzer: frames of the binary without a source location) decides; atc's own
          # code is compiled into the binary with debug information, so its frames have one.
          limits=()
          # An out-of-memory is replayed with a malloc limit well below the RSS limit, so that the
          # single large allocation behind it is caught and its stack decides. (In fork mode the
          # RSS of one child accumulates over many inputs; the last input is only where it crossed.)
          [[ $(basename "$a") == oom-* ]] && limits=(-malloc_limit_mb=256 -rss_limit_mb=1024)
          replay=$(LSAN_OPTIONS=suppressions="$root/tests/lsan.supp" timeout 60 "$build/bin/$target" "${limits[@]}" "$a" 2>&1)
          # An RSS out-of-memory report lists the live allocations, largest first: that context
          # decides (the stack printed first is only where libFuzzer noticed).
          if [[ $(basename "$a") == oom-* ]]; then
            profile=$(sed -n '/byte(s) (/,$p' <<<"$replay")
            [ -n "$profile" ] && replay=$profile
            # Not reproduced alone, even under the lower limits: the child's accumulated RSS
            # (libhdf5 keeps buffers of damaged files, tests/lsan.supp), not this input's.
            if ! grep -q 'out-of-memory' <<<"$replay"; then
              mkdir -p "$work/$name/unreproduced"
              mv "$a" "$work/$name/unreproduced/"
              unreproduced=$((unreproduced + 1))
              crashes=$((crashes - 1))
              continue
            fi
          fi
          # (libc's start-up frames under main are no one's: a profile's first entry can be
          # libFuzzer's own input buffer, allocated from main, which says nothing.)
          frame=$(grep -E '^ +#[0-9]+ ' <<<"$replay" | grep -v -E "\\($build/bin/$target\\+0x|__libc_start|libc_start_call_main" | head -1)
          grep -q 'libhdf5' <<<"$frame" || continue
          ;;
      esac
      mv "$a" "$work/$name/known/"
      known=$((known + 1))
      crashes=$((crashes - 1))
    done
  fi
  entries=$(find "$corpus" -type f | wc -l)
  line=$(printf '%-18s executions %s (%s/s), coverage %s edges (%s features), corpus +%s, crashes %s, exit %s' \
    "$target" "${execs:-?}" "${rate:-?}" "${cov:-?}" "${ft:-?}" "$entries" "$crashes" "$rc")
  [ "$name" = hdf5 ] && line="$line, known libhdf5 bugs $known (in $work/$name/known), out-of-memory not reproduced alone $unreproduced"
  summary+=("$line")
  echo "$line"
  [ "$name" = hdf5 ] && [ "$crashes" -eq 0 ] && rc=0  # fork mode's exit code counts the known ones
  if [ "$rc" -ne 0 ] || [ "$crashes" -gt 0 ]; then
    status=1
    grep -E '^==[0-9]+==ERROR|SUMMARY:|deadly signal|uncaught exception|Test unit written' "$log" | head -20
    # A property's own report (fuzz_common.h's Die: "==== what", the two sides, "===="), whole, so
    # that a CI log alone says what failed.
    sed -n '/^==== /,/^====$/p' "$log" | head -60
    echo "  log: $log"
    for a in "$artifacts"/*; do
      [ -f "$a" ] || continue
      echo "  reproducer: $a"
      # A small text reproducer (a configuration, a command line) is printed, escaped, so that it
      # can be replayed from the log alone.
      [ "$name" != hdf5 ] && [ "$(stat -c %s "$a")" -le 2048 ] && { echo "  its bytes:"; od -c -An "$a" | head -40; }
    done
  fi
done
echo "fuzz.sh summary:"
printf '  %s\n' "${summary[@]}"
[ $status -eq 0 ] && echo "fuzz.sh: no crash" || echo "fuzz.sh: CRASHES FOUND (see above)"
exit $status
