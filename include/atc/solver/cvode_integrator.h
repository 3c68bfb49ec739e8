#pragma once
/// @file
/// Layer 6 (solver): a reusable SUNDIALS CVODES integrator (CVODES is CVODE with forward
/// sensitivities and quadratures; the state's algorithm is CVODE's). The only header of the
/// project that the SUNDIALS headers stand behind (they are included in the .cc only).
///
/// Order of use: construct once (context, vectors, CVodeCreate, linear solver), then for each
/// run Reset (CVodeInit the first time, CVodeReInit after), then either AdvanceTo each output
/// time (CV_NORMAL: the solver steps past and interpolates at its accepted states), or Step
/// (CV_ONE_STEP) and Interpolate at every output time the step covered. Step/Interpolate is
/// what the simulator uses: the output grid then costs one interpolation per sample and never
/// changes the steps the solver takes (they are those of a single CVode call to t_final).
///
/// Forward sensitivities and quadratures (OdeSystem's optional callbacks), per run, after Reset:
/// StartQuadratures (CVodeQuadInit the first time, CVodeQuadReInit after), then
/// StartSensitivities (CVodeSensInit / CVodeSensReInit, and CVodeQuadSensInit / ReInit when
/// quadratures are on), or neither: a run that starts neither has them off (CVodeSensToggleOff;
/// quadratures freed), so a bare run after a sensitivity run is the bare algorithm. Error
/// control is on for all of them, the sensitivities' tolerances those of the state divided by
/// |p_i| (CVodeSetSensParams pbar, CVodeSensEEtolerances). Restart re-initializes whatever is
/// on (CVodeReInit, then CVodeSensReInit, CVodeQuadReInit, CVodeQuadSensReInit) from values the
/// caller gives, usually interpolated at the event time: CVodeReInit alone leaves the
/// sensitivities' and quadratures' histories as they were at the solver's last internal time,
/// which is past a root.

#include <memory>
#include <string>
#include <vector>

#include "atc/solver/integrator.h"
#include "atc/solver/ode_system.h"

