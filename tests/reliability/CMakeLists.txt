# Reliability tests (hostile input, injected faults, disk full): see the tests in this folder.
#   ctest -L reliability     all of them (every test name starts with Reliability; under 60 s)
# They run the atc binary (ATC_BINARY), so they depend on it; fixtures are made per process.

function(atc_reliability_test name source labels)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    ATC_BINARY="$<TARGET_FILE:atc>" ATC_SOURCE_DIR="${CMAKE_SOURCE_DIR}" ATC_PYTHON="${ATC_PYTHON}")
  add_dependencies(${name} atc)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300 LABELS "${labels}")
endfunction()

atc_reliability_test(reliability_bad_input_test bad_input_test.cc "reliability")
atc_reliability_test(reliability_hostile_file_test hostile_file_test.cc "reliability")
atc_reliability_test(reliability_fault_test fault_test.cc "reliability" atc_io)
atc_reliability_test(reliability_disk_full_test disk_full_test.cc "reliability" atc_io)
atc_reliability_test(reliability_found_bugs_test found_bugs_test.cc "reliability")
atc_reliability_test(reliability_sequence_test sequence_test.cc "reliability" atc_io)

# getpid() = a constant, by LD_PRELOAD: atc as a PID namespace runs it (io_names_test.cc).
add_library(atc_constant_pid MODULE constant_pid.cc)
atc_reliability_test(reliability_io_names_test io_names_test.cc "reliability" atc_io)
target_compile_definitions(reliability_io_names_test PRIVATE ATC_CONSTANT_PID_SHIM="$<TARGET_FILE:atc_constant_pid>")
add_dependencies(reliability_io_names_test atc_constant_pid)
atc_reliability_test(reliability_excuse_test excuse_test.cc "reliability")
