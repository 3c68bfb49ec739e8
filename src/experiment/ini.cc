// INI text and command-line overrides onto a Config.
#include "atc/experiment/config.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <set>

#include "config_internal.h"

namespace atc::experiment {
using namespace detail;
namespace {

struct IniEntry {
  std::string key;  ///< SECTION.KEY (the key alone before any [section])
  std::string value;
};

/// Trims the whitespace Boost's config-file reader trimmed (" \t\r\n").
std::string TrimWs(const std::string& s) {
  const size_t b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return "";
  return s.substr(b, s.find_last_not_of(" \t\r\n") - b + 1);
}

/// A line as an error message may quote it: at most 60 bytes, control bytes shown as '?'.
std::string Quote(const std::string& line) { return ShowValue(line); }

/// The INI grammar (the one Boost.Program_options' parse_config_file reads): per line, '#'
/// starts a comment, blank lines are skipped, `[section]` prefixes the keys below it, and
/// `key = value` is split at the first '='. Our own reader, because Boost 1.74's error message
/// for an invalid line loops forever when the line contains the text "%invalid_line%" (found by
/// fuzz/config_fuzzer) and its reader reads before the string on "[]".
std::vector<IniEntry> ReadIni(const std::string& text, const std::string& origin) {
  std::vector<IniEntry> out;
  std::string prefix;
  // A UTF-8 byte order mark at the start (Windows editors write one) is not part of line 1.
  size_t start = text.compare(0, 3, "\xEF\xBB\xBF") == 0 ? 3 : 0;
  for (int line_no = 1; start < text.size(); ++line_no) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    std::string line = text.substr(start, end - start);
    start = end + 1;
    line = TrimWs(line.substr(0, line.find('#')));
    if (line.empty()) continue;
    const std::string where = origin + ":" + std::to_string(line_no) + ": ";
    if (line.front() == '[' && line.back() == ']') {
      prefix = TrimWs(line.substr(1, line.size() - 2));
      if (prefix.empty()) throw ConfigError(where + "empty section name '" + Quote(line) + "'");
      if (prefix.back() != '.') prefix += '.';
      continue;
    }
    const size_t eq = line.find('=');
    if (eq == std::string::npos)
      throw ConfigError(where + "invalid line '" + Quote(line) +
                        "' (expected 'key = value', '[section]', a '#' comment or a blank line)");
    const std::string key = TrimWs(line.substr(0, eq));
    if (key.empty()) throw ConfigError(where + "no key before '=' in '" + Quote(line) + "'");
    out.push_back({prefix + key, TrimWs(line.substr(eq + 1))});
  }
  return out;
}

/// Whether a key, once given, is recorded in Config::explicit_keys (Validate refuses one that
/// the law or the trajectory type does not read).
bool Tracked(const std::string& key) {
  return Section(key) == "controller" || TrajectoryKeyType(key) != nullptr;
}

}  // namespace

void ApplyIni(Config& cfg, const std::string& ini_text, const std::string& origin) {
  std::set<std::string> seen;
  const std::vector<IniEntry> entries = ReadIni(ini_text, origin);
  // The legacy rule (docs/input-ranges.md): ToIni wrote every trajectory key, whatever the type,
  // until keys of other types were refused. A text with all five of them (center, radius,
  // omega, point, offset) is such a resolved configuration, a /config of an earlier file: the
  // keys of the types it does not take were atc's, not the user's, and are read but not marked.
  size_t complete = 0;
  for (const IniEntry& e : entries)
    for (const char* key : {"trajectory.center", "trajectory.radius", "trajectory.omega", "trajectory.point", "trajectory.offset"})
      complete += e.key == key;
  for (const IniEntry& e : entries) {
    if (!seen.insert(e.key).second) throw ConfigError(origin + ": key '" + e.key + "' is given more than once");
    if (e.value.empty()) throw ConfigError(origin + ": " + e.key + " has an empty value");
    if (ApplySweptKey(cfg, e.key, e.value)) continue;
    const KeySpec* k = FindKey(e.key);
    if (k == nullptr) UnknownKey(e.key, origin);
    k->set(cfg, e.key, e.value);
    if (Tracked(e.key)) cfg.explicit_keys.insert(e.key);
  }
  if (complete == 5) ForgetOtherTrajectoryKeys(cfg);
}

void ApplyIniFile(Config& cfg, const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) throw ConfigError("--config: cannot read '" + path + "' (" + std::strerror(errno) + ")");
  if (!S_ISREG(st.st_mode)) throw ConfigError("--config: '" + path + "' is not a regular file");
  if (st.st_size > (1 << 24)) throw ConfigError("--config: '" + path + "' is larger than 16 MiB; not a configuration");
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw ConfigError("--config: cannot read '" + path + "' (" + std::strerror(errno) + ")");
  std::string text;
  char buf[65536];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof(buf));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int err = errno;
      ::close(fd);
      throw ConfigError("--config: cannot read '" + path + "' (" + std::strerror(err) + ")");
    }
    if (n == 0) break;
    text.append(buf, static_cast<size_t>(n));
  }
  ::close(fd);
  ApplyIni(cfg, text, path);
}

void ApplyOverrides(Config& cfg, const std::vector<std::pair<std::string, std::string>>& kv) {
  std::set<std::string> seen;
  for (const auto& [key, value] : kv) {
    // Blank counts as empty, as in an INI file, whose values are trimmed (a blank list given for
    // another trajectory type was refused here but left out of ToIni's text, which was then
    // accepted: overrides_fuzzer, input 'trajectory.u_sines=   ').
    if (value.find_first_not_of(" \t\r\n\f\v") == std::string::npos)
      throw ConfigError("--" + ShowValue(key) + " has an empty value");
    // As in an INI file: a key given twice is refused, not silently the last value.
    if (!seen.insert(key).second) throw ConfigError("--" + ShowValue(key) + " is given more than once on the command line");
    if (ApplySweptKey(cfg, key, value)) continue;
    const KeySpec* k = FindKey(key);
    if (k == nullptr) UnknownKey(key, "command line");
    k->set(cfg, key, value);
    if (Tracked(key)) cfg.explicit_keys.insert(key);
  }
}

}  // namespace atc::experiment
