// The Lyapunov certificate of every registered controller type (experiment::Registry()),
// through the model interface: registering a law adds its cases here with no new test code.
#include "atc/lyapunov/lyapunov.h"

#include <gtest/gtest.h>

#include "../test_support.h"
#include "atc/experiment/registry.h"

namespace atc::lyapunov {
namespace {

/// Largest relative residual of the certificate's identity
///   ∂V/∂z · f + ∂V/∂t = dissipation + defect
/// over random states, with the full gradient of V by forward AD (independent of the
/// directional derivative Certify uses, which is checked against it too). Relative to the sum of
/// the magnitudes of its terms, sum_i |∂V/∂z_i f_i| + |∂V/∂t|: they cancel down to the claimed
/// rate (for a set-point law, -kd |q'|^2, small beside them), so that is the scale of rounding.
struct IdentityResiduals {
  double identity = 0.0;     ///< full gradient against the claimed rate
  double directional = 0.0;  ///< Certify's directional V' against the full gradient
};
IdentityResiduals WorstIdentityResidual(const experiment::Config& cfg, int states) {
  const std::unique_ptr<closed_loop::Model> model = experiment::MakeModel(cfg);
  atc::testing::StateSampler sampler(cfg);
  const int n = model->size();
  Eigen::VectorXd f(n), g(n + 1);
  IdentityResiduals worst;
  for (int k = 0; k < states; ++k) {
    const Eigen::VectorXd z = sampler.Draw();
    const double t = sampler.DrawTime();
    const closed_loop::CertificateSample c = model->Certify(t, z.data(), f.data());
    model->CalcLyapunovGradient(t, z.data(), g.data());
    const double lhs = g.head(n).dot(f) + g(n);
    const double rhs = c.claimed();
    const double scale = g.head(n).cwiseProduct(f).cwiseAbs().sum() + std::fabs(g(n)) + 1e-300;
    worst.identity = std::max(worst.identity, std::fabs(lhs - rhs) / scale);
    worst.directional = std::max(worst.directional, std::fabs(c.rate - lhs) / scale);
  }
  return worst;
}

class CertificateTest : public ::testing::TestWithParam<atc::testing::Variant> {};

TEST_P(CertificateTest, RateEqualsDissipationPlusDefect) {
  const IdentityResiduals worst = WorstIdentityResidual(GetParam().config, atc::testing::kRandomStates);
  atc::testing::Report("certificate identity residual, " + GetParam().name, worst.identity);
  atc::testing::Report("directional V' against the full gradient, " + GetParam().name, worst.directional);
  EXPECT_LT(worst.identity, 1e-12);
  EXPECT_LT(worst.directional, 1e-12);
}

/// V >= 0 at random states, and V = 0 at rest on a set point with exact estimates.
TEST_P(CertificateTest, VIsNonNegativeAndZeroAtTheEquilibrium) {
  const experiment::Config& cfg = GetParam().config;
  const std::unique_ptr<closed_loop::Model> model = experiment::MakeModel(cfg);
  atc::testing::StateSampler sampler(cfg);
  Eigen::VectorXd f(model->size());
  for (int n = 0; n < 200; ++n) {
    const Eigen::VectorXd z = sampler.Draw();
    EXPECT_GT(model->Certify(sampler.DrawTime(), z.data(), f.data()).V, 0.0);
  }
  // The set point x_d = x(q*) with q* elbow-down; the arm at rest there, exact estimates.
  experiment::Config sp = cfg;
  sp.trajectory.type = "setpoint";
  const model::ArmParameters& p = cfg.robot;
  const double r = 0.8 * (p.l1 + p.l2), c2 = (r * r - p.l1 * p.l1 - p.l2 * p.l2) / (2 * p.l1 * p.l2), q2 = -std::acos(c2);
  const double q1 = 0.3 - std::atan2(p.l2 * std::sin(q2), p.l1 + p.l2 * c2);
  sp.initial.q = {q1, q2};
  sp.initial.qdot = {0.0, 0.0};
  sp.initial.x_tilde = {0.0, 0.0};
  sp.initial.theta_d_hat = experiment::TrueThetaD(cfg);
  sp.initial.theta_k_hat = experiment::TrueThetaK(cfg);
  sp.trajectory.point = camera::FixedCamera(cfg.camera, p.l1, p.l2).Position<double>(sp.initial.q);
  const std::unique_ptr<closed_loop::Model> msp = experiment::MakeModel(sp);
  Eigen::VectorXd z(msp->size());
  msp->InitialState(z.data());
  EXPECT_NEAR(msp->Certify(1.0, z.data(), f.data()).V, 0.0, 1e-18);
}

INSTANTIATE_TEST_SUITE_P(Types, CertificateTest, ::testing::ValuesIn(atc::testing::ClosedLoopVariants()),
                         [](const auto& info) { return info.param.name; });

/// The same identity must fail for a law with one sign flipped (each type's testing mutations):
/// this is what shows that the identity test can fail at all.
struct Mutant {
  std::string type, mutation;
};
std::vector<Mutant> Mutants() {
  std::vector<Mutant> v;
  for (const experiment::ControllerType& t : experiment::Registry())
    for (const std::string& m : t.mutations) v.push_back({t.name, m});
  return v;
}
class CertificateMutationTest : public ::testing::TestWithParam<Mutant> {};

TEST_P(CertificateMutationTest, IdentityFailsForAWrongSign) {
  experiment::Config cfg = atc::testing::LoopVariants(GetParam().type).front().config;
  cfg.controller.mutation = GetParam().mutation;
  const double worst = WorstIdentityResidual(cfg, atc::testing::kRandomStates).identity;
  atc::testing::Report("certificate identity residual, " + GetParam().type + " with " + GetParam().mutation, worst);
  EXPECT_GT(worst, 1e-3);
}

INSTANTIATE_TEST_SUITE_P(Types, CertificateMutationTest, ::testing::ValuesIn(Mutants()),
                         [](const auto& info) { return info.param.type + "__" + info.param.mutation; });

TEST(CertificateMutationTest, EveryTypeHasAtLeastTwoMutationsAndTwoVariants) {
  for (const experiment::ControllerType& t : experiment::Registry()) {
    EXPECT_GE(t.mutations.size(), 2u) << t.name;
    EXPECT_GE(atc::testing::LoopVariants(t.name).size(), 2u) << t.name;
  }
}

/// The projected laws (controller.projection = box | ratio_wedge): their testing mutations.
std::vector<Mutant> ProjectionMutants() {
  std::vector<Mutant> v;
  for (const experiment::ControllerType& t : experiment::Registry())
    for (const std::string& m : t.projection_mutations) v.push_back({t.name, m});
  return v;
}

/// The worst (largest) defect over random states of a projected loop where the correction acts,
/// with the truth in P ⊂ Omega0 and theta_k^ in the boundary layer 0 < f <= 1 of Omega1,
/// relative to the size of its terms |theta~|_{Gamma^-1} |theta_k^'|_{Gamma^-1}.
double WorstProjectedDefect(const experiment::Config& cfg, int states) {
  const std::unique_ptr<closed_loop::Model> model = experiment::MakeModel(cfg);
  const control::ProjectionSetup p = experiment::MakeProjection(cfg);
  const camera::ThetaK truth = experiment::TrueThetaK(cfg), gamma = cfg.controller.gamma_k;
  atc::testing::StateSampler sampler(cfg);
  const closed_loop::Slice& b = atc::testing::SliceNamed(model->blocks(), "theta_k_hat");
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Eigen::VectorXd f(model->size()), g(model->stops().size());
  double worst = -HUGE_VAL;
  int active = 0;
  for (int k = 0; k < states;) {
    Eigen::VectorXd z = sampler.Draw();
    const camera::ThetaK outside = z.segment<4>(b.offset);
    const camera::ThetaK on = p.set.ProjectOnto(outside, gamma);
    if ((outside - on).norm() == 0.0) continue;
    const camera::ThetaK hat = on + (outside - on).normalized() * (p.set.width * 1.2 * u(rng));
    const double fv = p.set.F<double>(hat);
    if (!(fv > 0.0 && fv <= 1.0)) continue;
    z.segment<4>(b.offset) = hat;
    model->CalcStops(0.0, z.data(), g.data());
    if (!(g.array() > 0.0).all()) continue;
    const closed_loop::CertificateSample c = model->Certify(sampler.DrawTime(), z.data(), f.data());
    const camera::ThetaK rate = f.segment<4>(b.offset);
    const double scale = (hat - truth).cwiseQuotient(gamma.cwiseSqrt()).norm() * rate.cwiseQuotient(gamma.cwiseSqrt()).norm();
    if (c.defect != 0.0) worst = std::max(worst, c.defect / (scale + 1e-300));  // where the correction acts
    active += c.defect != 0.0;
    ++k;
  }
  EXPECT_GT(active, states / 10) << "the correction must be exercised";
  return worst;
}

class ProjectedDefectTest : public ::testing::TestWithParam<atc::testing::Variant> {};

/// The defect theta_k~^T Gamma_k^-1 (Proj - tau) of every projected variant is <= 0, so V' <= the
/// dissipation (-y^T A y for yih_wu_2020).
TEST_P(ProjectedDefectTest, DefectIsNonPositiveInOmega1) {
  const double worst = WorstProjectedDefect(GetParam().config, 500);
  atc::testing::Report("max defect / scale in the layer of Omega1, " + GetParam().name, worst);
  EXPECT_LT(worst, 0.0);
}
std::vector<atc::testing::Variant> AllProjectedVariants() {
  std::vector<atc::testing::Variant> v;
  for (const experiment::ControllerType& t : experiment::Registry())
    for (atc::testing::Variant& x : atc::testing::ProjectedVariants(t.name)) v.push_back(std::move(x));
  return v;
}
INSTANTIATE_TEST_SUITE_P(Types, ProjectedDefectTest, ::testing::ValuesIn(AllProjectedVariants()),
                         [](const auto& info) { return info.param.name; });

class ProjectionMutationTest : public ::testing::TestWithParam<Mutant> {};

/// projection_correction_sign keeps the identity exact (the defect is the actual correction's)
/// but makes the defect positive: the property test above fails for it. projection_unprojected_rate
/// (J^' in q_r'' with the unprojected theta_k^') breaks the identity itself.
TEST_P(ProjectionMutationTest, ThePropertyOrTheIdentityFails) {
  for (const atc::testing::Variant& v : atc::testing::ProjectedVariants(GetParam().type)) {
    experiment::Config cfg = v.config;
    cfg.controller.mutation = GetParam().mutation;
    const std::string what = v.name + " with " + GetParam().mutation;
    if (GetParam().mutation == "projection_correction_sign") {
      const double worst = WorstProjectedDefect(cfg, 500);
      atc::testing::Report("max defect / scale in the layer of Omega1, " + what, worst);
      EXPECT_GT(worst, 1e-3) << what;
      EXPECT_LT(WorstIdentityResidual(cfg, 200).identity, 1e-12) << what;
    } else {
      const double worst = WorstIdentityResidual(cfg, atc::testing::kRandomStates).identity;
      atc::testing::Report("certificate identity residual, " + what, worst);
      EXPECT_GT(worst, 1e-3) << what;
    }
  }
}
INSTANTIATE_TEST_SUITE_P(Types, ProjectionMutationTest, ::testing::ValuesIn(ProjectionMutants()),
                         [](const auto& info) { return info.param.type + "__" + info.param.mutation; });

/// yih_wu_2020: (26) is exactly the positive definiteness of A (25).
TEST(YihWu2020GainConditionTest, AgreesWithThePositiveDefinitenessOfA) {
  std::mt19937_64 rng(26);
  std::uniform_real_distribution<double> u(0.01, 10.0);
  int agree = 0, definite = 0;
  for (int n = 0; n < 2000; ++n) {
    control::YihWu2020Gains k;
    k.kp = u(rng);
    k.kv = u(rng) / 5.0;
    k.alpha = u(rng) * 3.0;
    k.lambda = u(rng);
    const control::YihWu2020 law(k, 9.81);
    const bool pd = law.MarginCoefficient() > 0.0;
    definite += pd;
    agree += pd == law.SatisfiesGainCondition();
  }
  EXPECT_EQ(agree, 2000);
  EXPECT_GT(definite, 200);  // both outcomes were exercised
  EXPECT_LT(definite, 1800);
  const control::YihWu2020 paper({}, 9.81);
  EXPECT_TRUE(paper.SatisfiesGainCondition());
  EXPECT_GT(paper.MarginCoefficient(), 0.0);
}

}  // namespace
}  // namespace atc::lyapunov
