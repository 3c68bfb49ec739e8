#pragma once
/// @file
/// Layer 7 (experiment): how a law's declarations (control/registration.h) become its registry
/// entry (experiment/registry.h) and its models. For the registry's own files
/// (src/experiment/registry*.cc), the tests and the benchmarks only: it includes the loops, the
/// effects and automatic differentiation, which the rest of the program never needs.
///
/// A law's registry file (src/experiment/registry_<law>.cc) holds what only the law can check and
/// one line,
///   ATC_REGISTER_LAW(control::YihWu2020, &ValidateLaw)
/// CMake compiles that file twice (atc_law in CMakeLists.txt): once for the production law (its
/// entry, and the models of the law and of its projected variant, ideal and with effects,
/// flattened), and once with ATC_LAW_MUTATIONS defined for its testing mutations (a fold over
/// the declared kMutations and kProjectionMutations, not flattened). The list of laws in CMake
/// also generates atc/experiment/law_list.h, which names every registered law once: Registry()
/// and RegisteredLaws below come from it.

#include <cstddef>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <tuple>
#include <type_traits>
#include <utility>

#include "atc/closed_loop/closed_loop.h"
#include "atc/closed_loop/effects.h"
#include "atc/closed_loop/model.h"
#include "atc/control/registration.h"
#include "atc/experiment/config.h"
#include "atc/experiment/registry.h"
#include "atc/lyapunov/effects_model.h"
#include "atc/lyapunov/loop_model.h"

