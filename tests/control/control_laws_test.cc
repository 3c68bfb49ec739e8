// Identities of every registered law as a compile-time type (experiment::RegisteredLaws):
// registering a law adds its cases here with no new test code.
#include <algorithm>
#include <tuple>
#include <type_traits>

#include <Eigen/Core>
#include <gtest/gtest.h>
#include <unsupported/Eigen/AutoDiff>

#include "../test_support.h"
#include "atc/experiment/law_list.h"
#include "atc/experiment/registry.h"

namespace atc::control {
namespace {

using AD1 = Eigen::AutoDiffScalar<Eigen::Matrix<double, 1, 1>>;

template <class T> struct ToTypes;
template <class... L> struct ToTypes<std::tuple<L...>> {
  using type = ::testing::Types<L...>;
};
using Laws = ToTypes<experiment::RegisteredLaws>::type;

/// Whether a law's terms have a reference velocity q_r' and acceleration q_r'' (Slotine-Li
/// style laws); the transpose-Jacobian laws do not.
template <class T, class = void> struct HasReference : std::false_type {};
template <class T>
struct HasReference<T, std::void_t<decltype(std::declval<T>().qr_dot), decltype(std::declval<T>().qr_ddot)>>
    : std::true_type {};

template <class Law> class ControlLawTest : public ::testing::Test {};
// The empty third argument (gtest's default name generator) keeps clang's
// -Wgnu-zero-variadic-macro-arguments quiet; ctest names the tests by their C++ type.
TYPED_TEST_SUITE(ControlLawTest, Laws, );

/// q_r'' is the exact time derivative of q_r' along the closed loop: d/dt q_r'(t, z(t)) with
/// z' = f(t, z), by forward automatic differentiation in the direction (f, 1). For yih_wu_2020
/// that is (8) = d/dt (7), with J^' including the theta_k^' term.
TYPED_TEST(ControlLawTest, ReferenceAccelerationIsTheTimeDerivativeOfReferenceVelocity) {
  using Law = TypeParam;
  using Loop = closed_loop::ClosedLoop<Law>;
  if constexpr (!HasReference<typename Law::template Terms<double>>::value) {
    GTEST_SKIP() << Law::kType << " has no reference velocity";
  } else {
    for (const atc::testing::Variant& v : atc::testing::LoopVariantsOf<Law>()) {
      const Loop loop = experiment::MakeLoop<Law>(v.config);
      atc::testing::StateSampler sampler(v.config);
      double worst = 0.0;
      for (int n = 0; n < atc::testing::kRandomStates; ++n) {
        const typename Loop::template State<double> z = sampler.Draw();
        const double t = sampler.DrawTime();
        typename Loop::template State<double> f;
        const auto c = loop.CalcDerivatives(t, z, f);
        typename Loop::template State<AD1> za;
        for (int i = 0; i < z.size(); ++i) za(i) = AD1(z(i), Eigen::Matrix<double, 1, 1>(f(i)));
        const auto ca = loop.CalcControl(AD1(t, Eigen::Matrix<double, 1, 1>(1.0)), za);
        const Eigen::Vector2d dqr(ca.qr_dot(0).derivatives()(0), ca.qr_dot(1).derivatives()(0));
        worst = std::max(worst, (dqr - c.qr_ddot).norm() / (1.0 + c.qr_ddot.norm()));
      }
      atc::testing::Report("q_r'' against d/dt q_r', " + v.name, worst);
      EXPECT_LT(worst, 1e-9) << v.name;
    }
  }
}

/// The loop integrates the law's rates and drives the plant with the law's torque, the law seeing
/// what the ideal sensors measure at (t, z), and adds nothing of its own. Everything is computed
/// here from the state alone: the measurement (q, q' from the encoders, x = x(q) from the camera,
/// x' = J(q, theta_k) q'), the desired sample at t, the law's Calc on them; then f's q block is
/// q', its own block the law's rates, and its q'' block satisfies the dynamics (1) written with
/// the regressor, Y(q, q', q', q'') theta_d = M q'' + C q' + G = tau, independent of the plant's
/// Acceleration (which inverts M).
TYPED_TEST(ControlLawTest, LoopIntegratesTheLawsRatesAndTorque) {
  using Law = TypeParam;
  using Loop = closed_loop::ClosedLoop<Law>;
  for (const atc::testing::Variant& v : atc::testing::LoopVariantsOf<Law>()) {
    const Loop loop = experiment::MakeLoop<Law>(v.config);
    const camera::FixedCamera cam(v.config.camera, v.config.robot.l1, v.config.robot.l2);
    const DesiredTrajectory trajectory = experiment::MakeTrajectory(v.config.trajectory);
    const model::ThetaD theta_d = experiment::TrueThetaD(v.config);
    const camera::ThetaK theta_k = experiment::TrueThetaK(v.config);
    atc::testing::StateSampler sampler(v.config);
    double worst_rates = 0.0, worst_dynamics = 0.0;
    for (int n = 0; n < 100; ++n) {
      const typename Loop::template State<double> z = sampler.Draw();
      const double t = sampler.DrawTime();
      typename Loop::template State<double> f;
      loop.CalcDerivatives(t, z, f);
      const Eigen::Vector2d q = z.template segment<2>(closed_loop::kQ), qd = z.template segment<2>(closed_loop::kQdot);
      Measurement<double> m;
      m.trig = model::JointTrig<double>::From(q);
      m.qd = qd;
      m.x = cam.Position<double>(q);
      m.xdot = camera::ImageJacobian(q, theta_k) * qd;  // read only by a law that declares kNeedsImageVelocity
      const Eigen::Matrix<double, Law::kStates, 1> own = z.template tail<Law::kStates>();
      const auto c = loop.law().Calc(m, own, trajectory.Evaluate<double>(t));
      EXPECT_EQ(Eigen::Vector2d(f.template segment<2>(closed_loop::kQ)), qd) << v.name;
      worst_rates = std::max(worst_rates, (f.template tail<Law::kStates>() - c.rates).norm() / (1.0 + c.rates.norm()));
      const Eigen::Vector2d qdd = f.template segment<2>(closed_loop::kQdot);
      const Eigen::Vector2d applied = model::DynamicRegressor(m.trig, qd, qd, qdd, v.config.robot.g) * theta_d;
      worst_dynamics = std::max(worst_dynamics, (applied - c.tau).norm() / (1.0 + c.tau.norm()));
    }
    atc::testing::Report("f's own block against the law's rates, " + v.name, worst_rates);
    atc::testing::Report("M q'' + C q' + G against the law's tau, " + v.name, worst_dynamics);
    EXPECT_LT(worst_rates, 1e-12) << v.name;
    EXPECT_LT(worst_dynamics, 1e-9) << v.name;
  }
}

/// yih_wu_2020: (7) makes J^ q_r' = x_d' - alpha e_x, and with (9) s = q' - q_r' that is
/// J^ s = J^ q' - x_d' + alpha e_x; J^ = J(q, theta_k^) and e_x = x^ - x_d are computed here from
/// the state and the trajectory, not taken from the law's terms.
TEST(YihWu2020Test, ReferenceVelocityInvertsTheEstimatedJacobian) {
  constexpr int kXHat = closed_loop::kPlantStates + YihWu2020::kXHatAt;
  constexpr int kThetaKHat = closed_loop::kPlantStates + YihWu2020::kThetaKAt;
  for (const atc::testing::Variant& v : atc::testing::LoopVariants(YihWu2020::kType)) {
    const auto loop = experiment::MakeLoop<YihWu2020>(v.config);
    const DesiredTrajectory trajectory = experiment::MakeTrajectory(v.config.trajectory);
    atc::testing::StateSampler sampler(v.config);
    const double alpha = v.config.controller.alpha;
    double worst_qr = 0.0, worst_s = 0.0;
    for (int n = 0; n < 100; ++n) {
      const closed_loop::ClosedLoop<YihWu2020>::State<double> z = sampler.Draw();
      const double t = sampler.DrawTime();
      const YihWu2020Terms<double> c = loop.CalcControl(t, z);
      const Eigen::Vector2d q = z.segment<2>(closed_loop::kQ), qd = z.segment<2>(closed_loop::kQdot);
      const DesiredSample<double> d = trajectory.Evaluate<double>(t);
      const Eigen::Matrix2d J_hat = camera::ImageJacobian(q, Eigen::Vector4d(z.segment<4>(kThetaKHat)));
      const Eigen::Vector2d e_x = z.segment<2>(kXHat) - d.x;
      const Eigen::Vector2d target = d.xdot - alpha * e_x;                      // (7)
      const Eigen::Vector2d slide = J_hat * qd - d.xdot + alpha * e_x;          // (7) and (9)
      worst_qr = std::max(worst_qr, (J_hat * c.qr_dot - target).norm() / (1.0 + target.norm()));
      worst_s = std::max(worst_s, (J_hat * c.s - slide).norm() / (1.0 + slide.norm()));
    }
    atc::testing::Report("J^ q_r' against x_d' - alpha e_x, " + v.name, worst_qr);
    atc::testing::Report("J^ s against J^ q' - x_d' + alpha e_x, " + v.name, worst_s);
    EXPECT_LT(worst_qr, 1e-9) << v.name;
    EXPECT_LT(worst_s, 1e-9) << v.name;
  }
}

/// slotine_li_known_kinematics: J s = Δx' + alpha Δx with the exact J (the step of its V').
TEST(SlotineLiTest, SlidingVariableMapsToTheTaskSpaceErrors) {
  for (const atc::testing::Variant& v : atc::testing::LoopVariants(SlotineLiKnownKinematics::kType)) {
    const auto loop = experiment::MakeLoop<SlotineLiKnownKinematics>(v.config);
    atc::testing::StateSampler sampler(v.config);
    const double alpha = loop.law().gains().alpha;
    for (int n = 0; n < 100; ++n) {
      const closed_loop::ClosedLoop<SlotineLiKnownKinematics>::State<double> z = sampler.Draw();
      const SlotineLiTerms<double> c = loop.CalcControl(sampler.DrawTime(), z);
      const Eigen::Vector2d rhs = c.dxdot + alpha * c.dx;
      EXPECT_LT((c.J * c.s - rhs).norm(), 1e-9 * (1.0 + rhs.norm()));
      EXPECT_LT((c.xdot - camera::ImageJacobian(Eigen::Vector2d(z.segment<2>(0)), experiment::TrueThetaK(v.config)) *
                              Eigen::Vector2d(z.segment<2>(2))).norm(), 1e-9 * (1.0 + c.xdot.norm()));
    }
  }
}

}  // namespace
}  // namespace atc::control
