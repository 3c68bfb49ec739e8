// A forged law module for law_module_test.sh: atc_law_module_info with atc's own values (law_abi.h,
// compiled with atc's flags), one of them replaced as FORGE says, so that each refusal of the
// loader (experiment/law_modules.cc) is exercised on its own:
//   FORGE_VERSION, FORGE_HASH, FORGE_FLAGS, FORGE_COMPILER, FORGE_FEATURES, FORGE_MAGIC  one field wrong
//   FORGE_NO_INFO     no atc_law_module_info at all
//   FORGE_UNDEFINED   needs a symbol no atc has (dlopen with RTLD_NOW fails)
//   FORGE_THROWS      every field right; its registration reports the exception it caught
// FORGE_TYPE is the controller.type it claims (default "forged").
#include <cstdio>

#include "atc/experiment/law_abi.h"

#ifndef FORGE_TYPE
#define FORGE_TYPE "forged"
#endif

static int Register(void*, char* error, unsigned long size) {
  std::snprintf(error, size, "forged module: its law's constructor threw std::runtime_error(\"gains out of range\")");
  return 1;
}

#if defined(FORGE_UNDEFINED)
extern "C" void atc_no_such_function_in_any_atc();
extern "C" __attribute__((visibility("default"))) void* atc_forged_use = reinterpret_cast<void*>(&atc_no_such_function_in_any_atc);
#endif

#if !defined(FORGE_NO_INFO)
extern "C" __attribute__((visibility("default"))) const AtcLawModuleInfo atc_law_module_info = {
#if defined(FORGE_MAGIC)
    0x12345678U,
#else
    ATC_LAW_INFO_MAGIC,
#endif
    ATC_LAW_INFO_VERSION,
#if defined(FORGE_HASH)
    "0000000000000000000000000000000000000000000000000000000000000000",
#else
    ATC_LAW_ABI_HASH,
#endif
#if defined(FORGE_VERSION)
    "0.0.9 (000000000000)",
#else
    ATC_LAW_VERSION,
#endif
#if defined(FORGE_COMPILER)
    "gcc 4.8.5",
#else
    ATC_LAW_COMPILER,
#endif
#if defined(FORGE_FLAGS)
    "-O0 -g",
#else
    ATC_LAW_CXX_FLAGS,
#endif
#if defined(FORGE_FEATURES)
    "unoptimized fast-math",
#else
    ATC_LAW_FEATURES,
#endif
    FORGE_TYPE,
    &Register};
#endif
