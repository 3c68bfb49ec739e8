#pragma once
/// @file
/// Layer 7 (experiment): costs of a run and their gradients with respect to declared parameters,
/// by forward sensitivities (CVODES, solver/cvode_integrator.h) of the run's closed loop
/// (sensitivity/loop_sensitivity.h), events included. What `atc sens` prints and a tuner calls:
/// a SensitivityEvaluator is prepared once for a configuration and a request, then evaluates
/// "parameter values -> costs (and gradients)" as often as asked, reusing its integrator and
/// buffers (no allocation in the solver's callbacks).
///
/// Differentiable parameters (names as /sweep/draw_names writes them, KEY[i] for an entry):
///   the law's gains: each [controller] key its Gains declares (ForEachScalar), an entry of a
///     vector gain as KEY[i] (e.g. controller.gamma_k[2]);
///   the initial estimates the law reads: initial.theta_d_hat[i], initial.theta_k_hat[i],
///     initial.x_tilde[i] (they set z(0), so s(0) = dz(0)/dp is a unit vector there);
///   the true plant and camera (model error): robot.m1 m2 l1 l2 lc1 lc2 I1 I2,
///     robot.payload_mass (with a payload on), camera.v1, camera.v2, camera.x0[i].
/// Anything else is refused by name (ConfigError, one line listing the law's differentiable
/// keys); camera.quantize, which has no meaningful gradient, is refused by name.
///
/// Events (the loop with effects, experiment/events.h) restart the integrator; at each restart
/// the state, its sensitivities, the quadratures and theirs are re-initialized at the event time
/// (solver layer), and the held inputs jump by the chain rule:
///   a frame captured at t_c:   s_x_held = (dx/dz) s(t_c) + dx/dp  (s(t_c) interpolated inside
///                              the step), and x^'s sensitivity at t_c for camera.innovation =
///                              delay_matched; the backward difference's the difference of those;
///   a torque tick at t_j:      s_tau_held = (dtau/dz) s + (dtau/dh) s_h + dtau/dp at t_j.
/// Sampling and tick times do not depend on p, and at a torque-limit kink f is continuous, so s
/// is continuous across every event. Pixel noise is a fixed sample (its gradient pathwise). A
/// stop (singular J^, diverged) or a solver failure ends the run: it is reported, and its costs
/// and gradients are NaN (never differentiated through).

#include <memory>
#include <string>
#include <vector>

#include "atc/experiment/config.h"
#include "atc/experiment/simulation.h"
#include "atc/sensitivity/declarations.h"
#include "atc/solver/cvode_integrator.h"

namespace atc::experiment {

/// What to differentiate, and how.
struct SensitivityRequest {
  std::vector<std::string> parameters;  ///< e.g. {"controller.kp", "initial.theta_k_hat[2]"}
  std::vector<std::string> costs = {"tracking_ise", "final_error", "effort"};  ///< pinned names (kCostNames)
  double cost_from = 0.0;  ///< s: tracking_ise integrates over [cost_from, T]
  double det_d0 = 0.2;     ///< d0 of det_margin: the fraction of |det J(q(0))| below which it counts
  /// Chosen by measurement (docs/sensitivities.md): staggered was faster on the paper's runs.
  solver::SensitivityCorrector corrector = solver::SensitivityCorrector::kStaggered;
  /// Keep dz/dp at the sample times (output.save = full), SensitivityResult::sample_sensitivities.
  bool sample_sensitivities = false;
  // TESTING ONLY: deliberate faults and extra restarts, so that tests can show what catches them.
  bool testing_flip_parameter_derivative = false;  ///< df/dp with the wrong sign in (S)
  bool testing_state_only_restart = false;         ///< CVodeReInit alone at restarts (no sensitivity/quadrature re-inits)
  bool testing_skip_held_jump = false;             ///< the held inputs keep their sensitivities at events
  /// Restart the integrator at every root of cos(pi N t / T): N roots in (0, T), at (k + 1/2) T / N,
  /// where the solver's internal time is past the root (the re-inits matter there); 0: none.
  int testing_forced_restarts = 0;
};

/// One cost's value and its gradient (one entry per parameter; empty for a value-only evaluation).
struct CostValue {
  std::string name;
  double value = 0.0;
  std::vector<double> gradient;
};

struct SensitivityResult {
  std::string status = status::kOk;  ///< as RunSummary's: ok, a stop's status, a solver flag, invalid_config
  std::string message;
  double t_end = 0.0;
  bool with_gradient = false;
  std::vector<double> values;     ///< the parameters' values the run was made at
  std::vector<CostValue> costs;   ///< in the request's order of kCostNames
  solver::SolverStats stats;
  solver::SensitivityStats sensitivity_stats;
  long events = 0;                ///< event updates and kinks
  long restarts = 0;              ///< integrator restarts (events, kinks, cost_from, forced)
  double wall_time_s = 0.0;
  /// With SensitivityRequest::sample_sensitivities and a gradient: dz/dp at each sample time,
  /// samples x state size x parameters (row-major), NaN after the run stopped.
  std::vector<double> sample_sensitivities;
  int samples_reached = 0;
  bool ok() const { return status == status::kOk; }
};

/// The differentiable parameters of cfg's law and loop, in the order --help lists them.
std::vector<std::string> DifferentiableParameters(const Config& cfg);

/// Sets a parameter (a name DifferentiableParameters lists, or any numeric KEY / KEY[i]) of cfg.
void SetParameter(Config& cfg, const std::string& name, double value);
/// Its value in cfg.
double GetParameter(const Config& cfg, const std::string& name);

class SensitivitySystem;

class SensitivityEvaluator {
 public:
  SensitivityEvaluator();
  ~SensitivityEvaluator();
  SensitivityEvaluator(const SensitivityEvaluator&) = delete;
  SensitivityEvaluator& operator=(const SensitivityEvaluator&) = delete;

