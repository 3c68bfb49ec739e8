// Benchmarks of the hot paths and of whole runs (Google Benchmark). Timings belong here, never
// in unit tests; compare ratios measured in one run, the machines are shared and noisy.
//   cmake -S . -B build -DATC_BUILD_BENCH=ON && cmake --build build -j2 && build/bin/atc_bench
#include <unistd.h>

#include <cmath>
#include <map>
#include <utility>

#include <benchmark/benchmark.h>

#include "../src/cli/run_path.h"
#include "atc/analysis/verification.h"
#include "atc/experiment/law_list.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/run_plan.h"
#include "atc/experiment/simulation.h"
#include "atc/io/hdf5_file.h"
#include "atc/lyapunov/lyapunov.h"

namespace {

using Loop = atc::closed_loop::ClosedLoop<atc::control::YihWu2020>;
template <typename T> using State = Loop::State<T>;
using atc::closed_loop::kQdot;

// The yih_wu_2020 loop of the paper's tracking run, at a generic state.
struct Fixture {
  atc::experiment::Config cfg;
  Loop loop = atc::experiment::MakeLoop<atc::control::YihWu2020>(cfg);
  std::unique_ptr<atc::closed_loop::Model> model = atc::experiment::MakeModel(cfg);
  State<double> z;
  Fixture() {
    model->InitialState(z.data());
    z(kQdot) = 0.3;  // a generic state
    z(kQdot + 1) = -0.2;
  }
};

/// A bare solve set-up for a configuration: its model, the solver's view of it, the options
/// and the initial state.
struct Solve {
  explicit Solve(const atc::experiment::Config& c)
      : cfg(c), model(atc::experiment::MakeModel(c)), options(atc::experiment::MakeSolverOptions(c, *model)),
        z0(model->size()), z(model->size()) {
    sys.Set(*model);
    model->InitialState(z0.data());
  }
  atc::experiment::Config cfg;
  std::unique_ptr<atc::closed_loop::Model> model;
  atc::experiment::ModelSystem sys;
  atc::solver::SolverOptions options;
  Eigen::VectorXd z0, z;
};

// f through the model interface, as the solver calls it (one virtual call per evaluation).
void BM_RhsModel(benchmark::State& st) {
  Fixture fx;
  State<double> f;
  double t = 0.1;
  for (auto _ : st) {
    fx.model->CalcRhs(t, fx.z.data(), f.data());
    benchmark::DoNotOptimize(f.data());
    t += 1e-9;
  }
}
BENCHMARK(BM_RhsModel);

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

// f with the projected kinematic update (controller.projection = ratio_wedge, control/projection.h)
// against the same f without it, through the model as the solver calls it:
//   0: projection = none (the production law), at the fixture's state;
//   1: ratio_wedge, theta_k^ inside the set (the correction off: the usual case);
//   2: ratio_wedge, theta_k^ in the boundary layer with the update pointing out (the correction on).
void BM_RhsProjection(benchmark::State& st) {
  atc::experiment::Config cfg;
  if (st.range(0) > 0) cfg.controller.projection = "ratio_wedge";
  using PLoop = atc::closed_loop::ClosedLoop<atc::control::YihWu2020Projected>;
  const std::unique_ptr<atc::closed_loop::Model> model = atc::experiment::MakeModel(cfg);
  State<double> z, f;
  model->InitialState(z.data());  // theta_k^ projected onto the face k2 = 1.6 k1
  z(kQdot) = 0.3;
  z(kQdot + 1) = -0.2;
  constexpr int kTheta = 4 + atc::control::YihWu2020::kThetaKAt, kXHat = 4 + atc::control::YihWu2020::kXHatAt;
  if (st.range(0) == 1) {
    z(kTheta + 1) = 1.2 * z(kTheta);  // k2 / k1 = 1.2: well inside
    z(kTheta + 3) = 1.2 * z(kTheta + 2);
  } else if (st.range(0) == 2) {
    const PLoop loop = atc::experiment::MakeLoop<atc::control::YihWu2020Projected>(cfg);
    z(kTheta + 1) += 1.0;  // 1 px/rad beyond the face (half the layer)
    bool active = false;
    for (double dx : {5.0, -5.0})
      for (double dy : {5.0, -5.0}) {
        State<double> w = z;
        w(kXHat) -= dx;
        w(kXHat + 1) -= dy;
        if (!active && loop.CalcControl(0.1, w).projection_active) z = w, active = true;
      }
    if (!active) st.SkipWithError("no state with the correction on");
  }
  double t = 0.1;
  for (auto _ : st) {
    model->CalcRhs(t, z.data(), f.data());
    benchmark::DoNotOptimize(f.data());
    t += 1e-9;
  }
}
BENCHMARK(BM_RhsProjection)->DenseRange(0, 2)->ArgName("case");

// f and its Jacobian as the solver calls them (solver::OdeSystem -> ModelSystem -> Model), at
// the fixture's state. The build of 77a47b2 (before the registry) has benchmarks of the same
// names over its ClosedLoopSystem, so bench/compare_builds.sh compares the two paths:
//   bash bench/compare_builds.sh OLD/atc_bench build/bin/atc_bench 11 'BM_(Rhs|Jacobian)System'
void BM_RhsSystem(benchmark::State& st) {
  Fixture fx;
  atc::experiment::ModelSystem sys;
  sys.Set(*fx.model);
  State<double> f;
  double t = 0.1;
  for (auto _ : st) {
    benchmark::DoNotOptimize(sys.CalcRhs(t, fx.z.data(), f.data()));
    benchmark::DoNotOptimize(f.data());
    t += 1e-9;
  }
}
BENCHMARK(BM_RhsSystem);

void BM_JacobianSystem(benchmark::State& st) {
  Fixture fx;
  atc::experiment::ModelSystem sys;
  sys.Set(*fx.model);
  State<double> f;
  Eigen::Matrix<double, Loop::kSize, Loop::kSize> J;
  for (auto _ : st) {
    benchmark::DoNotOptimize(sys.CalcJacobian(0.1, fx.z.data(), f.data(), J.data()));
    benchmark::DoNotOptimize(J.data());
  }
}
BENCHMARK(BM_JacobianSystem);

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
  for (auto _ : st) benchmark::DoNotOptimize(fx.loop.LyapunovValue(0.1, fx.z));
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

template <class Stats>  // solver::SolverStats (experiment::RunStats is the same type)
void Counters(benchmark::State& st, const Stats& s) {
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
  Solve s(cfg);
  atc::solver::CvodeIntegrator cv(s.sys, s.options);
  for (auto _ : st) {
    s.sys.Set(*s.model);
    cv.Reset(0.0, s.z0.data(), s.options);
    const auto r = cv.AdvanceTo(cfg.solver.t_final, s.z.data());
    if (r.kind != atc::solver::AdvanceResult::Kind::kReached) st.SkipWithError("solve failed");
  }
  Counters(st, cv.stats());
}
BENCHMARK(BM_SolveBare)->ArgsProduct({{6, 8, 10}, {1, 0}, {0, 1}})->ArgNames({"rtol_exp", "ad_jac", "dense_ls"})->Unit(benchmark::kMillisecond);

// The same bare solve with the yih_wu_2020 loop called directly, not through the type-erased
// closed_loop::Model (ModelSystem): what the erasure costs a solve. Its f and Jacobian are
// flattened as the model's are (ATC_FLATTEN, closed_loop/model.h), so that the two differ only
// in the path, not in what the compiler inlined.
class DirectSystem final : public atc::solver::OdeSystem {
 public:
  DirectSystem(const Loop& loop, const atc::closed_loop::Model& model) : loop_(loop), model_(model) {}
  int size() const override { return Loop::kSize; }
  ATC_FLATTEN int CalcRhs(double t, const double* z, double* zdot) noexcept override {
    Eigen::Map<const State<double>> zm(z);
    Eigen::Map<State<double>> fm(zdot);
    loop_.CalcDerivatives(t, zm, fm);
    return fm.allFinite() ? 0 : 1;
  }
  bool has_jacobian() const override { return true; }
  ATC_FLATTEN int CalcJacobian(double t, const double* z, const double*, double* J) noexcept override {
    Eigen::Map<Eigen::Matrix<double, Loop::kSize, Loop::kSize>> Jm(J);
    Jm = loop_.Jacobian(t, Eigen::Map<const State<double>>(z));
    return Jm.allFinite() ? 0 : 1;
  }
  int root_count() const override { return static_cast<int>(model_.stops().size()); }
  int root_direction(int) const override { return -1; }
  int CalcRoots(double t, const double* z, double* g) noexcept override {
    model_.CalcStops(t, z, g);
    return 0;
  }

