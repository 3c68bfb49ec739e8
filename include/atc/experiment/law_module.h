#pragma once
/// @file
/// Layer 7 (experiment): the one translation unit of a law module (docs/writing-a-law.md). `atc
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

#include <cstdio>
#include <exception>

#include "atc/experiment/law_abi.h"
#include "atc/experiment/registered_laws.h"

/// What the module's vtables of abstract classes (closed_loop::Model) name: atc's own libstdc++
/// need not have it (a static libstdc++ holds only what atc uses), so the module has its own.
extern "C" __attribute__((visibility("hidden"), noreturn)) inline void __cxa_pure_virtual() noexcept { std::terminate(); }

#define ATC_LAW_MODULE(LAW, VALIDATE, FLAGS)                                                                 \
  namespace atc::experiment {                                                                                \
  template <> ControllerType Entry<LAW>() { return RegisterLaw<LAW, VALIDATE>(); }                           \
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
