#include "commands.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <iostream>
#include <map>
#include <sstream>
#include <thread>

#include <boost/program_options.hpp>

#include "atc/experiment/config.h"
#include "atc/experiment/simulation.h"
#include "atc/experiment/sweep.h"
#include "atc/io/hdf5_file.h"
#include "atc/io/sweep_store.h"
#include "atc/lyapunov/lyapunov.h"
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
/// options it does not know, and configuration keys are not registered as options.
std::vector<std::string> JoinOverrideValues(const std::vector<std::string>& args) {
  std::vector<std::string> out;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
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

Args Parse(const std::vector<std::string>& words, const po::options_description& opts, bool takes_positional,
           bool takes_overrides, const std::string& command) {
  Args a;
  po::parsed_options parsed(&opts);
  try {
    parsed = po::command_line_parser(JoinOverrideValues(words)).options(opts).allow_unregistered().run();
  } catch (const po::error& e) {
    throw UsageError(e.what());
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
      for (const std::string& v : o.value)
        if (v.empty()) throw UsageError("--" + key + " needs a value");
      known.push_back(o);
    }
  }
  po::parsed_options filtered(&opts);
  filtered.options = known;
  try {
    po::store(filtered, a.values);
    po::notify(a.values);
  } catch (const po::error& e) {
    throw UsageError(e.what());
  }
  return a;
}

long ParseCount(const std::string& option, const std::string& text, long min) {
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(text.c_str(), &end, 10);
  if (text.empty() || *end != '\0' || errno == ERANGE || v < min)
    throw UsageError("--" + option + " = '" + text + "': expected an integer >= " + std::to_string(min));
  return v;
}

/// The configuration a command line describes: --config file, then overrides, then flags.
experiment::Config LoadConfig(const Args& a) {
  experiment::Config cfg;
  if (a.has("config")) experiment::ApplyIniFile(cfg, a.str("config"));
  experiment::ApplyOverrides(cfg, a.overrides);
  if (a.has("allow-unstable-gains")) cfg.allow_unstable_gains = true;
  return cfg;
}

void AddConfigOptions(po::options_description& o) {
  o.add_options()("config", po::value<std::string>(), "INI configuration file (default: the paper's tracking run)")
      ("allow-unstable-gains", "run even if the gains violate (26); the summary and the file say so");
}

std::string Fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), f, v);
  return buf;
}

void PrintSummary(std::ostream& os, const experiment::Config& cfg, const experiment::RunResult& r,
                  const std::string& output) {
  const experiment::RunSummary& s = r.summary;
  const camera::Vec4<double> tk = camera::KinematicParameters(cfg.camera, cfg.robot.l1, cfg.robot.l2);
  char buf[512];
  os << "atc run: " << output << "\n";
  os << "  status           " << s.status << (s.ok() ? "" : "  (" + s.message + ")") << "\n";
  if (cfg.allow_unstable_gains && !lyapunov::SatisfiesStabilityCondition(cfg.controller))
    os << "  WARNING          the gains violate (26) (--allow-unstable-gains): V' <= 0 is not guaranteed\n";
  std::snprintf(buf, sizeof(buf), "  t_end            %.6g s\n", s.t_end);
  os << buf;
  std::snprintf(buf, sizeof(buf),
                "  final |e_x|      %.6g px   |x - x_d| %.6g px   |x~| %.6g px\n"
                "  |theta_k^ - theta_k| %.6g px (relative %.3g)   |theta_d^ - theta_d| relative %.3g\n",
                s.final_e_x, s.final_position_error, s.final_x_tilde, s.final_theta_k_rel_error * tk.norm(),
                s.final_theta_k_rel_error, s.final_theta_d_rel_error);
  os << buf;
  std::snprintf(buf, sizeof(buf),
                "  V(0)             %.6g   V(T) %.6g   largest V increase between samples %.3g\n"
                "  peak |tau|       %.6g N m   min |det J^|/|det J(q0)| %.3g\n",
                s.V0, s.V_end, s.max_V_increase, s.peak_tau, s.min_det_ratio);
  os << buf;
  std::snprintf(buf, sizeof(buf),
                "  solver           %ld steps, %ld RHS evals (+%ld for Jacobians), %ld Jacobians, "
                "%ld error-test fails, %ld nonlinear conv. fails, last step %.3g s\n",
                s.stats.steps, s.stats.rhs_evals, s.stats.lin_rhs_evals, s.stats.jac_evals,
                s.stats.err_test_fails, s.stats.nonlin_conv_fails, s.stats.last_step);
  os << buf;
  std::snprintf(buf, sizeof(buf), "  wall time        %.3f s\n", s.wall_time_s);
  os << buf;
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
  return i + 1 < v.size() ? v[i] + (pos - i) * (v[i + 1] - v[i]) : v[i];
}

