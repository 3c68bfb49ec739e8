#pragma once
/// @file
/// Layer 7 (experiment): one simulation of the closed loop, from a Config to a stored trajectory.
///
/// The states are sampled on the fixed grid t_k = k / output.rate_hz, k = 0 .. floor(t_final
/// rate_hz), each one the solver's interpolant over the step that covers t_k (CV_ONE_STEP, then
/// CVodeGetDky): the grid never changes the steps, which are those of one CVode call to
/// t_final. Derived quantities (tau, V, V' = -y^T A y, det J^, ...) are computed from those
/// states afterwards, never logged from inside the right-hand side; optionally on a second
/// thread while the solver runs (RecordOptions::concurrent).

#include <cmath>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "atc/closed_loop/closed_loop.h"
#include "atc/experiment/config.h"
#include "atc/solver/cvode_integrator.h"
#include "atc/solver/ode_system.h"

namespace atc::experiment {

/// Run outcomes: "ok", these, or a CVODE flag name such as "CV_TOO_MUCH_WORK".
namespace status {
inline constexpr const char* kOk = "ok";
inline constexpr const char* kSingularJacobianEstimate = "singular_jacobian_estimate";
inline constexpr const char* kDiverged = "diverged";
inline constexpr const char* kNonFiniteState = "non_finite_state";
}  // namespace status

/// Sampled trajectory of one run, row-major (sample, component). Samples after the run stopped
/// are NaN.
struct Trajectory {
  std::vector<double> q, qdot, x, x_hat, x_d, xdot, x_hat_dot, x_d_dot, tau;  // N x 2
  std::vector<double> theta_d_hat;  // N x 5
  std::vector<double> theta_k_hat;  // N x 4
  std::vector<double> V, Vdot, det_J_hat;  // N

  void Resize(int n);  ///< to n samples, all NaN (keeps capacity)
};

/// Outcome, statistics and figures of merit of one run.
struct RunSummary {
  std::string status = status::kOk;
  std::string message;     ///< human-readable reason when status != ok
  double t_end = 0.0;      ///< the last time the solution reached (the root's time, if any)
  solver::SolverStats stats;
  double wall_time_s = 0.0;
  // At the last stored sample:
  double final_e_x = 0.0;              ///< |x^ - x_d| (px)
  double final_position_error = 0.0;   ///< |x - x_d| (px)
  double final_x_tilde = 0.0;          ///< |x - x^| (px)
  double final_theta_k_rel_error = 0.0;  ///< |theta_k^ - theta_k| / |theta_k|
  double final_theta_d_rel_error = 0.0;  ///< |theta_d^ - theta_d| / |theta_d|
  double V0 = 0.0, V_end = 0.0;
  double max_V_increase = 0.0;  ///< max_k V(t_k+1) - V(t_k), 0 if V never rises
  double max_Vdot = 0.0;        ///< max_k V'(t_k) (<= 0 when (26) holds)
  double peak_tau = 0.0;        ///< max_k |tau|_inf (N m)
  double min_det_ratio = 0.0;   ///< min_k |det J^| / |det J(q(0))|
  double convergence_time = 0.0;  ///< first t after which |x - x_d| < output.converged_px (inf: never)
  double final_e_v = 0.0;       ///< |x^' - x_d'| (px/s)
  double pe_index = 0.0;        ///< lambda_min(int Y_k^T Y_k dt) / T: persistency of excitation
  double control_effort = 0.0;  ///< int |tau|^2 dt (N^2 m^2 s)
  // Filled by the analysis layer (analysis::VerifyRun) when the run is verified:
  int verified = -1;            ///< 1 every Lyapunov check passed, 0 some failed, -1 not verified
  std::string failed_checks;    ///< comma-separated names of the failed checks
  double identity_residual = 0.0;  ///< worst relative residual of (24) over the samples
  bool ok() const { return status == status::kOk; }
};

struct RunResult {
  std::vector<double> time;  ///< the full grid, even if the run stopped early
  Trajectory traj;
  RunSummary summary;
  int samples_reached = 0;   ///< samples before the stop
};

/// The figures of merit of a stored trajectory (its first `reached` samples) for configuration
/// cfg: everything in RunSummary after `wall_time_s`. Used by the simulator and by analysis.
void CalcFiguresOfMerit(const Config& cfg, const std::vector<double>& time, const Trajectory& traj, int reached,
                        RunSummary* summary);

/// The state z stored at sample k of a trajectory.
closed_loop::State<double> StateAt(const Trajectory& traj, int k);

/// The closed loop a configuration describes.
closed_loop::ClosedLoop MakeClosedLoop(const Config& cfg);
/// The paper's initial state for cfg.
closed_loop::State<double> MakeInitialState(const closed_loop::ClosedLoop& loop, const Config& cfg);
/// Number of stored samples, floor(t_final rate_hz) + 1.
int SampleCount(const Config& cfg);
/// The output grid t_k = k / rate_hz, k < SampleCount(cfg).
std::vector<double> SampleTimes(const Config& cfg);

/// The closed loop seen by the solver (solver::OdeSystem): f, its Jacobian by AD, and the two
/// stop conditions as root functions
///   g0 = det(J^)^2 - (det_threshold det J(q(0)))^2   (J^ becoming singular; decreasing)
///   g1 = qdot_max^2 - |q'|^2                          (divergence; decreasing)
/// A non-finite f is reported as a recoverable failure, so CVODE first retries with a smaller
/// step; if it gives up, the run is classified non_finite_state.
class ClosedLoopSystem final : public solver::OdeSystem {
 public:
  /// Takes the closed loop, thresholds and fault injection of cfg.
  void Set(const Config& cfg);
  const closed_loop::ClosedLoop& loop() const { return *loop_; }
  bool saw_non_finite() const { return saw_non_finite_; }

