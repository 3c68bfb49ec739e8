// The law's declared gain condition with a margin, for the tuner (experiment/tune.h): each law's
// inequalities are declared in control/gain_conditions.h ((26) for yih_wu_2020), evaluated here
// with AD gains for the exact gradients.
#include <string>
#include <tuple>
#include <type_traits>
#include <vector>

#include <Eigen/Core>
#include <unsupported/Eigen/AutoDiff>

#include "atc/control/gain_conditions.h"
#include "atc/experiment/law_list.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/tune.h"

namespace atc::experiment {
namespace {

using Ad = Eigen::AutoDiffScalar<Eigen::VectorXd>;


template <class Law, class = void> struct Projected : std::false_type {};
template <class Law> struct Projected<Law, std::void_t<decltype(Law::kProjected)>> : std::bool_constant<Law::kProjected> {};

std::string GainName(const char* key, int index) {
  std::string n = std::string("controller.") + key;
  if (index >= 0) n += "[" + std::to_string(index) + "]";
  return n;
}

template <class Law>
GainConstraintValues Evaluate(const Config& cfg, const std::vector<std::string>& parameters, double margin) {
  GainConstraintValues out;
  constexpr int m = control::GainConditionOf<Law>::kCount;
  if constexpr (m > 0) {
    const int np = static_cast<int>(parameters.size());
    typename Law::template Rebound<Ad>::Gains gains;
    gains.ForEachScalar([&](const char* key, int index, Ad& v) {
      const std::string name = GainName(key, index);
      v = Ad(GetParameter(cfg, name), Eigen::VectorXd::Zero(np));
      for (int i = 0; i < np; ++i)
        if (parameters[i] == name) v.derivatives()(i) = 1.0;
    });
    Ad g[m];
    control::GainConditionOf<Law>::Evaluate(gains, margin, g);
    for (int j = 0; j < m; ++j) {
      out.values.push_back(g[j].value());
      std::vector<double> grad(np, 0.0);
      for (int i = 0; i < np && i < g[j].derivatives().size(); ++i) grad[i] = g[j].derivatives()(i);
      out.gradients.push_back(grad);
    }
  } else {
    (void)cfg;
    (void)parameters;
    (void)margin;
  }
  return out;
}

template <class Law> bool Matches(const Config& cfg) {
  return cfg.controller.type == Law::kType && Projected<Law>::value == (cfg.controller.projection != "none");
}

template <size_t I = 0>
GainConstraintValues Dispatch(const Config& cfg, const std::vector<std::string>& parameters, double margin, bool* found) {
  if constexpr (I < std::tuple_size_v<RegisteredLaws>) {
    using Law = std::tuple_element_t<I, RegisteredLaws>;
    if (Matches<Law>(cfg)) {
      *found = true;
      return Evaluate<Law>(cfg, parameters, margin);
    }
    return Dispatch<I + 1>(cfg, parameters, margin, found);
  } else {
    (void)cfg;
    (void)parameters;
    (void)margin;
    return {};
  }
}

}  // namespace

GainConstraintValues LawGainConstraints(const Config& cfg, const std::vector<std::string>& parameters, double margin) {
  bool found = false;
  GainConstraintValues v = Dispatch(cfg, parameters, margin, &found);
  if (!found) throw ConfigError("tune.gain_margin: controller.type = '" + cfg.controller.type + "' is not a registered law");
  return v;
}

int LawGainConstraintCount(const Config& cfg) {
  return static_cast<int>(LawGainConstraints(cfg, {}, 0.0).values.size());
}

}  // namespace atc::experiment
