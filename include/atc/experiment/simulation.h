#pragma once
/// @file
/// Layer 7 (experiment): one simulation of a closed loop, from a RunPlan (experiment/run_plan.h)
/// to a stored sample log (experiment/run_result.h).
///
/// The loop is the plan's model. The states are sampled on the plan's grid t_k = k /
/// output.rate_hz, each one the solver's interpolant over the step that covers t_k (CV_ONE_STEP,
/// then CVodeGetDky): the grid never changes the steps, which are those of one CVode call to
/// t_final. The channels the model declares (x, x_d, tau, V, the claimed V', the law's own) are
/// computed from those states afterwards by the recorder (SampleRecorder, simulation.cc), never
/// logged from inside the right-hand side.
///
/// Cancellation: a Simulator given a flag (SetCancelFlag) checks it between the integrator's
/// steps, every kSamplesPerCancelCheck samples of a step's interpolation, and at every evaluation
/// of the right-hand side (which then fails unrecoverably, so that CVODE returns at once). So a
/// run stops within one evaluation of f (plus the bookkeeping of the step it was in) of the flag
/// being set, with status "cancelled" (docs/architecture.md has the measured bound).

#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "atc/closed_loop/model.h"
#include "atc/experiment/config.h"
#include "atc/experiment/run_plan.h"
#include "atc/experiment/run_result.h"
#include "atc/solver/cvode_integrator.h"
#include "atc/solver/integrator.h"
#include "atc/solver/ode_system.h"

namespace atc::experiment {

/// Samples interpolated between two checks of the cancellation flag within one step.
inline constexpr int kSamplesPerCancelCheck = 4096;

/// A model as the solver sees it (solver::OdeSystem): f, its Jacobian by AD, and the model's
/// stop conditions as root functions (each decreasing through zero). A non-finite f is reported
/// as a recoverable failure, so CVODE first retries with a smaller step; if it gives up, the run
/// is classified non_finite_state.
///
/// The solver integrates the model's integrated states only; a model with held inputs (discrete
/// blocks, closed_loop/effects.h) is evaluated on a full state whose held part is the one
/// SetHeld gave (what the events made it), so that f never reads a stale input. Its kinks
/// (Model::CalcKinks) are root functions after the stops, crossing in either direction.
///
/// With a cancellation flag (SetCancelFlag), f fails unrecoverably (-1) once the flag is set, so
/// that CVODE returns from the step it is in after the current evaluation; cancelled() says so.
class ModelSystem final : public solver::OdeSystem {
 public:
  void Set(const closed_loop::Model& model);
  const closed_loop::Model& model() const { return *model_; }
  bool saw_non_finite() const { return saw_non_finite_; }
  /// The flag f checks (nullptr: none). It is read with relaxed ordering: it carries no data.
  void SetCancelFlag(const std::atomic<bool>* flag) { cancel_ = flag; }
  /// Whether f refused an evaluation because the flag was set (since Set).
  bool cancelled() const { return cancelled_; }
  /// The held inputs from a full state z (model().size() numbers; only its held part is read).
  void SetHeld(const double* z);
  /// The full state buffer the model is evaluated on: its held part is the current one.
  double* full() { return z_.data(); }

  int size() const override { return model_->integrated_size(); }
  int CalcRhs(double t, const double* z, double* zdot) noexcept override;
  bool has_jacobian() const override { return true; }
  int CalcJacobian(double t, const double* z, const double* fz, double* J) noexcept override;
  int root_count() const override { return static_cast<int>(model_->stops().size()) + model_->kink_count(); }
  int root_direction(int i) const override { return i < static_cast<int>(model_->stops().size()) ? -1 : 0; }
  int CalcRoots(double t, const double* z, double* g) noexcept override;

