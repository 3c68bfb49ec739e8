#pragma once
// What both fuzz targets check once a configuration has been read: Validate decides (a
// ConfigError is a rejection, any other exception escapes and is a crash), then the round trip
// ToIni -> ApplyIni on the defaults -> ToIni must give the same text and the same verdict.

#include <cstdio>
#include <cstdlib>
#include <string>

#include "atc/experiment/config.h"

namespace atc::fuzz {

/// Returns the ConfigError message of Validate, or "" if the configuration is valid.
inline std::string Verdict(const experiment::Config& cfg) {
  try {
    experiment::Validate(cfg);
  } catch (const experiment::ConfigError& e) {
    return std::string("invalid: ") + e.what();
  }
  return "";
}

[[noreturn]] inline void Die(const char* what, const std::string& a, const std::string& b) {
  std::fprintf(stderr, "\n==== %s\n---- first:\n%s\n---- second:\n%s\n====\n", what, a.c_str(), b.c_str());
  std::fflush(stderr);
  std::abort();
}

inline void CheckRoundTrip(const experiment::Config& cfg) {
  const std::string verdict = Verdict(cfg);
  const std::string ini = experiment::ToIni(cfg);
  experiment::Config again;
  // controller.law_path is where a module is, not what was run: ToIni leaves it out by design
  // (replaying finds the module through --law-path or ATC_LAW_PATH), so the replay is given the
  // same place to look. Without it the verdict on a module law names another search path.
  again.controller.law_path = cfg.controller.law_path;
  try {
    experiment::ApplyIni(again, ini, "round trip");
  } catch (const experiment::ConfigError& e) {
    Die("ToIni output is refused by ApplyIni", ini, e.what());
  }
  const std::string ini2 = experiment::ToIni(again);
  if (ini2 != ini) Die("ToIni -> ApplyIni -> ToIni changed the text", ini, ini2);
  const std::string verdict2 = Verdict(again);
  if (verdict2 != verdict) Die("Validate changed its verdict after the round trip", verdict, verdict2);
}

}  // namespace atc::fuzz
