#pragma once
/// @file
/// Layer 6 (solver): the integrator as the simulator sees it, whatever the method. One
/// interface, three implementations:
///   CvodeIntegrator   (cvode_integrator.h)   bdf, adams: CVODE's linear multistep methods
///   ArkodeIntegrator  (arkode_integrator.h)  erk, dirk: ARKODE's one-step Runge-Kutta methods
///                                            (ERKStep, and ARKStep with f implicit)
///   auto              (MakeIntegrator)       one of them per run, by the rule of ChooseMethod
/// Each integrates the same OdeSystem, stops exactly at stop times, restarts after an event,
/// finds the system's roots, interpolates inside its last step (dense output), counts its work
/// over the whole run and keeps to one step budget for it. What differs is what a restart costs
/// (docs/hybrid-methods.md): a multistep method loses its history and starts again at order 1;
/// a one-step method has no history to lose and restarts at its full order.
///
/// The options, statistics and results (SolverOptions, SolverStats, AdvanceResult, Method) are
/// declared in settings.h, the solver's vocabulary.
/// One virtual call per solver call (a step, an interpolation), never per scalar.

#include <memory>
#include <string>
#include <vector>

#include "atc/solver/ode_system.h"
#include "atc/solver/settings.h"

namespace atc::solver {

class Integrator {
 public:
  virtual ~Integrator() = default;
  /// Starts a run at (t0, z0) with these options (the method must be the constructor's).
  virtual void Reset(double t0, const double* z0, const SolverOptions& options) = 0;
  /// Integrates to tout or to the first root, writing the state at the returned time into z.
  virtual AdvanceResult AdvanceTo(double tout, double* z) = 0;
  /// Takes one internal step towards tout, or stops at a root inside it; the returned t is the
  /// end of the step (or the root). tout stays the same for a whole run.
  virtual AdvanceResult Step(double tout) = 0;
  /// The solution at t from the interpolant of the last step: t must lie in that step. Returns
  /// false if it does not.
  virtual bool Interpolate(double t, double* z) = 0;
  /// Ends the step that would pass t_stop exactly at t_stop (the next Step returns there, as
  /// kReached with `tstop` set); one stop at a time.
  virtual void SetStopTime(double t_stop) = 0;
  /// Starts again at (t0, z0) after a discontinuity of f (an event), with the same options and
  /// root functions. stats() and the step budget go on counting over the whole run.
  virtual void Restart(double t0, const double* z0) = 0;
  /// The run's counters since Reset, over every Restart, and the method that ran.
  virtual SolverStats stats() const = 0;
  virtual const SolverOptions& options() const = 0;
  virtual int size() const = 0;
  /// The linear solver actually made ("" before the first Reset; "none" for an explicit method).
  virtual std::string linear_solver_name() const = 0;
};

/// The integrator of options.method for sys: CVODE for bdf and adams, ARKODE for erk and dirk,
/// and for auto one that picks either per run (at Reset, by ChooseMethod). Throws
/// std::invalid_argument for an rk_table the method does not have.
std::unique_ptr<Integrator> MakeIntegrator(OdeSystem& sys, const SolverOptions& options);

/// What `auto` measured and chose at the start of a run.
struct MethodChoice {
  Method method;
  double spectral_radius = 0.0;  ///< rho, 1/s (0: not measured)
  double stiffness_per_segment = 0.0;  ///< rho / event_rate_hz (0: no events)
};
/// The rule of solver.method = auto (docs/hybrid-methods.md, where the measurements are):
///   no declared events (options.event_rate_hz = 0)  -> bdf: a continuous run, where BDF's
///                                                      high order and large steps win
///   else, with rho = options.stiffness_hz, or if 0 the spectral radius of ∂f/∂z at (t0, z0),
///   and Delta = 1 / event_rate_hz the time between events:
///     rho Delta <= kAutoExplicitLimit  -> erk: every event costs BDF a restart at order 1, and
///                                         the explicit method's steps, bounded by its stability
///                                         (about 3.3 / rho for Dormand-Prince), are fewer
///     otherwise                        -> bdf: events are rare against the loop's fast mode
/// dirk is never chosen: it was slower than erk or bdf in every case measured. Without a
/// Jacobian (OdeSystem::has_jacobian) and no options.stiffness_hz, bdf.
MethodChoice ChooseMethod(OdeSystem& sys, double t0, const double* z0, const SolverOptions& options);
/// The bound on rho Delta up to which auto takes erk (measured, docs/hybrid-methods.md).
extern const double kAutoExplicitLimit;

/// max |eigenvalue| of ∂f/∂z at (t0, z0) (EigenSolver of the system's own Jacobian), 1/s; 0 if
/// the system has no Jacobian or it is not finite there.
double SpectralRadius(OdeSystem& sys, double t0, const double* z0);

/// "bdf", "adams", "erk", "dirk" or "auto".
const char* MethodName(Method m);
/// Whether the method gives CVODES' forward sensitivities (bdf and adams; ARKODE 6.4.1 has none).
bool HasSensitivities(Method m);
/// ARKODE's built-in Butcher tables of the method, by ARKODE's own names, that serve an adaptive
/// step (those with an embedding): erk the explicit tables, dirk the diagonally implicit ones;
/// empty for the other methods.
const std::vector<std::string>& RkTableNames(Method m);
/// The table the method uses when solver.rk_table is not given ("" for bdf, adams, auto).
const char* DefaultRkTable(Method m);

}  // namespace atc::solver
