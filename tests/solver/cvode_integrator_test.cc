#include "atc/solver/cvode_integrator.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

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

/// A stiff, fully coupled 15-state linear problem (the closed loop's size, so that the fixed-size
/// LU solver is used): y' = A (y - g(t)) + g'(t), g_i(t) = cos(t + i), exact solution y = g.
/// A = -(B B^T + diag(1 .. 1e4)) + 3 (e_0 e_14^T - e_14 e_0^T) is non-symmetric with eigenvalues
/// from about -1 to -1e4: the Newton matrix needs a full LU.
class CoupledSystem final : public OdeSystem {
 public:
  static constexpr int kN = 15;
  CoupledSystem() {
    for (int i = 0; i < kN; ++i)
      for (int j = 0; j < kN; ++j) B[i][j] = std::sin(1.0 + i * kN + j);
    for (int i = 0; i < kN; ++i)
      for (int j = 0; j < kN; ++j) {
        double s = 0.0;
        for (int k = 0; k < kN; ++k) s += B[i][k] * B[j][k];
        A[i][j] = -s - (i == j ? std::pow(1e4, i / (kN - 1.0)) : 0.0);
      }
    A[0][kN - 1] += 3.0;
    A[kN - 1][0] -= 3.0;
  }
  int size() const override { return kN; }
  int CalcRhs(double t, const double* y, double* f) noexcept override {
    for (int i = 0; i < kN; ++i) {
      f[i] = -std::sin(t + i);
      for (int j = 0; j < kN; ++j) f[i] += A[i][j] * (y[j] - std::cos(t + j));
    }
    return 0;
  }
  bool has_jacobian() const override { return true; }
  int CalcJacobian(double, const double*, const double*, double* J) noexcept override {
    for (int i = 0; i < kN; ++i)
      for (int j = 0; j < kN; ++j) J[j * kN + i] = A[i][j];  // column-major
    return 0;
  }
  double A[kN][kN], B[kN][kN];
};

/// Both linear solvers (the fixed-size LU and SUNDIALS' dense LU) meet the tolerance on the
/// same problem, with the same amount of work give or take rounding.
/// A system larger than the compile-time LU serves is refused, never solved with another solver.
struct LargeSystem final : OdeSystem {
  int size() const override { return kMaxFixedSize + 1; }
  int CalcRhs(double, const double* y, double* ydot) noexcept override {
    for (int i = 0; i < size(); ++i) ydot[i] = -y[i];
    return 0;
  }
};
TEST(CvodeIntegratorTest, FixedLinearSolverRefusesASystemItDoesNotServe) {
  LargeSystem sys;
  SolverOptions o;
  o.linear_solver = LinearSolver::kFixed;
  CvodeIntegrator cv(sys, o);
  std::vector<double> y(sys.size(), 1.0);
  EXPECT_THROW(cv.Reset(0.0, y.data(), o), std::invalid_argument);
  o.linear_solver = LinearSolver::kDense;
  CvodeIntegrator dense(sys, o);
  dense.Reset(0.0, y.data(), o);
  EXPECT_EQ(dense.linear_solver_name(), "SUNDIALS dense LU");
}

TEST(CvodeIntegratorTest, FixedAndDenseLinearSolversAgree) {
  CoupledSystem sys;
  SolverStats stats[2];
  double y_end[2][CoupledSystem::kN];
  for (int which = 0; which < 2; ++which) {
    SolverOptions o;
    o.rtol = 1e-9;
    o.atol = {1e-11};
    o.linear_solver = which == 0 ? LinearSolver::kFixed : LinearSolver::kDense;
    CvodeIntegrator cv(sys, o);
    double y[CoupledSystem::kN];
    for (int i = 0; i < CoupledSystem::kN; ++i) y[i] = std::cos(i);
    cv.Reset(0.0, y, o);
    // The solver that ran is the one asked for: no silent fallback to the dense one.
    const std::string n = std::to_string(CoupledSystem::kN);
    EXPECT_EQ(cv.linear_solver_name(), which == 0 ? "fixed LU " + n + "x" + n : "SUNDIALS dense LU");
    ASSERT_EQ(cv.AdvanceTo(3.0, y).kind, AdvanceResult::Kind::kReached);
    for (int i = 0; i < CoupledSystem::kN; ++i) {
      EXPECT_NEAR(y[i], std::cos(3.0 + i), 1e-7) << i;
      y_end[which][i] = y[i];
    }
    stats[which] = cv.stats();
  }
  EXPECT_GT(stats[0].jac_evals, 0);
  EXPECT_NEAR(static_cast<double>(stats[0].steps), static_cast<double>(stats[1].steps), 0.05 * stats[1].steps);
  EXPECT_EQ(stats[0].nonlin_conv_fails, stats[1].nonlin_conv_fails);
  for (int i = 0; i < CoupledSystem::kN; ++i) EXPECT_NEAR(y_end[0][i], y_end[1][i], 1e-8);
}

