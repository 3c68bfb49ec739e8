// Costs and their gradients by forward sensitivities (experiment/sensitivity.h): the parameters'
// names, the solver's view of the loop with its sensitivity callbacks, and the driver loop that
// carries the sensitivities across the events.
#include "atc/experiment/sensitivity.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <set>
#include <stdexcept>

#include "atc/experiment/events.h"
#include "atc/experiment/law_modules.h"
#include "atc/experiment/registered_laws.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/run_plan.h"
#include "atc/experiment/run_result.h"
#include "config_internal.h"
#include "sensitivity_internal.h"

namespace atc::experiment {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

using sensitivity::Cost;
using sensitivity::Parameter;
using sensitivity::ParameterKind;

const std::vector<detail::SensitivityLaw>& Laws() {
  static const std::vector<detail::SensitivityLaw> laws = {detail::YihWu2020Sensitivity(), detail::SlotineLiSensitivity(),
                                                           detail::CheahLiuSlotineSensitivity(),
                                                           detail::TransposeJacobianSensitivity()};
  return laws;
}

/// The sensitivity model of cfg's law: a built-in law's, else that of the law module (loaded
/// from controller.law_path or ATC_LAW_PATH if it is not yet), which `atc law build` compiles
/// unless told --no-sensitivities.
detail::SensitivityLaw LawOf(const Config& cfg) {
  for (const detail::SensitivityLaw& l : Laws())
    if (l.type == cfg.controller.type) return l;
  const ControllerType* module = FindLoadedLaw(cfg.controller.type);
  if (module == nullptr && IsLawModuleName(cfg.controller.type)) module = &LoadLaw(cfg.controller.type, cfg.controller.law_path);
  if (module == nullptr) throw ConfigError("controller.type = '" + cfg.controller.type + "': no sensitivity model for this law");
  const ControllerType::Sensitivity& s = module->sensitivity;
  if (s.gains == nullptr || s.estimates == nullptr || s.make == nullptr) {
    const LawModule* m = FindLawModule(cfg.controller.type);
    const std::string path = m != nullptr ? m->path : cfg.controller.type;
    if (!s.missing.empty()) throw ConfigError("controller.type = '" + cfg.controller.type + "': the law of the module " + path + " " + s.missing);
    throw ConfigError("controller.type = '" + cfg.controller.type + "': the law module " + path +
                      " was built without a sensitivity model (atc law build --no-sensitivities); build it again without that flag");
  }
  return {module->name, s.gains, s.estimates, s.make};
}

/// "KEY[i]" -> (KEY, i); "KEY" -> (KEY, -1). Returns false for a malformed index.
bool SplitName(const std::string& name, std::string* key, int* index) {
  const size_t open = name.find('[');
  if (open == std::string::npos) {
    *key = name;
    *index = -1;
    return true;
  }
  if (name.back() != ']' || open + 2 > name.size() - 1) return false;
  const std::string digits = name.substr(open + 1, name.size() - open - 2);
  if (digits.empty() || digits.size() > 3 || digits.find_first_not_of("0123456789") != std::string::npos) return false;
  *key = name.substr(0, open);
  *index = std::stoi(digits);
  return true;
}

std::vector<double> KeyValues(const Config& cfg, const KeySpec& k) { return detail::ParseList(k.name, k.get(cfg)); }

const std::vector<std::string>& ArmFields() {
  static const std::vector<std::string> f = {"m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2"};
  return f;
}

std::string Join(const std::vector<std::string>& v) {
  std::string out;
  for (const std::string& s : v) out += (out.empty() ? "" : ", ") + s;
  return out;
}

/// The parameter `name` of cfg's loop, or ConfigError naming it and the allowed ones.
Parameter ParseParameter(const Config& cfg, const std::string& name, const std::vector<std::string>& allowed) {
  auto refuse = [&](const std::string& why) -> Parameter {
    throw ConfigError("--params: '" + ShowValue(name) + "' " + why);
  };
  if (name == "camera.quantize")
    refuse("has no meaningful gradient (rounding to whole pixels: its derivative is 0 almost everywhere)");
  std::string key;
  int index = -1;
  if (!SplitName(name, &key, &index)) refuse("is not KEY or KEY[i] (differentiable: " + Join(allowed) + ")");
  const KeySpec* k = detail::FindKey(key);
  if (k == nullptr) refuse("is not a configuration key (differentiable: " + Join(allowed) + ")");
  if (std::find(allowed.begin(), allowed.end(), name) == allowed.end()) {
    size_t n = 1;
    try {
      n = KeyValues(cfg, *k).size();
    } catch (const ConfigError&) {  // a word key
    }
    if (n > 1 && index < 0)
      refuse("is a vector of " + std::to_string(n) + " entries: name one, " + key + "[0] .. " + key + "[" + std::to_string(n - 1) +
             "] (differentiable: " + Join(allowed) + ")");
    if (index >= 0 && static_cast<size_t>(index) >= n)
      refuse("has no such entry (" + key + " has " + std::to_string(n) + ")");
    if (key.rfind("initial.", 0) == 0)
      refuse("is not read by controller.type = " + cfg.controller.type +
             ": its state does not start from it (differentiable: " + Join(allowed) + ")");
    refuse("is not differentiable for controller.type = " + cfg.controller.type + " (differentiable: " + Join(allowed) + ")");
  }
  Parameter p;
  p.name = name;
  p.index = index;
  const std::string section = detail::Section(key), field = key.substr(section.size() + 1);
  p.field = field;
  if (section == "controller") p.kind = ParameterKind::kGain;
  else if (key == "initial.x_tilde") p.kind = ParameterKind::kInitialXTilde;
  else if (key == "initial.theta_d_hat") p.kind = ParameterKind::kInitialThetaD;
  else if (key == "initial.theta_k_hat") p.kind = ParameterKind::kInitialThetaK;
  else if (key == "robot.payload_mass") p.kind = ParameterKind::kPayloadMass;
  else if (section == "robot") p.kind = ParameterKind::kArm;
  else p.kind = ParameterKind::kCamera;
  p.value = GetParameter(cfg, name);
  return p;
}

}  // namespace

