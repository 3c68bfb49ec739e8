// The integrators behind solver::Integrator (integrator.h): every test that applies to a method
// runs for each of bdf, adams (CVODE) and erk, dirk (ARKODE), through MakeIntegrator.
#include "atc/solver/cvode_integrator.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "atc/solver/arkode_integrator.h"
#include "atc/solver/integrator.h"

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
      return 1;  // recoverable: the solver retries with a smaller step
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

bool Implicit(Method m) { return m != Method::kErk; }
bool Cvode(Method m) { return m == Method::kBdf || m == Method::kAdams; }
std::string TooMuchWork(Method m) { return Cvode(m) ? "CV_TOO_MUCH_WORK" : "ARK_TOO_MUCH_WORK"; }

class IntegratorTest : public ::testing::TestWithParam<Method> {
 protected:
  SolverOptions Options() const {
    SolverOptions o;
    o.method = GetParam();
    return o;
  }
};

TEST_P(IntegratorTest, MeetsTheTolerance) {
  TestSystem sys;
  SolverOptions o = Options();
  o.rtol = 1e-8;
  o.atol = {1e-10};
  const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
  double y[2] = {1.0, 0.0};
  in->Reset(0.0, y, o);
  const AdvanceResult r = in->AdvanceTo(2.0, y);
  ASSERT_EQ(r.kind, AdvanceResult::Kind::kReached);
  EXPECT_DOUBLE_EQ(r.t, 2.0);
  EXPECT_NEAR(y[0], std::exp(-2.0), 1e-7);
  EXPECT_NEAR(y[1], std::cos(2.0), 1e-7);
  const SolverStats s = in->stats();
  EXPECT_EQ(s.method, GetParam());
  EXPECT_GT(s.steps, 0);
  EXPECT_GT(s.rhs_evals, 0);
  if (Implicit(GetParam())) {
    EXPECT_GT(s.jac_evals, 0);  // Newton with the dense linear solver
    EXPECT_GT(s.nonlin_iters, 0);
  } else {
    EXPECT_EQ(s.jac_evals, 0);
    EXPECT_EQ(s.nonlin_iters, 0);
  }
  EXPECT_EQ(sys.calls, s.rhs_evals + s.lin_rhs_evals);  // every evaluation of f is counted
}

TEST_P(IntegratorTest, PerComponentToleranceIsAcceptedAndAWrongSizeRefused) {
  TestSystem sys;
  SolverOptions o = Options();
  o.atol = {1e-10, 1e-12};
  const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
  double y[2] = {1.0, 1.0};
  in->Reset(0.0, y, o);
  ASSERT_EQ(in->AdvanceTo(1.0, y).kind, AdvanceResult::Kind::kReached);
  EXPECT_NEAR(y[0], std::exp(-1.0), 1e-6);
  o.atol = {1e-10, 1e-10, 1e-10};
  EXPECT_THROW(in->Reset(0.0, y, o), std::invalid_argument);
}

TEST_P(IntegratorTest, ReuseGivesIdenticalResults) {
  TestSystem sys;
  SolverOptions o = Options();
  const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
  double a[2] = {1.0, 0.0}, b[2] = {1.0, 0.0};
  in->Reset(0.0, a, o);
  in->AdvanceTo(3.0, a);
  const SolverStats first = in->stats();
  in->Reset(0.0, b, o);  // *ReInit
  in->AdvanceTo(3.0, b);
  EXPECT_EQ(a[0], b[0]);
  EXPECT_EQ(a[1], b[1]);
  const SolverStats second = in->stats();
  EXPECT_EQ(first.steps, second.steps);
  EXPECT_EQ(first.rhs_evals, second.rhs_evals);  // counted from the Reset, not over both runs
  EXPECT_EQ(first.jac_evals, second.jac_evals);
  EXPECT_EQ(first.nonlin_iters, second.nonlin_iters);
}