/// The tuning knobs reach CVODE: a Jacobian every step costs more Jacobians, and stability
/// limit detection and a tighter Newton test still meet the tolerance.
TEST(CvodeIntegratorTest, TuningKnobsAreApplied) {
  CoupledSystem sys;
  auto solve = [&](const SolverOptions& o) {
    CvodeIntegrator cv(sys, o);
    double y[CoupledSystem::kN];
    for (int i = 0; i < CoupledSystem::kN; ++i) y[i] = std::cos(i);
    cv.Reset(0.0, y, o);
    EXPECT_EQ(cv.AdvanceTo(3.0, y).kind, AdvanceResult::Kind::kReached);
    for (int i = 0; i < CoupledSystem::kN; ++i) EXPECT_NEAR(y[i], std::cos(3.0 + i), 1e-6) << i;
    return cv.stats();
  };
  SolverOptions base;
  base.rtol = 1e-8;
  base.atol = {1e-10};
  const SolverStats defaults = solve(base);
  SolverOptions every = base;
  every.jac_eval_frequency = 1;
  every.lsetup_frequency = 1;
  EXPECT_GT(solve(every).jac_evals, 2 * defaults.jac_evals);
  SolverOptions tuned = base;
  tuned.stab_lim_det = true;
  tuned.nonlin_conv_coef = 0.01;
  tuned.max_nonlin_iters = 5;
  tuned.max_order = 3;
  EXPECT_GT(solve(tuned).nonlin_iters, defaults.nonlin_iters);
}


/// A linear problem with parameters p = [a, b, c, y0(0)] and known sensitivities:
///   y0' = -a y0,  y1' = -b (y1 - c)   =>  y0 = y00 e^{-a t},  y1 = c + (y10 - c) e^{-b t}
/// and quadratures Q0 = int y0^2 dt, Q1 = int y1 dt. Root functions (optional): sin(w t), to
/// force restarts at roots, where the solver's internal time is past the root.
class ParamSystem final : public OdeSystem {
 public:
  double a = 0.7, b = 50.0, c = 2.0;
  int size() const override { return 2; }
  int CalcRhs(double, const double* y, double* f) noexcept override {
    f[0] = -a * y[0];
    f[1] = -b * (y[1] - c);
    return 0;
  }
  bool has_jacobian() const override { return true; }
  int CalcJacobian(double, const double*, const double*, double* J) noexcept override {
    J[0] = -a;
    J[1] = 0.0;
    J[2] = 0.0;
    J[3] = -b;
    return 0;
  }
  // (S): (df/dz) s_i + df/dp_i; p = [a, b, c, y0(0)] (y0(0) enters only s(0)).
  int CalcSensitivityRhs(double, const double* y, const double*, int ns, const double* const* s,
                         double* const* sdot) noexcept override {
    for (int i = 0; i < ns; ++i) {
      sdot[i][0] = -a * s[i][0] + (i == 0 ? -y[0] : 0.0);
      sdot[i][1] = -b * s[i][1] + (i == 1 ? -(y[1] - c) : 0.0) + (i == 2 ? b : 0.0);
    }
    ++sens_calls;
    return 0;
  }
  int quadrature_count() const override { return 2; }
  int CalcQuadratureRhs(double, const double* y, double* q) noexcept override {
    q[0] = y[0] * y[0];
    q[1] = y[1];
    return 0;
  }
  int CalcQuadratureSensitivityRhs(double, const double* y, int ns, const double* const* s, const double*,
                                   double* const* qs) noexcept override {
    for (int i = 0; i < ns; ++i) {
      qs[i][0] = 2.0 * y[0] * s[i][0];
      qs[i][1] = s[i][1];
    }
    return 0;
  }
  int root_count() const override { return omega > 0.0 ? 1 : 0; }
  int CalcRoots(double t, const double*, double* g) noexcept override {
    g[0] = std::sin(omega * t);
    return 0;
  }
  double omega = 0.0;
  long sens_calls = 0;
};

