find_package(benchmark REQUIRED)
add_executable(atc_bench atc_bench.cc)
target_link_libraries(atc_bench PRIVATE atc_run_path atc_io atc_analysis atc_experiment benchmark::benchmark)

# Work-precision of CVODE's settings (solver.* keys) on the paper run: build-bench/bin/atc_tune
add_executable(atc_tune solver_tuning.cc)
target_link_libraries(atc_tune PRIVATE atc_experiment)

# Forward sensitivities against the bare solve (ratios in one run), their accuracy against the
# independent reference, and the AD derivatives' type: build/bin/atc_sens_bench
add_executable(atc_sens_bench sensitivity_bench.cc)
target_link_libraries(atc_sens_bench PRIVATE atc_experiment nlohmann_json::nlohmann_json)