/// Prints the sweep summary from a finished file's /runs table; returns the number of failures.
long PrintSweepSummary(std::ostream& os, const std::string& path) {
  const io::RunFileReader r(path);
  std::map<std::string, long> reasons;
  std::vector<double> ex, xt, tk, wall;
  for (const io::RunRow& row : r.runs()) {
    reasons[row.status]++;
    wall.push_back(row.wall_time_s);
    if (std::string(row.status) != "ok") continue;
    ex.push_back(row.final_e_x);
    xt.push_back(row.final_x_tilde);
    tk.push_back(row.final_theta_k_rel_error);
  }
  const long total = static_cast<long>(r.runs().size());
  const long ok = reasons.count("ok") ? reasons["ok"] : 0;
  os << "atc sweep: " << path << "\n";
  os << "  runs             " << total << ", succeeded " << ok << " (" << Fmt("%.1f", 100.0 * ok / std::max(1L, total))
     << " %)\n";
  for (const auto& [reason, n] : reasons)
    if (reason != "ok") os << "  failed           " << n << " " << reason << "\n";
  auto line = [&](const char* name, const std::vector<double>& v, const char* unit) {
    os << "  " << name << "median " << Fmt("%.3g", Quantile(v, 0.5)) << "  p95 " << Fmt("%.3g", Quantile(v, 0.95))
       << "  max " << Fmt("%.3g", v.empty() ? NAN : *std::max_element(v.begin(), v.end())) << unit << "\n";
  };
  os << "  over the successful runs:\n";
  line("final |e_x|      ", ex, " px");
  line("final |x~|       ", xt, " px");
  line("theta_k^ rel err ", tk, "");
  line("wall time / run  ", wall, " s");
  return total - ok;
}

}  // namespace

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
  return os.str();
}

// ---- atc run

int RunCommand(const std::vector<std::string>& words, const std::string& command_line) {
  po::options_description opts("atc run options");
  opts.add_options()("help,h", "this help")("output,o", po::value<std::string>(), "HDF5 file to write (required)")
      ("force", "replace --output if it exists")("quiet,q", "no summary on stdout")
      ("from", po::value<std::string>(), "replay one run of a sweep file (with --run; no --config or overrides)")
      ("run", po::value<std::string>(), "with --from: the run index to replay");
  AddConfigOptions(opts);
  Args a;
  experiment::Config cfg;
  try {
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
      const long k = ParseCount("run", a.str("run"), 0);
      const io::RunFileReader in(a.str("from"));
      experiment::Config base;
      experiment::ApplyIni(base, in.meta().config, a.str("from") + ":/config");
      size_t slot = in.runs().size();
      for (size_t i = 0; i < in.runs().size(); ++i)
        if (in.runs()[i].run == k) slot = i;
      if (slot == in.runs().size())
        throw UsageError("--run " + std::to_string(k) + ": no such run in '" + a.str("from") + "'");
      cfg = experiment::ApplyDraws(base, in.meta().draw_names, in.draws(slot));
      cfg.sweep = experiment::SweepConfig{};
      cfg.output.save_trajectories = true;
    } else {
      if (a.has("run")) throw UsageError("--run goes with --from");
      cfg = LoadConfig(a);
    }
    experiment::Validate(cfg);
    io::CheckOutputPath(a.str("output"), a.has("force"));
  } catch (const UsageError& e) {
    std::cerr << "atc: error: " << e.what() << "\n";
    return kExitBadInput;
  } catch (const experiment::ConfigError& e) {
    std::cerr << "atc: error: " << e.what() << "\n";
    return kExitBadInput;
  } catch (const io::FileError& e) {
    std::cerr << "atc: error: " << e.what() << "\n";
    return kExitBadInput;
  }

  experiment::Simulator sim;
  experiment::RunResult result;
  sim.Run(cfg, result);
  io::WriteOptions wo;
  wo.command_line = command_line;
  wo.force = a.has("force");
  try {
    io::WriteRunFile(a.str("output"), cfg, {&result}, wo);
  } catch (const io::FileError& e) {
    std::cerr << "atc: error: " << e.what() << "\n";
    return kExitError;
  }
  if (!a.has("quiet")) PrintSummary(std::cout, cfg, result, a.str("output"));
  return result.summary.ok() ? kExitOk : kExitRunFailed;
}

// ---- atc sweep