struct Exact {
  double y[2], s[4][2], q[2], qs[4][2];
};
Exact ExactParamSolution(const ParamSystem& p, double y00, double y10, double T) {
  const double a = p.a, b = p.b, c = p.c, ea = std::exp(-a * T), eb = std::exp(-b * T), e2a = ea * ea;
  Exact e{};
  e.y[0] = y00 * ea;
  e.y[1] = c + (y10 - c) * eb;
  e.s[0][0] = -T * y00 * ea;            // d/da
  e.s[1][1] = -(y10 - c) * T * eb;      // d/db
  e.s[2][1] = 1.0 - eb;                 // d/dc
  e.s[3][0] = ea;                       // d/dy00
  e.q[0] = y00 * y00 * (1.0 - e2a) / (2.0 * a);
  e.q[1] = c * T + (y10 - c) * (1.0 - eb) / b;
  e.qs[0][0] = y00 * y00 * (T * e2a / a - (1.0 - e2a) / (2.0 * a * a));
  e.qs[1][1] = (y10 - c) * (T * eb * b - (1.0 - eb)) / (b * b);
  e.qs[2][1] = T - (1.0 - eb) / b;
  e.qs[3][0] = y00 * (1.0 - e2a) / a;
  return e;
}

/// Runs ParamSystem to T with sensitivities and quadratures on, restarting at every root.
struct SensRun {
  double y[2], s[8], q[2], qs[8];
  long restarts = 0;
  SolverStats stats;
  SensitivityStats sens;
};
SensRun RunParamSystem(ParamSystem& sys, const SensitivityOptions& so, double rtol, double T) {
  SolverOptions o;
  o.rtol = rtol;
  o.atol = {rtol * 1e-2};
  CvodeIntegrator cv(sys, o);
  SensRun out{};
  double y[2] = {1.5, 0.3};
  double s0[8] = {0, 0, 0, 0, 0, 0, 1, 0};  // s(0) = e_0 for y0(0), zero for the rest
  double q0[2] = {0, 0};
  cv.Reset(0.0, y, o);
  cv.StartQuadratures(q0, {rtol * 1e-2});
  cv.StartSensitivities(4, s0, nullptr, so);
  for (;;) {
    const AdvanceResult r = cv.AdvanceTo(T, y);
    if (r.kind == AdvanceResult::Kind::kRoot) {
      cv.Restart(r.t, y);  // the re-inits from values interpolated at the root
      ++out.restarts;
      continue;
    }
    EXPECT_EQ(r.kind, AdvanceResult::Kind::kReached) << r.message;
    break;
  }
  std::copy(y, y + 2, out.y);
  EXPECT_TRUE(cv.InterpolateSensitivities(T, out.s));
  EXPECT_TRUE(cv.InterpolateQuadratures(T, out.q));
  EXPECT_TRUE(cv.InterpolateQuadratureSensitivities(T, out.qs));
  out.stats = cv.stats();
  out.sens = cv.sensitivity_stats();
  return out;
}

double MaxSensitivityError(const SensRun& r, const Exact& e) {
  double m = 0.0;
  for (int i = 0; i < 4; ++i)
    for (int k = 0; k < 2; ++k) {
      m = std::max(m, std::fabs(r.s[2 * i + k] - e.s[i][k]) / (1.0 + std::fabs(e.s[i][k])));
      m = std::max(m, std::fabs(r.qs[2 * i + k] - e.qs[i][k]) / (1.0 + std::fabs(e.qs[i][k])));
    }
  for (int k = 0; k < 2; ++k) m = std::max(m, std::fabs(r.q[k] - e.q[k]) / (1.0 + std::fabs(e.q[k])));
  return m;
}

TEST(CvodeIntegratorSensitivityTest, ForwardSensitivitiesAndQuadraturesMatchTheExactSolution) {
  for (const SensitivityCorrector corrector : {SensitivityCorrector::kStaggered, SensitivityCorrector::kSimultaneous}) {
    ParamSystem sys;
    SensitivityOptions so;
    so.corrector = corrector;
    so.pbar = {sys.a, sys.b, sys.c, 1.5};
    const SensRun r = RunParamSystem(sys, so, 1e-10, 2.0);
    const Exact e = ExactParamSolution(sys, 1.5, 0.3, 2.0);
    EXPECT_LT(MaxSensitivityError(r, e), 1e-8) << static_cast<int>(corrector);
    EXPECT_GT(sys.sens_calls, 0);
    EXPECT_GT(r.sens.sens_rhs_evals, 0);
    EXPECT_GT(r.sens.quad_rhs_evals, 0);
    EXPECT_GT(r.sens.quad_sens_rhs_evals, 0);
  }
}

