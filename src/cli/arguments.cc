// The command line: words to options and overrides (Boost.Program_options), the input guard, --help texts.
#include "cli_support.h"


#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <iostream>
#include <map>
#include <fstream>
#include <functional>
#include <mutex>
#include <set>
#include <sstream>
#include <system_error>
#include <thread>
#include <utility>
#include <vector>

#include <boost/program_options.hpp>

#include "atc/analysis/verification.h"
#include "atc/experiment/config.h"
#include "atc/experiment/simulation.h"
#include "atc/experiment/sweep.h"
#include "atc/io/hdf5_file.h"
#include "atc/io/sweep_store.h"
#include "atc/experiment/memory.h"
#include "atc/experiment/registry.h"
#include "analyze_report.h"
#include "mpi_support.h"


namespace atc::cli {

namespace {

/// Joins `--section.key VALUE` into `--section.key=VALUE`: Boost does not give values to
/// options it does not know, and configuration keys are not registered as options. Words after
/// a bare "--" (the end of options: they are positional) are left alone.
std::vector<std::string> JoinOverrideValues(const std::vector<std::string>& args) {
  std::vector<std::string> out;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--") {
      out.insert(out.end(), args.begin() + static_cast<std::ptrdiff_t>(i), args.end());
      break;
    }
    const bool is_key = a.rfind("--", 0) == 0 && a.find('.') != std::string::npos && a.find('=') == std::string::npos;
    if (is_key && i + 1 < args.size() && args[i + 1].rfind("--", 0) != 0) {
      out.push_back(a + "=" + args[i + 1]);
      ++i;
    } else {
      out.push_back(a);
    }
  }
  return out;
}

/// Boost.Program_options 1.74 builds an error message by replacing placeholders such as
/// %canonical_option% until none is left; when the user's word holds the placeholder itself
/// (`atc run --%canonical_option%=`) that never ends. So Boost never sees a '%': EncodePercent
/// writes '%' as "\x1fp" and '\x1f' as "\x1fu" (reversible, and neither contains '-' or '=',
/// so Boost splits the words as before), and DecodePercent restores every string Boost returns.
std::string EncodePercent(const std::string& w) {
  std::string out;
  for (char ch : w) {
    if (ch == '%') out += "\x1fp";
    else if (ch == '\x1f') out += "\x1fu";
    else out += ch;
  }
  return out;
}

std::string DecodePercent(const std::string& w) {
  std::string out;
  for (size_t i = 0; i < w.size(); ++i) {
    if (w[i] == '\x1f' && i + 1 < w.size() && (w[i + 1] == 'p' || w[i + 1] == 'u')) {
      out += w[i + 1] == 'p' ? '%' : '\x1f';
      ++i;
    } else {
      out += w[i];
    }
  }
  return out;
}

/// Options that set a configuration key (sweep's --runs and --seed, --allow-unstable-gains).
constexpr std::pair<const char*, const char*> kOptionKeys[] = {
    {"runs", "sweep.runs"}, {"seed", "sweep.seed"}, {"allow-unstable-gains", "controller.allow_unstable_gains"}};

void AddConfigOptions(po::options_description& o) {
  o.add_options()("config", po::value<std::string>(), "INI configuration file (default: the paper's tracking run)")
      ("allow-unstable-gains", "run even if the gains violate (26); the summary and the file say so");
}

}  // namespace

