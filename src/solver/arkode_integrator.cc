#include "atc/solver/arkode_integrator.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <arkode/arkode_arkstep.h>
#include <arkode/arkode_butcher_dirk.h>
#include <arkode/arkode_butcher_erk.h>
#include <arkode/arkode_erkstep.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include "fixed_lu_solver.h"
#include "sundials_common.h"

namespace atc::solver {
namespace {

using detail::Check;
using detail::CheckPtr;

std::string FlagName(bool erk, int flag) {
  return detail::FlagNameOf(erk ? ERKStepGetReturnFlagName(flag) : ARKStepGetReturnFlagName(flag), "ARK", flag);
}

constexpr detail::ReturnCodes kArkodeCodes{ARK_SUCCESS, ARK_TSTOP_RETURN, ARK_ROOT_RETURN, ARK_TOO_MUCH_WORK};

/// Loads a table of the method by ARKODE's name (NULL if ARKODE has none of that name; the
/// caller checks the name first, ARKODE prints to stderr for an unknown one).
ARKodeButcherTable LoadTable(Method m, const std::string& name) {
  return m == Method::kErk ? ARKodeButcherTable_LoadERKByName(name.c_str())
                           : ARKodeButcherTable_LoadDIRKByName(name.c_str());
}

/// ARKODE's counters as read. *StepReInit zeroes the step's own (steps, f evaluations, error
/// test failures) at once, and the linear and nonlinear solvers' (Jacobians, difference-quotient
/// f evaluations, Newton iterations and failures) at the first *StepEvolve after it (measured,
/// SUNDIALS 6.4.1); *StepReset zeroes none.
struct Raw {
  long steps = 0, rhs = 0, lin_rhs = 0, jac = 0, etf = 0, nni = 0, ncf = 0;
};

}  // namespace

struct ArkodeIntegrator::Impl {
  OdeSystem* sys = nullptr;
  Method method = Method::kErk;
  bool erk = true;
  SUNContext ctx = nullptr;
  void* mem = nullptr;
  N_Vector y = nullptr;
  N_Vector atol = nullptr;
  N_Vector out = nullptr;  // wraps the caller's array in Interpolate
  SUNMatrix A = nullptr;
  SUNLinearSolver LS = nullptr;
  int n = 0;
  std::string table;     // the table of mem
  std::string ls_name;
  std::string last_error;
  bool stop_set = false;
  bool evolved = false;  // *StepEvolve was called since the run's Reset (its counters are the run's)
  double h_full = 0.0;   // dirk: the last step a stop time did not cut short (Restart's first step)
  // dirk: the Jacobian this integrator keeps (ARKStepSetLinSysFn), column-major n x n.
  bool own_jacobian = false;
  std::vector<double> J;
  bool have_J = false;
  bool restarted = false;  // set by Restart, cleared by the next Newton setup
  long nst_at_J = 0;
  long jac_age_max = 51;
  bool keep_at_restart = true;  // SolverOptions::keep_jacobian_at_restart
  long jac_evals = 0;      // CalcJacobian calls since Reset (own_jacobian)

  long Steps() const {
    long s = 0;
    if (erk) ERKStepGetNumSteps(mem, &s);
    else ARKStepGetNumSteps(mem, &s);
    return s;
  }

  Raw ReadRaw() const {
    Raw r;
    if (erk) {
      ERKStepGetNumSteps(mem, &r.steps);
      ERKStepGetNumRhsEvals(mem, &r.rhs);
      ERKStepGetNumErrTestFails(mem, &r.etf);
      return r;
    }
    long fe = 0, fi = 0;
    ARKStepGetNumSteps(mem, &r.steps);
    ARKStepGetNumRhsEvals(mem, &fe, &fi);
    r.rhs = fe + fi;
    ARKStepGetNumLinRhsEvals(mem, &r.lin_rhs);
    ARKStepGetNumJacEvals(mem, &r.jac);
    ARKStepGetNumErrTestFails(mem, &r.etf);
    ARKStepGetNumNonlinSolvIters(mem, &r.nni);
    ARKStepGetNumNonlinSolvConvFails(mem, &r.ncf);
    return r;
  }

