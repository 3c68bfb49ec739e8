// The registry entry of cheah_liu_slotine_2006 (control/cheah_liu_slotine_2006.h).
#include "atc/control/cheah_liu_slotine_2006.h"
#include "atc/experiment/registry.h"

namespace atc::experiment {
namespace {

using control::CheahLiuSlotineMutation;

template <CheahLiuSlotineMutation M, bool P = false>
closed_loop::ClosedLoop<control::CheahLiuSlotineLaw<M, P>> Loop(const Config& cfg) {
  using Law = control::CheahLiuSlotineLaw<M, P>;
  if (P != (cfg.controller.projection != "none"))
    throw ConfigError("controller.projection = '" + cfg.controller.projection + "' does not match the law's instantiation");
  control::CheahLiuSlotineGains g;
  g.kp = cfg.controller.kp;
  g.kv = cfg.controller.kv;
  g.alpha = cfg.controller.alpha;
  g.k_s = cfg.controller.k_s;
  g.gamma_d = cfg.controller.gamma_d;
  g.gamma_k = cfg.controller.gamma_k;
  return closed_loop::ClosedLoop<Law>(model::TwoLinkArm(cfg.robot), camera::FixedCamera(cfg.camera, cfg.robot.l1, cfg.robot.l2),
                                      Law(g, cfg.robot.g, MakeProjection(cfg)), MakeTrajectory(cfg.trajectory));
}

template <CheahLiuSlotineMutation M, bool P = false> std::unique_ptr<closed_loop::Model> Make(const Config& cfg) {
  return MakeLoopModel<control::CheahLiuSlotineLaw<M, P>, M == CheahLiuSlotineMutation::kNone>(cfg, Loop<M, P>(cfg));
}

std::unique_ptr<closed_loop::Model> MakeAny(const Config& cfg) {
  const std::string& m = cfg.controller.mutation;
  if (cfg.controller.projection != "none") {
    if (m == "projection_correction_sign") return Make<CheahLiuSlotineMutation::kProjectionCorrectionSign, true>(cfg);
    if (m == "projection_unprojected_rate") return Make<CheahLiuSlotineMutation::kProjectionUnprojectedRate, true>(cfg);
    return Make<CheahLiuSlotineMutation::kNone, true>(cfg);
  }
  if (m == "dynamic_update_sign") return Make<CheahLiuSlotineMutation::kDynamicUpdateSign>(cfg);
  if (m == "kinematic_update_sign") return Make<CheahLiuSlotineMutation::kKinematicUpdateSign>(cfg);
  if (m == "feedback_sign") return Make<CheahLiuSlotineMutation::kFeedbackSign>(cfg);
  return Make<CheahLiuSlotineMutation::kNone>(cfg);
}

void ValidateLaw(const Config& c) {
  RequirePositive(c, "controller.kp", &c.controller.kp);
  RequirePositive(c, "controller.kv", &c.controller.kv);
  RequirePositive(c, "controller.alpha", &c.controller.alpha);
  if (!(c.controller.k_s >= 0.0)) RefuseKey(c, "controller.k_s", "must be >= 0");
  RequirePositive(c, "controller.gamma_d", c.controller.gamma_d.data(), model::kDynamicParameters);
  RequirePositive(c, "controller.gamma_k", c.controller.gamma_k.data(), camera::kKinematicParameters);
  ValidateProjection(c);
  ValidateEstimatedJacobianAtStart(c);
}

}  // namespace

template <> closed_loop::ClosedLoop<control::CheahLiuSlotine2006> MakeLoop<control::CheahLiuSlotine2006>(const Config& cfg) {
  return Loop<CheahLiuSlotineMutation::kNone>(cfg);
}
template <>
closed_loop::ClosedLoop<control::CheahLiuSlotine2006Projected> MakeLoop<control::CheahLiuSlotine2006Projected>(const Config& cfg) {
  return Loop<CheahLiuSlotineMutation::kNone, true>(cfg);
}

static std::vector<std::string> Keys() {
  std::vector<std::string> keys = {"kp", "kv", "alpha", "k_s", "gamma_d", "gamma_k"};
  keys.insert(keys.end(), ProjectionKeys().begin(), ProjectionKeys().end());
  return keys;
}

ControllerType CheahLiuSlotine2006Entry() {
  ControllerType t{control::CheahLiuSlotine2006::kType,
          "Cheah, Liu & Slotine (2006): adaptive J^ and dynamics with the measured x' (theta_d^, theta_k^; 13 states)",
          Keys(),
          {"dynamic_update_sign", "kinematic_update_sign", "feedback_sign"},
          "initial.x_tilde (it has no observer)",
          &ValidateLaw,
          &MakeAny,
          {"projection_correction_sign", "projection_unprojected_rate"}};
  t.needs_image_velocity = control::CheahLiuSlotine2006::kNeedsImageVelocity;
  return t;
}

}  // namespace atc::experiment
