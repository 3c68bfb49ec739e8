#include "commands.h"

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
namespace po = boost::program_options;
namespace {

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

void AddConfigOptions(po::options_description& o) {
  o.add_options()("config", po::value<std::string>(), "INI configuration file (default: the paper's tracking run)")
      ("allow-unstable-gains", "run even if the gains violate (26); the summary and the file say so");
}

/// The options of each command, as its --help lists them.
po::options_description CommandOptions(const std::string& command) {
  if (command == "run") {
    po::options_description opts("atc run options");
    opts.add_options()("help,h", "this help")("output,o", po::value<std::string>(), "HDF5 file to write (required)")
        ("force", "replace --output if it exists")("quiet,q", "no summary on stdout")
        ("from", po::value<std::string>(), "replay one run of a sweep file (with --run; no --config or overrides)")
        ("run", po::value<std::string>(), "with --from: the run index to replay");
    AddConfigOptions(opts);
    return opts;
  }
  if (command == "sweep") {
    po::options_description opts("atc sweep options");
    opts.add_options()("help,h", "this help")("output,o", po::value<std::string>(), "HDF5 file to write (required)")
        ("runs", po::value<std::string>(), "number of runs (overrides sweep.runs)")
        ("seed", po::value<std::string>(), "seed (overrides sweep.seed)")
        ("threads", po::value<std::string>(), "worker threads (default: the number of cores; 1 per rank under MPI)")
        ("resume", "finish an interrupted sweep of the same configuration")
        ("force", "replace --output and discard the parts of an interrupted sweep")
        ("shard", po::value<std::string>(), "I/K: run only the runs with index % K == I (join with atc merge)")
        ("checkpoint-seconds", po::value<std::string>(), "close a batch of finished runs this often (default 1)")
        ("quiet,q", "no progress and no summary");
    AddConfigOptions(opts);
    return opts;
  }
  if (command == "merge") {
    po::options_description opts("atc merge options");
    opts.add_options()("help,h", "this help")("force", "replace OUT.h5 if it exists")("quiet,q", "no summary");
    return opts;
  }
  if (command == "analyze") {
    po::options_description opts("atc analyze options");
    opts.add_options()("help,h", "this help")("json", po::value<std::string>(), "write the JSON report here (docs/analyze-report.schema.json)")
        ("runs", po::value<std::string>(), "analyse only these runs, e.g. 0,3,5-9 (default: all)")
        ("audit", po::value<std::string>(), "re-simulate the K runs with the largest V increase (or K spread over the "
                                            "file if none) at 100x tighter tolerances")
        ("threads", po::value<std::string>(), "worker threads (default: the number of cores)")
        ("force", "replace --json if it exists")("quiet,q", "print only the file summary");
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
constexpr int kContinue = -1;  ///< GuardBadInput's body: the input is fine, go on

/// The ranges of the count options (one place; the messages quote them).
constexpr long kMaxThreads = 1024;
constexpr long kMaxRuns = 1000000000L;          ///< sweep.runs' own limit (config.cc)
constexpr long kMaxSeed = 9000000000000000L;    ///< sweep.seed's own limit (config.cc)
constexpr long kMaxShards = 1000000000L;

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

/// The configuration a command line describes: --config file, then overrides, then flags.
experiment::Config LoadConfig(const Args& a) {
  experiment::Config cfg;
  if (a.has("config")) experiment::ApplyIniFile(cfg, a.str("config"));
  experiment::ApplyOverrides(cfg, a.overrides);
  if (a.has("allow-unstable-gains")) cfg.allow_unstable_gains = true;
  return cfg;
}

/// "1000001 samples at 1000 Hz" (the output grid of one run).
std::string SamplesText(const experiment::Config& cfg) {
  return std::to_string(experiment::SampleCount(cfg)) + " samples";
}

std::string Fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), f, v);
  return buf;
}

void PrintSummary(std::ostream& os, const experiment::Config& cfg, const closed_loop::Model& model,
                  const experiment::RunResult& r, const std::string& output) {
  const experiment::RunSummary& s = r.summary;
  char buf[512];
  os << "atc run: " << output << "\n";
  os << "  controller       " << model.type() << "\n";
  os << "  status           " << s.status << (s.ok() ? "" : "  (" + s.message + ")") << "\n";
  if (cfg.allow_unstable_gains && !model.certificate().gain_condition_holds)
    os << "  WARNING          the gains violate " << model.certificate().gain_condition
       << " (--allow-unstable-gains): V' <= 0 is not guaranteed\n";
  std::snprintf(buf, sizeof(buf), "  t_end            %.6g s\n", s.t_end);
  os << buf;
  std::snprintf(buf, sizeof(buf),
                "  final |x - x_d|  %.6g px\n"
                "  V(0)             %.6g   V(T) %.6g   largest V increase between samples %.3g\n"
                "  peak |tau|       %.6g N m\n",
                s.final_position_error, s.V0, s.V_end, s.max_V_increase, s.peak_tau);
  os << buf;
  for (size_t i = 0; i < model.figures().size() && i < s.figures.size(); ++i) {
    const std::string& name = model.figures()[i];
    os << "  " << name << std::string(name.size() < 24 ? 24 - name.size() : 1, ' ') << Fmt("%.6g", s.figures[i]) << "\n";
  }
  std::snprintf(buf, sizeof(buf),
                "  solver           %ld steps, %ld RHS evals (+%ld for Jacobians), %ld Jacobians, "
                "%ld error-test fails, %ld nonlinear conv. fails, last step %.3g s\n",
                s.stats.steps, s.stats.rhs_evals, s.stats.lin_rhs_evals, s.stats.jac_evals,
                s.stats.err_test_fails, s.stats.nonlin_conv_fails, s.stats.last_step);
  os << buf;
  std::snprintf(buf, sizeof(buf), "  wall time        %.3f s\n", s.wall_time_s);
  os << buf;
  if (s.verified < 0)
    os << "  Lyapunov checks  not run (output.verify = false; atc analyze " << output << " runs them)\n";
  else
    os << "  Lyapunov checks  " << (s.verified == 1 ? "all pass" : "FAILED: " + s.failed_checks)
       << " (identity residual " << Fmt("%.2g", s.identity_residual) << "; details: atc analyze " << output << ")\n";
}