Args Parse(const std::vector<std::string>& words, const po::options_description& opts, bool takes_positional,
           bool takes_overrides, const std::string& command) {
  Args a;
  po::parsed_options parsed(&opts);
  std::vector<std::string> encoded = takes_overrides ? JoinOverrideValues(words) : words;
  for (std::string& w : encoded) w = EncodePercent(w);
  try {
    // No abbreviations: `--fo` must not silently mean --force.
    parsed = po::command_line_parser(encoded)
                 .options(opts)
                 .style(po::command_line_style::default_style & ~po::command_line_style::allow_guessing)
                 .allow_unregistered()
                 .run();
  } catch (const po::error& e) {
    throw UsageError(DecodePercent(e.what()));
  }
  for (po::option& o : parsed.options) {
    o.string_key = DecodePercent(o.string_key);
    for (std::string& v : o.value) v = DecodePercent(v);
    for (std::string& v : o.original_tokens) v = DecodePercent(v);
  }
  std::vector<po::option> known;
  for (const po::option& o : parsed.options) {
    const std::string& key = o.string_key;
    if (o.position_key >= 0 || key.empty()) {
      const std::string word = o.value.empty() ? key : o.value[0];
      if (!takes_positional) throw UsageError("unexpected argument '" + word + "' (see atc " + command + " --help)");
      a.positional.push_back(word);
    } else if (o.unregistered) {
      const std::string& tok = o.original_tokens.front();
      if (!takes_overrides || tok.rfind("--", 0) != 0 || key.find('.') == std::string::npos)
        throw UsageError("unknown option '" + tok + "' (see atc " + command + " --help)");
      if (o.value.empty()) throw UsageError("--" + key + " needs a value (--" + key + "=VALUE)");
      a.overrides.emplace_back(key, o.value[0]);
    } else {
      for (const std::string& v : o.value) {
        if (v.empty()) throw UsageError("--" + key + " needs a value");
        // Boost gives `-o --force` the value "--force" (and `-o --solver.rtol 1e-6` the joined
        // word): a forgotten value, not a file to be named so.
        if (v.rfind("--", 0) == 0)
          throw UsageError("--" + key + " needs a value, and '" + v + "' is an option (for a file of that name write ./" +
                           v + ")");
      }
      known.push_back(o);
    }
  }
  // An option that is a configuration key under another spelling: both at once is refused, not
  // one of them silently winning (issue 22, section 8).
  for (const auto& [option, key] : kOptionKeys) {
    bool given = false;
    for (const po::option& o : known) given = given || o.string_key == option;
    for (const auto& [k, v] : a.overrides)
      if (given && k == key)
        throw UsageError("--" + std::string(option) + " and --" + key + " give the same setting (" + key +
                         "); give it once");
  }
  po::parsed_options filtered(&opts);
  filtered.options = known;
  try {
    po::store(filtered, a.values);
    po::notify(a.values);
  } catch (const po::error& e) {
    throw UsageError(DecodePercent(e.what()));  // names registered options only, which hold no '%'
  }
  return a;
}

