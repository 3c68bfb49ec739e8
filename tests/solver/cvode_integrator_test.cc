#include "atc/solver/cvode_integrator.h"

#include <cmath>

#include <gtest/gtest.h>

namespace atc::solver {
namespace {

/// A stiff linear test problem with a known solution:
///   y0' = -y0,  y1' = -1000 (y1 - cos t) - sin t   (y1 -> cos t after a fast transient)
/// and a root where y0 crosses 0.5 going down.
class TestSystem final : public OdeSystem {
 public:
  int size() const override { return 2; }
  int CalcRhs(double t, const double* y, double* f) noexcept override {
    ++calls;
    if (fail_always) return -1;
    if (fail_once_at >= 0 && t > fail_once_at && !failed) {
      failed = true;
      return 1;  // recoverable: CVODE retries with a smaller step
    }
    f[0] = -y[0];
    f[1] = -1000.0 * (y[1] - std::cos(t)) - std::sin(t);
    return 0;
  }
  int root_count() const override { return roots ? 1 : 0; }
  int CalcRoots(double, const double* y, double* g) noexcept override {
    g[0] = y[0] - 0.5;
    return 0;
  }
  int root_direction(int) const override { return -1; }

  bool roots = false;
  bool fail_always = false;
  double fail_once_at = -1.0;
  bool failed = false;
  long calls = 0;
};

TEST(CvodeIntegratorTest, BdfMeetsTheTolerance) {
  TestSystem sys;
  SolverOptions o;
  o.rtol = 1e-8;
  o.atol = {1e-10};
  CvodeIntegrator cv(sys, o);
  double y[2] = {1.0, 0.0};
  cv.Reset(0.0, y, o);
  const AdvanceResult r = cv.AdvanceTo(2.0, y);
  ASSERT_EQ(r.kind, AdvanceResult::Kind::kReached);
  EXPECT_DOUBLE_EQ(r.t, 2.0);
  EXPECT_NEAR(y[0], std::exp(-2.0), 1e-7);
  EXPECT_NEAR(y[1], std::cos(2.0), 1e-7);
  const SolverStats s = cv.stats();
  EXPECT_GT(s.steps, 0);
  EXPECT_GT(s.rhs_evals, 0);
  EXPECT_GT(s.jac_evals, 0);  // Newton with the dense linear solver
  EXPECT_EQ(sys.calls, s.rhs_evals + s.lin_rhs_evals);
}

TEST(CvodeIntegratorTest, AdamsWorksAndPerComponentToleranceIsAccepted) {
  TestSystem sys;
  SolverOptions o;
  o.method = Method::kAdams;
  o.atol = {1e-10, 1e-12};
  CvodeIntegrator cv(sys, o);
  double y[2] = {1.0, 1.0};
  cv.Reset(0.0, y, o);
  ASSERT_EQ(cv.AdvanceTo(1.0, y).kind, AdvanceResult::Kind::kReached);
  EXPECT_NEAR(y[0], std::exp(-1.0), 1e-6);
  o.atol = {1e-10, 1e-10, 1e-10};
  EXPECT_THROW(cv.Reset(0.0, y, o), std::invalid_argument);
}

TEST(CvodeIntegratorTest, ReuseGivesIdenticalResults) {
  TestSystem sys;
  SolverOptions o;
  CvodeIntegrator cv(sys, o);
  double a[2] = {1.0, 0.0}, b[2] = {1.0, 0.0};
  cv.Reset(0.0, a, o);
  cv.AdvanceTo(3.0, a);
  const SolverStats first = cv.stats();
  cv.Reset(0.0, b, o);  // CVodeReInit
  cv.AdvanceTo(3.0, b);
  EXPECT_EQ(a[0], b[0]);
  EXPECT_EQ(a[1], b[1]);
  EXPECT_EQ(first.steps, cv.stats().steps);
}

TEST(CvodeIntegratorTest, FindsRoots) {
  TestSystem sys;
  sys.roots = true;
  SolverOptions o;
  CvodeIntegrator cv(sys, o);
  double y[2] = {1.0, 0.0};
  cv.Reset(0.0, y, o);
  const AdvanceResult r = cv.AdvanceTo(5.0, y);
  ASSERT_EQ(r.kind, AdvanceResult::Kind::kRoot);
  EXPECT_NEAR(r.t, std::log(2.0), 1e-6);
  ASSERT_EQ(r.roots.size(), 1u);
  EXPECT_EQ(r.roots[0], -1);
}

TEST(CvodeIntegratorTest, StepBudgetIsForTheWholeRun) {
  TestSystem sys;
  SolverOptions o;
  o.max_total_steps = 50;
  CvodeIntegrator cv(sys, o);
  double y[2] = {1.0, 0.0};
  cv.Reset(0.0, y, o);
  AdvanceResult r;
  for (int k = 1; k <= 1000 && r.kind == AdvanceResult::Kind::kReached; ++k) r = cv.AdvanceTo(0.01 * k, y);
  ASSERT_EQ(r.kind, AdvanceResult::Kind::kFailure);
  EXPECT_EQ(r.flag_name, "CV_TOO_MUCH_WORK");
  EXPECT_LE(cv.stats().steps, 50);
}

TEST(CvodeIntegratorTest, RecoversFromARecoverableRhsFailure) {
  TestSystem sys;
  sys.fail_once_at = 0.5;
  SolverOptions o;
  CvodeIntegrator cv(sys, o);
  double y[2] = {1.0, 0.0};
  cv.Reset(0.0, y, o);
  ASSERT_EQ(cv.AdvanceTo(1.0, y).kind, AdvanceResult::Kind::kReached);
  EXPECT_TRUE(sys.failed);
  EXPECT_NEAR(y[0], std::exp(-1.0), 1e-6);
}

TEST(CvodeIntegratorTest, ReportsAnUnrecoverableRhsFailureByName) {
  TestSystem sys;
  SolverOptions o;
  CvodeIntegrator cv(sys, o);
  double y[2] = {1.0, 0.0};
  cv.Reset(0.0, y, o);
  sys.fail_always = true;
  const AdvanceResult r = cv.AdvanceTo(1.0, y);
  ASSERT_EQ(r.kind, AdvanceResult::Kind::kFailure);
  EXPECT_EQ(r.flag_name, "CV_RHSFUNC_FAIL");
  EXPECT_FALSE(r.message.empty());
}

TEST(CvodeIntegratorTest, ReportsTheLibraryVersion) { EXPECT_EQ(CvodeIntegrator::SundialsVersion().substr(0, 2), "6."); }

}  // namespace
}  // namespace atc::solver
