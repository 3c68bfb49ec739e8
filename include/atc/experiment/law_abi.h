#pragma once
/// @file
/// Layer 7 (experiment): what a law module (experiment/law_modules.h) and atc must share to be
/// loaded together, in plain C so that the loader reads it before it calls any of the module's
/// C++: the module's `atc_law_module_info` (experiment/law_module.h). atc compares each field
/// with its own (ThisAbi) and refuses the module naming the first that differs.
///
/// ATC_LAW_ABI_HASH, ATC_LAW_CXX_FLAGS and ATC_LAW_VERSION come from CMake (generated
/// atc/law_abi_generated.h): the hash is SHA-256 over atc's version and git commit, the
/// compiler's id and version, the flags, and the contents of every header under include/atc
/// (those fix the layouts a module shares with atc: Config, ControllerType, Model, the loops).
/// The compiler string and the feature string below are computed by the preprocessor of
/// whichever compiler compiles the including file, so a module compiled by hand with another
/// compiler or other optimization, sanitizer or instruction-set flags says so itself.

#include "atc/law_abi_generated.h"

#define ATC_LAW_INFO_MAGIC 0x61746c6dU  // "atlm"
#define ATC_LAW_INFO_VERSION 1U

#if defined(__clang__)
#define ATC_LAW_COMPILER "clang " __clang_version__
#elif defined(__GNUC__)
#define ATC_LAW_COMPILER "gcc " __VERSION__
#else
#define ATC_LAW_COMPILER "unknown"
#endif

#if defined(__OPTIMIZE__)
#define ATC_LAW_F_OPT "optimized"
#else
#define ATC_LAW_F_OPT "unoptimized"
#endif
#if defined(__FAST_MATH__)
#define ATC_LAW_F_FAST " fast-math"
#else
#define ATC_LAW_F_FAST ""
#endif
#if defined(__SANITIZE_ADDRESS__)
#define ATC_LAW_F_ASAN " asan"
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define ATC_LAW_F_ASAN " asan"
#else
#define ATC_LAW_F_ASAN ""
#endif
#else
#define ATC_LAW_F_ASAN ""
#endif
#if defined(NDEBUG)
#define ATC_LAW_F_NDEBUG " NDEBUG"
#else
#define ATC_LAW_F_NDEBUG ""
#endif
#if defined(__AVX2__)
#define ATC_LAW_F_AVX " avx2"
#elif defined(__AVX__)
#define ATC_LAW_F_AVX " avx"
#else
#define ATC_LAW_F_AVX ""
#endif
#if defined(__FMA__)
#define ATC_LAW_F_FMA " fma"
#else
#define ATC_LAW_F_FMA ""
#endif
#if defined(EIGEN_DONT_VECTORIZE)
#define ATC_LAW_F_EIGEN " eigen-novec"
#else
#define ATC_LAW_F_EIGEN ""
#endif
/// What the preprocessor knows of the flags: optimization, fast-math, sanitizers, NDEBUG, the
/// instruction set's vector and FMA extensions.
#define ATC_LAW_FEATURES ATC_LAW_F_OPT ATC_LAW_F_FAST ATC_LAW_F_ASAN ATC_LAW_F_NDEBUG ATC_LAW_F_AVX ATC_LAW_F_FMA ATC_LAW_F_EIGEN

extern "C" {
/// The module's description, read by the loader before anything else of the module runs.
struct AtcLawModuleInfo {
  unsigned magic;         ///< ATC_LAW_INFO_MAGIC
  unsigned info_version;  ///< ATC_LAW_INFO_VERSION: the layout of what follows
  const char* abi_hash;   ///< ATC_LAW_ABI_HASH of the atc headers it was compiled against
  const char* version;    ///< ATC_LAW_VERSION of those headers
  const char* compiler;   ///< ATC_LAW_COMPILER of the compiler that compiled it
  const char* flags;      ///< the flags it was compiled with (atc law build passes atc's own)
  const char* features;   ///< ATC_LAW_FEATURES as its compiler saw them
  const char* type;       ///< its law's controller.type
  /// Fills *entry (an atc::experiment::ControllerType) with the law's registry entry; on an
  /// exception returns nonzero with its message in error (size bytes).
  int (*register_law)(void* entry, char* error, unsigned long size);
};
}