namespace atc::experiment {

// ---- What every law's loop is made from ----------------------------------------------------

/// The parts every law's loop shares, from a configuration.
lyapunov::LoopSetup MakeLoopSetup(const Config& cfg);
/// The effects of a configuration in the loop's terms (closed_loop/effects.h).
closed_loop::EffectSettings MakeEffectSettings(const Config& cfg);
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
/// What a law is made from besides its gains (control::LawContext), from a configuration.
control::LawContext MakeLawContext(const Config& cfg);

// ---- Gains: a fold over the law's kGainKeys --------------------------------------------------

namespace detail {
/// Whether a gain key is read: a legacy key is not while the key it spells is given; an
/// optional key (no values) is not while it is not given.
template <class Key> bool GainKeyRead(const ControllerConfig& c, const Key& k) {
  if (ControllerKeyValues(c, k.key).size == 0) return false;
  return k.legacy_of == nullptr || ControllerKeyValues(c, k.legacy_of).size == 0;
}
template <class Gains, class Key> void SetGain(Gains& g, const ControllerConfig& c, const Key& k) {
  if (!GainKeyRead(c, k)) return;
  const ControllerValues v = ControllerKeyValues(c, k.key);
  using Member = std::decay_t<decltype(g.*(k.member))>;
  constexpr int n = control::GainSize<Member>();
  if (k.first + n > v.size) throw std::logic_error(std::string("a law reads entries past the end of controller.") + k.key);
  double* out = control::GainData(g.*(k.member));
  for (int i = 0; i < n; ++i) out[i] = v.data[k.first + i];
}
void CheckGainBound(const Config& cfg, const char* key, control::GainBound bound);
/// Refuses a sweep of an optional key that is not given (it has no entries to set).
void RefuseSweepOfUnset(const Config& cfg, const char* key);
/// Refuses a legacy key given together with the key it spells, naming both.
void RefuseBothSpellings(const Config& cfg, const char* legacy, const char* key);
}  // namespace detail

/// Law's gains from cfg.controller, key by key as Law::kGainKeys declares them.
template <class Law> typename Law::Gains MakeGains(const Config& cfg) {
  typename Law::Gains g;
  std::apply([&](const auto&... k) { (detail::SetGain(g, cfg.controller, k), ...); }, Law::kGainKeys);
  return g;
}
/// Checks every gain key Law reads against its bound (> 0 or >= 0), in the declared order, and
/// refuses a legacy key given together with the key it spells (ConfigError naming both).
template <class Law> void ValidateGains(const Config& cfg) {
  auto check = [&](const auto& k) {
    if (ControllerKeyValues(cfg.controller, k.key).size == 0) detail::RefuseSweepOfUnset(cfg, k.key);
    if (k.legacy_of != nullptr && ControllerKeyValues(cfg.controller, k.legacy_of).size > 0 &&
        ControllerKeyGiven(cfg, k.key))
      detail::RefuseBothSpellings(cfg, k.key, k.legacy_of);
    if (detail::GainKeyRead(cfg.controller, k)) detail::CheckGainBound(cfg, k.key, k.bound);
  };
  std::apply([&](const auto&... k) { (check(k), ...); }, Law::kGainKeys);
}

// ---- Loops and models --------------------------------------------------------------------------

/// The compile-time closed loop of Law for cfg (cfg validated; its controller.type is Law's).
/// Refuses a configuration whose projection does not match Law's instantiation.
template <class Law> closed_loop::ClosedLoop<Law> MakeLoop(const Config& cfg) {
  if (control::IsProjectedLaw<Law>() != (cfg.controller.projection != "none"))
    throw ConfigError("controller.projection = '" + cfg.controller.projection + "' does not match the law's instantiation");
  return closed_loop::ClosedLoop<Law>(model::TwoLinkArm(cfg.robot), camera::FixedCamera(cfg.camera, cfg.robot.l1, cfg.robot.l2),
                                      Law(MakeGains<Law>(cfg), MakeLawContext(cfg)), MakeTrajectory(cfg.trajectory));
}

/// The run's model of the compile-time loop of Law: the loop with effects when the configuration
/// uses it (UsesEffectsLoop), else the ideal loop. Only the production laws have the loop with
/// effects; MakeModel refuses a testing mutation with effects.
template <class Law> std::unique_ptr<closed_loop::Model> MakeLoopModel(const Config& cfg) {
  if constexpr (!Law::kTesting) {
    if (UsesEffectsLoop(cfg))
      return std::make_unique<lyapunov::EffectsLoopModel<Law>>(closed_loop::EffectsLoop<Law>(MakeLoop<Law>(cfg), MakeEffectSettings(cfg)),
                                                                MakeLoopSetup(cfg));
  }
  return std::make_unique<lyapunov::LoopModel<Law>>(MakeLoop<Law>(cfg), MakeLoopSetup(cfg));
}

/// The model of a production law (Law, or its projected variant when cfg has a projection).
template <class Law> std::unique_ptr<closed_loop::Model> MakeProductionModel(const Config& cfg) {
  if constexpr (control::HasProjected<Law>::value)
    if (cfg.controller.projection != "none") return MakeLoopModel<typename Law::Projected>(cfg);
  return MakeLoopModel<Law>(cfg);
}

/// TESTING ONLY: the model of cfg.controller.mutation (not "none") of Law, from the law's unit of
/// mutations (ATC_REGISTER_LAW with ATC_LAW_MUTATIONS).
template <class Law> std::unique_ptr<closed_loop::Model> MakeTestingModel(const Config& cfg);

namespace detail {
/// The model of the mutation named cfg.controller.mutation among Specs (Base::kMutations or
/// kProjectionMutations), made with Base::WithMutation; nullptr if none has that name.
template <class Base, const auto& Specs, size_t... I>
std::unique_ptr<closed_loop::Model> FoldMutations(const Config& cfg, std::index_sequence<I...>) {
  std::unique_ptr<closed_loop::Model> m;
  ((m == nullptr && cfg.controller.mutation == Specs[I].name
        ? (void)(m = MakeLoopModel<typename Base::template WithMutation<Specs[I].value>>(cfg))
        : (void)0),
   ...);
  return m;
}
template <class Base, const auto& Specs> std::unique_ptr<closed_loop::Model> FindMutation(const Config& cfg) {
  return FoldMutations<Base, Specs>(cfg, std::make_index_sequence<std::tuple_size_v<std::decay_t<decltype(Specs)>>>{});
}
}  // namespace detail

/// The fold over Law's declared mutations (its projected variant's with a projection).
template <class Law> std::unique_ptr<closed_loop::Model> MakeMutantModel(const Config& cfg) {
  std::unique_ptr<closed_loop::Model> m;
  if constexpr (control::HasProjected<Law>::value) {
    using P = typename Law::Projected;
    if (cfg.controller.projection != "none") m = detail::FindMutation<P, P::kProjectionMutations>(cfg);
  }
  if (m == nullptr && cfg.controller.projection == "none") m = detail::FindMutation<Law, Law::kMutations>(cfg);
  if (m == nullptr)
    RefuseKey(cfg, "controller.mutation",
              "is not a mutation of controller.type = " + std::string(Law::kType) +
                  (cfg.controller.projection == "none" ? "" : " with a projection"));
  return m;
}

/// Every model of Law that a configuration can ask for.
template <class Law> std::unique_ptr<closed_loop::Model> MakeAnyModel(const Config& cfg) {
  if (cfg.controller.mutation == "none") return MakeProductionModel<Law>(cfg);
  return MakeTestingModel<Law>(cfg);
}

// ---- The registry entry ------------------------------------------------------------------------

/// Validation of a law's configuration: its gains as declared (ValidateGains), then what only the
/// law can check (the registry file's function).
template <class Law, void (*kValidate)(const Config&)> void ValidateRegistered(const Config& cfg) {
  ValidateGains<Law>(cfg);
  kValidate(cfg);
}

/// The registry entry of Law, filled from its declarations (control/registration.h).
template <class Law, void (*kValidate)(const Config&)> ControllerType RegisterLaw() {
  static_assert(!Law::kTesting, "register the production law");
  ControllerType t;
  t.name = Law::kType;
  t.summary = Law::kSummary;
  auto add_key = [&](const auto& k) {
    t.keys.push_back(k.key);
    if (k.legacy_of != nullptr) t.legacy_keys.emplace_back(k.key, k.legacy_of);
  };
  std::apply([&](const auto&... k) { (add_key(k), ...); }, Law::kGainKeys);
  for (const auto& m : Law::kMutations) t.mutations.push_back(m.name);
  t.ignores = Law::kIgnores;
  t.validate = &ValidateRegistered<Law, kValidate>;
  t.make = &MakeAnyModel<Law>;
  if constexpr (control::HasProjected<Law>::value) {
    t.keys.insert(t.keys.end(), ProjectionKeys().begin(), ProjectionKeys().end());
    for (const auto& m : Law::Projected::kProjectionMutations) t.projection_mutations.push_back(m.name);
  }
  t.needs_image_velocity = Law::kNeedsImageVelocity;
  t.observer = control::ObserverOffset<Law>() >= 0;
  return t;
}

/// The registry entry of Law: defined by ATC_REGISTER_LAW in the law's registry file.
template <class Law> ControllerType Entry();

/// A list of laws (law_list.h: RegisteredLawList).
template <class... Law> struct LawList {};
namespace detail {
template <class Law, class = void> struct ProjectedOf {
  using type = std::tuple<>;
};
template <class Law> struct ProjectedOf<Law, std::enable_if_t<control::HasProjected<Law>::value>> {
  using type = std::tuple<typename Law::Projected>;
};
template <class... Tuples> struct Concat {
  using type = std::tuple<>;
};
template <class... A> struct Concat<std::tuple<A...>> {
  using type = std::tuple<A...>;
};
template <class... A, class... B, class... Rest>
struct Concat<std::tuple<A...>, std::tuple<B...>, Rest...> : Concat<std::tuple<A..., B...>, Rest...> {};
template <class List> struct TestedLaws;
template <class... Law> struct TestedLaws<LawList<Law...>> {
  using type = typename Concat<std::tuple<Law...>, typename ProjectedOf<Law>::type...>::type;
};
}  // namespace detail
/// The laws of a list, then their projected variants, as a std::tuple of types.
template <class List> using TestedLaws = typename detail::TestedLaws<List>::type;

}  // namespace atc::experiment

