// `atc sweep`: Monte Carlo over the [sweep] section, threads and MPI ranks, resumable.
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
#include "atc/experiment/memory.h"
#include "atc/experiment/parallel.h"
#include "atc/experiment/run_plan.h"
#include "atc/experiment/sweep.h"
#include "atc/io/hdf5_file.h"
#include "atc/io/sweep_store.h"
#include "identity_command.h"
#include "mpi_support.h"
#include "run_path.h"


namespace atc::cli {

namespace {

// ---- signals: SIGINT, SIGTERM and SIGHUP stop a sweep cleanly. No new run starts, the runs in
// flight are cancelled within one evaluation of their right-hand side (experiment/simulation.h)
// and not stored, the open batch is closed, and `--resume` completes the sweep.

std::atomic<bool> g_stop{false};
static_assert(std::atomic<bool>::is_always_lock_free, "the signal handler stores into it");
extern "C" void OnSignal(int) { g_stop.store(true); }

struct SignalGuard {
  static constexpr int kSignals[] = {SIGINT, SIGTERM, SIGHUP};
  SignalGuard() {
    struct sigaction sa {};
    sa.sa_handler = OnSignal;
    sigemptyset(&sa.sa_mask);
    for (int i = 0; i < 3; ++i) sigaction(kSignals[i], &sa, &old[i]);
  }
  ~SignalGuard() {
    for (int i = 0; i < 3; ++i) sigaction(kSignals[i], &old[i], nullptr);
  }
  struct sigaction old[3] {};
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


/// What the command line and the configuration say about the sweep, checked (input errors are
/// exit 2).
struct SweepSetup {
  Args a;
  experiment::RunPlan base;  ///< the base configuration with its [sweep] section, validated
  io::FileMeta meta;
  std::vector<long> expected;  ///< the runs of this shard
  int threads = 1;
  int shard = 0, shards = 1;
  double checkpoint = 1.0;
  FailOn fail_on = FailOn::kFailed;
};

/// The counts of --threads, --shard and --checkpoint-seconds, and the sweep's size.
void ParseCounts(SweepSetup* s, experiment::Config* base) {
  const Args& a = s->a;
  if (a.has("runs")) base->sweep.runs = ParseCount<long>("runs", a.str("runs"), 1, kMaxRuns);
  if (a.has("seed")) base->sweep.seed = ParseCount<unsigned long long>("seed", a.str("seed"), 0, kMaxSeed);
  if (a.has("threads")) s->threads = ParseCount<int>("threads", a.str("threads"), 1, kMaxThreads);
  if (a.has("checkpoint-seconds")) {
    char* end = nullptr;
    const std::string t = a.str("checkpoint-seconds");
    s->checkpoint = std::strtod(t.c_str(), &end);
    if (t.empty() || *end || !(s->checkpoint > 0) || !std::isfinite(s->checkpoint))
      throw UsageError("--checkpoint-seconds = '" + t + "': expected a number > 0");
  }
  if (a.has("shard")) {
    const std::string v = a.str("shard");
    const size_t slash = v.find('/');
    if (slash == std::string::npos) throw UsageError("--shard = '" + v + "': expected I/K with 0 <= I < K");
    s->shard = ParseCount<int>("shard", v.substr(0, slash), 0, kMaxShards - 1);
    s->shards = ParseCount<int>("shard", v.substr(slash + 1), 1, kMaxShards);
    if (s->shard >= s->shards) throw UsageError("--shard = '" + v + "': expected I/K with 0 <= I < K");
  }
  if (base->sweep.runs <= 0)
    throw UsageError("sweep.runs must be > 0 for atc sweep (set [sweep] runs = N or pass --runs N)");
}

/// Parses and checks the input: the configuration (its plan, made once), the file's metadata,
/// the runs of this shard and the memory they need. Throws UsageError, ConfigError, FileError.
void CheckInput(const std::vector<std::string>& words, const std::string& command_line, SweepSetup* s) {
  const po::options_description opts = CommandOptions("sweep");
  s->a = Parse(words, opts, false, true, "sweep");
  const Args& a = s->a;
  if (a.has("help")) return;
  s->fail_on = ParseFailOn(a);
  if (!a.has("output")) throw UsageError("--output is required (the HDF5 file to write)");
  experiment::Config base = LoadConfig(a);
  ParseCounts(s, &base);
  s->base = experiment::MakeRunPlan(base);
  const experiment::Config& cfg = s->base.config;
  s->meta = io::MakeMeta(cfg, *s->base.model, s->shards > 1 ? "shard" : "sweep", command_line, BuildProvenance(cfg.controller.type));
  // With grids, sweep.runs is the draws per grid point; the file holds every run.
  const long total = experiment::SweepRuns(cfg);
  s->meta.sweep_runs = total;
  s->meta.sweep_seed = cfg.sweep.seed;
  s->meta.config_hash = experiment::ConfigHash(cfg);
  s->meta.draw_names = experiment::DrawNames(cfg);
  if (s->shards > 1) s->meta.shard = std::to_string(s->shard) + "/" + std::to_string(s->shards);
  {
    // Running: `threads` runs in memory and the index of runs; at the end, the merge reads
    // every run's /runs row (and one run's samples at a time).
    const double runs = static_cast<double>(total) / s->shards;
    const double running =
        std::min<double>(s->threads, runs) * experiment::RunBytes(cfg, *s->base.model, cfg.output.verify) +
        runs * experiment::kBytesPerIndexedRun;
    const double merging = runs * experiment::kBytesPerSweepMergeRun + experiment::RunBytes(cfg, *s->base.model, false);
    experiment::RequireWithinBudget(
        std::max(running, merging), "this sweep",
        Fmt("%.0f", runs) + " runs of " + SamplesText(cfg) + ", " + std::to_string(s->threads) + " thread(s)");
  }
  s->expected = io::ShardRuns(total, s->shard, s->shards);
  if (a.has("config")) io::RefuseInputAsOutput(a.str("output"), {a.str("config")});
}

/// The summary of the finished file on stdout (rank 0), and the sweep's exit code.
int PrintOutcome(const SweepSetup& s) {
  std::ostringstream summary;
  const SweepOutcome outcome = PrintSweepSummary(summary, s.a.str("output"));
  if (!s.a.has("quiet")) std::cout << summary.str();
  return ApplyFailOn(outcome.exit_code(), s.fail_on);
}

/// Runs this rank's share of the runs the parts folder does not hold yet into the store.
/// Returns kContinue when they are all done, or the exit code (the store closed and kept).
int RunInto(const SweepSetup& s, io::SweepStore& store, const std::set<long>& completed) {
  std::vector<long> todo;
  long position = 0;
  for (long r : s.expected) {
    if (completed.count(r)) continue;
    if (position++ % mpi::size() == mpi::rank()) todo.push_back(r);
  }
  const long already = static_cast<long>(
      std::count_if(s.expected.begin(), s.expected.end(), [&](long r) { return completed.count(r) > 0; }));
  Progress progress(static_cast<long>(s.expected.size()), already, s.a.has("quiet") || mpi::rank() != 0);

  experiment::SweepOptions opt;
  opt.threads = s.threads;
  opt.stop = &g_stop;
  if (s.base.config.output.verify)
    opt.process = [](const experiment::RunPlan& plan, experiment::SweepRecord& rec) {
      rec.verdict = analysis::VerifyResult(plan, rec.result);
    };
  long done = 0;
  bool store_failed = false;
  try {
    done = experiment::RunSweep(s.base.config, todo, opt, [&](experiment::SweepRecord& rec) {
      try {
        store.Add(rec);
      } catch (...) {
        store_failed = true;
        throw;
      }
      progress.Update(!rec.result.summary.ok());
    });
    store.Commit();
  } catch (const std::exception& e) {
    // Not a run's failure (that is the run's result): a write, or a thread that could not start.
    // The runs that finished are in the open batch, which is closed and kept (not after a failed
    // write: that batch may hold half a row, and is dropped). Nothing of the sweep's identity
    // caused it, so --resume after fixing the cause (space, --threads) completes it.
    if (!store_failed) {
      try {
        store.Commit();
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
    if (mpi::rank() == 0)
      std::cerr << "atc sweep: interrupted; the finished runs are in " << OneLine(store.parts_dir())
                << "; run the same command with --resume to complete it\n";
    return kExitError;
  }
  return kContinue;
}

}  // namespace

// ---- atc sweep

int SweepCommand(const std::vector<std::string>& words, const std::string& command_line) {
  const bool root = mpi::rank() == 0;
  auto bad = [&](const std::string& what) {
    if (root) std::cerr << "atc: error: " << OneLine(what) << "\n";
    return kExitBadInput;
  };
  SweepSetup s;
  s.threads = mpi::active() ? 1 : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  try {
    CheckInput(words, command_line, &s);
  } catch (const UsageError& e) {
    return bad(e.what());
  } catch (const experiment::ConfigError& e) {
    return bad(e.what());
  } catch (const io::FileError& e) {
    return bad(e.what());
  }
  if (s.a.has("help")) {
    if (root)
      std::cout << "usage: atc sweep --config FILE --output OUT.h5 [options] [--section.key=value ...]\n"
                   "       mpirun -n K atc-mpi sweep ...   (the runs are shared among the ranks)\n\n"
                << CommandOptions("sweep") << "\n" << KeysHelp();
    return kExitOk;
  }
  // Whether --output is this sweep's, by --resume's rule, without running it (identity_command.cc).
  if (s.a.has("check-output")) return root ? CheckSweepOutput(s.a.str("output"), s.meta, s.expected) : kExitOk;

  io::SweepStore::Options so;
  so.resume = s.a.has("resume");
  so.force = s.a.has("force");
  so.checkpoint_seconds = s.checkpoint;
  so.writer_id = "r" + std::to_string(mpi::rank());
  const std::string output = s.a.str("output");
  // Killed after publishing the result but before tidying up: the sweep is done.
  int finished = root && so.resume && io::SweepStore::AlreadyFinished(output, s.meta) ? 1 : 0;
  if (mpi::Broadcast(finished)) return mpi::Broadcast(root ? PrintOutcome(s) : 0);
  // From here on SIGINT, SIGTERM and SIGHUP stop the sweep cleanly: one that arrives while the
  // parts folder is being created or read stops the sweep before its first run, resumable.
  g_stop.store(false);
  SignalGuard signals;
  // Rank 0 checks the output, takes the lock and creates the parts folder; then the others join.
  std::unique_ptr<io::SweepStore> store;
  int opened = 1;
  std::string open_error;
  if (root) {
    try {
      store = std::make_unique<io::SweepStore>(output, s.meta, s.base.config, s.base.time, so);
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
    store = std::make_unique<io::SweepStore>(output, s.meta, s.base.config, s.base.time, so);
  }
  std::set<long> completed;
  try {
    completed = store->CompletedRuns();
  } catch (const io::FileError& e) {
    return bad(e.what());
  }
  mpi::Barrier();
  if (const int code = RunInto(s, *store, completed); code != kContinue) return code;
  int code = kExitOk;
  if (root) {
    try {
      store->Finish(s.meta.kind, s.expected, command_line);
      code = PrintOutcome(s);
    } catch (const io::FileError& e) {
      std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
      code = kExitError;
    }
  }
  return mpi::Broadcast(code);
}

}  // namespace atc::cli
