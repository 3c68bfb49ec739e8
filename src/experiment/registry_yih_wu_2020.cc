// The registry entry of yih_wu_2020 (control/yih_wu_2020.h): what only this law checks. Its keys,
// mutations and observer are declared in its header; compiled twice (experiment/registered_laws.h).
#include <cstdio>

#include "atc/control/yih_wu_2020.h"
#include "atc/experiment/registered_laws.h"

namespace atc::experiment {
namespace {

void ValidateLaw(const Config& c) {
  const ControllerConfig& k = c.controller;
  // (26): A > 0. Outside it the paper's proof says nothing; allowed only on request.
  if (!c.allow_unstable_gains && !control::YihWu2020(MakeGains<control::YihWu2020>(c), c.robot.g).SatisfiesGainCondition()) {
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

ATC_REGISTER_LAW(control::YihWu2020, &ValidateLaw);

}  // namespace atc::experiment
