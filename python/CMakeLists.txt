# The Python package atc (python/atc/), staged into ${CMAKE_BINARY_DIR}/python/atc/ by the
# target atc_python, which the default build runs:
#   PYTHONPATH=build/python /usr/bin/python3 -c 'import atc.h5, atc.study'
# The pure-Python modules are copied (a copy, not a link: the staged package is what the tests
# import); a compiled extension atc._core can be built into the same folder.
set(ATC_PYTHON_DIR ${CMAKE_BINARY_DIR}/python CACHE INTERNAL "Folder of the staged Python package atc")
file(GLOB ATC_PYTHON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/atc/*.py)
set(ATC_PYTHON_STAGED "")
foreach(src ${ATC_PYTHON_SOURCES})
  get_filename_component(name ${src} NAME)
  set(dst ${ATC_PYTHON_DIR}/atc/${name})
  add_custom_command(OUTPUT ${dst}
                     COMMAND ${CMAKE_COMMAND} -E make_directory ${ATC_PYTHON_DIR}/atc
                     COMMAND ${CMAKE_COMMAND} -E copy ${src} ${dst}
                     DEPENDS ${src}
                     COMMENT "Staging python/atc/${name}" VERBATIM)
  list(APPEND ATC_PYTHON_STAGED ${dst})
endforeach()
add_custom_target(atc_python ALL DEPENDS ${ATC_PYTHON_STAGED})

# The compiled part, atc._core (src/python/core.cc, pybind11 from Debian's pybind11-dev), built
# for /usr/bin/python3 (ATC_PYTHON: the interpreter with numpy and h5py, never another python3
# on PATH) into the same staged folder. A Python extension is a shared object, so the static
# libraries it links are compiled as position-independent code (-fno-semantic-interposition
# keeps the inlining of -fPIE: the same machine code paths, the same numbers), and it links the
# shared libhdf5 that h5py loads too (ATC_SHARED_HDF5: one HDF5 per process).
option(ATC_WITH_PYTHON "Build the Python extension atc._core (pybind11)" ON)
if(ATC_WITH_PYTHON)
  set(Python_EXECUTABLE ${ATC_PYTHON})
  set(PYBIND11_FINDPYTHON ON)
  find_package(Python 3 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 2.6 CONFIG REQUIRED)
  foreach(lib atc_solver atc_law_mutations atc_experiment atc_tune atc_analysis atc_io atc_report atc_run_path atc_cli)
    set_target_properties(${lib} PROPERTIES POSITION_INDEPENDENT_CODE ON)
    target_compile_options(${lib} PRIVATE -fno-semantic-interposition)
  endforeach()
  # The commands themselves (atc_cli's objects: atc analyze and atc sweep run in-process for
  # atc.analyze and atc.sweep(output=...)), with the shared Boost.Program_options (Debian's
  # static archive is not position-independent); --exclude-libs keeps the static libraries'
  # symbols out of the extension's exports. No LTO (pybind11's default): the objects are the
  # ones the executables link.
  set(CMAKE_INTERPROCEDURAL_OPTIMIZATION OFF)
  find_library(ATC_BOOST_PO_SHARED NAMES libboost_program_options.so REQUIRED)
  pybind11_add_module(atc_core MODULE ${CMAKE_SOURCE_DIR}/src/python/core.cc ${CMAKE_SOURCE_DIR}/src/cli/mpi_support.cc
                      $<TARGET_OBJECTS:atc_cli>)
  target_link_libraries(atc_core PRIVATE atc_run_path atc_report atc_io atc_analysis atc_tune atc_experiment ${ATC_BOOST_PO_SHARED}
                        Threads::Threads)
  target_link_options(atc_core PRIVATE -Wl,--exclude-libs,ALL)
  set_target_properties(atc_core PROPERTIES OUTPUT_NAME _core ATC_SHARED_HDF5 ON
                        LIBRARY_OUTPUT_DIRECTORY ${ATC_PYTHON_DIR}/atc)
  add_dependencies(atc_python atc_core)
endif()
