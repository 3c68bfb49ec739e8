# libFuzzer targets over the configuration layer and the command line (clang only).
# scripts/fuzz.sh configures build-fuzz/ with clang, builds these targets and runs them:
#   config_fuzzer     input = INI text: ApplyIni, Validate, then ToIni and parse again; the
#                     round trip must reproduce the same ToIni text and the same verdict
#   overrides_fuzzer  input = lines `section.key=value`: ApplyOverrides (the --section.key path of
#                     the command line), Validate, and the same round trip
#   args_fuzzer       input = a command byte and the words after it: the command-line parser of
#                     run/sweep/merge/analyze (src/cli/arguments.cc over Boost.Program_options),
#                     then the overrides as above
#   hdf5_fuzzer       input = the bytes of an HDF5 file (seeds: small atc files): the reader code
#                     paths of analyze, run --from and merge (src/io, VerifyRun)
#   events_fuzzer     input = lines `section.key=value` over a run with a camera and a torque hold:
#                     Validate, then for accepted configurations (and their first grid points) the
#                     event schedule walked without the solver, and a short simulation when cheap;
#                     neither may hang, throw, or schedule more events than Validate allows
# A ConfigError is the expected rejection; any other exception, a sanitizer report or a round
# trip that changes the text is a crash.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "ATC_FUZZ=ON needs clang: -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++")
endif()

set(ATC_FUZZ_SANITIZE address,undefined)
# Debug information comes from the build type (RelWithDebInfo: -g; scripts/fuzz.sh builds with
# -O1 -g1, the sanitizer build's flags: their line tables are enough for its triage by source
# location, and they compile faster than -O2 -g; docs/development.md has the stage's time).
set(ATC_FUZZ_COMMON -fno-omit-frame-pointer -fno-sanitize-recover=undefined)

# Coverage instrumentation and sanitizers on the code under test. The libraries are defined in
# the top CMakeLists.txt, before this folder is added, so flags go onto them here (CMake >= 3.13
# allows target_compile_options/target_link_options on targets of another directory).
# atc_io and atc_analysis are instrumented for hdf5_fuzzer. atc_experiment compiles the configuration (config_*.cc, ini.cc, validation.cc), and with it the header-only layers that Validate uses
# (model, camera, control, lyapunov).
foreach(lib atc_experiment atc_solver atc_tune atc_io atc_analysis atc_run_path atc_report)
  target_compile_options(${lib} PRIVATE -fsanitize=fuzzer-no-link,${ATC_FUZZ_SANITIZE} ${ATC_FUZZ_COMMON})
endforeach()

foreach(target config_fuzzer overrides_fuzzer events_fuzzer)
  add_executable(${target} ${target}.cc)
  target_link_libraries(${target} PRIVATE atc_experiment)
  target_compile_options(${target} PRIVATE -fsanitize=fuzzer,${ATC_FUZZ_SANITIZE} ${ATC_FUZZ_COMMON})
  target_link_options(${target} PRIVATE -fsanitize=fuzzer,${ATC_FUZZ_SANITIZE})
endforeach()

# The command line: the cli sources are compiled into the target itself (instrumented), without MPI.
# They are taken from the atc_cli target, so that a command added there is fuzzed here without a
# second list to keep in step (a second list once missed run_path.cc, and the link failed).
get_target_property(ATC_CLI_SOURCES atc_cli SOURCES)
list(TRANSFORM ATC_CLI_SOURCES PREPEND ${CMAKE_SOURCE_DIR}/)
add_executable(args_fuzzer args_fuzzer.cc ${ATC_CLI_SOURCES} ${CMAKE_SOURCE_DIR}/src/cli/mpi_support.cc)
# And atc_cli's own libraries (a second list once missed atc_tune, and the link failed again).
get_target_property(ATC_CLI_LIBS atc_cli LINK_LIBRARIES)
target_link_libraries(args_fuzzer PRIVATE ${ATC_CLI_LIBS})
target_compile_options(args_fuzzer PRIVATE -fsanitize=fuzzer,${ATC_FUZZ_SANITIZE} ${ATC_FUZZ_COMMON})
target_link_options(args_fuzzer PRIVATE -fsanitize=fuzzer,${ATC_FUZZ_SANITIZE})

# HDF5 files: the readers of src/io and the analysis, over mutated atc files.
add_executable(hdf5_fuzzer hdf5_fuzzer.cc)
target_link_libraries(hdf5_fuzzer PRIVATE atc_io atc_analysis atc_experiment Threads::Threads)
target_compile_options(hdf5_fuzzer PRIVATE -fsanitize=fuzzer,${ATC_FUZZ_SANITIZE} ${ATC_FUZZ_COMMON})
target_link_options(hdf5_fuzzer PRIVATE -fsanitize=fuzzer,${ATC_FUZZ_SANITIZE})
