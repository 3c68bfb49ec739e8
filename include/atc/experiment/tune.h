#pragma once
/// @file
/// Layer 7 (experiment): robust, certificate-aware gain tuning (`atc tune`). The parameters p
/// (names as SensitivityEvaluator takes them: controller.kp, controller.gamma_k[2], ...) are
/// tuned by NLopt in the variables
///   u_i = ln(p_i / p0_i)                     (transform = log; the default)
///   u_i = (p_i - p0_i) / (upper_i - lower_i)  (transform = linear)
/// with p0 the start (the configured values), so that the optimizer sees O(1) variables and
/// log-sensitivities (raw dc/dp of kp, kv, alpha and lambda span five decades).
///
/// The cost of one training draw d (run d of the [sweep] section, common random numbers):
///   c_d(p) = sum_k W_k C_k,d(p) / C_k,0  [+ torque_weight torque_excess_d / E_0  (torque = penalty)]
/// C_k,0 the term's value at the start gains on the nominal estimates (the configured [initial],
/// no draw), E_0 the start's nominal effort. A draw that stops (singular J^, diverged, a solver
/// failure, a configuration Validate refuses at p) costs `penalty` with a zero gradient, and is
/// counted and recorded with its status. The training cost is
///   mean:       c = (1/N) sum_d c_d
///   cvar ALPHA: c = the mean of the ceil(ALPHA N) largest c_d (ties by draw index)
/// and its gradient the same combination of the draws' gradients. Constraints g_j(p) <= 0:
///   the law's gain condition with margin m (control law's GainConstraints; (26) for yih_wu_2020:
///     lambda kv - 4 (1 - m) <= 0,  (1 + m) lambda kp - alpha (4 - lambda kv) <= 0), exact gradients;
///   torque = constraint:  (1/N) sum_d torque_excess_d / E_0 - torque_tol <= 0;
///   det_margin = D0:      (1/N) sum_d det_margin_d / T - det_tol <= 0  (det_margin with d0 = D0).
///
/// One evaluation is a sweep over the training draws: with the gradient (sensitivities on) when
/// the optimizer asks for one, value-only otherwise (a line search). The draws run on threads
/// and ranks in any order; their results are exchanged bit for bit and reduced in draw order, so
/// the history has the same bits on any number of threads or ranks.

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "atc/experiment/config.h"
#include "atc/experiment/sensitivity.h"

