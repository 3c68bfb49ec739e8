#include "atc/camera/fixed_camera.h"

#include <random>

#include <Eigen/LU>
#include <gtest/gtest.h>
#include <unsupported/Eigen/AutoDiff>

#include "../test_support.h"

namespace atc::camera {
namespace {

using AD2 = Eigen::AutoDiffScalar<Eigen::Vector2d>;
using AD1 = Eigen::AutoDiffScalar<Eigen::Matrix<double, 1, 1>>;

class FixedCameraTest : public ::testing::TestWithParam<atc::testing::Variant> {
 protected:
  FixedCameraTest()
      : cam_(GetParam().config.camera, GetParam().config.robot.l1, GetParam().config.robot.l2) {}
  Eigen::Vector2d Rand(double r) {
    std::uniform_real_distribution<double> u(-r, r);
    return {u(rng_), u(rng_)};
  }
  Vec4<double> RandomTheta() {
    std::uniform_real_distribution<double> u(0.2, 1.8);
    return cam_.theta_k().cwiseProduct(Vec4<double>(u(rng_), u(rng_), u(rng_), u(rng_)));
  }
  FixedCamera cam_;
  std::mt19937_64 rng_{11};
};

TEST(KinematicParametersTest, MatchesThePaper) {
  const FixedCamera cam(CameraParameters{}, 1.0, 1.2);
  EXPECT_EQ(cam.theta_k(), Vec4<double>(400, 480, 500, 600));
  // The paper's x(0) = [863, 554] with q(0) = [pi/4, -pi/4] and x0 = [100, 200].
  const Eigen::Vector2d x = cam.Position(Eigen::Vector2d(M_PI / 4, -M_PI / 4));
  EXPECT_NEAR(x(0), 862.84, 0.01);
  EXPECT_NEAR(x(1), 553.55, 0.01);
}

/// J(q, theta_k) = dx/dq, by automatic differentiation of the camera's x(q).
TEST_P(FixedCameraTest, JacobianIsTheDerivativeOfThePosition) {
  double worst = 0.0;
  for (int n = 0; n < atc::testing::kRandomStates; ++n) {
    const Eigen::Vector2d q = Rand(M_PI);
    Vec2<AD2> qa(AD2(q(0), 2, 0), AD2(q(1), 2, 1));
    const Vec2<AD2> x = cam_.Position(qa);
    Mat2<double> dxdq;
    dxdq.row(0) = x(0).derivatives().transpose();
    dxdq.row(1) = x(1).derivatives().transpose();
    const Mat2<double> J = ImageJacobian(q, cam_.theta_k());
    worst = std::max(worst, (J - dxdq).norm() / J.norm());
  }
  atc::testing::Report(::testing::UnitTest::GetInstance()->current_test_info()->name(), worst);
  EXPECT_LT(worst, 1e-13);
}

TEST_P(FixedCameraTest, KinematicRegressorTimesThetaIsJacobianTimesRate) {
  double worst = 0.0;
  for (int n = 0; n < atc::testing::kRandomStates; ++n) {
    const Eigen::Vector2d q = Rand(M_PI), qd = Rand(3);
    const Vec4<double> k = RandomTheta();  // linearity in theta_k, at any theta_k
    const Eigen::Vector2d a = KinematicRegressorMatrix(q, qd) * k, b = ImageJacobian(q, k) * qd;
    worst = std::max(worst, (a - b).norm() / (1.0 + b.norm()));
  }
  atc::testing::Report(::testing::UnitTest::GetInstance()->current_test_info()->name(), worst);
  EXPECT_LT(worst, 1e-13);
}

/// J' = d/dt J(q(t), k(t)) along (q', k'), by automatic differentiation in time.
TEST_P(FixedCameraTest, JacobianRateIsTheTimeDerivative) {
  double worst = 0.0;
  for (int n = 0; n < atc::testing::kRandomStates; ++n) {
    const Eigen::Vector2d q = Rand(M_PI), qd = Rand(3);
    const Vec4<double> k = RandomTheta(), kd = 100.0 * RandomTheta() / cam_.theta_k().norm();
    Vec2<AD1> qa;
    Vec4<AD1> ka;
    for (int i = 0; i < 2; ++i) qa(i) = AD1(q(i), Eigen::Matrix<double, 1, 1>(qd(i)));
    for (int i = 0; i < 4; ++i) ka(i) = AD1(k(i), Eigen::Matrix<double, 1, 1>(kd(i)));
    const Mat2<AD1> Ja = ImageJacobian(qa, ka);
    const Mat2<double> Jd = ImageJacobianRate(q, qd, k, kd);
    Mat2<double> ref;
    for (int i = 0; i < 2; ++i)
      for (int j = 0; j < 2; ++j) ref(i, j) = Ja(i, j).derivatives()(0);
    worst = std::max(worst, (Jd - ref).norm() / (1.0 + ref.norm()));
  }
  atc::testing::Report(::testing::UnitTest::GetInstance()->current_test_info()->name(), worst);
  EXPECT_LT(worst, 1e-13);
}

TEST_P(FixedCameraTest, DeterminantFormula) {
  for (int n = 0; n < 100; ++n) {
    const Eigen::Vector2d q = Rand(M_PI);
    const Vec4<double> k = RandomTheta();
    // The expanded form k2 k3 s12 c1 - k1 k4 s1 c12 (the s12 c12 terms cancel), independent of
    // the 2x2 formula JacobianDeterminant uses.
    const double s1 = std::sin(q(0)), c1 = std::cos(q(0)), s12 = std::sin(q(0) + q(1)), c12 = std::cos(q(0) + q(1));
    const double det = k(1) * k(2) * s12 * c1 - k(0) * k(3) * s1 * c12;
    const double scale = std::fabs(k(1) * k(2)) + std::fabs(k(0) * k(3));
    EXPECT_NEAR(JacobianDeterminant(q, k), det, 1e-12 * scale);
  }
  // With the true theta_k, det J = v1 v2 l1 l2 sin q2.
  const auto& c = GetParam().config;
  const Eigen::Vector2d q(0.3, 1.1);
  EXPECT_NEAR(JacobianDeterminant(q, cam_.theta_k()),
              c.camera.v1 * c.camera.v2 * c.robot.l1 * c.robot.l2 * std::sin(q(1)), 1e-8);
}

INSTANTIATE_TEST_SUITE_P(Variants, FixedCameraTest, ::testing::ValuesIn(atc::testing::PlantVariants()),
                         [](const auto& info) { return info.param.name; });

}  // namespace
}  // namespace atc::camera
