// The registry entry of slotine_li_known_kinematics (control/slotine_li_known_kinematics.h).
#include "atc/control/slotine_li_known_kinematics.h"
#include "atc/experiment/registry.h"

namespace atc::experiment {
namespace {

using control::SlotineLiMutation;

template <SlotineLiMutation M> closed_loop::ClosedLoop<control::SlotineLiLaw<M>> Loop(const Config& cfg) {
  using Law = control::SlotineLiLaw<M>;
  control::SlotineLiGains g;
  g.kp = cfg.controller.kp;
  g.kv = cfg.controller.kv;
  g.alpha = cfg.controller.alpha;
  g.gamma_d = cfg.controller.gamma_d;
  return closed_loop::ClosedLoop<Law>(model::TwoLinkArm(cfg.robot), camera::FixedCamera(cfg.camera, cfg.robot.l1, cfg.robot.l2),
                                      Law(g, cfg.robot.g, TrueThetaK(cfg)), MakeTrajectory(cfg.trajectory));
}

template <SlotineLiMutation M> std::unique_ptr<closed_loop::Model> Make(const Config& cfg) {
  return MakeLoopModel<control::SlotineLiLaw<M>, M == SlotineLiMutation::kNone>(cfg, Loop<M>(cfg));
}

std::unique_ptr<closed_loop::Model> MakeAny(const Config& cfg) {
  const std::string& m = cfg.controller.mutation;
  if (m == "dynamic_update_sign") return Make<SlotineLiMutation::kDynamicUpdateSign>(cfg);
  if (m == "feedback_sign") return Make<SlotineLiMutation::kFeedbackSign>(cfg);
  if (m == "velocity_error_sign") return Make<SlotineLiMutation::kVelocityErrorSign>(cfg);
  return Make<SlotineLiMutation::kNone>(cfg);
}

void ValidateLaw(const Config& c) {
  RequirePositive(c, "controller.kp", &c.controller.kp);
  RequirePositive(c, "controller.kv", &c.controller.kv);
  RequirePositive(c, "controller.alpha", &c.controller.alpha);
  RequirePositive(c, "controller.gamma_d", c.controller.gamma_d.data(), model::kDynamicParameters);
}

}  // namespace

template <>
closed_loop::ClosedLoop<control::SlotineLiKnownKinematics> MakeLoop<control::SlotineLiKnownKinematics>(const Config& cfg) {
  return Loop<SlotineLiMutation::kNone>(cfg);
}

ControllerType SlotineLiKnownKinematicsEntry() {
  ControllerType t{control::SlotineLiKnownKinematics::kType,
          "Slotine & Li (1987) in task space with the exact J: knows the camera (theta_d^; 9 states)",
          {"kp", "kv", "alpha", "gamma_d"},
          {"dynamic_update_sign", "feedback_sign", "velocity_error_sign"},
          "initial.theta_k_hat and initial.x_tilde (it knows theta_k and has no observer)",
          &ValidateLaw,
          &MakeAny};
  t.needs_image_velocity = control::SlotineLiKnownKinematics::kNeedsImageVelocity;
  return t;
}

}  // namespace atc::experiment