namespace atc::experiment {

/// The [tune] section. Every key is also `--tune.KEY=VALUE` on the command line.
struct TuneSettings {
  std::vector<std::string> parameters;  ///< tune.parameters (required)
  std::vector<double> lower, upper;     ///< tune.lower, tune.upper: one per parameter (required)
  std::vector<bool> log_transform;      ///< tune.transform: log | linear, one word or one per parameter
  std::vector<std::pair<std::string, double>> weights = {{"tracking_ise", 1.0}};  ///< tune.weights
  double cost_from = 0.0;               ///< tune.cost_from, s
  enum class Torque { kOff, kPenalty, kConstraint };
  Torque torque = Torque::kOff;         ///< tune.torque
  double torque_weight = 1.0;           ///< tune.torque_weight (torque = penalty)
  double torque_tol = 0.01;             ///< tune.torque_tol (torque = constraint)
  double gain_margin = -1.0;            ///< tune.gain_margin in [0, 1); < 0: off
  double det_margin = -1.0;             ///< tune.det_margin: d0 of the det constraint, > 0; < 0: off
  double det_tol = 1e-4;                ///< tune.det_tol
  long draws = 8;                       ///< tune.draws: training runs 0 .. draws-1 of [sweep]
  long holdout = 32;                    ///< tune.holdout: held-out runs (another seed)
  unsigned long long holdout_seed = 0;  ///< tune.holdout_seed (default: sweep.seed + 1)
  bool holdout_seed_set = false;
  double cvar_alpha = 0.0;              ///< tune.aggregate = mean (0) | cvar ALPHA (0 < ALPHA <= 1)
  std::string optimizer = "slsqp";      ///< tune.optimizer: slsqp ccsaq mma lbfgs | cobyla bobyqa
  int starts = 1;                       ///< tune.starts: the configured start, then random points in the bounds
  unsigned long long start_seed = 1;    ///< tune.start_seed: the random starts' seed
  long max_evals = 40;                  ///< tune.max_evals: objective evaluations per start
  double xtol_rel = 1e-4;               ///< tune.xtol_rel
  double ftol_rel = 1e-6;               ///< tune.ftol_rel
  double penalty = 10.0;                ///< tune.penalty: the cost of a draw that stops
  std::string text;                     ///< the section as given (key = value lines), for the file
  bool gradient_based() const;
};

/// Whether a section name is the tuner's ("tune").
inline bool IsTuneKey(const std::string& key) { return key.rfind("tune.", 0) == 0; }
/// Splits INI text into the lines of its [tune] section (returned as `key = value` text) and the
/// rest (returned in *rest with the [tune] lines blanked, so that line numbers stay).
std::string ExtractTuneSection(const std::string& ini_text, std::string* rest);
/// Parses the [tune] text and the --tune.KEY=VALUE overrides (KEY without "tune."), checked
/// against cfg (validated): ConfigError naming tune.KEY and the allowed values for an unknown
/// key, a bad value, bounds that do not bracket the start, a cost or a law the tuner cannot use.
TuneSettings ParseTuneSettings(const std::string& section_text, const std::string& origin,
                               const std::vector<std::pair<std::string, std::string>>& overrides, const Config& cfg);
/// The keys of [tune], for --help.
std::string TuneKeysHelp();

/// The law's declared gain condition with margin m as inequalities g_j <= 0 (GainConstraints of
/// the law's header) at cfg's gains, with their gradients d g_j / d p_i over `parameters`
/// (zero for a parameter that is not a gain). Empty for a law that declares none (its condition
/// is the gains' positivity, which the bounds keep). names: "gain_condition[j]".
struct GainConstraintValues {
  std::vector<double> values;
  std::vector<std::vector<double>> gradients;
};
GainConstraintValues LawGainConstraints(const Config& cfg, const std::vector<std::string>& parameters, double margin);
/// How many inequalities the law of cfg declares.
int LawGainConstraintCount(const Config& cfg);

/// One evaluation of the tuner (a row of /tune/history).
struct TuneEvaluation {
  int start = 0;                 ///< which start it belongs to
  bool with_gradient = false;
  std::vector<double> u, p;      ///< the optimizer's variables and the parameters
  double cost = 0.0;             ///< the training cost (aggregate)
  std::vector<double> gradient;  ///< d cost / d p (empty value-only)
  std::vector<double> constraints;  ///< g_j (names: Tuner::constraint_names())
  std::vector<double> constraint_gradients;  ///< g_j's d / d p, row-major (empty value-only)
  int failed = 0;                ///< draws that stopped
  std::vector<std::string> failures;  ///< "DRAW:STATUS" of each
  double cpu_seconds = 0.0;      ///< summed over the draws' solves (not part of the bit-identity)
  bool replayed = false;         ///< read back from the journal (--resume), not simulated again
};

/// A held-out draw at the start and the result.
struct HoldoutRow {
  long draw = 0;
  double start_cost = 0.0, result_cost = 0.0;
  std::string start_status, result_status;
  std::vector<double> start_terms, result_terms;  ///< the requested costs' raw values (NaN: stopped)
};

struct TuneResult {
  std::vector<double> start_values, result_values;
  double start_train_cost = 0.0, result_train_cost = 0.0;
  int result_evaluation = -1;       ///< its row of the history
  std::string nlopt_status;         ///< of the start the result came from
  std::vector<double> reference;    ///< C_k,0 (in cost_names() order), and E_0 last
  std::vector<TuneEvaluation> history;
  std::vector<HoldoutRow> holdout;
  double holdout_start_mean = 0.0, holdout_result_mean = 0.0;
  double holdout_start_cost = 0.0, holdout_result_cost = 0.0;  ///< the aggregate
  long holdout_start_failures = 0, holdout_result_failures = 0;
  double lambda_min_start = 0.0, lambda_min_result = 0.0;  ///< the certificate's margin coefficient (lambda_min(A))
  bool gain_condition_start = true, gain_condition_result = true;
  long with_gradient = 0, value_only = 0;  ///< simulated evaluations (replayed ones included)
  double gradient_cpu_seconds = 0.0, value_cpu_seconds = 0.0;
  /// A sensitivity solve's CPU time over a value-only solve's, at the start on the nominal
  /// estimates (the least of three interleaved pairs): what "equal compute" counts it as.
  double sensitivity_cost_ratio = 0.0;
};

/// Exchanges the per-draw results among MPI ranks: words zero except a rank's own draws' rows,
/// OR-combined over the ranks (exact). Null: one process.
using TuneExchange = std::function<void(std::vector<uint64_t>& words)>;

struct TuneOptions {
  int threads = 1;
  int rank = 0, ranks = 1;       ///< this process's share of the draws: d % ranks == rank
  TuneExchange exchange;
  /// The journal of completed evaluations ("" for none): read back first when resume is set,
  /// then every new evaluation is appended (and flushed) to it.
  std::string journal;
  bool resume = false;
  bool write_journal = true;     ///< false on ranks other than 0
  /// Progress, after each evaluation.
  std::function<void(const TuneEvaluation&)> progress;
};

/// The journal's header: identifies the tune (configuration and [tune] text).
std::string TuneIdentity(const Config& base, const TuneSettings& s);

/// Runs the tuning of base (validated, with its [sweep] section) under s. Throws ConfigError for
/// a configuration the tuner refuses (at Prepare), std::runtime_error for a journal that does
/// not belong to this tune.
TuneResult Tune(const Config& base, const TuneSettings& s, const TuneOptions& options);

/// The configuration at the tuned values: base with the parameters set, its [sweep] section
/// the held-out one (sweep.seed = the held-out seed, sweep.runs = holdout).
Config TunedConfig(const Config& base, const TuneSettings& s, const std::vector<double>& values);

/// The names of the costs one draw computes (the weights' terms, torque_excess, det_margin), in
/// kCostNames order; and of the constraints (gain_condition[j], torque_excess, det_margin).
std::vector<std::string> TuneCostNames(const TuneSettings& s);
std::vector<std::string> TuneConstraintNames(const Config& base, const TuneSettings& s);

}  // namespace atc::experiment