int SweepCommand(const std::vector<std::string>& words, const std::string& command_line) {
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
    if (root) std::cerr << "atc: error: " << what << "\n";
    return kExitBadInput;
  };
  try {
    a = Parse(words, opts, false, true, "sweep");
    if (a.has("help")) {
      if (root)
        std::cout << "usage: atc sweep --config FILE --output OUT.h5 [options] [--section.key=value ...]\n"
                     "       mpirun -n K atc sweep ...   (the runs are shared among the ranks)\n\n"
                  << opts << "\n" << KeysHelp();
      return kExitOk;
    }
    if (!a.has("output")) throw UsageError("--output is required (the HDF5 file to write)");
    base = LoadConfig(a);
    if (a.has("runs")) base.sweep.runs = ParseCount("runs", a.str("runs"), 1);
    if (a.has("seed")) base.sweep.seed = static_cast<unsigned long long>(ParseCount("seed", a.str("seed"), 0));
    if (a.has("threads")) threads = static_cast<int>(ParseCount("threads", a.str("threads"), 1));
    if (threads > 1024) throw UsageError("--threads = " + std::to_string(threads) + ": at most 1024");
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
      shard = static_cast<int>(ParseCount("shard", s.substr(0, slash), 0));
      shards = static_cast<int>(ParseCount("shard", s.substr(slash + 1), 1));
      if (shard >= shards) throw UsageError("--shard = '" + s + "': expected I/K with 0 <= I < K");
    }
    if (base.sweep.runs <= 0)
      throw UsageError("sweep.runs must be > 0 for atc sweep (set [sweep] runs = N or pass --runs N)");
    experiment::Validate(base);
    meta = io::MakeMeta(base, shards > 1 ? "shard" : "sweep", command_line);
    meta.sweep_runs = base.sweep.runs;
    meta.sweep_seed = base.sweep.seed;
    meta.config_hash = experiment::ConfigHash(base);
    meta.draw_names = experiment::DrawNames(base);
    if (shards > 1) meta.shard = std::to_string(shard) + "/" + std::to_string(shards);
    expected = io::ShardRuns(base.sweep.runs, shard, shards);
  } catch (const UsageError& e) {
    return bad(e.what());
  } catch (const experiment::ConfigError& e) {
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
    const long failures = PrintSweepSummary(summary, a.str("output"));
    if (!a.has("quiet")) std::cout << summary.str();
    return mpi::Broadcast(failures > 0 ? kExitRunFailed : kExitOk);
  }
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

  SignalGuard signals;
  g_stop.store(false);
  experiment::SweepOptions opt;
  opt.threads = threads;
  opt.stop = &g_stop;
  long done = 0;
  try {
    done = experiment::RunSweep(base, todo, opt, [&](experiment::SweepRecord& rec) {
      store->Add(rec);
      progress.Update(!rec.result.summary.ok());
    });
    store->Commit();
  } catch (const std::exception& e) {
    progress.Finish();
    std::cerr << "atc: error: " << e.what() << " (completed runs are kept; fix the cause and pass --resume)\n";
    return kExitError;
  }
  progress.Finish();
  const long interrupted = mpi::SumAll(g_stop.load() && done < static_cast<long>(todo.size()) ? 1 : 0);
  mpi::Barrier();
  if (interrupted > 0) {
    if (root)
      std::cerr << "atc sweep: interrupted; the finished runs are in " << store->parts_dir()
                << "; run the same command with --resume to complete it\n";
    return kExitError;
  }
  int code = kExitOk;
  if (root) {
    try {
      store->Finish(meta.kind, expected, command_line);
      std::ostringstream summary;
      const long failures = PrintSweepSummary(summary, a.str("output"));
      if (!a.has("quiet")) std::cout << summary.str();
      code = failures > 0 ? kExitRunFailed : kExitOk;
    } catch (const io::FileError& e) {
      std::cerr << "atc: error: " << e.what() << "\n";
      code = kExitError;
    }
  }
  return mpi::Broadcast(code);
}

// ---- atc merge

int MergeCommand(const std::vector<std::string>& words, const std::string& command_line) {
  po::options_description opts("atc merge options");
  opts.add_options()("help,h", "this help")("force", "replace OUT.h5 if it exists")("quiet,q", "no summary");
  try {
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
    long runs = 0;
    {
      const io::RunFileReader first(inputs.front());
      runs = first.meta().sweep_runs;
      if (runs <= 0) throw io::FileError("'" + inputs.front() + "' is not part of a sweep");
    }
    std::vector<long> all(runs);
    for (long r = 0; r < runs; ++r) all[r] = r;
    io::MergeSweepFiles(inputs, a.positional.front(), "sweep", all, command_line, a.has("force"));
    std::ostringstream summary;
    const long failures = PrintSweepSummary(summary, a.positional.front());
    if (!a.has("quiet")) std::cout << summary.str();
    return failures > 0 ? kExitRunFailed : kExitOk;
  } catch (const UsageError& e) {
    std::cerr << "atc: error: " << e.what() << "\n";
    return kExitBadInput;
  } catch (const io::FileError& e) {
    std::cerr << "atc: error: " << e.what() << "\n";
    return kExitBadInput;
  } catch (const experiment::ConfigError& e) {
    std::cerr << "atc: error: " << e.what() << "\n";
    return kExitBadInput;
  }
}

}  // namespace atc::cli
