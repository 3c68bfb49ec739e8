#include "atc/solver/cvode_integrator.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <utility>

#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sundials/sundials_version.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include "fixed_lu_solver.h"

namespace atc::solver {
namespace {

void Check(int flag, const char* call) {
  if (flag < 0) throw std::runtime_error(std::string(call) + " failed with flag " + std::to_string(flag));
}
template <typename P> P* CheckPtr(P* p, const char* call) {
  if (p == nullptr) throw std::runtime_error(std::string(call) + " returned NULL");
  return p;
}

std::string FlagName(int flag) {
  char* name = CVodeGetReturnFlagName(flag);
  std::string out = name ? name : ("CV_FLAG_" + std::to_string(flag));
  std::free(name);
  return out;
}

}  // namespace

struct CvodeIntegrator::Impl {
  OdeSystem* sys = nullptr;
  SUNContext ctx = nullptr;
  void* mem = nullptr;
  N_Vector y = nullptr;
  N_Vector atol = nullptr;
  N_Vector out = nullptr;  // wraps the caller's array in Interpolate
  SUNMatrix A = nullptr;
  SUNLinearSolver LS = nullptr;
  bool initialized = false;
  int n = 0;
  std::string last_error;
  std::string ls_name;  // the linear solver actually made
  int nroots = 0;
  std::vector<int> root_dir;
  bool stop_set = false;    // a stop time was set (SUNDIALS 6.4 has no CVodeClearStopTime)
  SolverStats accumulated;  // the counters of the run's segments before the last Restart

  // C callbacks: no exception may cross them (OdeSystem's methods are noexcept).
  static int Rhs(sunrealtype t, N_Vector y, N_Vector ydot, void* user) {
    auto* self = static_cast<Impl*>(user);
    return self->sys->CalcRhs(t, N_VGetArrayPointer(y), N_VGetArrayPointer(ydot));
  }
  static int Roots(sunrealtype t, N_Vector y, sunrealtype* g, void* user) {
    auto* self = static_cast<Impl*>(user);
    return self->sys->CalcRoots(t, N_VGetArrayPointer(y), g);
  }
  static int Jac(sunrealtype t, N_Vector y, N_Vector fy, SUNMatrix J, void* user, N_Vector, N_Vector, N_Vector) {
    auto* self = static_cast<Impl*>(user);
    return self->sys->CalcJacobian(t, N_VGetArrayPointer(y), N_VGetArrayPointer(fy), SUNDenseMatrix_Data(J));
  }
  static void ErrHandler(int /*code*/, const char* module, const char* function, char* msg,
                         void* user) {
    auto* self = static_cast<Impl*>(user);
    self->last_error = std::string(module) + "::" + function + ": " + msg;
  }

