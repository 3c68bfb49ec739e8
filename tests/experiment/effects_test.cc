// The loop with effects (closed_loop/effects.h, experiment/events.h): zero settings change
// nothing, each effect changes the results, frames and latency fall where they should, the
// limit holds at every sample, the defect identity holds at random states, restarts keep the
// statistics and the step budget cumulative, noise is reproducible, and the runs agree with an
// independent implementation (analysis/reference_effects/).
#include <cmath>
#include <fstream>
#include <random>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

#include "atc/analysis/verification.h"
#include "atc/closed_loop/effects.h"
#include "atc/experiment/events.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"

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

TEST(Effects, EachEffectAloneChangesTheResults) {
  const Config base = Paper(0.5);
  const RunResult ideal = Simulate(base);
  std::vector<std::pair<std::string, Config>> cases;
  auto add = [&](const std::string& name, auto set) {
    Config c = base;
    set(c.effects);
    cases.emplace_back(name, c);
  };
  add("fps", [](EffectsConfig& e) { e.fps = 2000; });
  add("latency", [](EffectsConfig& e) { e.fps = 2000, e.latency = 5e-4; });
  add("noise", [](EffectsConfig& e) { e.fps = 2000, e.pixel_noise = 0.3; });
  add("quantize", [](EffectsConfig& e) { e.fps = 2000, e.quantize = true; });
  add("delay_matched", [](EffectsConfig& e) { e.fps = 2000, e.latency = 5e-4, e.innovation = EffectsConfig::Innovation::kDelayMatched; });
  add("tau_max", [](EffectsConfig& e) { e.tau_max << 600, 300; });
  add("viscous", [](EffectsConfig& e) { e.friction_viscous << 2, 1; });
  add("coulomb", [](EffectsConfig& e) { e.friction_coulomb << 1, 0.5; });
  add("payload", [](EffectsConfig& e) { e.payload_mass = 0.5, e.payload_time = 0.25; });
  for (const auto& [name, c] : cases) {
    const RunResult r = Simulate(c);
    ASSERT_GT(r.samples_reached, 10) << name;
    const int k = std::min(r.samples_reached, ideal.samples_reached) - 1;
    double diff = 0.0;
    for (int i = 0; i < ideal.log.state_size; ++i) diff = std::max(diff, std::fabs(r.log.state(k)[i] - ideal.log.state(k)[i]));
    EXPECT_GT(diff, 1e-6) << name << " changed nothing";
  }
  // The torque hold (paper's gains diverge under a 1 kHz hold: shown with the gentler set).
  Config gentle = base;
  gentle.controller.kp = 0.03, gentle.controller.kv = 0.01, gentle.controller.alpha = 1, gentle.controller.gamma_d.setConstant(0.1);
  const RunResult g0 = Simulate(gentle);
  gentle.effects.rate_hz = 1000;
  const RunResult g1 = Simulate(gentle);
  ASSERT_EQ(g1.summary.status, "ok");
  EXPECT_GT(std::fabs(g1.log.state(g1.samples_reached - 1)[0] - g0.log.state(g0.samples_reached - 1)[0]), 1e-9);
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
  const int seg = Offset(*m, "segment");
  EXPECT_GE(r.log.state(r.samples_reached - 1)[seg], 2.0);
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
