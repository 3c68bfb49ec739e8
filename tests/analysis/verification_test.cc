#include "atc/analysis/verification.h"

#include <chrono>
#include <cstdio>
#include <cstring>

#include <gtest/gtest.h>

#include "../test_support.h"
#include "atc/experiment/registry.h"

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
    std::printf("[ measured ] %s %-10s %s violations %ld worst %.3e at t = %.3f\n", label.c_str(), c.name.c_str(),
                c.pass ? "pass" : "FAIL", c.violations, c.worst, c.t_worst);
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
  for (const CheckResult& ch : v.checks) EXPECT_TRUE(ch.pass) << ch.name << " worst " << ch.worst << " at " << ch.t_worst;
  // VerifyResult, on what the recorder kept (f and the certificate), gives the same verdict and
  // the same worst values, bit for bit, as the verification recomputed from the states.
  ASSERT_EQ(r.certified.samples, 10001);
  const experiment::RunVerdict in = VerifyResult(experiment::MakeRunPlanOfValidated(c), r);
  EXPECT_EQ(in.verified, 1);
  EXPECT_EQ(in.failed_checks, "");
  EXPECT_EQ(0, std::memcmp(&in.identity_residual, &v.worst_identity_rel, sizeof(double)));
  EXPECT_EQ(0, std::memcmp(&in.max_V_rate, &v.max_V_rate, sizeof(double)));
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

}  // namespace
}  // namespace atc::analysis
