#include "atc/control/trajectory.h"

#include <gtest/gtest.h>
#include <unsupported/Eigen/AutoDiff>

namespace atc::control {
namespace {

using AD1 = Eigen::AutoDiffScalar<Eigen::Matrix<double, 1, 1>>;

TEST(DesiredTrajectoryTest, CircleIsThePapers) {
  const DesiredTrajectory d = DesiredTrajectory::Circle({420, 200}, {120, 150}, 4.0);
  for (double t : {0.0, 0.3, 1.7, 9.9}) {
    const DesiredSample<double> s = d.Evaluate(t);
    EXPECT_NEAR(s.x(0), 420 + 120 * std::cos(4 * t), 1e-10);
    EXPECT_NEAR(s.x(1), 200 + 150 * std::sin(4 * t), 1e-10);
    EXPECT_NEAR(s.xdot(0), -480 * std::sin(4 * t), 1e-9);
    EXPECT_NEAR(s.xddot(1), -2400 * std::sin(4 * t), 1e-8);
  }
}

TEST(DesiredTrajectoryTest, SetPointIsConstant) {
  const DesiredSample<double> s = DesiredTrajectory::SetPoint({540, 200}).Evaluate(3.0);
  EXPECT_EQ(s.x, Eigen::Vector2d(540, 200));
  EXPECT_EQ(s.xdot, Eigen::Vector2d::Zero());
  EXPECT_EQ(s.xddot, Eigen::Vector2d::Zero());
}

/// x_d' and x_d'' are the time derivatives of x_d and x_d', by automatic differentiation.
TEST(DesiredTrajectoryTest, DerivativesAreTimeDerivatives) {
  DesiredTrajectory d;
  d.set_offset({10, 20});
  d.AddTerm(0, {3.0, 2.0, 0.1});
  d.AddTerm(0, {1.0, 5.0, -1.0});
  d.AddTerm(1, {7.0, 0.5, 2.0});
  for (double t : {0.0, 0.4, 2.2, 7.5}) {
    const DesiredSample<AD1> a = d.Evaluate(AD1(t, Eigen::Matrix<double, 1, 1>(1.0)));
    const DesiredSample<double> s = d.Evaluate(t);
    for (int i = 0; i < 2; ++i) {
      EXPECT_NEAR(a.x(i).derivatives()(0), s.xdot(i), 1e-12);
      EXPECT_NEAR(a.xdot(i).derivatives()(0), s.xddot(i), 1e-12);
    }
  }
}

TEST(DesiredTrajectoryTest, RefusesTooManyTerms) {
  DesiredTrajectory d;
  for (int i = 0; i < DesiredTrajectory::kMaxTerms; ++i) d.AddTerm(1, {1, 1, 0});
  EXPECT_THROW(d.AddTerm(1, {1, 1, 0}), std::invalid_argument);
  EXPECT_THROW(d.AddTerm(2, {1, 1, 0}), std::invalid_argument);
}

}  // namespace
}  // namespace atc::control