// ---- Names and values ----------------------------------------------------------------------

std::vector<std::string> DifferentiableParameters(const Config& cfg) {
  const detail::SensitivityLaw law = LawOf(cfg);
  std::vector<std::string> out = law.gains();
  for (const std::string& e : law.estimates(cfg)) out.push_back(e);  // only the entries the law's state starts from
  for (const std::string& f : ArmFields()) out.push_back("robot." + f);
  if (UsesEffectsLoop(cfg) && cfg.effects.payload()) out.push_back("robot.payload_mass");
  out.push_back("camera.v1");
  out.push_back("camera.v2");
  out.push_back("camera.x0[0]");
  out.push_back("camera.x0[1]");
  return out;
}

double GetParameter(const Config& cfg, const std::string& name) {
  std::string key;
  int index = -1;
  const KeySpec* k = SplitName(name, &key, &index) ? detail::FindKey(key) : nullptr;
  if (k == nullptr) throw ConfigError("'" + ShowValue(name) + "' is not a configuration key");
  const std::vector<double> v = KeyValues(cfg, *k);
  const size_t i = index < 0 ? 0 : static_cast<size_t>(index);
  if (v.empty() || i >= v.size() || (index < 0 && v.size() != 1))
    throw ConfigError("'" + ShowValue(name) + "' names no single number of " + key);
  return v[i];
}

void SetParameter(Config& cfg, const std::string& name, double value) {
  std::string key;
  int index = -1;
  const KeySpec* k = SplitName(name, &key, &index) ? detail::FindKey(key) : nullptr;
  if (k == nullptr) throw ConfigError("'" + ShowValue(name) + "' is not a configuration key");
  std::vector<double> v = KeyValues(cfg, *k);
  const size_t i = index < 0 ? 0 : static_cast<size_t>(index);
  if (v.empty() || i >= v.size() || (index < 0 && v.size() != 1))
    throw ConfigError("'" + ShowValue(name) + "' names no single number of " + key);
  v[i] = value;
  k->set(cfg, key, detail::FormatVector(v));
}

// ---- The solver's view ---------------------------------------------------------------------

/// The loop as the integrator sees it: f, its Jacobian and the root functions of the run's
/// model (ModelSystem, exactly as atc run integrates it), plus the sensitivity model's (S), (QS)
/// and quadratures, and TESTING ONLY root functions that force restarts.
class SensitivitySystem final : public solver::OdeSystem {
 public:
  void Set(const closed_loop::Model& model, const sensitivity::LoopSensitivity* sens, int forced, double t_final) {
    base_.Set(model);
    sens_ = sens;
    n_ = model.size();
    nint_ = model.integrated_size();
    z_.assign(n_, 0.0);
    s_held_.assign(static_cast<size_t>(sens->parameter_count()) * (n_ - nint_), 0.0);
    forced_ = forced;
    t_final_ = t_final;
  }
  ModelSystem& base() { return base_; }
  /// The held inputs (from a full state) that f reads.
  void SetHeld(const double* z) {
    base_.SetHeld(z);
    std::copy(z + nint_, z + n_, z_.begin() + nint_);
  }
  /// The held inputs' sensitivities, parameter-major, that (S) and (QS) read.
  double* held_sensitivities() { return s_held_.data(); }
  int stop_root_count() const { return base_.root_count(); }

