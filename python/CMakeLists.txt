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
