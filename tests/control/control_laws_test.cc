// Identities of every registered law as a compile-time type (experiment::RegisteredLaws):
// registering a law adds its cases here with no new test code.
#include <tuple>
#include <type_traits>

#include <Eigen/Core>
#include <gtest/gtest.h>
#include <unsupported/Eigen/AutoDiff>

#include "../test_support.h"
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

/// The law's rates are what the loop integrates, and its torque is what the plant receives: the
/// loop adds nothing of its own.
TYPED_TEST(ControlLawTest, LoopIntegratesTheLawsRatesAndTorque) {
  using Law = TypeParam;
  using Loop = closed_loop::ClosedLoop<Law>;
  const experiment::Config cfg = atc::testing::LoopVariantsOf<Law>()[0].config;
  const Loop loop = experiment::MakeLoop<Law>(cfg);
  atc::testing::StateSampler sampler(cfg);
  for (int n = 0; n < 100; ++n) {
    const typename Loop::template State<double> z = sampler.Draw();
    typename Loop::template State<double> f;
    const auto c = loop.CalcDerivatives(1.0, z, f);
    EXPECT_EQ(f.template tail<Law::kStates>(), c.rates);
    EXPECT_EQ(f.template segment<2>(closed_loop::kQdot), loop.arm().Acceleration(c.trig, Eigen::Vector2d(z.template segment<2>(2)), c.tau));
  }
}

/// yih_wu_2020: (7) makes J^ q_r' = x_d' - alpha e_x, and (9) s = q' - q_r'.
TEST(YihWu2020Test, ReferenceVelocityInvertsTheEstimatedJacobian) {
  for (const atc::testing::Variant& v : atc::testing::LoopVariants(YihWu2020::kType)) {
    const auto loop = experiment::MakeLoop<YihWu2020>(v.config);
    atc::testing::StateSampler sampler(v.config);
    const double alpha = loop.law().gains().alpha;
    for (int n = 0; n < 100; ++n) {
      const closed_loop::ClosedLoop<YihWu2020>::State<double> z = sampler.Draw();
      const YihWu2020Terms<double> c = loop.CalcControl(sampler.DrawTime(), z);
      const Eigen::Vector2d target = c.desired.xdot - alpha * c.e_x;
      EXPECT_LT((c.J_hat * c.qr_dot - target).norm(), 1e-9 * (1.0 + target.norm()));
      EXPECT_LT((c.s - (z.segment<2>(2) - c.qr_dot)).norm(), 1e-12);
    }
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