TEST_P(IntegratorTest, FindsRoots) {
  TestSystem sys;
  sys.roots = true;
  SolverOptions o = Options();
  const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
  double y[2] = {1.0, 0.0};
  in->Reset(0.0, y, o);
  const AdvanceResult r = in->AdvanceTo(5.0, y);
  ASSERT_EQ(r.kind, AdvanceResult::Kind::kRoot);
  EXPECT_NEAR(r.t, std::log(2.0), 1e-6);
  ASSERT_EQ(r.roots.size(), 1u);
  EXPECT_EQ(r.roots[0], -1);
  EXPECT_NEAR(y[0], 0.5, 1e-6);
}

TEST_P(IntegratorTest, StepBudgetIsForTheWholeRun) {
  TestSystem sys;
  SolverOptions o = Options();
  o.max_total_steps = 50;
  const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
  double y[2] = {1.0, 0.0};
  in->Reset(0.0, y, o);
  AdvanceResult r;
  for (int k = 1; k <= 1000 && r.kind == AdvanceResult::Kind::kReached; ++k) r = in->AdvanceTo(0.01 * k, y);
  ASSERT_EQ(r.kind, AdvanceResult::Kind::kFailure);
  EXPECT_EQ(r.flag_name, TooMuchWork(GetParam()));
  EXPECT_LE(in->stats().steps, 50);
}

TEST_P(IntegratorTest, ARecoverableRhsFailureIsRetriedOrReportedByName) {
  TestSystem sys;
  sys.fail_once_at = 0.5;
  SolverOptions o = Options();
  const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
  double y[2] = {1.0, 0.0};
  in->Reset(0.0, y, o);
  const AdvanceResult r = in->AdvanceTo(1.0, y);
  EXPECT_TRUE(sys.failed);
  if (GetParam() == Method::kErk) {
    // ERKStep cannot recover from a failing f (there is no Newton iteration to retry): it stops.
    ASSERT_EQ(r.kind, AdvanceResult::Kind::kFailure);
    EXPECT_EQ(r.flag_name, "ARK_UNREC_RHSFUNC_ERR");
    EXPECT_FALSE(r.message.empty());
  } else {
    ASSERT_EQ(r.kind, AdvanceResult::Kind::kReached);
    EXPECT_NEAR(y[0], std::exp(-1.0), 1e-6);
  }
}

TEST_P(IntegratorTest, ReportsAnUnrecoverableRhsFailureByName) {
  TestSystem sys;
  SolverOptions o = Options();
  const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
  double y[2] = {1.0, 0.0};
  in->Reset(0.0, y, o);
  sys.fail_always = true;
  const AdvanceResult r = in->AdvanceTo(1.0, y);
  ASSERT_EQ(r.kind, AdvanceResult::Kind::kFailure);
  EXPECT_EQ(r.flag_name, Cvode(GetParam()) ? "CV_RHSFUNC_FAIL" : "ARK_RHSFUNC_FAIL");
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
    ++jacobians;
    for (int i = 0; i < kN; ++i)
      for (int j = 0; j < kN; ++j) J[j * kN + i] = A[i][j];  // column-major
    return 0;
  }
  double A[kN][kN], B[kN][kN];
  long jacobians = 0;
};

/// A system larger than the compile-time LU serves is refused, never solved with another solver.
struct LargeSystem final : OdeSystem {
  int size() const override { return kMaxFixedSize + 1; }
  int CalcRhs(double, const double* y, double* ydot) noexcept override {
    for (int i = 0; i < size(); ++i) ydot[i] = -y[i];
    return 0;
  }
};
TEST_P(IntegratorTest, FixedLinearSolverRefusesASystemItDoesNotServe) {
  LargeSystem sys;
  SolverOptions o = Options();
  o.linear_solver = LinearSolver::kFixed;
  std::vector<double> y(sys.size(), 1.0);
  const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
  if (!Implicit(GetParam())) {  // no linear solver to refuse
    in->Reset(0.0, y.data(), o);
    EXPECT_EQ(in->linear_solver_name(), "none (explicit)");
    return;
  }
  EXPECT_THROW(in->Reset(0.0, y.data(), o), std::invalid_argument);
  o.linear_solver = LinearSolver::kDense;
  const std::unique_ptr<Integrator> dense = MakeIntegrator(sys, o);
  dense->Reset(0.0, y.data(), o);
  EXPECT_EQ(dense->linear_solver_name(), "SUNDIALS dense LU");
}

