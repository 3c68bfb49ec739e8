find_package(benchmark REQUIRED)
add_executable(atc_bench atc_bench.cc)
target_link_libraries(atc_bench PRIVATE atc_run_path atc_io atc_analysis atc_experiment benchmark::benchmark)

# Work-precision of CVODE's settings (solver.* keys) on the paper run: build-bench/bin/atc_tune
add_executable(atc_tune solver_tuning.cc)
target_link_libraries(atc_tune PRIVATE atc_experiment)
