// The sensitivity model of transpose_jacobian_adaptive (control/transpose_jacobian_adaptive.h).
#include "atc/control/transpose_jacobian_adaptive.h"
#include "sensitivity_internal.h"

namespace atc::experiment::detail {

SensitivityLaw TransposeJacobianSensitivity() {
  return {control::TransposeJacobianAdaptive::kType, &GainNames<control::TransposeJacobianAdaptive>, &EstimateNames<control::TransposeJacobianAdaptive>,
          [](const Config& cfg, const sensitivity::SensitivitySetup& setup) {
            return MakeLawSensitivity<control::TransposeJacobianAdaptive>(cfg, setup);
          }};
}

}  // namespace atc::experiment::detail
