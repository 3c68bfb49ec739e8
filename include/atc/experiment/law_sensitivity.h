#pragma once
/// @file
/// Layer 7 (experiment): a law's sensitivity model for `atc sens` and `atc tune`, as templates over
/// the law: its differentiable gains, the initial estimates its state starts from, and the AD
/// instantiation of its loop (sensitivity::LoopSensitivityOf) at the width the number of
/// parameters needs. The built-in laws instantiate them in src/experiment/sensitivity_<law>.cc,
/// one translation unit per law (the slowest code of atc to compile); a law module in its second
/// translation unit (experiment/law_module.h's ATC_LAW_MODULE_SENSITIVITY), which `atc law build`
/// compiles beside the law's own. Only those units include this header.

#include <memory>
#include <string>
#include <type_traits>
#include <vector>

#include "atc/experiment/config.h"
#include "atc/experiment/registered_laws.h"
#include "atc/experiment/registry.h"
#include "atc/sensitivity/loop_sensitivity.h"

namespace atc::experiment::detail {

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

/// Whether Law can be differentiated: it declares Rebound<S> (the same law with gains and
/// theta_k of scalar S, and Rebind), as every built-in law does. A law header written before
/// gains were templated on their scalar has none; its module then has no sensitivity model.
template <class Law, class = void> struct HasRebound : std::false_type {};
template <class Law> struct HasRebound<Law, std::void_t<typename Law::template Rebound<double>>> : std::true_type {};

/// Sensitivity<Law>::Gains, Estimates, Make: Law's model, or (without Rebound) none.
template <class Law, bool = HasRebound<Law>::value> struct ModuleSensitivity {
  static const char* Missing() { return nullptr; }
  static std::vector<std::string> Gains() { return GainNames<Law>(); }
  static std::vector<std::string> Estimates(const Config& cfg) { return EstimateNames<Law>(cfg); }
  static std::unique_ptr<sensitivity::LoopSensitivity> Make(const Config& cfg, const sensitivity::SensitivitySetup& setup) {
    return MakeLawSensitivity<Law>(cfg, setup);
  }
};
template <class Law> struct ModuleSensitivity<Law, false> {
  static const char* Missing() {
    return "declares no Rebound<S> (its gains and theta_k of an AD scalar, as the built-in laws' headers do; "
           "docs/writing-a-law.md), so it has no sensitivity model";
  }
  static std::vector<std::string> Gains() { return {}; }
  static std::vector<std::string> Estimates(const Config&) { return {}; }
  static std::unique_ptr<sensitivity::LoopSensitivity> Make(const Config&, const sensitivity::SensitivitySetup&) { return nullptr; }
};

}  // namespace atc::experiment::detail

/// A law module's sensitivity model: the second unit of the module (experiment/law_module.h),
/// the same three functions as a built-in law's src/experiment/sensitivity_<law>.cc, and Missing
/// (nullptr, or why the law has none: it declares no Rebound).
#define ATC_LAW_MODULE_SENSITIVITY(LAW)                                                                      \
  static_assert(!LAW::kTesting, "register the production law");                                             \
  namespace atc_law_module_sensitivity {                                                                     \
  using Model = ::atc::experiment::detail::ModuleSensitivity<LAW>;                                           \
  const char* Missing() { return Model::Missing(); }                                                         \
  std::vector<std::string> Gains() { return Model::Gains(); }                                                \
  std::vector<std::string> Estimates(const ::atc::experiment::Config& cfg) { return Model::Estimates(cfg); } \
  std::unique_ptr<::atc::sensitivity::LoopSensitivity> Make(const ::atc::experiment::Config& cfg,            \
                                                            const ::atc::sensitivity::SensitivitySetup& setup) { \
    return Model::Make(cfg, setup);                                                                          \
  }                                                                                                          \
  }                                                                                                          \
  static_assert(true, "")
