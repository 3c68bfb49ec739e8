// The sensitivity model of slotine_li_known_kinematics (control/slotine_li_known_kinematics.h).
#include "atc/control/slotine_li_known_kinematics.h"
#include "sensitivity_internal.h"

namespace atc::experiment::detail {

SensitivityLaw SlotineLiSensitivity() {
  return {control::SlotineLiKnownKinematics::kType, &GainNames<control::SlotineLiKnownKinematics>, &EstimateNames<control::SlotineLiKnownKinematics>,
          [](const Config& cfg, const sensitivity::SensitivitySetup& setup) {
            return MakeLawSensitivity<control::SlotineLiKnownKinematics>(cfg, setup);
          }};
}

}  // namespace atc::experiment::detail
