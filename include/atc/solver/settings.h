#pragma once
/// @file
/// Layer 6 (solver), its vocabulary: the settings, counters and results of the integrators
/// (Method, SolverOptions, SolverStats, SensitivityOptions, SensitivityStats, AdvanceResult),
/// plain data without an integrator or SUNDIALS behind it. experiment::Config names them and
/// MakeSolverOptions returns them, so the layers that hold a Config (io among them) include this
/// header and no integrator (tests/house/include_rules.py: not a solver header for io's rule).
/// The integrators: integrator.h (the interface, MakeIntegrator, the method names),
/// cvode_integrator.h, arkode_integrator.h.

#include <string>
#include <vector>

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

}  // namespace atc::solver
