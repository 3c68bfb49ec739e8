#include "atc/lyapunov/lyapunov.h"

#include <gtest/gtest.h>

#include "../test_support.h"
#include "atc/experiment/simulation.h"

namespace atc::lyapunov {
namespace {

using control::Mutation;

/// Largest relative residual of the identity (24), grad V . f = -y^T A y, over random states;
/// grad V by automatic differentiation of (18). Relative to |y^T A y| plus the magnitude of
/// V's time derivative, so that it is scale free.
double WorstIdentityResidual(const experiment::Config& cfg, int states) {
  const ClosedLoop loop = experiment::MakeClosedLoop(cfg);
  atc::testing::StateSampler sampler(loop);
  double worst = 0.0;
  for (int n = 0; n < states; ++n) {
    const State<double> z = sampler.Draw();
    const double t = sampler.DrawTime();
    const double lhs = LyapunovRateByAutoDiff(loop, t, z);
    const double rhs = DissipationRate(loop.CalcControl(t, z), cfg.controller);
    worst = std::max(worst, std::fabs(lhs - rhs) / (std::fabs(rhs) + 1e-300));
  }
  return worst;
}

class LyapunovTest : public ::testing::TestWithParam<atc::testing::Variant> {};

TEST_P(LyapunovTest, RateEqualsMinusYTransposeAY) {
  const double worst = WorstIdentityResidual(GetParam().config, atc::testing::kRandomStates);
  atc::testing::Report("Lyapunov identity residual, " + GetParam().name, worst);
  EXPECT_LT(worst, 1e-9);
}

/// The same test must fail for a controller with one sign flipped: this is what shows that the
/// identity test can fail at all.
std::string MutationName(const ::testing::TestParamInfo<Mutation>& info) {
  static const char* const names[] = {"none", "observer_sign", "dynamic_update_sign", "kinematic_update_sign",
                                      "feedback_sign"};
  return names[static_cast<int>(info.param)];
}

class LyapunovMutationTest : public ::testing::TestWithParam<Mutation> {};

TEST_P(LyapunovMutationTest, IdentityFailsForAWrongSign) {
  experiment::Config cfg;
  cfg.controller.mutation = GetParam();
  const double worst = WorstIdentityResidual(cfg, atc::testing::kRandomStates);
  atc::testing::Report("Lyapunov identity residual with a flipped sign", worst);
  EXPECT_GT(worst, 1e-3);
}

INSTANTIATE_TEST_SUITE_P(Variants, LyapunovTest, ::testing::ValuesIn(atc::testing::ClosedLoopVariants()),
                         [](const auto& info) { return info.param.name; });
INSTANTIATE_TEST_SUITE_P(Mutations, LyapunovMutationTest,
                         ::testing::Values(Mutation::kObserverSign, Mutation::kDynamicUpdateSign,
                                           Mutation::kKinematicUpdateSign, Mutation::kFeedbackSign),
                         MutationName);

TEST(LyapunovValueTest, IsNonNegativeAndZeroAtTheEquilibrium) {
  const experiment::Config cfg;
  const ClosedLoop loop = experiment::MakeClosedLoop(cfg);
  atc::testing::StateSampler sampler(loop);
  for (int n = 0; n < 200; ++n) EXPECT_GT(LyapunovValue(loop, sampler.DrawTime(), sampler.Draw()), 0.0);
  // Set-point, arm at rest on the target, exact estimates, no observer error: V = 0.
  experiment::Config sp;
  sp.trajectory.type = "setpoint";
  const ClosedLoop lsp = experiment::MakeClosedLoop(sp);
  // q with x(q) = [540, 200]: p = [1.1, 0] m; elbow-down inverse kinematics.
  const double r = 1.1, c2 = (r * r - 1.0 - 1.44) / (2 * 1.2), q2 = -std::acos(c2);
  const double q1 = -std::atan2(1.2 * std::sin(q2), 1.0 + 1.2 * c2);
  const State<double> z = lsp.InitialState({q1, q2}, {0, 0}, {0, 0}, lsp.arm().theta_d(), lsp.camera().theta_k());
  EXPECT_NEAR(LyapunovValue(lsp, 1.0, z), 0.0, 1e-18);
}

TEST(StabilityConditionTest, AgreesWithThePositiveDefinitenessOfA) {
  std::mt19937_64 rng(26);
  std::uniform_real_distribution<double> u(0.01, 10.0);
  int agree = 0, definite = 0;
  for (int n = 0; n < 2000; ++n) {
    control::Gains k;
    k.kp = u(rng);
    k.kv = u(rng) / 5.0;
    k.alpha = u(rng) * 3.0;
    k.lambda = u(rng);
    const bool pd = MinEigenvalue(k) > 0.0;
    definite += pd;
    agree += pd == SatisfiesStabilityCondition(k);
  }
  EXPECT_EQ(agree, 2000);
  EXPECT_GT(definite, 200);  // both outcomes were exercised
  EXPECT_LT(definite, 1800);
  EXPECT_TRUE(SatisfiesStabilityCondition(control::Gains{}));  // the paper's gains
  EXPECT_GT(MinEigenvalue(control::Gains{}), 0.0);
}

}  // namespace
}  // namespace atc::lyapunov
