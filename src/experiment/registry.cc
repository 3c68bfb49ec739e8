#include "atc/experiment/registry.h"

#include <cmath>
#include <cstdio>

namespace atc::experiment {

const std::vector<ControllerType>& Registry() {
  static const std::vector<ControllerType> types = {YihWu2020Entry(), SlotineLiKnownKinematicsEntry(),
                                                    CheahLiuSlotine2006Entry(), TransposeJacobianAdaptiveEntry()};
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

void ValidateEstimatedJacobianAtStart(const Config& c) {
  const double det_true = TrueDetJ0(c);
  const double det_hat = camera::JacobianDeterminant<double>(c.initial.q, c.initial.theta_k_hat);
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
  s.estimates.theta_k_hat = cfg.initial.theta_k_hat;
  s.det_threshold = cfg.solver.det_threshold;
  s.qdot_max = cfg.solver.qdot_max;
  return s;
}

}  // namespace atc::experiment
