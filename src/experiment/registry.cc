#include "atc/experiment/registry.h"

#include <cmath>

namespace atc::experiment {

const std::vector<ControllerType>& Registry() {
  static const std::vector<ControllerType> types = {YihWu2020Entry(), SlotineLiKnownKinematicsEntry()};
  return types;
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
  return FindControllerType(cfg.controller.type).make(cfg);
}

model::ThetaD TrueThetaD(const Config& cfg) { return model::DynamicParameters(cfg.robot); }
camera::ThetaK TrueThetaK(const Config& cfg) {
  return camera::KinematicParameters(cfg.camera, cfg.robot.l1, cfg.robot.l2);
}
double TrueDetJ0(const Config& cfg) {
  return std::fabs(camera::JacobianDeterminant<double>(cfg.initial.q, TrueThetaK(cfg)));
}

lyapunov::LoopSetup MakeLoopSetup(const Config& cfg) {
  lyapunov::LoopSetup s;
  s.q0 = cfg.initial.q;
  s.qd0 = cfg.initial.qdot;
  s.estimates.x_tilde = cfg.initial.x_tilde;
  s.estimates.theta_d_hat = cfg.initial.theta_d_hat;
  s.estimates.theta_k_hat = cfg.initial.theta_k_hat;
  s.det_threshold = cfg.solver.det_threshold;
  s.qdot_max = cfg.solver.qdot_max;
  return s;
}

}  // namespace atc::experiment