namespace atc::solver {

/// solver.method: CVODE's bdf and adams (CvodeIntegrator), ARKODE's erk and dirk
/// (ArkodeIntegrator, arkode_integrator.h), or auto (one of them per run: integrator.h).
enum class Method : int { kBdf, kAdams, kErk, kDirk, kAuto };

/// The largest system the compile-time LU (LinearSolver::kFixed) serves.
inline constexpr int kMaxFixedSize = 16;

/// The linear solver of CVODE's Newton iteration (the matrix is always SUNDIALS' dense one).
enum class LinearSolver {
  kFixed,  ///< LU with partial pivoting, sizes fixed at compile time (systems of 1 to kMaxFixedSize states; others are refused)
  kDense,  ///< SUNDIALS' own dense LU (SUNLinSol_Dense), any size
};

struct SolverOptions {
  Method method = Method::kBdf;
  double rtol = 1e-8;
  /// One value for every component, or one per component (size() of the system).
  std::vector<double> atol{1e-8};
  double max_step = 0.0;        ///< 0: no limit
  double initial_step = 0.0;    ///< 0: CVODE's own estimate
  int max_order = 0;            ///< 0: the method's maximum (5 for BDF, 12 for Adams)
  long max_total_steps = 1000000;  ///< over the whole run, not per CVode() call
  /// Use the system's own Jacobian (OdeSystem::CalcJacobian) if it has one; otherwise CVODE's
  /// difference quotients.
  bool analytic_jacobian = true;
  /// kFixed serves systems of 1 to kMaxFixedSize states; a larger one is refused (thrown).
  LinearSolver linear_solver = LinearSolver::kFixed;
  // CVODE's tuning knobs; 0 (false) keeps CVODE's own default, given in brackets.
  long jac_eval_frequency = 0;   ///< steps between Jacobian evaluations, CVodeSetJacEvalFrequency [51]
  long lsetup_frequency = 0;     ///< steps between linear-solver setups, CVodeSetLSetupFrequency [20]
  double nonlin_conv_coef = 0.0; ///< Newton convergence test coefficient, CVodeSetNonlinConvCoef [0.1]
  int max_nonlin_iters = 0;      ///< Newton iterations per attempt, CVodeSetMaxNonlinIters [3]
  bool stab_lim_det = false;     ///< BDF stability limit detection, CVodeSetStabLimDet [off]
  /// erk, dirk: ARKODE's Butcher table by name (RkTableNames); "": the method's DefaultRkTable.
  std::string rk_table;
  /// auto: the events the run declares, per second (held-input updates that stop and restart
  /// the integrator; 0: none). Read by ChooseMethod only.
  double event_rate_hz = 0.0;
  /// auto: the stiffness of the run's loop, 1/s (the spectral radius of its Jacobian); 0: let
  /// ChooseMethod measure it on the system at the run's start. Read by ChooseMethod only.
  double stiffness_hz = 0.0;
  /// dirk: keep the Jacobian across Restart (ArkodeIntegrator); false: what ARKODE does by
  /// itself, a new one at the first Newton setup after every restart (solver.jacobian_at_restart).
  bool keep_jacobian_at_restart = true;
};

/// Counters of the last run (since Reset, over every Restart).
struct SolverStats {
  long steps = 0;
  long rhs_evals = 0;          ///< by the integrator itself
  long lin_rhs_evals = 0;      ///< by the difference-quotient Jacobian
  long jac_evals = 0;
  long err_test_fails = 0;
  long nonlin_iters = 0;
  long nonlin_conv_fails = 0;
  double last_step = 0.0;
  Method method = Method::kBdf;  ///< the method that ran (with auto: the one it chose)
};

/// The corrector of the sensitivity equations (CVodeSensInit's ism).
enum class SensitivityCorrector {
  kStaggered,     ///< CV_STAGGERED: the state's Newton iteration first, then all sensitivities
  kSimultaneous,  ///< CV_SIMULTANEOUS: one Newton iteration over the state and the sensitivities
};

/// How the sensitivities are integrated (StartSensitivities).
struct SensitivityOptions {
  SensitivityCorrector corrector = SensitivityCorrector::kStaggered;
  /// |p_i|, or another positive magnitude of parameter i (one per parameter): the sensitivity
  /// s_i = dz/dp_i is controlled with the state's rtol and atol / pbar_i (CVodeSensEEtolerances),
  /// so that p_i s_i, the change of z per relative change of p_i, is as accurate as z.
  std::vector<double> pbar;
  /// TESTING ONLY: Restart re-initializes the state alone (CVodeReInit), leaving the
  /// sensitivities' and quadratures' histories stale (the trap the re-inits avoid), so that a
  /// test can show it is caught.
  bool testing_state_only_restart = false;
};

/// Counters of the sensitivities and quadratures of the last run (since Reset, over every Restart).
struct SensitivityStats {
  long sens_rhs_evals = 0;       ///< calls of the sensitivity right-hand side (CVodeGetSensStats nfSevals)
  long sens_err_test_fails = 0;  ///< steps rejected for the sensitivities' error
  long sens_lin_setups = 0;
  long sens_nonlin_iters = 0;
  long sens_nonlin_conv_fails = 0;
  long quad_rhs_evals = 0;
  long quad_err_test_fails = 0;
  long quad_sens_rhs_evals = 0;
  long quad_sens_err_test_fails = 0;
  long restarts = 0;             ///< Restart calls
};

/// What one AdvanceTo ended with.
struct AdvanceResult {
  enum class Kind { kReached, kRoot, kFailure };
  Kind kind = Kind::kReached;
  double t = 0.0;              ///< time of the returned state
  int flag = 0;                ///< CVODE's return flag
  std::string flag_name;       ///< e.g. "CV_TOO_MUCH_WORK" (failures only)
  std::string message;         ///< CVODE's last error message (failures only)
  std::vector<int> roots;      ///< per root function: 0, or the crossing direction
  bool tstop = false;          ///< kReached at the stop time (SetStopTime)
};

class CvodeIntegrator final : public Integrator {
 public:
  /// Allocates everything for systems of sys.size() states. Throws std::runtime_error naming
  /// the SUNDIALS call that failed.
  CvodeIntegrator(OdeSystem& sys, const SolverOptions& options);
  ~CvodeIntegrator();
  CvodeIntegrator(const CvodeIntegrator&) = delete;
  CvodeIntegrator& operator=(const CvodeIntegrator&) = delete;

