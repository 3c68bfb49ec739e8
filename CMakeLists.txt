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
find_package(SUNDIALS 6 REQUIRED CONFIG COMPONENTS cvodes arkode nvecserial sunmatrixdense sunlinsoldense)
message(STATUS "SUNDIALS: ${ATC_SUNDIALS_BUILD} (${SUNDIALS_DIR})")
find_package(Eigen3 3.4 REQUIRED CONFIG)
find_package(Threads REQUIRED)
# Start-up time (docs/performance.md): Debian's shared libhdf5_serial.so pulls in libcurl, GnuTLS,
# LDAP and Kerberos for a remote-file driver atc never uses, and resolving them took ~17 ms of a
# 29 ms `atc --version`. Linked from Debian's own static archives (libhdf5.a and its szip/zlib;
# HDF5's ROS3 driver, the only user of curl and libcrypto, is not referenced and stays out) with
# Boost.Program_options static too, atc loads only libstdc++, libm, libgcc_s and libc.
# The sanitizer and fuzz builds keep the shared libraries: tests/lsan.supp names
# libhdf5_serial.so, and scripts/fuzz.sh tells libhdf5's own bugs from atc's by the library a
# crash's frame is in (statically linked, every frame would be in the fuzzer binary).
if(ATC_SANITIZE OR ATC_FUZZ)
  set(ATC_STATIC_DEPS_DEFAULT OFF)
else()
  set(ATC_STATIC_DEPS_DEFAULT ON)
endif()
option(ATC_STATIC_DEPS "Link HDF5 (with szip, zlib) and Boost.Program_options statically (fast start-up)"
       ${ATC_STATIC_DEPS_DEFAULT})
if(ATC_STATIC_DEPS)
  set(Boost_USE_STATIC_LIBS ON)
endif()
find_package(Boost 1.74 REQUIRED COMPONENTS program_options)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(nlohmann_json 3 REQUIRED)
add_library(atc_hdf5 INTERFACE)
if(ATC_STATIC_DEPS)
  # FindHDF5 reports the shared library; Debian installs the archive beside it.
  list(GET HDF5_C_LIBRARIES 0 ATC_HDF5_SHARED)
  get_filename_component(ATC_HDF5_LIBDIR "${ATC_HDF5_SHARED}" DIRECTORY)
  find_library(ATC_HDF5_STATIC NAMES libhdf5.a libhdf5_serial.a HINTS "${ATC_HDF5_LIBDIR}" NO_DEFAULT_PATH)
  find_library(ATC_SZ_STATIC NAMES libsz.a)
  find_library(ATC_AEC_STATIC NAMES libaec.a)
  find_library(ATC_Z_STATIC NAMES libz.a)
  foreach(v ATC_HDF5_STATIC ATC_SZ_STATIC ATC_AEC_STATIC ATC_Z_STATIC)
    if(NOT ${v})
      message(FATAL_ERROR "ATC_STATIC_DEPS: ${v} not found (libhdf5-dev, libaec-dev, zlib1g-dev); "
                          "-DATC_STATIC_DEPS=OFF links the shared libraries")
    endif()
  endforeach()
  message(STATUS "HDF5: static ${ATC_HDF5_STATIC}")
  target_include_directories(atc_hdf5 INTERFACE ${HDF5_C_INCLUDE_DIRS})
  target_compile_definitions(atc_hdf5 INTERFACE ${HDF5_C_DEFINITIONS})
  # What libhdf5.a itself needs: szip (libsz over libaec), zlib, threads (thread-safe build),
  # libdl (plugin filters), libm.
  target_link_libraries(atc_hdf5 INTERFACE ${ATC_HDF5_STATIC} ${ATC_SZ_STATIC} ${ATC_AEC_STATIC}
                        ${ATC_Z_STATIC} Threads::Threads ${CMAKE_DL_LIBS} m)
else()
  target_link_libraries(atc_hdf5 INTERFACE hdf5::hdf5)
endif()
# The shared libhdf5 for a target with ATC_SHARED_HDF5 set (the Python extension: h5py loads the
# same library into the same process, and one HDF5 per process is what HDF5 supports).
add_library(atc_hdf5_shared INTERFACE)
target_link_libraries(atc_hdf5_shared INTERFACE hdf5::hdf5)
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

