// The registry entry of transpose_jacobian_adaptive (control/transpose_jacobian_adaptive.h).
#include "atc/control/transpose_jacobian_adaptive.h"
#include "atc/experiment/registry.h"

namespace atc::experiment {
namespace {

using control::TransposeJacobianMutation;

template <TransposeJacobianMutation M>
closed_loop::ClosedLoop<control::TransposeJacobianLaw<M>> Loop(const Config& cfg) {
  using Law = control::TransposeJacobianLaw<M>;
  control::TransposeJacobianGains g;
  g.kp = cfg.controller.kp;
  g.kd = cfg.controller.kd;
  g.gamma_k = cfg.controller.gamma_k;
  g.gamma_g = cfg.controller.gamma_d.segment<model::kGravityParameters>(model::kGravityAt);
  return closed_loop::ClosedLoop<Law>(model::TwoLinkArm(cfg.robot), camera::FixedCamera(cfg.camera, cfg.robot.l1, cfg.robot.l2),
                                      Law(g, cfg.robot.g), MakeTrajectory(cfg.trajectory));
}

template <TransposeJacobianMutation M> std::unique_ptr<closed_loop::Model> Make(const Config& cfg) {
  return MakeLoopModel<control::TransposeJacobianLaw<M>, M == TransposeJacobianMutation::kNone>(cfg, Loop<M>(cfg));
}

std::unique_ptr<closed_loop::Model> MakeAny(const Config& cfg) {
  const std::string& m = cfg.controller.mutation;
  if (m == "kinematic_update_sign") return Make<TransposeJacobianMutation::kKinematicUpdateSign>(cfg);
  if (m == "gravity_update_sign") return Make<TransposeJacobianMutation::kGravityUpdateSign>(cfg);
  if (m == "feedback_sign") return Make<TransposeJacobianMutation::kFeedbackSign>(cfg);
  return Make<TransposeJacobianMutation::kNone>(cfg);
}

void ValidateLaw(const Config& c) {
  if (c.trajectory.type != "setpoint")
    RefuseKey(c, "trajectory.type",
              "controller.type = transpose_jacobian_adaptive is a set-point law (its V' = -kd |q'|^2 needs a constant x_d); "
              "allowed: setpoint");
  RequirePositive(c, "controller.kp", &c.controller.kp);
  RequirePositive(c, "controller.kd", &c.controller.kd);
  RequirePositive(c, "controller.gamma_k", c.controller.gamma_k.data(), camera::kKinematicParameters);
  // Only theta_g's entries of gamma_d are read, but the key is one vector: all must be > 0.
  RequirePositive(c, "controller.gamma_d", c.controller.gamma_d.data(), model::kDynamicParameters);
}

}  // namespace

template <>
closed_loop::ClosedLoop<control::TransposeJacobianAdaptive> MakeLoop<control::TransposeJacobianAdaptive>(const Config& cfg) {
  return Loop<TransposeJacobianMutation::kNone>(cfg);
}

ControllerType TransposeJacobianAdaptiveEntry() {
  ControllerType t{control::TransposeJacobianAdaptive::kType,
          "set-point control with J^^T and adaptive gravity, no J^ inverse (theta_k^, theta_g^; 10 states); set-point only",
          {"kp", "kd", "gamma_k", "gamma_d"},
          {"kinematic_update_sign", "gravity_update_sign", "feedback_sign"},
          "initial.x_tilde and entries 1-3 of initial.theta_d_hat (entries 4, 5 start theta_g^; gamma_d's entries 4, 5 "
          "are Gamma_g)",
          &ValidateLaw,
          &MakeAny};
  t.needs_image_velocity = control::TransposeJacobianAdaptive::kNeedsImageVelocity;
  return t;
}

}  // namespace atc::experiment
