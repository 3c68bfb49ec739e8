#pragma once
// Reads tests/reliability/bad_inputs.tsv and runs its cases (see the header of that file).

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "fixtures.h"
#include "reliability_support.h"

namespace atc::reliability {

struct BadInputCase {
  std::string name, expect, ini, command, must;
  int line = 0;
};

/// \n \t \\ \xHH
inline std::string Unescape(const std::string& s) {
  std::string out;
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] != '\\' || i + 1 == s.size()) {
      out += s[i];
      continue;
    }
    const char c = s[++i];
    if (c == 'n')
      out += '\n';
    else if (c == 't')
      out += '\t';
    else if (c == 'r')
      out += '\r';
    else if (c == '\\')
      out += '\\';
    else if (c == 'x' && i + 2 < s.size()) {
      out += static_cast<char>(std::stoi(s.substr(i + 1, 2), nullptr, 16));
      i += 2;
    } else {
      out += '\\';
      out += c;
    }
  }
  return out;
}

inline std::vector<BadInputCase> ReadCatalogue(const std::string& path) {
  std::vector<BadInputCase> cases;
  std::ifstream in(path);
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (line.empty() || line[0] == '#') continue;
    std::vector<std::string> col;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, '\t');) col.push_back(c);
    while (col.size() < 5) col.push_back("");
    if (col.size() != 5) {
      ADD_FAILURE() << path << ":" << n << ": expected 5 tab-separated columns, got " << col.size();
      continue;
    }
    cases.push_back({col[0], col[1], Unescape(col[2]), col[3], col[4], n});
  }
  return cases;
}

inline std::string Expand(std::string s, const std::vector<std::pair<std::string, std::string>>& vars) {
  for (const auto& [key, value] : vars)
    for (size_t p; (p = s.find(key)) != std::string::npos;) s.replace(p, key.size(), value);
  return s;
}

struct CatalogueResult {
  int tried = 0, refused = 0, skipped = 0;
  std::vector<std::string> failures;  ///< one line per case that was not refused cleanly
};

/// Runs every case whose EXPECT is in `expects` and checks the bad-input contract on it.
inline CatalogueResult RunCatalogue(const std::set<std::string>& expects) {
  CatalogueResult result;
  const SharedFixtures& shared = SharedFixtures::Get();
  if (!shared.ok()) {
    result.failures.push_back("fixtures: " + shared.error());
    return result;
  }
  const auto shared_before = Snapshot(shared.dir());
  const std::vector<BadInputCase> cases = ReadCatalogue(kHere + "/bad_inputs.tsv");
  std::set<std::string> names;
  TempDir scratch("bad_log");
  for (const BadInputCase& c : cases) {
    if (!names.insert(c.name).second) result.failures.push_back(c.name + ": duplicated case name");
    if (!expects.count(c.expect) && !(c.expect == "nonroot" && expects.count("ok"))) continue;
    if (c.expect == "nonroot" && IsRoot()) {
      ++result.skipped;
      std::printf("[ skipped  ] %s (runs as root: permissions do not stop root)\n", c.name.c_str());
      continue;
    }
    ++result.tried;
    TempDir dir("bad");
    if (!dir.ok() || !scratch.ok()) {
      result.failures.push_back(c.name + ": mkdtemp failed");
      continue;
    }
    { std::ofstream(dir / "file") << "not a configuration and not an HDF5 file\n"; }
    ::mkdir((dir / "folder").c_str(), 0755);
    if (c.command.find("{unreadable}") != std::string::npos) {
      { std::ofstream(dir / "unreadable.ini") << "[robot]\nm1 = 1\n"; }
      ::chmod((dir / "unreadable.ini").c_str(), 0);
    }
    if (!c.ini.empty()) std::ofstream(dir / "config.ini", std::ios::binary) << c.ini;
    const std::vector<std::pair<std::string, std::string>> vars = {{"{dir}", dir.path()},
                                                                   {"{cfg}", dir / "config.ini"},
                                                                   {"{file}", dir / "file"},
                                                                   {"{folder}", dir / "folder"},
                                                                   {"{unreadable}", dir / "unreadable.ini"},
                                                                   {"{shared}", shared.dir()}};
    const std::string command = Expand(c.command, vars), must = Expand(c.must, vars);
    const auto before = Snapshot(dir.path());
    const Outcome r = Atc(command, scratch.path());
    const auto after = Snapshot(dir.path());

    std::string why = RefusalProblems(r);
    auto fail = [&](const std::string& w) { why += (why.empty() ? "" : "; ") + w; };
    if (r.err.find(must) == std::string::npos) fail("the error does not mention '" + must + "'");
    if (after != before) fail("files changed:" + Describe(before) + " ->" + Describe(after));
    if (Snapshot(shared.dir()) != shared_before) fail("the shared fixtures changed");
    if (why.empty()) {
      ++result.refused;
    } else {
      std::string err = r.err.substr(0, 300);
      for (char& ch : err)
        if (ch == '\n') ch = '|';
      result.failures.push_back(c.name + " (bad_inputs.tsv:" + std::to_string(c.line) + ", atc " + command +
                                "): " + why + "; stderr: " + err);
    }
  }
  return result;
}

}  // namespace atc::reliability
