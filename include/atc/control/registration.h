#pragma once
/// @file
/// Layer 3 (control): what a law declares so that it can be registered, as constexpr data next to
/// the law. The experiment layer's registry (experiment/registered_laws.h) folds over these
/// declarations; nothing about a law is kept outside its header except its validation and its
/// line in CMake's list of laws (docs/adding-a-law.md).
///
/// A law `L` (its production instantiation) declares, besides control/declarations.h:
///   static constexpr const char* kSummary;     one line for --help
///   static constexpr const char* kIgnores;     what of [initial] it ignores ("" if nothing)
///   static constexpr const char* kObserverBlock;   the block of its task-space observer x^ (2
///       components, among kBlocks), or nullptr: camera.innovation = delay_matched needs one
///   static constexpr bool kTesting;            false for the production law, true for a mutant
///   using Mutation = ...;                      its enum of testing mutations (kNone = production)
///   template <Mutation M> using WithMutation = ...;   the law with mutation M
///   static constexpr std::array<MutationSpec<Mutation>, K> kMutations;   `controller.mutation`
///       names and values, besides "none" (TESTING ONLY)
///   static constexpr auto kGainKeys = std::make_tuple(GainKey{...}, ...);   its [controller] keys
///   L(const Gains&, const LawContext&)         the law from its gains and the run's constants
/// and, for a law with `controller.projection` (kProjected variant):
///   using Projected = ...;                     the projected production law
///   static constexpr std::array<MutationSpec<Mutation>, P> kProjectionMutations;
/// (the projected law declares the same, with its own WithMutation).

#include <array>
#include <cstddef>
#include <tuple>
#include <type_traits>

#include <Eigen/Core>

#include "atc/camera/fixed_camera.h"
#include "atc/control/declarations.h"
#include "atc/control/projection.h"

namespace atc::control {

/// One testing mutation: its `controller.mutation` value and the law's enum value.
template <class Mutation> struct MutationSpec {
  const char* name;
  Mutation value;
};

/// How a gain's entries are checked: every entry > 0, or >= 0 (k_s: 0 turns the term off).
enum class GainBound { kPositive, kNonNegative };

/// One [controller] key a law reads into its Gains: `controller.<key>`'s entries
/// [first, first + GainSize<Member>) set the member. `legacy_of` names the key this one is an
/// older spelling of (read only when that key is not given; both given is refused).
template <class Gains, class Member> struct GainKey {
  const char* key;
  Member Gains::*member;
  GainBound bound = GainBound::kPositive;
  int first = 0;
  const char* legacy_of = nullptr;
};
template <class Gains, class Member>
GainKey(const char*, Member Gains::*, GainBound = GainBound::kPositive, int = 0, const char* = nullptr)
    -> GainKey<Gains, Member>;

/// The number of doubles a Gains member holds: 1 for a scalar, the rows of a fixed-size vector.
template <class Member> constexpr int GainSize() {
  if constexpr (std::is_same_v<Member, double>)
    return 1;
  else
    return Member::RowsAtCompileTime;
}
/// A pointer to the member's first double, and its GainSize.
inline double* GainData(double& v) { return &v; }
template <class Derived> double* GainData(Eigen::PlainObjectBase<Derived>& v) { return v.data(); }

/// What a law is made from besides its gains: the plant's gravitational constant (the
/// regressors use it), the projection (laws with kProjected), and the TRUE theta_k, which only a
/// law that knows the camera (slotine_li_known_kinematics) may use.
struct LawContext {
  double g = 9.81;
  ProjectionSetup projection;
  camera::ThetaK theta_k = camera::ThetaK::Zero();
};

/// Whether a law declares a projected variant (`using Projected`).
template <class Law, class = void> struct HasProjected : std::false_type {};
template <class Law> struct HasProjected<Law, std::void_t<typename Law::Projected>> : std::true_type {};

/// Whether Law is a projected instantiation (kProjected; a law without a projected variant is not).
template <class Law> constexpr bool IsProjectedLaw() {
  if constexpr (HasProjected<Law>::value)
    return Law::kProjected;
  else
    return false;
}

/// The offset of Law's observer block x^ in the law's own states (-1: it has no observer),
/// checked at compile time to be a block of 2 components.
template <class Law> constexpr int ObserverOffset() {
  if constexpr (Law::kObserverBlock == nullptr) {
    return -1;
  } else {
    static_assert(SizeOf(Law::kBlocks, Law::kObserverBlock) == 2, "kObserverBlock names a block of 2 components");
    return OffsetOf(Law::kBlocks, Law::kObserverBlock);
  }
}

}  // namespace atc::control