  ~Impl() {
    if (mem) CVodeFree(&mem);
    if (LS) SUNLinSolFree(LS);
    if (A) SUNMatDestroy(A);
    if (atol) N_VDestroy(atol);
    if (out) N_VDestroy(out);
    if (y) N_VDestroy(y);
    if (ctx) SUNContext_Free(&ctx);
  }
};

CvodeIntegrator::CvodeIntegrator(OdeSystem& sys, const SolverOptions& options)
    : impl_(std::make_unique<Impl>()), options_(options) {
  Impl& d = *impl_;
  d.sys = &sys;
  d.n = sys.size();
  Check(SUNContext_Create(nullptr, &d.ctx), "SUNContext_Create");
  d.y = CheckPtr(N_VNew_Serial(d.n, d.ctx), "N_VNew_Serial");
  d.atol = CheckPtr(N_VNew_Serial(d.n, d.ctx), "N_VNew_Serial");
  d.out = CheckPtr(N_VMake_Serial(d.n, nullptr, d.ctx), "N_VMake_Serial");
  N_VConst(0.0, d.y);
  if (options.method != Method::kBdf && options.method != Method::kAdams)
    throw std::invalid_argument(std::string("CvodeIntegrator: solver.method = ") + MethodName(options.method) +
                                " is not CVODE's (bdf, adams; MakeIntegrator picks the integrator)");
  d.mem = CheckPtr(CVodeCreate(options.method == Method::kBdf ? CV_BDF : CV_ADAMS, d.ctx),
                   "CVodeCreate");
  Check(CVodeSetErrHandlerFn(d.mem, &Impl::ErrHandler, &d), "CVodeSetErrHandlerFn");
}

CvodeIntegrator::~CvodeIntegrator() = default;

int CvodeIntegrator::size() const { return impl_->n; }
std::string CvodeIntegrator::linear_solver_name() const { return impl_->ls_name; }

void CvodeIntegrator::Reset(double t0, const double* z0, const SolverOptions& options) {
  Impl& d = *impl_;
  if (options.method != options_.method)
    throw std::invalid_argument("CvodeIntegrator::Reset: the method cannot change after construction");
  if (d.initialized && options.linear_solver != options_.linear_solver)
    throw std::invalid_argument("CvodeIntegrator::Reset: the linear solver cannot change after the first run");
  options_ = options;
  double* y = N_VGetArrayPointer(d.y);
  for (int i = 0; i < d.n; ++i) y[i] = z0[i];
  if (!d.initialized) {
    Check(CVodeInit(d.mem, &Impl::Rhs, t0, d.y), "CVodeInit");
    Check(CVodeSetUserData(d.mem, &d), "CVodeSetUserData");
    d.A = CheckPtr(SUNDenseMatrix(d.n, d.n, d.ctx), "SUNDenseMatrix");
    if (options.linear_solver == LinearSolver::kFixed) {
      if (d.n < 1 || d.n > kMaxFixedSize)  // refused, never a silent fallback
        throw std::invalid_argument("solver.linear_solver = fixed supports 1 to " + std::to_string(kMaxFixedSize) +
                                    " states; this system has " + std::to_string(d.n) + " (use dense)");
      d.LS = CheckPtr(CreateFixedLu(d.n, d.ctx, std::make_integer_sequence<int, kMaxFixedSize>{}), "SUNLinSolNewEmpty");
      d.ls_name = "fixed LU " + std::to_string(d.n) + "x" + std::to_string(d.n);
    } else {
      d.LS = CheckPtr(SUNLinSol_Dense(d.y, d.A, d.ctx), "SUNLinSol_Dense");
      d.ls_name = "SUNDIALS dense LU";
    }
    Check(CVodeSetLinearSolver(d.mem, d.LS, d.A), "CVodeSetLinearSolver");
    d.initialized = true;
  } else {
    Check(CVodeReInit(d.mem, t0, d.y), "CVodeReInit");
  }
  // The root functions, again whenever their number changed (a run with torque limits has
  // switching functions besides its stops) or their directions may have.
  const int nr = d.sys->root_count();
  std::vector<int> dir(nr);
  for (int i = 0; i < nr; ++i) dir[i] = d.sys->root_direction(i);
  if (nr != d.nroots || dir != d.root_dir) {
    Check(CVodeRootInit(d.mem, nr, nr > 0 ? &Impl::Roots : nullptr), "CVodeRootInit");
    if (nr > 0) Check(CVodeSetRootDirection(d.mem, dir.data()), "CVodeSetRootDirection");
    d.nroots = nr;
    d.root_dir = dir;
  }
  d.accumulated = SolverStats{};
  if (d.stop_set) {  // a stop time of an earlier run must not stop this one
    Check(CVodeSetStopTime(d.mem, t0 + 1e300), "CVodeSetStopTime");
    d.stop_set = false;
  }
  if (options.atol.size() == 1) {
    Check(CVodeSStolerances(d.mem, options.rtol, options.atol[0]), "CVodeSStolerances");
  } else if (static_cast<int>(options.atol.size()) == d.n) {
    double* a = N_VGetArrayPointer(d.atol);
    for (int i = 0; i < d.n; ++i) a[i] = options.atol[i];
    Check(CVodeSVtolerances(d.mem, options.rtol, d.atol), "CVodeSVtolerances");
  } else {
    throw std::invalid_argument("CvodeIntegrator::Reset: atol must have 1 or " +
                                std::to_string(d.n) + " values");
  }
  Check(CVodeSetMaxStep(d.mem, options.max_step), "CVodeSetMaxStep");
  Check(CVodeSetInitStep(d.mem, options.initial_step), "CVodeSetInitStep");
  Check(CVodeSetMaxOrd(d.mem, options.max_order > 0 ? options.max_order
                                                      : (options.method == Method::kBdf ? 5 : 12)),
        "CVodeSetMaxOrd");
  Check(CVodeSetMaxNumSteps(d.mem, options.max_total_steps), "CVodeSetMaxNumSteps");
  const bool jac = options.analytic_jacobian && d.sys->has_jacobian();
  Check(CVodeSetJacFn(d.mem, jac ? &Impl::Jac : nullptr), "CVodeSetJacFn");  // NULL: difference quotients
  // The tuning knobs; a value <= 0 restores CVODE's default (as CVODE itself defines them).
  Check(CVodeSetJacEvalFrequency(d.mem, options.jac_eval_frequency), "CVodeSetJacEvalFrequency");
  Check(CVodeSetLSetupFrequency(d.mem, options.lsetup_frequency), "CVodeSetLSetupFrequency");
  Check(CVodeSetNonlinConvCoef(d.mem, options.nonlin_conv_coef > 0.0 ? options.nonlin_conv_coef : 0.1),
        "CVodeSetNonlinConvCoef");
  Check(CVodeSetMaxNonlinIters(d.mem, options.max_nonlin_iters > 0 ? options.max_nonlin_iters : 3),
        "CVodeSetMaxNonlinIters");
  if (options.method == Method::kBdf)
    Check(CVodeSetStabLimDet(d.mem, options.stab_lim_det ? SUNTRUE : SUNFALSE), "CVodeSetStabLimDet");
  d.last_error.clear();
}

AdvanceResult CvodeIntegrator::AdvanceTo(double tout, double* z) {
  Impl& d = *impl_;
  AdvanceResult r;
  // The step budget is for the whole run: give this call what is left of it.
  long steps = 0;
  CVodeGetNumSteps(d.mem, &steps);
  const long left = options_.max_total_steps - steps - d.accumulated.steps;
  if (left <= 0) return BudgetExhausted();
  CVodeSetMaxNumSteps(d.mem, left);
  double t = 0.0;
  const int flag = CVode(d.mem, tout, d.y, &t, CV_NORMAL);
  const double* y = N_VGetArrayPointer(d.y);
  for (int i = 0; i < d.n; ++i) z[i] = y[i];
  Classify(flag, t, &r);
  return r;
}

AdvanceResult CvodeIntegrator::Step(double tout) {
  Impl& d = *impl_;
  AdvanceResult r;
  long steps = 0;
  CVodeGetNumSteps(d.mem, &steps);
  if (steps + d.accumulated.steps >= options_.max_total_steps) return BudgetExhausted();
  double t = 0.0;
  const int flag = CVode(d.mem, tout, d.y, &t, CV_ONE_STEP);
  Classify(flag, t, &r);
  return r;
}

bool CvodeIntegrator::Interpolate(double t, double* z) {
  Impl& d = *impl_;
  // The output vector wraps z: no copy, no allocation.
  N_VSetArrayPointer(z, d.out);
  return CVodeGetDky(d.mem, t, 0, d.out) == CV_SUCCESS;
}

AdvanceResult CvodeIntegrator::BudgetExhausted() const {
  AdvanceResult r;
  r.kind = AdvanceResult::Kind::kFailure;
  r.flag = CV_TOO_MUCH_WORK;
  r.flag_name = FlagName(CV_TOO_MUCH_WORK);
  r.message = "solver.max_steps (" + std::to_string(options_.max_total_steps) + ") reached";
  CVodeGetCurrentTime(impl_->mem, &r.t);
  return r;
}

void CvodeIntegrator::Classify(int flag, double t, AdvanceResult* out) const {
  const Impl& d = *impl_;
  AdvanceResult& r = *out;
  r.t = t;
  r.flag = flag;
  if (flag == CV_SUCCESS || flag == CV_TSTOP_RETURN) {
    r.kind = AdvanceResult::Kind::kReached;
    r.tstop = flag == CV_TSTOP_RETURN;
  } else if (flag == CV_ROOT_RETURN) {
    r.kind = AdvanceResult::Kind::kRoot;
    r.roots.assign(d.sys->root_count(), 0);
    CVodeGetRootInfo(d.mem, r.roots.data());
  } else {
    r.kind = AdvanceResult::Kind::kFailure;
    r.flag_name = FlagName(flag);
    r.message = d.last_error;
    if (flag == CV_TOO_MUCH_WORK)
      r.message = "solver.max_steps (" + std::to_string(options_.max_total_steps) + ") reached";
  }
}

SolverStats CvodeIntegrator::stats() const {
  const Impl& d = *impl_;
  SolverStats s;
  if (!d.initialized) return s;
  CVodeGetNumSteps(d.mem, &s.steps);
  CVodeGetNumRhsEvals(d.mem, &s.rhs_evals);
  CVodeGetNumLinRhsEvals(d.mem, &s.lin_rhs_evals);
  CVodeGetNumJacEvals(d.mem, &s.jac_evals);
  CVodeGetNumErrTestFails(d.mem, &s.err_test_fails);
  CVodeGetNumNonlinSolvIters(d.mem, &s.nonlin_iters);
  CVodeGetNumNonlinSolvConvFails(d.mem, &s.nonlin_conv_fails);
  CVodeGetLastStep(d.mem, &s.last_step);
  s.method = options_.method;
  if (s.last_step == 0.0) s.last_step = d.accumulated.last_step;  // just restarted
  const SolverStats& a = d.accumulated;
  s.steps += a.steps;
  s.rhs_evals += a.rhs_evals;
  s.lin_rhs_evals += a.lin_rhs_evals;
  s.jac_evals += a.jac_evals;
  s.err_test_fails += a.err_test_fails;
  s.nonlin_iters += a.nonlin_iters;
  s.nonlin_conv_fails += a.nonlin_conv_fails;
  return s;
}

void CvodeIntegrator::SetStopTime(double t_stop) {
  Check(CVodeSetStopTime(impl_->mem, t_stop), "CVodeSetStopTime");
  impl_->stop_set = true;
}

void CvodeIntegrator::Restart(double t0, const double* z0) {
  Impl& d = *impl_;
  // CVODE's counters restart with CVodeReInit: keep the run's totals (stats(), the step budget).
  const SolverStats so_far = stats();
  double* y = N_VGetArrayPointer(d.y);
  for (int i = 0; i < d.n; ++i) y[i] = z0[i];
  // The last step size as the first: CVODE need not estimate one, and the step does not start
  // from scratch after every event (the order does: the history is gone with the jump in f).
  double h = so_far.last_step;
  if (options_.max_step > 0.0) h = std::min(h, options_.max_step);
  Check(CVodeReInit(d.mem, t0, d.y), "CVodeReInit");
  Check(CVodeSetInitStep(d.mem, h > 0.0 ? h : options_.initial_step), "CVodeSetInitStep");
  d.accumulated = so_far;
  d.accumulated.last_step = so_far.last_step;
}

std::string CvodeIntegrator::SundialsVersion() {
  char buf[64] = {0};
  SUNDIALSGetVersion(buf, sizeof(buf));
  return buf;
}

}  // namespace atc::solver
