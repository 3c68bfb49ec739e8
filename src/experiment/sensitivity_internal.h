#pragma once
/// @file
/// Layer 7 (experiment), internal: the per-law factories of the sensitivity models
/// (sensitivity_<law>.cc, one translation unit per law: each instantiates the AD loop of its law,
/// the slowest code to compile), and what they share with sensitivity.cc.

#include <memory>
#include <string>
#include <vector>

#include "atc/experiment/config.h"
#include "atc/experiment/registered_laws.h"
#include "atc/experiment/registry.h"
#include "atc/sensitivity/loop_sensitivity.h"

namespace atc::experiment::detail {

/// One law's entry: its controller.type, its differentiable gains ("controller.kp",
/// "controller.gamma_k[2]", from its Gains' ForEachScalar), the entries of [initial] its state
/// starts from (EstimateNames) and its sensitivity model's factory.
struct SensitivityLaw {
  std::string type;
  std::vector<std::string> (*gains)();
  std::vector<std::string> (*estimates)(const Config& cfg);
  std::unique_ptr<sensitivity::LoopSensitivity> (*make)(const Config& cfg, const sensitivity::SensitivitySetup& setup);
};

SensitivityLaw YihWu2020Sensitivity();
SensitivityLaw SlotineLiSensitivity();
SensitivityLaw CheahLiuSlotineSensitivity();
SensitivityLaw TransposeJacobianSensitivity();

/// The gain names of Law's Gains, as parameter names.
template <class Law> std::vector<std::string> GainNames() {
  std::vector<std::string> out;
  typename Law::Gains g;
  g.ForEachScalar([&](const char* key, int index, double&) {
    out.push_back("controller." + std::string(key) + (index >= 0 ? "[" + std::to_string(index) + "]" : ""));
  });
  return out;
}

/// The entries of initial.x_tilde, initial.theta_d_hat and initial.theta_k_hat that Law's own
/// initial state reads ("initial.theta_d_hat[3]"), found from the law itself: each entry alone
/// set to 1 in InitialState, and kept when the law's state changes. slotine_li_known_kinematics
/// reads theta_d^ only; transpose_jacobian_adaptive theta_k^ and the gravity entries of theta_d^.
/// Law is the production law without a projection (a projection does not change which
/// estimates the state starts from), so cfg's projection is set aside here.
template <class Law> std::vector<std::string> EstimateNames(const Config& cfg) {
  Config plain = cfg;
  plain.controller.projection = "none";
  const closed_loop::ClosedLoop<Law> loop = MakeLoop<Law>(plain);
  const model::Vec2<double> x0 = model::Vec2<double>::Zero();
  const auto base = loop.law().InitialState(x0, control::InitialEstimates{});
  std::vector<std::string> out;
  auto probe = [&](const char* key, int n, auto member) {
    for (int k = 0; k < n; ++k) {
      control::InitialEstimates e;
      (e.*member)(k) = 1.0;
      if ((loop.law().InitialState(x0, e) - base).cwiseAbs().maxCoeff() != 0.0)
        out.push_back(std::string("initial.") + key + "[" + std::to_string(k) + "]");
    }
  };
  probe("theta_d_hat", model::kDynamicParameters, &control::InitialEstimates::theta_d_hat);
  probe("theta_k_hat", camera::kKinematicParameters, &control::InitialEstimates::theta_k_hat);
  probe("x_tilde", 2, &control::InitialEstimates::x_tilde);
  return out;
}

/// Law's model of the AD width for the number of parameters: fixed 4 or 8 (the directions past
/// the parameters zero), dynamic of at most kMaxParameters above (loop_sensitivity.h, measured).
template <class Law, bool kEffects, class Loop>
std::unique_ptr<sensitivity::LoopSensitivity> MakeOfWidth(const Loop& loop, const sensitivity::SensitivitySetup& setup) {
  const size_t np = setup.parameters.size();
  if (np <= 4) return std::make_unique<sensitivity::LoopSensitivityOf<Law, kEffects, Eigen::Matrix<double, 4, 1>>>(loop, setup);
  if (np <= 8) return std::make_unique<sensitivity::LoopSensitivityOf<Law, kEffects, Eigen::Matrix<double, 8, 1>>>(loop, setup);
  return std::make_unique<sensitivity::LoopSensitivityOf<Law, kEffects>>(loop, setup);
}

/// The sensitivity model of Law's loop for cfg: with effects when the run uses them.
template <class Law>
std::unique_ptr<sensitivity::LoopSensitivity> MakeLawSensitivity(const Config& cfg, const sensitivity::SensitivitySetup& setup) {
  const closed_loop::ClosedLoop<Law> loop = MakeLoop<Law>(cfg);
  if (UsesEffectsLoop(cfg)) return MakeOfWidth<Law, true>(closed_loop::EffectsLoop<Law>(loop, MakeEffectSettings(cfg)), setup);
  return MakeOfWidth<Law, false>(loop, setup);
}

}  // namespace atc::experiment::detail
