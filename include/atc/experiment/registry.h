#pragma once
/// @file
/// Layer 7 (experiment): the registry of control laws. `controller.type` names an entry; the
/// entry declares which [controller] keys the law reads, its testing mutations, what it ignores,
/// how its configuration is validated, and how the run's closed_loop::Model is made. This is the
/// one place that knows the concrete laws: everything else reads the model's declarations.
///
/// A new law is: its header in include/atc/control/ (declarations.h says what it declares), one
/// src/experiment/registry_<law>.cc with its entry, and its line in Registry() (registry.cc).

#include <memory>
#include <string>
#include <tuple>
#include <vector>

#include "atc/closed_loop/closed_loop.h"
#include "atc/closed_loop/model.h"
#include "atc/control/cheah_liu_slotine_2006.h"
#include "atc/control/slotine_li_known_kinematics.h"
#include "atc/control/transpose_jacobian_adaptive.h"
#include "atc/control/yih_wu_2020.h"
#include "atc/experiment/config.h"
#include "atc/closed_loop/effects.h"
#include "atc/lyapunov/effects_model.h"
#include "atc/lyapunov/loop_model.h"

namespace atc::experiment {

struct ControllerType {
  std::string name;                ///< the `controller.type` value
  std::string summary;             ///< one line for --help
  std::vector<std::string> keys;   ///< the [controller] gain keys it reads (short names, e.g. "kp")
  std::vector<std::string> mutations;  ///< TESTING ONLY: its `controller.mutation` values besides "none"
  std::string ignores;             ///< what of [initial] it ignores, for --help ("" if nothing)
  /// Checks what only this law can check (its gains, its gain condition, its state at t = 0);
  /// throws ConfigError naming the key. The generic checks are done before.
  void (*validate)(const Config&);
  /// The run's model (cfg validated).
  std::unique_ptr<closed_loop::Model> (*make)(const Config&);
  /// TESTING ONLY: its mutations of the projected update (allowed with a projection only).
  std::vector<std::string> projection_mutations = {};
  /// The law's kNeedsImageVelocity: the sensor supplies x' (camera.velocity = difference applies).
  bool needs_image_velocity = false;
  /// The law has a task-space observer x^ (camera.innovation = delay_matched applies).
  bool observer = false;
};

/// Every registered law, the default (yih_wu_2020) first.
const std::vector<ControllerType>& Registry();
/// The entry of cfg.controller.type; ConfigError naming controller.type and the allowed values
/// if there is none.
const ControllerType& FindControllerType(const std::string& name);
/// The closed loop a configuration describes (cfg validated).
std::unique_ptr<closed_loop::Model> MakeModel(const Config& cfg);

/// The parts every law's loop shares, from a configuration.
lyapunov::LoopSetup MakeLoopSetup(const Config& cfg);
/// The effects of a configuration in the loop's terms (closed_loop/effects.h).
closed_loop::EffectSettings MakeEffectSettings(const Config& cfg);
/// The run's model of the compile-time loop of Law: the loop with effects when the configuration
/// uses it (UsesEffectsLoop), else the ideal loop. Only the production laws (kEffects) have the
/// loop with effects; MakeModel refuses a testing mutation with effects.
template <class Law, bool kEffects>
std::unique_ptr<closed_loop::Model> MakeLoopModel(const Config& cfg, const closed_loop::ClosedLoop<Law>& loop) {
  if constexpr (kEffects) {
    if (UsesEffectsLoop(cfg))
      return std::make_unique<lyapunov::EffectsLoopModel<Law>>(closed_loop::EffectsLoop<Law>(loop, MakeEffectSettings(cfg)),
                                                                MakeLoopSetup(cfg));
  }
  return std::make_unique<lyapunov::LoopModel<Law>>(loop, MakeLoopSetup(cfg));
}
/// True theta_d and theta_k of a configuration (the one place they are computed from it).
model::ThetaD TrueThetaD(const Config& cfg);
camera::ThetaK TrueThetaK(const Config& cfg);
/// |det J(q(0), theta_k)| of a configuration.
double TrueDetJ0(const Config& cfg);
/// The keys of controller.projection, which a law that supports it declares among its keys.
const std::vector<std::string>& ProjectionKeys();
/// Checks controller.projection and its set (ConfigError naming the keys and the bound): the set
/// must contain the true theta_k and guarantee |det J^| > 0 on the band (control/projection.h).
void ValidateProjection(const Config& cfg);
/// The projection of a configuration (none: kind kNone): its set, the band, the guaranteed
/// bound, and how far initial.theta_k_hat is moved onto the set.
control::ProjectionSetup MakeProjection(const Config& cfg);
/// initial.theta_k_hat, projected onto the set when there is a projection.
camera::ThetaK InitialThetaKHat(const Config& cfg);
/// For laws that invert J^: refuses (ConfigError naming initial.theta_k_hat) a J^ that is
/// singular at t = 0, |det J^(q(0))| <= solver.det_threshold |det J(q(0))|.
void ValidateEstimatedJacobianAtStart(const Config& cfg);

/// The registered laws as types (their production instantiations), in Registry() order, then the
/// projected variants (a law's kProjected: controller.projection other than none): the typed
/// property tests run over this list, so registering a law adds its cases. MakeLoop<Law> refuses
/// a configuration whose projection does not match Law's.
using RegisteredLaws = std::tuple<control::YihWu2020, control::SlotineLiKnownKinematics, control::CheahLiuSlotine2006,
                                  control::TransposeJacobianAdaptive, control::YihWu2020Projected,
                                  control::CheahLiuSlotine2006Projected>;
/// The compile-time closed loop of Law for cfg (cfg validated; its controller.type is Law's).
template <class Law> closed_loop::ClosedLoop<Law> MakeLoop(const Config& cfg);
template <> closed_loop::ClosedLoop<control::YihWu2020> MakeLoop<control::YihWu2020>(const Config& cfg);
template <> closed_loop::ClosedLoop<control::SlotineLiKnownKinematics> MakeLoop<control::SlotineLiKnownKinematics>(const Config& cfg);
template <> closed_loop::ClosedLoop<control::CheahLiuSlotine2006> MakeLoop<control::CheahLiuSlotine2006>(const Config& cfg);
template <>
closed_loop::ClosedLoop<control::TransposeJacobianAdaptive> MakeLoop<control::TransposeJacobianAdaptive>(const Config& cfg);
template <> closed_loop::ClosedLoop<control::YihWu2020Projected> MakeLoop<control::YihWu2020Projected>(const Config& cfg);
template <>
closed_loop::ClosedLoop<control::CheahLiuSlotine2006Projected> MakeLoop<control::CheahLiuSlotine2006Projected>(const Config& cfg);

/// Registry entries, one function per law (src/experiment/registry_<law>.cc).
ControllerType YihWu2020Entry();
ControllerType SlotineLiKnownKinematicsEntry();
ControllerType CheahLiuSlotine2006Entry();
ControllerType TransposeJacobianAdaptiveEntry();

}  // namespace atc::experiment
