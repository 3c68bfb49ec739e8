find_package(benchmark REQUIRED)
add_executable(atc_bench atc_bench.cc)
target_link_libraries(atc_bench PRIVATE atc_io atc_analysis atc_experiment benchmark::benchmark)