/// Both linear solvers (the fixed-size LU and SUNDIALS' dense LU) meet the tolerance on the
/// same problem, with the same amount of work give or take rounding.
TEST_P(IntegratorTest, FixedAndDenseLinearSolversAgree) {
  if (!Implicit(GetParam())) GTEST_SKIP() << "an explicit method has no linear solver";
  CoupledSystem sys;
  SolverStats stats[2];
  double y_end[2][CoupledSystem::kN];
  for (int which = 0; which < 2; ++which) {
    SolverOptions o = Options();
    o.rtol = 1e-9;
    o.atol = {1e-11};
    o.linear_solver = which == 0 ? LinearSolver::kFixed : LinearSolver::kDense;
    const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
    double y[CoupledSystem::kN];
    for (int i = 0; i < CoupledSystem::kN; ++i) y[i] = std::cos(i);
    in->Reset(0.0, y, o);
    // The solver that ran is the one asked for: no silent fallback to the dense one.
    const std::string n = std::to_string(CoupledSystem::kN);
    EXPECT_EQ(in->linear_solver_name(), which == 0 ? "fixed LU " + n + "x" + n : "SUNDIALS dense LU");
    ASSERT_EQ(in->AdvanceTo(3.0, y).kind, AdvanceResult::Kind::kReached);
    for (int i = 0; i < CoupledSystem::kN; ++i) {
      EXPECT_NEAR(y[i], std::cos(3.0 + i), 1e-7) << i;
      y_end[which][i] = y[i];
    }
    stats[which] = in->stats();
  }
  EXPECT_GT(stats[0].jac_evals, 0);
  EXPECT_NEAR(static_cast<double>(stats[0].steps), static_cast<double>(stats[1].steps), 0.05 * stats[1].steps);
  EXPECT_NEAR(static_cast<double>(stats[0].nonlin_conv_fails), static_cast<double>(stats[1].nonlin_conv_fails),
              Cvode(GetParam()) ? 0.0 : 2.0);
  for (int i = 0; i < CoupledSystem::kN; ++i) EXPECT_NEAR(y_end[0][i], y_end[1][i], 1e-8);
}

/// The tuning knobs reach the solver: a Jacobian every step costs more Jacobians, and a tighter
/// Newton test (with CVODE's stability limit detection and a lower order) still meets the tolerance.
TEST_P(IntegratorTest, TuningKnobsAreApplied) {
  if (!Implicit(GetParam())) GTEST_SKIP() << "an explicit method has no Newton iteration to tune";
  CoupledSystem sys;
  auto solve = [&](const SolverOptions& o) {
    const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
    double y[CoupledSystem::kN];
    for (int i = 0; i < CoupledSystem::kN; ++i) y[i] = std::cos(i);
    in->Reset(0.0, y, o);
    EXPECT_EQ(in->AdvanceTo(3.0, y).kind, AdvanceResult::Kind::kReached);
    for (int i = 0; i < CoupledSystem::kN; ++i) EXPECT_NEAR(y[i], std::cos(3.0 + i), 1e-6) << i;
    return in->stats();
  };
  SolverOptions base = Options();
  base.rtol = 1e-8;
  base.atol = {1e-10};
  const SolverStats defaults = solve(base);
  SolverOptions every = base;
  every.jac_eval_frequency = 1;
  every.lsetup_frequency = 1;
  EXPECT_GT(solve(every).jac_evals, 2 * defaults.jac_evals);
  SolverOptions tuned = base;
  if (Cvode(GetParam())) {
    tuned.stab_lim_det = GetParam() == Method::kBdf;
    tuned.max_order = 3;
  }
  tuned.nonlin_conv_coef = 0.01;
  tuned.max_nonlin_iters = 5;
  EXPECT_GT(solve(tuned).nonlin_iters, defaults.nonlin_iters);
}

