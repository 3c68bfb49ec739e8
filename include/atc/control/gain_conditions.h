#pragma once
/// @file
/// Layer 3 (control): each law's gain condition with a margin m, as smooth inequalities g_j <= 0
/// in its gains, for a tuner (experiment/tune.h evaluates them with AD gains for exact
/// gradients). A law whose condition is only the gains' positivity (kGainCondition of
/// slotine_li_known_kinematics, cheah_liu_slotine_2006, transpose_jacobian_adaptive) declares none:
/// a tuner's bounds keep the gains positive. (Kept beside the law headers rather than in them, so
/// that declaring a tuner's constraint does not recompile every user of the law.)
///
/// yih_wu_2020, (26) with margin m in [0, 1) (docs/controllers.md):
///   g_0 = lambda kv - 4 (1 - m) <= 0,   g_1 = (1 + m) lambda kp - alpha (4 - lambda kv) <= 0.
/// m = 0 is the closure of (26); a larger m keeps the gains inside it. A set with g_1 = 0 at
/// m = 0 has lambda_min(A) = 0: on the boundary the certificate has no margin at all.

#include <string_view>
#include <type_traits>

#include "atc/control/yih_wu_2020.h"

namespace atc::control {

/// GainConditionOf<Law>::kCount inequalities; Evaluate(gains, m, g) writes them (T: double or
/// an AD scalar; Gains: the law's gains at that scalar).
template <class Law, class = void> struct GainConditionOf {
  static constexpr int kCount = 0;
  template <class Gains, typename T> static void Evaluate(const Gains&, double, T*) {}
};

template <class Law>
struct GainConditionOf<Law, std::enable_if_t<std::string_view(Law::kType) == std::string_view("yih_wu_2020")>> {
  static constexpr int kCount = 2;
  template <class Gains, typename T> static void Evaluate(const Gains& k, double m, T* g) {
    g[0] = k.lambda * k.kv - T(4.0 * (1.0 - m));
    g[1] = T(1.0 + m) * k.lambda * k.kp - k.alpha * (T(4.0) - k.lambda * k.kv);
  }
};

}  // namespace atc::control
