cmake_minimum_required(VERSION 3.25)
project(atc VERSION 0.1.0 DESCRIPTION "Adaptive task-space control testbed" LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

option(ATC_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(ATC_BUILD_TESTS "Build the test suite" ON)

# SUNDIALS through its own CMake package config. Debian's libsundials 6.4.1 is compiled without
# optimization; scripts/build_sundials.sh builds the same sources at -O3 into .deps/sundials-opt
# (the Quick start scripts run it), and that install is preferred when present.
option(ATC_SYSTEM_SUNDIALS "Use Debian's (unoptimized) libsundials-dev even if an optimized build exists" OFF)
set(ATC_SUNDIALS_PREFIX "${CMAKE_SOURCE_DIR}/.deps/sundials-opt" CACHE PATH
    "Prefix of the SUNDIALS built by scripts/build_sundials.sh")
if(NOT ATC_SYSTEM_SUNDIALS AND EXISTS "${ATC_SUNDIALS_PREFIX}/share/atc-sundials-opt.stamp")
  set(SUNDIALS_DIR "${ATC_SUNDIALS_PREFIX}/lib/cmake/sundials" CACHE PATH "SUNDIALS package config" FORCE)
  set(ATC_SUNDIALS_BUILD "optimized -O3 build of Debian's source (${ATC_SUNDIALS_PREFIX})")
else()
  if(NOT ATC_SYSTEM_SUNDIALS)
    message(WARNING "No optimized SUNDIALS in ${ATC_SUNDIALS_PREFIX} (run scripts/build_sundials.sh): "
                    "using Debian's libsundials-dev, which is compiled without optimization (about 3x slower).")
  endif()
  if(SUNDIALS_DIR MATCHES "sundials-opt")
    unset(SUNDIALS_DIR CACHE)  # back to the system's
  endif()
  set(ATC_SUNDIALS_BUILD "Debian libsundials-dev (unoptimized)")
endif()
find_package(SUNDIALS 6 REQUIRED CONFIG COMPONENTS cvode nvecserial sunmatrixdense sunlinsoldense)
message(STATUS "SUNDIALS: ${ATC_SUNDIALS_BUILD} (${SUNDIALS_DIR})")
find_package(Eigen3 3.4 REQUIRED CONFIG)
find_package(Boost 1.74 REQUIRED COMPONENTS program_options)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(nlohmann_json 3 REQUIRED)
# Debian's python3-h5py/numpy/matplotlib belong to /usr/bin/python3, not to whatever python3
# comes first on PATH.
find_program(ATC_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH REQUIRED)

add_compile_options(-Wall -Wextra -Wpedantic)
if(ATC_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

# Provenance stamped into every output file.
execute_process(COMMAND git rev-parse --short=12 HEAD WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
                OUTPUT_VARIABLE ATC_GIT_COMMIT OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
execute_process(COMMAND git status --porcelain --untracked-files=no WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
                OUTPUT_VARIABLE ATC_GIT_DIRTY OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT ATC_GIT_COMMIT)
  set(ATC_GIT_COMMIT "unknown")
elseif(ATC_GIT_DIRTY)
  set(ATC_GIT_COMMIT "${ATC_GIT_COMMIT}-dirty")
endif()
configure_file(include/atc/version.h.in ${CMAKE_BINARY_DIR}/generated/atc/version.h @ONLY)

# ---- Layers: model -> camera -> control -> closed_loop -> lyapunov -> solver -> experiment -> analysis, io -> cli
add_library(atc_model INTERFACE)
target_include_directories(atc_model INTERFACE ${CMAKE_SOURCE_DIR}/include ${CMAKE_BINARY_DIR}/generated)
target_link_libraries(atc_model INTERFACE Eigen3::Eigen)

add_library(atc_camera INTERFACE)
target_link_libraries(atc_camera INTERFACE atc_model)

add_library(atc_control INTERFACE)
target_link_libraries(atc_control INTERFACE atc_camera)

add_library(atc_closed_loop INTERFACE)
target_link_libraries(atc_closed_loop INTERFACE atc_control)

add_library(atc_lyapunov INTERFACE)
target_link_libraries(atc_lyapunov INTERFACE atc_closed_loop)

add_library(atc_solver STATIC src/solver/cvode_integrator.cc)
target_include_directories(atc_solver PUBLIC ${CMAKE_SOURCE_DIR}/include)
target_link_libraries(atc_solver PRIVATE Eigen3::Eigen SUNDIALS::cvode SUNDIALS::nvecserial
                      SUNDIALS::sunmatrixdense SUNDIALS::sunlinsoldense)

find_path(RANDOM123_INCLUDE_DIR Random123/philox.h REQUIRED)
find_package(Threads REQUIRED)
add_library(atc_experiment STATIC src/experiment/config.cc src/experiment/simulation.cc src/experiment/sweep.cc
            src/experiment/registry.cc src/experiment/registry_yih_wu_2020.cc src/experiment/registry_slotine_li.cc)
target_include_directories(atc_experiment PRIVATE ${RANDOM123_INCLUDE_DIR})
target_link_libraries(atc_experiment PUBLIC atc_lyapunov atc_solver Threads::Threads)

add_library(atc_analysis STATIC src/analysis/verification.cc)
target_link_libraries(atc_analysis PUBLIC atc_experiment)

add_library(atc_io STATIC src/io/hdf5_file.cc src/io/sweep_store.cc)
target_link_libraries(atc_io PUBLIC atc_experiment PRIVATE hdf5::hdf5)

option(ATC_WITH_MPI "Distribute atc sweep over MPI ranks (OpenMPI)" ON)
# The JSON report of atc analyze (schema docs/analyze-report.schema.json), a library of its own for its tests.
add_library(atc_report STATIC src/cli/analyze_report.cc)
target_link_libraries(atc_report PUBLIC atc_io atc_analysis PRIVATE nlohmann_json::nlohmann_json)

add_executable(atc src/cli/main.cc src/cli/commands.cc src/cli/mpi_support.cc)
target_link_libraries(atc PRIVATE atc_report atc_io atc_analysis atc_experiment Boost::program_options Threads::Threads)
if(ATC_WITH_MPI)
  find_package(MPI REQUIRED COMPONENTS CXX)
  target_link_libraries(atc PRIVATE MPI::MPI_CXX)
  target_compile_definitions(atc PRIVATE ATC_WITH_MPI)
endif()

if(ATC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

option(ATC_BUILD_BENCH "Build the Google Benchmark suite in bench/" OFF)
if(ATC_BUILD_BENCH)
  add_subdirectory(bench)
endif()

# libFuzzer targets (clang only): cmake -S . -B build-fuzz -DCMAKE_CXX_COMPILER=clang++
#   -DCMAKE_C_COMPILER=clang -DATC_FUZZ=ON; scripts/fuzz.sh does this and runs them.
option(ATC_FUZZ "Build the libFuzzer targets in fuzz/ (needs clang)" OFF)
if(ATC_FUZZ)
  add_subdirectory(fuzz)
endif()