/// A held input u that jumps at every event (every 1 ms, as a 1 kHz hold):
///   y0' = -50 (y0 - u),  y1' = -(y1 - u) + 0.1 y0,  u = +1 / -1 alternating
/// between events. Within a segment f is smooth and the solution is known in closed form.
class HeldInputSystem final : public OdeSystem {
 public:
  int size() const override { return 2; }
  int CalcRhs(double, const double* y, double* f) noexcept override {
    ++calls;
    f[0] = -50.0 * (y[0] - u);
    f[1] = -(y[1] - u) + 0.1 * y[0];
    return 0;
  }
  bool has_jacobian() const override { return true; }
  int CalcJacobian(double, const double*, const double*, double* J) noexcept override {
    ++jacobians;
    J[0] = -50.0, J[1] = 0.1, J[2] = 0.0, J[3] = -1.0;  // column-major
    return 0;
  }
  /// The exact solution after time h at constant u from y.
  void Exact(double h, double* y) const {
    const double a = y[0] - u;
    const double e50 = std::exp(-50.0 * h), e1 = std::exp(-h);
    // y1 - u = c e^-h + 0.1 (u + a e^-50h term): particular solution of y1' + y1 = u + 0.1 y0
    const double p0 = 0.1 * u, p1 = 0.1 * a / (1.0 - 50.0);  // y1 = u + p0 + p1 e^-50h + c e^-h
    const double c = y[1] - u - p0 - p1;
    y[0] = u + a * e50;
    y[1] = u + p0 + p1 * e50 + c * e1;
  }
  double u = 1.0;
  long calls = 0, jacobians = 0;
};

/// What a run of HeldInputSystem over `segments` events of 1 ms did.
struct HeldRun {
  double y[2] = {0.0, 0.0};
  double exact[2] = {0.0, 0.0};
  long step_calls = 0;
  SolverStats stats;
  AdvanceResult last;
  std::vector<SolverStats> per_segment;
  double max_sample_error = 0.0;  ///< |interpolated - exact| at 5 samples per segment
};
HeldRun RunHeld(Integrator& in, HeldInputSystem& sys, const SolverOptions& o, int segments) {
  HeldRun run;
  sys.u = 1.0;
  in.Reset(0.0, run.y, o);
  const double dt = 1e-3, t_final = segments * dt;
  double t_seg = 0.0;
  double seg_start[2] = {0.0, 0.0};
  for (int k = 1; k <= segments; ++k) {
    const double t_stop = k * dt;
    if (k < segments) in.SetStopTime(t_stop);
    int next_sample = 1;  // samples at t_seg + j dt / 5, j = 1 .. 5
    for (;;) {
      const AdvanceResult r = in.Step(t_final);
      ++run.step_calls;
      run.last = r;
      if (r.kind == AdvanceResult::Kind::kFailure) return run;
      for (; next_sample <= 5; ++next_sample) {
        const double ts = t_seg + next_sample * dt / 5.0;
        if (ts > r.t * (1.0 + 1e-15)) break;
        double z[2], e[2] = {seg_start[0], seg_start[1]};
        if (!in.Interpolate(std::min(ts, r.t), z)) break;
        sys.Exact(std::min(ts, r.t) - t_seg, e);
        for (int i = 0; i < 2; ++i) run.max_sample_error = std::max(run.max_sample_error, std::fabs(z[i] - e[i]));
      }
      if (r.t >= t_stop * (1.0 - 1e-15)) break;
    }
    in.Interpolate(t_stop, run.y);
    sys.Exact(t_stop - t_seg, seg_start);  // the exact state at the event
    t_seg = t_stop;
    run.per_segment.push_back(in.stats());
    if (k < segments) {
      sys.u = -sys.u;  // the held input jumps
      in.Restart(t_stop, run.y);
    }
  }
  run.exact[0] = seg_start[0];
  run.exact[1] = seg_start[1];
  run.stats = in.stats();
  return run;
}