/// At a root the solver's internal time is past it: restarting without the sensitivity and
/// quadrature re-inits (the TESTING ONLY state-only restart) counts [t*, t_n] twice. With the
/// re-inits, 200 restarts leave the results at the exact solution; without, they are far off.
TEST(CvodeIntegratorSensitivityTest, RestartsAtRootsReinitializeSensitivitiesAndQuadratures) {
  ParamSystem sys;
  sys.omega = 100.0 * M_PI;  // a root every 10 ms: 199 roots in 2 s
  SensitivityOptions so;
  so.pbar = {sys.a, sys.b, sys.c, 1.5};
  const Exact e = ExactParamSolution(sys, 1.5, 0.3, 2.0);
  const SensRun good = RunParamSystem(sys, so, 1e-10, 2.0);
  EXPECT_GE(good.restarts, 190);
  EXPECT_EQ(good.sens.restarts, good.restarts);
  EXPECT_LT(MaxSensitivityError(good, e), 1e-7);
  // Counters accumulate over the restarts (each re-init resets CVODES's own).
  EXPECT_GT(good.sens.sens_rhs_evals, good.stats.steps);
  so.testing_state_only_restart = true;
  const SensRun bad = RunParamSystem(sys, so, 1e-10, 2.0);
  EXPECT_GT(MaxSensitivityError(bad, e), 1e-3);
}

/// A run that starts neither sensitivities nor quadratures after one that did is the bare
/// algorithm: the same steps and the same bits as a fresh integrator.
TEST(CvodeIntegratorSensitivityTest, ABareRunAfterASensitivityRunIsTheBareAlgorithm) {
  ParamSystem sys;
  SolverOptions o;
  CvodeIntegrator fresh(sys, o), reused(sys, o);
  double a[2] = {1.5, 0.3}, b[2] = {1.5, 0.3};
  fresh.Reset(0.0, a, o);
  ASSERT_EQ(fresh.AdvanceTo(2.0, a).kind, AdvanceResult::Kind::kReached);
  double y[2] = {1.5, 0.3}, s0[8] = {0, 0, 0, 0, 0, 0, 1, 0}, q0[2] = {0, 0};
  SensitivityOptions so;
  so.pbar = {1, 1, 1, 1};
  reused.Reset(0.0, y, o);
  reused.StartQuadratures(q0, {1e-10});
  reused.StartSensitivities(4, s0, nullptr, so);
  ASSERT_EQ(reused.AdvanceTo(2.0, y).kind, AdvanceResult::Kind::kReached);
  EXPECT_TRUE(reused.sensitivities_on());
  reused.Reset(0.0, b, o);
  ASSERT_EQ(reused.AdvanceTo(2.0, b).kind, AdvanceResult::Kind::kReached);
  EXPECT_FALSE(reused.sensitivities_on());
  EXPECT_FALSE(reused.quadratures_on());
  EXPECT_EQ(a[0], b[0]);
  EXPECT_EQ(a[1], b[1]);
  EXPECT_EQ(fresh.stats().steps, reused.stats().steps);
  double s[8];
  EXPECT_FALSE(reused.InterpolateSensitivities(2.0, s));
  // And sensitivities again, with the memory of the first run (CVodeSensReInit).
  double z[2] = {1.5, 0.3};
  reused.Reset(0.0, z, o);
  reused.StartQuadratures(q0, {1e-10});
  reused.StartSensitivities(4, s0, nullptr, so);
  ASSERT_EQ(reused.AdvanceTo(2.0, z).kind, AdvanceResult::Kind::kReached);
  EXPECT_TRUE(reused.InterpolateSensitivities(2.0, s));
  EXPECT_NEAR(s[6], std::exp(-0.7 * 2.0), 1e-6);
}

TEST(CvodeIntegratorSensitivityTest, RefusesBadSensitivitySettings) {
  ParamSystem sys;
  SolverOptions o;
  CvodeIntegrator cv(sys, o);
  double y[2] = {1, 1}, s0[8] = {};
  SensitivityOptions so;
  so.pbar = {1, 1, 1};
  EXPECT_THROW(cv.StartSensitivities(4, s0, nullptr, so), std::logic_error);  // before Reset
  cv.Reset(0.0, y, o);
  EXPECT_THROW(cv.StartSensitivities(4, s0, nullptr, so), std::invalid_argument);  // pbar size
  so.pbar = {1, 1, 0, 1};
  EXPECT_THROW(cv.StartSensitivities(4, s0, nullptr, so), std::invalid_argument);  // pbar 0
  EXPECT_THROW(cv.StartQuadratures(s0, {1, 1, 1}), std::invalid_argument);        // atol size
}

TEST(CvodeIntegratorTest, ReportsTheLibraryVersion) { EXPECT_EQ(CvodeIntegrator::SundialsVersion().substr(0, 2), "6."); }

}  // namespace
}  // namespace atc::solver
