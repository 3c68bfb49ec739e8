#pragma once
/// @file
/// Layer 7 (experiment): control laws built out of tree as shared modules (`atc law build DIR`,
/// docs/writing-a-law.md). A module is one law header compiled with atc's own registration
/// (experiment/law_module.h, which calls the same RegisterLaw as the built-in laws); loading it
/// adds its entry to the registry, so that everything that asks the registry for a law by name
/// (FindControllerType, MakeModel: run, sweep, grid, analyze, run --from, compare, atc-mpi, and
/// any later command) gets the module's law.
///
/// `controller.type = NAME` that is no built-in law is looked up as NAME.so in the directories of
/// `controller.law_path` (a ':'-separated list), then of the environment's ATC_LAW_PATH. A module
/// is refused at load (ConfigError, one line, exit 2) when it was built by another compiler,
/// with other flags, against another atc version or other atc headers (the ABI hash), when a
/// symbol is missing, when its law throws while it is registered or first made, when it
/// registers another name than its file's, and when two directories hold a module of that name.
/// Loaded modules stay loaded for the process (dlopen, RTLD_NOW | RTLD_LOCAL); lookups are
/// thread-safe.

#include <string>
#include <vector>

#include "atc/experiment/registry.h"

namespace atc::experiment {

/// A loaded module: its law's name, the file, and its hash (FNV-1a 64 of the file's bytes, 16
/// hex digits), which a run's file stores in its provenance.
struct LawModule {
  std::string name;
  std::string path;
  std::string hash;
};

/// The entry of an already loaded module named `name`, or nullptr.
const ControllerType* FindLoadedLaw(const std::string& name);
/// Loads the module of `name` from law_path's directories, then ATC_LAW_PATH's, and returns its
/// entry (the loaded one if it is loaded already). Throws ConfigError naming controller.type (and
/// the module's file) when there is none or it is refused.
const ControllerType& LoadLaw(const std::string& name, const std::string& law_path);
/// Loads the module file `path` (what LoadLaw does once it found the file).
const ControllerType& LoadLawFile(const std::string& name, const std::string& path);
/// The module a loaded law came from, or nullptr for a built-in law.
const LawModule* FindLawModule(const std::string& name);
/// The hash of a module file (what LawModule::hash holds); "" if it cannot be read.
std::string LawModuleFileHash(const std::string& path);
/// Whether `name` can name a module: [a-z][a-z0-9_]*, at most 64 characters.
bool IsLawModuleName(const std::string& name);

/// What atc was built with, which a module must have been built with too (law_abi.h).
struct LawAbi {
  std::string hash;       ///< atc's version, compiler, flags and headers, hashed
  std::string version;    ///< ATC_VERSION (ATC_GIT_COMMIT)
  std::string compiler;   ///< the compiler's id and __VERSION__
  std::string flags;      ///< the compile flags (atc-law-build.txt's cxx_flags)
  std::string features;   ///< what the preprocessor says about them (optimization, sanitizers, ISA)
};
const LawAbi& ThisAbi();

}  // namespace atc::experiment