TEST_P(IntegratorTest, RestartsKeepAccuracyAndLandOnEveryStop) {
  HeldInputSystem sys;
  SolverOptions o = Options();
  o.rtol = 1e-9;
  o.atol = {1e-11};
  const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
  const HeldRun run = RunHeld(*in, sys, o, 200);
  ASSERT_NE(run.last.kind, AdvanceResult::Kind::kFailure) << run.last.flag_name;
  // 200 restarts: the error of each segment stays at the tolerance's level.
  EXPECT_NEAR(run.y[0], run.exact[0], 1e-7);
  EXPECT_NEAR(run.y[1], run.exact[1], 1e-7);
  EXPECT_LT(run.max_sample_error, 1e-7);  // dense output inside every segment
  // At least one step per segment (f jumps at every stop).
  EXPECT_GE(run.stats.steps, 200);
}

TEST_P(IntegratorTest, StatisticsAreCumulativeOverRestarts) {
  HeldInputSystem sys;
  SolverOptions o = Options();
  const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
  const HeldRun run = RunHeld(*in, sys, o, 50);
  ASSERT_NE(run.last.kind, AdvanceResult::Kind::kFailure);
  // One internal step per Step call (no roots here), counted over all 50 segments.
  EXPECT_EQ(run.stats.steps, run.step_calls);
  EXPECT_EQ(run.stats.rhs_evals + run.stats.lin_rhs_evals, sys.calls);
  if (Implicit(GetParam())) {
    EXPECT_EQ(run.stats.jac_evals, sys.jacobians);
  }
  for (size_t k = 1; k < run.per_segment.size(); ++k) {
    EXPECT_GT(run.per_segment[k].steps, run.per_segment[k - 1].steps) << k;
    EXPECT_GT(run.per_segment[k].rhs_evals, run.per_segment[k - 1].rhs_evals) << k;
    EXPECT_GE(run.per_segment[k].jac_evals, run.per_segment[k - 1].jac_evals) << k;
  }
}

TEST_P(IntegratorTest, StepBudgetCountsEveryRestart) {
  HeldInputSystem sys;
  SolverOptions o = Options();
  o.max_total_steps = 120;  // far fewer than 200 segments need
  const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
  const HeldRun run = RunHeld(*in, sys, o, 200);
  ASSERT_EQ(run.last.kind, AdvanceResult::Kind::kFailure);
  EXPECT_EQ(run.last.flag_name, TooMuchWork(GetParam()));
  EXPECT_NE(run.last.message.find("solver.max_steps (120)"), std::string::npos) << run.last.message;
  EXPECT_EQ(in->stats().steps, 120);
}

/// The dense output of each method agrees with CVODE's BDF at a tight tolerance, at times inside
/// the steps (the sample grid and the camera's captures are read this way).
TEST_P(IntegratorTest, InterpolationAgreesWithCvode) {
  auto sample = [](Method m) {
    TestSystem sys;
    SolverOptions o;
    o.method = m;
    o.rtol = 1e-10;
    o.atol = {1e-12};
    const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
    double y[2] = {1.0, 0.0};
    in->Reset(0.0, y, o);
    std::vector<double> out;
    int k = 1;
    const int N = 301;  // t_k = k / 100 on [0, 3]
    while (k < N) {
      const AdvanceResult r = in->Step(3.0);
      EXPECT_EQ(r.kind, AdvanceResult::Kind::kReached);
      if (r.kind != AdvanceResult::Kind::kReached) break;
      for (; k < N && k / 100.0 <= r.t; ++k) {
        double z[2];
        EXPECT_TRUE(in->Interpolate(k / 100.0, z));
        out.push_back(z[0]);
        out.push_back(z[1]);
      }
    }
    // Outside the last step there is no interpolant.
    double z[2];
    EXPECT_FALSE(in->Interpolate(-1.0, z));
    return out;
  };
  const std::vector<double> ref = sample(Method::kBdf), mine = sample(GetParam());
  ASSERT_EQ(ref.size(), mine.size());
  double worst = 0.0, worst_exact = 0.0;
  for (size_t i = 0; i < ref.size(); ++i) {
    const double t = (i / 2 + 1) / 100.0;
    worst = std::max(worst, std::fabs(ref[i] - mine[i]));
    // y1 = cos t - e^(-1000 t) from y1(0) = 0
    worst_exact = std::max(worst_exact, std::fabs(mine[i] - (i % 2 == 0 ? std::exp(-t) : std::cos(t) - std::exp(-1000.0 * t))));
  }
  // rtol 1e-10: each interpolant (CVODE's of the step's order, ARKODE's Hermite of degree q - 1)
  // is within 5e-8 of the other and of the solution (measured worst: dirk's cubic, 1.5e-8).
  EXPECT_LT(worst, 5e-8);
  EXPECT_LT(worst_exact, 5e-8);
}