/// The options of each command, as its --help lists them.
po::options_description CommandOptions(const std::string& command) {
  if (command == "run") {
    po::options_description opts("atc run options");
    opts.add_options()("help,h", "this help")("output,o", po::value<std::string>(), "HDF5 file to write (required)")
        ("help-markdown", "every configuration key as Markdown (docs/configuration.md), then exit")
        ("force", "replace --output if it exists")("quiet,q", "no summary on stdout")
        ("from", po::value<std::string>(), "replay one run of a sweep file (with --run; no --config or overrides)")
        ("run", po::value<std::string>(), "with --from: the run index to replay")
        ("fail-on", po::value<std::string>(), "none|failed|checks: which outcomes give a non-zero exit (default failed: "
                                                "3 a run failed, 4 a check failed, 5 not judged; checks: only 4; none: 0)")
        ("allow-law-mismatch", "with --from: replay a run of a law module even if the module found has another hash");
    AddConfigOptions(opts);
    return opts;
  }
  if (command == "sweep") {
    po::options_description opts("atc sweep options");
    opts.add_options()("help,h", "this help")("output,o", po::value<std::string>(), "HDF5 file to write (required)")
        ("runs", po::value<std::string>(), "number of runs (overrides sweep.runs of --config; not with --sweep.runs)")
        ("seed", po::value<std::string>(), "seed (overrides sweep.seed of --config; not with --sweep.seed)")
        ("threads", po::value<std::string>(), "worker threads (default: the number of cores; 1 per rank under MPI)")
        ("resume", "finish an interrupted sweep of the same configuration")
        ("force", "replace --output and discard the parts of an interrupted sweep")
        ("shard", po::value<std::string>(), "I/K: run only the runs with index % K == I (join with atc merge)")
        ("checkpoint-seconds", po::value<std::string>(), "close a batch of finished runs this often (default 1)")
        ("check-output", "run nothing: print whether --output is this sweep's finished file (finished), holds "
                         "its interrupted parts (partial) or does not exist (absent); another sweep's: exit 2")
        ("quiet,q", "no progress and no summary")
        ("fail-on", po::value<std::string>(), "none|failed|checks: which outcomes give a non-zero exit (default failed: "
                                                "3 a run failed, 4 a check failed, 5 not judged; checks: only 4; none: 0)");
    AddConfigOptions(opts);
    return opts;
  }
  if (command == "merge") {
    po::options_description opts("atc merge options");
    opts.add_options()("help,h", "this help")("force", "replace OUT.h5 if it exists")("quiet,q", "no summary")(
        "allow-law-mismatch", "merge shards written with a law module even if the module found has another hash");
    return opts;
  }
  if (command == "analyze") {
    po::options_description opts("atc analyze options");
    opts.add_options()("help,h", "this help")("json", po::value<std::string>(), "write the JSON report here (docs/analyze-report.schema.json); "
                                            "- writes it to stdout (the text report then goes to stderr)")
        ("runs", po::value<std::string>(), "analyse only these runs, e.g. 0,3,5-9 (default: all)")
        ("audit", po::value<std::string>(), "re-simulate the K runs with the largest V increase (or K spread over the "
                                            "file if none) at 100x tighter tolerances")
        ("threads", po::value<std::string>(), "worker threads (default: the number of cores)")
        ("force", "replace --json if it exists")("quiet,q", "print only the file summary")
        ("fail-on", po::value<std::string>(), "none|failed|checks: which outcomes give a non-zero exit (default failed: "
                                                "3 a run failed, 4 a check failed, 5 not judged; checks: only 4; none: 0)")
        ("allow-law-mismatch", "analyse a file written with a law module even if the module found has another hash");
    return opts;
  }
  throw std::logic_error("CommandOptions: unknown command '" + command + "'");
}

/// Runs a command's input checks: every kind of bad input (command line, configuration, files)
/// gives one line on stderr and exit code 2; a failed write of the output (io::WriteError), 1.
/// Returns body()'s code otherwise.
int GuardBadInput(const std::function<int()>& body) {
  try {
    return body();
  } catch (const io::WriteError& e) {  // the output could not be written (disk full): not bad input
    std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
    return kExitError;
  } catch (const UsageError& e) {
    std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
  } catch (const experiment::ConfigError& e) {
    std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
  } catch (const io::FileError& e) {
    std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
  }
  return kExitBadInput;
}

FailOn ParseFailOn(const Args& a) {
  if (!a.has("fail-on")) return FailOn::kFailed;
  const std::string v = a.str("fail-on");
  if (v == "failed") return FailOn::kFailed;
  if (v == "checks") return FailOn::kChecks;
  if (v == "none") return FailOn::kNone;
  throw UsageError("--fail-on = '" + experiment::ShowValue(v) + "': expected none, failed or checks");
}

int ApplyFailOn(int code, FailOn mode) {
  const bool outcome = code == kExitRunFailed || code == kExitCheckFailed || code == kExitNotJudged;
  if (!outcome || mode == FailOn::kFailed) return code;
  if (mode == FailOn::kChecks) return code == kExitCheckFailed ? code : kExitOk;
  return kExitOk;
}

/// The configuration a command line describes: --config file, then overrides, then flags.
experiment::Config LoadConfig(const Args& a) {
  experiment::Config cfg;
  if (a.has("config")) experiment::ApplyIniFile(cfg, a.str("config"));
  experiment::ApplyOverrides(cfg, a.overrides);
  if (a.has("allow-unstable-gains")) cfg.allow_unstable_gains = true;
  return cfg;
}