  /// Prepares the analysis of cfg (validated) for the request. Throws ConfigError naming the
  /// setting for a parameter, cost or configuration it refuses.
  void Prepare(const Config& cfg, const SensitivityRequest& request);
  const std::vector<std::string>& parameter_names() const { return names_; }
  /// The parameters' values in the prepared configuration.
  const std::vector<double>& configured_values() const { return configured_; }
  const std::vector<sensitivity::Cost>& costs() const { return costs_; }
  /// The prepared configuration with the parameters at p (what `atc run` would run).
  Config ConfigAt(const std::vector<double>& p) const;

  /// Runs the loop at parameter values p (size parameter_names()), with the costs' gradients
  /// (sensitivities on) or without (CVodeSensToggleOff: the bare solve plus the quadratures).
  /// The result stays valid until the next call. A configuration that Validate refuses at p is
  /// reported as status invalid_config, not thrown.
  const SensitivityResult& Evaluate(const std::vector<double>& p, bool with_gradient);

 private:
  Config base_;
  SensitivityRequest request_;
  std::vector<std::string> names_;
  std::vector<double> configured_;
  std::vector<sensitivity::Cost> costs_;
  std::vector<sensitivity::Parameter> parameters_;
  std::unique_ptr<SensitivitySystem> system_;
  std::unique_ptr<solver::CvodeIntegrator> integrator_;
  SensitivityResult result_;
  struct Buffers;
  std::unique_ptr<Buffers> buffers_;
};

/// Gradients by central differences of atc itself, to check a SensitivityResult's: every cost's
///   D = (4 D(h/2) - D(h)) / 3,   D(h) = (c(p + h e_i) - c(p - h e_i)) / 2h,   h = step |p_i|
/// (step absolute for |p_i| < 1e-3), Richardson-extrapolated, with u = |D(h) - D(h/2)| the
/// differences' own spread (their truncation and the solver's noise, about rtol |c| / h), from
/// value-only evaluations of `fd` (prepared for the same request, usually at a tighter rtol).
struct GradientCheck {
  struct Entry {
    std::string cost, parameter;
    double ad = 0.0, fd = 0.0, spread = 0.0, error = 0.0;
    bool judged = false;  ///< every difference run finished (none stopped)
    bool agree = false;
  };
  std::vector<Entry> entries;  ///< cost-major
  double tolerance = 0.0, step = 0.0;
  bool pass() const;           ///< every entry judged and agreeing
};
/// An AD gradient g agrees with (D, u) when |g - D| <= tolerance max(|D|, floor) + 2 u, floor =
/// 1e-9 |c| / max(|p|, 1e-3): the log-sensitivity below which the differences resolve nothing
/// (the solver's own error is smooth in p, so u does not show it; exact zeros agree).
GradientCheck CheckGradients(const SensitivityResult& ad, SensitivityEvaluator& fd, double step, double tolerance);

/// The sensitivity model of cfg's loop (validated) for these parameters and costs: one per law,
/// made by the per-law factories (sensitivity_<law>.cc). Throws ConfigError for a law or a loop
/// it does not serve (a testing mutation).
std::unique_ptr<sensitivity::LoopSensitivity> MakeLoopSensitivity(const Config& cfg,
                                                                  const std::vector<sensitivity::Parameter>& parameters,
                                                                  const sensitivity::CostSettings& costs,
                                                                  bool testing_flip_parameter_derivative = false);

}  // namespace atc::experiment