TEST_P(IntegratorTest, AStopTimeIsReachedExactlyAndClearedByReset) {
  TestSystem sys;
  SolverOptions o = Options();
  const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
  double y[2] = {1.0, 0.0};
  in->Reset(0.0, y, o);
  in->SetStopTime(0.3);
  AdvanceResult r;
  do r = in->Step(2.0);
  while (r.kind == AdvanceResult::Kind::kReached && !r.tstop);
  ASSERT_TRUE(r.tstop);
  EXPECT_EQ(r.t, 0.3);
  // A new run is not stopped by the old stop time.
  in->Reset(0.0, y, o);
  in->SetStopTime(0.7);
  in->Reset(0.0, y, o);
  const AdvanceResult full = in->AdvanceTo(1.0, y);
  EXPECT_EQ(full.kind, AdvanceResult::Kind::kReached);
  EXPECT_FALSE(full.tstop);
  EXPECT_EQ(full.t, 1.0);
}

INSTANTIATE_TEST_SUITE_P(Methods, IntegratorTest,
                         ::testing::Values(Method::kBdf, Method::kAdams, Method::kErk, Method::kDirk),
                         [](const ::testing::TestParamInfo<Method>& p) { return std::string(MethodName(p.param)); });

// ---- what is particular to a method

/// ARKStepReset asks for a new Jacobian at the first Newton setup after every restart (measured:
/// one per restart, whatever ARKStepSetJacEvalFrequency says); ArkodeIntegrator keeps its own
/// (the states are continuous at an event) and evaluates it every jac_eval_frequency steps.
TEST(ArkodeIntegratorTest, DirkKeepsItsJacobianAcrossRestarts) {
  HeldInputSystem sys;
  SolverOptions o;
  o.method = Method::kDirk;
  o.jac_eval_frequency = 50;
  ArkodeIntegrator in(sys, o);
  const HeldRun run = RunHeld(in, sys, o, 200);
  ASSERT_NE(run.last.kind, AdvanceResult::Kind::kFailure);
  EXPECT_EQ(run.stats.jac_evals, sys.jacobians);
  // 199 restarts, steps / 50 + 1 Jacobians: far fewer than one per restart.
  EXPECT_LE(run.stats.jac_evals, run.stats.steps / 50 + 2);
  EXPECT_LT(run.stats.jac_evals, 199 / 4);
  // With difference quotients ARKODE owns the Jacobian: then it is one per restart at least.
  sys.jacobians = 0;
  o.analytic_jacobian = false;
  ArkodeIntegrator dq(sys, o);
  const HeldRun run_dq = RunHeld(dq, sys, o, 200);
  ASSERT_NE(run_dq.last.kind, AdvanceResult::Kind::kFailure);
  EXPECT_EQ(sys.jacobians, 0);
  EXPECT_GE(run_dq.stats.jac_evals, 199);
  EXPECT_GT(run_dq.stats.lin_rhs_evals, 0);
}