  int size() const override { return closed_loop::StateLayout::kSize; }
  int CalcRhs(double t, const double* z, double* zdot) noexcept override;
  bool has_jacobian() const override { return true; }
  int CalcJacobian(double t, const double* z, const double* fz, double* J) noexcept override;
  int root_count() const override { return 2; }
  int root_direction(int) const override { return -1; }
  int CalcRoots(double t, const double* z, double* g) noexcept override;

 private:
  std::optional<closed_loop::ClosedLoop> loop_;
  double det_floor_sq_ = 0.0;
  double qdot_max_sq_ = 0.0;
  bool saw_non_finite_ = false;
  SolverConfig::Fault fault_ = SolverConfig::Fault::kNone;
  double fault_time_ = 0.0;
  bool fault_fired_ = false;
};

/// How a run's samples are recorded.
struct RecordOptions {
  /// Compute the derived quantities (and call `block`) on a second thread while the solver
  /// runs, instead of after each sample on the calling thread. Worth it for one long run with
  /// dense output (atc run); a sweep keeps its cores busy with runs instead.
  bool concurrent = false;
  /// Called, in order, with each range [k0, k1) of samples of RunResult::traj once they are
  /// complete (the states and every derived quantity), from the thread that records them. An
  /// exception it throws stops the calls and is rethrown by Simulator::Run after the run.
  std::function<void(int k0, int k1)> block;
  int block_samples = 1024;  ///< the size of the ranges (the last one may be shorter)
};

/// Runs simulations. Keeps one CVODE instance and reuses it (CVodeReInit) for every run of the
/// same method, so that a sweep pays the set-up once per thread.
class Simulator {
 public:
  Simulator();
  ~Simulator();
  Simulator(const Simulator&) = delete;
  Simulator& operator=(const Simulator&) = delete;

  /// Simulates cfg (already validated) into out. Never throws for a failing run: the failure is
  /// in out.summary.status. Throws only for programming or resource errors.
  void Run(const Config& cfg, RunResult& out, const RecordOptions& record = {});

 private:
  /// Fills every field of samples [k0, k1) of out.traj from the states in states_.
  void Record(RunResult& out, int k0, int k1) const;

  std::vector<double> states_;  // N x 15: the interpolated states, written by the solver loop
  std::unique_ptr<ClosedLoopSystem> system_;
  std::unique_ptr<solver::CvodeIntegrator> integrator_;
};

}  // namespace atc::experiment