  int size() const override { return base_.size(); }
  int CalcRhs(double t, const double* z, double* zdot) noexcept override { return base_.CalcRhs(t, z, zdot); }
  bool has_jacobian() const override { return true; }
  int CalcJacobian(double t, const double* z, const double* fz, double* J) noexcept override {
    return base_.CalcJacobian(t, z, fz, J);
  }
  /// The model's roots (stops, kinks), then the forced restarts.
  int root_count() const override { return base_.root_count() + (forced_ > 0 ? 1 : 0); }
  int root_direction(int i) const override { return i < base_.root_count() ? base_.root_direction(i) : 0; }
  int CalcRoots(double t, const double* z, double* g) noexcept override {
    base_.CalcRoots(t, z, g);
    if (forced_ > 0) g[base_.root_count()] = std::cos(M_PI * forced_ * t / t_final_);  // roots at (k + 1/2) T / N
    return 0;
  }
  int CalcSensitivityRhs(double t, const double* z, const double*, int, const double* const* s,
                         double* const* sdot) noexcept override {
    return sens_->CalcSensitivityRhs(t, Full(z), s, s_held_.data(), sdot) ? 0 : 1;
  }
  int quadrature_count() const override { return sens_->quadrature_count(); }
  int CalcQuadratureRhs(double t, const double* z, double* q) noexcept override {
    return sens_->CalcCostRates(t, Full(z), q) ? 0 : 1;
  }
  int CalcQuadratureSensitivityRhs(double t, const double* z, int, const double* const* s, const double*,
                                   double* const* qs) noexcept override {
    return sens_->CalcCostRateSensitivities(t, Full(z), s, s_held_.data(), qs) ? 0 : 1;
  }

 private:
  const double* Full(const double* z) {
    std::copy(z, z + nint_, z_.begin());
    return z_.data();
  }
  ModelSystem base_;
  const sensitivity::LoopSensitivity* sens_ = nullptr;
  int n_ = 0, nint_ = 0, forced_ = 0;
  double t_final_ = 1.0;
  std::vector<double> z_, s_held_;
};

/// What one evaluation works in, sized by Prepare and reused.
struct SensitivityEvaluator::Buffers {
  Config cfg;                                        // the configuration at p
  std::unique_ptr<closed_loop::Model> model;
  std::unique_ptr<sensitivity::LoopSensitivity> sens;
  std::unique_ptr<Events> events;
  std::vector<double> z, zc, S, Sint, q, qs, scap, stau, grad, atolq;
  // Frames captured and not yet delivered, with their sensitivities: [x (2), x^ (2)] per parameter.
  std::vector<double> ring;
  std::vector<long> ring_frame;
  size_t head = 0, queued = 0;
  std::vector<double> last_delivered;  // the last delivered frame's sensitivities
  int at_x = -1, at_x_hat = -1, at_xdot = -1, at_tau = -1;  // held blocks in the full state
};

SensitivityEvaluator::SensitivityEvaluator() : system_(std::make_unique<SensitivitySystem>()), buffers_(std::make_unique<Buffers>()) {}
SensitivityEvaluator::~SensitivityEvaluator() = default;