TEST(ArkodeIntegratorTest, TableNamesAreArkodesOwnInTheOrderOfTheirIds) {
  for (Method m : {Method::kErk, Method::kDirk}) {
    const std::vector<std::string>& names = RkTableNames(m);
    const auto [first, last] = ArkodeTableIds(m);
    // Every ID is listed except ERK's Knoth-Wolke 3(3), which has no embedding.
    const int count = last - first + 1;
    EXPECT_EQ(static_cast<int>(names.size()), m == Method::kErk ? count - 1 : count);
    int previous = first - 1;
    for (const std::string& name : names) {
      const RkTableInfo info = ArkodeTableInfo(m, name);
      EXPECT_GT(info.id, previous) << name;  // ARKODE's table of that name, in ID order
      previous = info.id;
      // The name's suffix _S_P_Q: stages, embedding order, method order.
      int s = 0, p = 0, q = 0;
      ASSERT_EQ(std::sscanf(name.substr(name.find_last_of('_', name.find_last_of('_', name.rfind('_') - 1) - 1)).c_str(),
                            "_%d_%d_%d", &s, &p, &q),
                3)
          << name;
      EXPECT_EQ(info.stages, s) << name;
      EXPECT_EQ(info.order, q) << name;
      EXPECT_EQ(info.embedding, p) << name;
      EXPECT_GT(info.embedding, 0) << name;  // an adaptive step needs one
    }
    EXPECT_EQ(ArkodeTableInfo(m, "ARKODE_NO_SUCH_TABLE").id, -1);
    // The default is one of them.
    EXPECT_NE(std::find(names.begin(), names.end(), DefaultRkTable(m)), names.end());
  }
  EXPECT_EQ(ArkodeTableInfo(Method::kErk, "ARKODE_KNOTH_WOLKE_3_3").embedding, 0);
  EXPECT_TRUE(RkTableNames(Method::kBdf).empty());
  EXPECT_STREQ(DefaultRkTable(Method::kBdf), "");
}

/// A non-stiff problem with a known solution: y0' = -y0, y1' = cos(3 t) y0.
struct NonStiffSystem final : OdeSystem {
  int size() const override { return 2; }
  int CalcRhs(double t, const double* y, double* f) noexcept override {
    f[0] = -y[0];
    f[1] = std::cos(3.0 * t) * y[0];
    return 0;
  }
  static double Y1(double t) { return (std::exp(-t) * (3.0 * std::sin(3.0 * t) - std::cos(3.0 * t)) + 1.0) / 10.0; }
};

/// Every listed table runs with an adaptive step and converges: its error at rtol 1e-9 is at
/// least 10x smaller than at rtol 1e-6. (Global errors against rtol differ between tables:
/// docs/hybrid-methods.md lists them.)
TEST(ArkodeIntegratorTest, EveryTableConvergesAsItsToleranceShrinks) {
  for (Method m : {Method::kErk, Method::kDirk})
    for (const std::string& name : RkTableNames(m)) {
      double error[2];
      for (int k = 0; k < 2; ++k) {
        NonStiffSystem sys;
        SolverOptions o;
        o.method = m;
        o.rk_table = name;
        o.rtol = k == 0 ? 1e-6 : 1e-9;
        o.atol = {o.rtol * 1e-2};
        ArkodeIntegrator in(sys, o);
        double y[2] = {1.0, 0.0};
        in.Reset(0.0, y, o);
        EXPECT_EQ(in.table(), name);
        ASSERT_EQ(in.AdvanceTo(2.0, y).kind, AdvanceResult::Kind::kReached) << name;
        error[k] = std::max(std::fabs(y[0] - std::exp(-2.0)), std::fabs(y[1] - NonStiffSystem::Y1(2.0)));
      }
      EXPECT_LT(error[1], 0.1 * error[0]) << name;
      EXPECT_LT(error[1], 1e-5) << name;  // the worst, ARKODE_SAYFY_ABURUB_6_3_4: 1.2e-6
    }
}

