#include "atc/analysis/verification.h"

#include <chrono>
#include <cstdio>

#include <gtest/gtest.h>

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

class PaperVerificationTest : public ::testing::TestWithParam<std::string> {};

TEST_P(PaperVerificationTest, PaperRunsPassEveryCheck) {
  experiment::Config c;
  c.trajectory.type = GetParam();
  const experiment::RunResult r = Simulate(c);
  const auto start = std::chrono::steady_clock::now();
  const RunVerification v = VerifyRun(c, r.time, r.traj);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("[ measured ] verified %d samples in %.3f s (%.0f samples/s)\n", v.samples, secs, v.samples / secs);
  Print(GetParam(), v);
  EXPECT_EQ(v.samples, 10001);
  for (const CheckResult& ch : v.checks) EXPECT_TRUE(ch.pass) << ch.name << " worst " << ch.worst << " at " << ch.t_worst;
  // The recomputed figures of merit equal the simulator's.
  EXPECT_EQ(v.stats.final_position_error, r.summary.final_position_error);
  EXPECT_EQ(v.stats.convergence_time, r.summary.convergence_time);
}

INSTANTIATE_TEST_SUITE_P(Paper, PaperVerificationTest, ::testing::Values("circle", "setpoint"));

TEST(VerificationTest, ADoctoredSampleBreaksMonotonicityAndBalance) {
  experiment::Config c;
  experiment::RunResult r = Simulate(c);
  r.traj.theta_k_hat[4 * 5000 + 0] += 5.0;  // one sample of theta_k^_1, +5 px
  const RunVerification v = VerifyRun(c, r.time, r.traj);
  Print("doctored", v);
  EXPECT_FALSE(v.check("monotone").pass);
  EXPECT_FALSE(v.check("balance").pass);
  EXPECT_NEAR(v.check("balance").t_worst, 5.0, 0.0015);
  EXPECT_FALSE(v.check("derivative").pass);
  EXPECT_TRUE(v.check("identity").pass);  // (24) holds at any state, doctored or not
}

TEST(VerificationTest, ARunOfAnotherControllerIsCaught) {
  experiment::Config wrong;
  wrong.controller.mutation = control::Mutation::kObserverSign;
  wrong.solver.t_final = 2.0;
  const experiment::RunResult r = Simulate(wrong);
  experiment::Config labelled = wrong;
  labelled.controller.mutation = control::Mutation::kNone;  // stored as if the true controller
  const RunVerification v = VerifyRun(labelled, r.time, r.traj);
  Print("flipped observer", v);
  EXPECT_FALSE(v.check("balance").pass);
  EXPECT_FALSE(v.check("derivative").pass);
  EXPECT_FALSE(v.check("logged").pass);
  // Verified against the controller that made it, the same run passes: the checks see the model.
  const RunVerification same = VerifyRun(wrong, r.time, r.traj);
  EXPECT_TRUE(same.check("balance").pass);
  EXPECT_TRUE(same.check("derivative").pass);
}

TEST(VerificationTest, GainsFarOutsideTheConditionGiveARealRateViolation) {
  experiment::Config c;
  c.controller.lambda = 60.0;  // lambda kv = 6 > 4: A is indefinite
  c.allow_unstable_gains = true;
  c.solver.t_final = 2.0;
  const experiment::RunResult r = Simulate(c);
  ASSERT_TRUE(r.summary.ok()) << r.summary.status;
  const RunVerification v = VerifyRun(c, r.time, r.traj);
  Print("unstable gains", v);
  EXPECT_FALSE(v.check("rate").pass);
  EXPECT_GT(v.check("rate").worst, 0.0);
  EXPECT_TRUE(v.check("identity").pass);
  EXPECT_TRUE(v.check("balance").pass);     // the trajectory is a true solution of its loop
  EXPECT_TRUE(v.check("derivative").pass);
}

}  // namespace
}  // namespace atc::analysis