  // C callbacks: no exception may cross them (OdeSystem's methods are noexcept). Rhs, Roots
  // and ErrHandler are sundials_common.h's, shared with CVODE's integrator.
  /// The Newton matrix A = I - gamma J (no mass matrix). ARKODE says by `jok` whether its J may
  /// be reused; after a restart it says no although only held inputs jumped, so the kept J is
  /// used then if it is younger than jac_age_max steps. Any other request for a new J (a Newton
  /// failure, the age limit in ARKODE's own count) is honoured.
  static int LinSys(sunrealtype t, N_Vector y, N_Vector fy, SUNMatrix A, SUNMatrix, sunbooleantype jok,
                    sunbooleantype* jcur, sunrealtype gamma, void* user, N_Vector, N_Vector, N_Vector) {
    Impl& d = *static_cast<Impl*>(user);
    const long nst = d.Steps();
    const bool keep = d.have_J && (jok || (d.restarted && d.keep_at_restart && nst - d.nst_at_J < d.jac_age_max));
    d.restarted = false;
    if (!keep) {
      const int rc = d.sys->CalcJacobian(t, N_VGetArrayPointer(y), N_VGetArrayPointer(fy), d.J.data());
      if (rc != 0) return rc;
      ++d.jac_evals;
      d.have_J = true;
      d.nst_at_J = nst;
    }
    *jcur = keep ? SUNFALSE : SUNTRUE;
    double* a = SUNDenseMatrix_Data(A);
    const int nn = d.n * d.n;
    for (int k = 0; k < nn; ++k) a[k] = -gamma * d.J[k];
    for (int i = 0; i < d.n; ++i) a[i * d.n + i] += 1.0;
    return 0;
  }

  void FreeMemory() {
    if (mem) {
      if (erk) ERKStepFree(&mem);
      else ARKStepFree(&mem);
    }
    mem = nullptr;
    if (LS) SUNLinSolFree(LS);
    LS = nullptr;
    if (A) SUNMatDestroy(A);
    A = nullptr;
  }

