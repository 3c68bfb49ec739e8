# The law module desired_compensation with CMake, for those who want it (atc law build does the same in one command):
#   cmake -S . -B build -DATC_LAW_BUILD=ATC_BUILD/atc-law-build.txt -DCMAKE_CXX_COMPILER=<its cxx> && cmake --build build
# It compiles the one translation unit atc law build generates, with atc's own flags, into desired_compensation.so here.
cmake_minimum_required(VERSION 3.16)
project(desired_compensation_law CXX)
set(ATC_LAW_BUILD "" CACHE FILEPATH "atc's atc-law-build.txt (its build tree)")
set(CMAKE_BUILD_TYPE "" CACHE STRING "empty: the flags are atc's own" FORCE)
file(STRINGS ${ATC_LAW_BUILD} lines)
set(includes "")
foreach(l IN LISTS lines)
  if(l MATCHES "^cxx_flags = (.*)$")
    set(flags "${CMAKE_MATCH_1}")
  elseif(l MATCHES "^include = (.*)$")
    list(APPEND includes "${CMAKE_MATCH_1}")
  endif()
endforeach()
file(WRITE ${CMAKE_BINARY_DIR}/desired_compensation_module.cc
     "#include \"desired_compensation.h\"\n#include \"atc/experiment/law_module.h\"\n"
     "ATC_LAW_MODULE(atc_law_desired_compensation::Law, &atc_law_desired_compensation::ValidateLaw, \"${flags}\");\n")
add_library(desired_compensation MODULE ${CMAKE_BINARY_DIR}/desired_compensation_module.cc)
separate_arguments(flag_list UNIX_COMMAND "${flags}")
target_compile_options(desired_compensation PRIVATE ${flag_list})
target_include_directories(desired_compensation PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${includes})
target_link_options(desired_compensation PRIVATE -nodefaultlibs -lgcc_eh -lgcc -lc -lm)
set_target_properties(desired_compensation PROPERTIES PREFIX "" SUFFIX ".so" CXX_VISIBILITY_PRESET hidden
                      POSITION_INDEPENDENT_CODE ON LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR})
