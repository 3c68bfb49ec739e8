#include "atc/closed_loop/closed_loop.h"

#include <atomic>
#include <cmath>
#include <limits>
#include <cstdlib>
#include <cstring>
#include <new>
#include <vector>

#include <gtest/gtest.h>

#include "../test_support.h"
#include "atc/experiment/registry.h"

// Every heap allocation of this test program is counted, whoever makes it.
// (GCC cannot see that these operator new/delete pair malloc with free.)
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
namespace {
std::atomic<long> g_allocations{0};
}
void* operator new(std::size_t n) {
  ++g_allocations;
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

namespace atc::closed_loop {
namespace {

// The compile-time layouts of the registered loops.
static_assert(ClosedLoop<control::YihWu2020>::kSize == 15, "q, q', x^, theta_d^, theta_k^");
static_assert(ClosedLoop<control::SlotineLiKnownKinematics>::kSize == 9, "q, q', theta_d^");
static_assert(ClosedLoop<control::YihWu2020>::kChannels == channel::kLoopSize + 3, "x^' (2) and det J^");
static_assert(kPlantStates == control::TotalSize(kPlantBlocks), "the plant's blocks cover its states");
static_assert(channel::kLoopSize == control::TotalSize(kLoopChannels), "the loop's channels");

class ModelTest : public ::testing::TestWithParam<atc::testing::Variant> {};

/// The declared blocks are contiguous, cover the state, start with the plant's q and q', and
/// the channels start with the loop's own.
TEST_P(ModelTest, DeclarationsCoverTheStateAndChannels) {
  const std::unique_ptr<Model> m = experiment::MakeModel(GetParam().config);
  int next = 0;
  for (const Slice& b : m->blocks()) {
    EXPECT_EQ(b.offset, next) << b.name;
    EXPECT_GT(b.size, 0) << b.name;
    EXPECT_GT(b.scale, 0.0) << b.name;
    next += b.size;
  }
  EXPECT_EQ(next, m->size());
  ASSERT_GE(m->blocks().size(), 2u);
  EXPECT_EQ(m->blocks()[0].name, "q");
  EXPECT_EQ(m->blocks()[1].name, "qdot");
  EXPECT_EQ(m->blocks()[1].offset, kQdot);
  next = 0;
  for (const Slice& c : m->channels()) {
    EXPECT_EQ(c.offset, next) << c.name;
    next += c.size;
  }
  EXPECT_EQ(next, m->channel_size());
  for (size_t i = 0; i < kLoopChannels.size(); ++i) EXPECT_EQ(m->channels()[i].name, kLoopChannels[i].name);
  EXPECT_EQ(m->stops().back().status, "diverged");
  EXPECT_EQ(m->type(), GetParam().config.controller.type);
}

/// The right-hand side runs millions of times: evaluating it (through the model, as the solver
/// does) must not touch the heap; nor may its Jacobian, stop functions or certificate.
TEST_P(ModelTest, EvaluationsDoNotAllocate) {
  const std::unique_ptr<Model> m = experiment::MakeModel(GetParam().config);
  atc::testing::StateSampler sampler(GetParam().config);
  const Eigen::VectorXd z = sampler.Draw();
  std::vector<double> f(m->size()), J(m->size() * m->size()), g(m->stops().size()), ch(m->channel_size()),
      grad(m->size() + 1);
  const long before = g_allocations.load();
  for (int n = 0; n < 100; ++n) m->CalcRhs(0.01 * n, z.data(), f.data());
  EXPECT_EQ(g_allocations.load() - before, 0) << "CalcRhs";
  const long b2 = g_allocations.load();
  m->CalcJacobian(0.3, z.data(), J.data());
  m->CalcStops(0.3, z.data(), g.data());
  m->CalcChannels(0.3, z.data(), ch.data());
  m->Certify(0.3, z.data(), f.data());
  m->CalcLyapunovGradient(0.3, z.data(), grad.data());
  m->CalcChannelsCertified(0.3, z.data(), ch.data(), f.data());
  m->CalcLyapunovRate(0.3, z.data(), f.data());
  m->CalcLyapunovDirectional(0.3, z.data(), f.data());
  EXPECT_EQ(g_allocations.load() - b2, 0) << "Jacobian, stops, channels, certificate";
  for (double v : f) EXPECT_TRUE(std::isfinite(v));
  // The counter works: a std::vector does allocate.
  const long probe = g_allocations.load();
  std::vector<double> heap(10);
  EXPECT_GT(g_allocations.load(), probe);
}

/// CalcRhs and CalcJacobian say whether what they wrote is finite (the solver's caller relies on
/// it to report a non-finite f as a recoverable failure): true at a drawn state, false with a NaN
/// or an infinity in any integrated state (a finite answer there would be the check not done).
TEST_P(ModelTest, RhsAndJacobianReportNonFiniteResults) {
  const std::unique_ptr<Model> m = experiment::MakeModel(GetParam().config);
  atc::testing::StateSampler sampler(GetParam().config);
  const Eigen::VectorXd z = sampler.Draw();
  const int n = m->integrated_size();
  std::vector<double> f(m->size()), J(n * n);
  ASSERT_TRUE(m->CalcRhs(0.3, z.data(), f.data()));
  ASSERT_TRUE(m->CalcJacobian(0.3, z.data(), J.data()));
  for (int i = 0; i < n; ++i)
    for (double bad : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
      Eigen::VectorXd w = z;
      w(i) = bad;
      const bool f_finite = m->CalcRhs(0.3, w.data(), f.data());
      bool all = true;
      for (int k = 0; k < n; ++k) all = all && std::isfinite(f[k]);
      EXPECT_EQ(f_finite, all) << "state " << i << " = " << bad;
      const bool j_finite = m->CalcJacobian(0.3, w.data(), J.data());
      bool jall = true;
      for (double v : J) jall = jall && std::isfinite(v);
      EXPECT_EQ(j_finite, jall) << "state " << i << " = " << bad;
    }
  // A NaN in q makes every component of f that depends on it NaN: reported, not hidden.
  Eigen::VectorXd w = z;
  w(0) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(m->CalcRhs(0.3, w.data(), f.data()));
  EXPECT_FALSE(m->CalcJacobian(0.3, w.data(), J.data()));
}

/// What the recorder computes for the verifier (CalcChannelsCertified, then CalcLyapunovRate) is
/// bit for bit what CalcChannels and Certify give: analysis::VerifyResult uses it in their place.
TEST_P(ModelTest, ChannelsCertifiedAreChannelsAndCertifyBitForBit) {
  const std::unique_ptr<Model> m = experiment::MakeModel(GetParam().config);
  atc::testing::StateSampler sampler(GetParam().config);
  const int n = m->size(), nc = m->channel_size();
  std::vector<double> f1(n), f2(n), c1(nc), c2(nc);
  for (int k = 0; k < 200; ++k) {
    const Eigen::VectorXd z = sampler.Draw();
    const double t = sampler.DrawTime();
    m->CalcChannels(t, z.data(), c1.data());
    const CertificateSample a = m->Certify(t, z.data(), f1.data());
    const CertificateSample b = m->CalcChannelsCertified(t, z.data(), c2.data(), f2.data());
    const double rate = m->CalcLyapunovRate(t, z.data(), f2.data());
    ASSERT_EQ(0, std::memcmp(c1.data(), c2.data(), sizeof(double) * nc)) << "channels at state " << k;
    ASSERT_EQ(0, std::memcmp(f1.data(), f2.data(), sizeof(double) * n)) << "f at state " << k;
    ASSERT_EQ(0, std::memcmp(&a.V, &b.V, sizeof(double)));
    const double da = a.claimed(), db = b.claimed();
    ASSERT_EQ(0, std::memcmp(&da, &db, sizeof(double)));
    ASSERT_EQ(0, std::memcmp(&a.margin_norm2, &b.margin_norm2, sizeof(double)));
    ASSERT_EQ(0, std::memcmp(&a.rate, &rate, sizeof(double)));
    EXPECT_TRUE(std::isnan(b.rate));
  }
}

/// The verifier's lower bound on its noise term (analysis/verification.h): along s o nu, with s
/// the signs of the gradient, the directional derivative is sum_i |∂V/∂z_i| nu_i up to rounding,
/// far inside the 1e-6 the verifier takes off; with other signs it is below.
TEST_P(ModelTest, DirectionalDerivativeAlongTheGradientSignsIsTheNoiseBound) {
  const std::unique_ptr<Model> m = experiment::MakeModel(GetParam().config);
  atc::testing::StateSampler sampler(GetParam().config);
  const int n = m->size();
  Eigen::VectorXd g(n + 1), nu(n), dir(n), flipped(n);
  double worst = 0.0;
  for (int k = 0; k < 200; ++k) {
    const Eigen::VectorXd z = sampler.Draw();
    const double t = sampler.DrawTime();
    for (int i = 0; i < n; ++i) nu(i) = 1e-6 * (1.0 + std::fabs(z(i)));
    m->CalcLyapunovGradient(t, z.data(), g.data());
    double eps = 0.0;
    for (int i = 0; i < n; ++i) eps += std::fabs(g(i)) * nu(i);
    for (int i = 0; i < n; ++i) dir(i) = g(i) < 0.0 ? -nu(i) : nu(i);
    const double lower = std::fabs(m->CalcLyapunovDirectional(t, z.data(), dir.data()));
    worst = std::max(worst, std::fabs(lower - eps) / (eps + 1e-300));
    EXPECT_LE(lower, eps * (1.0 + 1e-9)) << "state " << k;  // what the verifier needs (it takes off 1e-6)
    EXPECT_GE(lower, eps * (1.0 - 1e-9)) << "state " << k;
    flipped = dir;
    flipped(k % n) = -flipped(k % n);
    EXPECT_LE(std::fabs(m->CalcLyapunovDirectional(t, z.data(), flipped.data())), eps * (1.0 + 1e-9));
  }
  atc::testing::Report("max |directional - sum |dV/dz_i| nu_i| / sum, " + GetParam().name, worst);
}

/// ∂f/∂z by automatic differentiation equals central differences of f.
TEST_P(ModelTest, JacobianMatchesCentralDifferences) {
  const std::unique_ptr<Model> m = experiment::MakeModel(GetParam().config);
  atc::testing::StateSampler sampler(GetParam().config);
  const int n = m->size();
  Eigen::MatrixXd J(n, n);
  Eigen::VectorXd fp(n), fm(n);
  double worst = 0.0;
  for (int k = 0; k < 200; ++k) {
    const Eigen::VectorXd z = sampler.Draw();
    const double t = sampler.DrawTime();
    m->CalcJacobian(t, z.data(), J.data());
    for (int j = 0; j < n; ++j) {
      // Richardson extrapolation of central differences: error O(h^4).
      auto central = [&](double h) {
        Eigen::VectorXd zp = z, zm = z;
        zp(j) += h;
        zm(j) -= h;
        m->CalcRhs(t, zp.data(), fp.data());
        m->CalcRhs(t, zm.data(), fm.data());
        return Eigen::VectorXd((fp - fm) / (2 * h));
      };
      // The best of five steps: truncation (h^4) dominates above, rounding below. The smallest
      // two serve the projected laws, whose log-sum-exp boundary bends over eps / 10 = 0.2 px/rad
      // (theta_k^ is ~500 px/rad: 1e-4 of it is still 0.25 of that scale).
      double best = INFINITY;
      for (double rel : {1e-2, 1e-3, 1e-4, 1e-5, 1e-6}) {
        const double h = rel * std::max(1.0, std::fabs(z(j)));
        const Eigen::VectorXd col = (4.0 * central(h / 2) - central(h)) / 3.0;
        best = std::min(best, (J.col(j) - col).norm() / (1.0 + J.col(j).norm()));
      }
      worst = std::max(worst, best);
    }
  }
  atc::testing::Report("Jacobian vs central differences, " + GetParam().name, worst);
  EXPECT_LT(worst, 1e-7);
}

/// M q'' + C q' + G = tau with the true parameters, and q's derivative is q': the plant's
/// blocks of f, for every law.
TEST_P(ModelTest, PlantBlocksAreTheDynamics) {
  const experiment::Config& cfg = GetParam().config;
  const std::unique_ptr<Model> m = experiment::MakeModel(cfg);
  atc::testing::StateSampler sampler(cfg);
  Eigen::VectorXd f(m->size()), ch(m->channel_size());
  const Eigen::Matrix<double, 5, 1> th = experiment::TrueThetaD(cfg);
  for (int k = 0; k < 50; ++k) {
    const Eigen::VectorXd z = sampler.Draw();
    const double t = sampler.DrawTime();
    m->CalcRhs(t, z.data(), f.data());
    m->CalcChannels(t, z.data(), ch.data());
    const Eigen::Vector2d q = z.segment<2>(kQ), qd = z.segment<2>(kQdot), qdd = f.segment<2>(kQdot);
    const Eigen::Vector2d tau = ch.segment<2>(channel::kTau);
    EXPECT_EQ(Eigen::Vector2d(f.segment<2>(kQ)), qd);
    const Eigen::Vector2d lhs =
        model::InertiaMatrix(q, th) * qdd + model::CoriolisMatrix(q, qd, th) * qd + model::GravityVector(q, th, cfg.robot.g);
    EXPECT_LT((lhs - tau).norm(), 1e-9 * (1 + tau.norm()));
  }
}

INSTANTIATE_TEST_SUITE_P(Types, ModelTest, ::testing::ValuesIn(atc::testing::ClosedLoopVariants()),
                         [](const auto& info) { return info.param.name; });

/// yih_wu_2020: the paper's initial state, and the law's blocks of f are (14), (12), (13).
TEST(YihWu2020LoopTest, PaperInitialStateReproducesTheImagePosition) {
  const experiment::Config cfg;
  const std::unique_ptr<Model> m = experiment::MakeModel(cfg);
  Eigen::VectorXd z(m->size());
  m->InitialState(z.data());
  const int x_hat = m->block("x_hat")->offset;
  EXPECT_NEAR(z(x_hat), 862.84, 0.005);  // the paper prints [863, 554]
  EXPECT_NEAR(z(x_hat + 1), 553.55, 0.005);
  EXPECT_EQ(z(m->block("theta_d_hat")->offset + 3), 0.125);
}

TEST(YihWu2020LoopTest, DerivativeBlocksAreTheControlLaw) {
  const experiment::Config cfg;
  const ClosedLoop<control::YihWu2020> loop = experiment::MakeLoop<control::YihWu2020>(cfg);
  atc::testing::StateSampler sampler(cfg);
  constexpr int kXHat = 4, kThetaDHat = 6, kThetaKHat = 11;  // the layout of this law's loop
  for (int n = 0; n < 50; ++n) {
    const ClosedLoop<control::YihWu2020>::State<double> z = sampler.Draw();
    const double t = sampler.DrawTime();
    ClosedLoop<control::YihWu2020>::State<double> f;
    const control::YihWu2020Terms<double> c = loop.CalcDerivatives(t, z, f);
    const Eigen::Vector2d q = z.segment<2>(kQ), qd = z.segment<2>(kQdot);
    const Eigen::Vector2d x_tilde = loop.camera().Position(q) - z.segment<2>(kXHat);
    const Eigen::Vector2d xhd =
        camera::ImageJacobian(q, Eigen::Vector4d(z.segment<4>(kThetaKHat))) * qd + cfg.controller.lambda * x_tilde;
    EXPECT_LT((f.segment<2>(kXHat) - xhd).norm(), 1e-9 * (1 + xhd.norm()));
    const Eigen::Vector4d tkd =
        cfg.controller.gamma_k.asDiagonal() * (camera::KinematicRegressorMatrix(q, qd).transpose() * x_tilde);
    EXPECT_LT((f.segment<4>(kThetaKHat) - tkd).norm(), 1e-9 * (1 + tkd.norm()));
    const model::Vec5<double> tdd = -(cfg.controller.gamma_d.asDiagonal() * (c.Y_r.transpose() * c.s));
    EXPECT_LT((f.segment<5>(kThetaDHat) - tdd).norm(), 1e-9 * (1 + tdd.norm()));
  }
}

}  // namespace
}  // namespace atc::closed_loop
