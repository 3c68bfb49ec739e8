// The loop with effects (closed_loop/effects.h, experiment/events.h): zero settings change
// nothing, each effect changes the results, frames and latency fall where they should, the
// limit holds at every sample, the defect identity holds at random states, restarts keep the
// statistics and the step budget cumulative, noise is reproducible, and the runs agree with an
// independent implementation (analysis/reference_effects/).
#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "../test_support.h"
#include "atc/analysis/verification.h"
#include "atc/closed_loop/effects.h"
#include "atc/experiment/events.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"
#include "atc/solver/cvode_integrator.h"

namespace atc::experiment {
namespace {

namespace ch = closed_loop::channel;

Config Paper(double t_final = 2.0) {
  Config c;
  c.solver.t_final = t_final;
  return c;
}

/// The torque-limited gain set (experiments/robustness/torque.ini): the paper's gains do not
/// survive a camera below about 250 Hz or a held torque (docs/robustness.md).
Config Gentle(double t_final) {
  Config c = Paper(t_final);
  c.controller.kp = 0.03, c.controller.kv = 0.01, c.controller.alpha = 1, c.controller.gamma_d.setConstant(0.1);
  return c;
}

/// A tracking run of each registered type, with the gains of experiments/compare/.
std::vector<Config> EveryType(double t_final) {
  std::vector<Config> v;
  for (const ControllerType& t : Registry()) {
    Config c = Paper(t_final);
    c.controller.type = t.name;
    if (t.name == "transpose_jacobian_adaptive") c.trajectory.type = "setpoint";
    if (t.name == "cheah_liu_slotine_2006" || t.name == "slotine_li_known_kinematics") {
      c.controller.kp = 1.0;
      c.controller.kv = 0.1;
    }
    v.push_back(c);
  }
  return v;
}

RunResult Simulate(const Config& c) {
  Validate(c);
  Simulator sim;
  RunResult r;
  sim.Run(c, r);
  return r;
}

int Offset(const closed_loop::Model& m, const char* name) {
  const closed_loop::Slice* b = m.block(name);
  return b ? b->offset : -1;
}
int ChannelOffset(const closed_loop::Model& m, const std::string& name) {
  for (const closed_loop::Slice& s : m.channels())
    if (s.name == name) return s.offset;
  return -1;
}

TEST(Effects, ZeroSettingsGiveTheIdealLoopBitForBit) {
  for (Config c : EveryType(1.0)) {
    try {
      Validate(c);
    } catch (const ConfigError& e) {
      ADD_FAILURE() << c.controller.type << ": " << e.what();
      continue;
    }
    const RunResult ideal = Simulate(c);
    Config forced = c;
    forced.effects_loop = true;  // the loop with effects, every effect off
    const RunResult with = Simulate(forced);
    const std::unique_ptr<closed_loop::Model> m = MakeModel(forced);
    ASSERT_EQ(m->integrated_size(), ideal.log.state_size) << c.controller.type;
    ASSERT_GT(m->size(), m->integrated_size());
    EXPECT_EQ(ideal.summary.status, with.summary.status) << c.controller.type;
    EXPECT_EQ(ideal.summary.stats.steps, with.summary.stats.steps) << c.controller.type;
    EXPECT_EQ(ideal.samples_reached, with.samples_reached);
    const int n = ideal.log.state_size;
    for (int k = 0; k < ideal.samples_reached; ++k)
      for (int i = 0; i < n; ++i)
        ASSERT_EQ(ideal.log.state(k)[i], with.log.state(k)[i]) << c.controller.type << " sample " << k << " state " << i;
    // The loop's channels (x, tau, V, the claimed rate...) too.
    for (int k = 0; k < ideal.samples_reached; k += 97)
      for (int i = 0; i < ch::kLoopSize; ++i)
        ASSERT_EQ(ideal.log.channel(k)[i], with.log.channel(k)[i]) << c.controller.type << " channel " << i;
  }
}

/// What one run of a loop with effects stored, sample by sample, by the names the model declares.
struct Stored {
  const closed_loop::Model& m;
  const RunResult& r;
  double channel(int k, const std::string& name, int i = 0) const { return r.log.channel(k)[ChannelOffset(m, name) + i]; }
  double state(int k, int at) const { return r.log.state(k)[at]; }
  Eigen::Vector2d x_true(int k) const { return {r.log.channel(k)[ch::kX], r.log.channel(k)[ch::kX + 1]}; }
  Eigen::Vector2d x_measured(int k) const { return {channel(k, "x_measured"), channel(k, "x_measured", 1)}; }
  Eigen::Vector2d tau(int k) const { return {r.log.channel(k)[ch::kTau], r.log.channel(k)[ch::kTau + 1]}; }
  Eigen::Vector2d tau_commanded(int k) const { return {channel(k, "tau_commanded"), channel(k, "tau_commanded", 1)}; }
  Eigen::Vector2d tau_friction(int k) const { return {channel(k, "tau_friction"), channel(k, "tau_friction", 1)}; }
  Eigen::Vector2d qd(int k) const { return {state(k, closed_loop::kQdot), state(k, closed_loop::kQdot + 1)}; }
};

/// Each effect alone changes the results, and changes them the way its physics says: a sampled
/// camera holds x_measured between frames (and the frame is x(q) at its capture), a latency
/// shifts the frames by it, noise has the configured deviation, quantized frames are whole
/// pixels, the delay-matched innovation holds x^ at the capture; a limit caps |tau| and reaches
/// it; friction opposes q' (it takes energy out: q'^T tau_f >= 0) with its configured law; a
/// payload makes the plant's true theta_d the payload's from its time on; a hold holds tau
/// between ticks at the law's torque of the tick.
TEST(Effects, EachEffectAloneChangesTheResults) {
  Config base = Paper(0.5);
  base.output.rate_hz = 10000;  // 5 samples per frame of the 2 kHz camera below
  const RunResult ideal = Simulate(base);
  using Check = void (*)(const Stored&, const EffectsConfig&);
  struct Case {
    std::string name;
    void (*set)(EffectsConfig&);
    Check check;
  };
  constexpr int per_frame = 5;
  const std::vector<Case> cases = {
      {"fps", [](EffectsConfig& e) { e.fps = 2000; },
       [](const Stored& s, const EffectsConfig&) {  // frame k at t = k / fps, held until the next
         int held = 0;
         for (int j = 0; j + 1 < s.r.samples_reached; ++j) {  // (no event is applied at t_final)
           const int capture = j / per_frame * per_frame;
           EXPECT_LT((s.x_measured(j) - s.x_true(capture)).norm(), 1e-6) << "sample " << j;
           held += j != capture && s.x_measured(j) != s.x_true(j);
         }
         EXPECT_GT(held, s.r.samples_reached / 2) << "x_measured is not held between frames";
       }},
      {"latency", [](EffectsConfig& e) { e.fps = 2000, e.latency = 5e-4; },
       [](const Stored& s, const EffectsConfig&) {  // frame k delivered at k / fps + L (L = 5 samples)
         for (int j = 0; j + 1 < s.r.samples_reached; ++j) {  // (no event is applied at t_final)
           const int capture = std::max(0, (j - per_frame) / per_frame * per_frame);
           EXPECT_LT((s.x_measured(j) - s.x_true(capture)).norm(), 1e-5) << "sample " << j;
         }
       }},
      {"noise", [](EffectsConfig& e) { e.fps = 2000, e.pixel_noise = 0.3; },
       [](const Stored& s, const EffectsConfig& e) {  // x_measured - x(q(t_k)) ~ N(0, sigma^2) per axis
         double sum = 0.0, sum2 = 0.0;
         int n = 0;
         for (int j = 0; j + 1 < s.r.samples_reached; j += per_frame)
           for (int a = 0; a < 2; ++a, ++n) {
             const double d = s.x_measured(j)(a) - s.x_true(j)(a);
             sum += d, sum2 += d * d;
           }
         const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
         EXPECT_LT(std::fabs(mean), 0.05) << n << " draws";
         EXPECT_NEAR(sd, e.pixel_noise, 0.05) << n << " draws";
       }},
      {"quantize", [](EffectsConfig& e) { e.fps = 2000, e.quantize = true; },
       [](const Stored& s, const EffectsConfig&) {  // whole pixels, the nearest to x(q(t_k))
         for (int j = 0; j + 1 < s.r.samples_reached; j += per_frame)
           for (int a = 0; a < 2; ++a) {
             EXPECT_EQ(s.x_measured(j)(a), std::round(s.x_measured(j)(a))) << "sample " << j;
             EXPECT_LE(std::fabs(s.x_measured(j)(a) - s.x_true(j)(a)), 0.5 + 1e-6) << "sample " << j;
           }
       }},
      {"delay_matched",
       [](EffectsConfig& e) { e.fps = 2000, e.latency = 5e-4, e.innovation = EffectsConfig::Innovation::kDelayMatched; },
       [](const Stored& s, const EffectsConfig&) {  // x_hat_at_capture is x^ at the held frame's capture
         const int held = s.m.held_layout().x_hat, observer = s.m.observer_offset();
         ASSERT_GE(held, 0);
         ASSERT_GE(observer, 0);
         for (int j = 0; j + 1 < s.r.samples_reached; ++j) {  // (no event is applied at t_final)
           const int capture = std::max(0, (j - per_frame) / per_frame * per_frame);
           for (int a = 0; a < 2; ++a)
             EXPECT_NEAR(s.state(j, held + a), s.state(capture, observer + a), 1e-5) << "sample " << j;
         }
       }},
      {"tau_max", [](EffectsConfig& e) { e.tau_max << 600, 300; },
       [](const Stored& s, const EffectsConfig& e) {  // tau = clamp(tau_commanded), and the limit is reached
         int saturated = 0;
         for (int j = 0; j < s.r.samples_reached; ++j)
           for (int i = 0; i < 2; ++i) {
             const double cmd = s.tau_commanded(j)(i), lim = e.tau_max(i);
             EXPECT_EQ(s.tau(j)(i), std::clamp(cmd, -lim, lim)) << "sample " << j;
             saturated += std::fabs(cmd) > lim;
           }
         EXPECT_GT(saturated, 0) << "the limit was never reached";
       }},
      {"viscous", [](EffectsConfig& e) { e.friction_viscous << 2, 1; },
       [](const Stored& s, const EffectsConfig& e) {  // tau_f = b q', and q'^T tau_f >= 0
         double power = 0.0;
         for (int j = 0; j < s.r.samples_reached; ++j) {
           const Eigen::Vector2d qd = s.qd(j), tf = s.tau_friction(j);
           EXPECT_LT((tf - e.friction_viscous.cwiseProduct(qd)).norm(), 1e-12 * (1.0 + tf.norm())) << "sample " << j;
           EXPECT_GE(qd.dot(tf), 0.0) << "sample " << j;
           power += qd.dot(tf);
         }
         EXPECT_GT(power, 0.0);
       }},
      {"coulomb", [](EffectsConfig& e) { e.friction_coulomb << 1, 0.5; },
       [](const Stored& s, const EffectsConfig& e) {  // tau_f = c tanh(q' / w), and q'^T tau_f >= 0
         double power = 0.0;
         for (int j = 0; j < s.r.samples_reached; ++j) {
           const Eigen::Vector2d qd = s.qd(j), tf = s.tau_friction(j);
           for (int i = 0; i < 2; ++i)
             EXPECT_NEAR(tf(i), e.friction_coulomb(i) * std::tanh(qd(i) / e.friction_smoothing), 1e-12) << "sample " << j;
           EXPECT_GE(qd.dot(tf), 0.0) << "sample " << j;
           power += qd.dot(tf);
         }
         EXPECT_GT(power, 0.0);
       }},
      {"payload", [](EffectsConfig& e) { e.payload_mass = 0.5, e.payload_time = 0.25; },
       [](const Stored& s, const EffectsConfig& e) {  // M q'' + C q' + G = tau - tau_f with the payload's theta_d from t_p
         const model::ArmParameters arm;
         const model::ThetaD nominal = model::DynamicParameters(arm), heavy = model::PayloadThetaD(arm, e.payload_mass);
         const int payload = s.m.held_layout().payload;
         std::vector<double> f(s.m.size());
         int after = 0;
         for (int j = 0; j < s.r.samples_reached; j += 10) {
           const bool on = s.r.time[j] >= e.payload_time;
           after += on;
           EXPECT_EQ(s.state(j, payload), on ? e.payload_mass : 0.0) << "sample " << j;
           s.m.CalcRhs(s.r.time[j], s.r.log.state(j), f.data());
           const Eigen::Vector2d q(s.state(j, closed_loop::kQ), s.state(j, closed_loop::kQ + 1)), qd = s.qd(j);
           const Eigen::Vector2d qdd(f[closed_loop::kQdot], f[closed_loop::kQdot + 1]);
           const Eigen::Vector2d lhs =
               model::DynamicRegressor(model::JointTrig<double>::From(q), qd, qd, qdd, arm.g) * (on ? heavy : nominal);
           const Eigen::Vector2d rhs = s.tau(j) - s.tau_friction(j);
           EXPECT_LT((lhs - rhs).norm(), 1e-9 * (1.0 + rhs.norm())) << "sample " << j << (on ? " (payload on)" : "");
         }
         EXPECT_GT(after, 0);
         // The law's figure of merit is measured against the payload's truth.
         const int last = s.r.samples_reached - 1;
         const closed_loop::Slice* td = s.m.block("theta_d_hat");
         const model::ThetaD est = Eigen::Map<const model::ThetaD>(s.r.log.state(last) + td->offset);
         EXPECT_NEAR(atc::testing::Figure(s.m, s.r.summary, "final_theta_d_rel_error"), control::RelativeError(est, heavy), 1e-12);
       }},
  };
  for (const Case& k : cases) {
    Config c = base;
    k.set(c.effects);
    const RunResult r = Simulate(c);
    ASSERT_GT(r.samples_reached, 10) << k.name;
    const int n = std::min(r.samples_reached, ideal.samples_reached) - 1;
    double diff = 0.0;
    for (int i = 0; i < ideal.log.state_size; ++i) diff = std::max(diff, std::fabs(r.log.state(n)[i] - ideal.log.state(n)[i]));
    EXPECT_GT(diff, 1e-6) << k.name << " changed nothing";
    const std::unique_ptr<closed_loop::Model> m = MakeModel(c);
    SCOPED_TRACE(k.name);
    k.check(Stored{*m, r}, c.effects);
  }
  // The torque hold (paper's gains diverge under a 1 kHz hold: shown with the gentler set): tau
  // changes only at the ticks j / rate_hz (every 10 samples), to the law's torque there.
  Config gentle = base;
  gentle.controller.kp = 0.03, gentle.controller.kv = 0.01, gentle.controller.alpha = 1, gentle.controller.gamma_d.setConstant(0.1);
  const RunResult g0 = Simulate(gentle);
  gentle.effects.rate_hz = 1000;
  const RunResult g1 = Simulate(gentle);
  ASSERT_EQ(g1.summary.status, "ok");
  EXPECT_GT(std::fabs(g1.log.state(g1.samples_reached - 1)[0] - g0.log.state(g0.samples_reached - 1)[0]), 1e-9);
  const std::unique_ptr<closed_loop::Model> m = MakeModel(gentle);
  const Stored s{*m, g1};
  int held = 0;
  for (int j = 1; j + 1 < g1.samples_reached; ++j) {  // (no event is applied at t_final)
    if (j % 10 == 0) {
      EXPECT_LT((s.tau(j) - s.tau_commanded(j)).norm(), 1e-9 * (1.0 + s.tau(j).norm())) << "tick at sample " << j;
    } else {
      EXPECT_EQ(s.tau(j), s.tau(j - 1)) << "sample " << j << " is between ticks";
      held += s.tau(j) != s.tau_commanded(j);
    }
  }
  EXPECT_GT(held, g1.samples_reached / 2) << "the applied torque is not held";
}

TEST(Effects, FramesFallAtKOverFpsAndTheShiftEqualsTheLatency) {
  for (const double latency : {0.0, 0.01, 0.02}) {
    Config c = Gentle(0.5);
    c.effects.tau_max << 60, 30;
    c.effects.fps = 100;  // frames every 10 ms, on the 1 kHz sample grid
    c.effects.latency = latency;
    const RunResult r = Simulate(c);
    ASSERT_EQ(r.summary.status, "ok");
    const std::unique_ptr<closed_loop::Model> m = MakeModel(c);
    const int xh = Offset(*m, "x_held");
    const int per_frame = 10, shift = static_cast<int>(std::lround(latency * 1000));
    // The held value changes exactly at the deliveries t_k + L (the sample at an event shows
    // the state after it) and equals x(q(t_k)), the true position stored at the capture time.
    for (int j = 1; j + 1 < r.samples_reached; ++j) {  // (no event is applied at t_final)
      const bool changed = r.log.state(j)[xh] != r.log.state(j - 1)[xh];
      const bool delivery = j >= shift && (j - shift) % per_frame == 0 && (j - shift) / per_frame >= 1;
      EXPECT_EQ(changed, delivery) << "L " << latency << " sample " << j;
      if (delivery) {
        const int capture = j - shift;
        for (int a = 0; a < 2; ++a)
          EXPECT_NEAR(r.log.state(j)[xh + a], r.log.channel(capture)[ch::kX + a], 1e-5) << "L " << latency << " frame at " << capture;
      }
    }
    // Before the first delivery, frame 0.
    EXPECT_EQ(r.log.state(1)[xh], r.log.channel(0)[ch::kX]);
  }
}

TEST(Effects, AppliedTorqueNeverExceedsTheLimitAndKinksAreRoots) {
  Config c = Paper(1.0);
  c.effects.tau_max << 60, 30;
  c.controller.kp = 0.03, c.controller.kv = 0.01, c.controller.alpha = 1, c.controller.gamma_d.setConstant(0.1);
  const RunResult r = Simulate(c);
  ASSERT_EQ(r.summary.status, "ok");
  const std::unique_ptr<closed_loop::Model> m = MakeModel(c);
  EXPECT_EQ(m->kink_count(), 4);
  const int sat = ChannelOffset(*m, "saturated"), cmd = ChannelOffset(*m, "tau_commanded");
  int saturated = 0;
  for (int k = 0; k < r.samples_reached; ++k) {
    EXPECT_LE(std::fabs(r.log.channel(k)[ch::kTau]), 60.0);
    EXPECT_LE(std::fabs(r.log.channel(k)[ch::kTau + 1]), 30.0);
    if (r.log.channel(k)[sat] > 0) ++saturated;
    if (std::fabs(r.log.channel(k)[cmd]) <= 60.0) {
      EXPECT_EQ(r.log.channel(k)[ch::kTau], r.log.channel(k)[cmd]);
    }
  }
  EXPECT_GT(saturated, 0);
  // Each kink is an event: the segment counter advanced at least twice (in and out).
  const int seg = m->segment_offset();
  const double segments = r.log.state(r.samples_reached - 1)[seg];
  EXPECT_GE(segments, 2.0);

  // The kinks are the roots of |tau_cmd_j| = tau_max_j: integrated as the simulator does, every
  // root the solver stops at has the joint whose switching function crossed at its limit.
  ModelSystem sys;
  sys.Set(*m);
  std::vector<double> z(m->size());
  m->InitialState(z.data());
  Events events(c, *m);
  events.Start(z.data());
  sys.SetHeld(z.data());
  const solver::SolverOptions options = MakeSolverOptions(c, *m);
  solver::CvodeIntegrator integrator(sys, options);
  integrator.Reset(0.0, z.data(), options);
  const int n_stops = static_cast<int>(m->stops().size());
  int kinks = 0;
  double worst = 0.0;
  for (;;) {
    const solver::AdvanceResult a = integrator.Step(c.solver.t_final);
    ASSERT_NE(a.kind, solver::AdvanceResult::Kind::kFailure) << a.flag_name;
    if (a.kind != solver::AdvanceResult::Kind::kRoot) {
      if (a.t >= c.solver.t_final) break;
      continue;
    }
    for (int i = 0; i < n_stops; ++i) ASSERT_EQ(a.roots[i], 0) << "a stop at t = " << a.t;
    if (a.t >= c.solver.t_final) break;
    ASSERT_TRUE(integrator.Interpolate(a.t, z.data()));
    double tau[2];
    m->CalcCommandedTorque(a.t, z.data(), tau);
    for (int i = 0; i < m->kink_count(); ++i) {
      if (a.roots[n_stops + i] == 0) continue;
      const int joint = i / 2;
      const double limit = c.effects.tau_max(joint);
      worst = std::max(worst, std::fabs(std::fabs(tau[joint]) - limit) / limit);
      EXPECT_LT(std::fabs(std::fabs(tau[joint]) - limit), 1e-8 * limit)
          << "kink at t = " << a.t << ": tau_cmd_" << joint << " = " << tau[joint] << ", tau_max = " << limit;
    }
    ++kinks;
    events.Kink(z.data());
    sys.SetHeld(z.data());
    integrator.Restart(a.t, z.data());
  }
  atc::testing::Report("kinks the solver stopped at", kinks);
  atc::testing::Report("worst | |tau_cmd| - tau_max | / tau_max at the kinks", worst);
  EXPECT_EQ(kinks, segments) << "the simulator's run restarted at other roots";
}

/// Random states of a loop with effects, held inputs included.
std::vector<double> RandomState(const closed_loop::Model& m, std::mt19937_64& rng) {
  std::vector<double> z(m.size());
  m.InitialState(z.data());
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  z[0] += 0.5 * u(rng), z[1] += 0.5 * u(rng);
  z[2] = 3 * u(rng), z[3] = 3 * u(rng);
  for (int i = 4; i < m.integrated_size(); ++i) z[i] *= 1.0 + 0.2 * u(rng);
  const closed_loop::Slice* tau = m.block("tau_held");
  z[tau->offset] = 100 * u(rng), z[tau->offset + 1] = 50 * u(rng);
  return z;
}

TEST(Effects, DefectIdentityHoldsAtRandomStatesWithSaturationFrictionAndPayload) {
  // V' by AD along f against dissipation + v^T (tau_applied - tau - tau_f), for every law; a
  // wrong sign of the actuator term must fail where that term is not negligible.
  for (Config c : EveryType(1.0)) {
    c.effects.tau_max << 20, 10;
    c.effects.friction_viscous << 2, 1;
    c.effects.friction_coulomb << 1, 0.5;
    c.effects.payload_mass = 0.5;
    for (const bool hold : {false, true}) {
      Config cc = c;
      if (hold) cc.effects.rate_hz = 1000;  // the held torque: the identity is still exact
      const std::unique_ptr<closed_loop::Model> m = MakeModel(cc);
      std::mt19937_64 rng(7);
      int wrong_fails = 0;
      for (int trial = 0; trial < 200; ++trial) {
        std::vector<double> z = RandomState(*m, rng), f(m->size());
        z[Offset(*m, "payload_mass")] = trial % 2 ? 0.5 : 0.0;
        const closed_loop::CertificateSample s = m->Certify(0.3 * (trial % 7), z.data(), f.data());
        const double scale = std::fabs(s.claimed()) + 1e-12 * std::fabs(s.dissipation) + 1e-9;
        EXPECT_LE(std::fabs(s.rate - s.claimed()), 1e-7 * scale) << cc.controller.type << " trial " << trial;
        const double wrong = s.dissipation - s.defect;  // the actuator term with the wrong sign
        if (std::fabs(s.rate - wrong) > 1e-7 * (std::fabs(wrong) + 1e-9)) ++wrong_fails;
      }
      EXPECT_GT(wrong_fails, 150) << cc.controller.type << ": a wrong sign would go unnoticed";
    }
  }
}

TEST(Effects, RestartsKeepStatisticsAndTheStepBudgetCumulative) {
  Config c = Gentle(1.0);
  c.effects.tau_max << 60, 30;  // no kinks with a held torque: the limit acts on the held value
  c.effects.rate_hz = 1000;     // 999 restarts
  const RunResult r = Simulate(c);
  ASSERT_EQ(r.summary.status, "ok");
  const std::unique_ptr<closed_loop::Model> m = MakeModel(c);
  EXPECT_EQ(r.log.state(r.samples_reached - 1)[Offset(*m, "segment")], 999.0);
  EXPECT_GE(r.summary.stats.steps, 1000);  // every segment takes at least one step
  EXPECT_GE(r.summary.stats.rhs_evals, r.summary.stats.steps);
  // A budget smaller than the run's steps stops it, although no segment alone reaches it.
  Config tight = c;
  tight.solver.max_steps = r.summary.stats.steps / 2;
  const RunResult t = Simulate(tight);
  EXPECT_EQ(t.summary.status, "CV_TOO_MUCH_WORK");
  EXPECT_LE(t.summary.stats.steps, tight.solver.max_steps);
}

TEST(Effects, NoiseIsReproducibleAndKeyedByTheDraw) {
  Config c = Paper(0.2);
  c.effects.fps = 1000, c.effects.pixel_noise = 0.3;
  const RunResult a = Simulate(c), b = Simulate(c);
  ASSERT_EQ(a.log.states, b.log.states);
  Config other = c;
  other.noise_stream.draw = 1;
  const RunResult d = Simulate(other);
  EXPECT_NE(a.log.states, d.log.states);
  Config seed = c;
  seed.effects.noise_seed = 5;
  EXPECT_NE(a.log.states, Simulate(seed).log.states);
  // The noise of frame 0 is N(0, 0.3^2) per axis: over many draws, its sample deviation.
  const std::unique_ptr<closed_loop::Model> m = MakeModel(c);
  std::vector<double> z(m->size());
  double sum2 = 0.0;
  const int draws = 4000;
  for (int k = 0; k < draws; ++k) {
    Config ck = c;
    ck.noise_stream.draw = k;
    Events ev(ck, *m);
    m->InitialState(z.data());
    const double x0 = z[Offset(*m, "x_held")];
    ev.Start(z.data());
    sum2 += std::pow(z[Offset(*m, "x_held")] - x0, 2);
  }
  EXPECT_NEAR(std::sqrt(sum2 / draws), 0.3, 0.3 * 0.05);
}

TEST(Effects, WithinTheoryRunsVerifyAndOutsideTheoryRunsAreMarked) {
  Config fr = Paper(2.0);
  fr.effects.friction_viscous << 2, 1;
  fr.effects.friction_coulomb << 1, 0.5;
  fr.effects.payload_mass = 0.5, fr.effects.payload_time = 1.0;
  RunResult r = Simulate(fr);
  ASSERT_EQ(r.summary.status, "ok");
  EXPECT_FALSE(r.summary.outside_theory);
  const analysis::RunVerification v = analysis::VerifyRun(fr, r.time, r.log);
  EXPECT_TRUE(v.pass()) << "failed: " << [&] { std::string s; for (auto& c : v.checks) if (!c.pass) s += c.name + " "; return s; }();
  EXPECT_TRUE(v.check(analysis::Check::kSegments).pass);  // the payload event where /config puts it
  EXPECT_TRUE(v.check(analysis::Check::kHeld).pass);
  EXPECT_GE(v.check("balance").across_events, 1);  // the payload event
  EXPECT_GE(v.check("monotone").across_events, 1);

  Config cam = Paper(0.5);
  cam.effects.fps = 1000, cam.effects.latency = 1e-3;
  r = Simulate(cam);
  ASSERT_EQ(r.summary.status, "ok");
  EXPECT_TRUE(r.summary.outside_theory);
  const analysis::RunVerification w = analysis::VerifyRun(cam, r.time, r.log);
  EXPECT_TRUE(w.outside_theory);
  EXPECT_FALSE(w.check("identity").pass) << "the sampled loop's V' is not the ideal claim";
  EXPECT_FALSE(w.failed()) << "the theorem's checks are reported, not failed";
  EXPECT_EQ(w.outcome(), analysis::Outcome::kNotJudged) << "outside the theory: never a pass";
  EXPECT_TRUE(w.check(analysis::Check::kSegments).pass) << "the frames where the /config puts them";
  EXPECT_TRUE(w.check(analysis::Check::kHeld).pass);
  EXPECT_TRUE(w.check("derivative").pass) << "the stored states still solve the stored loop";
}

/// analysis/reference_effects/reference_effects.json: an independent SciPy implementation.
double RefNumber(const std::string& scenario, const std::string& field) {
  std::ifstream in(std::string(ATC_SOURCE_DIR) + "/analysis/reference_effects/reference_effects.json");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string s = ss.str();
  const size_t at = s.find("\"" + scenario + "\": {");
  if (at == std::string::npos) return NAN;
  const size_t f = s.find("\"" + field + "\":", at);
  return std::stod(s.substr(f + field.size() + 3));
}

TEST(Effects, AgreeWithTheIndependentImplementation) {
  struct Case {
    std::string name;
    void (*set)(EffectsConfig&);
  };
  const Case cases[] = {
      {"ideal", [](EffectsConfig&) {}},
      {"a", [](EffectsConfig& e) { e.friction_viscous << 2, 1; e.friction_coulomb << 1, 0.5; }},
      {"b", [](EffectsConfig& e) { e.payload_mass = 0.5, e.payload_time = 1.0; }},
      {"c", [](EffectsConfig& e) { e.tau_max << 600, 300; }},
      {"d", [](EffectsConfig& e) { e.fps = 1000, e.latency = 1e-3; }},
      {"e", [](EffectsConfig& e) { e.fps = 1000, e.latency = 1e-3, e.innovation = EffectsConfig::Innovation::kDelayMatched; }},
  };
  for (const Case& k : cases) {
    const double ref_err = RefNumber(k.name, "err_final_px"), ref_V = RefNumber(k.name, "V_end");
    if (std::isnan(ref_err)) {
      ADD_FAILURE() << "no reference for " << k.name;
      continue;
    }
    Config c = Paper(2.0);
    k.set(c.effects);
    const RunResult r = Simulate(c);
    ASSERT_EQ(r.summary.status, "ok") << k.name;
    const int last = r.samples_reached - 1;
    const double err = std::hypot(r.log.channel(last)[ch::kX] - r.log.channel(last)[ch::kXd],
                                  r.log.channel(last)[ch::kX + 1] - r.log.channel(last)[ch::kXd + 1]);
    EXPECT_NEAR(err, ref_err, 1e-4 * ref_err + 1e-6) << k.name;
    EXPECT_NEAR(r.log.channel(last)[ch::kV], ref_V, 1e-4 * ref_V) << k.name;
  }
}

}  // namespace
}  // namespace atc::experiment
