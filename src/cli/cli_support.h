#pragma once
/// @file
/// Internal to layer 9 (cli): what the commands share. Parsing words into options and
/// overrides (arguments.cc), the one input guard that turns bad input into exit 2, the count
/// parser, and the summaries printed on stdout (summaries.cc). Each command is a file of its own:
/// run_command.cc, sweep_command.cc, merge_command.cc, analyze_command.cc.

#include <functional>
#include <ostream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <boost/program_options.hpp>

#include "atc/analysis/verification.h"
#include "atc/closed_loop/model.h"
#include "atc/experiment/config.h"
#include "atc/experiment/run_result.h"
#include "commands.h"

namespace atc::cli {
namespace po = boost::program_options;

/// Bad input on the command line: exit code 2.
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

/// Words of a command line: its registered options, and `--section.key=value` overrides.
struct Args {
  po::variables_map values;
  std::vector<std::string> positional;
  std::vector<std::pair<std::string, std::string>> overrides;
  bool has(const char* name) const { return values.count(name) > 0; }
  std::string str(const char* name) const { return has(name) ? values[name].as<std::string>() : std::string(); }
};

/// Parses a command's words: registered options, positional words (if the command takes them)
/// and `--section.key=value` overrides (if it takes them). UsageError on anything else.
Args Parse(const std::vector<std::string>& words, const po::options_description& opts, bool takes_positional,
           bool takes_overrides, const std::string& command);

/// The options of each command, as its --help lists them.
po::options_description CommandOptions(const std::string& command);

/// Runs a command's input checks: every kind of bad input (command line, configuration, files)
/// gives one line on stderr and exit code 2; a failed write of the output (io::WriteError), 1.
/// Returns body()'s code otherwise.
int GuardBadInput(const std::function<int()>& body);
inline constexpr int kContinue = -1;  ///< GuardBadInput's body: the input is fine, go on

/// The ranges of the count options (one place; the messages quote them).
inline constexpr long kMaxThreads = 1024;
using experiment::kMaxRuns;                             ///< sweep.runs' own limit (experiment/config.h)
inline constexpr long kMaxSeed = 9000000000000000L;    ///< sweep.seed's own limit (config.cc)
inline constexpr long kMaxShards = kMaxRuns;           ///< no more shards than a sweep can have runs

/// Parses a count: decimal digits only (no sign, space, exponent or fraction), in [min, max],
/// parsed once into the type the caller keeps it in, so that no value wraps through a
/// narrower type (4294967296 threads used to become 0). The error names the option and range.
template <typename T>
T ParseCount(const std::string& option, const std::string& text, T min, T max) {
  unsigned long long v = 0;
  bool ok = !text.empty() && text.size() <= 19;
  for (char ch : text) {
    if (ch < '0' || ch > '9') ok = false;
    else v = v * 10 + static_cast<unsigned>(ch - '0');
  }
  if (!ok || v < static_cast<unsigned long long>(min) || v > static_cast<unsigned long long>(max))
    throw UsageError("--" + option + " = '" + text + "': expected an integer in [" + std::to_string(min) + ", " +
                     std::to_string(max) + "]");
  return static_cast<T>(v);
}

/// --fail-on none|failed|checks (run, sweep, analyze): which outcomes of the runs make the exit
/// code non-zero. `failed` (the default): 3 a run failed, 4 a run failed a Lyapunov check, 5 a run
/// was not judged (commands.h); `checks`: only 4; `none`: none of them (a study that records
/// failed runs as results). Bad input (2) and other errors (1) are never masked.
enum class FailOn { kFailed, kChecks, kNone };
/// The --fail-on of a command line (UsageError naming the allowed values).
FailOn ParseFailOn(const Args& a);
/// code as --fail-on makes it.
int ApplyFailOn(int code, FailOn mode);

/// The configuration a command line describes: --config file, then overrides, then flags.
experiment::Config LoadConfig(const Args& a);

/// "N samples" (the output grid of one run).
std::string SamplesText(const experiment::Config& cfg);
/// snprintf of one number.
std::string Fmt(const char* f, double v);
/// The summary of `atc run` on stdout, with the run's verdict.
void PrintSummary(std::ostream& os, const experiment::Config& cfg, const closed_loop::Model& model,
                  const experiment::RunResult& r, const analysis::Verdict& verdict, const std::string& output);
/// The exit code of one run by its status and verdict (commands.h).
int RunExitCode(const experiment::RunSummary& summary, const analysis::Verdict& verdict);
/// " V' > 0 at 7.7 % of the samples, largest rise of V 1.1e-04 V(0), ultimate bound 24 px": the
/// robustness figures that stand in a not-judged run's verdict, from a run's figures and their
/// names ("" if the run has none of them).
std::string RobustnessText(const std::vector<std::string>& names, const std::vector<double>& values);
/// The p-quantile (linear interpolation; NaN for no values).
double Quantile(std::vector<double> v, double p);
/// One line "NAME median M  p95 P  max X UNIT".
void PrintQuantiles(std::ostream& os, const char* name, const std::vector<double>& v, const char* unit);

/// What a finished sweep file says: failed runs, runs that failed a Lyapunov check, runs whose
/// verdict is not judged.
struct SweepOutcome {
  long failures = 0;
  long check_failures = 0;
  long not_judged = 0;
  int exit_code() const {
    return check_failures > 0 ? kExitCheckFailed : failures > 0 ? kExitRunFailed : not_judged > 0 ? kExitNotJudged : kExitOk;
  }
};

/// Prints the sweep summary from a finished file's /runs table.
SweepOutcome PrintSweepSummary(std::ostream& os, const std::string& path);

}  // namespace atc::cli
