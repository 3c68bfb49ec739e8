#pragma once
/// @file
/// Layer 7 (experiment): what one run produces, as data. The simulator (experiment/simulation.h)
/// fills a RunResult, the verifier (analysis/verification.h) reads it and returns a RunVerdict
/// (pass, fail or not judged: docs/verification.md),
/// and the file writer (io/hdf5_file.h) stores both. This header names no solver and no law, so
/// that the layers above the simulator (io in particular) can hold results without seeing the
/// integrator (the include rules: tests/house/include_rules.py).
///
/// The states are sampled on the fixed grid t_k = k / output.rate_hz, k = 0 .. floor(t_final
/// rate_hz) (SampleTimes, the one place it is computed).

#include <limits>
#include <string>
#include <vector>

#include "atc/closed_loop/model.h"
#include "atc/control/declarations.h"
#include "atc/experiment/config.h"

namespace atc::experiment {

/// Run outcomes: "ok", a stop condition the model declares (e.g. "diverged",
/// "singular_jacobian_estimate"), these, or a CVODE flag name such as "CV_TOO_MUCH_WORK".
namespace status {
inline constexpr const char* kOk = "ok";
inline constexpr const char* kNonFiniteState = "non_finite_state";
/// A sweep's draw that Validate refused (e.g. J^ singular at t = 0): recorded, not simulated.
inline constexpr const char* kInvalidConfig = "invalid_config";
/// Any other exception inside one run of a sweep (std::bad_alloc, a logic error, an injected
/// solver.fault = throw): recorded with its message as that run's result; the sweep goes on.
inline constexpr const char* kInternalError = "internal_error";
/// A run stopped by its cancellation flag (SIGINT, SIGTERM, SIGHUP of a sweep): never stored, so
/// that a resumed sweep runs it again.
inline constexpr const char* kCancelled = "cancelled";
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

/// The integrator's counters of one run: the solver's own counters (solver/settings.h, the
/// solver's vocabulary, plain data that includes no integrator), under the name this layer's
/// results have used.
using RunStats = solver::SolverStats;

/// Outcome, statistics and figures of merit of one run. The figures every loop has are fields;
/// the law's own are `figures`, named by the model (closed_loop::Model::figures()). The verdict
/// of the Lyapunov checks is not here: it is a RunVerdict, which analysis returns.
struct RunSummary {
  std::string status = status::kOk;
  std::string message;     ///< human-readable reason when status != ok
  double t_end = 0.0;      ///< the last time the solution reached (the root's time, if any)
  RunStats stats;
  double wall_time_s = 0.0;
  double final_position_error = 0.0;  ///< |x - x_d| at the last stored sample (px)
  double V0 = 0.0, V_end = 0.0;
  double max_V_increase = 0.0;       ///< max_k V(t_k+1) - V(t_k), 0 if V never rises
  double max_V_rate_claimed = 0.0;   ///< max_k of the certificate's claimed V' (<= 0 by construction where its gain condition holds)
  double peak_tau = 0.0;          ///< max_k |tau|_inf (N m)
  double convergence_time = 0.0;  ///< first t after which |x - x_d| < output.converged_px (inf: never)
  double control_effort = 0.0;    ///< int |tau|^2 dt (N^2 m^2 s)
  std::vector<double> figures;    ///< the law's figures of merit
  /// The run's loop is outside the theory (closed_loop::Model::outside_theory): stored in /runs.
  bool outside_theory = false;
  bool ok() const { return status == status::kOk; }
};

/// The verdict of the Lyapunov checks on one run, as /runs stores it. Made only by the analysis
/// layer (analysis::VerifyResult), stored by io (io::MakeRunRow); declared here, below both, so
/// that io stores it without including analysis. The default is "not verified".
struct RunVerdict {
  enum class State { kNotRun, kPass, kFail, kNotJudged };
  State state = State::kNotRun;  ///< kNotRun: not verified (output.verify = false)
  std::string failed_checks;     ///< comma-separated names of the checks that failed and count
  std::string reason;            ///< not judged: why
  double identity_residual = 0.0;  ///< worst relative residual of the certificate's identity over the samples
  /// max_k of V' measured by automatic differentiation along f (can reveal a violation); NaN
  /// when the run was not verified.
  double max_V_rate = std::numeric_limits<double>::quiet_NaN();
  bool outside_theory = false;
  /// /runs `verified` (schema atc.run/1-3, unchanged): 1 no check that counts failed (within the
  /// theory: pass; outside it, with outside_theory = 1 beside it: not judged, as atc.run/3 files
  /// of earlier releases have it), 0 fail, -1 not verified, or within the theory nothing judged.
  int stored() const;
  /// "pass", "fail", "not_judged", "not_run".
  const char* name() const;
};
/// The verdict a /runs row records (any schema): verified and outside_theory as stored.
RunVerdict::State StoredState(int verified, bool outside_theory);

/// What the recorder of a run that will be verified (output.verify) computes with each sample's
/// channels, from the same evaluation of the law (closed_loop::Model::CalcChannelsCertified), so
/// that analysis::VerifyResult need not evaluate the law at the samples again.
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

/// The names of the robustness figures a loop with effects adds after its law's own
/// (lyapunov/effects_model.h kRobustnessFigures), for the layers that may not include it.
const std::vector<std::string>& RobustnessFigureNames();

/// Number of stored samples, floor(t_final rate_hz) + 1.
int SampleCount(const Config& cfg);
/// The output grid t_k = k / rate_hz, k < SampleCount(cfg): the one place it is computed.
std::vector<double> SampleTimes(const Config& cfg);

}  // namespace atc::experiment