// ---- signals: SIGINT/SIGTERM stop a sweep cleanly (runs in flight finish, batches close)

std::atomic<bool> g_stop{false};
extern "C" void OnSignal(int) { g_stop.store(true); }

struct SignalGuard {
  SignalGuard() {
    struct sigaction sa {};
    sa.sa_handler = OnSignal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, &old_int);
    sigaction(SIGTERM, &sa, &old_term);
  }
  ~SignalGuard() {
    sigaction(SIGINT, &old_int, nullptr);
    sigaction(SIGTERM, &old_term, nullptr);
  }
  struct sigaction old_int {}, old_term {};
};

/// Progress on stderr: a bar when it is a terminal, otherwise a line every few seconds.
class Progress {
 public:
  Progress(long total, long already, bool quiet)
      : total_(total), done_(already), start_done_(already), quiet_(quiet), tty_(isatty(2)),
        start_(std::chrono::steady_clock::now()), last_(start_) {}
  void Update(bool failed) {
    ++done_;
    failures_ += failed;
    if (quiet_) return;
    const auto now = std::chrono::steady_clock::now();
    const double since = std::chrono::duration<double>(now - last_).count();
    if (since < (tty_ ? 0.2 : 5.0) && done_ < total_) return;
    last_ = now;
    Print(now);
  }
  void Finish() {
    if (!quiet_ && tty_) std::fprintf(stderr, "\n");
  }

 private:
  void Print(std::chrono::steady_clock::time_point now) {
    const double elapsed = std::chrono::duration<double>(now - start_).count();
    const double rate = elapsed > 0 ? (done_ - start_done_) / elapsed : 0.0;
    const double eta = rate > 0 ? (total_ - done_) / rate : 0.0;
    if (tty_) {
      const int width = 30, fill = total_ > 0 ? static_cast<int>(width * done_ / total_) : width;
      std::fprintf(stderr, "\r[%s%s] %ld/%ld  %.1f runs/s  ETA %.0f s  failures %ld ",
                   std::string(fill, '=').c_str(), std::string(width - fill, ' ').c_str(), done_, total_, rate, eta,
                   failures_);
    } else {
      std::fprintf(stderr, "atc sweep: %ld/%ld runs, %.1f runs/s, ETA %.0f s, %ld failures\n", done_, total_, rate, eta,
                   failures_);
    }
    std::fflush(stderr);
  }
  long total_, done_, start_done_, failures_ = 0;
  bool quiet_, tty_;
  std::chrono::steady_clock::time_point start_, last_;
};

double Quantile(std::vector<double> v, double p) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const double pos = p * (v.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  if (i + 1 >= v.size() || v[i] == v[i + 1]) return v[i];
  if (!std::isfinite(v[i]) || !std::isfinite(v[i + 1])) return pos == i ? v[i] : v[i + 1];  // inf - inf
  return v[i] + (pos - i) * (v[i + 1] - v[i]);
}

/// One line "NAME median M  p95 P  max X UNIT".
void PrintQuantiles(std::ostream& os, const char* name, const std::vector<double>& v, const char* unit) {
  os << "  " << name << "median " << Fmt("%.3g", Quantile(v, 0.5)) << "  p95 " << Fmt("%.3g", Quantile(v, 0.95))
     << "  max " << Fmt("%.3g", v.empty() ? NAN : *std::max_element(v.begin(), v.end())) << unit << "\n";
}

/// What a finished sweep file says: failed runs, and runs that failed a Lyapunov check.
struct SweepOutcome {
  long failures = 0;
  long check_failures = 0;
  int exit_code() const { return check_failures > 0 ? kExitCheckFailed : failures > 0 ? kExitRunFailed : kExitOk; }
};

