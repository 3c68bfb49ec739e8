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
atc_reliability_test(reliability_excuse_test excuse_test.cc "reliability")
