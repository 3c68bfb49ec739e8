// Forward sensitivities of the closed loop (experiment/sensitivity.h, sensitivity/loop_sensitivity.h):
// the sensitivity right-hand side against difference quotients of atc's own f, gradients against
// central differences of atc across every effect, joint against single directions, restart
// invariance, the deliberate faults each caught, and the refusals.
#include "atc/experiment/sensitivity.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "../test_support.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"
#include "atc/control/cheah_liu_slotine_2006.h"
#include "atc/control/slotine_li_known_kinematics.h"
#include "atc/control/transpose_jacobian_adaptive.h"
#include "atc/control/yih_wu_2020.h"
#include "atc/experiment/law_sensitivity.h"

namespace atc::experiment {
namespace {

using sensitivity::Cost;
using sensitivity::Parameter;

const std::vector<std::string> kAllCosts = {"tracking_ise", "final_error", "effort", "torque_excess", "det_margin"};

Config Paper(double t_final = 0.5) {
  Config c;
  c.solver.t_final = t_final;
  return c;
}

/// Parameters parsed as Prepare parses them (through a throwaway evaluator).
std::vector<Parameter> ParametersOf(const Config& cfg, const std::vector<std::string>& names) {
  std::vector<Parameter> out;
  const std::vector<std::string> allowed = DifferentiableParameters(cfg);
  for (const std::string& n : names) {
    std::string key = n, field;
    int index = -1;
    const size_t open = n.find('[');
    if (open != std::string::npos) {
      key = n.substr(0, open);
      index = std::stoi(n.substr(open + 1));
    }
    Parameter p;
    p.name = n;
    p.index = index;
    const std::string section = key.substr(0, key.find('.'));
    p.field = key.substr(section.size() + 1);
    using K = sensitivity::ParameterKind;
    p.kind = section == "controller"               ? K::kGain
             : key == "initial.x_tilde"             ? K::kInitialXTilde
             : key == "initial.theta_d_hat"         ? K::kInitialThetaD
             : key == "initial.theta_k_hat"         ? K::kInitialThetaK
             : key == "robot.payload_mass"          ? K::kPayloadMass
             : section == "robot"                   ? K::kArm
                                                    : K::kCamera;
    p.value = GetParameter(cfg, n);
    out.push_back(p);
  }
  return out;
}

/// The relative difference of a and b, against a floor.
double RelDiff(double a, double b, double floor) { return std::fabs(a - b) / std::max({std::fabs(a), std::fabs(b), floor}); }

/// (S) against difference quotients of the model's own f: for each parameter i, along the
/// direction (s_i, e_i) of (z, p),
///   [f(t, z + h s_i; p + h e_i) - f(t, z - h s_i; p - h e_i)] / 2h = (df/dz) s_i + df/dp_i,
/// where f(.; p +- h e_i) is the model atc builds from the configuration with that parameter
/// changed: the AD seeding of every kind of parameter is checked against the configuration.
constexpr double kRhsStep = 1e-4;
double WorstSensitivityRhsError(const Config& cfg, const std::vector<std::string>& names, int states, unsigned seed,
                                bool flip = false) {
  sensitivity::CostSettings cs;
  cs.costs = {Cost::kTrackingIse};
  const std::vector<Parameter> params = ParametersOf(cfg, names);
  const auto sens = MakeLoopSensitivity(cfg, params, cs, flip);
  const int n = sens->size(), nint = sens->integrated_size(), nh = n - nint, np = static_cast<int>(params.size());
  testing::StateSampler sampler(cfg, seed);
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  double worst = 0.0;
  for (int k = 0; k < states; ++k) {
    Eigen::VectorXd z = sampler.Draw();
    const double t = sampler.DrawTime() * cfg.solver.t_final / 10.0;
    // Random sensitivities, scaled like the states.
    std::vector<double> S(static_cast<size_t>(np) * n);
    for (int i = 0; i < np; ++i)
      for (int j = 0; j < n; ++j) S[static_cast<size_t>(i) * n + j] = 1e-3 * normal(rng) * (1.0 + std::fabs(z(j)));
    std::vector<const double*> sp(np);
    std::vector<std::vector<double>> sd(np, std::vector<double>(nint));
    std::vector<double*> sdp(np);
    std::vector<double> s_held(static_cast<size_t>(np) * nh);
    for (int i = 0; i < np; ++i) {
      sp[i] = S.data() + static_cast<size_t>(i) * n;
      sdp[i] = sd[i].data();
      for (int j = 0; j < nh; ++j) s_held[static_cast<size_t>(i) * nh + j] = S[static_cast<size_t>(i) * n + nint + j];
    }
    EXPECT_TRUE(sens->CalcSensitivityRhs(t, z.data(), sp.data(), s_held.data(), sdp.data()));
    for (int i = 0; i < np; ++i) {
      const double p = params[i].value, h = kRhsStep * (std::fabs(p) > 1e-3 ? std::fabs(p) : 1.0);
      // Central differences at h and h/2, Richardson-extrapolated (truncation O(h^4)).
      // A projected law's f is only C0 where its correction switches on or off (control/
      // projection.h): a difference across that switch says nothing about the derivative.
      bool switches = false;
      auto quotient = [&](double hp) {
        Eigen::VectorXd fu(n), fd(n);
        double active[2] = {0.0, 0.0};
        for (int sign : {1, -1}) {
          Config c = cfg;
          SetParameter(c, names[i], p + sign * hp);
          const auto model = MakeModel(c);
          Eigen::VectorXd zz = z;
          for (int j = 0; j < n; ++j) zz(j) += sign * hp * S[static_cast<size_t>(i) * n + j];
          model->CalcRhs(t, zz.data(), sign > 0 ? fu.data() : fd.data());
          for (const closed_loop::Slice& ch : model->channels())
            if (ch.name == "projection_active") {
              std::vector<double> channels(model->channel_size());
              model->CalcChannels(t, zz.data(), channels.data());
              active[sign > 0 ? 0 : 1] = channels[ch.offset];
            }
        }
        switches = switches || active[0] != active[1];
        return Eigen::VectorXd((fu - fd).head(nint) / (2.0 * hp));
      };
      const Eigen::VectorXd dq = (4.0 * quotient(h / 2) - quotient(h)) / 3.0;
      if (switches) continue;
      const Eigen::VectorXd ad = Eigen::Map<const Eigen::VectorXd>(sd[i].data(), nint);
      // Relative to the column's size (components that cancel to ~0 are compared at its scale).
      worst = std::max(worst, (ad - dq).cwiseAbs().maxCoeff() / std::max(dq.cwiseAbs().maxCoeff(), 1e-300));
    }
  }
  return worst;
}

const std::vector<std::string> kEveryKind = {"controller.kp",   "controller.lambda", "controller.gamma_k[1]",
                                             "controller.gamma_d[2]", "initial.theta_k_hat[0]", "initial.x_tilde[1]",
                                             "robot.m2",        "robot.l1",          "camera.v1",
                                             "camera.x0[0]"};

TEST(SensitivityRhsTest, MatchesDifferenceQuotientsOfTheModelForEveryKindOfParameter) {
  const double e = WorstSensitivityRhsError(Paper(), kEveryKind, 20, 1);
  testing::Report("worst relative error of (S), ideal loop", e);
  EXPECT_LT(e, 1e-7);
}

TEST(SensitivityRhsTest, MatchesDifferenceQuotientsForEveryLawAndTheLoopWithEffects) {
  for (const testing::Variant& v : testing::ClosedLoopVariants()) {
    if (v.name.find("__other_arm_camera") == std::string::npos && v.name.find("_box") == std::string::npos &&
        v.name.find("__paper_setpoint") == std::string::npos)
      continue;
    Config cfg = v.config;
    std::vector<std::string> names;
    for (const std::string& p : DifferentiableParameters(cfg))
      if (p.find("controller.") == 0 || p == "robot.l2" || p == "camera.v2") names.push_back(p);
    const double ideal = WorstSensitivityRhsError(cfg, names, 4, 2);
    // The loop with effects: sampled camera (held frame, difference velocity), limits, friction.
    cfg.effects.fps = 500.0;
    cfg.effects.velocity = EffectsConfig::Velocity::kDifference;
    cfg.effects.tau_max = {5000.0, 3000.0};
    cfg.effects.friction_viscous = {1.0, 0.5};
    cfg.effects.friction_coulomb = {0.5, 0.2};
    cfg.solver.t_final = 0.5;
    try {
      Validate(cfg);
    } catch (const ConfigError&) {
      cfg.effects.velocity = EffectsConfig::Velocity::kExact;  // a law that does not use x'
    }
    const double effects = WorstSensitivityRhsError(cfg, names, 4, 3);
    testing::Report(v.name + ": worst relative error of (S), ideal / with effects", std::max(ideal, effects));
    // Inside a projection's boundary layer f's curvature is of order beta / eps and f carries
    // cancellation (control/projection.h): the differences themselves agree only to ~1e-6 there
    // (measured: 4e-7 at steps 1e-4 and 1e-5, 1e-5 at 1e-6, 4e-3 at 1e-3).
    const double tol = cfg.controller.projection != "none" ? 2e-5 : 1e-7;
    EXPECT_LT(ideal, tol) << v.name;
    EXPECT_LT(effects, tol) << v.name;
  }
}

/// The deliberate sign error of df/dp in (S) (TESTING ONLY) is caught by the check above.
TEST(SensitivityRhsTest, AWrongSignOfDfDpIsCaught) {
  const double e = WorstSensitivityRhsError(Paper(), {"controller.kp", "controller.alpha"}, 5, 4, /*flip=*/true);
  testing::Report("(S) with the sign of df/dp flipped: worst relative error", e);
  EXPECT_GT(e, 1e-2);
}

/// Joint against single directions: one AD pass of width n_p gives each column exactly as a
/// pass of width 1 does.
TEST(SensitivityRhsTest, JointEqualsSingleDirections) {
  Config cfg = Paper();
  cfg.effects.fps = 250.0;
  cfg.effects.tau_max = {800.0, 400.0};
  const std::vector<std::string> names = {"controller.kp", "controller.kv", "controller.alpha", "controller.lambda",
                                          "initial.theta_k_hat[2]", "camera.v2"};
  sensitivity::CostSettings cs;
  cs.costs = {Cost::kTrackingIse, Cost::kEffort, Cost::kDetMargin};
  const auto joint = MakeLoopSensitivity(cfg, ParametersOf(cfg, names), cs);
  const int n = joint->size(), nint = joint->integrated_size(), nh = n - nint, np = static_cast<int>(names.size());
  testing::StateSampler sampler(cfg, 5);
  std::mt19937_64 rng(6);
  std::normal_distribution<double> normal;
  double worst = 0.0;
  for (int k = 0; k < 20; ++k) {
    const Eigen::VectorXd z = sampler.Draw();
    std::vector<double> S(static_cast<size_t>(np) * n), s_held(static_cast<size_t>(np) * nh);
    for (double& v : S) v = normal(rng);
    for (int i = 0; i < np; ++i)
      for (int j = 0; j < nh; ++j) s_held[static_cast<size_t>(i) * nh + j] = S[static_cast<size_t>(i) * n + nint + j];
    std::vector<const double*> sp(np);
    std::vector<std::vector<double>> sd(np, std::vector<double>(nint)), qd(np, std::vector<double>(3));
    std::vector<double*> sdp(np), qdp(np);
    for (int i = 0; i < np; ++i) {
      sp[i] = S.data() + static_cast<size_t>(i) * n;
      sdp[i] = sd[i].data();
      qdp[i] = qd[i].data();
    }
    joint->CalcSensitivityRhs(0.3, z.data(), sp.data(), s_held.data(), sdp.data());
    joint->CalcCostRateSensitivities(0.3, z.data(), sp.data(), s_held.data(), qdp.data());
    for (int i = 0; i < np; ++i) {
      const auto single = MakeLoopSensitivity(cfg, ParametersOf(cfg, {names[i]}), cs);
      std::vector<double> s1(nint), q1(3), h1(s_held.begin() + i * nh, s_held.begin() + (i + 1) * nh);
      const double* p1 = sp[i];
      double* o1 = s1.data();
      double* oq = q1.data();
      single->CalcSensitivityRhs(0.3, z.data(), &p1, h1.data(), &o1);
      single->CalcCostRateSensitivities(0.3, z.data(), &p1, h1.data(), &oq);
      for (int j = 0; j < nint; ++j) worst = std::max(worst, RelDiff(sd[i][j], s1[j], 1e-300));
      for (int j = 0; j < 3; ++j) worst = std::max(worst, RelDiff(qd[i][j], q1[j], 1e-300));
    }
  }
  testing::Report("joint against single directions: worst relative difference", worst);
  EXPECT_LE(worst, 1e-10);
}

// ---- Whole runs ------------------------------------------------------------------------------

struct Gradients {
  std::vector<std::vector<double>> g;  // [cost][param]
  std::vector<double> values;
  SensitivityResult result;
};

Gradients Sensitivities(const Config& cfg, const SensitivityRequest& req) {
  SensitivityEvaluator ev;
  ev.Prepare(cfg, req);
  Gradients out;
  out.result = ev.Evaluate(ev.configured_values(), true);
  EXPECT_TRUE(out.result.ok()) << out.result.status << ": " << out.result.message;
  for (const CostValue& c : out.result.costs) {
    out.g.push_back(c.gradient);
    out.values.push_back(c.value);
  }
  return out;
}

/// The gradients of one evaluation of cfg against central differences of atc itself
/// (CheckGradients: Richardson, steps 1e-3 and 5e-4 relative) at rtol `rtol`, the AD run at
/// ad_rtol (the accuracy at the default rtol is measured in bench/sensitivity_bench.cc).
GradientCheck CheckAgainstAtc(const Config& config, const SensitivityRequest& req, double ad_rtol = 1e-10,
                              double rtol = 1e-12) {
  Config cfg = config;  // the AD run at a tight rtol too: the logic is checked, not the tolerance (bench/)
  cfg.solver.rtol = ad_rtol;
  for (double& a : cfg.solver.atol) a *= ad_rtol / config.solver.rtol;
  SensitivityEvaluator ev;
  ev.Prepare(cfg, req);
  const SensitivityResult ad = ev.Evaluate(ev.configured_values(), true);
  EXPECT_TRUE(ad.ok()) << ad.status << ": " << ad.message;
  Config tight = cfg;  // at rtol 1e-10 the differences of small log-sensitivities still carry ~1e-4 of solver error
  const double factor = rtol / cfg.solver.rtol;
  tight.solver.rtol = rtol;
  for (double& a : tight.solver.atol) a *= factor;
  SensitivityRequest plain = req;  // the differences are value-only: no testing fault reaches them
  plain.testing_flip_parameter_derivative = plain.testing_state_only_restart = plain.testing_skip_held_jump = false;
  plain.testing_forced_restarts = 0;
  SensitivityEvaluator fd;
  fd.Prepare(tight, plain);
  return CheckGradients(ad, fd, 1e-3, 1e-4);
}

/// The worst relative error of a check's entries, and how many disagree (or were not judged).
std::pair<double, int> Summary(const GradientCheck& c) {
  double worst = 0.0;
  int bad = 0;
  for (const GradientCheck::Entry& e : c.entries) {
    worst = std::max(worst, e.error);
    if (!e.judged || !e.agree) {
      ++bad;
      std::printf("  disagree: %s / %s: AD %.10g FD %.10g spread %.2e rel. error %.2e%s\n", e.cost.c_str(), e.parameter.c_str(),
                  e.ad, e.fd, e.spread, e.error, e.judged ? "" : " (not judged)");
    }
  }
  return {worst, bad};
}

/// The worst relative difference of two results' gradients, with the floor of a 1e-6 relative
/// change of the cost per relative change of the parameter.
double WorstGradientDifference(const Gradients& a, const Gradients& ref, const std::vector<double>& p) {
  double worst = 0.0;
  for (size_t c = 0; c < ref.g.size(); ++c)
    for (size_t i = 0; i < p.size(); ++i) {
      const double floor = 1e-6 * std::fabs(ref.values[c]) / std::max(std::fabs(p[i]), 1.0);
      const double d = std::fabs(a.g[c][i] - ref.g[c][i]);
      worst = std::max(worst, d == 0.0 ? 0.0 : d / std::max(std::fabs(ref.g[c][i]), floor));
    }
  return worst;
}

SensitivityRequest Request(const std::vector<std::string>& params, const std::vector<std::string>& costs = kAllCosts) {
  SensitivityRequest r;
  r.parameters = params;
  r.costs = costs;
  return r;
}

/// The gradients of every cost across each effect against central differences of atc (at a
/// 100x tighter rtol): torque limits (kinks: f continuous, s continuous), friction, a payload
/// put on mid-run, a 1 kHz camera with latency (held frames: the frame jump), a torque hold
/// (ticks: the torque jump), and all of them at once.
struct EffectCase {
  std::string name;
  void (*set)(Config&);
  std::vector<std::string> params;
};

class SensitivityEffectsTest : public ::testing::TestWithParam<EffectCase> {};

TEST_P(SensitivityEffectsTest, GradientsMatchCentralDifferencesOfAtc) {
  Config cfg = Paper(0.5);
  GetParam().set(cfg);
  Validate(cfg);
  SensitivityRequest req = Request(GetParam().params);
  req.cost_from = 0.1;
  const Gradients ad = Sensitivities(cfg, req);
  EXPECT_GT(ad.result.restarts, 0) << "the effect made no event";
  const auto [worst, bad] = Summary(CheckAgainstAtc(cfg, req));
  testing::Report(GetParam().name + ": worst gradient error against central differences of atc", worst);
  EXPECT_EQ(bad, 0) << GetParam().name;
}

const std::vector<std::string> kEffectParams = {"controller.kp", "controller.alpha", "initial.theta_k_hat[1]", "camera.v1"};

/// Gains that stay stable behind a torque hold and a difference velocity (those of
/// experiments/robustness/camera.ini; the paper's diverge there within milliseconds).
void Gentle(Config& c) {
  c.controller.kp = 0.03;
  c.controller.kv = 0.01;
  c.controller.alpha = 1.0;
}

INSTANTIATE_TEST_SUITE_P(
    Effects, SensitivityEffectsTest,
    ::testing::Values(
        EffectCase{"torque_limits", [](Config& c) { c.effects.tau_max = {600.0, 300.0}; }, kEffectParams},
        EffectCase{"friction",
                   [](Config& c) {
                     c.effects.friction_viscous = {2.0, 1.0};
                     c.effects.friction_coulomb = {1.0, 0.5};
                     c.solver.t_final = 0.3;
                   },
                   {"controller.kp", "controller.kv", "robot.m2"}},
        EffectCase{"payload",
                   [](Config& c) {
                     c.effects.payload_mass = 0.5;
                     c.effects.payload_time = 0.2;
                   },
                   {"controller.kp", "controller.lambda", "robot.payload_mass", "robot.l2"}},
        EffectCase{"camera_1khz_latency",
                   [](Config& c) {
                     c.effects.fps = 1000.0;
                     c.effects.latency = 0.001;
                   },
                   kEffectParams},
        EffectCase{"camera_delay_matched",
                   [](Config& c) {
                     c.effects.fps = 1000.0;
                     c.effects.latency_frames = 1.0;
                     c.effects.innovation = EffectsConfig::Innovation::kDelayMatched;
                     c.effects.pixel_noise = 0.2;
                   },
                   {"controller.kp", "controller.lambda", "initial.x_tilde[0]", "camera.x0[1]"}},
        EffectCase{"torque_hold",  // (the paper's gains diverge under a hold: the gentler set, which
                                   // a 1 kHz hold destabilizes by 0.45 s; 2 kHz holds)
                   [](Config& c) {
                     Gentle(c);
                     c.effects.rate_hz = 2000.0;
                   },
                   kEffectParams},
        EffectCase{"all_at_once",
                   [](Config& c) {
                     Gentle(c);
                     c.effects.fps = 1000.0;
                     c.effects.latency = 0.0015;
                     c.effects.rate_hz = 2000.0;
                     c.effects.tau_max = {3000.0, 1500.0};
                     c.effects.friction_viscous = {1.0, 0.5};
                     c.effects.payload_mass = 0.3;
                     c.effects.payload_time = 0.25;
                   },
                   kEffectParams}),
    [](const ::testing::TestParamInfo<EffectCase>& info) { return info.param.name; });

/// A law without an observer, with its own velocity from frames (the backward difference).
TEST(SensitivityRunTest, ComparisonLawWithDifferenceVelocityMatchesCentralDifferences) {
  Config cfg = Paper(0.3);
  cfg.controller.type = "cheah_liu_slotine_2006";
  Gentle(cfg);
  cfg.controller.k_s = 1.0;  // > 0, so that its differences stay valid (k_s >= 0)
  cfg.effects.fps = 1000.0;
  cfg.effects.velocity = EffectsConfig::Velocity::kDifference;
  Validate(cfg);
  const auto [worst, bad] =
      Summary(CheckAgainstAtc(cfg, Request({"controller.kp", "controller.kv", "controller.gamma_k[0]", "controller.k_s"})));
  testing::Report("cheah_liu_slotine_2006, 1 kHz camera, difference velocity: worst gradient error", worst);
  EXPECT_EQ(bad, 0);
}

/// 200 forced restarts (at roots, where the solver's internal time is past the restart) change
/// the gradients by at most 1e-5 at rtol 1e-8; without the sensitivity and quadrature re-inits
/// (TESTING ONLY) they are far off.
TEST(SensitivityRunTest, RestartInvarianceAndAMissingReinitIsCaught) {
  Config cfg = Paper(1.0);
  SensitivityRequest req = Request({"controller.kp", "controller.kv", "controller.alpha", "controller.lambda",
                                    "initial.theta_k_hat[0]"});
  const Gradients plain = Sensitivities(cfg, req);
  req.testing_forced_restarts = 200;
  const Gradients forced = Sensitivities(cfg, req);
  EXPECT_GE(forced.result.restarts, 200);
  std::vector<double> p = {1.0, 0.1, 10.0, 4.0, 200.0};
  const double e = WorstGradientDifference(forced, plain, p);
  testing::Report("200 forced restarts: worst relative change of the gradients", e);
  EXPECT_LE(e, 1e-5);
  req.testing_state_only_restart = true;
  const Gradients broken = Sensitivities(cfg, req);
  const double eb = WorstGradientDifference(broken, plain, p);
  testing::Report("200 forced restarts without the re-inits: worst relative change", eb);
  EXPECT_GT(eb, 1e-2);
}

/// Without the held inputs' jumps (TESTING ONLY) the gradients behind a sampled camera and a
/// torque hold are wrong, and the comparison with central differences catches it.
TEST(SensitivityRunTest, AMissingHeldInputJumpIsCaught) {
  Config cfg = Paper(0.5);
  Gentle(cfg);
  cfg.effects.fps = 1000.0;
  cfg.effects.rate_hz = 2000.0;
  SensitivityRequest req = Request({"controller.kp", "controller.alpha", "camera.v1"}, {"tracking_ise", "final_error"});
  const auto [good, good_bad] = Summary(CheckAgainstAtc(cfg, req));
  req.testing_skip_held_jump = true;
  const auto [bad, bad_bad] = Summary(CheckAgainstAtc(cfg, req));
  testing::Report("with the held inputs' jumps: worst gradient error", good);
  testing::Report("without them: worst gradient error", bad);
  EXPECT_EQ(good_bad, 0);
  EXPECT_GE(bad_bad, 4);  // of 6
  EXPECT_GT(bad, 1e-2);
}

/// At a torque-limit kink f is continuous, so s is: the sensitivities of the states just after a
/// series of kinks (dz/dp stored at the samples) match central differences of atc's stored
/// states. Sampling times do not depend on p: the runs at p +- h have the same sample and
/// event times, and their states are differentiated sample by sample.
TEST(SensitivityRunTest, StateSensitivitiesAreContinuousAcrossKinksAndTicks) {
  Config cfg = Paper(0.2);
  cfg.effects.tau_max = {600.0, 300.0};
  cfg.output.rate_hz = 200.0;
  SensitivityRequest req = Request({"controller.kp", "controller.alpha"}, {"tracking_ise"});
  req.sample_sensitivities = true;
  SensitivityEvaluator ev;
  ev.Prepare(cfg, req);
  const SensitivityResult r = ev.Evaluate(ev.configured_values(), true);
  ASSERT_TRUE(r.ok());
  EXPECT_GT(r.restarts, 2);  // kinks
  const int n = static_cast<int>(r.sample_sensitivities.size() / (static_cast<size_t>(SampleCount(cfg)) * 2));
  Config tight = cfg;
  tight.solver.rtol = 1e-10;
  tight.solver.atol = {1e-10};
  tight.solver.rtol = 1e-12;
  tight.solver.atol = {1e-12};
  double worst = 0.0;
  for (int i = 0; i < 2; ++i) {
    const std::string name = ev.parameter_names()[i];
    const double p = GetParameter(cfg, name), h = 1e-4 * p;
    RunResult up, down;
    Simulator sim;
    Config c = tight;
    SetParameter(c, name, p + h);
    sim.Run(c, up);
    SetParameter(c, name, p - h);
    sim.Run(c, down);
    ASSERT_EQ(up.time, down.time);
    for (int j = 0; j < 4; ++j) {  // q and q', each against its largest sensitivity over the run
      double err = 0.0, scale = 0.0;
      for (int k = 1; k < SampleCount(cfg); ++k) {
        const double fd = (up.log.state(k)[j] - down.log.state(k)[j]) / (2.0 * h);
        const double ad = r.sample_sensitivities[(static_cast<size_t>(k) * n + j) * 2 + i];
        err = std::max(err, std::fabs(ad - fd));
        scale = std::max(scale, std::fabs(fd));
      }
      worst = std::max(worst, err / scale);
    }
  }
  testing::Report("dq/dp, dq'/dp at the samples across kinks: worst relative error", worst);
  EXPECT_LT(worst, 1e-4);
}

TEST(SensitivityRunTest, ValueOnlyEvaluationHasTheValuesAndNoGradients) {
  Config cfg = Paper(0.5);
  SensitivityEvaluator ev;
  ev.Prepare(cfg, Request({"controller.kp", "controller.kv"}));
  const SensitivityResult with = ev.Evaluate(ev.configured_values(), true);
  const std::vector<CostValue> with_costs = with.costs;
  const SensitivityResult& without = ev.Evaluate(ev.configured_values(), false);
  ASSERT_TRUE(without.ok());
  EXPECT_FALSE(without.with_gradient);
  EXPECT_EQ(without.sensitivity_stats.sens_rhs_evals, 0);
  for (size_t c = 0; c < with_costs.size(); ++c) {
    EXPECT_TRUE(without.costs[c].gradient.empty());
    EXPECT_NEAR(without.costs[c].value, with_costs[c].value, 1e-6 * (1.0 + std::fabs(with_costs[c].value))) << with_costs[c].name;
  }
  // Reuse: the same evaluation again gives the same bits.
  const double first = without.costs[0].value;
  EXPECT_EQ(ev.Evaluate(ev.configured_values(), false).costs[0].value, first);
}

/// A stop (here a singular J^ under tight torque limits) ends the run: reported, not differentiated.
TEST(SensitivityRunTest, AStoppedRunIsReportedAndNotDifferentiated) {
  Config cfg = Paper(2.0);
  cfg.effects.tau_max = {60.0, 30.0};
  SensitivityEvaluator ev;
  ev.Prepare(cfg, Request({"controller.kp"}));
  const SensitivityResult& r = ev.Evaluate(ev.configured_values(), true);
  EXPECT_FALSE(r.ok());
  EXPECT_EQ(r.status, "singular_jacobian_estimate");
  EXPECT_LT(r.t_end, 2.0);
  for (const CostValue& c : r.costs) {
    EXPECT_TRUE(std::isnan(c.value));
    for (double g : c.gradient) EXPECT_TRUE(std::isnan(g));
  }
  // An invalid point is a result too, not an exception.
  const SensitivityResult& bad = ev.Evaluate({-1.0}, true);
  EXPECT_EQ(bad.status, status::kInvalidConfig);
}

// ---- Refusals ----------------------------------------------------------------------------------

std::string Refusal(const Config& cfg, const SensitivityRequest& req) {
  SensitivityEvaluator ev;
  try {
    ev.Prepare(cfg, req);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

/// The [initial] entries DifferentiableParameters lists for cfg.
std::vector<std::string> InitialEntries(const Config& cfg) {
  std::vector<std::string> out;
  for (const std::string& p : DifferentiableParameters(cfg))
    if (p.rfind("initial.", 0) == 0) out.push_back(p);
  return out;
}

// Only the estimates a law's state starts from are offered: slotine_li knows theta_k and has no
// observer, cheah_liu_slotine has no observer, the transpose law starts theta_g^ from entries 4-5
// of theta_d^ (and reads none of the others). (A list of every entry for every law, as before,
// fails the three last expectations.)
TEST(SensitivityParametersTest, InitialEstimatesAreTheOnesTheLawsStateStartsFrom) {
  auto range = [](const std::string& key, int from, int to) {
    std::vector<std::string> out;
    for (int i = from; i <= to; ++i) out.push_back("initial." + key + "[" + std::to_string(i) + "]");
    return out;
  };
  auto cat = [](std::vector<std::string> a, const std::vector<std::string>& b) {
    a.insert(a.end(), b.begin(), b.end());
    return a;
  };
  Config yw = Paper();
  EXPECT_EQ(InitialEntries(yw), cat(cat(range("theta_d_hat", 0, 4), range("theta_k_hat", 0, 3)), range("x_tilde", 0, 1)));
  yw.controller.projection = "box";
  EXPECT_EQ(InitialEntries(yw), cat(cat(range("theta_d_hat", 0, 4), range("theta_k_hat", 0, 3)), range("x_tilde", 0, 1)));
  Config sl = Paper();
  sl.controller.type = "slotine_li_known_kinematics";
  EXPECT_EQ(InitialEntries(sl), range("theta_d_hat", 0, 4));
  Config cls = Paper();
  cls.controller.type = "cheah_liu_slotine_2006";
  EXPECT_EQ(InitialEntries(cls), cat(range("theta_d_hat", 0, 4), range("theta_k_hat", 0, 3)));
  Config tj = Paper();
  tj.controller.type = "transpose_jacobian_adaptive";
  tj.trajectory.type = "setpoint";
  EXPECT_EQ(InitialEntries(tj), cat(range("theta_d_hat", 3, 4), range("theta_k_hat", 0, 3)));
  // Every listed entry is accepted by Prepare (its s(0) column is not zero).
  for (const Config& c : {yw, sl, cls, tj}) {
    for (const std::string& p : InitialEntries(c)) {
      if (c.controller.projection != "none" && p.find("theta_k_hat") != std::string::npos) continue;
      EXPECT_EQ(Refusal(c, Request({p})), "") << c.controller.type << ": " << p;
    }
  }
}

TEST(SensitivityRefusalTest, RefusesWhatIsNotDifferentiableByName) {
  const Config cfg = Paper();
  struct Case {
    std::string param, expected;
  };
  const std::vector<Case> cases = {
      {"controller.kd", "is not differentiable for controller.type = yih_wu_2020 (differentiable: controller.kp"},
      {"controller.gamma_k", "is a vector of 4 entries: name one"},
      {"controller.gamma_k[4]", "has no such entry"},
      {"controller.gamma_k[x]", "is not KEY or KEY[i]"},
      {"solver.rtol", "is not differentiable"},
      {"controller.type", "is not differentiable"},
      {"robot.g", "is not differentiable"},
      {"camera.quantize", "has no meaningful gradient"},
      {"nosuch.key", "is not a configuration key"},
      {"robot.payload_mass", "is not differentiable"},  // no payload on
      {"", "is not a configuration key"},
  };
  for (const Case& c : cases) {
    const std::string why = Refusal(cfg, Request({c.param}));
    EXPECT_NE(why.find(c.expected), std::string::npos) << c.param << ": " << why;
    EXPECT_EQ(why.find('\n'), std::string::npos);
  }
  EXPECT_NE(Refusal(cfg, Request({"controller.kp", "controller.kp"})).find("given twice"), std::string::npos);
  EXPECT_NE(Refusal(cfg, Request({"controller.kp"}, {"tracking"})).find("is not a cost (allowed: tracking_ise"),
            std::string::npos);
  EXPECT_NE(Refusal(cfg, Request({})).find("at least one parameter"), std::string::npos);
  SensitivityRequest late = Request({"controller.kp"});
  late.cost_from = cfg.solver.t_final;
  EXPECT_NE(Refusal(cfg, late).find("--cost-from"), std::string::npos);
  // Initial estimates the law does not read.
  Config sl = cfg;
  sl.controller.type = "slotine_li_known_kinematics";
  EXPECT_NE(Refusal(sl, Request({"initial.x_tilde[0]"})).find("is not read by controller.type = slotine_li_known_kinematics"),
            std::string::npos);
  EXPECT_NE(Refusal(sl, Request({"initial.theta_k_hat[2]"})).find("is not read by controller.type = slotine_li_known_kinematics"),
            std::string::npos);
  Config tj = cfg;
  tj.controller.type = "transpose_jacobian_adaptive";
  tj.trajectory.type = "setpoint";
  EXPECT_NE(Refusal(tj, Request({"initial.theta_d_hat[0]"})).find("is not read"), std::string::npos);
  EXPECT_EQ(Refusal(tj, Request({"initial.theta_d_hat[3]", "controller.gamma_d[4]", "controller.kd"})), "");
  // Quantization has no meaningful gradient; a testing mutation is not differentiated.
  Config q = cfg;
  q.effects.fps = 100.0;
  q.effects.quantize = true;
  EXPECT_NE(Refusal(q, Request({"controller.kp"})).find("camera.quantize"), std::string::npos);
  Config m = cfg;
  m.controller.mutation = "feedback_sign";
  EXPECT_NE(Refusal(m, Request({"controller.kp"})).find("controller.mutation"), std::string::npos);
  // theta_k^(0) moved onto a projection's set.
  Config pr = cfg;
  pr.controller.projection = "box";
  EXPECT_NE(Refusal(pr, Request({"initial.theta_k_hat[0]"})).find("moved onto the projection's set"), std::string::npos);
  EXPECT_EQ(Refusal(pr, Request({"controller.gamma_k[0]", "controller.kp"})), "");
}

TEST(SensitivityParameterTest, SetAndGetParametersByName) {
  Config cfg;
  SetParameter(cfg, "controller.gamma_k[2]", 7.5);
  EXPECT_EQ(cfg.controller.gamma_k(2), 7.5);
  EXPECT_EQ(cfg.controller.gamma_k(1), 100.0);
  EXPECT_EQ(GetParameter(cfg, "controller.gamma_k[2]"), 7.5);
  SetParameter(cfg, "robot.m2", 2.25);
  EXPECT_EQ(cfg.robot.m2, 2.25);
  SetParameter(cfg, "initial.theta_k_hat[3]", 0.1 + 0.2);  // 17 digits round-trip
  EXPECT_EQ(cfg.initial.theta_k_hat(3), 0.1 + 0.2);
  EXPECT_THROW(SetParameter(cfg, "controller.gamma_k", 1.0), ConfigError);
  EXPECT_THROW(GetParameter(cfg, "controller.kp[1]"), ConfigError);
}

// A law module's sensitivity model (experiment/law_sensitivity.h): a law without Rebound<S> (a
// header written before gains were templated on their scalar) gives a module with none, saying
// why, instead of a module that does not compile; every built-in law has one. (Detecting Rebound
// on a law without it, or missing it on one that has it, fails the static_asserts at compile time
// and the expectations below.)
struct LawWithoutRebound {
  static constexpr bool kTesting = false;
};

TEST(ModuleSensitivityTest, ALawWithoutReboundHasNoneAndSaysWhy) {
  static_assert(detail::HasRebound<control::SlotineLiKnownKinematics>::value);
  static_assert(detail::HasRebound<control::YihWu2020>::value);
  static_assert(detail::HasRebound<control::CheahLiuSlotine2006>::value);
  static_assert(detail::HasRebound<control::TransposeJacobianAdaptive>::value);
  static_assert(!detail::HasRebound<LawWithoutRebound>::value);
  EXPECT_EQ(detail::ModuleSensitivity<control::SlotineLiKnownKinematics>::Missing(), nullptr);
  EXPECT_EQ(detail::ModuleSensitivity<control::SlotineLiKnownKinematics>::Gains(), detail::GainNames<control::SlotineLiKnownKinematics>());
  const char* why = detail::ModuleSensitivity<LawWithoutRebound>::Missing();
  ASSERT_NE(why, nullptr);
  EXPECT_NE(std::string(why).find("declares no Rebound<S>"), std::string::npos) << why;
  EXPECT_TRUE(detail::ModuleSensitivity<LawWithoutRebound>::Gains().empty());
}
}  // namespace
}  // namespace atc::experiment
