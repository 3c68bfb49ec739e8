// The registry entry of cheah_liu_slotine_2006 (control/cheah_liu_slotine_2006.h): what only this
// law checks (experiment/registered_laws.h).
#include "atc/control/cheah_liu_slotine_2006.h"
#include "atc/experiment/registered_laws.h"

namespace atc::experiment {
namespace {

void ValidateLaw(const Config& c) {
  ValidateProjection(c);
  ValidateEstimatedJacobianAtStart(c);
}

}  // namespace

ATC_REGISTER_LAW(control::CheahLiuSlotine2006, &ValidateLaw);

}  // namespace atc::experiment
