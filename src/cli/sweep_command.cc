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
#include "atc/experiment/simulation.h"
#include "atc/experiment/sweep.h"
#include "atc/io/hdf5_file.h"
#include "atc/io/sweep_store.h"
#include "atc/experiment/memory.h"
#include "atc/experiment/registry.h"
#include "analyze_report.h"
#include "identity_command.h"
#include "mpi_support.h"


namespace atc::cli {

namespace {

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

}  // namespace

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
    // With grids, sweep.runs is the draws per grid point; the file holds every run.
    const long total = experiment::SweepRuns(base);
    meta.sweep_runs = total;
    meta.sweep_seed = base.sweep.seed;
    meta.config_hash = experiment::ConfigHash(base);
    meta.draw_names = experiment::DrawNames(base);
    if (shards > 1) meta.shard = std::to_string(shard) + "/" + std::to_string(shards);
    {
      // Running: `threads` runs in memory and the index of runs; at the end, the merge reads
      // every run's /runs row (and one run's samples at a time).
      const double runs = static_cast<double>(total) / shards;
      const double running = std::min<double>(threads, runs) * experiment::RunBytes(base, base.output.verify) +
                             runs * experiment::kBytesPerIndexedRun;
      const double merging = runs * experiment::kBytesPerSweepMergeRun + experiment::RunBytes(base, false);
      experiment::RequireWithinBudget(
          std::max(running, merging), "this sweep",
          Fmt("%.0f", runs) + " runs of " + SamplesText(base) + ", " + std::to_string(threads) + " thread(s)");
    }
    expected = io::ShardRuns(total, shard, shards);
    if (a.has("config")) io::RefuseInputAsOutput(a.str("output"), {a.str("config")});
  } catch (const UsageError& e) {
    return bad(e.what());
  } catch (const experiment::ConfigError& e) {
    return bad(e.what());
  } catch (const io::FileError& e) {
    return bad(e.what());
  }
  // Whether --output is this sweep's, by --resume's rule, without running it (identity_command.cc).
  if (a.has("check-output")) return root ? CheckSweepOutput(a.str("output"), meta, expected) : kExitOk;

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

}  // namespace atc::cli
