#pragma once
/// @file
/// Internal to layer 9 (cli): what `atc law new | build | check` share (law_command.cc,
/// law_check.cc; docs/writing-a-law.md).

#include <string>
#include <vector>

#include "atc/io/hdf5_file.h"

namespace atc::cli {

/// atc-law-build.txt, written by CMake into atc's build tree: how a law module is compiled.
struct LawBuildInfo {
  std::string path;               ///< where it was read
  std::string cxx;                ///< the compiler atc was built with
  std::string cxx_flags;          ///< atc's flags (what the module records and atc compares)
  std::string module_link_flags;  ///< -shared and the libraries (libstdc++ comes from atc)
  std::vector<std::string> includes;
  std::string source_dir;         ///< atc's sources (the built-in laws' headers, for --from)
  struct Law {
    std::string type, header, source;  ///< C++ type, header under include/, registry file under source_dir
  };
  std::vector<Law> laws;  ///< in Registry() order
};
/// Reads ATC_LAW_BUILD_INFO, else atc-law-build.txt beside the executable's bin/ (build tree),
/// else ../share/atc/atc-law-build.txt. UsageError when there is none.
LawBuildInfo ReadLawBuildInfo();

/// The module's first translation unit for DIR/NAME.h: the law's registration.
std::string ModuleUnit(const std::string& name, const std::string& flags);
/// Its second: the law's sensitivity model (left out by atc law build --no-sensitivities).
std::string SensitivityUnit(const std::string& name);
/// Whitespace-separated words.
std::vector<std::string> SplitWords(const std::string& s);
/// The file names in a directory (UsageError if it cannot be read).
std::vector<std::string> ListDirectory(const std::string& dir);
/// Starts a program (argv[0] on PATH), its output on ours, its standard error to stderr_path
/// unless that is ""; its process id (UsageError if it cannot be started).
int SpawnProgram(const std::vector<std::string>& argv, const std::string& stderr_path);
/// Waits for a program SpawnProgram started: its exit status (128 + the signal if killed).
int WaitProgram(int pid);

/// Before a stored file's /config is validated (atc analyze, atc run --from: the reader's
/// BeforeConfig): when the file was written with a law module, loads the module of that name from ATC_LAW_PATH, else the
/// file it was loaded from when the file was written, and refuses (ConfigError, naming the module)
/// one with another hash unless allow_mismatch (then a warning on stderr), and a missing one
/// always. The recorded file is hashed before it is loaded: a module whose bytes are not the
/// recorded ones is never loaded from the path a data file names (unless allow_mismatch).
void LoadLawOfFile(const io::FileMeta& meta, const std::string& file, bool allow_mismatch);

/// atc law check (law_check.cc).
int LawCheck(const std::vector<std::string>& args, const std::string& command_line);

}  // namespace atc::cli