void SensitivityEvaluator::Prepare(const Config& cfg, const SensitivityRequest& request) {
  if (cfg.controller.mutation != "none")
    RefuseKey(cfg, "controller.mutation", "sensitivities are built for the production laws only (none)");
  if (cfg.solver.fault != SolverConfig::Fault::kNone)
    RefuseKey(cfg, "solver.fault", "a TESTING ONLY fault is not differentiated (none)");
  if (UsesEffectsLoop(cfg) && cfg.effects.quantize)
    RefuseKey(cfg, "camera.quantize",
              "has no meaningful gradient (rounding to whole pixels: its derivative is 0 almost everywhere); set it to false");
  if (request.parameters.empty()) throw ConfigError("--params: at least one parameter is needed");
  if (static_cast<int>(request.parameters.size()) > sensitivity::kMaxParameters)
    throw ConfigError("--params: at most " + std::to_string(sensitivity::kMaxParameters) + " parameters at once (" +
                      std::to_string(request.parameters.size()) + " given)");
  const std::vector<std::string> allowed = DifferentiableParameters(cfg);
  std::vector<Parameter> params;
  std::set<std::string> seen;
  for (const std::string& name : request.parameters) {
    if (!seen.insert(name).second) throw ConfigError("--params: '" + ShowValue(name) + "' is given twice");
    params.push_back(ParseParameter(cfg, name, allowed));
  }
  // The costs, in the pinned order.
  std::vector<Cost> costs;
  std::vector<std::string> all(sensitivity::kCostNames.begin(), sensitivity::kCostNames.end());
  std::set<std::string> cseen;
  for (const std::string& c : request.costs) {
    const auto it = std::find(all.begin(), all.end(), c);
    if (it == all.end()) throw ConfigError("--costs: '" + ShowValue(c) + "' is not a cost (allowed: " + Join(all) + ")");
    if (!cseen.insert(c).second) throw ConfigError("--costs: '" + ShowValue(c) + "' is given twice");
  }
  for (size_t i = 0; i < all.size(); ++i)
    if (cseen.count(all[i])) costs.push_back(static_cast<Cost>(i));
  if (costs.empty()) throw ConfigError("--costs: at least one cost is needed (allowed: " + Join(all) + ")");
  if (!(request.cost_from >= 0.0 && request.cost_from < cfg.solver.t_final))
    throw ConfigError("--cost-from = " + detail::FormatDouble(request.cost_from) + ": must be in [0, solver.t_final = " +
                      detail::FormatDouble(cfg.solver.t_final) + ")");
  if (!(request.det_d0 > 0.0 && std::isfinite(request.det_d0)))
    throw ConfigError("--det-d0 = " + detail::FormatDouble(request.det_d0) + ": must be > 0");
  if (request.testing_forced_restarts < 0) throw ConfigError("testing_forced_restarts must be >= 0");
  base_ = cfg;
  base_.sweep = SweepConfig{};
  request_ = request;
  parameters_ = params;
  costs_ = costs;
  names_ = request.parameters;
  configured_.clear();
  for (const Parameter& p : params) configured_.push_back(p.value);
  // The initial estimates the law does not read (its s(0) column is zero, and nothing else of
  // the loop depends on them), and a theta_k^(0) that a projection moved, are refused.
  Buffers& b = *buffers_;
  b.cfg = base_;
  Validate(b.cfg);
  sensitivity::CostSettings cs;
  cs.costs = costs_;
  std::unique_ptr<sensitivity::LoopSensitivity> probe = MakeLoopSensitivity(b.cfg, params, cs);
  std::vector<double> s0(static_cast<size_t>(probe->parameter_count()) * probe->size());
  probe->InitialSensitivities(s0.data());
  const bool projected = cfg.controller.projection != "none" && (InitialThetaKHat(cfg) - cfg.initial.theta_k_hat).norm() > 0.0;
  for (size_t i = 0; i < params.size(); ++i) {
    const Parameter& p = params[i];
    const bool initial = p.kind == ParameterKind::kInitialXTilde || p.kind == ParameterKind::kInitialThetaD ||
                         p.kind == ParameterKind::kInitialThetaK;
    if (!initial) continue;
    if (p.kind == ParameterKind::kInitialThetaK && projected)
      throw ConfigError("--params: '" + p.name + "' is moved onto the projection's set at t = 0 (controller.projection = " +
                        cfg.controller.projection + "): its derivative through that projection is not differentiated");
    bool any = false;
    for (int k = 0; k < probe->size(); ++k) any = any || s0[i * probe->size() + k] != 0.0;
    if (!any)
      throw ConfigError("--params: '" + p.name + "' is not read by controller.type = " + cfg.controller.type +
                        " (its initial state does not depend on it)");
  }
}

Config SensitivityEvaluator::ConfigAt(const std::vector<double>& p) const {
  if (p.size() != names_.size()) throw std::invalid_argument("SensitivityEvaluator: wrong number of parameter values");
  Config c = base_;
  for (size_t i = 0; i < p.size(); ++i) SetParameter(c, names_[i], p[i]);
  return c;
}

