#pragma once
/// @file
/// Layer 6 (experiment), internal: what the configuration's files share. config_values.cc parses
/// and formats values (and ShowValue for messages), config_keys.cc holds the key table and the
/// swept keys, ini.cc reads INI text and overrides, validation.cc checks a configuration's
/// physics and settings, factories.cc makes the solver's and the trajectory's objects from it.

#include <memory>
#include <set>
#include <string>
#include <vector>

#include "atc/experiment/config.h"

namespace atc::closed_loop {
class Model;
}

namespace atc::experiment::detail {

/// Validate(cfg), returning the model the validation made (MakeRunPlan's one MakeModel).
std::unique_ptr<closed_loop::Model> ValidateAndMakeModel(const Config& cfg);

/// The shortest of %.15g, %.16g, %.17g that reads back as the same double.
std::string FormatDouble(double v);
template <typename V> std::string FormatVector(const V& v) {
  std::string out;
  for (int i = 0; i < static_cast<int>(v.size()); ++i) {
    if (i) out += ' ';
    out += FormatDouble(v[i]);
  }
  return out;
}

/// Throws ConfigError "KEY = 'VALUE': WHY" (both shown with ShowValue).
[[noreturn]] void Fail(const std::string& key, const std::string& value, const std::string& why);
/// Parses one finite number; the whole token must be consumed.
double ParseNumber(const std::string& key, const std::string& value, const std::string& token);
/// Numbers separated by spaces, tabs or commas (none is an empty list).
std::vector<double> ParseList(const std::string& key, const std::string& value);
/// Exactly n numbers.
std::vector<double> ParseFixed(const std::string& key, const std::string& value, int n);
/// One number (for all n entries) or n.
std::vector<double> ParseScalarOrN(const std::string& key, const std::string& value, int n);
double ParseScalar(const std::string& key, const std::string& value);
long ParseInteger(const std::string& key, const std::string& value);
bool ParseBool(const std::string& key, const std::string& value);
/// Fail(key, value, why) unless ok.
void Require(bool ok, const std::string& key, const std::string& value, const std::string& why);

/// The key table's entry for `name`, or nullptr.
const KeySpec* FindKey(const std::string& name);
/// "robot" of "robot.m1".
std::string Section(const std::string& name);
/// The trajectory type that reads `name` ("circle" for trajectory.radius), or nullptr for
/// trajectory.type and the keys of other sections.
const char* TrajectoryKeyType(const std::string& name);
/// The trajectory types cfg's runs take: trajectory.type, and the words of a grid over it.
std::set<std::string> TrajectoryTypes(const Config& cfg);
/// Whether Validate refuses `key`, a key of a trajectory type cfg does not take: when it was
/// given (Config::explicit_keys); with a grid over trajectory.type, when its value is not the
/// default (the runs of such a grid are configurations of several types, and a /config of an
/// earlier release gave every key; docs/input-ranges.md).
bool OtherTrajectoryKeyRefused(const Config& cfg, const std::string& key);
/// Whether `name` is one of the projection's keys (left out of ToIni without a projection).
bool IsProjectionKey(const std::string& name);
/// `sweep.SECTION.KEY = SPEC`: a swept key. Returns false if name is not of that form.
bool ApplySweptKey(Config& cfg, const std::string& name, const std::string& value);
/// Throws ConfigError naming the unknown key and the keys of its section (or the sections).
[[noreturn]] void UnknownKey(const std::string& name, const std::string& origin);

}  // namespace atc::experiment::detail
