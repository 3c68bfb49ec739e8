// Law modules (experiment/law_modules.h): found on controller.law_path and ATC_LAW_PATH, checked
// against atc's ABI before any of their C++ runs, registered with the module's own RegisterLaw.
#include "atc/experiment/law_modules.h"

#include <dlfcn.h>
#include <limits.h>
#include <stdlib.h>
#include <sys/stat.h>

#include <cstdio>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <memory>
#include <mutex>

#include "atc/experiment/law_abi.h"

namespace atc::experiment {
namespace {

struct Loaded {
  ControllerType entry;
  LawModule module;
  void* handle = nullptr;
};

std::mutex& Mutex() {
  static std::mutex m;
  return m;
}
std::vector<std::unique_ptr<Loaded>>& Table() {
  static std::vector<std::unique_ptr<Loaded>> t;
  return t;
}

const Loaded* FindUnlocked(const std::string& name) {
  for (const auto& l : Table())
    if (l->entry.name == name) return l.get();
  return nullptr;
}

std::vector<std::string> SplitPath(const std::string& path) {
  std::vector<std::string> out;
  size_t at = 0;
  while (at <= path.size()) {
    const size_t end = path.find(':', at);
    const std::string dir = path.substr(at, end == std::string::npos ? std::string::npos : end - at);
    if (!dir.empty()) out.push_back(dir);
    if (end == std::string::npos) break;
    at = end + 1;
  }
  return out;
}

bool IsFile(const std::string& p) {
  struct stat st;
  return ::stat(p.c_str(), &st) == 0 && S_ISREG(st.st_mode);
}

std::string RealPath(const std::string& p) {
  char buf[PATH_MAX];
  return ::realpath(p.c_str(), buf) != nullptr ? std::string(buf) : p;
}

[[noreturn]] void Refuse(const std::string& name, const std::string& path, const std::string& why) {
  throw ConfigError("controller.type = " + name + ": the law module " + path + " " + why);
}

/// A string of the module's info, read with a length bound (a forged module's pointer may point
/// anywhere in its own image; it is never written through).
std::string Field(const char* s) {
  if (s == nullptr) return "(null)";
  std::string out;
  for (int i = 0; i < 4096 && s[i] != '\0'; ++i) out += s[i];
  return out;
}

}  // namespace

const LawAbi& ThisAbi() {
  static const LawAbi abi{ATC_LAW_ABI_HASH, ATC_LAW_VERSION, ATC_LAW_COMPILER, ATC_LAW_CXX_FLAGS, ATC_LAW_FEATURES};
  return abi;
}

bool IsLawModuleName(const std::string& name) {
  if (name.empty() || name.size() > 64 || !(name[0] >= 'a' && name[0] <= 'z')) return false;
  for (char c : name)
    if (!((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_')) return false;
  return true;
}

std::string LawModuleFileHash(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return "";
  unsigned long long h = 1469598103934665603ULL;
  char buf[65536];
  while (in) {
    in.read(buf, sizeof(buf));
    for (std::streamsize i = 0; i < in.gcount(); ++i) {
      h ^= static_cast<unsigned char>(buf[i]);
      h *= 1099511628211ULL;
    }
  }
  char out[20];
  std::snprintf(out, sizeof(out), "%016llx", h);
  return out;
}

const ControllerType* FindLoadedLaw(const std::string& name) {
  std::lock_guard<std::mutex> lock(Mutex());
  const Loaded* l = FindUnlocked(name);
  return l != nullptr ? &l->entry : nullptr;
}

const LawModule* FindLawModule(const std::string& name) {
  std::lock_guard<std::mutex> lock(Mutex());
  const Loaded* l = FindUnlocked(name);
  return l != nullptr ? &l->module : nullptr;
}

const ControllerType& LoadLaw(const std::string& name, const std::string& law_path) {
  if (const ControllerType* t = FindLoadedLaw(name)) return *t;
  const char* env = std::getenv("ATC_LAW_PATH");
  std::vector<std::string> dirs = SplitPath(law_path);
  for (const std::string& d : SplitPath(env != nullptr ? env : "")) dirs.push_back(d);
  std::vector<std::string> found;
  for (const std::string& d : dirs) {
    const std::string p = d + "/" + name + ".so";
    if (!IsFile(p)) continue;
    const std::string real = RealPath(p);
    bool seen = false;
    for (const std::string& f : found) seen = seen || f == real;
    if (!seen) found.push_back(real);
  }
  if (found.size() > 1)
    throw ConfigError("controller.type = " + name + ": two law modules of that name, " + found[0] + " and " + found[1] +
                      " (controller.law_path, then ATC_LAW_PATH); remove one or narrow the path");
  if (found.empty()) {
    std::string allowed;
    for (const ControllerType& t : Registry()) allowed += (allowed.empty() ? "" : ", ") + t.name;
    std::string where = law_path.empty() ? "controller.law_path is not given" : "controller.law_path = '" + law_path + "'";
    where += env != nullptr ? ", ATC_LAW_PATH = '" + std::string(env) + "'" : ", ATC_LAW_PATH is not set";
    throw ConfigError("controller.type = '" + name + "': unknown controller type (allowed: " + allowed +
                      (IsLawModuleName(name) ? "; or a law module NAME.so: no " + name + ".so was found, " + where : "") +
                      ")");
  }
  return LoadLawFile(name, found[0]);
}

const ControllerType& LoadLawFile(const std::string& name, const std::string& path) {
  std::lock_guard<std::mutex> lock(Mutex());
  if (const Loaded* l = FindUnlocked(name)) {
    if (l->module.path != RealPath(path))
      throw ConfigError("controller.type = " + name + ": two law modules of that name, " + l->module.path + " (loaded) and " +
                        RealPath(path));
    return l->entry;
  }
  for (const ControllerType& t : Registry())
    if (t.name == name) Refuse(name, path, "has the name of a built-in law; give the module another name");
  if (!IsLawModuleName(name)) Refuse(name, path, "has no valid law name (lower case letters, digits, '_', a letter first)");
  const std::string real = RealPath(path);
  const std::string hash = LawModuleFileHash(real);
  if (hash.empty()) Refuse(name, real, "cannot be read");
  dlerror();
  void* handle = ::dlopen(real.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (handle == nullptr) {
    const char* e = dlerror();
    const std::string why = e != nullptr ? e : "unknown error";
    if (why.find("undefined symbol") != std::string::npos)
      Refuse(name, real, "needs a symbol this atc does not have (built against another atc?): " + why);
    Refuse(name, real, "cannot be loaded: " + why);
  }
  // From here on a refusal unloads it again (nothing of it has run but its static constructors).
  auto refuse = [&](const std::string& why) {
    ::dlclose(handle);
    Refuse(name, real, why);
  };
  const auto* info = static_cast<const AtcLawModuleInfo*>(::dlsym(handle, "atc_law_module_info"));
  if (info == nullptr) refuse("has no symbol atc_law_module_info: it is no atc law module (made by atc law build)");
  if (info->magic != ATC_LAW_INFO_MAGIC || info->info_version != ATC_LAW_INFO_VERSION)
    refuse("describes itself in another layout (info version " + std::to_string(info->info_version) + ", this atc reads " +
           std::to_string(ATC_LAW_INFO_VERSION) + "): rebuild it with this atc's atc law build");
  const LawAbi& abi = ThisAbi();
  auto differs = [&](const char* what, const std::string& theirs, const std::string& ours) {
    if (theirs != ours) refuse("was built " + std::string(what) + " '" + theirs + "', this atc '" + ours + "': rebuild it with this atc's atc law build");
  };
  differs("against atc", Field(info->version), abi.version);
  differs("by the compiler", Field(info->compiler), abi.compiler);
  differs("with the flags", Field(info->flags), abi.flags);
  differs("with the features", Field(info->features), abi.features);
  differs("with the ABI hash", Field(info->abi_hash), abi.hash);
  if (Field(info->type) != name)
    refuse("registers controller.type = " + Field(info->type) + ", not " + name + " (its file must be named " + Field(info->type) + ".so)");
  auto loaded = std::make_unique<Loaded>();
  char error[1024] = "";
  if (info->register_law(&loaded->entry, error, sizeof(error)) != 0) refuse(std::string("threw while it was registered: ") + error);
  try {
    CheckControllerType(loaded->entry);
  } catch (const std::exception& e) {
    refuse(std::string("declares what atc lacks: ") + e.what());
  }
  // Its law made once from the default configuration: a law whose constructor throws is refused
  // here rather than in every run. (A law the default gains do not suit is not made.)
  Config probe;
  probe.controller.type = name;
  bool valid = true;
  try {
    loaded->entry.validate(probe);
  } catch (const std::exception&) {
    valid = false;
  }
  if (valid) {
    try {
      (void)loaded->entry.make(probe);
    } catch (const std::exception& e) {
      refuse(std::string("threw when its law was made from the default configuration: ") + e.what());
    } catch (...) {
      refuse("threw (no std::exception) when its law was made from the default configuration");
    }
  }
  loaded->module = {name, real, hash};
  loaded->handle = handle;
  Table().push_back(std::move(loaded));
  return Table().back()->entry;
}

}  // namespace atc::experiment
