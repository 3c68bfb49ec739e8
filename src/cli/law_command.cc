// atc law new | build: a control law of one's own, out of tree (docs/writing-a-law.md). `atc law
// check` is in law_check.cc.
#include <dirent.h>
#include <fcntl.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>

#include "atc/experiment/law_modules.h"
#include "atc/experiment/registry.h"
#include "cli_support.h"
#include "law_support.h"

extern char** environ;

namespace atc::cli {
namespace {

std::string ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw UsageError("cannot read " + path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

bool Exists(const std::string& p) {
  struct stat st;
  return ::stat(p.c_str(), &st) == 0;
}

std::string ReplaceAll(std::string s, const std::string& from, const std::string& to) {
  for (size_t at = s.find(from); at != std::string::npos; at = s.find(from, at + to.size())) s.replace(at, from.size(), to);
  return s;
}

/// Writes path, refusing to replace a file that is there.
void WriteNew(const std::string& path, const std::string& text) {
  if (Exists(path)) throw UsageError(path + " exists; atc law new does not replace files (remove it or choose another --dir)");
  const std::string tmp = path + ".tmp-" + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::binary);
    out << text;
    if (!out) throw UsageError("cannot write " + tmp);
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) throw UsageError("cannot write " + path);
}

std::string AbsoluteDir(const std::string& dir) {
  char buf[4096];
  if (::realpath(dir.c_str(), buf) == nullptr) throw UsageError("--dir " + dir + ": cannot be resolved");
  return buf;
}

/// The law header that `--from` copies, made the user's: its namespace atc::control becomes
/// atc::control::law_NAME (so that its types are not the built-in law's), its kType NAME, and
/// after it the registration block that atc law build compiles (the registry file's checks, with
/// the built-in law's C++ name replaced by Law).
std::string MakeHeader(const LawBuildInfo& info, const LawBuildInfo::Law& from, const std::string& from_name,
                       const std::string& name) {
  const std::string header = ReadText(info.source_dir + "/include/" + from.header);
  const std::string registry = ReadText(info.source_dir + "/" + from.source);
  std::string law = ReplaceAll(header, "namespace atc::control {", "namespace atc::control::law_" + name + " {");
  const std::string ktype = "kType = \"" + from_name + "\"";
  if (law.find(ktype) == std::string::npos)
    throw UsageError("--from " + from_name + ": its header " + from.header + " has no " + ktype + " to rename");
  law = ReplaceAll(law, ktype, "kType = \"" + name + "\"");
  const std::string cpp = from.type.substr(from.type.rfind("::") + 2);  // SlotineLiKnownKinematics
  // The registry file's includes (besides the law's own and registered_laws.h) and its checks.
  std::string includes, checks;
  std::istringstream lines(registry);
  for (std::string l; std::getline(lines, l);)
    if (l.rfind("#include <", 0) == 0) includes += l + "\n";
  const size_t open = registry.find("namespace {\n"), close = registry.find("}  // namespace\n", open);
  if (open != std::string::npos && close != std::string::npos)
    checks = registry.substr(open, close + 16 - open);
  else
    checks = "namespace {\nvoid ValidateLaw(const Config&) {}\n}  // namespace\n";
  checks = ReplaceAll(checks, from.type, "Law");
  std::string out;
  out += "// " + name + ": a control law for atc, made by `atc law new " + name + " --from " + from_name +
         "` (docs/writing-a-law.md).\n"
         "// This file is yours: edit the law below, then\n"
         "//   atc law build DIR              compiles it into DIR/" + name + ".so (about a minute)\n"
         "//   atc law check " + name + " --law-path DIR   the property suite (certificate, Jacobian, q_r'', mutations)\n"
         "//   atc run --config DIR/" + name + ".ini --output " + name + ".h5\n"
         "// What to fill in (control/declarations.h and control/registration.h list every declaration):\n"
         "//   Calc()        the law: its torque tau and the rates of its own states;\n"
         "//   V(), Dissipation(), Defect(), MarginNorm2(), MarginCoefficient(), SatisfiesGainCondition():\n"
         "//                 its Lyapunov certificate, with dV/dt + grad V . f = Dissipation + Defect at every state;\n"
         "//   kMutations    deliberate sign errors that `atc law check` must catch;\n"
         "//   kGainKeys     the [controller] keys it reads into its Gains; kSummary, kBlocks, kChannels, kFigures;\n"
         "//   ValidateLaw() (at the end) what only this law checks in a configuration.\n"
         "// Its C++ types live in namespace atc::control::law_" + name + ", so that they are not the built-in law's.\n\n";
  out += law;
  out += "\n// ---- Registration: what atc law build compiles (experiment/law_module.h) ----------------------\n";
  out += includes;
  out += "\n#include \"atc/experiment/config.h\"\n#include \"atc/experiment/registered_laws.h\"\n\n";
  out += "namespace atc_law_" + name + " {\nusing namespace ::atc;\nusing namespace ::atc::experiment;\n\n";
  out += "/// The production law, registered as controller.type = " + name + ".\n";
  out += "using Law = ::atc::control::law_" + name + "::" + cpp + ";\n\n";
  out += "// What only this law checks in a configuration (ConfigError naming the key); its gains are checked as\n"
         "// its kGainKeys declare. Copied from atc's " + from.source + ".\n";
  out += checks;
  out += "\n}  // namespace atc_law_" + name + "\n";
  return out;
}

std::string MakeIni(const std::string& name, const std::string& dir) {
  return "# A short run of the law module " + name + " (docs/writing-a-law.md):\n"
         "#   atc run --config " + dir + "/" + name + ".ini --output " + name + ".h5\n"
         "[controller]\n"
         "type = " + name + "\n"
         "law_path = " + dir + "\n"
         "\n[solver]\n"
         "t_final = 5\n";
}

/// `text` as one CMake quoted argument: the units atc law build writes, the same bytes (CMake
/// expands the one variable they hold, "${flags}" of ModuleUnit, to atc-law-build.txt's flags).
std::string CMakeQuoted(const std::string& text) {
  std::string out = "\"";
  for (char c : text) {
    if (c == '\n') out += "\\n";
    else if (c == '"' || c == '\\') out += std::string("\\") + c;
    else out += c;
  }
  return out + "\"";
}

/// DIR/CMakeLists.txt: the module with CMake, its two units the text of ModuleUnit and
/// SensitivityUnit (tests/law/law_module_test.sh compares them with atc law build's).
std::string MakeCMake(const std::string& name, const std::string& build_txt) {
  return "# The law module " + name + " with CMake, for those who want it (atc law build does the same in one command):\n"
         "#   cmake -S . -B build -DCMAKE_CXX_COMPILER=<atc-law-build.txt's cxx> && cmake --build build\n"
         "# It compiles the two translation units atc law build generates, with atc's own flags, into " + name + ".so here.\n"
         "cmake_minimum_required(VERSION 3.16)\n"
         "project(" + name + "_law CXX)\n"
         "set(ATC_LAW_BUILD \"" + build_txt + "\" CACHE FILEPATH \"atc's atc-law-build.txt (its build tree)\")\n"
         "set(CMAKE_BUILD_TYPE \"\" CACHE STRING \"empty: the flags are atc's own\" FORCE)\n"
         "file(STRINGS ${ATC_LAW_BUILD} lines)\n"
         "set(includes \"\")\n"
         "foreach(l IN LISTS lines)\n"
         "  if(l MATCHES \"^cxx_flags = (.*)$\")\n"
         "    set(flags \"${CMAKE_MATCH_1}\")\n"
         "  elseif(l MATCHES \"^include = (.*)$\")\n"
         "    list(APPEND includes \"${CMAKE_MATCH_1}\")\n"
         "  endif()\n"
         "endforeach()\n"
         "file(WRITE ${CMAKE_BINARY_DIR}/" + name + "_module.cc\n     " + CMakeQuoted(ModuleUnit(name, "${flags}")) + ")\n"
         "# The second unit, the law's sensitivity model (atc sens, atc tune); -DATC_LAW_SENSITIVITY=OFF leaves it out.\n"
         "option(ATC_LAW_SENSITIVITY \"build the law's sensitivity model\" ON)\n"
         "set(units ${CMAKE_BINARY_DIR}/" + name + "_module.cc)\n"
         "if(ATC_LAW_SENSITIVITY)\n"
         "  file(WRITE ${CMAKE_BINARY_DIR}/" + name + "_sensitivity.cc\n       " + CMakeQuoted(SensitivityUnit(name)) + ")\n"
         "  list(APPEND units ${CMAKE_BINARY_DIR}/" + name + "_sensitivity.cc)\n"
         "  set_source_files_properties(${CMAKE_BINARY_DIR}/" + name + "_module.cc PROPERTIES COMPILE_DEFINITIONS ATC_LAW_SENSITIVITY)\n"
         "endif()\n"
         "add_library(" + name + " MODULE ${units})\n"
         "separate_arguments(flag_list UNIX_COMMAND \"${flags}\")\n"
         "target_compile_options(" + name + " PRIVATE ${flag_list})\n"
         "target_include_directories(" + name + " PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${includes})\n"
         "# The libraries after the objects (a link option would put them before, and the static\n"
         "# libgcc_eh would then resolve nothing: the module would miss _Unwind_Resume at load).\n"
         "target_link_options(" + name + " PRIVATE ${flag_list} -nodefaultlibs)  # atc's flags, as atc law build links\n"
         "target_link_libraries(" + name + " PRIVATE gcc_eh gcc c m)\n"
         "set_target_properties(" + name + " PROPERTIES PREFIX \"\" SUFFIX \".so\" CXX_VISIBILITY_PRESET hidden\n"
         "                      POSITION_INDEPENDENT_CODE ON LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR})\n";
}

int LawNew(const std::vector<std::string>& words) {
  po::options_description opts("atc law new options");
  opts.add_options()("help,h", "this help")("dir", po::value<std::string>(), "the directory to write (made if missing; required)")(
      "from", po::value<std::string>(), "the built-in law to start from (default slotine_li_known_kinematics)");
  const Args a = Parse(words, opts, true, false, "law new");
  if (a.has("help")) {
    std::cout << "usage: atc law new NAME --dir DIR [--from LAW]\n"
                 "writes DIR/NAME.h (the law, copied from LAW), DIR/NAME.ini (a short run) and DIR/CMakeLists.txt\n\n"
              << opts;
    return kExitOk;
  }
  if (a.positional.size() != 1) throw UsageError("atc law new: one NAME is required (atc law new NAME --dir DIR)");
  const std::string name = a.positional[0];
  if (!experiment::IsLawModuleName(name))
    throw UsageError("atc law new: NAME = '" + name + "': expected lower case letters, digits and '_', a letter first, at most 64");
  if (experiment::IsBuiltInLaw(name)) throw UsageError("atc law new: NAME = " + name + " is a built-in law; choose another name");
  if (!a.has("dir")) throw UsageError("atc law new: --dir DIR is required");
  const std::string from = a.has("from") ? a.str("from") : "slotine_li_known_kinematics";
  const LawBuildInfo info = ReadLawBuildInfo();
  const LawBuildInfo::Law* law = nullptr;
  std::string allowed;
  const auto& reg = experiment::Registry();
  for (size_t i = 0; i < reg.size() && i < info.laws.size(); ++i) {
    if (reg[i].name == from) law = &info.laws[i];
    allowed += (allowed.empty() ? "" : ", ") + reg[i].name;
  }
  if (law == nullptr) throw UsageError("atc law new: --from = '" + from + "': allowed: " + allowed);
  const std::string dir_arg = a.str("dir");
  std::error_code ec;
  if (!Exists(dir_arg) && !std::filesystem::create_directories(dir_arg, ec))
    throw UsageError("atc law new: --dir " + dir_arg + ": cannot be made (" + ec.message() + ")");
  const std::string dir = AbsoluteDir(dir_arg);
  for (const char* f : {".h", ".ini"})
    if (Exists(dir + "/" + name + f)) throw UsageError(dir + "/" + name + f + " exists; atc law new does not replace files");
  WriteNew(dir + "/" + name + ".h", MakeHeader(info, *law, from, name));
  WriteNew(dir + "/" + name + ".ini", MakeIni(name, dir));
  if (!Exists(dir + "/CMakeLists.txt")) WriteNew(dir + "/CMakeLists.txt", MakeCMake(name, info.path));
  std::cout << "wrote " << dir << "/" << name << ".h (from " << from << "), " << name << ".ini, CMakeLists.txt\n"
            << "next: atc law build " << dir << "\n";
  return kExitOk;
}

/// The NAME of DIR's law: its one NAME.h with a registration block.
std::string FindLawName(const std::string& dir) {
  std::vector<std::string> names;
  for (const std::string& f : ListDirectory(dir)) {
    if (f.size() < 3 || f.compare(f.size() - 2, 2, ".h") != 0) continue;
    const std::string n = f.substr(0, f.size() - 2);
    if (ReadText(dir + "/" + f).find("namespace atc_law_" + n + " {") != std::string::npos) names.push_back(n);
  }
  if (names.size() != 1)
    throw UsageError("atc law build " + dir + ": expected one law header NAME.h with a 'namespace atc_law_NAME' block, found " +
                     std::to_string(names.size()) + " (use --name)");
  return names[0];
}

/// Removes the files of `paths` (the build's objects and the module's temporary file).
void RemoveAll(const std::vector<std::string>& paths) {
  for (const std::string& p : paths) std::remove(p.c_str());
}

/// What atc sens and atc tune will find in the module just built: it is loaded as they load it
/// (a module that does not load is reported, not an error of the build: atc run says the same).
void ReportModel(const std::string& name, const std::string& so) {
  try {
    const experiment::ControllerType& entry = experiment::LoadLawFile(name, so);
    if (entry.sensitivity.make != nullptr) std::cout << "sensitivity model: yes (atc sens, atc tune)\n";
    else if (!entry.sensitivity.missing.empty()) std::cout << "sensitivity model: none: the law " << entry.sensitivity.missing << "\n";
    else std::cout << "sensitivity model: none (--no-sensitivities)\n";
  } catch (const experiment::ConfigError& e) {
    std::cout << "note: the module does not load: " << e.what() << "\n";
  }
}

int LawBuild(const std::vector<std::string>& words) {
  po::options_description opts("atc law build options");
  opts.add_options()("help,h", "this help")("name", po::value<std::string>(), "the law's NAME (default: DIR's one NAME.h)")(
      "no-sensitivities", "leave out the law's sensitivity model (atc sens and atc tune then refuse the law; half the CPU time)")(
      "quiet,q", "no timing line");
  const Args a = Parse(words, opts, true, false, "law build");
  if (a.has("help")) {
    std::cout << "usage: atc law build DIR [--name NAME] [--no-sensitivities]\ncompiles DIR/NAME.h into the law module DIR/NAME.so with "
                 "atc's own compiler and flags (atc-law-build.txt): the law's unit and its sensitivity model's, side by side\n\n"
              << opts;
    return kExitOk;
  }
  if (a.positional.size() != 1) throw UsageError("atc law build: one DIR is required");
  const std::string dir = AbsoluteDir(a.positional[0]);
  const std::string name = a.has("name") ? a.str("name") : FindLawName(dir);
  if (!experiment::IsLawModuleName(name) || experiment::IsBuiltInLaw(name))
    throw UsageError("atc law build: NAME = '" + name + "' is no law module name (or is a built-in law's)");
  if (!Exists(dir + "/" + name + ".h")) throw UsageError("atc law build: " + dir + "/" + name + ".h does not exist");
  const bool sensitivities = !a.has("no-sensitivities");
  const LawBuildInfo info = ReadLawBuildInfo();
  const std::string build = dir + "/build";
  if (!Exists(build) && ::mkdir(build.c_str(), 0777) != 0) throw UsageError("atc law build: cannot make " + build);
  const std::string tag = std::to_string(::getpid());
  struct Unit {
    std::string source, object, text;
  };
  std::vector<Unit> units{{build + "/" + name + "_module.cc", build + "/" + name + "_module.o-" + tag, ModuleUnit(name, info.cxx_flags)}};
  if (sensitivities)
    units.push_back({build + "/" + name + "_sensitivity.cc", build + "/" + name + "_sensitivity.o-" + tag, SensitivityUnit(name)});
  for (const Unit& u : units) {
    std::ofstream out(u.source);
    out << u.text;
    if (!out) throw UsageError("atc law build: cannot write " + u.source);
  }
  const std::string so = dir + "/" + name + ".so", tmp = so + ".tmp-" + tag;
  std::vector<std::string> scratch{tmp};
  for (const Unit& u : units) scratch.push_back(u.object);
  std::vector<std::string> flags = SplitWords(info.cxx_flags);
  // The units compile side by side. The first one's messages are the compiler's on ours; the
  // second's go to a file, shown only if the first compiled (an error in NAME.h is reported once).
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<int> pids;
  for (size_t i = 0; i < units.size(); ++i) {
    std::vector<std::string> argv{info.cxx};
    argv.insert(argv.end(), flags.begin(), flags.end());
    for (const char* f : {"-fPIC", "-fvisibility=hidden", "-c"}) argv.push_back(f);
    if (sensitivities && i == 0) argv.push_back("-DATC_LAW_SENSITIVITY");
    for (const std::string& inc : info.includes) argv.push_back("-I" + inc);
    argv.push_back("-I" + dir);
    argv.push_back(units[i].source);
    argv.push_back("-o");
    argv.push_back(units[i].object);
    try {
      pids.push_back(SpawnProgram(argv, i == 0 ? "" : units[i].source + ".log"));
    } catch (const UsageError&) {
      for (int pid : pids) WaitProgram(pid);
      RemoveAll(scratch);
      throw;
    }
  }
  std::vector<int> rcs;
  for (int pid : pids) rcs.push_back(WaitProgram(pid));
  auto fail = [&](const std::string& what, int rc) {
    RemoveAll(scratch);
    throw UsageError("atc law build: " + what + " (exit " + std::to_string(rc) + "; its messages are above); " + so + " is unchanged");
  };
  if (rcs[0] != 0) fail("the compiler failed on " + dir + "/" + name + ".h", rcs[0]);
  if (rcs.size() > 1 && rcs[1] != 0) {
    std::cerr << ReadText(units[1].source + ".log");
    fail("the compiler failed on " + name + "'s sensitivity model (" + units[1].source + "; --no-sensitivities leaves it out)", rcs[1]);
  }
  std::vector<std::string> link{info.cxx};
  link.insert(link.end(), flags.begin(), flags.end());
  for (const Unit& u : units) link.push_back(u.object);
  link.push_back("-o");
  link.push_back(tmp);
  for (const std::string& f : SplitWords(info.module_link_flags)) link.push_back(f);
  const int rc = WaitProgram(SpawnProgram(link, ""));
  if (rc != 0) fail("the link of " + tmp + " failed", rc);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (std::rename(tmp.c_str(), so.c_str()) != 0) {
    RemoveAll(scratch);
    throw UsageError("atc law build: cannot write " + so);
  }
  RemoveAll(scratch);
  if (a.has("quiet")) return kExitOk;
  std::cout << "built " << so << " in " << Fmt("%.1f", seconds) << " s (" << info.cxx << " " << info.cxx_flags
            << "); module hash " << experiment::LawModuleFileHash(so) << "\n";
  ReportModel(name, so);
  return kExitOk;
}

}  // namespace

