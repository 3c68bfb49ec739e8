#pragma once
/// @file
/// Layer 7 (experiment): one simulation of a closed loop, from a Config to a stored sample log.
///
/// The loop is the registry's model of `controller.type` (experiment/registry.h). The states are
/// sampled on the fixed grid t_k = k / output.rate_hz, k = 0 .. floor(t_final rate_hz), each one
/// the solver's interpolant over the step that covers t_k (CV_ONE_STEP, then CVodeGetDky): the
/// grid never changes the steps, which are those of one CVode call to t_final. The channels the
/// model declares (x, x_d, tau, V, the claimed V', the law's own) are computed from those states
/// afterwards, never logged from inside the right-hand side.

#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "atc/closed_loop/model.h"
#include "atc/control/declarations.h"
#include "atc/experiment/config.h"
#include "atc/solver/cvode_integrator.h"
#include "atc/solver/integrator.h"
#include "atc/solver/ode_system.h"

namespace atc::experiment {

/// Run outcomes: "ok", a stop condition the model declares (e.g. "diverged",
/// "singular_jacobian_estimate"), these, or a CVODE flag name such as "CV_TOO_MUCH_WORK".
namespace status {
inline constexpr const char* kOk = "ok";
inline constexpr const char* kNonFiniteState = "non_finite_state";
/// A sweep's draw that Validate refused (e.g. J^ singular at t = 0): recorded, not simulated.
inline constexpr const char* kInvalidConfig = "invalid_config";
}  // namespace status

/// The stored samples of one run: the states and the model's channels, row-major (sample,
/// component). Samples after the run stopped are NaN. (A sample log, not a trajectory: the
/// solution between samples is not in it.)
struct SampleLog {
  int state_size = 0;
  int channel_size = 0;
  std::vector<double> states;    ///< N x state_size
  std::vector<double> channels;  ///< N x channel_size

