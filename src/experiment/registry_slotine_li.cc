// The registry entry of slotine_li_known_kinematics (control/slotine_li_known_kinematics.h):
// its gains are all it checks, and they are declared in its header (experiment/registered_laws.h).
#include "atc/control/slotine_li_known_kinematics.h"
#include "atc/experiment/registered_laws.h"

namespace atc::experiment {
namespace {

void ValidateLaw(const Config&) {}

}  // namespace

ATC_REGISTER_LAW(control::SlotineLiKnownKinematics, &ValidateLaw);

}  // namespace atc::experiment