# ---- Law modules (experiment/law_modules.h, docs/writing-a-law.md): what `atc law build` compiles
# a module with, and the ABI a module must share with this atc. The flags are atc's own (the build
# type's, the warnings, the sanitizers); the hash covers atc's version and commit, the compiler,
# those flags and the contents of every header under include/atc (a header edited re-runs this
# configuration, so that the hash follows it).
string(TOUPPER "${CMAKE_BUILD_TYPE}" ATC_BUILD_TYPE_UPPER)
set(ATC_LAW_CXX_FLAGS "${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${ATC_BUILD_TYPE_UPPER}} -std=c++17 -Wall -Wextra -Wpedantic")
if(ATC_SANITIZE)
  string(APPEND ATC_LAW_CXX_FLAGS " -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined")
endif()
string(REGEX REPLACE "  +" " " ATC_LAW_CXX_FLAGS "${ATC_LAW_CXX_FLAGS}")
string(STRIP "${ATC_LAW_CXX_FLAGS}" ATC_LAW_CXX_FLAGS)
file(GLOB_RECURSE ATC_LAW_ABI_HEADERS RELATIVE ${CMAKE_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/include/atc/*.h ${CMAKE_SOURCE_DIR}/include/atc/*.h.in)
list(SORT ATC_LAW_ABI_HEADERS)
set(ATC_LAW_ABI_TEXT "${PROJECT_VERSION} ${ATC_GIT_COMMIT}\n${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION}\n${ATC_LAW_CXX_FLAGS}\n")
foreach(h ${ATC_LAW_ABI_HEADERS})
  file(SHA256 ${CMAKE_SOURCE_DIR}/${h} hh)
  string(APPEND ATC_LAW_ABI_TEXT "${h} ${hh}\n")
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/${h})
endforeach()
string(SHA256 ATC_LAW_ABI_HASH "${ATC_LAW_ABI_TEXT}")
set(ATC_LAW_VERSION "${PROJECT_VERSION} (${ATC_GIT_COMMIT})")
configure_file(include/atc/law_abi_generated.h.in ${CMAKE_BINARY_DIR}/generated/atc/law_abi_generated.h @ONLY)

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

add_library(atc_solver STATIC src/solver/cvode_integrator.cc src/solver/arkode_integrator.cc src/solver/integrator.cc)
target_include_directories(atc_solver PUBLIC ${CMAKE_SOURCE_DIR}/include)
target_link_libraries(atc_solver PRIVATE Eigen3::Eigen SUNDIALS::cvodes SUNDIALS::arkode SUNDIALS::nvecserial
                      SUNDIALS::sunmatrixdense SUNDIALS::sunlinsoldense)

# ---- The control laws (docs/adding-a-law.md): one atc_law line each, the default (yih_wu_2020)
# first; the order is Registry()'s. A law's registry file is compiled twice: its production models
# (flattened) into atc_experiment, its testing mutations (-DATC_LAW_MUTATIONS, not flattened) into
# atc_law_mutations. The list generates atc/experiment/law_list.h, the one place every law is named
# (Registry(), experiment::RegisteredLaws).
set(ATC_LAW_SOURCES "")
set(ATC_LAW_INCLUDES "")
set(ATC_LAW_DECLARATIONS "")
set(ATC_LAW_TYPES "")
set(ATC_LAW_HEADERS "")
macro(atc_law type header source)
  list(APPEND ATC_LAW_SOURCES ${source})
  string(APPEND ATC_LAW_INCLUDES "#include \"${header}\"\n")
  string(APPEND ATC_LAW_DECLARATIONS "ATC_DECLARE_LAW(${type});\n")
  list(APPEND ATC_LAW_TYPES ${type})
  list(APPEND ATC_LAW_HEADERS ${header})
endmacro()
atc_law(control::YihWu2020 atc/control/yih_wu_2020.h src/experiment/registry_yih_wu_2020.cc)
atc_law(control::SlotineLiKnownKinematics atc/control/slotine_li_known_kinematics.h src/experiment/registry_slotine_li.cc)
atc_law(control::CheahLiuSlotine2006 atc/control/cheah_liu_slotine_2006.h src/experiment/registry_cheah_liu_slotine.cc)
atc_law(control::TransposeJacobianAdaptive atc/control/transpose_jacobian_adaptive.h src/experiment/registry_transpose_jacobian.cc)
string(REPLACE ";" ", " ATC_LAW_TYPE_LIST "${ATC_LAW_TYPES}")
# What `atc law build` and `atc law new --from` read (src/cli/law_command.cc): the compiler, the
# flags above, the include directories, and each built-in law's C++ type, header and registry file
# in Registry() order. In the build tree; `atc law build` finds it beside the atc binary's bin/.
get_target_property(ATC_EIGEN_INCLUDES Eigen3::Eigen INTERFACE_INCLUDE_DIRECTORIES)
set(ATC_LAW_BUILD_TEXT "# Generated by CMake (CMakeLists.txt, law modules): how atc law build compiles a law module.\n")
string(APPEND ATC_LAW_BUILD_TEXT "cxx = ${CMAKE_CXX_COMPILER}\n")
string(APPEND ATC_LAW_BUILD_TEXT "cxx_flags = ${ATC_LAW_CXX_FLAGS}\n")
string(APPEND ATC_LAW_BUILD_TEXT "module_flags = -fPIC -fvisibility=hidden -shared -nodefaultlibs -lgcc_eh -lgcc -lc -lm\n")
foreach(d ${CMAKE_SOURCE_DIR}/include ${CMAKE_BINARY_DIR}/generated ${ATC_EIGEN_INCLUDES})
  string(APPEND ATC_LAW_BUILD_TEXT "include = ${d}\n")
endforeach()
string(APPEND ATC_LAW_BUILD_TEXT "abi_hash = ${ATC_LAW_ABI_HASH}\n")
string(APPEND ATC_LAW_BUILD_TEXT "source_dir = ${CMAKE_SOURCE_DIR}\n")
list(LENGTH ATC_LAW_TYPES ATC_LAW_COUNT)
math(EXPR ATC_LAW_LAST "${ATC_LAW_COUNT} - 1")
foreach(i RANGE ${ATC_LAW_LAST})
  list(GET ATC_LAW_TYPES ${i} t)
  list(GET ATC_LAW_HEADERS ${i} h)
  list(GET ATC_LAW_SOURCES ${i} src)
  string(APPEND ATC_LAW_BUILD_TEXT "law = ${t} ${h} ${src}\n")
endforeach()
file(WRITE ${CMAKE_BINARY_DIR}/atc-law-build.txt.new "${ATC_LAW_BUILD_TEXT}")
configure_file(${CMAKE_BINARY_DIR}/atc-law-build.txt.new ${CMAKE_BINARY_DIR}/atc-law-build.txt COPYONLY)
configure_file(include/atc/experiment/law_list.h.in ${CMAKE_BINARY_DIR}/generated/atc/experiment/law_list.h @ONLY)
add_library(atc_law_mutations OBJECT ${ATC_LAW_SOURCES})
target_compile_definitions(atc_law_mutations PRIVATE ATC_LAW_MUTATIONS)
target_link_libraries(atc_law_mutations PRIVATE atc_lyapunov)

find_path(RANDOM123_INCLUDE_DIR Random123/philox.h REQUIRED)
add_library(atc_experiment STATIC src/experiment/config_values.cc src/experiment/config_keys.cc src/experiment/ini.cc src/experiment/validation.cc src/experiment/factories.cc src/experiment/memory.cc src/experiment/run_plan.cc src/experiment/run_result.cc src/experiment/simulation.cc src/experiment/events.cc src/experiment/sweep.cc src/experiment/parallel.cc
            src/experiment/registry.cc src/experiment/law_modules.cc ${ATC_LAW_SOURCES} $<TARGET_OBJECTS:atc_law_mutations>
            src/experiment/sensitivity.cc src/experiment/sensitivity_yih_wu_2020.cc src/experiment/sensitivity_slotine_li.cc
            src/experiment/sensitivity_cheah_liu_slotine.cc src/experiment/sensitivity_transpose_jacobian.cc)
target_include_directories(atc_experiment PRIVATE ${RANDOM123_INCLUDE_DIR})
target_link_libraries(atc_experiment PUBLIC atc_lyapunov atc_solver Threads::Threads ${CMAKE_DL_LIBS})
# The event schedule as a pure function of the configuration (events.h), which analysis judges held inputs by.
target_sources(atc_experiment PRIVATE src/experiment/event_schedule.cc)

# atc tune's engine (experiment/tune.h): NLopt (Debian's libnlopt-cxx-dev; its C library, which
# loads no C++ runtime) over the sensitivities of atc_experiment.
find_package(NLopt REQUIRED)
add_library(atc_tune STATIC src/experiment/tune.cc src/experiment/tune_settings.cc src/experiment/tune_gain_conditions.cc)
target_link_libraries(atc_tune PUBLIC atc_experiment PRIVATE NLopt::nlopt)

add_library(atc_analysis STATIC src/analysis/verification.cc src/analysis/held_inputs.cc src/analysis/audit.cc)
target_link_libraries(atc_analysis PUBLIC atc_experiment)

add_library(atc_io STATIC src/io/hdf5_support.cc src/io/run_file_writer.cc src/io/run_file_reader.cc src/io/global_heap.cc src/io/output_file.cc src/io/sweep_store.cc src/io/sensitivity_file.cc src/io/tune_file.cc)
target_link_libraries(atc_io PUBLIC atc_experiment PRIVATE $<IF:$<BOOL:$<TARGET_PROPERTY:ATC_SHARED_HDF5>>,atc_hdf5_shared,atc_hdf5>)

# The JSON report of atc analyze (schema docs/analyze-report.schema.json), a library of its own for its tests.
add_library(atc_report STATIC src/cli/analyze_report.cc)
target_link_libraries(atc_report PUBLIC atc_io atc_analysis PRIVATE nlohmann_json::nlohmann_json)

# The one run path of atc run (src/cli/run_path.h: plan -> simulate -> verify -> write), a
# library of its own so that its tests and the benchmarks' "atc run as shipped" call it too.
add_library(atc_run_path STATIC src/cli/run_path.cc)
target_link_libraries(atc_run_path PUBLIC atc_io atc_analysis atc_experiment)

# Two executables from the same sources, as HPC codes ship them (GROMACS: gmx and gmx_mpi):
# `atc` without MPI, which starts without loading OpenMPI (~4 ms of libraries), and `atc-mpi`,
# built with OpenMPI, for `mpirun -n K atc-mpi sweep ...`. `atc` refuses to run under a launcher
# that started more than one process (src/cli/mpi_support.cc).
# main.cc is the executables' own (the Python extension links the commands without it).
add_library(atc_cli OBJECT src/cli/arguments.cc src/cli/summaries.cc src/cli/run_command.cc
            src/cli/sweep_command.cc src/cli/merge_command.cc src/cli/analyze_command.cc src/cli/identity_command.cc
            src/cli/sens_command.cc src/cli/tune_command.cc src/cli/law_command.cc src/cli/law_check.cc)
target_link_libraries(atc_cli PUBLIC atc_run_path atc_report atc_io atc_analysis atc_tune atc_experiment Boost::program_options Threads::Threads)
add_executable(atc src/cli/main.cc src/cli/mpi_support.cc)
target_link_libraries(atc PRIVATE atc_cli)
# Law modules resolve atc's own functions (and its libstdc++) from the executable that loads them.
set_target_properties(atc PROPERTIES ENABLE_EXPORTS ON)
if(ATC_STATIC_DEPS)
  # atc loads no C++ shared library now, so libstdc++ can be static too: ld.so then resolves
  # ~100 symbols instead of ~1800 (LD_DEBUG=statistics). Not for atc-mpi: libmpi_cxx.so brings
  # its own shared libstdc++.
  target_link_options(atc PRIVATE -static-libstdc++ -static-libgcc)
endif()
option(ATC_WITH_MPI "Build atc-mpi, the atc that distributes atc sweep over MPI ranks (OpenMPI)" ON)
if(ATC_WITH_MPI)
  find_package(MPI REQUIRED COMPONENTS CXX)
  add_executable(atc-mpi src/cli/main.cc src/cli/mpi_support.cc)
  target_link_libraries(atc-mpi PRIVATE atc_cli MPI::MPI_CXX)
  set_target_properties(atc-mpi PROPERTIES ENABLE_EXPORTS ON)
  target_compile_definitions(atc-mpi PRIVATE ATC_WITH_MPI)
endif()

# The Python package atc (python/atc/), staged into build/python/ by the default build.
add_subdirectory(python)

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