 private:
  const double* Full(const double* z);  // z itself, or the full buffer with z's integrated part
  const closed_loop::Model* model_ = nullptr;
  const std::atomic<bool>* cancel_ = nullptr;
  bool saw_non_finite_ = false;
  bool cancelled_ = false;
  bool held_ = false;
  std::vector<double> z_, f_;
};

/// TESTING ONLY (solver.fault): a decorator that makes a system's right-hand side fail from the
/// first call at t >= fault_time on, so that the production system has no test branch. Two kinds
/// stand for what is not a solver failure: `throw` fails f unrecoverably and then makes the
/// simulator throw std::runtime_error (ThrowIfInjected: the caller of the integrator, in C++,
/// since an exception cannot cross CVODE's C frames), an internal error inside one run; `stall`
/// makes every evaluation of f take kStallSeconds longer while its values stay right, a run that
/// is stuck (about 19 s for a 5 s run at 10 Hz, measured in tests/experiment/sweep_test.cc).
class FaultInjectingSystem final : public solver::OdeSystem {
 public:
  FaultInjectingSystem(solver::OdeSystem& inner, SolverConfig::Fault fault, double fault_time)
      : inner_(inner), fault_(fault), fault_time_(fault_time) {}
  int size() const override { return inner_.size(); }
  int CalcRhs(double t, const double* z, double* zdot) noexcept override;
  bool has_jacobian() const override { return inner_.has_jacobian(); }
  int CalcJacobian(double t, const double* z, const double* fz, double* J) noexcept override {
    return inner_.CalcJacobian(t, z, fz, J);
  }
  int root_count() const override { return inner_.root_count(); }
  int root_direction(int i) const override { return inner_.root_direction(i); }
  int CalcRoots(double t, const double* z, double* g) noexcept override { return inner_.CalcRoots(t, z, g); }
  /// Whether it made f non-finite (solver.fault = nan).
  bool injected_non_finite() const { return injected_nan_; }
  /// solver.fault = throw: throws std::runtime_error once the fault has fired (else nothing).
  void ThrowIfInjected() const;
  static constexpr double kStallSeconds = 0.02;

 private:
  solver::OdeSystem& inner_;
  bool injected_nan_ = false;
  SolverConfig::Fault fault_;
  double fault_time_;
  bool fired_ = false;
};

/// How a run's samples are recorded.
struct RecordOptions {
  /// Called, in order, with each range [k0, k1) of samples of RunResult::log once they are
  /// complete (the states and every channel). An exception it throws stops the calls and is
  /// rethrown by Simulator::Run after the run.
  std::function<void(int k0, int k1)> block;
  int block_samples = 1024;  ///< the size of the ranges (the last one may be shorter)
};

/// Runs simulations. Keeps one CVODE instance and reuses it (CVodeReInit) for every run of the
/// same method, linear solver and size, so that a sweep pays the set-up once per thread.
class Simulator {
 public:
  Simulator();
  ~Simulator();
  Simulator(const Simulator&) = delete;
  Simulator& operator=(const Simulator&) = delete;

  /// Simulates the plan into out. Never throws for a failing run: the failure is in
  /// out.summary.status ("cancelled" if the cancellation flag stopped it). Throws only for
  /// programming or resource errors (and solver.fault = throw).
  void Run(const RunPlan& plan, RunResult& out, const RecordOptions& record = {});
  /// The same for a configuration already validated: MakeRunPlanOfValidated(cfg), then Run.
  void Run(const Config& cfg, RunResult& out, const RecordOptions& record = {});
  /// The flag that cancels the runs (nullptr: none), checked as the file comment says.
  void SetCancelFlag(const std::atomic<bool>* flag);
  /// The model of the last run (kept alive until the next Run).
  const closed_loop::Model& model() const { return *model_; }
  /// The linear solver the last run's integrator actually used.
  std::string linear_solver_used() const;

 private:
  /// The system the integrator integrates (the model's, or the fault decorator around it) and
  /// an integrator for it and the plan's options, made anew only when they changed.
  void Prepare(const RunPlan& plan);

  std::shared_ptr<const closed_loop::Model> model_;
  const std::atomic<bool>* cancel_ = nullptr;
  ModelSystem system_;
  std::unique_ptr<FaultInjectingSystem> faulty_;
  std::unique_ptr<solver::Integrator> integrator_;  // solver::MakeIntegrator of the run's solver.method
  solver::OdeSystem* integrated_ = nullptr;  // the system integrator_ was made for
};

}  // namespace atc::experiment