TEST(ArkodeIntegratorTest, AWrongTableOrMethodIsRefusedByName) {
  TestSystem sys;
  SolverOptions o;
  o.method = Method::kErk;
  o.rk_table = "ARKODE_SDIRK_2_1_2";  // a DIRK table
  try {
    MakeIntegrator(sys, o);
    ADD_FAILURE() << "accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("solver.rk_table = 'ARKODE_SDIRK_2_1_2'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("ARKODE_DORMAND_PRINCE_7_4_5"), std::string::npos) << e.what();
  }
  o.method = Method::kBdf;
  EXPECT_THROW(ArkodeIntegrator(sys, o), std::invalid_argument);
  o.method = Method::kErk;
  o.rk_table.clear();
  EXPECT_THROW(CvodeIntegrator(sys, o), std::invalid_argument);
  EXPECT_EQ(ArkodeIntegrator(sys, o).linear_solver_name(), "");
}

/// auto's rule (integrator.h): bdf without events, else by rho / event rate against the explicit
/// limit, rho the given stiffness or the spectral radius of J at the start.
TEST(AutoIntegratorTest, ChoosesByEventsAndStiffness) {
  HeldInputSystem sys;  // eigenvalues -50 and -1
  double y[2] = {0.0, 0.0};
  SolverOptions o;
  o.method = Method::kAuto;
  EXPECT_EQ(ChooseMethod(sys, 0.0, y, o).method, Method::kBdf);  // no events
  o.event_rate_hz = 50.0 / (kAutoExplicitLimit * 2.0);  // rho Delta = 2 x the limit: bdf
  MethodChoice c = ChooseMethod(sys, 0.0, y, o);
  EXPECT_NEAR(c.spectral_radius, 50.0, 1e-9);
  EXPECT_NEAR(SpectralRadius(sys, 0.0, y), 50.0, 1e-9);
  EXPECT_NEAR(c.stiffness_per_segment, 2.0 * kAutoExplicitLimit, 1e-9);
  EXPECT_EQ(c.method, Method::kBdf);
  o.event_rate_hz = 50.0 / (kAutoExplicitLimit * 0.9);  // 0.9 limit: erk
  EXPECT_EQ(ChooseMethod(sys, 0.0, y, o).method, Method::kErk);
  o.stiffness_hz = 50.0 * 2.0 / 0.9;  // a given stiffness replaces the measured one: 2 x the limit
  EXPECT_EQ(ChooseMethod(sys, 0.0, y, o).method, Method::kBdf);
  o.stiffness_hz = 0.0;
  TestSystem no_jacobian;  // no Jacobian to estimate from: bdf
  EXPECT_EQ(ChooseMethod(no_jacobian, 0.0, y, o).method, Method::kBdf);
  EXPECT_EQ(SpectralRadius(no_jacobian, 0.0, y), 0.0);
  // The integrator runs the chosen method, reports it, and keeps solver.method = auto.
  const std::unique_ptr<Integrator> in = MakeIntegrator(sys, o);
  const HeldRun run = RunHeld(*in, sys, o, 20);
  EXPECT_EQ(run.stats.method, Method::kErk);
  EXPECT_EQ(in->options().method, Method::kAuto);
  o.event_rate_hz = 1.0;
  const HeldRun stiff = RunHeld(*in, sys, o, 20);
  EXPECT_EQ(stiff.stats.method, Method::kBdf);
  EXPECT_NEAR(stiff.y[0], stiff.exact[0], 1e-6);
}

TEST(IntegratorNamesTest, MethodsAndSensitivities) {
  EXPECT_STREQ(MethodName(Method::kBdf), "bdf");
  EXPECT_STREQ(MethodName(Method::kAuto), "auto");
  EXPECT_TRUE(HasSensitivities(Method::kBdf));
  EXPECT_TRUE(HasSensitivities(Method::kAdams));
  for (Method m : {Method::kErk, Method::kDirk, Method::kAuto}) EXPECT_FALSE(HasSensitivities(m)) << MethodName(m);
}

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
