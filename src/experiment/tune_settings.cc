// The [tune] section of `atc tune` (experiment/tune.h): its keys, their values and the checks
// against the configuration, each refusal one line naming tune.KEY and what is allowed.
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "atc/experiment/registry.h"
#include "atc/experiment/sensitivity.h"
#include "atc/experiment/tune.h"
#include "atc/sensitivity/loop_sensitivity.h"
#include "config_internal.h"

namespace atc::experiment {
namespace {

struct TuneKey {
  const char* name;
  const char* value;
  const char* help;
};
const std::vector<TuneKey>& TuneKeys() {
  static const std::vector<TuneKey> keys = {
      {"parameters", "K1 K2 ...", "the parameters to tune (required): gains, KEY[i] for an entry, initial estimates"},
      {"lower", "L1 L2 ...", "lower bounds, one per parameter (required); the start must lie inside"},
      {"upper", "U1 U2 ...", "upper bounds, one per parameter (required)"},
      {"transform", "log | linear", "the optimizer's variables: ln(p / p0) (needs lower > 0) or (p - p0) / (upper - lower); one word or one per parameter (default log)"},
      {"weights", "NAME W ...", "the cost: sum of W x the cost / its value at the start on the nominal estimates (default tracking_ise 1)"},
      {"cost_from", "S", "s: tracking_ise integrates from here (default 0)"},
      {"torque", "off | penalty | constraint", "torque_excess / the start's effort as a cost term or a constraint (needs actuator.tau_max; default off)"},
      {"torque_weight", "W", "the weight of the torque penalty (default 1)"},
      {"torque_tol", "X", "torque = constraint: mean torque_excess / the start's effort <= X (default 0.01)"},
      {"gain_margin", "M | off", "the law's gain condition with margin M in [0, 1) as constraints ((26) for yih_wu_2020; default off)"},
      {"det_margin", "D0 | off", "constraint: mean det_margin (with d0 = D0) / T <= det_tol (default off)"},
      {"det_tol", "X", "the det_margin constraint's bound (default 1e-4)"},
      {"draws", "N", "training runs 0 .. N-1 of [sweep] (default 8)"},
      {"holdout", "M", "held-out runs, drawn with holdout_seed, evaluated at the start and the result (default 32)"},
      {"holdout_seed", "S", "the held-out runs' sweep seed (default sweep.seed + 1)"},
      {"aggregate", "mean | cvar ALPHA", "over the draws: the mean, or the mean of the worst ALPHA fraction (default mean)"},
      {"optimizer", "slsqp | ccsaq | mma | lbfgs | cobyla | bobyqa", "NLopt's algorithm; the first four use gradients (default slsqp)"},
      {"starts", "K", "starts: the configured values, then K-1 random points in the bounds (default 1)"},
      {"start_seed", "S", "the random starts' seed (default 1)"},
      {"max_evals", "N", "objective evaluations per start (default 40)"},
      {"xtol_rel", "X", "NLopt's relative tolerance on the variables (default 1e-4)"},
      {"ftol_rel", "X", "NLopt's relative tolerance on the cost (default 1e-6)"},
      {"penalty", "P", "the cost of a draw that stops (default 10; the start costs about sum W per draw)"},
  };
  return keys;
}

std::string AllowedKeys() {
  std::string s;
  for (const TuneKey& k : TuneKeys()) s += (s.empty() ? "" : ", ") + std::string(k.name);
  return s;
}

std::string Trim(const std::string& s) {
  const size_t b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return "";
  return s.substr(b, s.find_last_not_of(" \t\r\n") - b + 1);
}

std::vector<std::string> Words(const std::string& v) {
  std::vector<std::string> out;
  std::string cur;
  for (char ch : v) {
    if (ch == ' ' || ch == '\t' || ch == ',') {
      if (!cur.empty()) out.push_back(cur);
      cur.clear();
    } else {
      cur += ch;
    }
  }
  if (!cur.empty()) out.push_back(cur);
  return out;
}

[[noreturn]] void Refuse(const std::string& key, const std::string& value, const std::string& why) {
  throw ConfigError("tune." + key + " = '" + ShowValue(value) + "': " + why);
}

double Number(const std::string& key, const std::string& word, const std::string& value) {
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(word.c_str(), &end);
  if (word.empty() || end != word.c_str() + word.size() || !std::isfinite(v) || errno == ERANGE)
    Refuse(key, value, "'" + ShowValue(word) + "' is not a finite number");
  return v;
}

double OneNumber(const std::string& key, const std::string& value) {
  const std::vector<std::string> w = Words(value);
  if (w.size() != 1) Refuse(key, value, "expected one number");
  return Number(key, w[0], value);
}

long Count(const std::string& key, const std::string& value, long lo, long hi) {
  const double v = OneNumber(key, value);
  if (v != std::floor(v) || v < lo || v > hi)
    Refuse(key, value, "expected an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return static_cast<long>(v);
}

std::vector<double> Numbers(const std::string& key, const std::string& value) {
  std::vector<double> out;
  for (const std::string& w : Words(value)) out.push_back(Number(key, w, value));
  return out;
}

}  // namespace

bool TuneSettings::gradient_based() const { return optimizer != "cobyla" && optimizer != "bobyqa"; }

std::string ExtractTuneSection(const std::string& ini_text, std::string* rest) {
  std::string tune, other, section;
  size_t start = 0;
  while (start <= ini_text.size()) {
    size_t end = ini_text.find('\n', start);
    const bool last = end == std::string::npos;
    if (last) end = ini_text.size();
    const std::string line = ini_text.substr(start, end - start);
    const std::string t = Trim(line.substr(0, line.find('#')));
    bool mine = false;
    if (!t.empty() && t.front() == '[' && t.back() == ']') {
      section = Trim(t.substr(1, t.size() - 2));
      mine = section == "tune";
    } else {
      mine = section == "tune";
    }
    if (mine) tune += line + "\n";
    other += (mine ? std::string() : line) + (last ? "" : "\n");
    if (last) break;
    start = end + 1;
  }
  if (rest != nullptr) *rest = other;
  return tune;
}

TuneSettings ParseTuneSettings(const std::string& section_text, const std::string& origin,
                               const std::vector<std::pair<std::string, std::string>>& overrides, const Config& cfg) {
  // key -> value, the file first, then the command line (a key given twice in one is refused).
  std::map<std::string, std::string> kv;
  std::vector<std::string> order;
  {
    std::set<std::string> seen;
    std::istringstream in(section_text);
    std::string line;
    int n = 0;
    while (std::getline(in, line)) {
      ++n;
      const std::string t = Trim(line.substr(0, line.find('#')));
      if (t.empty() || (t.front() == '[' && t.back() == ']')) continue;
      const size_t eq = t.find('=');
      if (eq == std::string::npos)
        throw ConfigError(origin + ": [tune]: invalid line '" + ShowValue(t) + "' (expected 'key = value')");
      const std::string k = Trim(t.substr(0, eq)), v = Trim(t.substr(eq + 1));
      if (!seen.insert(k).second) throw ConfigError(origin + ": key 'tune." + ShowValue(k) + "' is given more than once");
      kv[k] = v;
      order.push_back(k);
    }
    std::set<std::string> cli;
    for (const auto& [k, v] : overrides) {
      if (!cli.insert(k).second) throw ConfigError("--tune." + ShowValue(k) + " is given more than once on the command line");
      if (!kv.count(k)) order.push_back(k);
      kv[k] = v;
    }
  }
  std::set<std::string> known;
  for (const TuneKey& k : TuneKeys()) known.insert(k.name);
  for (const std::string& k : order) {
    if (!known.count(k)) throw ConfigError("unknown key 'tune." + ShowValue(k) + "' (keys of [tune]: " + AllowedKeys() + ")");
    if (kv[k].empty()) throw ConfigError("tune." + k + " has an empty value");
  }
  TuneSettings s;
  for (const std::string& k : order) s.text += k + " = " + kv[k] + "\n";
  auto has = [&](const char* k) { return kv.count(k) > 0; };
  if (!has("parameters")) throw ConfigError("tune.parameters is required (e.g. parameters = controller.kp controller.kv)");
  s.parameters = Words(kv["parameters"]);
  {
    std::set<std::string> seen;
    for (const std::string& p : s.parameters)
      if (!seen.insert(p).second) Refuse("parameters", kv["parameters"], "'" + ShowValue(p) + "' is given twice");
  }
  const size_t P = s.parameters.size();
  if (P == 0) Refuse("parameters", kv["parameters"], "no parameter");
  if (static_cast<int>(P) > sensitivity::kMaxParameters)
    Refuse("parameters", kv["parameters"], "at most " + std::to_string(sensitivity::kMaxParameters) + " parameters");
  // Each parameter must be differentiable for this law and loop (the evaluator's own refusal).
  {
    const std::vector<std::string> allowed = DifferentiableParameters(cfg);
    for (const std::string& p : s.parameters)
      if (std::find(allowed.begin(), allowed.end(), p) == allowed.end()) {
        std::string list;
        for (const std::string& a : allowed) list += (list.empty() ? "" : ", ") + a;
        Refuse("parameters", kv["parameters"], "'" + ShowValue(p) + "' is not a differentiable parameter of " +
                                                   cfg.controller.type + " (allowed: " + list + ")");
      }
  }
  for (const char* b : {"lower", "upper"}) {
    if (!has(b)) throw ConfigError(std::string("tune.") + b + " is required (one bound per parameter)");
    std::vector<double>& v = std::string(b) == "lower" ? s.lower : s.upper;
    v = Numbers(b, kv[b]);
    if (v.size() != P) Refuse(b, kv[b], "expected " + std::to_string(P) + " numbers, one per parameter");
  }
  s.log_transform.assign(P, true);
  if (has("transform")) {
    const std::vector<std::string> w = Words(kv["transform"]);
    if (w.size() != 1 && w.size() != P)
      Refuse("transform", kv["transform"], "expected one word or " + std::to_string(P) + " (log | linear)");
    for (size_t i = 0; i < P; ++i) {
      const std::string& t = w[w.size() == 1 ? 0 : i];
      if (t != "log" && t != "linear") Refuse("transform", kv["transform"], "'" + ShowValue(t) + "': allowed: log, linear");
      s.log_transform[i] = t == "log";
    }
  }
  for (size_t i = 0; i < P; ++i) {
    const double p0 = GetParameter(cfg, s.parameters[i]);
    const std::string what = s.parameters[i] + " = " + detail::FormatDouble(p0);
    if (!(s.lower[i] < s.upper[i]))
      Refuse("lower", kv["lower"], "the bounds of " + s.parameters[i] + " are empty (lower must be < upper)");
    if (!(s.lower[i] <= p0 && p0 <= s.upper[i]))
      Refuse("lower", kv["lower"] + " / " + kv["upper"],
             "the bounds [" + detail::FormatDouble(s.lower[i]) + ", " + detail::FormatDouble(s.upper[i]) +
                 "] do not bracket the start " + what);
    if (s.log_transform[i] && !(s.lower[i] > 0.0 && p0 > 0.0))
      Refuse("transform", has("transform") ? kv["transform"] : "log",
             "log needs lower > 0 and a start > 0 (" + s.parameters[i] + "); use linear for it");
  }
  if (has("weights")) {
    const std::vector<std::string> w = Words(kv["weights"]);
    if (w.empty() || w.size() % 2 != 0) Refuse("weights", kv["weights"], "expected NAME W pairs");
    s.weights.clear();
    std::set<std::string> seen;
    for (size_t i = 0; i < w.size(); i += 2) {
      const auto& names = sensitivity::kCostNames;
      if (std::find(names.begin(), names.end(), w[i]) == names.end())
        Refuse("weights", kv["weights"], "'" + ShowValue(w[i]) +
                                             "' is not a cost (allowed: tracking_ise, final_error, effort, torque_excess, det_margin)");
      if (!seen.insert(w[i]).second) Refuse("weights", kv["weights"], "'" + w[i] + "' is given twice");
      const double W = Number("weights", w[i + 1], kv["weights"]);
      if (!(W > 0.0)) Refuse("weights", kv["weights"], "the weight of " + w[i] + " must be > 0");
      s.weights.emplace_back(w[i], W);
    }
  }
  if (has("cost_from")) {
    s.cost_from = OneNumber("cost_from", kv["cost_from"]);
    if (!(s.cost_from >= 0.0 && s.cost_from < cfg.solver.t_final))
      Refuse("cost_from", kv["cost_from"], "must be in [0, solver.t_final = " + detail::FormatDouble(cfg.solver.t_final) + ")");
  }
  if (has("torque")) {
    const std::string t = Trim(kv["torque"]);
    if (t == "off") s.torque = TuneSettings::Torque::kOff;
    else if (t == "penalty") s.torque = TuneSettings::Torque::kPenalty;
    else if (t == "constraint") s.torque = TuneSettings::Torque::kConstraint;
    else Refuse("torque", t, "allowed: off, penalty, constraint");
    if (s.torque != TuneSettings::Torque::kOff && !cfg.effects.torque_limited())
      Refuse("torque", t, "needs a torque limit (actuator.tau_max > 0)");
  }
  auto positive = [&](const char* k, double* out) {
    if (!has(k)) return;
    *out = OneNumber(k, kv[k]);
    if (!(*out > 0.0)) Refuse(k, kv[k], "must be > 0");
  };
  positive("torque_weight", &s.torque_weight);
  positive("torque_tol", &s.torque_tol);
  positive("det_tol", &s.det_tol);
  positive("xtol_rel", &s.xtol_rel);
  positive("ftol_rel", &s.ftol_rel);
  positive("penalty", &s.penalty);
  if (has("gain_margin") && Trim(kv["gain_margin"]) != "off") {
    s.gain_margin = OneNumber("gain_margin", kv["gain_margin"]);
    if (!(s.gain_margin >= 0.0 && s.gain_margin < 1.0)) Refuse("gain_margin", kv["gain_margin"], "must be in [0, 1) or off");
  }
  if (has("det_margin") && Trim(kv["det_margin"]) != "off") {
    s.det_margin = OneNumber("det_margin", kv["det_margin"]);
    if (!(s.det_margin > 0.0 && s.det_margin < 1.0)) Refuse("det_margin", kv["det_margin"], "must be in (0, 1) or off");
  }
  if (has("draws")) s.draws = Count("draws", kv["draws"], 1, 100000);
  if (cfg.sweep.runs <= 0 || cfg.sweep.keys.empty())
    throw ConfigError("tune.draws: the training draws are runs of the [sweep] section, and the configuration has none "
                      "(add [sweep] with the keys to draw, e.g. initial.theta_k_hat = factor uniform 0.8 1.2)");
  if (has("holdout")) s.holdout = Count("holdout", kv["holdout"], 1, 1000000);
  s.holdout_seed = cfg.sweep.seed + 1;
  if (has("holdout_seed")) {
    s.holdout_seed = static_cast<unsigned long long>(Count("holdout_seed", kv["holdout_seed"], 0, 9000000000000000L));
    s.holdout_seed_set = true;
  }
  if (s.holdout_seed == cfg.sweep.seed)
    Refuse("holdout_seed", kv.count("holdout_seed") ? kv["holdout_seed"] : "", "must differ from sweep.seed (held-out draws are not training draws)");
  if (has("aggregate")) {
    const std::vector<std::string> w = Words(kv["aggregate"]);
    if (w.size() == 1 && w[0] == "mean") s.cvar_alpha = 0.0;
    else if (w.size() == 2 && w[0] == "cvar") {
      s.cvar_alpha = Number("aggregate", w[1], kv["aggregate"]);
      if (!(s.cvar_alpha > 0.0 && s.cvar_alpha <= 1.0)) Refuse("aggregate", kv["aggregate"], "cvar ALPHA needs 0 < ALPHA <= 1");
    } else {
      Refuse("aggregate", kv["aggregate"], "allowed: mean, cvar ALPHA");
    }
  }
  if (has("optimizer")) {
    s.optimizer = Trim(kv["optimizer"]);
    const std::set<std::string> algs = {"slsqp", "ccsaq", "mma", "lbfgs", "cobyla", "bobyqa"};
    if (!algs.count(s.optimizer)) Refuse("optimizer", s.optimizer, "allowed: slsqp, ccsaq, mma, lbfgs (gradients), cobyla, bobyqa");
  }
  if (has("starts")) s.starts = static_cast<int>(Count("starts", kv["starts"], 1, 1000));
  if (has("start_seed")) s.start_seed = static_cast<unsigned long long>(Count("start_seed", kv["start_seed"], 0, 9000000000000000L));
  if (has("max_evals")) s.max_evals = Count("max_evals", kv["max_evals"], 1, 1000000);
  const bool constrained = s.gain_margin >= 0.0 || s.det_margin > 0.0 || s.torque == TuneSettings::Torque::kConstraint;
  if (constrained && (s.optimizer == "lbfgs" || s.optimizer == "bobyqa"))
    Refuse("optimizer", s.optimizer, "takes bounds only, and gain_margin, det_margin or torque = constraint ask for "
                                     "constraints (use slsqp, ccsaq, mma or cobyla)");
  // The costs the evaluator is asked for, checked by preparing it once (a refused effect, such
  // as camera.quantize, or a parameter of the loop's, is refused here by name).
  {
    SensitivityRequest req;
    req.parameters = s.parameters;
    req.costs = TuneCostNames(s);
    req.cost_from = s.cost_from;
    if (s.det_margin > 0.0) req.det_d0 = s.det_margin;
    Config c = cfg;
    c.sweep = SweepConfig{};
    SensitivityEvaluator probe;
    probe.Prepare(c, req);
  }
  return s;
}

std::string TuneKeysHelp() {
  std::ostringstream os;
  os << "[tune] keys (INI [tune] key = value, or --tune.key=value):\n";
  for (const TuneKey& k : TuneKeys()) os << "  tune." << k.name << " = " << k.value << "\n      " << k.help << "\n";
  return os.str();
}

std::vector<std::string> TuneCostNames(const TuneSettings& s) {
  std::set<std::string> want;
  for (const auto& [n, w] : s.weights) want.insert(n);
  want.insert("effort");  // E_0 scales the torque terms, and is reported
  if (s.torque != TuneSettings::Torque::kOff) want.insert("torque_excess");
  if (s.det_margin > 0.0) want.insert("det_margin");
  std::vector<std::string> out;
  for (const char* n : sensitivity::kCostNames)
    if (want.count(n)) out.push_back(n);
  return out;
}

std::vector<std::string> TuneConstraintNames(const Config& base, const TuneSettings& s) {
  std::vector<std::string> out;
  if (s.gain_margin >= 0.0) {
    const int m = LawGainConstraintCount(base);
    for (int j = 0; j < m; ++j) out.push_back("gain_condition[" + std::to_string(j) + "]");
  }
  if (s.torque == TuneSettings::Torque::kConstraint) out.push_back("torque_excess");
  if (s.det_margin > 0.0) out.push_back("det_margin");
  return out;
}

}  // namespace atc::experiment
