// The cost of forward sensitivities against the bare solve, as ratios measured in one run (the
// machines are shared and noisy: never absolute times), the accuracy of the gradients against the
// independent reference (analysis/reference_sensitivities.py), and the AD derivatives' type.
//   cmake -S . -B build -DATC_BUILD_BENCH=ON && cmake --build build --target atc_sens_bench
//   build/bin/atc_sens_bench [--t-final 2] [--repeat 5] [--reference tests/data/sensitivity_reference.json]
#include <algorithm>
#include <chrono>
#include <ctime>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "atc/control/yih_wu_2020.h"
#include "atc/experiment/registered_laws.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/sensitivity.h"
#include "atc/experiment/run_plan.h"
#include "atc/experiment/simulation.h"
#include "atc/sensitivity/loop_sensitivity.h"
#include "atc/solver/cvode_integrator.h"

namespace {

using atc::experiment::Config;
using atc::experiment::SensitivityEvaluator;
using atc::experiment::SensitivityRequest;
using atc::experiment::SensitivityResult;

/// The CPU time of f on this thread (not wall time: on a shared machine the wall clock counts the
/// time other processes held the cores).
double Seconds(const std::function<void()>& f) {
  timespec a{}, b{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &a);
  f();
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &b);
  return static_cast<double>(b.tv_sec - a.tv_sec) + 1e-9 * static_cast<double>(b.tv_nsec - a.tv_nsec);
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? NAN : v[v.size() / 2];
}

/// The bare solve: the run's model integrated to t_final in one CVode call (no samples, no
/// quadratures, no sensitivities), with the integrator reused as a sweep reuses it.
struct BareSolve {
  explicit BareSolve(const Config& c)
      : cfg(c), model(atc::experiment::MakeModel(c)), options(atc::experiment::MakeSolverOptions(c, *model)), z(model->size()) {
    sys.Set(*model);
    cv = std::make_unique<atc::solver::CvodeIntegrator>(sys, options);
  }
  long Run() {
    model->InitialState(z.data());
    sys.SetHeld(z.data());
    cv->Reset(0.0, z.data(), options);
    const atc::solver::AdvanceResult r = cv->AdvanceTo(cfg.solver.t_final, z.data());
    if (r.kind != atc::solver::AdvanceResult::Kind::kReached) std::fprintf(stderr, "bare solve: %s\n", r.message.c_str());
    return cv->stats().steps;
  }
  Config cfg;
  std::unique_ptr<atc::closed_loop::Model> model;
  atc::experiment::ModelSystem sys;
  atc::solver::SolverOptions options;
  std::vector<double> z;
  std::unique_ptr<atc::solver::CvodeIntegrator> cv;
};

std::vector<std::string> Gains13() {
  std::vector<std::string> p = {"controller.kp", "controller.kv", "controller.alpha", "controller.lambda"};
  for (int i = 0; i < 5; ++i) p.push_back("controller.gamma_d[" + std::to_string(i) + "]");
  for (int i = 0; i < 4; ++i) p.push_back("controller.gamma_k[" + std::to_string(i) + "]");
  return p;
}

/// One timed evaluation kind.
struct Case {
  std::string name;
  std::function<void()> run;
  std::vector<double> times;
  std::string detail;
};

/// The sensitivity right-hand side at one state, for the derivatives' type D (np parameters).
template <class D> double TimeSensitivityRhs(const Config& cfg, const std::vector<std::string>& names, int reps) {
  using Law = atc::control::YihWu2020;
  std::vector<atc::sensitivity::Parameter> params;
  for (const std::string& n : names) {
    atc::sensitivity::Parameter p;
    p.name = n;
    const size_t open = n.find('[');
    p.field = n.substr(11, open == std::string::npos ? std::string::npos : open - 11);
    p.index = open == std::string::npos ? -1 : std::stoi(n.substr(open + 1));
    params.push_back(p);
  }
  atc::sensitivity::SensitivitySetup setup;
  setup.parameters = params;
  setup.costs.costs = {atc::sensitivity::Cost::kTrackingIse};
  const auto loop = atc::experiment::MakeLoop<Law>(cfg);
  const atc::lyapunov::LoopSetup ls = atc::experiment::MakeLoopSetup(cfg);
  setup.q0 = ls.q0;
  setup.estimates = ls.estimates;
  atc::sensitivity::LoopSensitivityOf<Law, false, D> sens(loop, setup);
  const int n = sens.size(), np = static_cast<int>(names.size());
  std::vector<double> z(n), S(static_cast<size_t>(np) * n, 1e-3), sd(static_cast<size_t>(np) * n);
  atc::experiment::MakeModel(cfg)->InitialState(z.data());
  z[2] = 0.3;
  z[3] = -0.2;
  std::vector<const double*> sp(np);
  std::vector<double*> sdp(np);
  for (int i = 0; i < np; ++i) {
    sp[i] = S.data() + static_cast<size_t>(i) * n;
    sdp[i] = sd.data() + static_cast<size_t>(i) * n;
  }
  double t = 0.1, sink = 0.0;
  const double s = Seconds([&] {
    for (int k = 0; k < reps; ++k) {
      sens.CalcSensitivityRhs(t, z.data(), sp.data(), nullptr, sdp.data());
      sink += sd[5];
      t += 1e-9;
    }
  });
  if (sink == 12345.0) std::printf(" ");
  return s / reps;
}

}  // namespace


