// The sensitivity model of cheah_liu_slotine_2006 (control/cheah_liu_slotine_2006.h), with and
// without its projection.
#include "atc/control/cheah_liu_slotine_2006.h"
#include "sensitivity_internal.h"

namespace atc::experiment::detail {

SensitivityLaw CheahLiuSlotineSensitivity() {
  return {control::CheahLiuSlotine2006::kType, &GainNames<control::CheahLiuSlotine2006>, &EstimateNames<control::CheahLiuSlotine2006>,
          [](const Config& cfg, const sensitivity::SensitivitySetup& setup) {
            return cfg.controller.projection != "none" ? MakeLawSensitivity<control::CheahLiuSlotine2006Projected>(cfg, setup)
                                                       : MakeLawSensitivity<control::CheahLiuSlotine2006>(cfg, setup);
          }};
}

}  // namespace atc::experiment::detail
