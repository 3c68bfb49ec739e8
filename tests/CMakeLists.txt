find_package(GTest REQUIRED)
include(GoogleTest)

# One test executable per header, named after it. Each links the library of the layer it tests
# (and what that layer needs); the CLI tests also run the built executables.
# ATC_MPI_BINARY is atc-mpi (empty when built without MPI).
if(TARGET atc-mpi)
  set(ATC_MPI_BINARY "$<TARGET_FILE:atc-mpi>")
else()
  set(ATC_MPI_BINARY "")
endif()
function(atc_test name source)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    ATC_BINARY="$<TARGET_FILE:atc>" ATC_MPI_BINARY="${ATC_MPI_BINARY}" ATC_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
    ATC_PYTHON="${ATC_PYTHON}")
  # PYTHONPATH: the staged Python package atc, which analysis/*.py import.
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 ENVIRONMENT "PYTHONPATH=${ATC_PYTHON_DIR}")
endfunction()

atc_test(two_link_arm_test model/two_link_arm_test.cc atc_experiment)
atc_test(fixed_camera_test camera/fixed_camera_test.cc atc_experiment)
atc_test(trajectory_test control/trajectory_test.cc atc_control)
atc_test(control_laws_test control/control_laws_test.cc atc_experiment)
atc_test(projection_test control/projection_test.cc atc_analysis)
atc_test(lyapunov_test lyapunov/lyapunov_test.cc atc_experiment)
atc_test(closed_loop_test closed_loop/closed_loop_test.cc atc_experiment)
atc_test(cvode_integrator_test solver/cvode_integrator_test.cc atc_solver)
atc_test(config_test experiment/config_test.cc atc_experiment)
atc_test(memory_test experiment/memory_test.cc atc_experiment)
atc_test(input_ranges_test experiment/input_ranges_test.cc atc_tune)
atc_test(registry_test experiment/registry_test.cc atc_experiment)
atc_test(simulation_test experiment/simulation_test.cc atc_experiment)
atc_test(sensitivity_test experiment/sensitivity_test.cc atc_experiment)
atc_test(effects_test experiment/effects_test.cc atc_analysis)
atc_test(hybrid_methods_test experiment/hybrid_methods_test.cc atc_run_path)  # issue 27: solver.method on whole runs
atc_test(hdf5_file_test io/hdf5_file_test.cc atc_io)
atc_test(schema1_compat_test io/schema1_compat_test.cc atc_io)
atc_test(schema3_compat_test io/schema3_compat_test.cc atc_io)
atc_test(atc_cli_test cli/atc_cli_test.cc atc_io)
atc_test(run_path_test cli/run_path_test.cc atc_run_path)
add_dependencies(atc_cli_test atc atc_python)
atc_test(atc_sens_test cli/atc_sens_test.cc atc_io nlohmann_json::nlohmann_json)
add_dependencies(atc_sens_test atc)
atc_test(atc_inputs_test cli/atc_inputs_test.cc GTest::gtest)
add_dependencies(atc_inputs_test atc)

add_test(NAME ReferenceCrossCheck.AgreesWithIndependentScipyImplementation
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cross_check_reference.sh $<TARGET_FILE:atc> ${ATC_PYTHON} ${CMAKE_SOURCE_DIR})
set_tests_properties(ReferenceCrossCheck.AgreesWithIndependentScipyImplementation PROPERTIES TIMEOUT 300)
# The comparison laws against their independent NumPy/SciPy implementations (2 s each), written
# from docs/controllers.md alone; each first checks its own V' against the stated one.
foreach(type slotine_li_known_kinematics cheah_liu_slotine_2006 transpose_jacobian_adaptive)
  add_test(NAME ReferenceCrossCheck.${type}
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cross_check_reference.sh $<TARGET_FILE:atc> ${ATC_PYTHON} ${CMAKE_SOURCE_DIR} ${type})
  set_tests_properties(ReferenceCrossCheck.${type} PROPERTIES TIMEOUT 300)