 private:
  const Loop& loop_;
  const atc::closed_loop::Model& model_;
};

void BM_SolveBareDirect(benchmark::State& st) {
  const atc::experiment::Config cfg = RunConfig(1e-8, true);
  Solve s(cfg);
  const Loop loop = atc::experiment::MakeLoop<atc::control::YihWu2020>(cfg);
  DirectSystem sys(loop, *s.model);
  atc::solver::CvodeIntegrator cv(sys, s.options);
  for (auto _ : st) {
    cv.Reset(0.0, s.z0.data(), s.options);
    const auto r = cv.AdvanceTo(cfg.solver.t_final, s.z.data());
    if (r.kind != atc::solver::AdvanceResult::Kind::kReached) st.SkipWithError("solve failed");
  }
  Counters(st, cv.stats());
}
BENCHMARK(BM_SolveBareDirect)->Unit(benchmark::kMillisecond);

// (a) for every registered controller type (Registry() order): the paper's 10 s run, rtol 1e-8,
// tracking (circle 1) or set point (0), each type with its own state size and fixed-size LU.
void BM_SolveBareType(benchmark::State& st) {
  atc::experiment::Config cfg = RunConfig(1e-8, true);
  cfg.controller.type = atc::experiment::Registry().at(static_cast<size_t>(st.range(0))).name;
  if (st.range(1) == 0) cfg.trajectory.type = "setpoint";
  st.SetLabel(cfg.controller.type + (st.range(1) ? " circle" : " setpoint"));
  try {
    atc::experiment::Validate(cfg);
  } catch (const atc::experiment::ConfigError& e) {  // a set-point law refuses the circle
    st.SkipWithError(e.what());
    return;
  }
  Solve s(cfg);
  atc::solver::CvodeIntegrator cv(s.sys, s.options);
  for (auto _ : st) {
    s.sys.Set(*s.model);
    cv.Reset(0.0, s.z0.data(), s.options);
    const auto r = cv.AdvanceTo(cfg.solver.t_final, s.z.data());
    if (r.kind != atc::solver::AdvanceResult::Kind::kReached) st.SkipWithError("solve failed");
  }
  Counters(st, cv.stats());
}
BENCHMARK(BM_SolveBareType)
    ->ArgsProduct({benchmark::CreateDenseRange(0, static_cast<int>(atc::experiment::Registry().size()) - 1, 1), {1, 0}})
    ->ArgNames({"type", "circle"})
    ->Unit(benchmark::kMillisecond);

// The same run with output at 1 kHz (each of 10,001 samples interpolated, its channels recorded);
// with output.verify (verify:1, as shipped) the recorder also keeps f and the certificate there
// for the verifier (experiment::CertifiedSamples).
void BM_SimulateOutput(benchmark::State& st) {
  atc::experiment::Config cfg = RunConfig(std::pow(10.0, -st.range(0)), true);
  cfg.output.verify = st.range(1) != 0;
  atc::experiment::Simulator sim;
  atc::experiment::RunResult r;
  for (auto _ : st) sim.Run(cfg, r);
  Counters(st, r.summary.stats);
}
BENCHMARK(BM_SimulateOutput)->ArgsProduct({{6, 8, 10}, {0, 1}})->ArgNames({"rtol_exp", "verify"})->Unit(benchmark::kMillisecond);

// Events (issues 12 and 27, experiment/events.h): runs whose held inputs make the integrator
// stop and restart, with each method (solver.method, solver/integrator.h), at one tolerance
// rtol = atol = 10^-rtol_exp, in one run (compare ratios):
//   case 0  continuous (no effect: the ideal loop)
//   case 1  torque limits 60 / 30 N m, continuous torque (kinks as roots): the continuous run of
//           experiments/robustness/torque.ini, the reference of the targets
//   case 2  a 2 kHz zero-order hold of the torque, with the limits (20,000 ticks)
//   case 3  a 60 Hz camera, one frame of latency, delay-matched innovation, Gamma_k = 30 (the
//           camera study's gains, experiments/robustness/camera.ini), with the limits (600
//           deliveries; the camera target's run: torque.ini with the camera)
//   case 4  a 250 Hz camera, the same otherwise (2,500 deliveries)
//   method  0 bdf, 1 adams, 2 erk, 3 dirk, 4 auto
// With the torque-limited gains, output at 1 Hz and no verification: the solve and its restarts
// are what is timed. Counters: steps, rhs, jac, events, `error` = max_i |z_i(10) - z_ref,i| /
// max(|z_ref,i|, 1) over the integrated states, against the same hybrid run by bdf at rtol =
// atol = 1e-12 (`ref_spread`: that reference against dirk's at 1e-12, its own uncertainty), and
// `method` the one that ran (auto: the one it chose; 0 bdf, 2 erk, 3 dirk).
//   build/bin/atc_bench --benchmark_filter=BM_SimulateEvents --benchmark_repetitions=3 \
//     --benchmark_out=events.json --benchmark_out_format=json
//   /usr/bin/python3 analysis/work_precision_hybrid.py events.json --out docs
atc::experiment::Config EventsConfig(int which, atc::solver::Method method, double rtol) {
  atc::experiment::Config cfg;
  cfg.controller.kp = 0.03, cfg.controller.kv = 0.01, cfg.controller.alpha = 1.0;
  cfg.controller.gamma_d.setConstant(0.1);
  cfg.output.rate_hz = 1.0;
  cfg.output.verify = false;
  cfg.solver.method = method;
  cfg.solver.rtol = rtol;
  cfg.solver.atol = {rtol};
  using Innovation = atc::experiment::EffectsConfig::Innovation;
  switch (which) {
    case 1: cfg.effects.tau_max << 60.0, 30.0; break;
    case 2: cfg.effects.rate_hz = 2000.0, cfg.effects.tau_max << 60.0, 30.0; break;
    case 3:
    case 4:  // with Gamma_k = 100 a 60 Hz camera with a frame of latency diverges
      cfg.effects.tau_max << 60.0, 30.0;
      cfg.effects.fps = which == 3 ? 60.0 : 250.0, cfg.effects.latency_frames = 1.0;
      cfg.effects.innovation = Innovation::kDelayMatched;
      cfg.controller.gamma_k.setConstant(30.0);
      break;
    default: break;
  }
  atc::experiment::Validate(cfg);
  return cfg;
}

/// The integrated states at the last sample of cfg's run.
Eigen::VectorXd FinalState(const atc::experiment::Config& cfg, atc::experiment::RunResult* out = nullptr) {
  atc::experiment::Simulator sim;
  atc::experiment::RunResult r;
  sim.Run(cfg, r);
  const int nc = sim.model().integrated_size();
  Eigen::VectorXd z = Eigen::Map<const Eigen::VectorXd>(r.log.state(r.samples_reached - 1), nc);
  if (out) *out = std::move(r);
  return z;
}

/// The case's reference (bdf at rtol 1e-12), made once, and its spread against dirk's.
const std::pair<Eigen::VectorXd, double>& EventsReference(int which) {
  static std::map<int, std::pair<Eigen::VectorXd, double>> refs;
  auto it = refs.find(which);
  if (it == refs.end()) {
    const Eigen::VectorXd bdf = FinalState(EventsConfig(which, atc::solver::Method::kBdf, 1e-12));
    const Eigen::VectorXd dirk = FinalState(EventsConfig(which, atc::solver::Method::kDirk, 1e-12));
    const double spread = ((dirk - bdf).array().abs() / bdf.array().abs().max(1.0)).maxCoeff();
    it = refs.emplace(which, std::make_pair(bdf, spread)).first;
  }
  return it->second;
}

void BM_SimulateEvents(benchmark::State& st) {
  using M = atc::solver::Method;
  const M methods[] = {M::kBdf, M::kAdams, M::kErk, M::kDirk, M::kAuto};
  const int which = static_cast<int>(st.range(0));
  const atc::experiment::Config cfg = EventsConfig(which, methods[st.range(1)], std::pow(10.0, -st.range(2)));
  const auto& [ref, spread] = EventsReference(which);
  atc::experiment::Simulator sim;
  atc::experiment::RunResult r;
  for (auto _ : st) sim.Run(cfg, r);
  if (!r.summary.ok()) {
    st.SkipWithError(("run ended " + r.summary.status).c_str());
    return;
  }
  Counters(st, r.summary.stats);
  const int seg = sim.model().segment_offset();
  st.counters["events"] = seg >= 0 ? r.log.state(r.samples_reached - 1)[seg] : 0.0;
  const int nc = sim.model().integrated_size();
  const Eigen::VectorXd z = Eigen::Map<const Eigen::VectorXd>(r.log.state(r.samples_reached - 1), nc);
  st.counters["error"] = ((z - ref).array().abs() / ref.array().abs().max(1.0)).maxCoeff();
  st.counters["ref_spread"] = spread;
  st.counters["method"] = static_cast<double>(r.summary.stats.method);
  st.counters["err_test_fails"] = static_cast<double>(r.summary.stats.err_test_fails);
  st.counters["nonlin_iters"] = static_cast<double>(r.summary.stats.nonlin_iters);
  st.SetLabel(atc::solver::MethodName(r.summary.stats.method));
}
BENCHMARK(BM_SimulateEvents)
    ->ArgsProduct({{0, 1, 2, 3, 4}, {0, 1, 2, 3, 4}, {6, 7, 8, 9, 10}})
    ->ArgNames({"case", "method", "rtol_exp"})
    ->Unit(benchmark::kMillisecond);

// Issue 27, the levers of the one-step methods on the hybrid cases of BM_SimulateEvents (same
// configurations, references and counters):
// BM_SimulateEventsTables: erk with each of these explicit tables (solver.rk_table), the cost
// of a step being its stages; at the hold's floor of one step per segment a cheaper table
// reaches the accuracy bdf reaches at the same tolerance with fewer RHS evaluations.
//   build/bin/atc_bench --benchmark_filter=BM_SimulateEventsTables --benchmark_repetitions=3
const char* const kEventsTables[] = {"ARKODE_HEUN_EULER_2_1_2", "ARKODE_BOGACKI_SHAMPINE_4_2_3", "ARKODE_ZONNEVELD_5_3_4",
                                     "ARKODE_CASH_KARP_6_4_5", "ARKODE_DORMAND_PRINCE_7_4_5", "ARKODE_VERNER_8_5_6"};
void EventsCounters(benchmark::State& st, const atc::experiment::Simulator& sim, const atc::experiment::RunResult& r,
                    int which) {
  const auto& [ref, spread] = EventsReference(which);
  Counters(st, r.summary.stats);
  const int seg = sim.model().segment_offset();
  st.counters["events"] = seg >= 0 ? r.log.state(r.samples_reached - 1)[seg] : 0.0;
  const int nc = sim.model().integrated_size();
  const Eigen::VectorXd z = Eigen::Map<const Eigen::VectorXd>(r.log.state(r.samples_reached - 1), nc);
  st.counters["error"] = ((z - ref).array().abs() / ref.array().abs().max(1.0)).maxCoeff();
  st.counters["ref_spread"] = spread;
  st.counters["err_test_fails"] = static_cast<double>(r.summary.stats.err_test_fails);
}
void BM_SimulateEventsTables(benchmark::State& st) {
  const int which = static_cast<int>(st.range(0));
  atc::experiment::Config cfg = EventsConfig(which, atc::solver::Method::kErk, std::pow(10.0, -st.range(2)));
  cfg.solver.rk_table = kEventsTables[st.range(1)];
  atc::experiment::Validate(cfg);
  atc::experiment::Simulator sim;
  atc::experiment::RunResult r;
  for (auto _ : st) sim.Run(cfg, r);
  if (!r.summary.ok()) {
    st.SkipWithError(("run ended " + r.summary.status).c_str());
    return;
  }
  EventsCounters(st, sim, r, which);
  st.SetLabel(cfg.solver.rk_table);
}
BENCHMARK(BM_SimulateEventsTables)
    ->ArgsProduct({{2, 3, 4}, {0, 1, 2, 3, 4, 5}, {6, 7, 8, 9, 10}})
    ->ArgNames({"case", "table", "rtol_exp"})
    ->Unit(benchmark::kMillisecond);

// BM_RestartJacobian: dirk with the Jacobian kept across a restart (solver.jacobian_at_restart
// = keep, 1) or evaluated anew at every restart (new, 0: what ARKStepReset alone asks for), at
// rtol 1e-8, on the hold and the two cameras.
void BM_RestartJacobian(benchmark::State& st) {
  const int which = static_cast<int>(st.range(0));
  atc::experiment::Config cfg = EventsConfig(which, atc::solver::Method::kDirk, 1e-8);
  cfg.solver.keep_jacobian_at_restart = st.range(1) != 0;
  atc::experiment::Validate(cfg);
  atc::experiment::Simulator sim;
  atc::experiment::RunResult r;
  for (auto _ : st) sim.Run(cfg, r);
  if (!r.summary.ok()) {
    st.SkipWithError(("run ended " + r.summary.status).c_str());
    return;
  }
  EventsCounters(st, sim, r, which);
  st.counters["nonlin_iters"] = static_cast<double>(r.summary.stats.nonlin_iters);
  st.counters["nonlin_conv_fails"] = static_cast<double>(r.summary.stats.nonlin_conv_fails);
}
BENCHMARK(BM_RestartJacobian)->ArgsProduct({{2, 3, 4}, {0, 1}})->ArgNames({"case", "keep"})->Unit(benchmark::kMillisecond);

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

// (b) `atc run` as shipped, minus process start: the plan (validation and the model, made once)
// and cli::RunToFile, the run path atc run calls, into a new file each time as a user would;
// with and without the Lyapunov verification atc run does by default (output.verify).
void BM_AtcRun(benchmark::State& st) {
  atc::experiment::Config cfg = RunConfig(std::pow(10.0, -st.range(0)), true);
  cfg.output.verify = st.range(1) != 0;  // what atc run does with it (the recorder keeps f for the verifier)
  atc::experiment::Simulator sim;
  atc::cli::FinishedRun r;
  const std::string path = "/tmp/atc_bench_" + std::to_string(getpid()) + ".h5";
  const atc::cli::RunFileOptions wo;
  for (auto _ : st) {
    atc::cli::RunToFile(atc::experiment::MakeRunPlan(cfg), sim, path, wo, &r);
    st.PauseTiming();
    ::unlink(path.c_str());
    st.ResumeTiming();
  }
}
BENCHMARK(BM_AtcRun)->ArgsProduct({{6, 8, 10}, {0, 1}})->ArgNames({"rtol_exp", "verify"})->Unit(benchmark::kMillisecond);

// The output grid alone, nothing recorded: CV_NORMAL to each of the 10,001 times of 1 kHz
// output (one_step 0), or CV_ONE_STEP and an interpolation at each time a step covers (1, what
// the simulator does).
void BM_SolveGridOnly(benchmark::State& st) {
  const atc::experiment::Config cfg = RunConfig(1e-8, true);
  Solve s(cfg);
  atc::solver::CvodeIntegrator cv(s.sys, s.options);
  const std::vector<double> time = atc::experiment::SampleTimes(cfg);
  const int N = static_cast<int>(time.size());
  for (auto _ : st) {
    s.sys.Set(*s.model);
    cv.Reset(0.0, s.z0.data(), s.options);
    if (st.range(0) == 0) {
      for (int k = 1; k < N; ++k) cv.AdvanceTo(time[k], s.z.data());
    } else {
      for (int k = 1; k < N;) {
        const double t = cv.Step(cfg.solver.t_final).t;
        for (; k < N && time[k] <= t; ++k) cv.Interpolate(time[k], s.z.data());
      }
    }
    benchmark::DoNotOptimize(s.z.data());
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
  const std::unique_ptr<atc::closed_loop::Model> m = atc::experiment::MakeModel(cfg);
  for (auto _ : st) {
    atc::io::RunFileWriter w(path, atc::io::MakeMeta(cfg, *m, "run", "bench", atc::cli::BuildProvenance()), *m, r.time,
                             1, false);
    w.Append(atc::io::MakeRunRow(0, 0, r.summary, {}), r.summary.figures, r.log, {});
    w.Close();
    st.PauseTiming();
    ::unlink(path.c_str());
    st.ResumeTiming();
  }
}
BENCHMARK(BM_WriteRunFile)->Unit(benchmark::kMillisecond);

// Per-run set-up in a sweep: a fresh CVODE instance per run, or the reused one (CVodeReInit).
void BM_SetupFresh(benchmark::State& st) {
  const atc::experiment::Config cfg;
  Solve s(cfg);
  for (auto _ : st) {
    s.sys.Set(*s.model);
    s.model->InitialState(s.z0.data());
    atc::solver::CvodeIntegrator cv(s.sys, s.options);
    cv.Reset(0.0, s.z0.data(), s.options);
    benchmark::DoNotOptimize(&cv);
  }
}
BENCHMARK(BM_SetupFresh)->Unit(benchmark::kMicrosecond);

void BM_SetupReused(benchmark::State& st) {
  const atc::experiment::Config cfg;
  Solve s(cfg);
  atc::solver::CvodeIntegrator cv(s.sys, s.options);
  cv.Reset(0.0, s.z0.data(), s.options);
  for (auto _ : st) {
    s.sys.Set(*s.model);
    s.model->InitialState(s.z0.data());
    cv.Reset(0.0, s.z0.data(), s.options);
  }
}
BENCHMARK(BM_SetupReused)->Unit(benchmark::kMicrosecond);

// atc analyze's inner loop: samples verified per second.
void BM_VerifyRun(benchmark::State& st) {
  const atc::experiment::Config cfg;
  atc::experiment::Simulator sim;
  atc::experiment::RunResult r;
  sim.Run(cfg, r);
  for (auto _ : st) benchmark::DoNotOptimize(atc::analysis::VerifyRun(cfg, r.time, r.log));
  st.SetItemsProcessed(st.iterations() * static_cast<int64_t>(r.time.size()));
}
BENCHMARK(BM_VerifyRun)->Unit(benchmark::kMillisecond);

// The cost of the verification against the bare solve (issue 14): the paper's 10 s tracking run
// at rtol = atol = 1e-6, 1e-8, 1e-10 (rtol_exp) with 1 kHz output, verified as `atc run` does (analysis::VerifyResult on
// the finished run, the verdict only: 0) and as `atc analyze` does (analysis::VerifyRun, with
// the figures of merit: 1). Run it with BM_SolveBare of the same run and compare in one run:
//   atc_bench --benchmark_filter='BM_VerifyCost/analyze:0/rtol_exp:8|BM_SolveBare/rtol_exp:8/ad_jac:1/dense_ls:0$'
//             --benchmark_repetitions=5 --benchmark_enable_random_interleaving=true
void BM_VerifyCost(benchmark::State& st) {
  atc::experiment::Config cfg = RunConfig(std::pow(10.0, -st.range(1)), true);
  cfg.output.verify = true;  // as shipped: the recorder keeps f and the certificate for VerifyResult
  const atc::experiment::RunPlan plan = atc::experiment::MakeRunPlanOfValidated(cfg);
  atc::experiment::Simulator sim;
  atc::experiment::RunResult r;
  sim.Run(plan, r);
  if (r.time.size() != 10001) st.SkipWithError("not the 1 kHz run");
  for (auto _ : st) {
    if (st.range(0) == 0) {
      if (atc::analysis::VerifyResult(plan, r).state != atc::analysis::Verdict::State::kPass)
        st.SkipWithError("the paper run failed its verification");
    } else {
      benchmark::DoNotOptimize(atc::analysis::VerifyRun(cfg, r.time, r.log));
    }
  }
  st.SetItemsProcessed(st.iterations() * static_cast<int64_t>(r.time.size()));
}
BENCHMARK(BM_VerifyCost)->ArgsProduct({{0, 1}, {6, 8, 10}})->ArgNames({"analyze", "rtol_exp"})->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
