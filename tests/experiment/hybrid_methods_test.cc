// solver.method on whole runs (issue 27, docs/hybrid-methods.md): every method integrates the
// hybrid runs (kinks, a held torque, a sampled camera) to the same states as bdf within its
// tolerance, finds the same kinks and stop conditions, keeps the step budget, `auto` chooses by
// its rule and the file records the method that ran; the chatter figures of a held torque tell
// a chattering hold from a converged one.
#include <cmath>
#include <iostream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"
#include "atc/io/hdf5_file.h"
#include "atc/lyapunov/effects_model.h"
#include "atc/solver/integrator.h"

#include "../../src/cli/run_path.h"
#include "../scratch_dir.h"

namespace atc::experiment {
namespace {

using M = solver::Method;
const M kMethods[] = {M::kBdf, M::kAdams, M::kErk, M::kDirk};

/// The torque-limited gains (experiments/robustness/torque.ini) over t_final, rtol = atol = rtol.
Config Gentle(double t_final, M method, double rtol = 1e-8) {
  Config c;
  c.solver.t_final = t_final;
  c.controller.kp = 0.03, c.controller.kv = 0.01, c.controller.alpha = 1, c.controller.gamma_d.setConstant(0.1);
  c.solver.method = method;
  c.solver.rtol = rtol;
  c.solver.atol = {rtol};
  c.output.verify = false;
  return c;
}
enum class Case { kContinuous, kKinks, kHold2k, kCamera60, kCamera250, kCamera10 };
Config Hybrid(Case k, double t_final, M method, double rtol = 1e-8) {
  Config c = Gentle(t_final, method, rtol);
  if (k != Case::kContinuous) c.effects.tau_max << 60, 30;  // experiments/robustness/torque.ini
  if (k == Case::kHold2k) c.effects.rate_hz = 2000;
  if (k == Case::kCamera60 || k == Case::kCamera250) {  // the camera study's (camera.ini)
    c.effects.fps = k == Case::kCamera60 ? 60 : 250;
    c.effects.latency_frames = 1;
    c.effects.innovation = EffectsConfig::Innovation::kDelayMatched;
    c.controller.gamma_k.setConstant(30);
  }
  if (k == Case::kCamera10) {  // a slow camera on a set point, where bdf wins (docs/hybrid-methods.md)
    c.effects.fps = 10;
    c.controller.gamma_k.setConstant(30);
    c.trajectory.type = "setpoint";
  }
  return c;
}

struct Outcome {
  RunResult r;
  std::unique_ptr<closed_loop::Model> model;
};
Outcome Simulate(const Config& c) {
  Validate(c);
  Simulator sim;
  Outcome out;
  sim.Run(c, out.r);
  out.model = MakeModel(c);
  return out;
}
double Segment(const Outcome& run, int k) { return run.r.log.state(k)[run.model->block("segment")->offset]; }
/// max_i |a_i - b_i| / max(|b_i|, 1) over the integrated states at sample k.
double Error(const Outcome& a, const Outcome& b, int k) {
  double e = 0.0;
  for (int i = 0; i < a.model->integrated_size(); ++i)
    e = std::max(e, std::fabs(a.r.log.state(k)[i] - b.r.log.state(k)[i]) / std::max(std::fabs(b.r.log.state(k)[i]), 1.0));
  return e;
}

/// Every method integrates each hybrid case; its states at every sample (the dense output) are
/// those of a tight reference within its tolerance's reach, and it restarts at the same events.
TEST(HybridMethods, EveryMethodAgreesWithATightReferenceOnEveryCase) {
  for (Case k : {Case::kKinks, Case::kHold2k, Case::kCamera60}) {
    const double t_final = k == Case::kCamera60 ? 1.0 : 0.5;
    Config ref_cfg = Hybrid(k, t_final, M::kBdf, 1e-11);
    ref_cfg.output.rate_hz = 100;
    const Outcome ref = Simulate(ref_cfg);
    ASSERT_EQ(ref.r.summary.status, "ok");
    for (M m : kMethods) {
      Config c = Hybrid(k, t_final, m, 1e-8);
      c.output.rate_hz = 100;
      const Outcome run = Simulate(c);
      ASSERT_EQ(run.r.summary.status, "ok") << solver::MethodName(m);
      EXPECT_EQ(run.r.summary.stats.method, m);
      const int last = run.r.samples_reached - 1;
      ASSERT_EQ(last, ref.r.samples_reached - 1);
      double worst = 0.0;
      for (int s = 0; s <= last; ++s) worst = std::max(worst, Error(run, ref, s));
      // rtol 1e-8 over 0.5-1 s; BDF restarts at order 1 after every tick and is the least accurate
      // at the hold (measured: 4e-5, and 1.5e-9 for erk and dirk)
      EXPECT_LT(worst, k == Case::kHold2k && (m == M::kErk || m == M::kDirk) ? 1e-6 : 1e-4)
          << solver::MethodName(m) << " case " << static_cast<int>(k);
      // The same events: kinks found as roots (two per excursion past a limit), ticks, deliveries.
      EXPECT_EQ(Segment(run, last), Segment(ref, last)) << solver::MethodName(m) << " case " << static_cast<int>(k);
    }
  }
}

TEST(HybridMethods, KinksAreFoundAsRootsByEveryMethod) {
  for (M m : kMethods) {
    const Outcome run = Simulate(Hybrid(Case::kKinks, 1.0, m));
    ASSERT_EQ(run.r.summary.status, "ok");
    EXPECT_EQ(run.model->kink_count(), 4);
    EXPECT_GE(Segment(run, run.r.samples_reached - 1), 2.0) << solver::MethodName(m);  // in and out of a limit
    // The limit holds at every sample: the integrator restarted on each kink.
    for (int k = 0; k < run.r.samples_reached; ++k) {
      EXPECT_LE(std::fabs(run.r.log.channel(k)[closed_loop::channel::kTau]), 60.0 + 1e-9);
      EXPECT_LE(std::fabs(run.r.log.channel(k)[closed_loop::channel::kTau + 1]), 30.0 + 1e-9);
    }
  }
}

/// A stop condition of the law is a root: every method stops there with its status.
TEST(HybridMethods, StopConditionsAreReportedByEveryMethod) {
  Config base = Hybrid(Case::kHold2k, 1.0, M::kBdf);
  base.solver.qdot_max = 0.5;  // the arm reaches 0.5 rad/s early in the run
  const Outcome bdf = Simulate(base);
  ASSERT_EQ(bdf.r.summary.status, "diverged");
  for (M m : kMethods) {
    Config c = base;
    c.solver.method = m;
    const Outcome run = Simulate(c);
    EXPECT_EQ(run.r.summary.status, "diverged") << solver::MethodName(m);
    EXPECT_NEAR(run.r.summary.t_end, bdf.r.summary.t_end, 1e-6) << solver::MethodName(m);
    EXPECT_EQ(run.r.samples_reached, bdf.r.samples_reached) << solver::MethodName(m);
  }
}

TEST(HybridMethods, TheStepBudgetIsForTheWholeRunWithEveryMethod) {
  for (M m : kMethods) {
    Config c = Hybrid(Case::kHold2k, 0.2, m);  // 399 restarts
    const Outcome run = Simulate(c);
    ASSERT_EQ(run.r.summary.status, "ok");
    EXPECT_GE(run.r.summary.stats.steps, 400);  // at least one step per segment
    Config tight = c;
    // Half the steps, but not below one per tick: a budget the ticks alone exceed is refused
    // by Validate (docs/input-ranges.md). erk takes about one step per tick.
    tight.solver.max_steps = std::max<long>(run.r.summary.stats.steps / 2, 401);
    ASSERT_GT(run.r.summary.stats.steps, tight.solver.max_steps) << solver::MethodName(m);
    const Outcome t = Simulate(tight);
    EXPECT_EQ(t.r.summary.status, m == M::kBdf || m == M::kAdams ? "CV_TOO_MUCH_WORK" : "ARK_TOO_MUCH_WORK");
    EXPECT_EQ(t.r.summary.stats.steps, tight.solver.max_steps) << solver::MethodName(m);
  }
}

/// auto: bdf without events (bit for bit what bdf gives), else by rho / event rate, rho the
/// stiffness of the loop with its limits lifted (a run that starts saturated hides it).
TEST(HybridMethods, AutoChoosesByItsRuleAndRunsTheChosenMethodBitForBit) {
  Config paper;
  paper.solver.t_final = 1.0;
  paper.output.verify = false;
  Config aut = paper;
  aut.solver.method = M::kAuto;
  const Outcome a = Simulate(aut), b = Simulate(paper);
  EXPECT_EQ(a.r.summary.stats.method, M::kBdf);
  EXPECT_EQ(a.r.log.states, b.r.log.states);
  // With held inputs: the measured rho of the loop at t = 0 against the event rate.
  for (Case k : {Case::kHold2k, Case::kCamera60, Case::kCamera250, Case::kCamera10}) {
    Config c = Hybrid(k, 0.2, M::kAuto);
    const std::unique_ptr<closed_loop::Model> model = MakeModel(c);
    ModelSystem sys;
    sys.Set(*model);
    std::vector<double> z0(model->size());
    model->InitialState(z0.data());
    sys.SetHeld(z0.data());
    const solver::SolverOptions o = MakeSolverOptions(c, *model);
    EXPECT_EQ(o.event_rate_hz, k == Case::kHold2k ? 2000.0 : k == Case::kCamera60 ? 60.0 : k == Case::kCamera10 ? 10.0 : 250.0);
    // The unsaturated loop's rho: the camera's fast mode is there (a held torque keeps it out of
    // f); saturated at t = 0 the measured rho would be that of the arm alone (a few 1/s).
    EXPECT_EQ(o.stiffness_hz, StiffnessEstimate(c));
    EXPECT_GT(o.stiffness_hz, k == Case::kHold2k ? 1.0 : 500.0);
    EXPECT_LT(solver::SpectralRadius(sys, 0.0, z0.data()), 10.0);  // saturated at t = 0
    const solver::MethodChoice choice = solver::ChooseMethod(sys, 0.0, z0.data(), o);
    std::cout << "case " << static_cast<int>(k) << ": rho = " << choice.spectral_radius << " 1/s, rho / rate = "
              << choice.stiffness_per_segment << "\n";
    const M expected = k == Case::kCamera10 ? M::kBdf : M::kErk;
    EXPECT_EQ(choice.method, expected);
    EXPECT_EQ(choice.method, choice.stiffness_per_segment <= solver::kAutoExplicitLimit ? M::kErk : M::kBdf);
    const Outcome run = Simulate(c);
    EXPECT_EQ(run.r.summary.stats.method, expected);
    Config same = c;
    same.solver.method = expected;
    EXPECT_EQ(run.r.log.states, Simulate(same).r.log.states);  // the chosen method, nothing else
  }
}

/// The file's /runs row says which method ran (atc.run/4), auto's choice included.
TEST(HybridMethods, TheRunFileRecordsTheMethodThatRan) {
  atc::testing::TempDir dir("hybrid_methods");
  ASSERT_TRUE(dir.ok());
  for (M m : {M::kBdf, M::kErk, M::kAuto}) {
    Config c = Hybrid(Case::kHold2k, 0.05, m);
    Simulator sim;
    cli::FinishedRun finished;
    const std::string path = dir / (std::string(solver::MethodName(m)) + ".h5");
    cli::RunToFile(MakeRunPlan(c), sim, path, cli::RunFileOptions{}, &finished);
    const RunResult& r = finished.result;
    const io::RunFileReader f(path);
    EXPECT_EQ(f.schema_version(), 4);
    ASSERT_EQ(f.runs().size(), 1u);
    EXPECT_EQ(std::string(f.runs()[0].method), solver::MethodName(r.summary.stats.method));
    EXPECT_EQ(std::string(f.runs()[0].method), m == M::kAuto ? "erk" : solver::MethodName(m));
  }
}

/// With the torque-limited gains a 1 kHz hold chatters (a period-2 oscillation of the fast mode)
/// and a 2 kHz hold does not: the chatter figures tell them apart, and need the ticks resolved.
TEST(HybridMethods, ChatterFiguresTellAChatteringHoldFromAConvergedOne) {
  auto figures = [](double rate_hz, double output_hz) {
    Config c = Gentle(3.0, M::kBdf);
    c.effects.tau_max << 60, 30;
    c.effects.rate_hz = rate_hz;
    c.output.rate_hz = output_hz;
    const Outcome run = Simulate(c);
    EXPECT_EQ(run.r.summary.status, "ok");
    const std::vector<std::string>& names = run.model->figures();
    auto at = [&](const char* n) {
      for (size_t i = 0; i < names.size(); ++i)
        if (names[i] == n) return run.r.summary.figures[i];
      ADD_FAILURE() << "no figure " << n;
      return 0.0;
    };
    return std::make_pair(at("tau_held_change_median"), at("tau_held_flip_fraction"));
  };
  const auto [chatter_change, chatter_flips] = figures(1000, 1000);
  EXPECT_GT(chatter_change, 10.0);  // N m from tick to tick
  EXPECT_GT(chatter_flips, 0.9);    // nearly every tick reverses
  const auto [smooth_change, smooth_flips] = figures(2000, 2000);
  EXPECT_LT(smooth_change, 1.0);
  EXPECT_LT(smooth_flips, 0.5);
  // Output at twice the hold rate resolves every tick too (samples between ticks).
  const auto [half_change, half_flips] = figures(1000, 2000);
  EXPECT_NEAR(half_change, chatter_change, 0.2 * chatter_change);
  EXPECT_GT(half_flips, 0.9);
  // An output grid coarser than the ticks resolves none: NaN, not a number that looks measured.
  const auto [coarse_change, coarse_flips] = figures(2000, 1000);
  EXPECT_TRUE(std::isnan(coarse_change));
  EXPECT_TRUE(std::isnan(coarse_flips));
}

TEST(HybridMethods, ChatterFiguresAreNaNWithoutAHold) {
  const Outcome run = Simulate(Hybrid(Case::kKinks, 0.5, M::kBdf));
  const std::vector<std::string>& names = run.model->figures();
  ASSERT_EQ(names.size(), run.r.summary.figures.size());
  int found = 0;
  for (size_t i = 0; i < names.size(); ++i)
    if (names[i] == "tau_held_change_median" || names[i] == "tau_held_flip_fraction") {
      ++found;
      EXPECT_TRUE(std::isnan(run.r.summary.figures[i])) << names[i];
    }
  EXPECT_EQ(found, 2);
  // They come last: a file of an earlier release has the figures before them.
  EXPECT_EQ(names.back(), "tau_held_flip_fraction");
}

/// A method that cannot give forward sensitivities is refused for atc sens / atc tune by name.
TEST(HybridMethods, SensitivitiesNeedCvodes) {
  for (M m : {M::kBdf, M::kAdams}) {
    Config c;
    c.solver.method = m;
    EXPECT_NO_THROW(RequireSensitivities(c, "atc sens"));
  }
  for (M m : {M::kErk, M::kDirk, M::kAuto}) {
    Config c;
    c.solver.method = m;
    try {
      RequireSensitivities(c, "atc tune");
      ADD_FAILURE() << "accepted " << solver::MethodName(m);
    } catch (const ConfigError& e) {
      const std::string w = e.what();
      EXPECT_EQ(w.rfind(std::string("solver.method = '") + solver::MethodName(m) + "'", 0), 0u) << w;
      EXPECT_NE(w.find("atc tune"), std::string::npos) << w;
      EXPECT_NE(w.find("allowed: bdf, adams"), std::string::npos) << w;
    }
  }
}

}  // namespace
}  // namespace atc::experiment