endforeach()
# atc sens against central differences of the independent Python loop: the stored reference
# (tests/data/sensitivity_reference.json) and a re-run of the script on a subset (about 1 min).
add_test(NAME SensitivityReference.GradientsAgreeWithIndependentCentralDifferences
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/sens_reference_test.sh $<TARGET_FILE:atc> ${ATC_PYTHON} ${CMAKE_SOURCE_DIR})
set_tests_properties(SensitivityReference.GradientsAgreeWithIndependentCentralDifferences PROPERTIES TIMEOUT 600)
# analysis/compare.py on a small paired sweep of every type, and its refusals.
add_test(NAME CompareStudy.PairedSweepsFiguresTableAndRefusals
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/compare_test.sh $<TARGET_FILE:atc> ${ATC_PYTHON} ${CMAKE_SOURCE_DIR})
set_tests_properties(CompareStudy.PairedSweepsFiguresTableAndRefusals PROPERTIES ENVIRONMENT "PYTHONPATH=${ATC_PYTHON_DIR}" TIMEOUT 300)
# A small singularity study (scripts/run_singularity.sh, analysis/singularity.py) and atc analyze on it.
add_test(NAME SingularityStudy.SmallPairedStudyAnalyzeAndRefusals
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/singularity_test.sh $<TARGET_FILE:atc> ${ATC_PYTHON} ${CMAKE_SOURCE_DIR})
set_tests_properties(SingularityStudy.SmallPairedStudyAnalyzeAndRefusals PROPERTIES ENVIRONMENT "PYTHONPATH=${ATC_PYTHON_DIR}" TIMEOUT 300)
# analysis/robustness.py on a tiny grid sweep (existing keys): its per-cell numbers against /runs
# read with h5py, an atc.run/3 file with the effects' figures, and its refusals (about 10 s on an idle machine).
add_test(NAME RobustnessMaps.GridSweepCellsAgainstRunsAndRefusals
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/robustness_test.sh $<TARGET_FILE:atc> ${ATC_PYTHON} ${CMAKE_SOURCE_DIR})
set_tests_properties(RobustnessMaps.GridSweepCellsAgainstRunsAndRefusals PROPERTIES ENVIRONMENT "PYTHONPATH=${ATC_PYTHON_DIR}" TIMEOUT 120)
# atc.study (python/atc/study.py), the study scripts' shared layer, with pytest: the INI rule against
# atc's own reader and ToIni, the grid words and run order, the verdicts against atc analyze, quantiles
# and Wilson intervals against SciPy and atc analyze, the figure options (about 15 s on 2 shared cores).
add_test(NAME Python.Study
         COMMAND ${ATC_PYTHON} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/python/test_study.py)
set_tests_properties(Python.Study PROPERTIES TIMEOUT 300 ENVIRONMENT
                     "PYTHONPATH=${ATC_PYTHON_DIR};ATC_BINARY=$<TARGET_FILE:atc>;ATC_SOURCE_DIR=${CMAKE_SOURCE_DIR};MPLBACKEND=Agg")
# atc's Python API (python/atc/api.py over the extension atc._core) against the atc executable:
# atc.run bit for bit the arrays of atc run's file and its verdict atc analyze's run object,
# atc.sweep the file of atc sweep, analyze/open/keys, hostile input (ValueError with the CLI's
# line, no crash), the GIL released, the notebook example of docs/python.md (about 15 s).
if(TARGET atc_core)
  add_test(NAME Python.Api
           COMMAND ${ATC_PYTHON} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/python/test_api.py)
  set_tests_properties(Python.Api PROPERTIES TIMEOUT 300 ENVIRONMENT
                       "PYTHONPATH=${ATC_PYTHON_DIR};ATC_BINARY=$<TARGET_FILE:atc>;ATC_SOURCE_DIR=${CMAKE_SOURCE_DIR};MPLBACKEND=Agg")
endif()
# Every study script's documented small run (scripts/run_{paper,compare,robustness,singularity}.sh):
# each works, writes only into its OUT_ROOT, and leaves docs/ as it was (45 s of CPU: LABEL studies).
add_test(NAME Studies.DocumentedSmallRuns
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/studies/small_runs_test.sh $<TARGET_FILE:atc> ${ATC_PYTHON} ${CMAKE_SOURCE_DIR})
set_tests_properties(Studies.DocumentedSmallRuns PROPERTIES TIMEOUT 900 LABELS "studies"
                     ENVIRONMENT "ATC_PYTHONPATH=${ATC_PYTHON_DIR};MPLBACKEND=Agg")