int main(int argc, char** argv) {
  double t_final = 2.0;
  int repeat = 5;
  std::string reference, only;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--t-final") && i + 1 < argc) t_final = std::atof(argv[++i]);
    else if (!std::strcmp(argv[i], "--repeat") && i + 1 < argc) repeat = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--reference") && i + 1 < argc) reference = argv[++i];
    else if (!std::strcmp(argv[i], "--only") && i + 1 < argc) only = argv[++i];
    else {
      std::fprintf(stderr, "usage: atc_sens_bench [--t-final T] [--repeat N] [--reference FILE.json] [--only CASE]\n"
                           "  --only CASE: run that case (its name as printed) --repeat times and nothing else (for a profiler)\n");
      return 2;
    }
  }
  Config cfg;
  cfg.solver.t_final = t_final;
  atc::experiment::Validate(cfg);

  BareSolve bare(cfg);
  const std::vector<std::string> p4 = {"controller.kp", "controller.kv", "controller.alpha", "controller.lambda"};
  const std::vector<std::string> p13 = Gains13();
  auto evaluator = [&](const std::vector<std::string>& params, const std::vector<std::string>& costs,
                       atc::solver::SensitivityCorrector c) {
    auto ev = std::make_unique<SensitivityEvaluator>();
    SensitivityRequest r;
    r.parameters = params;
    r.costs = costs;
    r.corrector = c;
    ev->Prepare(cfg, r);
    return ev;
  };
  using C = atc::solver::SensitivityCorrector;
  const std::vector<std::string> study = {"tracking_ise", "effort"};
  auto v_track = evaluator(p4, {"tracking_ise", "final_error"}, C::kStaggered);
  auto v_study = evaluator(p4, study, C::kStaggered);
  auto s4 = evaluator(p4, study, C::kStaggered);
  auto s4m = evaluator(p4, study, C::kSimultaneous);
  auto s13 = evaluator(p13, study, C::kStaggered);
  auto s13m = evaluator(p13, study, C::kSimultaneous);
  std::vector<Case> cases;
  long bare_steps = 0;
  cases.push_back({"bare solve", [&] { bare_steps = bare.Run(); }, {}, ""});
  auto add = [&](const std::string& name, SensitivityEvaluator* ev, bool grad) {
    cases.push_back({name, [ev, grad, &cases, name] {
                       const SensitivityResult& r = ev->Evaluate(ev->configured_values(), grad);
                       for (Case& c : cases)
                         if (c.name == name) {
                           char buf[200];
                           std::snprintf(buf, sizeof(buf), "%ld steps, %ld f, %ld fS, %ld sens. err. fails%s", r.stats.steps,
                                         r.stats.rhs_evals, r.sensitivity_stats.sens_rhs_evals,
                                         r.sensitivity_stats.sens_err_test_fails, r.ok() ? "" : " (NOT OK)");
                           c.detail = buf;
                         }
                     },
                     {}, ""});
  };
  add("value only: tracking_ise, final_error", v_track.get(), false);
  add("value only: tracking_ise, effort", v_study.get(), false);
  add("gradients, 4 gains, staggered", s4.get(), true);
  add("gradients, 4 gains, simultaneous", s4m.get(), true);
  add("gradients, 13 gains, staggered", s13.get(), true);
  add("gradients, 13 gains, simultaneous", s13m.get(), true);
  if (!only.empty()) {
    for (Case& c : cases)
      if (c.name == only) {
        for (int r = 0; r < repeat; ++r) c.run();
        std::printf("%s: %s\n", c.name.c_str(), c.detail.c_str());
        return 0;
      }
    std::fprintf(stderr, "atc_sens_bench: --only '%s': no such case\n", only.c_str());
    return 2;
  }
  for (Case& c : cases) c.run();  // warm-up
  for (int r = 0; r < repeat; ++r)
    for (Case& c : cases) c.times.push_back(Seconds(c.run));  // interleaved: the machine's load affects all alike
  const double base = Median(cases[0].times);
  std::printf("paper tracking run, t_final = %g s, rtol %g, %d repetitions (median CPU time), bare solve %ld steps, %.2f ms\n", t_final,
              cfg.solver.rtol, repeat, bare_steps, 1e3 * base);
  std::printf("%-40s %10s %8s   %s\n", "evaluation", "ms", "ratio", "");
  for (const Case& c : cases)
    std::printf("%-40s %10.2f %8.2f   %s\n", c.name.c_str(), 1e3 * Median(c.times), Median(c.times) / base, c.detail.c_str());
  std::printf("targets: value only <= 1.1; gradients <= 1.5 + 0.8 n_p: %.1f for 4, %.1f for 13; central differences cost "
              "2 n_p = 8 and 26 bare solves\n",
              1.5 + 0.8 * 4, 1.5 + 0.8 * 13);

  // The AD derivatives' type: dynamic of at most kMaxParameters against fixed sizes.
  const int reps = 20000;
  std::printf("\nsensitivity right-hand side at one state (one AD pass of width n_p), %d calls:\n", reps);
  const double d4 = TimeSensitivityRhs<atc::sensitivity::Derivatives>(cfg, p4, reps);
  const double f4 = TimeSensitivityRhs<Eigen::Matrix<double, 4, 1>>(cfg, p4, reps);
  const double d13 = TimeSensitivityRhs<atc::sensitivity::Derivatives>(cfg, p13, reps);
  const double f13 = TimeSensitivityRhs<Eigen::Matrix<double, 13, 1>>(cfg, p13, reps);
  std::vector<double> z(15), f(15), J(225);
  auto model = atc::experiment::MakeModel(cfg);
  model->InitialState(z.data());
  const double tf = Seconds([&] {
                      for (int k = 0; k < reps; ++k) model->CalcRhs(0.1 + 1e-9 * k, z.data(), f.data());
                    }) / reps;
  const double tj = Seconds([&] {
                      for (int k = 0; k < reps; ++k) model->CalcJacobian(0.1 + 1e-9 * k, z.data(), J.data());
                    }) / reps;
  std::printf("  f %.0f ns, Jacobian (AD, 15 x 15) %.0f ns\n", 1e9 * tf, 1e9 * tj);
  std::printf("  n_p = 4:  dynamic (max %d) %.0f ns = %.1f f;  fixed 4  %.0f ns = %.1f f\n", atc::sensitivity::kMaxParameters,
              1e9 * d4, d4 / tf, 1e9 * f4, f4 / tf);
  std::printf("  n_p = 13: dynamic (max %d) %.0f ns = %.1f f;  fixed 13 %.0f ns = %.1f f\n", atc::sensitivity::kMaxParameters,
              1e9 * d13, d13 / tf, 1e9 * f13, f13 / tf);

  // Accuracy against the independent reference (central differences of the Python loop).
  if (!reference.empty()) {
    std::ifstream in(reference);
    const nlohmann::json ref = nlohmann::json::parse(in);
    for (const auto& [scenario, sc] : ref["scenarios"].items()) {
      Config c;
      c.solver.t_final = ref["t_final"].get<double>();
      if (scenario == "clamp") c.effects.tau_max = {600.0, 300.0};
      for (const double rtol : {1e-8, 1e-10}) {
        Config cr = c;
        cr.solver.rtol = rtol;
        cr.solver.atol = {rtol};
        SensitivityRequest r;
        r.parameters = ref["params"].get<std::vector<std::string>>();
        r.costs.clear();
        for (const auto& [cost, v] : sc["costs"].items()) r.costs.push_back(cost);
        r.det_d0 = ref["d0"].get<double>();
        r.cost_from = ref["cost_from"].get<double>();
        SensitivityEvaluator ev;
        ev.Prepare(cr, r);
        const SensitivityResult& res = ev.Evaluate(ev.configured_values(), true);
        double worst = 0.0;
        std::string where;
        for (const auto& cv : res.costs) {
          const auto& rc = sc["costs"][cv.name];
          for (size_t i = 0; i < r.parameters.size(); ++i) {
            const double g = rc["gradient"][i].get<double>(), v = rc["value"].get<double>();
            const double p = ev.configured_values()[i];
            const double floor = 1e-6 * std::fabs(v) / std::max(std::fabs(p), 1.0);
            const double e = std::fabs(cv.gradient[i] - g) / std::max(std::fabs(g), floor);
            if (e > worst) worst = e, where = cv.name + " / " + r.parameters[i];
          }
        }
        std::printf("accuracy, %s, rtol %g: worst gradient error against the reference %.2e (%s)\n", scenario.c_str(), rtol,
                    worst, where.c_str());
      }
    }
  }
  return 0;
}
