#pragma once
/// @file
/// Layer 7 (experiment): the registry of control laws. `controller.type` names an entry; the
/// entry says which [controller] keys the law reads, its testing mutations, what it ignores, how
/// its configuration is validated, and how the run's closed_loop::Model is made. Everything
/// outside the registry reads these entries and the model's declarations, never a law.
///
/// This header names no law and includes no law, effects or automatic-differentiation header:
/// the entries are made from each law's own declarations (control/registration.h) by
/// experiment/registered_laws.h, which only the registry's files, the tests and the benchmarks
/// include. How a law is added: docs/adding-a-law.md.

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "atc/closed_loop/model.h"
#include "atc/experiment/config.h"

namespace atc::sensitivity {
class LoopSensitivity;
struct SensitivitySetup;
}  // namespace atc::sensitivity

namespace atc::experiment {

struct ControllerType {
  std::string name;                ///< the `controller.type` value
  std::string summary;             ///< one line for --help
  std::vector<std::string> keys;   ///< the [controller] gain keys it reads (short names, e.g. "kp")
  std::vector<std::string> mutations;  ///< TESTING ONLY: its `controller.mutation` values besides "none"
  std::string ignores;             ///< what of [initial] it ignores, for --help ("" if nothing)
  /// Checks what only this law can check (its gains, its gain condition, its state at t = 0);
  /// throws ConfigError naming the key. The generic checks are done before.
  void (*validate)(const Config&) = nullptr;
  /// The run's model (cfg validated).
  std::unique_ptr<closed_loop::Model> (*make)(const Config&) = nullptr;
  /// TESTING ONLY: its mutations of the projected update (allowed with a projection only).
  std::vector<std::string> projection_mutations = {};
  /// The law's kNeedsImageVelocity: the sensor supplies x' (camera.velocity = difference applies).
  bool needs_image_velocity = false;
  /// The law has a task-space observer x^ (camera.innovation = delay_matched applies).
  bool observer = false;
  /// Keys among `keys` that are an older spelling of another of them: {legacy, key}. The legacy
  /// key is read, and written by ToIni, only while the key is not given (has no values); both
  /// given is refused, naming both.
  std::vector<std::pair<std::string, std::string>> legacy_keys = {};
  /// For `atc law check`: at (t, z) of the ideal loop of cfg (cfg validated, the law's type),
  /// |d/dt q_r' - q_r''| / (1 + |q_r''|), with d/dt q_r' along z' = f(t, z) by forward automatic
  /// differentiation in the direction (f, 1); NaN for a law without a reference velocity.
  double (*reference_residual)(const Config& cfg, double t, const double* z) = nullptr;
  /// A law module's sensitivity model, for `atc sens` and `atc tune` (experiment/law_sensitivity.h,
  /// compiled by `atc law build` as the module's second unit): its differentiable gains, the
  /// [initial] entries its state starts from, its model's factory. All null for a module built
  /// with --no-sensitivities (sens and tune refuse it, saying so), and for the built-in laws,
  /// whose models are src/experiment/sensitivity_<law>.cc.
  struct Sensitivity {
    std::vector<std::string> (*gains)() = nullptr;
    std::vector<std::string> (*estimates)(const Config& cfg) = nullptr;
    std::unique_ptr<sensitivity::LoopSensitivity> (*make)(const Config& cfg, const sensitivity::SensitivitySetup& setup) = nullptr;
    /// With the three null: why the law has none, when it is not --no-sensitivities.
    std::string missing = {};
  } sensitivity = {};
};

/// Every built-in law, the default (yih_wu_2020) first, in the order of CMake's list of laws.
const std::vector<ControllerType>& Registry();
/// The entry of the law `name`: a built-in law, else a loaded law module, else the module
/// NAME.so found on ATC_LAW_PATH (experiment/law_modules.h; Validate loads it from
/// controller.law_path first). ConfigError naming controller.type and the allowed values if there
/// is none, or naming the module if it is refused.
const ControllerType& FindControllerType(const std::string& name);
/// Whether `name` is a built-in law.
bool IsBuiltInLaw(const std::string& name);
/// Checks that an entry's declared keys are numeric [controller] keys of config_keys.cc (a law
/// declaring otherwise is a programming error: std::logic_error).
void CheckControllerType(const ControllerType& t);
/// The closed loop a configuration describes (cfg validated).
std::unique_ptr<closed_loop::Model> MakeModel(const Config& cfg);

/// True theta_d and theta_k of a configuration (the one place they are computed from it).
model::ThetaD TrueThetaD(const Config& cfg);
camera::ThetaK TrueThetaK(const Config& cfg);
/// |det J(q(0), theta_k)| of a configuration.
double TrueDetJ0(const Config& cfg);

/// The numbers of the numeric [controller] key `key` (a short name: "kp", "gamma_d") in c: its
/// first number and how many (0 for an optional key that is not given, controller.gamma_g).
/// Throws std::logic_error for a name that is no such key (a law declaring a key config.h lacks).
struct ControllerValues {
  const double* data = nullptr;
  int size = 0;
};
ControllerValues ControllerKeyValues(const ControllerConfig& c, const std::string& key);
/// Whether [controller] key `key` (short name) is given: set in the INI text or on the command
/// line, or swept in [sweep].
bool ControllerKeyGiven(const Config& cfg, const std::string& key);

}  // namespace atc::experiment