int LawCommand(const std::vector<std::string>& args, const std::string& command_line) {
  return GuardBadInput([&]() -> int {
    const std::string sub = args.empty() ? "" : args.front();
    const std::vector<std::string> rest(args.begin() + (args.empty() ? 0 : 1), args.end());
    if (sub == "new") return LawNew(rest);
    if (sub == "build") return LawBuild(rest);
    if (sub == "check") return LawCheck(rest, command_line);
    if (sub == "--help" || sub == "-h" || sub == "help") {
      std::cout << "usage: atc law new NAME --dir DIR [--from LAW]   write a law of one's own (DIR/NAME.h)\n"
                   "       atc law build DIR                         compile it into DIR/NAME.so\n"
                   "       atc law check NAME [--law-path DIR]        the property suite on a built-in or module law\n"
                   "controller.type = NAME then finds DIR/NAME.so through controller.law_path or ATC_LAW_PATH.\n"
                   "docs/writing-a-law.md has the whole story.\n";
      return kExitOk;
    }
    throw UsageError("atc law: a subcommand is required: new, build or check (atc law --help)");
  });
}

// ---- law_support.h -----------------------------------------------------------------------------

void LoadLawOfFile(const io::FileMeta& meta, const std::string& file, bool allow_mismatch) {
  const io::Provenance& p = meta.provenance;
  if (p.law_module.empty()) return;  // a built-in law's file
  const std::string recorded = p.law_module + " (hash " + p.law_module_hash + ", " + p.law_module_path + ")";
  if (!experiment::IsLawModuleName(p.law_module))
    throw experiment::ConfigError("'" + file + "': attribute 'law_module' is not a law module name ([a-z][a-z0-9_]*, at most 64)");
  try {
    if (experiment::FindLoadedLaw(p.law_module) == nullptr) {
      const char* env = std::getenv("ATC_LAW_PATH");
      bool loaded = false;
      if (env != nullptr && *env != '\0') {
        try {
          experiment::LoadLaw(p.law_module, "");
          loaded = true;
        } catch (const experiment::ConfigError&) {
          // not on ATC_LAW_PATH: the recorded file, below
        }
      }
      if (!loaded) {
        const std::string hash = experiment::LawModuleFileHash(p.law_module_path);
        if (hash.empty())
          throw experiment::ConfigError("no " + p.law_module + ".so on ATC_LAW_PATH, and the recorded file cannot be read");
        if (hash != p.law_module_hash && !allow_mismatch)
          throw experiment::ConfigError("the recorded file now has hash " + hash +
                                        " (not loaded); rebuild the module the file was written with, or pass "
                                        "--allow-law-mismatch");
        experiment::LoadLawFile(p.law_module, p.law_module_path);
      }
    }
  } catch (const experiment::ConfigError& e) {
    throw experiment::ConfigError("'" + file + "' was written with the law module " + recorded + ", which cannot be loaded: " +
                                  e.what());
  }
  const experiment::LawModule* m = experiment::FindLawModule(p.law_module);
  if (m == nullptr)
    throw experiment::ConfigError("'" + file + "' was written with the law module " + recorded +
                                  "; this atc has a built-in law of that name");
  if (m->hash == p.law_module_hash) return;
  const std::string what = "'" + file + "' was written with the law module " + recorded + "; the module of that name found is " +
                           m->path + " with hash " + m->hash;
  if (!allow_mismatch) throw experiment::ConfigError(what + ": rebuild the module the file was written with, or pass --allow-law-mismatch");
  std::cerr << "atc: warning: " << what << " (--allow-law-mismatch: used anyway)\n";
}