// One function of about 330 lines, left so for now: its locals are the state the driver carries
// across the events (the integrator's vectors, the held inputs' sensitivities, the queued
// frames, the samples), and a split would turn them into a class; that change waits for a stop
// with the time to run the whole suite and CI after it.
const SensitivityResult& SensitivityEvaluator::Evaluate(const std::vector<double>& p, bool with_gradient) {
  const auto start = std::chrono::steady_clock::now();
  if (p.size() != names_.size()) throw std::invalid_argument("SensitivityEvaluator::Evaluate: wrong number of parameter values");
  SensitivityResult& out = result_;
  out.status = status::kOk;
  out.message.clear();
  out.t_end = 0.0;
  out.with_gradient = with_gradient;
  out.values = p;
  out.events = out.restarts = 0;
  out.samples_reached = 0;
  out.costs.resize(costs_.size());
  const int np = static_cast<int>(p.size());
  for (size_t c = 0; c < costs_.size(); ++c) {
    out.costs[c].name = sensitivity::kCostNames[static_cast<size_t>(costs_[c])];
    out.costs[c].value = kNaN;
    out.costs[c].gradient.assign(with_gradient ? np : 0, kNaN);
  }
  auto finish = [&] {
    out.wall_time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return std::cref(out);
  };

  Buffers& b = *buffers_;
  b.cfg = base_;
  for (int i = 0; i < np; ++i) {
    SetParameter(b.cfg, names_[i], p[i]);
    parameters_[i].value = p[i];
  }
  try {
    Validate(b.cfg);
  } catch (const ConfigError& e) {
    out.status = status::kInvalidConfig;
    out.message = e.what();
    return finish();
  }
  const Config& cfg = b.cfg;
  b.model = MakeModel(cfg);
  const closed_loop::Model& model = *b.model;
  sensitivity::CostSettings cs;
  cs.costs = costs_;
  cs.cost_from = request_.cost_from;
  cs.det_d0 = request_.det_d0;
  for (int i = 0; i < 2; ++i) cs.tau_max(i) = cfg.effects.tau_max(i) > 0.0 ? cfg.effects.tau_max(i) : kInf;
  b.sens = MakeLoopSensitivity(cfg, parameters_, cs, request_.testing_flip_parameter_derivative);
  const sensitivity::LoopSensitivity& sens = *b.sens;
  const double T = cfg.solver.t_final;
  system_->Set(model, b.sens.get(), request_.testing_forced_restarts, T);
  const solver::SolverOptions options = MakeSolverOptions(cfg, model);
  if (!integrator_ || integrator_->size() != model.integrated_size() || integrator_->options().method != options.method ||
      integrator_->options().linear_solver != options.linear_solver) {
    integrator_.reset();
    integrator_ = std::make_unique<solver::CvodeIntegrator>(*system_, options);
  }
  solver::CvodeIntegrator& cv = *integrator_;

  const int n = model.size(), nint = model.integrated_size(), nh = n - nint, nq = sens.quadrature_count();
  b.z.assign(n, 0.0);
  b.zc.assign(n, 0.0);
  b.S.assign(static_cast<size_t>(np) * n, 0.0);
  b.Sint.assign(static_cast<size_t>(np) * nint, 0.0);
  b.q.assign(std::max(nq, 1), 0.0);
  b.qs.assign(static_cast<size_t>(np) * std::max(nq, 1), 0.0);
  b.scap.assign(static_cast<size_t>(np) * 4, 0.0);
  b.stau.assign(static_cast<size_t>(np) * 2, 0.0);
  b.grad.assign(np, 0.0);
  double* z = b.z.data();
  double* S = b.S.data();
  double* s_held = system_->held_sensitivities();
  // S's integrated rows <-> Sint (what the integrator holds), its held rows <-> s_held.
  auto to_full = [&](const double* sint) {
    for (int i = 0; i < np; ++i) {
      std::copy(sint + static_cast<size_t>(i) * nint, sint + static_cast<size_t>(i + 1) * nint, S + static_cast<size_t>(i) * n);
      std::copy(s_held + static_cast<size_t>(i) * nh, s_held + static_cast<size_t>(i + 1) * nh, S + static_cast<size_t>(i) * n + nint);
    }
  };
  auto held_from_full = [&] {
    for (int i = 0; i < np; ++i)
      std::copy(S + static_cast<size_t>(i) * n + nint, S + static_cast<size_t>(i + 1) * n, s_held + static_cast<size_t>(i) * nh);
  };
  auto int_from_full = [&] {
    for (int i = 0; i < np; ++i)
      std::copy(S + static_cast<size_t>(i) * n, S + static_cast<size_t>(i) * n + nint, b.Sint.data() + static_cast<size_t>(i) * nint);
  };
  auto set_rows = [&](int at, const double* src, int stride, int offset, int count) {
    for (int i = 0; i < np; ++i)
      for (int k = 0; k < count; ++k) S[static_cast<size_t>(i) * n + at + k] = src[static_cast<size_t>(i) * stride + offset + k];
  };

  model.InitialState(z);
  sens.InitialSensitivities(S);
  const bool events_on = nint != n;
  const EffectsConfig& e = cfg.effects;
  const bool track = with_gradient && !request_.testing_skip_held_jump;
  if (events_on) {
    auto at = [&](const char* name) { return model.block(name)->offset; };
    b.at_x = at("x_held");
    b.at_x_hat = at("x_hat_at_capture");
    b.at_xdot = at("xdot_held");
    b.at_tau = at("tau_held");
    b.events = std::make_unique<Events>(cfg, model);
    const double latency = e.total_latency();
    const size_t capacity = e.fps > 0.0 ? static_cast<size_t>(std::floor(latency * e.fps)) + 3 : 1;
    b.ring.assign(capacity * np * 4, 0.0);
    b.ring_frame.assign(capacity, -1);
    b.head = b.queued = 0;
    b.last_delivered.assign(static_cast<size_t>(np) * 4, 0.0);
    b.events->Start(z);
    if (with_gradient && e.fps > 0.0) {  // frame 0, held from t = 0
      double cap[4];
      sens.CaptureSensitivity(0.0, z, S, cap, b.scap.data());
      set_rows(b.at_x, b.scap.data(), 4, 0, 2);
      set_rows(b.at_x_hat, b.scap.data(), 4, 2, 2);
      std::copy(b.scap.begin(), b.scap.end(), b.last_delivered.begin());
      if (latency > 0.0) {
        std::copy(b.scap.begin(), b.scap.end(), b.ring.begin());
        b.ring_frame[0] = 0;
        b.queued = 1;
      }
    }
    if (with_gradient && e.torque_held()) {
      double tau[2];
      sens.CommandedTorqueSensitivity(0.0, z, S, tau, b.stau.data());
      set_rows(b.at_tau, b.stau.data(), 2, 0, 2);
    }
  }
  held_from_full();
  int_from_full();
  system_->SetHeld(z);
  cv.Reset(0.0, z, options);
  if (nq > 0) {
    std::vector<double>& atolq = b.atolq;
    atolq.clear();
    for (Cost c : sens.quadratures()) atolq.push_back(options.atol[0] * sensitivity::kCostScales[static_cast<size_t>(c)]);
    cv.StartQuadratures(b.q.data(), atolq);
  }
  if (with_gradient) {
    solver::SensitivityOptions so;
    so.corrector = request_.corrector;
    so.testing_state_only_restart = request_.testing_state_only_restart;
    for (const double v : p) so.pbar.push_back(v != 0.0 ? std::fabs(v) : 1.0);
    cv.StartSensitivities(np, b.Sint.data(), nullptr, so);
  }
  // Stops: the next event update, the start of tracking_ise's integral, the end.
  bool cost_from_pending = request_.cost_from > 0.0;
  auto set_stop = [&] {
    double stop = T;
    if (b.events && b.events->next_update() < stop) stop = b.events->next_update();
    if (cost_from_pending && request_.cost_from < stop) stop = request_.cost_from;
    cv.SetStopTime(stop);
  };
  set_stop();
  const int n_stops = static_cast<int>(model.stops().size());
  const int n_model_roots = system_->stop_root_count();
  // Samples (dz/dp at the output grid, when asked for).
  const bool samples = with_gradient && request_.sample_sensitivities;
  const std::vector<double> times = samples ? SampleTimes(cfg) : std::vector<double>{};
  const int N = static_cast<int>(times.size());
  if (samples) out.sample_sensitivities.assign(static_cast<size_t>(N) * n * np, kNaN);
  else out.sample_sensitivities.clear();
  int k = 0;
  auto record_samples = [&](double t_step, bool at_event) {
    const double before = at_event ? t_step - 1e-12 * (1.0 + std::fabs(t_step)) : t_step;
    while (k < N && (at_event ? times[k] < before : times[k] <= t_step)) {
      if (!cv.InterpolateSensitivities(times[k], b.Sint.data())) break;
      to_full(b.Sint.data());
      double* row = out.sample_sensitivities.data() + static_cast<size_t>(k) * n * np;
      for (int s = 0; s < n; ++s)
        for (int i = 0; i < np; ++i) row[static_cast<size_t>(s) * np + i] = S[static_cast<size_t>(i) * n + s];
      ++k;
    }
  };
  // A captured frame's sensitivities [x (2), x^ (2)] per parameter, from S at the capture, queued
  // until its delivery.
  auto queue_frame = [&](double tc, const double* zc, long frame) {
    double cap[4];
    sens.CaptureSensitivity(tc, zc, S, cap, b.scap.data());
    if (b.queued == b.ring_frame.size()) throw std::logic_error("SensitivityEvaluator: more frames in flight than the latency allows");
    const size_t slot = (b.head + b.queued) % b.ring_frame.size();
    std::copy(b.scap.begin(), b.scap.end(), b.ring.begin() + static_cast<std::ptrdiff_t>(slot * np * 4));
    b.ring_frame[slot] = frame;
    ++b.queued;
  };
  auto restart = [&](double t) {
    cv.Restart(t, z);  // CVodeReInit and, for what is on, the re-inits from values interpolated at t
    ++out.restarts;
    set_stop();
  };

  bool done = false;
  while (!done) {
    const solver::AdvanceResult r = cv.Step(T);
    if (r.kind == solver::AdvanceResult::Kind::kFailure) {
      out.t_end = r.t;
      const bool non_finite = system_->base().saw_non_finite();
      out.status = non_finite ? status::kNonFiniteState : r.flag_name;
      out.message = r.flag_name + (r.message.empty() ? "" : ": " + r.message);
      break;
    }
    const bool root = r.kind == solver::AdvanceResult::Kind::kRoot;
    int which = -1;  // 0: a stop, 1: a kink, 2: a forced restart
    if (root) {
      for (int i = 0; i < static_cast<int>(r.roots.size()) && which < 0; ++i)
        if (r.roots[i] != 0) which = i < n_stops ? 0 : i < n_model_roots ? 1 : 2;
      if (which == 0)
        for (int i = 0; i < n_stops; ++i)
          if (r.roots[i] != 0) {
            out.status = model.stops()[i].status;
            out.message = model.stops()[i].message;
            break;
          }
    }
    // Frames captured within the step, from its interpolant (a capture does not change f).
    while (b.events && b.events->next_capture() <= r.t && b.events->next_capture() <= T) {
      const double tc = b.events->next_capture();
      const long frame = b.events->frames_captured();
      if (!cv.Interpolate(tc, b.zc.data())) {
        out.status = status::kNonFiniteState;
        out.message = "a camera frame could not be captured from the solver's interpolant";
        break;
      }
      std::copy(z + nint, z + n, b.zc.begin() + nint);
      if (with_gradient) {
        cv.InterpolateSensitivities(tc, b.Sint.data());
        to_full(b.Sint.data());  // S is rebuilt from the integrator at every use
        queue_frame(tc, b.zc.data(), frame);
      }
      b.events->Capture(b.zc.data());
    }
    if (!out.ok() && which != 0) {
      out.t_end = r.t;
      break;
    }
    const bool at_event = r.tstop || (root && which != 0);
    if (samples) record_samples(r.t, at_event);
    if (which == 0) {  // a stop ends the run: reported, never differentiated through
      out.t_end = r.t;
      break;
    }
    if (r.t >= T * (1.0 - 1e-15) && !root) {
      done = true;
      break;
    }
    if (root) {  // a kink (f is continuous: s too) or a forced restart: the integrated states do not jump
      cv.Interpolate(r.t, z);
      if (which == 1) b.events->Kink(z);
      system_->SetHeld(z);
      restart(r.t);
      continue;
    }
    if (r.tstop) {
      cv.Interpolate(r.t, z);
      if (cost_from_pending && std::fabs(r.t - request_.cost_from) <= 1e-12 * (1.0 + r.t)) cost_from_pending = false;
      if (b.events && std::fabs(b.events->next_update() - r.t) <= 1e-12 * (1.0 + std::fabs(r.t))) {
        const long f0 = b.events->frames_captured(), d0 = b.events->next_delivery(), k0 = b.events->ticks();
        b.events->Update(r.t, z);
        const long f1 = b.events->frames_captured(), d1 = b.events->next_delivery(), k1 = b.events->ticks();
        if (with_gradient) {
          cv.InterpolateSensitivities(r.t, b.Sint.data());
          to_full(b.Sint.data());
          // A frame due within rounding after t is captured by Update, at t (events.h: one
          // instant): its sensitivities are those at t (the integrated states do not jump).
          for (long fr = f0; fr < f1; ++fr) queue_frame(r.t, z, fr);
        }
        if (track) {
          // The delivered frames' sensitivities become the held ones (s_x_held = (dx/dz) s(t_c) + dx/dp).
          for (long d = d0; d < d1; ++d) {
            if (b.queued == 0 || b.ring_frame[b.head] != d) throw std::logic_error("SensitivityEvaluator: frames out of order");
            const double* f = b.ring.data() + b.head * np * 4;
            set_rows(b.at_x, f, 4, 0, 2);
            set_rows(b.at_x_hat, f, 4, 2, 2);
            if (d >= 1)
              for (int i = 0; i < np; ++i)
                for (int a = 0; a < 2; ++a)
                  S[static_cast<size_t>(i) * n + b.at_xdot + a] = (f[i * 4 + a] - b.last_delivered[i * 4 + a]) * e.fps;
            std::copy(f, f + np * 4, b.last_delivered.begin());
            b.head = (b.head + 1) % b.ring_frame.size();
            --b.queued;
          }
          // A tick: s_tau_held = (dtau/dz) s + (dtau/dh) s_h + dtau/dp, after the deliveries.
          if (k1 != k0 && e.torque_held()) {  // ticks() advances, or becomes -1 after the last tick
            double tau[2];
            sens.CommandedTorqueSensitivity(r.t, z, S, tau, b.stau.data());
            set_rows(b.at_tau, b.stau.data(), 2, 0, 2);
          }
          held_from_full();
        } else if (with_gradient) {  // TESTING ONLY: the held inputs keep their sensitivities
          for (long d = d0; d < d1; ++d) {
            b.head = (b.head + 1) % b.ring_frame.size();
            --b.queued;
          }
        }
      }
      system_->SetHeld(z);
      restart(r.t);
    }
  }
  out.events = b.events ? b.events->count() : 0;
  out.stats = cv.stats();
  out.sensitivity_stats = cv.sensitivity_stats();
  out.samples_reached = k;
  if (!out.ok()) return finish();
  out.t_end = T;
  // The costs at T.
  if (!cv.Interpolate(T, z)) {
    out.status = status::kNonFiniteState;
    out.message = "the state at solver.t_final could not be interpolated";
    return finish();
  }
  if (nq > 0) cv.InterpolateQuadratures(T, b.q.data());
  if (with_gradient) {
    cv.InterpolateSensitivities(T, b.Sint.data());
    to_full(b.Sint.data());
    if (nq > 0) cv.InterpolateQuadratureSensitivities(T, b.qs.data());
    if (samples) record_samples(T, false);
  }
  int j = 0;
  for (size_t c = 0; c < costs_.size(); ++c) {
    CostValue& cost = out.costs[c];
    if (costs_[c] == Cost::kFinalError) {
      cost.value = sens.CalcFinalError(T, z, S, b.grad.data());
      if (with_gradient) std::copy(b.grad.begin(), b.grad.end(), cost.gradient.begin());
      continue;
    }
    cost.value = b.q[j];
    if (with_gradient)
      for (int i = 0; i < np; ++i) cost.gradient[i] = b.qs[static_cast<size_t>(i) * nq + j];
    ++j;
  }
  return finish();
}