  /// To n samples of these sizes, all NaN (keeps capacity).
  void Resize(int n, int state_size, int channel_size);
  int samples() const { return state_size > 0 ? static_cast<int>(states.size() / state_size) : 0; }
  const double* state(int k) const { return states.data() + static_cast<size_t>(k) * state_size; }
  double* state(int k) { return states.data() + static_cast<size_t>(k) * state_size; }
  const double* channel(int k) const { return channels.data() + static_cast<size_t>(k) * channel_size; }
  double* channel(int k) { return channels.data() + static_cast<size_t>(k) * channel_size; }
  control::SampleLogView View(const std::vector<double>& time, int reached) const {
    return {time.data(), states.data(), state_size, channels.data(), channel_size, reached};
  }
};

/// Outcome, statistics and figures of merit of one run. The figures every loop has are fields;
/// the law's own are `figures`, named by the model (closed_loop::Model::figures()).
struct RunSummary {
  std::string status = status::kOk;
  std::string message;     ///< human-readable reason when status != ok
  double t_end = 0.0;      ///< the last time the solution reached (the root's time, if any)
  solver::SolverStats stats;
  double wall_time_s = 0.0;
  double final_position_error = 0.0;  ///< |x - x_d| at the last stored sample (px)
  double V0 = 0.0, V_end = 0.0;
  double max_V_increase = 0.0;       ///< max_k V(t_k+1) - V(t_k), 0 if V never rises
  double max_V_rate_claimed = 0.0;   ///< max_k of the certificate's claimed V' (<= 0 by construction where its gain condition holds)
  /// max_k of V' measured by automatic differentiation along f (can reveal a violation); NaN
  /// until the run is verified (analysis::VerifyInto).
  double max_V_rate = std::numeric_limits<double>::quiet_NaN();
  double peak_tau = 0.0;          ///< max_k |tau|_inf (N m)
  double convergence_time = 0.0;  ///< first t after which |x - x_d| < output.converged_px (inf: never)
  double control_effort = 0.0;    ///< int |tau|^2 dt (N^2 m^2 s)
  std::vector<double> figures;    ///< the law's figures of merit
  // Filled by the analysis layer (analysis::VerifyInto) when the run is verified:
  int verified = -1;            ///< 1 every Lyapunov check passed, 0 some failed, -1 not verified
  std::string failed_checks;    ///< comma-separated names of the failed checks
  double identity_residual = 0.0;  ///< worst relative residual of the certificate's identity over the samples
  /// The run's loop is outside the theory (closed_loop::Model::outside_theory): stored in /runs.
  bool outside_theory = false;
  bool ok() const { return status == status::kOk; }
};

/// What the recorder of a run that will be verified (output.verify) computes with each sample's
/// channels, from the same evaluation of the law (closed_loop::Model::CalcChannelsCertified), so
/// that analysis::VerifyInto need not evaluate the law at the samples again.
struct CertifiedSamples {
  int samples = 0;               ///< samples [0, samples) are filled
  std::vector<double> f;         ///< f(t_k, z_k), samples x state size
  std::vector<double> V, claimed, margin_norm2;  ///< the certificate's V, claimed rate and |y|^2
};

struct RunResult {
  std::vector<double> time;  ///< the full grid, even if the run stopped early
  SampleLog log;
  RunSummary summary;
  int samples_reached = 0;   ///< samples before the stop
  CertifiedSamples certified;  ///< filled when cfg.output.verify (else samples = 0)
};

/// The figures of merit of a stored log (its first `reached` samples) of model's loop for
/// configuration cfg: everything in RunSummary after `wall_time_s` up to `figures`. Used by the
/// simulator and by analysis.
void CalcFiguresOfMerit(const Config& cfg, const closed_loop::Model& model, const std::vector<double>& time,
                        const SampleLog& log, int reached, RunSummary* summary);

/// Number of stored samples, floor(t_final rate_hz) + 1.
int SampleCount(const Config& cfg);
/// The output grid t_k = k / rate_hz, k < SampleCount(cfg): the one place it is computed.
std::vector<double> SampleTimes(const Config& cfg);
/// The solver options of cfg for model's blocks (with the event rate solver.method = auto reads).
solver::SolverOptions MakeSolverOptions(const Config& cfg, const closed_loop::Model& model);
/// The held-input updates per second that stop and restart the integrator (camera deliveries,
/// torque ticks; 0 for a loop without held inputs): SolverOptions::event_rate_hz.
double DeclaredEventRate(const Config& cfg, const closed_loop::Model& model);
/// solver.method = auto's stiffness estimate (SolverOptions::stiffness_hz): the spectral radius of
/// the Jacobian at t = 0 of cfg's loop with its torque limits lifted. A run that starts
/// saturated (the torque-limited gains do) has the law's feedback, and so its fast mode, cut off
/// at t = 0; unsaturated it is the stiffest the loop gets. A held torque stays held: within its
/// segments the integrator never sees the law's feedback.
double StiffnessEstimate(const Config& cfg);

/// A model as the solver sees it (solver::OdeSystem): f, its Jacobian by AD, and the model's
/// stop conditions as root functions (each decreasing through zero). A non-finite f is reported
/// as a recoverable failure, so CVODE first retries with a smaller step; if it gives up, the run
/// is classified non_finite_state.
///
/// The solver integrates the model's integrated states only; a model with held inputs (discrete
/// blocks, closed_loop/effects.h) is evaluated on a full state whose held part is the one
/// SetHeld gave (what the events made it), so that f never reads a stale input. Its kinks
/// (Model::CalcKinks) are root functions after the stops, crossing in either direction.
class ModelSystem final : public solver::OdeSystem {
 public:
  void Set(const closed_loop::Model& model);
  const closed_loop::Model& model() const { return *model_; }
  bool saw_non_finite() const { return saw_non_finite_; }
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
  bool saw_non_finite_ = false;
  bool held_ = false;
  std::vector<double> z_, f_;
};

/// TESTING ONLY (solver.fault): a decorator that makes a system's right-hand side fail from the
/// first call at t >= fault_time on, so that the production system has no test branch.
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

  /// Simulates cfg (already validated) into out. Never throws for a failing run: the failure is
  /// in out.summary.status. Throws only for programming or resource errors.
  void Run(const Config& cfg, RunResult& out, const RecordOptions& record = {});
  /// The model of the last run (valid until the next Run).
  const closed_loop::Model& model() const { return *model_; }
  /// The linear solver the last run's integrator actually used.
  std::string linear_solver_used() const;

 private:
  std::unique_ptr<closed_loop::Model> model_;
  ModelSystem system_;
  std::unique_ptr<FaultInjectingSystem> faulty_;
  std::unique_ptr<solver::Integrator> integrator_;  // solver::MakeIntegrator of the run's solver.method
  solver::OdeSystem* integrated_ = nullptr;  // the system integrator_ was made for
};

}  // namespace atc::experiment
