#pragma once
/// @file
/// Layer 7 (experiment), internal: the per-law factories of the sensitivity models
/// (sensitivity_<law>.cc, one translation unit per law: each instantiates the AD loop of its law,
/// the slowest code to compile, from experiment/law_sensitivity.h), and what they share with
/// sensitivity.cc. A law module's model comes through its registry entry (ControllerType's
/// sensitivity fields) instead.

#include <memory>
#include <string>
#include <vector>

#include "atc/experiment/config.h"
#include "atc/experiment/law_sensitivity.h"

namespace atc::experiment::detail {

/// One law's entry: its controller.type, its differentiable gains ("controller.kp",
/// "controller.gamma_k[2]", from its Gains' ForEachScalar), the entries of [initial] its state
/// starts from (EstimateNames) and its sensitivity model's factory.
struct SensitivityLaw {
  std::string type;
  std::vector<std::string> (*gains)();
  std::vector<std::string> (*estimates)(const Config& cfg);
  std::unique_ptr<sensitivity::LoopSensitivity> (*make)(const Config& cfg, const sensitivity::SensitivitySetup& setup);
};

SensitivityLaw YihWu2020Sensitivity();
SensitivityLaw SlotineLiSensitivity();
SensitivityLaw CheahLiuSlotineSensitivity();
SensitivityLaw TransposeJacobianSensitivity();

}  // namespace atc::experiment::detail