atc_test(sweep_test experiment/sweep_test.cc atc_experiment)
atc_test(atc_sweep_test cli/atc_sweep_test.cc atc_io)
add_dependencies(atc_sweep_test atc)
if(TARGET atc-mpi)
  add_dependencies(atc_sweep_test atc-mpi)
endif()
atc_test(verification_test analysis/verification_test.cc atc_analysis)
atc_test(atc_analyze_test cli/atc_analyze_test.cc GTest::gtest)
add_dependencies(atc_analyze_test atc atc_python)
atc_test(analyze_report_test cli/analyze_report_test.cc atc_report nlohmann_json::nlohmann_json)
atc_test(atc_analyze_report_test cli/atc_analyze_report_test.cc GTest::gtest)
add_dependencies(atc_analyze_report_test atc)
add_subdirectory(reliability)
add_subdirectory(docs)

# scripts/slurm/ on a real single-node Slurm (slurm-wlm + munge, daemons private to the test):
# a 4-task job array plus the merge equal the single-process sweep bit for bit. Exit 77 = skipped
# (no Slurm/munge, not root, or the daemons did not come up), with the reason in the output.
add_test(NAME Slurm.JobArrayAndMergeEqualTheSingleProcessSweep
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/slurm/slurm_array_test.sh $<TARGET_FILE:atc> ${ATC_PYTHON} ${CMAKE_SOURCE_DIR})
set_tests_properties(Slurm.JobArrayAndMergeEqualTheSingleProcessSweep PROPERTIES
                     TIMEOUT 300 SKIP_RETURN_CODE 77 LABELS "slurm")
# scripts/slurm/ with a stand-in sbatch (tests/slurm/fake_sbatch, sbatch's %-patterns): the
# identity rules (a changed configuration or atc option is refused) and the escaping of paths,
# on every machine (about 10 s).
add_test(NAME SlurmScripts.IdentityRulesAndEscapedPathsWithAStandInSbatch
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/slurm/slurm_scripts_test.sh $<TARGET_FILE:atc> ${ATC_PYTHON} ${CMAKE_SOURCE_DIR})
set_tests_properties(SlurmScripts.IdentityRulesAndEscapedPathsWithAStandInSbatch PROPERTIES TIMEOUT 300)
# Files of schema atc.run/2 (tests/data/schema2): the release's verdicts in atc analyze, and
# atc run --from replaying them bit for bit.
add_test(NAME Schema2Compat.AnalyzeVerdictsAndBitForBitReplay
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/io/schema2_compat_test.sh $<TARGET_FILE:atc> ${ATC_PYTHON} ${CMAKE_SOURCE_DIR})
set_tests_properties(Schema2Compat.AnalyzeVerdictsAndBitForBitReplay PROPERTIES TIMEOUT 300)
# Files of schema atc.run/3 with effects (tests/data/schema3, written at 071486c, before issue 27
# added figures and /runs `method`): verdicts, stored figures, bit-for-bit replay, and a figure
# list that is not the first of the model's refused.
add_test(NAME Schema3Compat.EffectsFilesOfTheReleaseBeforeTheChatterFigures
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/io/schema3_compat_test.sh $<TARGET_FILE:atc> ${ATC_PYTHON} ${CMAKE_SOURCE_DIR})
set_tests_properties(Schema3Compat.EffectsFilesOfTheReleaseBeforeTheChatterFigures PROPERTIES TIMEOUT 300)

