#pragma once
/// @file
/// Layer 8 (io): the /tune group of `atc tune`'s file (schema atc.run/4, whose optional groups
/// are /sensitivities and /tune; files without them read as before). The file is a sweep file
/// of the held-out runs at the tuned values (/config the tuned configuration with the held-out
/// [sweep]; /runs, /trajectories ... as `atc sweep` writes them, so `atc analyze` verifies the
/// tuned runs' certificates), and:
///   /tune                 attributes: schema (atc.tune/1), optimizer, aggregate, nlopt_status,
///                         settings (the [tune] section), result_evaluation, start_train_cost,
///                         result_train_cost, holdout_start_cost, holdout_result_cost (the
///                         aggregate), holdout_start_mean, holdout_result_mean,
///                         holdout_start_failures, holdout_result_failures, lambda_min_start,
///                         lambda_min_result (the certificate's margin coefficient, lambda_min(A)
///                         for yih_wu_2020), gain_condition_start, gain_condition_result,
///                         with_gradient, value_only, gradient_cpu_seconds, value_cpu_seconds,
///                         effort0 (the start's nominal effort, which scales the torque terms),
///                         sensitivity_cost_ratio (a sensitivity solve's CPU time in value-only
///                         solves, measured at the start: what equal compute counts it as)
///     parameters (P) strings, lower (P), upper (P), transform (P) strings (log | linear),
///     start (P), result (P)
///     costs (C) strings, reference (C): each cost at the start on the nominal estimates
///     constraints (G) strings: gain_condition[j], torque_excess, det_margin (g <= 0 holds)
///     history/            one row per simulated evaluation (E):
///       start (E), with_gradient (E), failed (E), cpu_seconds (E), cost (E),
///       u (E, P) the optimizer's variables, p (E, P), gradient (E, P) d cost / d p (NaN:
///       value-only), constraint (E, G), constraint_gradient (E, G, P) (NaN: value-only),
///       failures (F) strings "EVALUATION:DRAW:STATUS"
///     holdout/            one row per held-out draw (H): draw, start_cost, result_cost (H),
///       start_status, result_status (H) strings, start_terms, result_terms (H, C) the costs'
///       raw values (NaN: the run stopped)

#include <string>
#include <vector>

namespace atc::io {

struct TuneRecord {
  std::string optimizer, aggregate, nlopt_status, settings;
  long result_evaluation = -1;
  double start_train_cost = 0, result_train_cost = 0, holdout_start_cost = 0, holdout_result_cost = 0;
  double holdout_start_mean = 0, holdout_result_mean = 0;
  long holdout_start_failures = 0, holdout_result_failures = 0;
  double lambda_min_start = 0, lambda_min_result = 0;
  bool gain_condition_start = true, gain_condition_result = true;
  long with_gradient = 0, value_only = 0;
  double gradient_cpu_seconds = 0, value_cpu_seconds = 0, effort0 = 0, sensitivity_cost_ratio = 0;
  std::vector<std::string> parameters, transform, costs, constraints;
  std::vector<double> lower, upper, start, result, reference;
  // history, E rows
  std::vector<double> h_start, h_with_gradient, h_failed, h_cpu, h_cost;
  std::vector<double> h_u, h_p, h_gradient, h_constraint, h_constraint_gradient;  ///< row-major
  std::vector<std::string> h_failures;
  // held-out, H rows
  std::vector<double> o_draw, o_start_cost, o_result_cost, o_start_terms, o_result_terms;
  std::vector<std::string> o_start_status, o_result_status;
};

/// Adds /tune to the finished (not yet published) file at path. Throws FileError.
void WriteTuneGroup(const std::string& path, const TuneRecord& r);

}  // namespace atc::io
