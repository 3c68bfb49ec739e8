#include "atc/control/adaptive_controller.h"

#include <gtest/gtest.h>
#include <unsupported/Eigen/AutoDiff>

#include "../test_support.h"
#include "atc/experiment/simulation.h"

namespace atc::control {
namespace {

using AD1 = Eigen::AutoDiffScalar<Eigen::Matrix<double, 1, 1>>;
using closed_loop::State;

class AdaptiveControllerTest : public ::testing::TestWithParam<atc::testing::Variant> {};

/// (8) is the exact time derivative of (7) along the closed loop: d/dt q_r'(t, z(t)) with
/// z' = f(t, z), by forward automatic differentiation in the direction (f, 1).
TEST_P(AdaptiveControllerTest, ReferenceAccelerationIsTheTimeDerivativeOfReferenceVelocity) {
  const closed_loop::ClosedLoop loop = experiment::MakeClosedLoop(GetParam().config);
  atc::testing::StateSampler sampler(loop);
  double worst = 0.0;
  for (int n = 0; n < atc::testing::kRandomStates; ++n) {
    const State<double> z = sampler.Draw();
    const double t = sampler.DrawTime();
    State<double> f;
    const ControlTerms<double> c = loop.CalcDerivatives(t, z, f);
    State<AD1> za;
    for (int i = 0; i < z.size(); ++i) za(i) = AD1(z(i), Eigen::Matrix<double, 1, 1>(f(i)));
    const ControlTerms<AD1> ca = loop.CalcControl(AD1(t, Eigen::Matrix<double, 1, 1>(1.0)), za);
    const Eigen::Vector2d dqr(ca.qr_dot(0).derivatives()(0), ca.qr_dot(1).derivatives()(0));
    worst = std::max(worst, (dqr - c.qr_ddot).norm() / (1.0 + c.qr_ddot.norm()));
  }
  atc::testing::Report(::testing::UnitTest::GetInstance()->current_test_info()->name(), worst);
  EXPECT_LT(worst, 1e-9);
}

/// (7) makes J^ q_r' = x_d' - alpha e_x, and (9) s = q' - q_r'.
TEST_P(AdaptiveControllerTest, ReferenceVelocityInvertsTheEstimatedJacobian) {
  const closed_loop::ClosedLoop loop = experiment::MakeClosedLoop(GetParam().config);
  atc::testing::StateSampler sampler(loop);
  const double alpha = loop.controller().gains().alpha;
  for (int n = 0; n < 100; ++n) {
    const State<double> z = sampler.Draw();
    const ControlTerms<double> c = loop.CalcControl(sampler.DrawTime(), z);
    const Eigen::Vector2d target = c.desired.xdot - alpha * c.e_x;
    EXPECT_LT((c.J_hat * c.qr_dot - target).norm(), 1e-9 * (1.0 + target.norm()));
    EXPECT_LT((c.s - (z.segment<2>(2) - c.qr_dot)).norm(), 1e-12);
  }
}

INSTANTIATE_TEST_SUITE_P(Variants, AdaptiveControllerTest, ::testing::ValuesIn(atc::testing::ClosedLoopVariants()),
                         [](const auto& info) { return info.param.name; });

}  // namespace
}  // namespace atc::control