ParsedArguments ParseArguments(const std::string& command, const std::vector<std::string>& words) {
  const bool files = command == "merge" || command == "analyze";  // positional words, no overrides
  const po::options_description opts = CommandOptions(command);
  ParsedArguments out;
  try {
    const Args a = Parse(words, opts, files, !files, command);
    for (const auto& [name, v] : a.values) {
      const std::string* str = boost::any_cast<std::string>(&v.value());
      out.options.emplace_back(name, str ? *str : std::string());
    }
    out.positional = a.positional;
    out.overrides = a.overrides;
  } catch (const UsageError& e) {
    out.error = OneLine(e.what());
  }
  return out;
}

std::string OneLine(const std::string& msg) {
  std::string out;
  // A backstop: the values inside messages are shortened where they are quoted (ShowValue,
  // io::ShowPath); no line, whatever it holds, is longer than about this. A longer one loses its
  // middle, not its end: the reason comes last ("...: cannot read it").
  constexpr size_t kMaxLine = 4000, kKeepEnd = 1000;
  if (msg.size() > kMaxLine) {
    size_t head = kMaxLine - kKeepEnd, tail = msg.size() - kKeepEnd;
    while (head > 0 && (static_cast<unsigned char>(msg[head]) & 0xC0) == 0x80) --head;
    while (tail < msg.size() && (static_cast<unsigned char>(msg[tail]) & 0xC0) == 0x80) ++tail;
    return OneLine(msg.substr(0, head)) + "[... " + std::to_string(tail - head) + " bytes ...]" +
           OneLine(msg.substr(tail));
  }
  for (char ch : msg) {
    const auto u = static_cast<unsigned char>(ch);
    if (ch == '\n') out += "\\n";
    else if (ch == '\r') out += "\\r";
    else if (ch == '\t') out += "\\t";
    else if (u < 0x20 || u == 0x7f) {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\x%02x", u);
      out += buf;
    } else {
      out += ch;
    }
  }
  return out;
}

std::string KeysHelp() {
  std::ostringstream os;
  const experiment::Config defaults;
  os << "configuration keys (INI [section] key = value, or --section.key=value; vectors are space- or\n"
        "comma-separated; defaults are the paper's trajectory-tracking run):\n";
  std::string section;
  for (const experiment::KeySpec& k : experiment::ConfigKeys()) {
    const std::string sec = k.name.substr(0, k.name.find('.'));
    if (sec != section) os << "\n  [" << (section = sec) << "]\n";
    std::string def = k.get(defaults);
    os << "  " << k.name << " = " << (def.empty() ? "(empty)" : def) << (k.unit.empty() ? "" : "  [" + k.unit + "]")
       << "\n      " << k.help << "\n";
  }
  os << "\n  sweep.SECTION.KEY = [factor] uniform LO HI | loguniform LO HI | normal MEAN SD [LO HI]\n"
        "      in [sweep]: draw each element of a numeric key for every run; with `factor` the draw\n"
        "      multiplies the true value (initial.theta_d_hat, initial.theta_k_hat) or the configured one\n"
        "  sweep.SECTION.KEY = [factor] grid V1 V2 ... | grid WORD1 WORD2 ...\n"
        "      in [sweep]: every value of the grid (each element of a vector is an axis); the sweep runs\n"
        "      every grid point times sweep.runs draws, the same draws at every point\n";
  os << "\ncontroller types (controller.type; a [controller] key the type does not read is refused):\n";
  for (const experiment::ControllerType& t : experiment::Registry()) {
    std::string keys, mutations = "none";
    for (const std::string& k : t.keys) keys += (keys.empty() ? "" : ", ") + k;
    for (const std::string& m : t.mutations) mutations += ", " + m;
    for (const std::string& m : t.projection_mutations) mutations += ", " + m + " (with a projection)";
    os << "  " << t.name << (t.name == experiment::Config{}.controller.type ? " (default)" : "") << "\n      " << t.summary
       << "\n      keys: " << keys << "\n";
    if (!t.ignores.empty()) os << "      ignores " << t.ignores << "\n";
    os << "      controller.mutation (TESTING ONLY): " << mutations << "\n";
  }
  return os.str();
}

}  // namespace atc::cli