/// The one line of a law's registry file (see the top of this header): in the production unit,
/// the entry and the flattened production models, instantiated here once (the tests and the
/// benchmarks see them through `extern template`, law_list.h); in the unit of mutations
/// (ATC_LAW_MUTATIONS), the fold over the declared mutations. VALIDATE is the law's own checks.
/// Used inside namespace atc::experiment.
#define ATC_DECLARE_LAW(LAW)         \
  template <> ControllerType Entry<LAW>(); \
  template <> std::unique_ptr<::atc::closed_loop::Model> MakeTestingModel<LAW>(const Config& cfg)
#if defined(ATC_LAW_MUTATIONS)
#define ATC_REGISTER_LAW(LAW, VALIDATE)                                                             \
  ATC_DECLARE_LAW(LAW);                                                                             \
  template <> std::unique_ptr<::atc::closed_loop::Model> MakeTestingModel<LAW>(const Config& cfg) { \
    return MakeMutantModel<LAW>(cfg);                                                               \
  }                                                                                                 \
  [[maybe_unused]] static void (*const atc_registered_validate_)(const Config&) = VALIDATE
#else
#define ATC_REGISTER_LAW(LAW, VALIDATE)                                           \
  ATC_DECLARE_LAW(LAW);                                                           \
  template <> ControllerType Entry<LAW>() { return RegisterLaw<LAW, VALIDATE>(); } \
  static_assert(!LAW::kTesting, "register the production law")
#endif
