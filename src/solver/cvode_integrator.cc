#include "atc/solver/cvode_integrator.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <utility>

#include <cvodes/cvodes.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sundials/sundials_version.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include "fixed_lu_solver.h"
#include "sundials_common.h"

namespace atc::solver {
namespace {

using detail::Check;
using detail::CheckPtr;

std::string FlagName(int flag) { return detail::FlagNameOf(CVodeGetReturnFlagName(flag), "CV", flag); }

constexpr detail::ReturnCodes kCvodeCodes{CV_SUCCESS, CV_TSTOP_RETURN, CV_ROOT_RETURN, CV_TOO_MUCH_WORK};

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

  // Forward sensitivities and quadratures (CVODES). *_alloc: CVODES's memory exists; *_on: this
  // run integrates them; *_started: started since the last Reset (what PrepareStep checks).
  int ns = 0;                        // sensitivities allocated
  int nq = 0;                        // quadratures allocated
  bool sens_alloc = false, sens_on = false;
  bool quad_alloc = false, quad_on = false, quad_started = false;
  bool qsens_alloc = false, qsens_on = false;
  int ism = CV_STAGGERED;
  bool state_only_restart = false;   // TESTING ONLY (SensitivityOptions)
  N_Vector* yS = nullptr;            // ns vectors of n
  N_Vector q = nullptr;              // nq
  N_Vector atolQ = nullptr;          // nq
  N_Vector* qS = nullptr;            // ns vectors of nq
  std::vector<double> pbar;
  std::vector<const double*> s_in;   // the callbacks' pointer arrays (no allocation in them)
  std::vector<double*> s_out;
  std::vector<const double*> qs_in;
  std::vector<double*> qs_out;
  SensitivityStats accumulated_sens;  // before the last Restart

  void FreeSensitivityVectors() {
    if (yS) N_VDestroyVectorArray(yS, ns);
    if (qS) N_VDestroyVectorArray(qS, ns);
    yS = qS = nullptr;
  }
  SensitivityStats CurrentSensitivityStats() const {
    SensitivityStats s;
    if (sens_on) {
      long nfevalsS = 0;
      CVodeGetSensStats(mem, &s.sens_rhs_evals, &nfevalsS, &s.sens_err_test_fails, &s.sens_lin_setups);
      CVodeGetSensNonlinSolvStats(mem, &s.sens_nonlin_iters, &s.sens_nonlin_conv_fails);
    }
    if (quad_on && quad_started) CVodeGetQuadStats(mem, &s.quad_rhs_evals, &s.quad_err_test_fails);
    if (qsens_on) CVodeGetQuadSensStats(mem, &s.quad_sens_rhs_evals, &s.quad_sens_err_test_fails);
    return s;
  }

  // C callbacks: no exception may cross them (OdeSystem's methods are noexcept). Rhs, Roots
  // and ErrHandler are sundials_common.h's, shared with ARKODE's integrator.
  static int Jac(sunrealtype t, N_Vector y, N_Vector fy, SUNMatrix J, void* user, N_Vector, N_Vector, N_Vector) {
    auto* self = static_cast<Impl*>(user);
    return self->sys->CalcJacobian(t, N_VGetArrayPointer(y), N_VGetArrayPointer(fy), SUNDenseMatrix_Data(J));
  }
  static int SensRhs(int Ns, sunrealtype t, N_Vector y, N_Vector ydot, N_Vector* ySv, N_Vector* ySdot, void* user,
                     N_Vector, N_Vector) {
    auto* self = static_cast<Impl*>(user);
    for (int i = 0; i < Ns; ++i) {
      self->s_in[i] = N_VGetArrayPointer(ySv[i]);
      self->s_out[i] = N_VGetArrayPointer(ySdot[i]);
    }
    return self->sys->CalcSensitivityRhs(t, N_VGetArrayPointer(y), N_VGetArrayPointer(ydot), Ns, self->s_in.data(),
                                         self->s_out.data());
  }
  static int QuadRhs(sunrealtype t, N_Vector y, N_Vector qdot, void* user) {
    auto* self = static_cast<Impl*>(user);
    return self->sys->CalcQuadratureRhs(t, N_VGetArrayPointer(y), N_VGetArrayPointer(qdot));
  }
  static int QuadSensRhs(int Ns, sunrealtype t, N_Vector y, N_Vector* ySv, N_Vector qdot, N_Vector* qSdot, void* user,
                         N_Vector, N_Vector) {
    auto* self = static_cast<Impl*>(user);
    for (int i = 0; i < Ns; ++i) {
      self->qs_in[i] = N_VGetArrayPointer(ySv[i]);
      self->qs_out[i] = N_VGetArrayPointer(qSdot[i]);
    }
    return self->sys->CalcQuadratureSensitivityRhs(t, N_VGetArrayPointer(y), Ns, self->qs_in.data(),
                                                   N_VGetArrayPointer(qdot), self->qs_out.data());
  }