bool GradientCheck::pass() const {
  for (const Entry& e : entries)
    if (!e.judged || !e.agree) return false;
  return !entries.empty();
}

GradientCheck CheckGradients(const SensitivityResult& ad, SensitivityEvaluator& fd, double step, double tolerance) {
  GradientCheck out;
  out.tolerance = tolerance;
  out.step = step;
  const std::vector<double> p0 = ad.values;
  const size_t P = p0.size(), C = ad.costs.size();
  // D(h) and D(h/2) per parameter and cost.
  std::vector<std::vector<double>> d1(P, std::vector<double>(C, kNaN)), d2 = d1;
  std::vector<bool> ran(P, ad.ok());
  for (size_t i = 0; i < P && ad.ok(); ++i) {
    const double h = step * (std::fabs(p0[i]) >= 1e-3 ? std::fabs(p0[i]) : 1.0);
    for (int half = 0; half < 2; ++half) {
      const double hh = half ? h / 2.0 : h;
      std::vector<double> p = p0, up(C);
      p[i] = p0[i] + hh;
      const SensitivityResult& ru = fd.Evaluate(p, false);
      ran[i] = ran[i] && ru.ok() && ru.costs.size() == C;
      for (size_t c = 0; c < C && ran[i]; ++c) up[c] = ru.costs[c].value;
      p[i] = p0[i] - hh;
      const SensitivityResult& rd = fd.Evaluate(p, false);
      ran[i] = ran[i] && rd.ok() && rd.costs.size() == C;
      for (size_t c = 0; c < C && ran[i]; ++c) (half ? d2 : d1)[i][c] = (up[c] - rd.costs[c].value) / (2.0 * hh);
    }
  }
  for (size_t c = 0; c < C; ++c)
    for (size_t i = 0; i < P; ++i) {
      GradientCheck::Entry e;
      e.cost = ad.costs[c].name;
      e.parameter = i < fd.parameter_names().size() ? fd.parameter_names()[i] : "";
      e.ad = ad.costs[c].gradient.size() == P ? ad.costs[c].gradient[i] : kNaN;
      e.judged = ran[i];
      if (e.judged) {
        e.fd = (4.0 * d2[i][c] - d1[i][c]) / 3.0;
        e.spread = std::fabs(d2[i][c] - d1[i][c]);
        // The differences resolve log-sensitivities down to about 1e-9 (the solver's own error, smooth in p).
        const double floor = 1e-9 * std::fabs(ad.costs[c].value) / std::max(std::fabs(p0[i]), 1e-3);
        const double scale = std::max(std::fabs(e.fd), floor);
        const double diff = std::fabs(e.ad - e.fd);
        e.error = diff == 0.0 ? 0.0 : diff / scale;
        e.agree = diff <= tolerance * scale + 2.0 * e.spread;
      }
      out.entries.push_back(e);
    }
  return out;
}

std::unique_ptr<sensitivity::LoopSensitivity> MakeLoopSensitivity(const Config& cfg, const std::vector<Parameter>& parameters,
                                                                  const sensitivity::CostSettings& costs,
                                                                  bool testing_flip_parameter_derivative) {
  sensitivity::SensitivitySetup setup;
  setup.parameters = parameters;
  setup.costs = costs;
  const lyapunov::LoopSetup loop = MakeLoopSetup(cfg);
  setup.q0 = loop.q0;
  setup.qd0 = loop.qd0;
  setup.estimates = loop.estimates;
  setup.payload_mass = cfg.effects.payload_mass;
  setup.testing_flip_parameter_derivative = testing_flip_parameter_derivative;
  return LawOf(cfg).make(cfg, setup);
}

}  // namespace atc::experiment