/// Prints the sweep summary from a finished file's /runs table.
SweepOutcome PrintSweepSummary(std::ostream& os, const std::string& path) {
  std::map<std::string, long> reasons;
  const std::vector<std::string> figure_names = io::RunFileReader(path, false).meta().figure_names;
  std::vector<std::vector<double>> figures(figure_names.size());
  std::vector<double> position, wall, conv;
  std::vector<long> violators;
  long total = 0;
  io::ScanRuns(path, [&](const io::RunRow& row, const std::vector<double>& figs) {
    ++total;
    reasons[OneLine(row.status)]++;  // a file's text: control bytes shown, not sent to the terminal
    if (row.verified == 0) violators.push_back(row.run);
    wall.push_back(row.wall_time_s);
    if (std::string(row.status) != "ok") return;
    conv.push_back(row.convergence_time);
    position.push_back(row.final_position_error);
    for (size_t i = 0; i < figs.size() && i < figures.size(); ++i) figures[i].push_back(figs[i]);
  });
  const long ok = reasons.count("ok") ? reasons["ok"] : 0;
  os << "atc sweep: " << path << "\n";
  os << "  runs             " << total << ", succeeded " << ok << " (" << Fmt("%.1f", 100.0 * ok / std::max(1L, total))
     << " %)\n";
  for (const auto& [reason, n] : reasons)
    if (reason != "ok") os << "  failed           " << n << " " << reason << "\n";
  os << "  Lyapunov checks  " << (violators.empty() ? "every run passed" : std::to_string(violators.size()) + " runs failed:");
  for (size_t i = 0; i < violators.size() && i < 20; ++i) os << " " << violators[i];
  os << (violators.size() > 20 ? " ..." : "") << (violators.empty() ? "" : " (atc analyze FILE --runs LIST for details)")
     << "\n";
  os << "  over the successful runs:\n";
  PrintQuantiles(os, "convergence time ", conv, " s");
  PrintQuantiles(os, "final |x - x_d|  ", position, " px");
  for (size_t i = 0; i < figure_names.size(); ++i) {
    const std::string label = figure_names[i] + std::string(figure_names[i].size() < 24 ? 24 - figure_names[i].size() : 1, ' ');
    PrintQuantiles(os, label.c_str(), figures[i], "");
  }
  os << "  over all runs:\n";
  PrintQuantiles(os, "wall time / run  ", wall, " s");
  SweepOutcome out;
  out.failures = total - ok;
  out.check_failures = static_cast<long>(violators.size());
  return out;
}

}  // namespace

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
  // A backstop: the values inside messages are shortened where they are quoted (ShowValue);
  // no line, whatever it holds, is longer than this.
  constexpr size_t kMaxLine = 4000;
  for (char ch : msg) {
    if (out.size() >= kMaxLine) {
      out += "... (" + std::to_string(msg.size()) + " bytes)";
      break;
    }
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
        "      multiplies the true value (initial.theta_d_hat, initial.theta_k_hat) or the configured one\n";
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

// ---- atc run

int RunCommand(const std::vector<std::string>& words, const std::string& command_line) {
  const po::options_description opts = CommandOptions("run");
  Args a;
  experiment::Config cfg;
  const int input = GuardBadInput([&] {
    a = Parse(words, opts, false, true, "run");
    if (a.has("help")) {
      std::cout << "usage: atc run --config FILE --output OUT.h5 [options] [--section.key=value ...]\n"
                   "       atc run --from SWEEP.h5 --run K --output ONE.h5\n\n"
                << opts << "\n" << KeysHelp();
      return kExitOk;
    }
    if (!a.has("output")) throw UsageError("--output is required (the HDF5 file to write)");
    if (a.has("from")) {
      if (a.has("config") || !a.overrides.empty())
        throw UsageError("--from replays a stored run: --config and --section.key overrides are not allowed with it");
      if (!a.has("run")) throw UsageError("--from needs --run K (the run index)");
      const long k = ParseCount<long>("run", a.str("run"), 0, kMaxRuns - 1);
      const io::RunFileReader in(a.str("from"));
      size_t slot = in.runs().size();
      for (size_t i = 0; i < in.runs().size(); ++i)
        if (in.runs()[i].run == k) slot = i;
      if (slot == in.runs().size())
        throw UsageError("--run " + std::to_string(k) + ": no such run in '" + a.str("from") + "'");
      try {
        experiment::Config base;
        experiment::ApplyIni(base, in.meta().config, a.str("from") + ":/config");
        io::CheckFileMatchesModel(in, *experiment::MakeModel(base));
        cfg = experiment::StoredRunConfig(base, in.meta().draw_names, in.draws(slot));
        cfg.output.save_trajectories = true;
        experiment::Validate(cfg);
      } catch (const experiment::ConfigError& e) {
        throw io::FileError("'" + a.str("from") + "', run " + std::to_string(k) + ": the stored configuration is not valid: " + e.what());
      }
    } else {
      if (a.has("run")) throw UsageError("--run goes with --from");
      cfg = LoadConfig(a);
    }
    experiment::Validate(cfg);
    experiment::RequireWithinBudget(experiment::RunBytes(cfg, cfg.output.verify), "this run",
                                    SamplesText(cfg) + (cfg.output.verify ? ", verified" : ""));
    io::CheckOutputPath(a.str("output"), a.has("force"));
    io::RefuseInputAsOutput(a.str("output"), {a.has("from") ? a.str("from") : a.str("config")});
    return kContinue;
  });
  if (input != kContinue) return input;

  experiment::Simulator sim;
  experiment::RunResult result;
  io::WriteOptions wo;
  wo.command_line = command_line;
  wo.force = a.has("force");
  try {
    io::SimulateToFile(sim, cfg, a.str("output"), wo, &result, [&](experiment::RunResult& r) {
      if (cfg.output.verify) analysis::VerifyInto(cfg, &r);
    });
  } catch (const io::FileError& e) {
    std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
    return kExitError;
  }
  if (!a.has("quiet")) PrintSummary(std::cout, cfg, sim.model(), result, a.str("output"));
  if (result.summary.verified == 0) return kExitCheckFailed;
  return result.summary.ok() ? kExitOk : kExitRunFailed;
}

// ---- atc sweep

int SweepCommand(const std::vector<std::string>& words, const std::string& command_line) {
  const po::options_description opts = CommandOptions("sweep");
  Args a;
  experiment::Config base;
  int threads = std::max(1u, std::thread::hardware_concurrency());
  if (mpi::active()) threads = 1;
  int shard = 0, shards = 1;
  double checkpoint = 1.0;
  std::unique_ptr<io::SweepStore> store;
  io::FileMeta meta;
  std::vector<long> expected;
  const bool root = mpi::rank() == 0;
  auto bad = [&](const std::string& what) {
    if (root) std::cerr << "atc: error: " << OneLine(what) << "\n";
    return kExitBadInput;
  };
  try {
    a = Parse(words, opts, false, true, "sweep");
    if (a.has("help")) {
      if (root)
        std::cout << "usage: atc sweep --config FILE --output OUT.h5 [options] [--section.key=value ...]\n"
                     "       mpirun -n K atc-mpi sweep ...   (the runs are shared among the ranks)\n\n"
                  << opts << "\n" << KeysHelp();
      return kExitOk;
    }
    if (!a.has("output")) throw UsageError("--output is required (the HDF5 file to write)");
    base = LoadConfig(a);
    if (a.has("runs")) base.sweep.runs = ParseCount<long>("runs", a.str("runs"), 1, kMaxRuns);
    if (a.has("seed")) base.sweep.seed = ParseCount<unsigned long long>("seed", a.str("seed"), 0, kMaxSeed);
    if (a.has("threads")) threads = ParseCount<int>("threads", a.str("threads"), 1, kMaxThreads);
    if (a.has("checkpoint-seconds")) {
      char* end = nullptr;
      const std::string t = a.str("checkpoint-seconds");
      checkpoint = std::strtod(t.c_str(), &end);
      if (t.empty() || *end || !(checkpoint > 0) || !std::isfinite(checkpoint))
        throw UsageError("--checkpoint-seconds = '" + t + "': expected a number > 0");
    }
    if (a.has("shard")) {
      const std::string s = a.str("shard");
      const size_t slash = s.find('/');
      if (slash == std::string::npos) throw UsageError("--shard = '" + s + "': expected I/K with 0 <= I < K");
      shard = ParseCount<int>("shard", s.substr(0, slash), 0, kMaxShards - 1);
      shards = ParseCount<int>("shard", s.substr(slash + 1), 1, kMaxShards);
      if (shard >= shards) throw UsageError("--shard = '" + s + "': expected I/K with 0 <= I < K");
    }
    if (base.sweep.runs <= 0)
      throw UsageError("sweep.runs must be > 0 for atc sweep (set [sweep] runs = N or pass --runs N)");
    experiment::Validate(base);
    meta = io::MakeMeta(base, *experiment::MakeModel(base), shards > 1 ? "shard" : "sweep", command_line);
    meta.sweep_runs = base.sweep.runs;
    meta.sweep_seed = base.sweep.seed;
    meta.config_hash = experiment::ConfigHash(base);
    meta.draw_names = experiment::DrawNames(base);
    if (shards > 1) meta.shard = std::to_string(shard) + "/" + std::to_string(shards);
    {
      // Running: `threads` runs in memory and the index of runs; at the end, the merge reads
      // every run's /runs row (and one run's samples at a time).
      const double runs = static_cast<double>(base.sweep.runs) / shards;
      const double running = std::min<double>(threads, runs) * experiment::RunBytes(base, base.output.verify) +
                             runs * experiment::kBytesPerIndexedRun;
      const double merging = runs * experiment::kBytesPerSweepMergeRun + experiment::RunBytes(base, false);
      experiment::RequireWithinBudget(
          std::max(running, merging), "this sweep",
          Fmt("%.0f", runs) + " runs of " + SamplesText(base) + ", " + std::to_string(threads) + " thread(s)");
    }
    expected = io::ShardRuns(base.sweep.runs, shard, shards);
    if (a.has("config")) io::RefuseInputAsOutput(a.str("output"), {a.str("config")});
  } catch (const UsageError& e) {
    return bad(e.what());
  } catch (const experiment::ConfigError& e) {
    return bad(e.what());
  } catch (const io::FileError& e) {
    return bad(e.what());
  }

  std::vector<double> time(experiment::SampleCount(base));
  for (size_t k = 0; k < time.size(); ++k) time[k] = k / base.output.rate_hz;
  io::SweepStore::Options so;
  so.resume = a.has("resume");
  so.force = a.has("force");
  so.checkpoint_seconds = checkpoint;
  so.writer_id = "r" + std::to_string(mpi::rank());
  // Rank 0 checks the output, takes the lock and creates the parts folder; then the others join.
  int opened = 1;
  std::string open_error;
  // Killed after publishing the result but before tidying up: the sweep is done.
  int finished = root && so.resume && io::SweepStore::AlreadyFinished(a.str("output"), meta) ? 1 : 0;
  if (mpi::Broadcast(finished)) {
    if (!root) return mpi::Broadcast(0);
    std::ostringstream summary;
    const SweepOutcome outcome = PrintSweepSummary(summary, a.str("output"));
    if (!a.has("quiet")) std::cout << summary.str();
    return mpi::Broadcast(outcome.exit_code());
  }
  // From here on SIGINT/SIGTERM stop the sweep cleanly: one that arrives while the parts folder
  // is being created or read stops the sweep before its first run, resumable.
  g_stop.store(false);
  SignalGuard signals;
  if (root) {
    try {
      store = std::make_unique<io::SweepStore>(a.str("output"), meta, base, time, so);
    } catch (const io::FileError& e) {
      open_error = e.what();
      opened = 0;
    }
  }
  opened = mpi::Broadcast(opened);
  if (!opened) return bad(open_error);
  if (!root) {
    so.create = false;
    so.take_lock = false;
    store = std::make_unique<io::SweepStore>(a.str("output"), meta, base, time, so);
  }
  std::set<long> completed;
  try {
    completed = store->CompletedRuns();
  } catch (const io::FileError& e) {
    return bad(e.what());
  }
  mpi::Barrier();
  std::vector<long> todo;
  long position = 0;
  for (long r : expected) {
    if (completed.count(r)) continue;
    if (position++ % mpi::size() == mpi::rank()) todo.push_back(r);
  }
  const long already = static_cast<long>(std::count_if(expected.begin(), expected.end(),
                                                       [&](long r) { return completed.count(r) > 0; }));
  Progress progress(static_cast<long>(expected.size()), already, a.has("quiet") || !root);

  experiment::SweepOptions opt;
  opt.threads = threads;
  opt.stop = &g_stop;
  if (base.output.verify)
    opt.process = [](experiment::SweepRecord& rec) { analysis::VerifyInto(rec.config, &rec.result); };
  long done = 0;
  bool store_failed = false;
  try {
    done = experiment::RunSweep(base, todo, opt, [&](experiment::SweepRecord& rec) {
      try {
        store->Add(rec);
      } catch (...) {
        store_failed = true;
        throw;
      }
      progress.Update(!rec.result.summary.ok());
    });
    store->Commit();
  } catch (const std::exception& e) {
    // A worker failed (std::bad_alloc, a thread that could not start): the runs that finished
    // are in the open batch, which is closed and kept. (Not after a failed write: that batch
    // may hold half a row, and is dropped.)
    if (!store_failed) {
      try {
        store->Commit();
      } catch (const std::exception&) {
      }
    }
    progress.Finish();
    std::cerr << "atc: error: " << OneLine(e.what()) << " (completed runs are kept; fix the cause and pass --resume)\n";
    return kExitError;
  }
  progress.Finish();
  const long interrupted = mpi::SumAll(g_stop.load() && done < static_cast<long>(todo.size()) ? 1 : 0);
  mpi::Barrier();
  if (interrupted > 0) {
    if (root)
      std::cerr << "atc sweep: interrupted; the finished runs are in " << OneLine(store->parts_dir())
                << "; run the same command with --resume to complete it\n";
    return kExitError;
  }
  int code = kExitOk;
  if (root) {
    try {
      store->Finish(meta.kind, expected, command_line);
      std::ostringstream summary;
      const SweepOutcome outcome = PrintSweepSummary(summary, a.str("output"));
      if (!a.has("quiet")) std::cout << summary.str();
      code = outcome.exit_code();
    } catch (const io::FileError& e) {
      std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
      code = kExitError;
    }
  }
  return mpi::Broadcast(code);
}

// ---- atc merge

int MergeCommand(const std::vector<std::string>& words, const std::string& command_line) {
  const po::options_description opts = CommandOptions("merge");
  return GuardBadInput([&] {
    const Args a = Parse(words, opts, true, false, "merge");
    if (a.has("help")) {
      std::cout << "usage: atc merge OUT.h5 SHARD.h5 [SHARD.h5 ...]\n"
                   "  joins the shards of one sweep (atc sweep --shard I/K); they must share the configuration\n"
                   "  and seed and hold every run exactly once\n\n"
                << opts;
      return kExitOk;
    }
    if (a.positional.size() < 2) throw UsageError("usage: atc merge OUT.h5 SHARD.h5 [SHARD.h5 ...]");
    const std::vector<std::string> inputs(a.positional.begin() + 1, a.positional.end());
    io::RefuseInputAsOutput(a.positional.front(), inputs, "the output");
    long runs = 0, held = 0;
    for (const std::string& in : inputs) {
      const io::RunFileReader r(in, false);
      if (&in == &inputs.front()) runs = r.meta().sweep_runs;
      if (r.meta().sweep_runs <= 0) throw io::FileError("'" + in + "' is not part of a sweep");
      held += static_cast<long>(r.run_count());
    }
    if (held != runs)
      throw io::FileError("the files hold " + std::to_string(held) + " runs, the sweep has " + std::to_string(runs) +
                          " (missing or overlapping shards?)");
    experiment::RequireWithinBudget(static_cast<double>(runs) * experiment::kBytesPerRunRow, "this merge",
                                    std::to_string(runs) + " runs");
    std::vector<long> all(runs);
    for (long r = 0; r < runs; ++r) all[r] = r;
    io::MergeSweepFiles(inputs, a.positional.front(), "sweep", all, command_line, a.has("force"));
    std::ostringstream summary;
    const SweepOutcome outcome = PrintSweepSummary(summary, a.positional.front());
    if (!a.has("quiet")) std::cout << summary.str();
    return outcome.exit_code();
  });
}


// ---- atc analyze

namespace {

/// "0,3,5-9" -> [0, 0], [3, 3], [5, 9]. Ranges stay ranges: `0-1000000000` is checked against
/// the file's runs, never expanded (it used to build a set of 1e9 runs first: 38 s, 3.9 GB).
std::vector<std::pair<long, long>> ParseRunList(const std::string& text) {
  std::vector<std::pair<long, long>> out;
  std::stringstream ss(text);
  for (std::string item; std::getline(ss, item, ',');) {
    const size_t dash = item.find('-');
    if (dash == std::string::npos) {
      const long r = ParseCount<long>("runs", item, 0, kMaxRuns - 1);
      out.emplace_back(r, r);
    } else {
      const long a = ParseCount<long>("runs", item.substr(0, dash), 0, kMaxRuns - 1),
                 b = ParseCount<long>("runs", item.substr(dash + 1), 0, kMaxRuns - 1);
      if (b < a) throw UsageError("--runs = '" + text + "': a range must go up (" + item + ")");
      out.emplace_back(a, b);
    }
  }
  if (out.empty()) throw UsageError("--runs = '" + text + "': expected a list such as 0,3,5-9");
  return out;
}

/// Re-simulates a run at 100x tighter tolerances and says, per failed check (or for V's
/// largest rise if none failed), whether the violation shrinks with the tolerance (integration
/// noise) or persists (a real violation).
void Audit(const experiment::Config& cfg, const std::vector<double>& time, AnalysedRun* a) {
  experiment::Config tight = cfg;
  tight.solver.rtol /= 100.0;
  for (double& x : tight.solver.atol) x /= 100.0;
  tight.output.verify = false;  // VerifyRun below recomputes: the recorder need not keep f for it
  experiment::Simulator sim;
  experiment::RunResult r;
  sim.Run(tight, r);
  const analysis::RunVerification t = analysis::VerifyRun(tight, r.time, r.log);
  (void)time;
  bool any_real = false;
  auto verdict = [&](const std::string& name, double before, double after, bool after_pass) {
    // Noise shrinks about 100x with the tolerance; a real violation stays.
    const bool noise = after_pass || (before > 0 && after < 0.1 * before);
    a->audit_checks.emplace_back(name, noise ? "noise (shrinks with the tolerance)" : "real (persists at 100x tighter tolerance)");
    any_real |= !noise;
  };
  bool any_failed = false;
  for (const analysis::CheckResult& c : a->v.checks) {
    if (c.pass) continue;
    any_failed = true;
    if (c.name == "complete") {  // the stored data, not the solver: a re-simulation cannot tell
      a->audit_checks.emplace_back(c.name, "real (the stored trajectory lacks samples its row implies)");
      any_real = true;
      continue;
    }
    const analysis::CheckResult& ct = t.check(c.name);
    if (c.name == "rate" || c.name == "margin") verdict(c.name, c.worst, ct.worst, ct.pass);
    else verdict(c.name, static_cast<double>(c.violations), static_cast<double>(ct.violations), ct.pass);
  }
  if (!any_failed) verdict("monotone (largest V rise)", a->v.max_V_increase_rel, t.max_V_increase_rel, t.max_V_increase_rel <= 0.0);
  a->audit = any_real ? "real violation" : "integration noise";
}

}  // namespace

int AnalyzeCommand(const std::vector<std::string>& words, const std::string& command_line) {
  (void)command_line;
  const po::options_description opts = CommandOptions("analyze");
  Args a;
  std::unique_ptr<io::RunFileReader> in;
  experiment::Config base;
  std::vector<size_t> slots;
  int threads = std::max(1u, std::thread::hardware_concurrency());
  long audit = 0;
  const int input = GuardBadInput([&] {
    a = Parse(words, opts, true, false, "analyze");
    if (a.has("help")) {
      std::cout << "usage: atc analyze FILE.h5 [--json OUT.json] [--runs LIST] [--audit K] [--threads T]\n"
                   "  recomputes V, V' and the checks of include/atc/analysis/verification.h from the stored\n"
                   "  states and configuration; exit 0 if every analysed run passes, 4 if one fails a check\n\n"
                << opts;
      return kExitOk;
    }
    if (a.positional.size() != 1) throw UsageError("usage: atc analyze FILE.h5 [options] (one file)");
    if (a.has("threads")) threads = ParseCount<int>("threads", a.str("threads"), 1, kMaxThreads);
    if (a.has("audit")) audit = ParseCount<long>("audit", a.str("audit"), 1, kMaxRuns);
    if (a.has("json")) {
      const std::string j = a.str("json");
      io::CheckOutputPath(j, a.has("force"), "--json");
      io::RefuseInputAsOutput(j, a.positional, "--json");
    }
    in = std::make_unique<io::RunFileReader>(a.positional.front());
    if (in->run_count() == 0)
      throw io::FileError("'" + a.positional.front() + "' holds no runs: nothing to analyse");
    if (!in->has_trajectories())
      throw io::FileError("'" + a.positional.front() +
                          "' holds no trajectories (save = summary): atc analyze needs a file written with save = full");
    try {
      experiment::ApplyIni(base, in->meta().config, a.positional.front() + ":/config");
      experiment::Validate(base);
    } catch (const experiment::ConfigError& e) {
      throw io::FileError(a.positional.front() + ": the stored configuration is not valid: " + e.what());
    }
    if (in->meta().draw_names != experiment::DrawNames(base))
      throw io::FileError("'" + a.positional.front() + "': /sweep/draw_names do not match the stored [sweep] section");
    io::CheckFileMatchesModel(*in, *experiment::MakeModel(base));
    std::vector<std::pair<long, long>> wanted;
    if (a.has("runs")) wanted = ParseRunList(a.str("runs"));
    auto listed = [&](long r) {
      for (const auto& [lo, hi] : wanted)
        if (lo <= r && r <= hi) return true;
      return false;
    };
    std::set<long> present;
    for (size_t k = 0; k < in->runs().size(); ++k) {
      present.insert(in->runs()[k].run);
      if (wanted.empty() || listed(in->runs()[k].run)) slots.push_back(k);
    }
    // Every listed run must be in the file: a range is walked only while its runs are present,
    // so this takes at most as many steps per range as the file has runs.
    for (const auto& [lo, hi] : wanted)
      for (long r = lo; r <= hi; ++r)
        if (!present.count(r))
          throw UsageError("--runs: run " + std::to_string(r) + " is not in '" + a.positional.front() + "' (it holds " +
                           std::to_string(present.size()) + " runs)");
    // Each thread verifies one run at a time; the rows are read whole; an audit re-simulates.
    const double verifying = std::min<double>(threads, slots.size()) * experiment::RunBytes(base, true);
    experiment::RequireWithinBudget(
        verifying + in->run_count() * experiment::kBytesPerRunRow + (audit > 0 ? experiment::RunBytes(base, true, true) : 0),
        "analyzing '" + a.positional.front() + "'",
        std::to_string(slots.size()) + " runs of " + SamplesText(base) + ", " + std::to_string(threads) + " thread(s)" +
            (audit > 0 ? ", an audit" : ""));
    return kContinue;
  });
  if (input != kContinue) return input;

  const auto start = std::chrono::steady_clock::now();
  auto run_config = [&](size_t slot) {
    return experiment::StoredRunConfig(base, in->meta().draw_names, in->draws(slot));
  };
  std::vector<AnalysedRun> results(slots.size());
  std::mutex read_lock;  // HDF5 is not thread safe: one reader at a time
  std::atomic<size_t> next{0};
  std::atomic<long> samples{0};
  std::exception_ptr error;
  std::mutex error_lock;
  auto worker = [&] {
    experiment::SampleLog log;
    for (size_t i; (i = next.fetch_add(1)) < slots.size();) {
      try {
        {
          std::lock_guard<std::mutex> lock(read_lock);
          in->ReadSamples(slots[i], &log);
        }
        results[i].row = in->runs()[slots[i]];
        const experiment::Config c = run_config(slots[i]);
        results[i].v = analysis::VerifyRun(c, *experiment::MakeModel(c), in->time(), log);
        const io::RunRow& row = results[i].row;
        analysis::JudgeCompleteness(
            analysis::ImpliedSamples(in->time(), std::string(row.status) == "ok", row.t_end), &results[i].v);
        samples += results[i].v.samples;
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_lock);
        if (!error) error = std::current_exception();
      }
    }
  };
  std::vector<std::thread> pool;
  std::string start_error;
  try {
    for (int t = 0; t < threads; ++t) pool.emplace_back(worker);
  } catch (const std::system_error& e) {  // a process limit: stop, and say so (no std::terminate)
    next.store(slots.size());
    start_error = "could not start worker thread " + std::to_string(pool.size() + 1) + " of " +
                  std::to_string(threads) + " (" + e.what() + "); pass fewer --threads";
  }
  for (std::thread& t : pool) t.join();
  if (!start_error.empty()) {
    std::cerr << "atc: error: " << OneLine(start_error) << "\n";
    return kExitError;
  }
  if (error) {
    try {
      std::rethrow_exception(error);
    } catch (const std::exception& e) {
      std::cerr << "atc: error: " << OneLine(a.positional.front() + ": " + e.what()) << "\n";
      return kExitBadInput;
    }
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

  // The audit: the K runs whose V rose most, or K runs spread over the file if V never rose.
  if (audit > 0) {
    std::vector<size_t> order(results.size());
    for (size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::stable_sort(order.begin(), order.end(), [&](size_t x, size_t y) {
      return results[x].v.max_V_increase_rel > results[y].v.max_V_increase_rel;
    });
    const bool rises = !results.empty() && results[order[0]].v.max_V_increase_rel > 0.0;
    std::vector<size_t> pick;
    for (size_t i = 0; i < order.size() && static_cast<long>(pick.size()) < audit; ++i)
      if (!rises || results[order[i]].v.max_V_increase_rel > 0.0 || !results[order[i]].v.pass()) pick.push_back(order[i]);
    if (!rises) {
      pick.clear();
      const size_t k = std::min<size_t>(audit, results.size());
      for (size_t i = 0; i < k; ++i) pick.push_back(i * results.size() / k);
    }
    for (size_t i : pick) Audit(run_config(slots[i]), in->time(), &results[i]);
  }

  // Report.
  long failing = 0;
  std::map<std::string, long> check_failures;
  std::vector<double> identity, rise, conv, position;
  const std::vector<std::string>& figure_names = in->meta().figure_names;
  std::vector<std::vector<double>> figures(figure_names.size());
  double worst_rise = 0.0;
  long worst_rise_run = -1;
  for (const AnalysedRun& r : results) {
    if (!r.v.pass()) ++failing;
    for (const analysis::CheckResult& c : r.v.checks)
      if (!c.pass) check_failures[c.name]++;
    identity.push_back(r.v.worst_identity_rel);
    rise.push_back(r.v.max_V_increase_rel);
    if (r.v.max_V_increase_rel > worst_rise) {
      worst_rise = r.v.max_V_increase_rel;
      worst_rise_run = r.row.run;
    }
    if (std::string(r.row.status) == "ok") {
      conv.push_back(r.v.stats.convergence_time);
      position.push_back(r.v.stats.final_position_error);
      for (size_t i = 0; i < figures.size() && i < r.v.stats.figures.size(); ++i) figures[i].push_back(r.v.stats.figures[i]);
    }
  }
  std::ostream& os = std::cout;
  os << "atc analyze: " << a.positional.front() << "  (" << results.size() << " runs, " << samples.load()
     << " samples, " << Fmt("%.3g", seconds) << " s, " << Fmt("%.3g", samples.load() / std::max(seconds, 1e-9))
     << " samples/s)\n";
  const bool list_all = results.size() <= 10 && !a.has("quiet");
  for (const AnalysedRun& r : results) {
    if (!list_all && r.v.pass() && r.audit.empty()) continue;
    if (a.has("quiet") && r.v.pass()) continue;
    os << "  run " << r.row.run << " [" << OneLine(r.row.status) << (std::string(r.row.status) == "ok" ? "" : ", t_end " + Fmt("%.4g", r.row.t_end))
       << "]: " << (r.v.pass() ? "pass" : "FAIL") << "\n";
    for (const analysis::CheckResult& c : r.v.checks) {
      if (c.pass && !list_all) continue;
      os << "    " << c.name << std::string(11 - std::min<size_t>(10, c.name.size()), ' ') << (c.pass ? "pass" : "FAIL")
         << "  worst " << Fmt("%.3g", c.worst) << " at t = " << Fmt("%.4g", c.t_worst) << "  (" << c.worst_what << ")"
         << (c.violations ? ", " + std::to_string(c.violations) + " violations" : "")
         << (c.unresolved ? ", " + std::to_string(c.unresolved) + " unresolved windows skipped" : "") << "\n";
    }
    if (!r.audit.empty()) {
      os << "    audit: " << r.audit << "\n";
      for (const auto& [name, verdict] : r.audit_checks) os << "      " << name << ": " << verdict << "\n";
    }
  }
  os << "  passed every check: " << results.size() - failing << " of " << results.size() << " runs\n";
  for (const auto& [name, n] : check_failures) os << "  failed " << name << ": " << n << " runs\n";
  PrintQuantiles(os, "identity residual ", identity, " (relative)");
  os << "  largest V increase between samples: " << Fmt("%.3g", worst_rise) << " of V(0)"
     << (worst_rise_run >= 0 ? " (run " + std::to_string(worst_rise_run) + ")" : "") << "\n";
  os << "  over the runs that finished ok:\n";
  PrintQuantiles(os, "convergence time  ", conv, " s");
  PrintQuantiles(os, "final |x - x_d|   ", position, " px");
  for (size_t i = 0; i < figure_names.size(); ++i) {
    const std::string label = figure_names[i] + std::string(figure_names[i].size() < 24 ? 24 - figure_names[i].size() : 1, ' ');
    PrintQuantiles(os, label.c_str(), figures[i], "");
  }

  if (a.has("json")) {
    const std::string path = a.str("json");
    try {
      io::PendingOutput out(path, a.has("force"));
      // Created here (O_EXCL): an entry at that name, a link to a file of the user's included,
      // is never written through.
      ::close(out.CreateExclusive());
      ReportTotals totals;
      totals.file = a.positional.front();
      totals.samples = samples.load();
      totals.seconds = seconds;
      auto quantiles = [&](const char* name, const std::vector<double>& v) {
        totals.quantiles.push_back(
            {name, Quantile(v, 0.5), Quantile(v, 0.95), v.empty() ? NAN : *std::max_element(v.begin(), v.end())});
      };
      quantiles("identity_residual", identity);
      quantiles("max_V_increase_rel", rise);
      quantiles("convergence_time", conv);
      quantiles("final_position_error", position);
      for (size_t i = 0; i < figure_names.size(); ++i) quantiles(figure_names[i].c_str(), figures[i]);
      totals.file_schema = in->schema_version() == 1 ? io::kSchemaV1 : io::kSchema;
      totals.controller = in->meta().controller;
      totals.figure_names = figure_names;
      const std::string text = AnalyzeReportJson(totals, results);
      std::ofstream js(out.tmp());
      js << text;
      js.close();  // a failed final flush counts too
      if (!js) throw io::FileError("cannot write '" + path + "'");
      out.Commit();
    } catch (const io::FileError& e) {
      std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
      return kExitError;
    }
  }
  return failing > 0 ? kExitCheckFailed : kExitOk;
}

}  // namespace atc::cli