  /// Starts a run at (t0, z0) with these options (the method must be the constructor's).
  void Reset(double t0, const double* z0, const SolverOptions& options) override;
  /// Integrates to tout or to the first root, writing the state at the returned time into z.
  AdvanceResult AdvanceTo(double tout, double* z) override;
  /// Takes one internal step towards tout (CV_ONE_STEP), or stops at a root inside it. The
  /// returned t is the end of the step (or the root). tout must stay the same for a whole run:
  /// CVODE uses it for the initial step size and the direction only.
  AdvanceResult Step(double tout) override;
  /// The solution at t, from the interpolant of the last step: t must lie in that step,
  /// [t_n - h, t_n] (CVodeGetDky, order 0). Returns false if it does not.
  bool Interpolate(double t, double* z) override;
  /// Ends the step that would pass t_stop exactly at t_stop (the next Step returns there, as
  /// kReached with `tstop` set); one stop at a time, cleared when reached.
  void SetStopTime(double t_stop) override;
  /// Starts again at (t0, z0) after a discontinuity of f (an event), with the same options and
  /// root functions: CVodeReInit (no allocation), the last step size as the first step.
  /// stats() and the step budget go on counting over the whole run.
  /// With sensitivities or quadratures on, those are re-initialized too (CVodeSensReInit,
  /// CVodeQuadReInit, CVodeQuadSensReInit) from their values interpolated at t0.
  void Restart(double t0, const double* z0) override;
  /// Restart with the sensitivities s0 (ns x size(), parameter-major: s_i at s0 + i size()), the
  /// quadratures q0 and their sensitivities qs0 (ns x quadrature_count(), parameter-major) at t0,
  /// for those that are on (the others' pointers may be null).
  void Restart(double t0, const double* z0, const double* s0, const double* q0, const double* qs0);

  /// Starts the system's quadratures at q(t0) = q0 (quadrature_count() numbers), with error
  /// control at the state's rtol and these absolute tolerances (one, or one per quadrature).
  /// After Reset, before StartSensitivities.
  void StartQuadratures(const double* q0, const std::vector<double>& atol);
  /// Starts ns forward sensitivities at s(t0) = s0 (parameter-major), with error control; with
  /// quadratures on, their sensitivities too, at qs0 (parameter-major; null: zero). After
  /// Reset (and StartQuadratures). The first call allocates CVODES's sensitivity memory; later
  /// calls with the same ns do not.
  void StartSensitivities(int ns, const double* s0, const double* qs0, const SensitivityOptions& options);
  /// Whether sensitivities (quadratures) are on in this run.
  bool sensitivities_on() const;
  bool quadratures_on() const;
  int sensitivity_count() const;
  /// s(t) of the last step (CVodeGetSensDky), parameter-major; false if t is outside it.
  bool InterpolateSensitivities(double t, double* s);
  /// Q(t) of the last step (CVodeGetQuadDky); false if t is outside it.
  bool InterpolateQuadratures(double t, double* q);
  /// dQ/dp(t) of the last step (CVodeGetQuadSensDky), parameter-major; false if t is outside it.
  bool InterpolateQuadratureSensitivities(double t, double* qs);
  /// The sensitivities' and quadratures' counters since Reset, over every Restart.
  SensitivityStats sensitivity_stats() const;
  /// The run's counters since Reset, over every Restart.
  SolverStats stats() const override;
  const SolverOptions& options() const override { return options_; }
  int size() const override;
  /// The linear solver actually made, e.g. "fixed LU 15x15" or "SUNDIALS dense LU" ("" before
  /// the first Reset).
  std::string linear_solver_name() const override;

  /// "6.4.1", the library's own version string.
  static std::string SundialsVersion();

 private:
  AdvanceResult BudgetExhausted() const;
  void Classify(int flag, double t, AdvanceResult* out) const;
  void PrepareStep();  // turns off what this run did not start
  void RestartWith(double t0, const double* z0);  // the re-inits, from the vectors they read

  struct Impl;
  std::unique_ptr<Impl> impl_;
  SolverOptions options_;
};

}  // namespace atc::solver
