// The registry entry of transpose_jacobian_adaptive (control/transpose_jacobian_adaptive.h): what
// only this law checks (experiment/registered_laws.h).
#include "atc/control/transpose_jacobian_adaptive.h"
#include "atc/experiment/registered_laws.h"

namespace atc::experiment {
namespace {

void ValidateLaw(const Config& c) {
  if (c.trajectory.type != "setpoint")
    RefuseKey(c, "trajectory.type",
              "controller.type = transpose_jacobian_adaptive is a set-point law (its V' = -kd |q'|^2 needs a constant x_d); "
              "allowed: setpoint");
}

}  // namespace

ATC_REGISTER_LAW(control::TransposeJacobianAdaptive, &ValidateLaw);

}  // namespace atc::experiment
