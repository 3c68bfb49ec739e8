// Benchmarks of the hot paths and of whole runs (Google Benchmark). Timings belong here, never
// in unit tests; compare ratios measured in one run, the machines are shared and noisy.
//   cmake -S . -B build -DATC_BUILD_BENCH=ON && cmake --build build -j2 && build/bin/atc_bench
#include <unistd.h>

#include <benchmark/benchmark.h>

#include "atc/analysis/verification.h"
#include "atc/experiment/simulation.h"
#include "atc/io/hdf5_file.h"
#include "atc/lyapunov/lyapunov.h"

namespace {

using atc::closed_loop::State;
using atc::closed_loop::StateLayout;

struct Fixture {
  atc::experiment::Config cfg;
  atc::closed_loop::ClosedLoop loop = atc::experiment::MakeClosedLoop(cfg);
  State<double> z = atc::experiment::MakeInitialState(loop, cfg);
  Fixture() { z(StateLayout::kQdot) = 0.3; z(StateLayout::kQdot + 1) = -0.2; }  // a generic state
};

void BM_Rhs(benchmark::State& st) {
  Fixture fx;
  State<double> f;
  double t = 0.1;
  for (auto _ : st) {
    fx.loop.CalcDerivatives(t, fx.z, f);
    benchmark::DoNotOptimize(f.data());
    t += 1e-9;
  }
}
BENCHMARK(BM_Rhs);

void BM_JacobianAD(benchmark::State& st) {
  Fixture fx;
  for (auto _ : st) benchmark::DoNotOptimize(fx.loop.Jacobian(0.1, fx.z));
}
BENCHMARK(BM_JacobianAD);

// What CVODE's difference-quotient Jacobian costs: one extra f per column.
void BM_JacobianDifferenceQuotients(benchmark::State& st) {
  Fixture fx;
  State<double> f0, f;
  Eigen::Matrix<double, 15, 15> J;
  for (auto _ : st) {
    fx.loop.CalcDerivatives(0.1, fx.z, f0);
    for (int j = 0; j < 15; ++j) {
      State<double> zp = fx.z;
      const double h = 1e-8 * std::max(1.0, std::fabs(zp(j)));
      zp(j) += h;
      fx.loop.CalcDerivatives(0.1, zp, f);
      J.col(j) = (f - f0) / h;
    }
    benchmark::DoNotOptimize(J.data());
  }
}
BENCHMARK(BM_JacobianDifferenceQuotients);

void BM_LyapunovValue(benchmark::State& st) {
  Fixture fx;
  for (auto _ : st) benchmark::DoNotOptimize(atc::lyapunov::LyapunovValue(fx.loop, 0.1, fx.z));
}
BENCHMARK(BM_LyapunovValue);

void BM_LyapunovRateGradient(benchmark::State& st) {  // grad V . f, full gradient by AD
  Fixture fx;
  for (auto _ : st) benchmark::DoNotOptimize(atc::lyapunov::LyapunovRateByAutoDiff(fx.loop, 0.1, fx.z));
}
BENCHMARK(BM_LyapunovRateGradient);

void BM_LyapunovRateDirectional(benchmark::State& st) {  // grad V . f, one directional derivative
  Fixture fx;
  State<double> f;
  fx.loop.CalcDerivatives(0.1, fx.z, f);
  for (auto _ : st) benchmark::DoNotOptimize(atc::lyapunov::LyapunovRateAlong(fx.loop, 0.1, fx.z, f));
}
BENCHMARK(BM_LyapunovRateDirectional);

atc::experiment::Config RunConfig(double rtol, bool ad) {
  atc::experiment::Config c;
  c.solver.rtol = rtol;
  c.solver.atol = {rtol};
  c.solver.ad_jacobian = ad;
  return c;
}

void Counters(benchmark::State& st, const atc::solver::SolverStats& s) {
  st.counters["steps"] = static_cast<double>(s.steps);
  st.counters["rhs"] = static_cast<double>(s.rhs_evals + s.lin_rhs_evals);
  st.counters["jac"] = static_cast<double>(s.jac_evals);
}

// (a) The bare solve of the paper's 10 s tracking run: one CVode call to t_final, no output;
// Jacobian by AD or difference quotients, Newton matrix factored by Eigen's fixed-size LU or
// SUNDIALS' dense LU.
void BM_SolveBare(benchmark::State& st) {
  atc::experiment::Config cfg = RunConfig(std::pow(10.0, -st.range(0)), st.range(1) != 0);
  cfg.solver.linear_solver = st.range(2) == 0 ? atc::solver::LinearSolver::kFixed : atc::solver::LinearSolver::kDense;
  atc::experiment::ClosedLoopSystem sys;
  sys.Set(cfg);
  const atc::solver::SolverOptions o = atc::experiment::MakeSolverOptions(cfg.solver);
  atc::solver::CvodeIntegrator cv(sys, o);
  State<double> z0 = atc::experiment::MakeInitialState(sys.loop(), cfg), z;
  for (auto _ : st) {
    sys.Set(cfg);
    cv.Reset(0.0, z0.data(), o);
    const auto r = cv.AdvanceTo(cfg.solver.t_final, z.data());
    if (r.kind != atc::solver::AdvanceResult::Kind::kReached) st.SkipWithError("solve failed");
  }
  Counters(st, cv.stats());
}
BENCHMARK(BM_SolveBare)->ArgsProduct({{6, 8, 10}, {1, 0}, {0, 1}})->ArgNames({"rtol_exp", "ad_jac", "dense_ls"})->Unit(benchmark::kMillisecond);

// The same run with output at 1 kHz (CV_NORMAL to each of 10,001 times, tau, V, ... recorded).
// Recorded inline (as in a sweep) or on a second thread while the solver runs (as in atc run).
void BM_SimulateOutput(benchmark::State& st) {
  const atc::experiment::Config cfg = RunConfig(std::pow(10.0, -st.range(0)), true);
  atc::experiment::Simulator sim;
  atc::experiment::RunResult r;
  atc::experiment::RecordOptions ro;
  ro.concurrent = st.range(1) != 0;
  for (auto _ : st) sim.Run(cfg, r, ro);
  Counters(st, r.summary.stats);
}
BENCHMARK(BM_SimulateOutput)->ArgsProduct({{6, 8, 10}, {0, 1}})->ArgNames({"rtol_exp", "concurrent"})->Unit(benchmark::kMillisecond);

// The cost of the output grid: rtol 1e-8, output at 1, 100 and 1000 Hz.
void BM_SimulateOutputRate(benchmark::State& st) {
  atc::experiment::Config cfg = RunConfig(1e-8, true);
  cfg.output.rate_hz = static_cast<double>(st.range(0));
  atc::experiment::Simulator sim;
  atc::experiment::RunResult r;
  for (auto _ : st) sim.Run(cfg, r);
  Counters(st, r.summary.stats);
}
BENCHMARK(BM_SimulateOutputRate)->Arg(1)->Arg(100)->Arg(1000)->ArgName("rate_hz")->Unit(benchmark::kMillisecond);

// (b) `atc run` as shipped, minus process start: io::SimulateToFile, the function atc run calls,
// into a new file each time as a user would; with and without the Lyapunov verification atc run
// does by default (output.verify); and with the trajectory streamed to the file from a second
// thread while the solver runs (concurrent 1, not the default).
void BM_AtcRun(benchmark::State& st) {
  const atc::experiment::Config cfg = RunConfig(std::pow(10.0, -st.range(0)), true);
  const bool verify = st.range(1) != 0;
  atc::experiment::Simulator sim;
  atc::experiment::RunResult r;
  const std::string path = "/tmp/atc_bench_" + std::to_string(getpid()) + ".h5";
  atc::io::WriteOptions wo;
  wo.concurrent = st.range(2) != 0;  // streamed from a second thread while the solver runs
  for (auto _ : st) {
    atc::io::SimulateToFile(sim, cfg, path, wo, &r, [&](atc::experiment::RunResult& res) {
      if (verify) atc::analysis::VerifyInto(cfg, &res);
    });
    st.PauseTiming();
    ::unlink(path.c_str());
    st.ResumeTiming();
  }
}
BENCHMARK(BM_AtcRun)->ArgsProduct({{6, 8, 10}, {0, 1}, {0, 1}})->ArgNames({"rtol_exp", "verify", "concurrent"})->Unit(benchmark::kMillisecond);

// The output grid alone, nothing recorded: CV_NORMAL to each of the 10,001 times of 1 kHz
// output (one_step 0), or CV_ONE_STEP and an interpolation at each time a step covers (1, what
// the simulator does).
void BM_SolveGridOnly(benchmark::State& st) {
  const atc::experiment::Config cfg = RunConfig(1e-8, true);
  atc::experiment::ClosedLoopSystem sys;
  sys.Set(cfg);
  const atc::solver::SolverOptions o = atc::experiment::MakeSolverOptions(cfg.solver);
  atc::solver::CvodeIntegrator cv(sys, o);
  State<double> z0 = atc::experiment::MakeInitialState(sys.loop(), cfg), z;
  const std::vector<double> time = atc::experiment::SampleTimes(cfg);
  const int N = static_cast<int>(time.size());
  for (auto _ : st) {
    sys.Set(cfg);
    cv.Reset(0.0, z0.data(), o);
    if (st.range(0) == 0) {
      for (int k = 1; k < N; ++k) cv.AdvanceTo(time[k], z.data());
    } else {
      for (int k = 1; k < N;) {
        const double t = cv.Step(cfg.solver.t_final).t;
        for (; k < N && time[k] <= t; ++k) cv.Interpolate(time[k], z.data());
      }
    }
    benchmark::DoNotOptimize(z.data());
  }
  Counters(st, cv.stats());
}
BENCHMARK(BM_SolveGridOnly)->Arg(0)->Arg(1)->ArgName("one_step")->Unit(benchmark::kMillisecond);

// Writing the 1 kHz file of a finished run on the calling thread (no simulation), into a new
// file each time.
void BM_WriteRunFile(benchmark::State& st) {
  const atc::experiment::Config cfg = RunConfig(1e-8, true);
  atc::experiment::Simulator sim;
  atc::experiment::RunResult r;
  sim.Run(cfg, r);
  const std::string path = "/tmp/atc_bench_w" + std::to_string(getpid()) + ".h5";
  const atc::io::WriteOptions wo;
  for (auto _ : st) {
    atc::io::WriteRunFile(path, cfg, {&r}, wo);
    st.PauseTiming();
    ::unlink(path.c_str());
    st.ResumeTiming();
  }
}
BENCHMARK(BM_WriteRunFile)->Unit(benchmark::kMillisecond);

// Per-run set-up in a sweep: a fresh CVODE instance per run, or the reused one (CVodeReInit).
void BM_SetupFresh(benchmark::State& st) {
  const atc::experiment::Config cfg;
  atc::experiment::ClosedLoopSystem sys;
  const atc::solver::SolverOptions o = atc::experiment::MakeSolverOptions(cfg.solver);
  for (auto _ : st) {
    sys.Set(cfg);
    State<double> z0 = atc::experiment::MakeInitialState(sys.loop(), cfg);
    atc::solver::CvodeIntegrator cv(sys, o);
    cv.Reset(0.0, z0.data(), o);
    benchmark::DoNotOptimize(&cv);
  }
}
BENCHMARK(BM_SetupFresh)->Unit(benchmark::kMicrosecond);

void BM_SetupReused(benchmark::State& st) {
  const atc::experiment::Config cfg;
  atc::experiment::ClosedLoopSystem sys;
  const atc::solver::SolverOptions o = atc::experiment::MakeSolverOptions(cfg.solver);
  sys.Set(cfg);
  atc::solver::CvodeIntegrator cv(sys, o);
  State<double> z0 = atc::experiment::MakeInitialState(sys.loop(), cfg);
  cv.Reset(0.0, z0.data(), o);
  for (auto _ : st) {
    sys.Set(cfg);
    z0 = atc::experiment::MakeInitialState(sys.loop(), cfg);
    cv.Reset(0.0, z0.data(), o);
  }
}
BENCHMARK(BM_SetupReused)->Unit(benchmark::kMicrosecond);

// atc analyze's inner loop: samples verified per second.
void BM_VerifyRun(benchmark::State& st) {
  const atc::experiment::Config cfg;
  atc::experiment::Simulator sim;
  atc::experiment::RunResult r;
  sim.Run(cfg, r);
  for (auto _ : st) benchmark::DoNotOptimize(atc::analysis::VerifyRun(cfg, r.time, r.traj));
  st.SetItemsProcessed(st.iterations() * static_cast<int64_t>(r.time.size()));
}
BENCHMARK(BM_VerifyRun)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
