// The registry entry of yih_wu_2020 (control/yih_wu_2020.h) and its testing mutations.
#include <cstdio>

#include "atc/control/yih_wu_2020.h"
#include "atc/experiment/registry.h"

namespace atc::experiment {
namespace {

using control::YihWu2020Mutation;

control::YihWu2020Gains Gains(const ControllerConfig& c) {
  control::YihWu2020Gains g;
  g.kp = c.kp;
  g.kv = c.kv;
  g.alpha = c.alpha;
  g.lambda = c.lambda;
  g.gamma_d = c.gamma_d;
  g.gamma_k = c.gamma_k;
  return g;
}

template <YihWu2020Mutation M, bool P = false>
closed_loop::ClosedLoop<control::YihWu2020Law<M, P>> Loop(const Config& cfg) {
  using Law = control::YihWu2020Law<M, P>;
  if (P != (cfg.controller.projection != "none"))
    throw ConfigError("controller.projection = '" + cfg.controller.projection + "' does not match the law's instantiation");
  return closed_loop::ClosedLoop<Law>(model::TwoLinkArm(cfg.robot), camera::FixedCamera(cfg.camera, cfg.robot.l1, cfg.robot.l2),
                                      Law(Gains(cfg.controller), cfg.robot.g, MakeProjection(cfg)),
                                      MakeTrajectory(cfg.trajectory));
}

template <YihWu2020Mutation M, bool P = false> std::unique_ptr<closed_loop::Model> Make(const Config& cfg) {
  return MakeLoopModel<control::YihWu2020Law<M, P>, M == YihWu2020Mutation::kNone>(cfg, Loop<M, P>(cfg));
}

std::unique_ptr<closed_loop::Model> MakeAny(const Config& cfg) {
  const std::string& m = cfg.controller.mutation;
  if (cfg.controller.projection != "none") {
    if (m == "projection_correction_sign") return Make<YihWu2020Mutation::kProjectionCorrectionSign, true>(cfg);
    if (m == "projection_unprojected_rate") return Make<YihWu2020Mutation::kProjectionUnprojectedRate, true>(cfg);
    return Make<YihWu2020Mutation::kNone, true>(cfg);
  }
  if (m == "observer_sign") return Make<YihWu2020Mutation::kObserverSign>(cfg);
  if (m == "dynamic_update_sign") return Make<YihWu2020Mutation::kDynamicUpdateSign>(cfg);
  if (m == "kinematic_update_sign") return Make<YihWu2020Mutation::kKinematicUpdateSign>(cfg);
  if (m == "feedback_sign") return Make<YihWu2020Mutation::kFeedbackSign>(cfg);
  return Make<YihWu2020Mutation::kNone>(cfg);
}

void ValidateLaw(const Config& c) {
  const ControllerConfig& k = c.controller;
  RequirePositive(c, "controller.kp", &k.kp);
  RequirePositive(c, "controller.kv", &k.kv);
  RequirePositive(c, "controller.alpha", &k.alpha);
  RequirePositive(c, "controller.lambda", &k.lambda);
  RequirePositive(c, "controller.gamma_d", k.gamma_d.data(), model::kDynamicParameters);
  RequirePositive(c, "controller.gamma_k", k.gamma_k.data(), camera::kKinematicParameters);
  // (26): A > 0. Outside it the paper's proof says nothing; allowed only on request.
  if (!c.allow_unstable_gains && !control::YihWu2020(Gains(k), c.robot.g).SatisfiesGainCondition()) {
    char buf[256];
    std::snprintf(buf, sizeof(buf),
                  "controller.kp, kv, alpha, lambda: the gains violate (26): need lambda kv < 4 (is %.6g) and alpha > lambda kp / "
                  "(4 - lambda kv) (alpha = %.6g, bound %.6g); pass --allow-unstable-gains to run anyway",
                  k.lambda * k.kv, k.alpha, k.lambda * k.kp / (4.0 - k.lambda * k.kv));
    throw ConfigError(buf);
  }
  ValidateProjection(c);
  ValidateEstimatedJacobianAtStart(c);
}

}  // namespace

template <> closed_loop::ClosedLoop<control::YihWu2020> MakeLoop<control::YihWu2020>(const Config& cfg) {
  return Loop<YihWu2020Mutation::kNone>(cfg);
}
template <> closed_loop::ClosedLoop<control::YihWu2020Projected> MakeLoop<control::YihWu2020Projected>(const Config& cfg) {
  return Loop<YihWu2020Mutation::kNone, true>(cfg);
}

ControllerType YihWu2020Entry() {
  std::vector<std::string> keys = {"kp", "kv", "alpha", "lambda", "gamma_d", "gamma_k"};
  keys.insert(keys.end(), ProjectionKeys().begin(), ProjectionKeys().end());
  ControllerType t{control::YihWu2020::kType,
          "Yih & Wu (2020): adaptive J^ and dynamics with a task-space observer (x^, theta_d^, theta_k^; 15 states)",
          keys,
          {"observer_sign", "dynamic_update_sign", "kinematic_update_sign", "feedback_sign"},
          "",
          &ValidateLaw,
          &MakeAny,
          {"projection_correction_sign", "projection_unprojected_rate"}};
  t.needs_image_velocity = control::YihWu2020::kNeedsImageVelocity;
  t.observer = true;  // x^ of (14)
  return t;
}

}  // namespace atc::experiment
