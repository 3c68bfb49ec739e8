// The sensitivity model of yih_wu_2020 (control/yih_wu_2020.h), with and without its projection.
#include "atc/control/yih_wu_2020.h"
#include "sensitivity_internal.h"

namespace atc::experiment::detail {

SensitivityLaw YihWu2020Sensitivity() {
  return {control::YihWu2020::kType, &GainNames<control::YihWu2020>,
          &EstimateNames<control::YihWu2020>,
          [](const Config& cfg, const sensitivity::SensitivitySetup& setup) {
            return cfg.controller.projection != "none" ? MakeLawSensitivity<control::YihWu2020Projected>(cfg, setup)
                                                       : MakeLawSensitivity<control::YihWu2020>(cfg, setup);
          }};
}

}  // namespace atc::experiment::detail
