#include "atc/closed_loop/closed_loop.h"

#include <atomic>
#include <cstdlib>
#include <new>
#include <vector>
#include <cmath>

#include <gtest/gtest.h>

#include "../test_support.h"
#include "atc/experiment/simulation.h"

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

TEST(StateLayoutTest, BlocksAreContiguousAndCoverTheState) {
  int next = 0;
  for (int b = 0; b < StateLayout::kBlocks; ++b) {
    EXPECT_EQ(StateLayout::kBlockStart[b], next);
    next += StateLayout::kBlockSize[b];
  }
  EXPECT_EQ(next, StateLayout::kSize);
  EXPECT_EQ(StateLayout::kSize, 15);
}

TEST(ClosedLoopTest, PaperInitialStateReproducesTheImagePosition) {
  const experiment::Config cfg;
  const ClosedLoop loop = experiment::MakeClosedLoop(cfg);
  const State<double> z = experiment::MakeInitialState(loop, cfg);
  EXPECT_NEAR(z(StateLayout::kXHat), 862.84, 0.005);     // the paper prints [863, 554]
  EXPECT_NEAR(z(StateLayout::kXHat + 1), 553.55, 0.005);
  EXPECT_EQ(z.segment<5>(StateLayout::kThetaDHat)(3), 0.125);
}

/// The right-hand side runs millions of times: evaluating it must not touch the heap.
TEST(ClosedLoopTest, DerivativesDoNotAllocate) {
  for (const auto& v : atc::testing::ClosedLoopVariants()) {
    const ClosedLoop loop = experiment::MakeClosedLoop(v.config);
    atc::testing::StateSampler sampler(loop);
    const State<double> z = sampler.Draw();
    State<double> f;
    const long before = g_allocations.load();
    for (int n = 0; n < 100; ++n) loop.CalcDerivatives(0.01 * n, z, f);
    EXPECT_EQ(g_allocations.load() - before, 0) << v.name;
    EXPECT_TRUE(f.allFinite()) << v.name;
    // The counter works: a std::vector does allocate.
    const long probe = g_allocations.load();
    std::vector<double> heap(10);
    EXPECT_GT(g_allocations.load(), probe);
  }
}

/// The blocks of f are the paper's equations (14), (12), (13) and q' = q'.
TEST(ClosedLoopTest, DerivativeBlocksAreTheControlLaw) {
  const experiment::Config cfg;
  const ClosedLoop loop = experiment::MakeClosedLoop(cfg);
  atc::testing::StateSampler sampler(loop);
  for (int n = 0; n < 50; ++n) {
    const State<double> z = sampler.Draw();
    const double t = sampler.DrawTime();
    State<double> f;
    const control::ControlTerms<double> c = loop.CalcDerivatives(t, z, f);
    EXPECT_EQ(f.segment<2>(StateLayout::kQ), z.segment<2>(StateLayout::kQdot));
    const Eigen::Vector2d q = z.segment<2>(StateLayout::kQ), qd = z.segment<2>(StateLayout::kQdot);
    const Eigen::Vector2d x_tilde = loop.camera().Position(q) - z.segment<2>(StateLayout::kXHat);
    const Eigen::Vector2d xhd = camera::ImageJacobian(q, Eigen::Vector4d(z.segment<4>(StateLayout::kThetaKHat))) * qd +
                                cfg.controller.lambda * x_tilde;
    EXPECT_LT((f.segment<2>(StateLayout::kXHat) - xhd).norm(), 1e-9 * (1 + xhd.norm()));
    const Eigen::Vector4d tkd = cfg.controller.gamma_k.asDiagonal() *
                                (camera::KinematicRegressorMatrix(q, qd).transpose() * x_tilde);
    EXPECT_LT((f.segment<4>(StateLayout::kThetaKHat) - tkd).norm(), 1e-9 * (1 + tkd.norm()));
    const model::Vec5<double> tdd = -(cfg.controller.gamma_d.asDiagonal() * (c.Y_r.transpose() * c.s));
    EXPECT_LT((f.segment<5>(StateLayout::kThetaDHat) - tdd).norm(), 1e-9 * (1 + tdd.norm()));
    // M q'' + C q' + G = tau with the true parameters.
    const Eigen::Vector2d qdd = f.segment<2>(StateLayout::kQdot);
    const auto& th = loop.arm().theta_d();
    const Eigen::Vector2d lhs = model::InertiaMatrix(q, th) * qdd + model::CoriolisMatrix(q, qd, th) * qd +
                                model::GravityVector(q, th, cfg.robot.g);
    EXPECT_LT((lhs - c.tau).norm(), 1e-9 * (1 + c.tau.norm()));
  }
}

/// ∂f/∂z by automatic differentiation equals central differences of f (step 1e-6 relative).
TEST(ClosedLoopTest, JacobianMatchesCentralDifferences) {
  for (const auto& v : atc::testing::ClosedLoopVariants()) {
    const ClosedLoop loop = experiment::MakeClosedLoop(v.config);
    atc::testing::StateSampler sampler(loop);
    double worst = 0.0;
    for (int n = 0; n < 200; ++n) {
      const State<double> z = sampler.Draw();
      const double t = sampler.DrawTime();
      const auto J = loop.Jacobian(t, z);
      for (int j = 0; j < StateLayout::kSize; ++j) {
        // Richardson extrapolation of central differences: error O(h^4).
        auto central = [&](double h) {
          State<double> zp = z, zm = z;
          zp(j) += h;
          zm(j) -= h;
          return State<double>((loop.Derivatives(t, zp) - loop.Derivatives(t, zm)) / (2 * h));
        };
        // The best of three steps: truncation (h^4) dominates above, rounding below.
        double best = INFINITY;
        for (double rel : {1e-2, 1e-3, 1e-4}) {
          const double h = rel * std::max(1.0, std::fabs(z(j)));
          const State<double> col = (4.0 * central(h / 2) - central(h)) / 3.0;
          best = std::min(best, (J.col(j) - col).norm() / (1.0 + J.col(j).norm()));
        }
        worst = std::max(worst, best);
      }
    }
    atc::testing::Report("Jacobian vs central differences, " + v.name, worst);
    EXPECT_LT(worst, 1e-7) << v.name;
  }
}

}  // namespace
}  // namespace atc::closed_loop