// ---- atc run --help-markdown: docs/configuration.md, generated from the same key table as --help

namespace atc::cli {

namespace {
/// Text for one cell of a Markdown table: '|' escaped, line breaks as spaces.
std::string Cell(const std::string& s) {
  std::string out;
  for (char ch : s) {
    if (ch == '|') {
      out += "\\|";
    } else if (ch == '\n') {
      out += ' ';
    } else {
      out += ch;
    }
  }
  return out;
}
}  // namespace

std::string KeysMarkdown() {
  std::ostringstream os;
  const experiment::Config defaults;
  os << "# Configuration keys\n\n"
        "<!-- Generated by `build/bin/atc run --help-markdown > docs/configuration.md` from the key table\n"
        "     (src/experiment/config_keys.cc) and the registry of laws; do not edit by hand. The test\n"
        "     Docs.ConfigurationIsGenerated fails when this file is stale. -->\n\n"
        "Every key of an INI file (`[section]` then `key = value`) or of the command line\n"
        "(`--section.key=value`), with its default and unit. Vectors are space- or comma-separated;\n"
        "the defaults are the paper's trajectory-tracking run. How the file is read and how runs stop:\n"
        "[usage.md](usage.md); what the keys mean for the model: [model.md](model.md),\n"
        "[controllers.md](controllers.md), [projection.md](projection.md), [effects.md](effects.md).\n";
  std::string section;
  for (const experiment::KeySpec& k : experiment::ConfigKeys()) {
    const std::string sec = k.name.substr(0, k.name.find('.'));
    if (sec != section) {
      os << "\n## `[" << (section = sec) << "]`\n\n| key | default | unit | meaning |\n|---|---|---|---|\n";
    }
    const std::string def = k.get(defaults);
    os << "| `" << k.name << "` | " << (def.empty() ? "(empty)" : "`" + Cell(def) + "`") << " | "
       << Cell(k.unit) << " | " << Cell(k.help) << " |\n";
  }
  os << "\n## Swept keys\n\n"
        "Besides `runs` and `seed`, `[sweep]` holds one line per swept key, `SECTION.KEY = SPEC` "
        "([sweeps.md](sweeps.md)):\n\n"
        "| spec | meaning |\n|---|---|\n"
        "| `[factor] uniform LO HI`, `[factor] loguniform LO HI`, `[factor] normal MEAN SD [LO HI]` | "
        "draw each element of a numeric key for every run; with `factor` the draw multiplies the true value "
        "(initial.theta_d_hat, initial.theta_k_hat) or the configured one |\n"
        "| `[factor] grid V1 V2 ...`, `grid WORD1 WORD2 ...` | every value of the grid (each element of a "
        "vector is an axis); the sweep runs every grid point times sweep.runs draws, the same draws at every "
        "point |\n";
  os << "\n## Controller types (`controller.type`)\n\n"
        "A `[controller]` key the type does not read is refused. The laws: "
        "[controllers.md](controllers.md).\n\n"
        "| type | law | keys | ignores | `controller.mutation` (testing only) |\n|---|---|---|---|---|\n";
  for (const experiment::ControllerType& t : experiment::Registry()) {
    std::string keys, mutations = "none";
    for (const std::string& k : t.keys) keys += (keys.empty() ? "" : ", ") + k;
    for (const std::string& m : t.mutations) mutations += ", " + m;
    for (const std::string& m : t.projection_mutations) mutations += ", " + m + " (with a projection)";
    os << "| `" << t.name << "`" << (t.name == experiment::Config{}.controller.type ? " (default)" : "")
       << " | " << Cell(t.summary) << " | " << Cell(keys) << " | "
       << (t.ignores.empty() ? "" : Cell(t.ignores)) << " | " << Cell(mutations) << " |\n";
  }
  return os.str();
}

}  // namespace atc::cli
