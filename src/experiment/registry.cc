// The registry (experiment/registry.h): its list, from CMake's list of laws (law_list.h), and
// what every law's loop is made from (experiment/registered_laws.h).
#include "atc/experiment/registry.h"

#include <limits>
#include <stdexcept>

#include <cmath>
#include <cstdio>

#include "atc/experiment/law_list.h"
#include "atc/experiment/registered_laws.h"

#include "config_internal.h"

namespace atc::experiment {
namespace {

template <class... Law> std::vector<ControllerType> Entries(LawList<Law...>) { return {Entry<Law>()...}; }

/// Every law's declared keys are numeric [controller] keys, and a legacy key's spelling is one of
/// the law's keys: a law that declares otherwise is a programming error, found at start-up.
void CheckEntry(const ControllerType& t) {
  for (const std::string& k : t.keys) {
    if (detail::FindKey("controller." + k) == nullptr)
      throw std::logic_error("controller.type = " + t.name + " declares the key controller." + k + ", which config_keys.cc lacks");
    bool projection = false;
    for (const std::string& p : ProjectionKeys()) projection = projection || p == k;
    if (!projection) ControllerKeyValues(ControllerConfig{}, k);  // throws for a key without numbers
  }
}

}  // namespace

const std::vector<ControllerType>& Registry() {
  static const std::vector<ControllerType> types = [] {
    std::vector<ControllerType> v = Entries(RegisteredLawList{});
    for (const ControllerType& t : v) CheckEntry(t);
    return v;
  }();
  return types;
}

ControllerValues ControllerKeyValues(const ControllerConfig& c, const std::string& key) {
  if (key == "kp") return {&c.kp, 1};
  if (key == "kv") return {&c.kv, 1};
  if (key == "alpha") return {&c.alpha, 1};
  if (key == "lambda") return {&c.lambda, 1};
  if (key == "k_s") return {&c.k_s, 1};
  if (key == "kd") return {&c.kd, 1};
  if (key == "gamma_d") return {c.gamma_d.data(), static_cast<int>(c.gamma_d.size())};
  if (key == "gamma_k") return {c.gamma_k.data(), static_cast<int>(c.gamma_k.size())};
  if (key == "gamma_g") return {c.gamma_g.data(), static_cast<int>(c.gamma_g.size())};
  throw std::logic_error("controller." + key + " is no numeric [controller] key (ControllerKeyValues)");
}

bool ControllerKeyGiven(const Config& cfg, const std::string& key) {
  const std::string name = "controller." + key;
  if (cfg.explicit_keys.count(name)) return true;
  for (const SweptKey& s : cfg.sweep.keys)
    if (s.key == name) return true;
  return false;
}

namespace detail {

void CheckGainBound(const Config& cfg, const char* key, control::GainBound bound) {
  const ControllerValues v = ControllerKeyValues(cfg.controller, key);
  const std::string name = std::string("controller.") + key;
  if (bound == control::GainBound::kPositive) {
    RequirePositive(cfg, name, v.data, v.size);
    return;
  }
  for (int i = 0; i < v.size; ++i)
    if (!(v.data[i] >= 0.0)) RefuseKey(cfg, name, v.size == 1 ? "must be >= 0" : "every entry must be >= 0");
}

void RefuseSweepOfUnset(const Config& cfg, const char* key) {
  const std::string name = std::string("controller.") + key;
  for (const SweptKey& s : cfg.sweep.keys)
    if (s.key == name)
      Fail("sweep." + name, s.spec, name + " is not given, so a sweep has no entries to set; give " + name + " first");
}

void RefuseBothSpellings(const Config& cfg, const char* legacy, const char* key) {
  const std::string k = std::string("controller.") + key, l = std::string("controller.") + legacy;
  RefuseKey(cfg, k,
            l + " is given too, and for controller.type = " + cfg.controller.type + " it is the legacy spelling of " + k +
                " (read only when " + k + " is not given); give one of them");
}

}  // namespace detail

control::LawContext MakeLawContext(const Config& cfg) {
  control::LawContext c;
  c.g = cfg.robot.g;
  c.projection = MakeProjection(cfg);
  c.theta_k = TrueThetaK(cfg);
  return c;
}

const ControllerType& FindControllerType(const std::string& name) {
  std::string allowed;
  for (const ControllerType& t : Registry()) {
    if (t.name == name) return t;
    allowed += (allowed.empty() ? "" : ", ") + t.name;
  }
  throw ConfigError("controller.type = '" + name + "': unknown controller type (allowed: " + allowed + ")");
}

std::unique_ptr<closed_loop::Model> MakeModel(const Config& cfg) {
  if (UsesEffectsLoop(cfg) && cfg.controller.mutation != "none")
    RefuseKey(cfg, "controller.mutation",
              "the loop with effects (camera.fps, actuator, friction, payload) is built for the production laws only (none)");
  return FindControllerType(cfg.controller.type).make(cfg);
}


closed_loop::EffectSettings MakeEffectSettings(const Config& cfg) {
  const EffectsConfig& e = cfg.effects;
  closed_loop::EffectSettings s;
  s.camera_sampled = e.camera_sampled();
  s.delay_matched = e.camera_sampled() && e.innovation == EffectsConfig::Innovation::kDelayMatched;
  s.velocity_difference = e.camera_sampled() && e.velocity == EffectsConfig::Velocity::kDifference;
  s.torque_held = e.torque_held();
  for (int i = 0; i < 2; ++i)
    s.tau_max(i) = e.tau_max(i) > 0.0 ? e.tau_max(i) : std::numeric_limits<double>::infinity();
  s.friction = e.friction();
  s.viscous = e.friction_viscous;
  s.coulomb = e.friction_coulomb;
  s.smoothing = e.friction_smoothing;
  s.theta_d_payload = model::PayloadThetaD(cfg.robot, e.payload_mass);
  return s;
}

model::ThetaD TrueThetaD(const Config& cfg) { return model::DynamicParameters(cfg.robot); }
camera::ThetaK TrueThetaK(const Config& cfg) {
  return camera::KinematicParameters(cfg.camera, cfg.robot.l1, cfg.robot.l2);
}
double TrueDetJ0(const Config& cfg) {
  return std::fabs(camera::JacobianDeterminant<double>(cfg.initial.q, TrueThetaK(cfg)));
}

const std::vector<std::string>& ProjectionKeys() {
  static const std::vector<std::string> keys = {"projection",    "theta_k_min",        "theta_k_max",     "link_ratio",
                                                "theta_k_floor", "projection_width", "workspace_sin_q2"};
  return keys;
}

namespace {
control::ProjectionSet MakeSet(const ControllerConfig& k) {
  if (k.projection == "box") return control::ProjectionSet::Box(k.theta_k_min, k.theta_k_max, k.projection_width);
  if (k.projection == "ratio_wedge")
    return control::ProjectionSet::RatioWedge(k.link_ratio(0), k.link_ratio(1), k.theta_k_floor(0), k.theta_k_floor(1),
                                              k.projection_width);
  return {};
}
}  // namespace

void ValidateProjection(const Config& c) {
  const ControllerConfig& k = c.controller;
  if (k.projection == "none") {
    for (const std::string& key : ProjectionKeys())
      if (key != "projection" && c.explicit_keys.count("controller." + key))
        RefuseKey(c, "controller." + key, "applies only with controller.projection = box or ratio_wedge");
    return;
  }
  if (k.projection != "box" && k.projection != "ratio_wedge")
    RefuseKey(c, "controller.projection", "allowed: none, box, ratio_wedge");
  RequirePositive(c, "controller.projection_width", &k.projection_width);
  if (!(k.workspace_sin_q2 > 0.0 && k.workspace_sin_q2 < 1.0))
    RefuseKey(c, "controller.workspace_sin_q2", "must be in (0, 1)");
  const camera::ThetaK truth = TrueThetaK(c);
  char buf[512];
  if (k.projection == "box") {
    RequirePositive(c, "controller.theta_k_min", k.theta_k_min.data(), 4);
    if (!(k.theta_k_min.array() < k.theta_k_max.array()).all())
      RefuseKey(c, "controller.theta_k_max", "every entry must exceed controller.theta_k_min's (" +
                                                 KeyValue(c, "controller.theta_k_min") + ")");
    if (!(k.theta_k_min.array() <= truth.array()).all() || !(truth.array() <= k.theta_k_max.array()).all()) {
      std::snprintf(buf, sizeof(buf),
                    "with controller.theta_k_max = '%s', the box must contain the true theta_k (%.6g %.6g %.6g %.6g): "
                    "the certificate's defect is <= 0 only then",
                    KeyValue(c, "controller.theta_k_max").c_str(), truth(0), truth(1), truth(2), truth(3));
      RefuseKey(c, "controller.theta_k_min", buf);
    }
  } else {
    RequirePositive(c, "controller.link_ratio", k.link_ratio.data(), 2);
    RequirePositive(c, "controller.theta_k_floor", k.theta_k_floor.data(), 2);
    if (!(k.link_ratio(0) < k.link_ratio(1))) RefuseKey(c, "controller.link_ratio", "needs rho_lo < rho_hi");
    if (!control::ProjectionSet::RatioWedge(k.link_ratio(0), k.link_ratio(1), k.theta_k_floor(0), k.theta_k_floor(1), 1.0)
             .Contains(truth)) {
      std::snprintf(buf, sizeof(buf),
                    "with controller.theta_k_floor = '%s', the wedge must contain the true theta_k (%.6g %.6g %.6g %.6g; "
                    "ratios %.6g %.6g): the certificate's defect is <= 0 only then",
                    KeyValue(c, "controller.theta_k_floor").c_str(), truth(0), truth(1), truth(2), truth(3),
                    truth(1) / truth(0), truth(3) / truth(2));
      RefuseKey(c, "controller.link_ratio", buf);
    }
  }
  const control::ProjectionSet set = MakeSet(k);
  const double sigma = k.workspace_sin_q2, bound = set.GuaranteedDetBound(sigma);
  if (!(bound > 0.0)) {
    const bool box = k.projection == "box";
    std::snprintf(buf, sizeof(buf),
                  "the set does not guarantee |det J^| > 0 on the band |sin q2| >= controller.workspace_sin_q2 = %.6g "
                  "(guaranteed lower bound %.6g px^2 <= 0 over Omega1, which reaches %.6g px/rad beyond the set with "
                  "controller.projection_width = %.6g; %s)",
                  sigma, bound, set.Reach(), k.projection_width,
                  box ? "the exact minimum over the box's vertices; narrow controller.theta_k_min/theta_k_max"
                      : "the corner criterion needs rho_hi / rho_lo < (1 + sigma) / (1 - sigma), less the boundary layer; "
                        "narrow controller.link_ratio or raise controller.theta_k_floor");
    RefuseKey(c, box ? "controller.theta_k_min" : "controller.link_ratio", buf);
  }
}

control::ProjectionSetup MakeProjection(const Config& cfg) {
  control::ProjectionSetup p;
  p.set = MakeSet(cfg.controller);
  if (p.set.kind == control::ProjectionKind::kNone) return p;
  p.sigma = cfg.controller.workspace_sin_q2;
  p.det_bound = p.set.GuaranteedDetBound(p.sigma);
  p.initial_distance = (InitialThetaKHat(cfg) - cfg.initial.theta_k_hat).norm();
  return p;
}

double detail::ProjectionDetBound(const Config& cfg) { return MakeProjection(cfg).det_bound; }

camera::ThetaK InitialThetaKHat(const Config& cfg) {
  const control::ProjectionSet set = MakeSet(cfg.controller);
  if (set.kind == control::ProjectionKind::kNone) return cfg.initial.theta_k_hat;
  return set.ProjectOnto(cfg.initial.theta_k_hat, cfg.controller.gamma_k);
}

void ValidateEstimatedJacobianAtStart(const Config& c) {
  const double det_true = TrueDetJ0(c);
  const double det_hat = camera::JacobianDeterminant<double>(c.initial.q, InitialThetaKHat(c));
  if (!(std::fabs(det_hat) > c.solver.det_threshold * det_true) || det_hat == 0.0) {
    char buf[200];
    std::snprintf(buf, sizeof(buf), "J^ is singular at t = 0 (|det J^| / |det J| = %.3g, solver.det_threshold = %.3g)",
                  std::fabs(det_hat) / det_true, c.solver.det_threshold);
    RefuseKey(c, "initial.theta_k_hat", buf);
  }
}

lyapunov::LoopSetup MakeLoopSetup(const Config& cfg) {
  lyapunov::LoopSetup s;
  s.q0 = cfg.initial.q;
  s.qd0 = cfg.initial.qdot;
  s.estimates.x_tilde = cfg.initial.x_tilde;
  s.estimates.theta_d_hat = cfg.initial.theta_d_hat;
  s.estimates.theta_k_hat = InitialThetaKHat(cfg);  // projected onto the set, if there is one
  s.det_threshold = cfg.solver.det_threshold;
  s.qdot_max = cfg.solver.qdot_max;
  return s;
}

}  // namespace atc::experiment