  ~Impl() {
    FreeMemory();
    if (atol) N_VDestroy(atol);
    if (out) N_VDestroy(out);
    if (y) N_VDestroy(y);
    if (ctx) SUNContext_Free(&ctx);
  }
};

namespace {

/// The table name of options for its method, checked against RkTableNames.
std::string TableOf(const SolverOptions& o) {
  const std::string name = o.rk_table.empty() ? DefaultRkTable(o.method) : o.rk_table;
  const std::vector<std::string>& names = RkTableNames(o.method);
  if (std::find(names.begin(), names.end(), name) == names.end()) {
    std::string allowed;
    for (const std::string& s : names) allowed += (allowed.empty() ? "" : ", ") + s;
    throw std::invalid_argument("solver.rk_table = '" + name + "' is not a table of solver.method = " +
                                MethodName(o.method) + " (allowed: " + allowed + ")");
  }
  return name;
}

}  // namespace

ArkodeIntegrator::ArkodeIntegrator(OdeSystem& sys, const SolverOptions& options)
    : impl_(std::make_unique<Impl>()), options_(options) {
  Impl& d = *impl_;
  if (options.method != Method::kErk && options.method != Method::kDirk)
    throw std::invalid_argument(std::string("ArkodeIntegrator: solver.method = ") + MethodName(options.method) +
                                " is not ARKODE's (erk, dirk; MakeIntegrator picks the integrator)");
  TableOf(options);  // refused before anything is allocated
  d.sys = &sys;
  d.method = options.method;
  d.erk = options.method == Method::kErk;
  d.n = sys.size();
  Check(SUNContext_Create(nullptr, &d.ctx), "SUNContext_Create");
  d.y = CheckPtr(N_VNew_Serial(d.n, d.ctx), "N_VNew_Serial");
  d.atol = CheckPtr(N_VNew_Serial(d.n, d.ctx), "N_VNew_Serial");
  d.out = CheckPtr(N_VMake_Serial(d.n, nullptr, d.ctx), "N_VMake_Serial");
  N_VConst(0.0, d.y);
  d.J.assign(static_cast<size_t>(d.n) * d.n, 0.0);
}

ArkodeIntegrator::~ArkodeIntegrator() = default;

int ArkodeIntegrator::size() const { return impl_->n; }
std::string ArkodeIntegrator::linear_solver_name() const { return impl_->ls_name; }
const std::string& ArkodeIntegrator::table() const { return impl_->table; }

// About 110 lines: ERKStep's and ARKStep's set-up side by side, call for call, so that a
// setting given to one method and not the other shows.
void ArkodeIntegrator::Reset(double t0, const double* z0, const SolverOptions& options) {
  Impl& d = *impl_;
  if (options.method != options_.method)
    throw std::invalid_argument("ArkodeIntegrator::Reset: the method cannot change after construction");
  if (d.mem && options.linear_solver != options_.linear_solver)
    throw std::invalid_argument("ArkodeIntegrator::Reset: the linear solver cannot change after the first run");
  const std::string table = TableOf(options);
  if (options.atol.size() != 1 && static_cast<int>(options.atol.size()) != d.n)
    throw std::invalid_argument("ArkodeIntegrator::Reset: atol must have 1 or " + std::to_string(d.n) + " values");
  options_ = options;
  double* y = N_VGetArrayPointer(d.y);
  for (int i = 0; i < d.n; ++i) y[i] = z0[i];
  const bool erk = d.erk;
  if (d.mem == nullptr || table != d.table) {
    // A new table may have more stages than the memory was made for: new memory (once per
    // table, not per run).
    d.FreeMemory();
    d.mem = CheckPtr(erk ? ERKStepCreate(&detail::Rhs<Impl>, t0, d.y, d.ctx) : ARKStepCreate(nullptr, &detail::Rhs<Impl>, t0, d.y, d.ctx),
                     erk ? "ERKStepCreate" : "ARKStepCreate");
    d.stop_set = false;
    if (erk) {
      Check(ERKStepSetErrHandlerFn(d.mem, &detail::ErrHandler<Impl>, &d), "ERKStepSetErrHandlerFn");
      Check(ERKStepSetUserData(d.mem, &d), "ERKStepSetUserData");
      d.ls_name = "none (explicit)";
    } else {
      Check(ARKStepSetErrHandlerFn(d.mem, &detail::ErrHandler<Impl>, &d), "ARKStepSetErrHandlerFn");
      Check(ARKStepSetUserData(d.mem, &d), "ARKStepSetUserData");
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
      Check(ARKStepSetLinearSolver(d.mem, d.LS, d.A), "ARKStepSetLinearSolver");
    }
    ARKodeButcherTable B = CheckPtr(LoadTable(d.method, table), "ARKodeButcherTable_Load");
    const int flag = erk ? ERKStepSetTable(d.mem, B) : ARKStepSetTables(d.mem, B->q, B->p, B, nullptr);
    ARKodeButcherTable_Free(B);
    Check(flag, erk ? "ERKStepSetTable" : "ARKStepSetTables");
    d.table = table;
  } else {
    Check(erk ? ERKStepReInit(d.mem, &detail::Rhs<Impl>, t0, d.y) : ARKStepReInit(d.mem, nullptr, &detail::Rhs<Impl>, t0, d.y),
          erk ? "ERKStepReInit" : "ARKStepReInit");
  }
  // The root functions (their number and directions may differ from the last run's).
  const int nr = d.sys->root_count();
  std::vector<int> dir(nr);
  for (int i = 0; i < nr; ++i) dir[i] = d.sys->root_direction(i);
  if (erk) {
    Check(ERKStepRootInit(d.mem, nr, nr > 0 ? &detail::Roots<Impl> : nullptr), "ERKStepRootInit");
    if (nr > 0) {
      Check(ERKStepSetRootDirection(d.mem, dir.data()), "ERKStepSetRootDirection");
      Check(ERKStepSetNoInactiveRootWarn(d.mem), "ERKStepSetNoInactiveRootWarn");
    }
  } else {
    Check(ARKStepRootInit(d.mem, nr, nr > 0 ? &detail::Roots<Impl> : nullptr), "ARKStepRootInit");
    if (nr > 0) {
      Check(ARKStepSetRootDirection(d.mem, dir.data()), "ARKStepSetRootDirection");
      Check(ARKStepSetNoInactiveRootWarn(d.mem), "ARKStepSetNoInactiveRootWarn");
    }
  }
  if (d.stop_set) {  // a stop time of an earlier run must not stop this one
    Check(erk ? ERKStepSetStopTime(d.mem, t0 + 1e300) : ARKStepSetStopTime(d.mem, t0 + 1e300), "SetStopTime");
    d.stop_set = false;
  }
  if (options.atol.size() == 1) {
    Check(erk ? ERKStepSStolerances(d.mem, options.rtol, options.atol[0])
              : ARKStepSStolerances(d.mem, options.rtol, options.atol[0]),
          "SStolerances");
  } else {
    double* a = N_VGetArrayPointer(d.atol);
    for (int i = 0; i < d.n; ++i) a[i] = options.atol[i];
    Check(erk ? ERKStepSVtolerances(d.mem, options.rtol, d.atol) : ARKStepSVtolerances(d.mem, options.rtol, d.atol),
          "SVtolerances");
  }
  Check(erk ? ERKStepSetMaxStep(d.mem, options.max_step) : ARKStepSetMaxStep(d.mem, options.max_step), "SetMaxStep");
  Check(erk ? ERKStepSetInitStep(d.mem, options.initial_step) : ARKStepSetInitStep(d.mem, options.initial_step),
        "SetInitStep");
  Check(erk ? ERKStepSetMaxNumSteps(d.mem, options.max_total_steps) : ARKStepSetMaxNumSteps(d.mem, options.max_total_steps),
        "SetMaxNumSteps");
  if (!erk) {
    d.own_jacobian = options.analytic_jacobian && d.sys->has_jacobian();
    if (d.own_jacobian) {
      Check(ARKStepSetLinSysFn(d.mem, &Impl::LinSys), "ARKStepSetLinSysFn");
    } else {
      Check(ARKStepSetLinSysFn(d.mem, nullptr), "ARKStepSetLinSysFn");
      Check(ARKStepSetJacFn(d.mem, nullptr), "ARKStepSetJacFn");  // NULL: difference quotients
    }
    // The tuning knobs; a value <= 0 restores ARKODE's default (as ARKODE itself defines them).
    Check(ARKStepSetJacEvalFrequency(d.mem, options.jac_eval_frequency), "ARKStepSetJacEvalFrequency");
    Check(ARKStepSetLSetupFrequency(d.mem, options.lsetup_frequency), "ARKStepSetLSetupFrequency");
    Check(ARKStepSetNonlinConvCoef(d.mem, options.nonlin_conv_coef > 0.0 ? options.nonlin_conv_coef : 0.1),
          "ARKStepSetNonlinConvCoef");
    Check(ARKStepSetMaxNonlinIters(d.mem, options.max_nonlin_iters > 0 ? options.max_nonlin_iters : 3),
          "ARKStepSetMaxNonlinIters");
    d.jac_age_max = options.jac_eval_frequency > 0 ? options.jac_eval_frequency : 51;
    d.keep_at_restart = options.keep_jacobian_at_restart;
  }
  d.have_J = false;
  d.restarted = false;
  d.jac_evals = 0;
  d.nst_at_J = 0;
  d.evolved = false;
  d.h_full = 0.0;
  d.last_error.clear();
}

AdvanceResult ArkodeIntegrator::AdvanceTo(double tout, double* z) {
  Impl& d = *impl_;
  // The step budget is for the whole run: give this call what is left of it.
  const long left = options_.max_total_steps - d.Steps();
  if (left <= 0) return BudgetExhausted();
  Check(d.erk ? ERKStepSetMaxNumSteps(d.mem, left) : ARKStepSetMaxNumSteps(d.mem, left), "SetMaxNumSteps");
  double t = 0.0;
  const int flag = d.erk ? ERKStepEvolve(d.mem, tout, d.y, &t, ARK_NORMAL) : ARKStepEvolve(d.mem, tout, d.y, &t, ARK_NORMAL);
  d.evolved = true;
  const double* y = N_VGetArrayPointer(d.y);
  for (int i = 0; i < d.n; ++i) z[i] = y[i];
  AdvanceResult r;
  Classify(flag, t, &r);
  return r;
}

AdvanceResult ArkodeIntegrator::Step(double tout) {
  Impl& d = *impl_;
  if (d.Steps() >= options_.max_total_steps) return BudgetExhausted();
  double t = 0.0;
  const int flag =
      d.erk ? ERKStepEvolve(d.mem, tout, d.y, &t, ARK_ONE_STEP) : ARKStepEvolve(d.mem, tout, d.y, &t, ARK_ONE_STEP);
  d.evolved = true;
  AdvanceResult r;
  Classify(flag, t, &r);
  if (!d.erk && r.kind != AdvanceResult::Kind::kFailure && !r.tstop) ARKStepGetLastStep(d.mem, &d.h_full);
  return r;
}

bool ArkodeIntegrator::Interpolate(double t, double* z) {
  Impl& d = *impl_;
  N_VSetArrayPointer(z, d.out);  // no copy, no allocation
  const int flag = d.erk ? ERKStepGetDky(d.mem, t, 0, d.out) : ARKStepGetDky(d.mem, t, 0, d.out);
  return flag == ARK_SUCCESS;
}

AdvanceResult ArkodeIntegrator::BudgetExhausted() const {
  const Impl& d = *impl_;
  double t = 0.0;
  if (d.erk) ERKStepGetCurrentTime(d.mem, &t);
  else ARKStepGetCurrentTime(d.mem, &t);
  return detail::BudgetExhausted(kArkodeCodes, FlagName(d.erk, ARK_TOO_MUCH_WORK), t, options_.max_total_steps);
}

void ArkodeIntegrator::Classify(int flag, double t, AdvanceResult* out) const {
  const Impl& d = *impl_;
  auto roots = [&](int* r) {
    if (d.erk) ERKStepGetRootInfo(d.mem, r);
    else ARKStepGetRootInfo(d.mem, r);
  };
  detail::Classify(flag, t, kArkodeCodes, d.sys->root_count(), roots, [&] { return FlagName(d.erk, flag); },
                   d.last_error, options_.max_total_steps, out);
}

SolverStats ArkodeIntegrator::stats() const {
  const Impl& d = *impl_;
  SolverStats s;
  s.method = options_.method;
  if (d.mem == nullptr || !d.evolved) return s;  // before the run's first step: nothing yet
  const Raw r = d.ReadRaw();
  s.steps = r.steps;
  s.rhs_evals = r.rhs;
  s.lin_rhs_evals = r.lin_rhs;
  s.jac_evals = d.own_jacobian ? d.jac_evals : r.jac;
  s.err_test_fails = r.etf;
  s.nonlin_iters = r.nni;
  s.nonlin_conv_fails = r.ncf;
  if (d.erk) ERKStepGetLastStep(d.mem, &s.last_step);
  else ARKStepGetLastStep(d.mem, &s.last_step);
  return s;
}

void ArkodeIntegrator::SetStopTime(double t_stop) {
  Impl& d = *impl_;
  Check(d.erk ? ERKStepSetStopTime(d.mem, t_stop) : ARKStepSetStopTime(d.mem, t_stop), "SetStopTime");
  d.stop_set = true;
}

void ArkodeIntegrator::Restart(double t0, const double* z0) {
  Impl& d = *impl_;
  double* y = N_VGetArrayPointer(d.y);
  for (int i = 0; i < d.n; ++i) y[i] = z0[i];
  Check(d.erk ? ERKStepReset(d.mem, t0, d.y) : ARKStepReset(d.mem, t0, d.y), d.erk ? "ERKStepReset" : "ARKStepReset");
  // The first step after the event (measured, docs/hybrid-methods.md):
  //   erk   ARKODE's own after *StepReset: one step per 0.5 ms segment of the 2 kHz hold (the
  //         last step, or the one planned after the last full step, made it two);
  //   dirk  the last step that a stop time did not cut short: after a bare ARKStepReset, or
  //         with the last (cut) step or the planned one, some steps that ended on a stop time
  //         were off by 1e-6 at rtol 1e-9 (tests/solver: RestartsKeepAccuracyAndLandOnEveryStop).
  double h = d.erk ? 0.0 : d.h_full;
  if (options_.max_step > 0.0) h = std::min(h, options_.max_step);
  if (h > 0.0) Check(ARKStepSetInitStep(d.mem, h), "ARKStepSetInitStep");
  d.restarted = true;
}

namespace {
bool SameTable(ARKodeButcherTable a, ARKodeButcherTable b) {
  if (a->stages != b->stages || a->q != b->q || a->p != b->p) return false;
  const int s = a->stages;
  for (int i = 0; i < s; ++i) {
    if (a->c[i] != b->c[i] || a->b[i] != b->b[i]) return false;
    if ((a->d == nullptr) != (b->d == nullptr) || (a->d && a->d[i] != b->d[i])) return false;
    for (int j = 0; j < s; ++j)
      if (a->A[i][j] != b->A[i][j]) return false;
  }
  return true;
}
}  // namespace

std::pair<int, int> ArkodeTableIds(Method m) {
  if (m == Method::kErk) return {ARKODE_MIN_ERK_NUM, ARKODE_MAX_ERK_NUM};
  if (m == Method::kDirk) return {ARKODE_MIN_DIRK_NUM, ARKODE_MAX_DIRK_NUM};
  return {0, -1};
}

RkTableInfo ArkodeTableInfo(Method m, const std::string& name) {
  RkTableInfo info;
  if (m != Method::kErk && m != Method::kDirk) return info;
  ARKodeButcherTable B = LoadTable(m, name);
  if (B == nullptr) return info;
  info.stages = B->stages;
  info.order = B->q;
  info.embedding = B->d != nullptr ? B->p : 0;
  const auto [first, last] = ArkodeTableIds(m);
  for (int id = first; id <= last && info.id < 0; ++id) {
    ARKodeButcherTable T = m == Method::kErk ? ARKodeButcherTable_LoadERK(static_cast<ARKODE_ERKTableID>(id))
                                             : ARKodeButcherTable_LoadDIRK(static_cast<ARKODE_DIRKTableID>(id));
    if (T != nullptr && SameTable(B, T)) info.id = id;
    ARKodeButcherTable_Free(T);
  }
  ARKodeButcherTable_Free(B);
  return info;
}

}  // namespace atc::solver
