#pragma once
/// @file
/// Layer 7 (experiment): the first translation unit of a law module (docs/writing-a-law.md). `atc
/// law build DIR` generates it from the law's header DIR/NAME.h:
///
///   #include "NAME.h"
///   #include "atc/experiment/law_module.h"
///   ATC_LAW_MODULE(atc_law_NAME::Law, &atc_law_NAME::ValidateLaw, "<the flags>")
///
/// which registers the law exactly as a built-in law's registry file does (RegisterLaw, the
/// declared gain keys, mutations, observer and summary; experiment/registered_laws.h), with its
/// production models flattened (ATC_FLATTEN, as built in) and its testing mutations in the same
/// unit, and exports only `atc_law_module_info` (experiment/law_abi.h). Everything else of the
/// module is hidden (-fvisibility=hidden): the names it uses from atc (MakeLoopSetup, the
/// Config's checks, libstdc++) are resolved from the atc that loads it.
///
/// The law's sensitivity model (for atc sens and atc tune) is the module's second translation
/// unit, which atc law build compiles at the same time as the first (the two take about as long,
/// so on two cores the module costs no more wall time than without it):
///
///   #include "NAME.h"
///   #include "atc/experiment/law_sensitivity.h"
///   ATC_LAW_MODULE_SENSITIVITY(atc_law_NAME::Law)
///
/// and the first is compiled with -DATC_LAW_SENSITIVITY, so that the entry points to it.
/// `atc law build --no-sensitivities` compiles the first alone (the entry's sensitivity stays
/// null, and sens and tune refuse the law, saying so). NAME.h is therefore compiled twice: a
/// function in it outside a class or template is `inline` or in an unnamed namespace.

#include <cstdio>
#include <exception>
#include <memory>
#include <string>
#include <vector>

#include "atc/experiment/law_abi.h"
#include "atc/experiment/registered_laws.h"

/// What the module's vtables of abstract classes (closed_loop::Model) name: atc's own libstdc++
/// need not have it (a static libstdc++ holds only what atc uses), so the module has its own.
extern "C" __attribute__((visibility("hidden"), noreturn)) inline void __cxa_pure_virtual() noexcept { std::terminate(); }

#if defined(ATC_LAW_SENSITIVITY)
/// The module's second unit (ATC_LAW_MODULE_SENSITIVITY, experiment/law_sensitivity.h).
namespace atc_law_module_sensitivity {
const char* Missing();
std::vector<std::string> Gains();
std::vector<std::string> Estimates(const ::atc::experiment::Config& cfg);
std::unique_ptr<::atc::sensitivity::LoopSensitivity> Make(const ::atc::experiment::Config& cfg,
                                                          const ::atc::sensitivity::SensitivitySetup& setup);
inline ::atc::experiment::ControllerType::Sensitivity Entry() {
  if (const char* why = Missing()) return {nullptr, nullptr, nullptr, why};
  return {&Gains, &Estimates, &Make, {}};
}
}  // namespace atc_law_module_sensitivity
#else
namespace atc_law_module_sensitivity {
inline ::atc::experiment::ControllerType::Sensitivity Entry() { return {}; }
}  // namespace atc_law_module_sensitivity
#endif

#define ATC_LAW_MODULE(LAW, VALIDATE, FLAGS)                                                                 \
  namespace atc::experiment {                                                                                \
  template <> ControllerType Entry<LAW>() {                                                                  \
    ControllerType entry = RegisterLaw<LAW, VALIDATE>();                                                     \
    entry.sensitivity = ::atc_law_module_sensitivity::Entry();                                               \
    return entry;                                                                                            \
  }                                                                                                          \
  template <> std::unique_ptr<::atc::closed_loop::Model> MakeTestingModel<LAW>(const Config& cfg) {           \
    return MakeMutantModel<LAW>(cfg);                                                                        \
  }                                                                                                          \
  }                                                                                                          \
  static_assert(!LAW::kTesting, "register the production law");                                             \
  static int AtcLawModuleRegister(void* entry, char* error, unsigned long size) {                            \
    try {                                                                                                    \
      *static_cast<::atc::experiment::ControllerType*>(entry) = ::atc::experiment::Entry<LAW>();              \
      return 0;                                                                                              \
    } catch (const std::exception& e) {                                                                      \
      std::snprintf(error, size, "%s", e.what());                                                            \
    } catch (...) {                                                                                          \
      std::snprintf(error, size, "an exception that is no std::exception");                                  \
    }                                                                                                        \
    return 1;                                                                                                \
  }                                                                                                          \
  extern "C" __attribute__((visibility("default"))) const AtcLawModuleInfo atc_law_module_info = {          \
      ATC_LAW_INFO_MAGIC, ATC_LAW_INFO_VERSION, ATC_LAW_ABI_HASH, ATC_LAW_VERSION, ATC_LAW_COMPILER, FLAGS,   \
      ATC_LAW_FEATURES,   LAW::kType,           &AtcLawModuleRegister}