  ~Impl() {
    if (mem) CVodeFree(&mem);  // with the sensitivity and quadrature memory
    FreeSensitivityVectors();
    if (q) N_VDestroy(q);
    if (atolQ) N_VDestroy(atolQ);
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
  Check(CVodeSetErrHandlerFn(d.mem, &detail::ErrHandler<Impl>, &d), "CVodeSetErrHandlerFn");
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
    Check(CVodeInit(d.mem, &detail::Rhs<Impl>, t0, d.y), "CVodeInit");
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
    Check(CVodeRootInit(d.mem, nr, nr > 0 ? &detail::Roots<Impl> : nullptr), "CVodeRootInit");
    if (nr > 0) Check(CVodeSetRootDirection(d.mem, dir.data()), "CVodeSetRootDirection");
    d.nroots = nr;
    d.root_dir = dir;
  }
  d.accumulated = SolverStats{};
  d.accumulated_sens = SensitivityStats{};
  // This run integrates sensitivities and quadratures only if it starts them (after Reset).
  if (d.sens_on) Check(CVodeSensToggleOff(d.mem), "CVodeSensToggleOff");  // the quadratures' too
  d.sens_on = d.qsens_on = false;
  d.quad_started = false;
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

void CvodeIntegrator::PrepareStep() {
  Impl& d = *impl_;
  // Quadratures of an earlier run that this one did not start: CVODES has no switch for them
  // (its quadr flag stays on until CVodeQuadFree), and stale ones would enter the error test.
  if (d.quad_on && !d.quad_started) {
    // CVodeQuadFree frees the quadratures only: their sensitivities' memory first (without it,
    // the next CVodeQuadSensInit allocated new vectors over the old ones: LeakSanitizer found
    // 21 kB per switch in ABareRunAfterASensitivityRunIsTheBareAlgorithm).
    if (d.qsens_alloc) CVodeQuadSensFree(d.mem);
    CVodeQuadFree(d.mem);
    d.quad_on = d.quad_alloc = d.qsens_on = d.qsens_alloc = false;
  }
}

AdvanceResult CvodeIntegrator::AdvanceTo(double tout, double* z) {
  Impl& d = *impl_;
  PrepareStep();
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
  if (d.quad_on && !d.quad_started) PrepareStep();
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
  double t = 0.0;
  CVodeGetCurrentTime(impl_->mem, &t);
  return detail::BudgetExhausted(kCvodeCodes, FlagName(CV_TOO_MUCH_WORK), t, options_.max_total_steps);
}

void CvodeIntegrator::Classify(int flag, double t, AdvanceResult* out) const {
  const Impl& d = *impl_;
  detail::Classify(
      flag, t, kCvodeCodes, d.sys->root_count(), [&](int* roots) { CVodeGetRootInfo(d.mem, roots); },
      [&] { return FlagName(flag); }, d.last_error, options_.max_total_steps, out);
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
  // The sensitivities and quadratures at t0 from the last step's interpolant, into the vectors
  // their re-inits read (CVodeGetSensDky writes there; no allocation).
  if (d.sens_on) Check(CVodeGetSensDky(d.mem, t0, 0, d.yS), "CVodeGetSensDky");
  if (quadratures_on()) Check(CVodeGetQuadDky(d.mem, t0, 0, d.q), "CVodeGetQuadDky");
  if (d.qsens_on) Check(CVodeGetQuadSensDky(d.mem, t0, 0, d.qS), "CVodeGetQuadSensDky");
  RestartWith(t0, z0);
}

void CvodeIntegrator::Restart(double t0, const double* z0, const double* s0, const double* q0, const double* qs0) {
  Impl& d = *impl_;
  if (d.sens_on) {
    if (s0 == nullptr) throw std::invalid_argument("CvodeIntegrator::Restart: sensitivities are on and s0 is null");
    for (int i = 0; i < d.ns; ++i) std::copy(s0 + static_cast<size_t>(i) * d.n, s0 + static_cast<size_t>(i + 1) * d.n, N_VGetArrayPointer(d.yS[i]));
  }
  if (quadratures_on()) {
    if (q0 == nullptr) throw std::invalid_argument("CvodeIntegrator::Restart: quadratures are on and q0 is null");
    std::copy(q0, q0 + d.nq, N_VGetArrayPointer(d.q));
  }
  if (d.qsens_on) {
    if (qs0 == nullptr) throw std::invalid_argument("CvodeIntegrator::Restart: quadrature sensitivities are on and qs0 is null");
    for (int i = 0; i < d.ns; ++i) std::copy(qs0 + static_cast<size_t>(i) * d.nq, qs0 + static_cast<size_t>(i + 1) * d.nq, N_VGetArrayPointer(d.qS[i]));
  }
  RestartWith(t0, z0);
}

void CvodeIntegrator::RestartWith(double t0, const double* z0) {
  Impl& d = *impl_;
  // CVODE's counters restart with CVodeReInit: keep the run's totals (stats(), the step budget).
  const SolverStats so_far = stats();
  const SensitivityStats sens_so_far = sensitivity_stats();
  double* y = N_VGetArrayPointer(d.y);
  for (int i = 0; i < d.n; ++i) y[i] = z0[i];
  // The last step size as the first: CVODE need not estimate one, and the step does not start
  // from scratch after every event (the order does: the history is gone with the jump in f).
  double h = so_far.last_step;
  if (options_.max_step > 0.0) h = std::min(h, options_.max_step);
  Check(CVodeReInit(d.mem, t0, d.y), "CVodeReInit");
  // CVodeReInit alone restarts the state's history only: the sensitivities' and quadratures'
  // would be rebuilt from their values at the solver's last internal time, which is past t0
  // after a root (the interval counted twice). Each is re-initialized at t0.
  if (!d.state_only_restart) {
    if (d.sens_on) Check(CVodeSensReInit(d.mem, d.ism, d.yS), "CVodeSensReInit");
    if (quadratures_on()) Check(CVodeQuadReInit(d.mem, d.q), "CVodeQuadReInit");
    if (d.qsens_on) Check(CVodeQuadSensReInit(d.mem, d.qS), "CVodeQuadSensReInit");
  }
  Check(CVodeSetInitStep(d.mem, h > 0.0 ? h : options_.initial_step), "CVodeSetInitStep");
  d.accumulated = so_far;
  d.accumulated.last_step = so_far.last_step;
  d.accumulated_sens = sens_so_far;
  ++d.accumulated_sens.restarts;
}

void CvodeIntegrator::StartQuadratures(const double* q0, const std::vector<double>& atol) {
  Impl& d = *impl_;
  if (!d.initialized) throw std::logic_error("CvodeIntegrator::StartQuadratures: call Reset first");
  const int nq = d.sys->quadrature_count();
  if (nq <= 0) throw std::invalid_argument("CvodeIntegrator::StartQuadratures: the system has no quadratures");
  if (atol.size() != 1 && static_cast<int>(atol.size()) != nq)
    throw std::invalid_argument("CvodeIntegrator::StartQuadratures: atol must have 1 or " + std::to_string(nq) + " values");
  if (d.quad_alloc && nq != d.nq) {  // another number of quadratures: new memory
    if (d.qsens_alloc) CVodeQuadSensFree(d.mem);  // CVodeQuadFree leaves it
    CVodeQuadFree(d.mem);
    d.quad_alloc = d.quad_on = d.qsens_alloc = d.qsens_on = false;
  }
  if (!d.q || nq != d.nq) {
    if (d.q) N_VDestroy(d.q);
    if (d.atolQ) N_VDestroy(d.atolQ);
    d.q = d.atolQ = nullptr;
    if (d.qS) N_VDestroyVectorArray(d.qS, d.ns);
    d.qS = nullptr;
    d.q = CheckPtr(N_VNew_Serial(nq, d.ctx), "N_VNew_Serial");
    d.atolQ = CheckPtr(N_VNew_Serial(nq, d.ctx), "N_VNew_Serial");
    d.nq = nq;
  }
  std::copy(q0, q0 + nq, N_VGetArrayPointer(d.q));
  if (!d.quad_alloc) {
    Check(CVodeQuadInit(d.mem, &Impl::QuadRhs, d.q), "CVodeQuadInit");
    d.quad_alloc = true;
  } else {
    Check(CVodeQuadReInit(d.mem, d.q), "CVodeQuadReInit");
  }
  double* a = N_VGetArrayPointer(d.atolQ);
  for (int i = 0; i < nq; ++i) a[i] = atol.size() == 1 ? atol[0] : atol[i];
  Check(CVodeQuadSVtolerances(d.mem, options_.rtol, d.atolQ), "CVodeQuadSVtolerances");
  Check(CVodeSetQuadErrCon(d.mem, SUNTRUE), "CVodeSetQuadErrCon");
  d.quad_on = d.quad_started = true;
}

void CvodeIntegrator::StartSensitivities(int ns, const double* s0, const double* qs0, const SensitivityOptions& o) {
  Impl& d = *impl_;
  if (!d.initialized) throw std::logic_error("CvodeIntegrator::StartSensitivities: call Reset first");
  if (ns <= 0) throw std::invalid_argument("CvodeIntegrator::StartSensitivities: ns must be positive");
  if (static_cast<int>(o.pbar.size()) != ns)
    throw std::invalid_argument("CvodeIntegrator::StartSensitivities: pbar must have " + std::to_string(ns) + " values");
  for (double p : o.pbar)
    if (!(p > 0.0) || !std::isfinite(p))
      throw std::invalid_argument("CvodeIntegrator::StartSensitivities: every pbar must be positive and finite");
  if (d.quad_on && !d.quad_started) PrepareStep();
  const int ism = o.corrector == SensitivityCorrector::kStaggered ? CV_STAGGERED : CV_SIMULTANEOUS;
  if (d.sens_alloc && ns != d.ns) {  // another number of parameters: new memory
    if (d.qsens_alloc) CVodeQuadSensFree(d.mem);
    CVodeSensFree(d.mem);
    d.sens_alloc = d.sens_on = d.qsens_alloc = d.qsens_on = false;
  }
  if (!d.yS || ns != d.ns) {
    d.FreeSensitivityVectors();
    d.yS = CheckPtr(N_VCloneVectorArray(ns, d.y), "N_VCloneVectorArray");
    // Fused vector operations for the sensitivities only (CVODES clones its sensitivity vectors
    // from these): their many small array operations become one call each. The state's vectors
    // keep the unfused operations, so that a bare run keeps its bits.
    for (int i = 0; i < ns; ++i) Check(N_VEnableFusedOps_Serial(d.yS[i], SUNTRUE), "N_VEnableFusedOps_Serial");
    d.ns = ns;
    d.s_in.assign(ns, nullptr);
    d.s_out.assign(ns, nullptr);
    d.qs_in.assign(ns, nullptr);
    d.qs_out.assign(ns, nullptr);
  }
  for (int i = 0; i < ns; ++i)
    std::copy(s0 + static_cast<size_t>(i) * d.n, s0 + static_cast<size_t>(i + 1) * d.n, N_VGetArrayPointer(d.yS[i]));
  if (!d.sens_alloc) {
    Check(CVodeSensInit(d.mem, ns, ism, &Impl::SensRhs, d.yS), "CVodeSensInit");
    d.sens_alloc = true;
  } else {
    Check(CVodeSensReInit(d.mem, ism, d.yS), "CVodeSensReInit");
  }
  d.ism = ism;
  d.pbar = o.pbar;
  // p is not needed (fS is the system's; CVODES's difference quotients would need it).
  Check(CVodeSetSensParams(d.mem, nullptr, d.pbar.data(), nullptr), "CVodeSetSensParams");
  Check(CVodeSensEEtolerances(d.mem), "CVodeSensEEtolerances");
  Check(CVodeSetSensErrCon(d.mem, SUNTRUE), "CVodeSetSensErrCon");  // off by default in CVODES
  d.sens_on = true;
  d.state_only_restart = o.testing_state_only_restart;
  if (d.quad_on) {
    if (!d.qS) d.qS = CheckPtr(N_VCloneVectorArray(ns, d.q), "N_VCloneVectorArray");
    for (int i = 0; i < ns; ++i) {
      double* v = N_VGetArrayPointer(d.qS[i]);
      if (qs0) std::copy(qs0 + static_cast<size_t>(i) * d.nq, qs0 + static_cast<size_t>(i + 1) * d.nq, v);
      else std::fill(v, v + d.nq, 0.0);
    }
    if (!d.qsens_alloc) {
      Check(CVodeQuadSensInit(d.mem, &Impl::QuadSensRhs, d.qS), "CVodeQuadSensInit");
      d.qsens_alloc = true;
    } else {
      Check(CVodeQuadSensReInit(d.mem, d.qS), "CVodeQuadSensReInit");
    }
    Check(CVodeQuadSensEEtolerances(d.mem), "CVodeQuadSensEEtolerances");
    Check(CVodeSetQuadSensErrCon(d.mem, SUNTRUE), "CVodeSetQuadSensErrCon");
    d.qsens_on = true;
  }
}

bool CvodeIntegrator::sensitivities_on() const { return impl_->sens_on; }
bool CvodeIntegrator::quadratures_on() const { return impl_->quad_on && impl_->quad_started; }
int CvodeIntegrator::sensitivity_count() const { return impl_->sens_on ? impl_->ns : 0; }

bool CvodeIntegrator::InterpolateSensitivities(double t, double* s) {
  Impl& d = *impl_;
  if (!d.sens_on) return false;
  // Into the vectors the re-inits use (the state's integration does not read them).
  if (CVodeGetSensDky(d.mem, t, 0, d.yS) != CV_SUCCESS) return false;
  for (int i = 0; i < d.ns; ++i) {
    const double* v = N_VGetArrayPointer(d.yS[i]);
    std::copy(v, v + d.n, s + static_cast<size_t>(i) * d.n);
  }
  return true;
}

bool CvodeIntegrator::InterpolateQuadratures(double t, double* q) {
  Impl& d = *impl_;
  if (!quadratures_on()) return false;
  if (CVodeGetQuadDky(d.mem, t, 0, d.q) != CV_SUCCESS) return false;
  const double* v = N_VGetArrayPointer(d.q);
  std::copy(v, v + d.nq, q);
  return true;
}

bool CvodeIntegrator::InterpolateQuadratureSensitivities(double t, double* qs) {
  Impl& d = *impl_;
  if (!d.qsens_on) return false;
  if (CVodeGetQuadSensDky(d.mem, t, 0, d.qS) != CV_SUCCESS) return false;
  for (int i = 0; i < d.ns; ++i) {
    const double* v = N_VGetArrayPointer(d.qS[i]);
    std::copy(v, v + d.nq, qs + static_cast<size_t>(i) * d.nq);
  }
  return true;
}

SensitivityStats CvodeIntegrator::sensitivity_stats() const {
  const Impl& d = *impl_;
  SensitivityStats s = d.CurrentSensitivityStats();
  const SensitivityStats& a = d.accumulated_sens;
  s.sens_rhs_evals += a.sens_rhs_evals;
  s.sens_err_test_fails += a.sens_err_test_fails;
  s.sens_lin_setups += a.sens_lin_setups;
  s.sens_nonlin_iters += a.sens_nonlin_iters;
  s.sens_nonlin_conv_fails += a.sens_nonlin_conv_fails;
  s.quad_rhs_evals += a.quad_rhs_evals;
  s.quad_err_test_fails += a.quad_err_test_fails;
  s.quad_sens_rhs_evals += a.quad_sens_rhs_evals;
  s.quad_sens_err_test_fails += a.quad_sens_err_test_fails;
  s.restarts = a.restarts;
  return s;
}

std::string CvodeIntegrator::SundialsVersion() {
  char buf[64] = {0};
  SUNDIALSGetVersion(buf, sizeof(buf));
  return buf;
}

}  // namespace atc::solver
