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
#include "atc/solver/settings.h"

namespace atc::solver {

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
