find_package(benchmark REQUIRED)
add_executable(atc_bench atc_bench.cc)
target_link_libraries(atc_bench PRIVATE atc_run_path atc_io atc_analysis atc_experiment benchmark::benchmark)

# Work-precision of CVODE's settings (solver.* keys) on the paper run: build/bin/atc_solver_tuning
# (named so since the library atc_tune exists: the executable atc_tune made the configuration fail)
add_executable(atc_solver_tuning solver_tuning.cc)
target_link_libraries(atc_solver_tuning PRIVATE atc_experiment)

# Forward sensitivities against the bare solve (ratios in one run), their accuracy against the
# independent reference, and the AD derivatives' type: build/bin/atc_sens_bench
add_executable(atc_sens_bench sensitivity_bench.cc)
target_link_libraries(atc_sens_bench PRIVATE atc_experiment nlohmann_json::nlohmann_json)
