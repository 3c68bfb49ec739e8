#include "atc/model/two_link_arm.h"

#include <random>

#include <Eigen/LU>
#include <gtest/gtest.h>
#include <unsupported/Eigen/AutoDiff>

#include "../test_support.h"

namespace atc::model {
namespace {

using AD1 = Eigen::AutoDiffScalar<Eigen::Matrix<double, 1, 1>>;

/// Independent inverse dynamics from the physical parameters (Lagrange's equations of the
/// two-link arm written out term by term), not from theta_d.
Eigen::Vector2d InverseDynamicsFromPhysics(const ArmParameters& p, const Eigen::Vector2d& q,
                                           const Eigen::Vector2d& qd, const Eigen::Vector2d& v,
                                           const Eigen::Vector2d& a) {
  const double c2 = std::cos(q(1)), s2 = std::sin(q(1));
  const double m11 = p.I1 + p.I2 + p.m1 * p.lc1 * p.lc1 + p.m2 * (p.l1 * p.l1 + p.lc2 * p.lc2 + 2 * p.l1 * p.lc2 * c2);
  const double m12 = p.I2 + p.m2 * (p.lc2 * p.lc2 + p.l1 * p.lc2 * c2);
  const double m22 = p.I2 + p.m2 * p.lc2 * p.lc2;
  const double h = p.m2 * p.l1 * p.lc2 * s2;
  Eigen::Vector2d tau;
  tau(0) = m11 * a(0) + m12 * a(1) - h * qd(1) * v(0) - h * (qd(0) + qd(1)) * v(1) +
           (p.m1 * p.lc1 + p.m2 * p.l1) * p.g * std::cos(q(0)) + p.m2 * p.lc2 * p.g * std::cos(q(0) + q(1));
  tau(1) = m12 * a(0) + m22 * a(1) + h * qd(0) * v(0) + p.m2 * p.lc2 * p.g * std::cos(q(0) + q(1));
  return tau;
}

class TwoLinkArmTest : public ::testing::TestWithParam<atc::testing::Variant> {
 protected:
  std::mt19937_64 rng_{7};
  Eigen::Vector2d Rand(double r) {
    std::uniform_real_distribution<double> u(-r, r);
    return {u(rng_), u(rng_)};
  }
};

TEST(DynamicParametersTest, MatchesThePaper) {
  const Vec5<double> t = DynamicParameters(ArmParameters{});
  const double expected[5] = {3.34, 0.97, 1.2, 2.5, 1.2};
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(t(i), expected[i], 1e-12) << i;
}

TEST_P(TwoLinkArmTest, RegressorMatchesInverseDynamics) {
  const ArmParameters& p = GetParam().config.robot;
  const TwoLinkArm arm(p);
  double worst = 0.0;
  for (int n = 0; n < atc::testing::kRandomStates; ++n) {
    const Eigen::Vector2d q = Rand(M_PI), qd = Rand(3), v = Rand(3), a = Rand(10);
    const Eigen::Vector2d lhs = DynamicRegressor(q, qd, v, a, p.g) * arm.theta_d();
    const Eigen::Vector2d rhs = InertiaMatrix(q, arm.theta_d()) * a +
                                CoriolisMatrix(q, qd, arm.theta_d()) * v + GravityVector(q, arm.theta_d(), p.g);
    const Eigen::Vector2d phys = InverseDynamicsFromPhysics(p, q, qd, v, a);
    const double scale = 1.0 + phys.norm();
    worst = std::max({worst, (lhs - rhs).norm() / scale, (rhs - phys).norm() / scale});
  }
  atc::testing::Report(::testing::UnitTest::GetInstance()->current_test_info()->name(), worst);
  EXPECT_LT(worst, 1e-12);
}

TEST_P(TwoLinkArmTest, InertiaIsSymmetricPositiveDefinite) {
  const TwoLinkArm arm(GetParam().config.robot);
  for (int n = 0; n < atc::testing::kRandomStates; ++n) {
    const Mat2<double> M = InertiaMatrix(Eigen::Vector2d(Rand(M_PI)), arm.theta_d());
    EXPECT_EQ(M(0, 1), M(1, 0));
    EXPECT_GT(M(0, 0), 0.0);
    EXPECT_GT(M.determinant(), 0.0);
  }
}

/// M' - 2C is skew-symmetric (Property 2), with M' = sum_i dM/dq_i q_i' by automatic
/// differentiation along q'.
TEST_P(TwoLinkArmTest, MdotMinusTwoCIsSkewSymmetric) {
  const TwoLinkArm arm(GetParam().config.robot);
  double worst = 0.0;
  for (int n = 0; n < atc::testing::kRandomStates; ++n) {
    const Eigen::Vector2d q = Rand(M_PI), qd = Rand(3);
    Vec2<AD1> qa;
    for (int i = 0; i < 2; ++i) qa(i) = AD1(q(i), Eigen::Matrix<double, 1, 1>(qd(i)));
    const Mat2<AD1> Ma = InertiaMatrix(qa, arm.theta_d());
    Mat2<double> Mdot;
    for (int i = 0; i < 2; ++i)
      for (int j = 0; j < 2; ++j) Mdot(i, j) = Ma(i, j).derivatives()(0);
    const Mat2<double> N = Mdot - 2.0 * CoriolisMatrix(q, qd, arm.theta_d());
    worst = std::max(worst, (N + N.transpose()).norm() / (1.0 + Mdot.norm()));
  }
  atc::testing::Report(::testing::UnitTest::GetInstance()->current_test_info()->name(), worst);
  EXPECT_LT(worst, 1e-13);
}

TEST_P(TwoLinkArmTest, AccelerationInvertsTheDynamics) {
  const ArmParameters& p = GetParam().config.robot;
  const TwoLinkArm arm(p);
  for (int n = 0; n < 100; ++n) {
    const Eigen::Vector2d q = Rand(M_PI), qd = Rand(3), tau = Rand(50);
    const Eigen::Vector2d a = arm.Acceleration(q, qd, tau);
    EXPECT_LT((InverseDynamicsFromPhysics(p, q, qd, qd, a) - tau).norm(), 1e-10 * (1 + tau.norm()));
  }
}

INSTANTIATE_TEST_SUITE_P(Variants, TwoLinkArmTest, ::testing::ValuesIn(atc::testing::PlantVariants()),
                         [](const auto& info) { return info.param.name; });

}  // namespace
}  // namespace atc::model
