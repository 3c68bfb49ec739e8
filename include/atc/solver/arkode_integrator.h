#pragma once
/// @file
/// Layer 6 (solver): SUNDIALS ARKODE's one-step Runge-Kutta methods behind the Integrator
/// interface (integrator.h). The ARKODE headers stand behind this one (the .cc only).
///
///   erk   ERKStep: an explicit table (RkTableNames(Method::kErk)); no Jacobian, no Newton.
///   dirk  ARKStep with f implicit: a diagonally implicit table; Newton on each stage with the
///         system's Jacobian and the same linear solvers as CVODE (the compile-time LU or
///         SUNDIALS' dense one).
///
/// A restart after an event is *StepReset: the stage values and the error history of the step
/// controller are per step, so a one-step method restarts at its full order. The first step
/// after it: ARKODE's own for erk, the last step not cut short by a stop time for dirk (what
/// was measured accurate and fastest, Restart).
///
/// What ARKODE 6.4.1 permits at a restart, measured (docs/hybrid-methods.md): ARKStepReset keeps
/// the counters, the linear solver and its matrix, but the first Newton setup after it asks for a
/// new Jacobian (its `jok` is false whatever ARKStepSetJacEvalFrequency and
/// ARKStepSetLSetupFrequency say). The integrated states are continuous at an event (only the
/// held inputs jump), so this integrator gives ARKStep the Newton matrix itself
/// (ARKStepSetLinSysFn): M = I - gamma J from the Jacobian it keeps, evaluated again only when
/// ARKODE asks for reasons other than the restart (a Newton failure, solver.jac_eval_frequency
/// steps) or when that Jacobian is solver.jac_eval_frequency steps old.
///
/// Order of use as CvodeIntegrator's: construct once, Reset per run (ReInit after the first),
/// Step / Interpolate / SetStopTime / Restart within it.

#include <memory>
#include <string>
#include <utility>

#include "atc/solver/cvode_integrator.h"
#include "atc/solver/integrator.h"

namespace atc::solver {

class ArkodeIntegrator final : public Integrator {
 public:
  /// For options.method = erk or dirk and its options.rk_table (validated: std::invalid_argument
  /// names the allowed tables). Throws std::runtime_error naming the SUNDIALS call that failed.
  ArkodeIntegrator(OdeSystem& sys, const SolverOptions& options);
  ~ArkodeIntegrator() override;
  ArkodeIntegrator(const ArkodeIntegrator&) = delete;
  ArkodeIntegrator& operator=(const ArkodeIntegrator&) = delete;

  void Reset(double t0, const double* z0, const SolverOptions& options) override;
  AdvanceResult AdvanceTo(double tout, double* z) override;
  AdvanceResult Step(double tout) override;
  /// t in [t_n - h, t_n] of the last step: ARKODE's Hermite interpolant (*StepGetDky, order 0).
  bool Interpolate(double t, double* z) override;
  void SetStopTime(double t_stop) override;
  /// *StepReset at (t0, z0): no allocation, the counters go on, the Jacobian is kept (dirk).
  void Restart(double t0, const double* z0) override;
  SolverStats stats() const override;
  const SolverOptions& options() const override { return options_; }
  int size() const override;
  std::string linear_solver_name() const override;
  /// The Butcher table in use, ARKODE's name (e.g. "ARKODE_DORMAND_PRINCE_7_4_5").
  const std::string& table() const;

 private:
  AdvanceResult BudgetExhausted() const;
  void Classify(int flag, double t, AdvanceResult* out) const;

  struct Impl;
  std::unique_ptr<Impl> impl_;
  SolverOptions options_;
};

/// ARKODE's own description of one of its built-in tables, for checking RkTableNames against
/// ARKODE's loaders by ID: `id` is the ID whose table equals the one loaded by name (-1: none).
struct RkTableInfo {
  int id = -1;
  int stages = 0;
  int order = 0;      ///< q, the method's order
  int embedding = 0;  ///< p, the embedded method's order (0: none, no adaptive step)
};
/// The table `name` of method m (erk or dirk), as ARKODE loads it by name; id -1 if it has none.
RkTableInfo ArkodeTableInfo(Method m, const std::string& name);
/// ARKODE's IDs of the method's tables: [first, last] (ARKODE_MIN_ERK_NUM .. ARKODE_MAX_ERK_NUM,
/// or the DIRK ones).
std::pair<int, int> ArkodeTableIds(Method m);

}  // namespace atc::solver
