#include "atc/analysis/verification.h"

#include <chrono>
#include <cstdio>
#include <cstring>

#include <gtest/gtest.h>

#include "../test_support.h"
#include "atc/experiment/registry.h"
#include "atc/lyapunov/effects_model.h"

namespace atc::analysis {
namespace {

experiment::RunResult Simulate(const experiment::Config& c) {
  experiment::Simulator sim;
  experiment::RunResult r;
  sim.Run(c, r);
  return r;
}

void Print(const std::string& label, const RunVerification& v) {
  for (const CheckResult& c : v.checks)
    std::printf("[ measured ] %s %-10s %s judged %ld violations %ld worst %.3e at t = %.3f\n", label.c_str(),
                c.name.c_str(), c.pass ? "pass" : "FAIL", c.judged, c.violations, c.worst, c.t_worst);
}

/// A paper run (circle or setpoint) of every registered controller type.
struct PaperCase {
  std::string type, trajectory;
};
std::vector<PaperCase> PaperCases() {
  std::vector<PaperCase> v;
  for (const experiment::ControllerType& t : experiment::Registry())
    for (const char* traj : {"circle", "setpoint"}) {
      experiment::Config c;
      c.controller.type = t.name;
      c.trajectory.type = traj;
      try {
        experiment::Validate(c);  // a set-point law refuses the circle
        v.push_back({t.name, traj});
      } catch (const experiment::ConfigError&) {
      }
    }
  return v;
}

class PaperVerificationTest : public ::testing::TestWithParam<PaperCase> {};

TEST_P(PaperVerificationTest, PaperRunsPassEveryCheck) {
  experiment::Config c;
  c.controller.type = GetParam().type;
  c.trajectory.type = GetParam().trajectory;
  const experiment::RunResult r = Simulate(c);
  const auto start = std::chrono::steady_clock::now();
  const RunVerification v = VerifyRun(c, r.time, r.log);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("[ measured ] verified %d samples in %.3f s (%.0f samples/s)\n", v.samples, secs, v.samples / secs);
  Print(GetParam().type + " " + GetParam().trajectory, v);
  EXPECT_EQ(v.samples, 10001);
  for (const CheckResult& ch : v.checks) {
    EXPECT_TRUE(ch.pass) << ch.name << " worst " << ch.worst << " at " << ch.t_worst;
    EXPECT_GT(ch.judged, 9000) << ch.name;  // a pass is a judgement: the windows skipped are the first transient's
  }
  EXPECT_EQ(v.outcome(), Outcome::kPass);
  // The balance ratio is over the whole tolerance (quadrature estimate + noise) in every window.
  // Over the quadrature estimate alone where that sufficed, the worst of ~10^4 windows sat just
  // below 1 on every clean 1 kHz run (0.999 for yih_wu_2020's circle): a ratio that said nothing.
  std::printf("[ measured ] balance ratio %.3g, derivative ratio %.3g\n", v.check(Check::kBalance).ratio,
              v.check(Check::kDerivative).ratio);
  EXPECT_LT(v.check(Check::kBalance).ratio, 0.5);
  // VerifyResult, on what the recorder kept (f and the certificate), gives the same verdict and
  // the same worst values, bit for bit, as the verification recomputed from the states.
  ASSERT_EQ(r.certified.samples, 10001);
  const Verdict verdict = VerifyResult(experiment::MakeRunPlanOfValidated(c), r);
  EXPECT_EQ(verdict.state, Verdict::State::kPass);
  EXPECT_EQ(verdict.stored(), 1);
  EXPECT_EQ(verdict.failed_checks, "");
  EXPECT_EQ(0, std::memcmp(&verdict.identity_residual, &v.worst_identity_rel, sizeof(double)));
  EXPECT_EQ(0, std::memcmp(&verdict.max_V_rate, &v.max_V_rate, sizeof(double)));
  // The recomputed figures of merit equal the simulator's.
  EXPECT_EQ(v.stats.final_position_error, r.summary.final_position_error);
  EXPECT_EQ(v.stats.convergence_time, r.summary.convergence_time);
}

INSTANTIATE_TEST_SUITE_P(Types, PaperVerificationTest, ::testing::ValuesIn(PaperCases()),
                         [](const auto& info) { return info.param.type + "__" + info.param.trajectory; });

class DoctoredTest : public ::testing::TestWithParam<std::string> {};

/// One doctored sample of the last block of every type (yih_wu_2020: theta_k^_1 + 5 px;
/// slotine_li_known_kinematics: theta_d^_1 + 5 % of its block's largest value).
TEST_P(DoctoredTest, ADoctoredSampleBreaksMonotonicityAndBalance) {
  const experiment::Config c = atc::testing::LoopVariants(GetParam()).front().config;
  experiment::RunResult r = Simulate(c);
  const std::unique_ptr<closed_loop::Model> m = experiment::MakeModel(c);
  const closed_loop::Slice& last = m->blocks().back();
  r.log.state(5000)[last.offset] += last.name == "theta_k_hat" ? 5.0 : 0.05 * std::fabs(r.log.state(5000)[last.offset]) + 0.5;
  const RunVerification v = VerifyRun(c, r.time, r.log);
  Print("doctored " + GetParam(), v);
  EXPECT_FALSE(v.check("monotone").pass);
  EXPECT_FALSE(v.check("balance").pass);
  EXPECT_NEAR(v.check("balance").t_worst, 5.0, 0.0015);
  EXPECT_FALSE(v.check("derivative").pass);
  EXPECT_TRUE(v.check("identity").pass);  // the certificate's identity holds at any state, doctored or not
}

std::vector<std::string> TypeNames() {
  std::vector<std::string> v;
  for (const experiment::ControllerType& t : experiment::Registry()) v.push_back(t.name);
  return v;
}
INSTANTIATE_TEST_SUITE_P(Types, DoctoredTest, ::testing::ValuesIn(TypeNames()), [](const auto& info) { return info.param; });

/// A run of a law with a flipped sign, stored as if it were the production law: every testing
/// mutation of every registered type is caught (the stored states are not a solution of the
/// loop the file claims) on at least one of the type's variants, and the same run passes against
/// the law that made it. A mutant that blows up within its first 100 samples is caught by its
/// own run failing.
struct Mutant {
  std::string type, mutation;
};
std::vector<Mutant> Mutants() {
  std::vector<Mutant> v;
  for (const experiment::ControllerType& t : experiment::Registry())
    for (const std::string& m : t.mutations) v.push_back({t.name, m});
  return v;
}
class WrongControllerTest : public ::testing::TestWithParam<Mutant> {};

TEST_P(WrongControllerTest, ARunOfAnotherControllerIsCaught) {
  int caught = 0;
  const std::vector<atc::testing::Variant> variants = atc::testing::LoopVariants(GetParam().type);
  for (const atc::testing::Variant& variant : variants) {
    experiment::Config wrong = variant.config;
    wrong.controller.mutation = GetParam().mutation;
    wrong.solver.t_final = 2.0;
    const experiment::RunResult r = Simulate(wrong);
    if (r.samples_reached < 100) {  // the mutant blows up at once: the run itself fails
      std::printf("[ measured ] %s %s stops at t = %.4g s (%s)\n", variant.name.c_str(), GetParam().mutation.c_str(),
                  r.summary.t_end, r.summary.status.c_str());
      EXPECT_FALSE(r.summary.ok());
      ++caught;
      continue;
    }
    experiment::Config labelled = wrong;
    labelled.controller.mutation = "none";  // stored as if the true controller
    const RunVerification v = VerifyRun(labelled, r.time, r.log);
    Print(variant.name + " " + GetParam().mutation, v);
    if (!v.pass()) ++caught;
    if (GetParam().mutation == "observer_sign") {  // it breaks V's balance and the logged claims
      EXPECT_FALSE(v.check("balance").pass);
      EXPECT_FALSE(v.check("logged").pass);
    }
    // Verified against the controller that made it, the same run passes: the checks see the
    // model (on the type's first variant; elsewhere a mutant may blow up beyond what 1 kHz
    // samples resolve).
    if (&variant == &variants.front()) {
      const RunVerification same = VerifyRun(wrong, r.time, r.log);
      EXPECT_TRUE(same.check("balance").pass) << variant.name;
      EXPECT_TRUE(same.check("derivative").pass) << variant.name;
    }
  }
  // A mutation whose term stays below the integration noise on a variant (e.g. a gravity update
  // on an arm that barely moves) cannot be seen there; it must be seen on some variant.
  EXPECT_GT(caught, 0) << GetParam().type << " " << GetParam().mutation << " was caught on no variant";
}

INSTANTIATE_TEST_SUITE_P(Types, WrongControllerTest, ::testing::ValuesIn(Mutants()),
                         [](const auto& info) { return info.param.type + "__" + info.param.mutation; });

TEST(VerificationTest, GainsFarOutsideTheConditionGiveARealRateViolation) {
  experiment::Config c;
  c.controller.lambda = 60.0;  // lambda kv = 6 > 4: A is indefinite
  c.allow_unstable_gains = true;
  c.solver.t_final = 2.0;
  const experiment::RunResult r = Simulate(c);
  ASSERT_TRUE(r.summary.ok()) << r.summary.status;
  const RunVerification v = VerifyRun(c, r.time, r.log);
  Print("unstable gains", v);
  EXPECT_FALSE(v.check("rate").pass);
  EXPECT_GT(v.check("rate").worst, 0.0);
  EXPECT_TRUE(v.check("identity").pass);
  EXPECT_TRUE(v.check("balance").pass);     // the trajectory is a true solution of its loop
  EXPECT_TRUE(v.check("derivative").pass);
}

/// Run 951 of experiments/compare/tracking_cheah_liu_slotine_2006.ini (its drawn estimates),
/// 0.5 s at 100 Hz: in its first 60 ms theta_k^ moves faster than 100 Hz samples resolve while
/// the stored q' stays smooth, so the resolution guard judges those windows and the quadrature
/// test of derivative failed (up to 2.8x its tolerance), though the stored states are right.
experiment::Config AliasedCheahRun() {
  experiment::Config c;
  experiment::ApplyIniFile(c, std::string(ATC_SOURCE_DIR) + "/experiments/compare/tracking_cheah_liu_slotine_2006.ini");
  c.sweep = {};
  c.initial.theta_d_hat = model::ThetaD{1.0918057961929535, 1.5581464700973235, 1.2159002740199394,
                                        3.4526757805328154, 2.081796926753753};
  c.initial.theta_k_hat = camera::ThetaK{116.52696692760954, 398.4375341066856, 160.74189245224323, 863.0278427274452};
  c.solver.t_final = 0.5;
  c.output.save_trajectories = true;
  experiment::Validate(c);
  return c;
}

TEST(VerificationTest, AnAliasedTransientIsConfirmedByReintegration) {
  const experiment::Config c = AliasedCheahRun();
  const experiment::RunResult r = Simulate(c);
  ASSERT_TRUE(r.summary.ok()) << r.summary.status;
  const RunVerification v = VerifyRun(c, r.time, r.log);
  Print("aliased cheah", v);
  std::printf("[ measured ] re-integrated windows: derivative %ld, balance %ld\n", v.check("derivative").reintegrated,
              v.check("balance").reintegrated);
  EXPECT_TRUE(v.pass());
  // The quadrature test failed in at least one window (what made the run fail before), and the
  // re-integration confirmed it.
  EXPECT_GE(v.check("derivative").reintegrated, 1);
}

TEST(VerificationTest, ReintegrationDoesNotExcuseADoctoredSampleInAnAliasedWindow) {
  const experiment::Config c = AliasedCheahRun();
  const std::unique_ptr<closed_loop::Model> m = experiment::MakeModel(c);
  const closed_loop::Slice& theta_k = m->blocks().back();
  ASSERT_EQ(theta_k.name, "theta_k_hat");
  // theta_k^_2 at t = 0.04 s, inside the aliased transient: by 5 px/rad, and by 0.05 px/rad (3x
  // the re-integration's allowance K_r 2 nu there).
  for (double by : {5.0, 0.05}) {
    experiment::RunResult r = Simulate(c);
    r.log.state(4)[theta_k.offset + 1] += by;
    const RunVerification v = VerifyRun(c, r.time, r.log);
    Print("doctored aliased cheah +" + std::to_string(by), v);
    EXPECT_FALSE(v.check("derivative").pass) << by;
    EXPECT_NEAR(v.check("derivative").t_worst, 0.04, 0.0101) << by;
  }
}

/// A run whose checks judged nothing is never a pass: 2 samples (t_final = one sample interval)
/// leave balance and derivative no window, and monotone one pair.
TEST(VerdictTest, ARunWhoseChecksJudgedNothingIsNotJudged) {
  experiment::Config c;
  c.solver.t_final = 0.01;
  c.output.rate_hz = 100;
  const experiment::RunResult r = Simulate(c);
  ASSERT_TRUE(r.summary.ok());
  const RunVerification v = VerifyRun(c, r.time, r.log);
  ASSERT_EQ(v.samples, 2);
  EXPECT_TRUE(v.check(Check::kBalance).pass);  // its test never failed...
  EXPECT_EQ(v.check(Check::kBalance).judged, 0);  // ...because it judged nothing
  EXPECT_FALSE(v.failed());
  EXPECT_EQ(v.outcome(), Outcome::kNotJudged);
  EXPECT_NE(v.not_judged_reason().find("balance, derivative judged nothing"), std::string::npos) << v.not_judged_reason();
  const Verdict verdict = VerifyResult(experiment::MakeRunPlanOfValidated(c), r);
  EXPECT_EQ(verdict.state, Verdict::State::kNotJudged);
  EXPECT_EQ(verdict.stored(), -1);  // /runs: not a pass
  EXPECT_EQ(StoredState(verdict.stored(), false), Verdict::State::kNotJudged);
}

/// A negligible effect does not turn a real violation into a pass: gains violating (26) with a
/// 100 kHz torque hold (outside the theory) are not judged, never passed, and the same gains with
/// a within-theory effect still fail. The theorem's checks are reported (rate exceeded) and the
/// robustness figures stand in the verdict's place.
TEST(VerdictTest, OutsideTheTheoryIsNotJudgedNeverPass) {
  experiment::Config c;
  c.controller.lambda = 60.0;
  c.allow_unstable_gains = true;
  c.solver.t_final = 1.0;  // V rises from t = 0.77 s on (GainsFarOutsideTheConditionGiveARealRateViolation)
  c.effects.rate_hz = 100000;
  experiment::RunResult r = Simulate(c);
  ASSERT_TRUE(r.summary.ok()) << r.summary.status;
  const RunVerification v = VerifyRun(c, r.time, r.log);
  Print("100 kHz hold, lambda 60", v);
  EXPECT_TRUE(v.outside_theory);
  EXPECT_FALSE(v.check(Check::kRate).pass) << "the violation is real and reported";
  EXPECT_FALSE(v.counts(v.check(Check::kRate)));
  EXPECT_FALSE(v.failed());
  EXPECT_EQ(v.outcome(), Outcome::kNotJudged);
  EXPECT_FALSE(v.pass());
  const Verdict verdict = VerifyResult(experiment::MakeRunPlanOfValidated(c), r);
  EXPECT_EQ(verdict.state, Verdict::State::kNotJudged);
  EXPECT_EQ(verdict.failed_checks, "") << "reported checks are not failures";
  EXPECT_EQ(verdict.stored(), 1);  // the encoding of atc.run/3: verified 1 with outside_theory 1
  EXPECT_EQ(StoredState(verdict.stored(), true), Verdict::State::kNotJudged);
  EXPECT_EQ(StoredState(1, false), Verdict::State::kPass);
  // Outside the theory with every check judging something (a 60 Hz hold sampled at 1 kHz, the
  // torque-limited gains of experiments/robustness/torque.ini): still not judged, for that alone.
  experiment::Config slow;
  experiment::ApplyIniFile(slow, std::string(ATC_SOURCE_DIR) + "/experiments/robustness/torque.ini");
  slow.solver.t_final = 1.0;
  slow.effects.rate_hz = 60;
  const experiment::RunResult rs = Simulate(slow);
  const RunVerification vs = VerifyRun(slow, rs.time, rs.log);
  for (const CheckResult& ch : vs.checks) EXPECT_GT(ch.judged, 0) << ch.name;
  EXPECT_FALSE(vs.failed());
  EXPECT_EQ(vs.outcome(), Outcome::kNotJudged);
  EXPECT_EQ(vs.not_judged_reason().find("judged nothing"), std::string::npos) << vs.not_judged_reason();
  // Within the theory (friction instead of the hold) the same gains fail.
  c.effects.rate_hz = 0;
  c.effects.friction_viscous << 0.001, 0.0;
  r = Simulate(c);
  const RunVerification w = VerifyRun(c, r.time, r.log);
  EXPECT_FALSE(w.outside_theory);
  EXPECT_EQ(w.outcome(), Outcome::kFail);
  EXPECT_EQ(VerifyResult(experiment::MakeRunPlanOfValidated(c), r).state, Verdict::State::kFail);
}

TEST(VerdictTest, TheRobustnessFiguresAreTheEffectsModels) {
  std::vector<std::string> names(lyapunov::kRobustnessFigures.begin(), lyapunov::kRobustnessFigures.end());
  EXPECT_EQ(RobustnessFigureNames(), names);
  for (size_t i = 0; i < VerdictRobustnessFigures().size(); ++i) EXPECT_EQ(VerdictRobustnessFigures()[i].first, names[i]);
}

/// The held inputs of genuine runs with events agree with the schedule their configuration
/// implies: a camera with latency and noise (frames whose capture is a sample are recomputed),
/// a torque hold (ticks at sample times), a payload, torque limits (kinks); and each forged
/// change of the held blocks is caught by segments or held (more in tests/reliability/excuse_test.cc).
TEST(HeldInputsTest, GenuineRunsAgreeWithTheScheduleAndForgeriesDoNot) {
  // experiments/robustness/torque.ini (the torque-limited gains and estimates), 1 s.
  experiment::Config base;
  experiment::ApplyIniFile(base, std::string(ATC_SOURCE_DIR) + "/experiments/robustness/torque.ini");
  base.solver.t_final = 1.0;
  base.effects.tau_max << 0, 0;
  std::vector<experiment::Config> cases(4, base);
  cases[0] = experiment::Config{};  // experiments/robustness/camera.ini's gains, a 60 Hz camera
  experiment::ApplyIniFile(cases[0], std::string(ATC_SOURCE_DIR) + "/experiments/robustness/camera.ini");
  cases[0].sweep = {};
  cases[0].solver.t_final = 1.0;
  cases[0].effects.latency_frames = 1, cases[0].effects.pixel_noise = 0.3;
  cases[0].effects.quantize = true, cases[0].output.rate_hz = 300;
  cases[1].effects.rate_hz = 1000;
  cases[2].effects.payload_mass = 0.5, cases[2].effects.payload_time = 0.4;
  cases[3].effects.tau_max << 60, 30;
  for (size_t i = 0; i < cases.size(); ++i) {
    const experiment::Config& c = cases[i];
    experiment::Validate(c);
    experiment::RunResult r = Simulate(c);
    const RunVerification v = VerifyRun(c, r.time, r.log);
    Print("held case " + std::to_string(i), v);
    EXPECT_TRUE(v.check(Check::kSegments).pass) << i;
    EXPECT_TRUE(v.check(Check::kHeld).pass) << i << " worst " << v.check(Check::kHeld).worst;
    EXPECT_EQ(v.check(Check::kHeld).judged, v.samples) << i;
    const std::unique_ptr<closed_loop::Model> m = experiment::MakeModel(c);
    const int seg = m->block("segment")->offset, tau = m->block("tau_held")->offset, x = m->block("x_held")->offset;
    const int k = v.samples / 2;
    // One more segment from sample k on: an event the schedule does not have.
    experiment::RunResult forged = r;
    for (int j = k; j < v.samples; ++j) forged.log.state(j)[seg] += 1.0;
    EXPECT_FALSE(VerifyRun(c, forged.time, forged.log).check(Check::kSegments).pass) << i;
    // The held torque or frame changed from sample k on, within its segment.
    forged = r;
    for (int j = k; j < v.samples; ++j) forged.log.state(j)[i == 0 ? x : tau] += 1e-3;
    EXPECT_FALSE(VerifyRun(c, forged.time, forged.log).check(Check::kHeld).pass) << i;
  }
}

}  // namespace
}  // namespace atc::analysis