std::string ModuleUnit(const std::string& name, const std::string& flags) {
  std::string quoted;
  for (char c : flags) quoted += c == '"' || c == '\\' ? std::string("\\") + c : std::string(1, c);
  return "// Generated by atc law build from " + name +
         ".h: the law module's first translation unit, its registration (experiment/law_module.h). Do not edit.\n"
         "#include \"" + name + ".h\"\n"
         "#include \"atc/experiment/law_module.h\"\n"
         "ATC_LAW_MODULE(atc_law_" + name + "::Law, &atc_law_" + name + "::ValidateLaw, \"" + quoted + "\");\n";
}

std::string SensitivityUnit(const std::string& name) {
  return "// Generated by atc law build from " + name +
         ".h: the law module's second translation unit, its sensitivity model (experiment/law_module.h). Do not edit.\n"
         "#pragma GCC diagnostic ignored \"-Wunused-function\"  // NAME.h's ValidateLaw is the first unit's\n"
         "#include \"" + name + ".h\"\n"
         "#include \"atc/experiment/law_sensitivity.h\"\n"
         "ATC_LAW_MODULE_SENSITIVITY(atc_law_" + name + "::Law);\n";
}

std::vector<std::string> SplitWords(const std::string& s) {
  std::vector<std::string> out;
  std::istringstream in(s);
  for (std::string w; in >> w;) out.push_back(w);
  return out;
}