# The whiteboard rules of the layers over the include graph (tests/house/include_rules.py): io
# includes no solver, analysis or law header, analysis and cli no law or effects header, only
# src/solver includes SUNDIALS and only src/io HDF5, and no layer includes a higher one. The
# self-test shows each rule catching a tree that breaks it.
add_test(NAME House.IncludeRules COMMAND ${ATC_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/house/include_rules.py ${CMAKE_SOURCE_DIR})
add_test(NAME House.IncludeRulesCatchEachBreach COMMAND ${ATC_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/house/include_rules.py --self-test)
set_tests_properties(House.IncludeRules House.IncludeRulesCatchEachBreach PROPERTIES LABELS "house" TIMEOUT 60)
# A sweep written before controller.gamma_g (tests/data/legacy_gamma): the same config_hash from
# today's atc (the shards merge) and its run replayed bit for bit.
add_test(NAME LegacyGammaD.ShardOf071486cMergesAndReplaysBitForBit
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/experiment/legacy_gamma_test.sh $<TARGET_FILE:atc> ${ATC_PYTHON} ${CMAKE_SOURCE_DIR})
set_tests_properties(LegacyGammaD.ShardOf071486cMergesAndReplaysBitForBit PROPERTIES TIMEOUT 120)
# Law modules (docs/writing-a-law.md): a module copied from slotine_li_known_kinematics gives the
# built-in law's runs bit for bit (run, sweep on 1 and 2 threads and 2 MPI ranks, analyze, run
# --from, compare.py); the refusals at load and by provenance, each exit 2 with one line. Builds
# three modules (about a minute each at -O3 on an idle machine): LABELS law_module.
if(ATC_WITH_MPI)
  set(ATC_LAW_TEST_MPI $<TARGET_FILE:atc-mpi>)
else()
  set(ATC_LAW_TEST_MPI "")
endif()
add_test(NAME LawModule.CopyIsBitForBitAndRefusalsExit2
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/law/law_module_test.sh $<TARGET_FILE:atc> ${ATC_PYTHON} ${CMAKE_SOURCE_DIR} ${ATC_LAW_TEST_MPI})
set_tests_properties(LawModule.CopyIsBitForBitAndRefusalsExit2 PROPERTIES TIMEOUT 900 LABELS law_module)
# atc law check on every built-in law passes (the suite of the project's own tests, through the
# registry), and on a mutant of one fails with exit 4 (what shows the suite can fail).
add_test(NAME LawCheck.BuiltInLawsPassAndAMutantFails
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/law/law_check_test.sh $<TARGET_FILE:atc>)
set_tests_properties(LawCheck.BuiltInLawsPassAndAMutantFails PROPERTIES TIMEOUT 300)
# Under ASan only (scripts/sanitize.sh): a module that reads past its declared state is caught by
# atc law check and atc run (ASan's overflow report at the module's line), and its unedited copy
# passes. Two modules at the sanitizer build's -O1 (LABELS module_asan: not excluded there).
if(ATC_SANITIZE)
  add_test(NAME LawModule.AnOverReadIsCaughtUnderASan
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/law/law_overread_test.sh $<TARGET_FILE:atc>)
  set_tests_properties(LawModule.AnOverReadIsCaughtUnderASan PROPERTIES TIMEOUT 600 LABELS module_asan)
endif()
# The worked example of docs/writing-a-law.md (examples/laws/desired_compensation): built, checked,
# run and analyzed as a user would.
add_test(NAME LawExample.DesiredCompensationBuildsAndPassesTheCheck
         COMMAND bash ${CMAKE_SOURCE_DIR}/examples/laws/check_example.sh $<TARGET_FILE:atc> ${CMAKE_SOURCE_DIR}/examples/laws/desired_compensation)
set_tests_properties(LawExample.DesiredCompensationBuildsAndPassesTheCheck PROPERTIES TIMEOUT 600 LABELS law_module)
# atc tune on a small problem: the same history on 1 and 2 threads and 2 MPI ranks, --resume,
# the outputs (T.h5 verified by atc analyze, T.ini, --json), and bad [tune] input (exit 2, one line).
add_test(NAME Tune.SameHistoryOnThreadsAndRanksResumeOutputsAndRefusals
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/tune_test.sh $<TARGET_FILE:atc> "${ATC_MPI_BINARY}" ${ATC_PYTHON} ${CMAKE_SOURCE_DIR})
set_tests_properties(Tune.SameHistoryOnThreadsAndRanksResumeOutputsAndRefusals PROPERTIES TIMEOUT 600)
