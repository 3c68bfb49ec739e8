#pragma once
/// @file
/// Layer 9 (cli): the `atc` commands. Each returns the process exit code, the same for all:
///   0 success, 1 any other error, 2 bad input (nothing written), 3 some run failed (the file is
///   complete and says why), 4 a run failed a Lyapunov check (analyze, and run/sweep, which verify
///   every run; 4 wins over 3), 5 no run failed a check but some run was not judged (outside the
///   theory, or a check judged nothing: analysis/verification.h; 4 and 3 win over 5).

#include <string>
#include <utility>
#include <vector>

namespace atc::cli {

inline constexpr int kExitOk = 0;
inline constexpr int kExitError = 1;
inline constexpr int kExitBadInput = 2;
inline constexpr int kExitRunFailed = 3;
inline constexpr int kExitCheckFailed = 4;
inline constexpr int kExitNotJudged = 5;

/// `atc run`: args are the words after "run"; command_line is the whole invocation.
int RunCommand(const std::vector<std::string>& args, const std::string& command_line);
/// `atc sweep`: Monte Carlo over the [sweep] section, threads and/or MPI ranks, resumable.
int SweepCommand(const std::vector<std::string>& args, const std::string& command_line);
/// `atc merge OUT.h5 SHARD.h5...`: joins the shards of one sweep.
int MergeCommand(const std::vector<std::string>& args, const std::string& command_line);
/// `atc sens`: a run's costs and their gradients with respect to declared parameters.
int SensCommand(const std::vector<std::string>& args, const std::string& command_line);
/// `atc tune`: robust, certificate-aware gain tuning over a sweep's draws (experiment/tune.h).
int TuneCommand(const std::vector<std::string>& args, const std::string& command_line);
/// `atc analyze FILE.h5`: verifies the Lyapunov argument run by run from the stored states.
int AnalyzeCommand(const std::vector<std::string>& args, const std::string& command_line);
/// `atc law new | build | check`: a control law of one's own as a module (docs/writing-a-law.md).
int LawCommand(const std::vector<std::string>& args, const std::string& command_line);
/// The list of every configuration key with default and unit.
std::string KeysHelp();
/// The same as Markdown: docs/configuration.md (`atc run --help-markdown`).
std::string KeysMarkdown();
/// What a command's words parse to, without running the command (fuzz/args_fuzzer).
struct ParsedArguments {
  std::string error;  ///< the one-line refusal, or "" if the words are accepted
  std::vector<std::pair<std::string, std::string>> options;  ///< registered options (a flag's value is "")
  std::vector<std::string> positional;
  std::vector<std::pair<std::string, std::string>> overrides;  ///< --section.key=value, in order
};
/// Parses `words` as `atc COMMAND WORDS...` does (command: run, sweep, merge or analyze).
ParsedArguments ParseArguments(const std::string& command, const std::vector<std::string>& words);

/// msg with its control bytes written out (\n, \r, \t, \xHH), so that an error that quotes
/// the user's input (a value or a file name with a newline in it) stays one line.
std::string OneLine(const std::string& msg);

}  // namespace atc::cli