std::vector<std::string> ListDirectory(const std::string& dir) {
  DIR* d = ::opendir(dir.c_str());
  if (d == nullptr) throw UsageError(dir + ": cannot be read");
  std::vector<std::string> out;
  while (const dirent* e = ::readdir(d)) out.push_back(e->d_name);
  ::closedir(d);
  std::sort(out.begin(), out.end());
  return out;
}

int SpawnProgram(const std::vector<std::string>& argv, const std::string& stderr_path) {
  std::vector<char*> c;
  for (const std::string& s : argv) c.push_back(const_cast<char*>(s.c_str()));
  c.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  ::posix_spawn_file_actions_init(&actions);
  if (!stderr_path.empty())
    ::posix_spawn_file_actions_addopen(&actions, 2, stderr_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  pid_t pid = 0;
  const int err = ::posix_spawnp(&pid, c[0], &actions, nullptr, c.data(), environ);
  ::posix_spawn_file_actions_destroy(&actions);
  if (err != 0) throw UsageError("cannot run " + argv[0] + " (atc-law-build.txt's cxx)");
  return pid;
}

int WaitProgram(int pid) {
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0)
    if (errno != EINTR) return 127;
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + (WIFSIGNALED(status) ? WTERMSIG(status) : 0);
}

LawBuildInfo ReadLawBuildInfo() {
  std::string path;
  if (const char* env = std::getenv("ATC_LAW_BUILD_INFO")) {
    path = env;
  } else {
    char exe[4096];
    const ssize_t n = ::readlink("/proc/self/exe", exe, sizeof(exe) - 1);
    if (n <= 0) throw UsageError("atc law: cannot find the atc executable's directory (/proc/self/exe)");
    std::string bin(exe, static_cast<size_t>(n));
    bin = bin.substr(0, bin.rfind('/'));
    path = bin.substr(0, bin.rfind('/')) + "/atc-law-build.txt";
    if (!Exists(path)) path = bin.substr(0, bin.rfind('/')) + "/share/atc/atc-law-build.txt";
  }
  std::ifstream in(path);
  if (!in)
    throw UsageError("atc law: no " + path + " (CMake writes atc-law-build.txt into atc's build tree, beside bin/; "
                     "ATC_LAW_BUILD_INFO names another)");
  LawBuildInfo info;
  info.path = path;
  for (std::string l; std::getline(in, l);) {
    if (l.empty() || l[0] == '#') continue;
    const size_t eq = l.find(" = ");
    if (eq == std::string::npos) continue;
    const std::string key = l.substr(0, eq), value = l.substr(eq + 3);
    if (key == "cxx") info.cxx = value;
    else if (key == "cxx_flags") info.cxx_flags = value;
    else if (key == "module_flags") {
      // -fPIC -fvisibility=hidden go on the compile; the rest are the link's.
      for (const std::string& w : SplitWords(value))
        if (w != "-fPIC" && w != "-fvisibility=hidden") info.module_link_flags += (info.module_link_flags.empty() ? "" : " ") + w;
    } else if (key == "include") info.includes.push_back(value);
    else if (key == "source_dir") info.source_dir = value;
    else if (key == "law") {
      const std::vector<std::string> w = SplitWords(value);
      if (w.size() == 3) info.laws.push_back({w[0], w[1], w[2]});
    }
  }
  if (info.cxx.empty() || info.includes.empty()) throw UsageError("atc law: " + path + " lacks cxx or include lines");
  return info;
}

}  // namespace atc::cli
