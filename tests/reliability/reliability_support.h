#pragma once
// Helpers shared by the reliability tests: running the `atc` binary through the shell with a
// wall-clock limit, temporary folders, folder snapshots and file checksums.

#include <dirent.h>
#include <ftw.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "../scratch_dir.h"

namespace atc::reliability {

using atc::testing::RemoveTree;
using atc::testing::Slurp;
using atc::testing::TempDir;

inline const std::string kAtc = ATC_BINARY;
inline const std::string kPython = ATC_PYTHON;
inline const std::string kSourceDir = ATC_SOURCE_DIR;
inline const std::string kHere = std::string(ATC_SOURCE_DIR) + "/tests/reliability";

struct Outcome {
  int exit_code = -1;  ///< the exit status, or 128 + signal number if killed
  std::string out, err;
  bool crashed() const { return exit_code >= 128; }
};

inline bool Exists(const std::string& path) {
  struct stat st {};
  return lstat(path.c_str(), &st) == 0;
}

/// Quotes a word for /bin/sh.
inline std::string Q(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

/// Exit status of std::system, with signals mapped to 128 + signal as the shell does.
inline int ExitCode(int status) {
  if (status == -1) return -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

/// Runs a shell command with stdout and stderr captured into `scratch` (a folder that is not
/// the one under test), stdin from /dev/null.
inline Outcome Shell(const std::string& cmd, const std::string& scratch) {
  const std::string o = scratch + "/.stdout", e = scratch + "/.stderr";
  const int status = std::system((cmd + " >" + Q(o) + " 2>" + Q(e) + " </dev/null").c_str());
  Outcome r{ExitCode(status), Slurp(o), Slurp(e)};
  ::unlink(o.c_str());
  ::unlink(e.c_str());
  return r;
}

/// `timeout 60 atc ARGS` (ARGS is a shell fragment). timeout's own 124/137 show a hang.
inline Outcome Atc(const std::string& args, const std::string& scratch, const std::string& env = "") {
  return Shell(env + (env.empty() ? "" : " ") + "timeout -k 5 60 " + Q(kAtc) + " " + args, scratch);
}

/// Every entry under `dir` (recursively, relative paths, folders end with '/'), with the size
/// of each regular file: what a command left behind.
inline std::map<std::string, long long> Snapshot(const std::string& dir, const std::string& prefix = "") {
  std::map<std::string, long long> out;
  DIR* d = opendir((dir + (prefix.empty() ? "" : "/" + prefix)).c_str());
  if (!d) return out;
  while (dirent* e = readdir(d)) {
    const std::string n = e->d_name;
    if (n == "." || n == ".." || n == ".stdout" || n == ".stderr") continue;
    const std::string rel = prefix.empty() ? n : prefix + "/" + n;
    struct stat st {};
    if (lstat((dir + "/" + rel).c_str(), &st) != 0) continue;
    if (S_ISDIR(st.st_mode)) {
      out[rel + "/"] = 0;
      for (const auto& kv : Snapshot(dir, rel)) out.insert(kv);
    } else {
      out[rel] = S_ISREG(st.st_mode) ? static_cast<long long>(st.st_size) : -1;
    }
  }
  closedir(d);
  return out;
}

inline std::string Describe(const std::map<std::string, long long>& s) {
  std::string out;
  for (const auto& [name, size] : s) out += " " + name + "(" + std::to_string(size) + ")";
  return out.empty() ? " (empty)" : out;
}

/// 64-bit FNV-1a of a file's bytes (and its size): enough to see that a file did not change.
inline std::string Checksum(const std::string& path) {
  const std::string data = Slurp(path);
  uint64_t h = 1469598103934665603ULL;
  for (unsigned char c : data) {
    h ^= c;
    h *= 1099511628211ULL;
  }
  return std::to_string(data.size()) + ":" + std::to_string(h);
}

inline long Count(const std::string& s, char c) {
  return static_cast<long>(std::count(s.begin(), s.end(), c));
}

inline bool IsRoot() { return geteuid() == 0; }

/// Why `r` is not a clean refusal of bad input (exit 2, no crash, exactly one line on stderr
/// starting "atc: error: "); "" if it is one. Reasons are joined with "; ".
inline std::string RefusalProblems(const Outcome& r) {
  std::string why;
  auto fail = [&](const std::string& w) { why += (why.empty() ? "" : "; ") + w; };
  if (r.crashed())
    fail("crashed or hung (exit " + std::to_string(r.exit_code) + ")");
  else if (r.exit_code != 2)
    fail("exit " + std::to_string(r.exit_code) + " instead of 2");
  if (Count(r.err, '\n') != 1) fail(std::to_string(Count(r.err, '\n')) + " lines on stderr instead of 1");
  if (r.err.rfind("atc: error: ", 0) != 0) fail("stderr does not start with 'atc: error: '");
  return why;
}

}  // namespace atc::reliability
