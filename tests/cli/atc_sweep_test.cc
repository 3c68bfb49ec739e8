// End-to-end tests of `atc sweep`, `atc merge` and `atc run --from`: determinism over threads,
// MPI ranks, shards and resumption; crash safety under SIGKILL and SIGINT; failure statuses.
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>
#include <sstream>
#include <thread>
#include <array>
#include <random>

#include <gtest/gtest.h>

#include "../scratch_dir.h"
#include "atc/io/hdf5_file.h"
#include "../run_file.h"

namespace {

const std::string kAtc = ATC_BINARY;
const std::string kAtcMpi = ATC_MPI_BINARY;  // empty when built without MPI
// A short Monte Carlo over both initial estimates: 24 runs of 2 s at 50 Hz, two of which diverge.
const std::string kSweep =
    " --runs 24 --solver.t_final=2 --output.rate_hz=50 --sweep.seed=2020"
    " '--sweep.initial.theta_d_hat=factor uniform 0.2 1.8' '--sweep.initial.theta_k_hat=factor uniform 0.2 1.8'";

int Shell(const std::string& cmd) {
  const int status = std::system(cmd.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

bool Exists(const std::string& p) {
  struct stat st {};
  return stat(p.c_str(), &st) == 0;
}

bool SameValues(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i)
    if (!(a[i] == b[i] || (std::isnan(a[i]) && std::isnan(b[i])))) return false;
  return true;
}

/// Same data bit for bit: every trajectory, every draw, every /runs field but the wall time.
void ExpectSameData(const std::string& a_path, const std::string& b_path) {
  const atc::testing::RunFile a = atc::testing::ReadRunFile(a_path), b = atc::testing::ReadRunFile(b_path);
  ASSERT_EQ(a.runs.size(), b.runs.size()) << a_path << " vs " << b_path;
  EXPECT_EQ(a.time, b.time);
  EXPECT_EQ(a.meta.config_hash, b.meta.config_hash);
  ASSERT_EQ(a.trajectories.size(), b.trajectories.size());
  for (const auto& [name, d] : a.trajectories) {
    EXPECT_EQ(d.shape, b.trajectories.at(name).shape) << name;
    EXPECT_TRUE(SameValues(d.data, b.trajectories.at(name).data)) << name << ": " << a_path << " vs " << b_path;
  }
  for (size_t r = 0; r < a.runs.size(); ++r) {
    // Field by field, bit for bit: a memcmp of the whole struct would compare its padding, which
    // H5Dread never writes (indeterminate: it differed under ASan, whose malloc fills memory).
    const atc::io::RunRow &x = a.runs[r], &y = b.runs[r];
    std::string differ;
#define ATC_SAME_FIELD(f) \
  if (std::memcmp(&x.f, &y.f, sizeof(x.f)) != 0) differ += " " #f;
    ATC_SAME_FIELD(run) ATC_SAME_FIELD(status) ATC_SAME_FIELD(message) ATC_SAME_FIELD(t_end) ATC_SAME_FIELD(seed)
    ATC_SAME_FIELD(steps) ATC_SAME_FIELD(rhs_evals) ATC_SAME_FIELD(lin_rhs_evals) ATC_SAME_FIELD(jac_evals)
    ATC_SAME_FIELD(err_test_fails) ATC_SAME_FIELD(nonlin_iters) ATC_SAME_FIELD(nonlin_conv_fails)
    ATC_SAME_FIELD(last_step) ATC_SAME_FIELD(final_position_error) ATC_SAME_FIELD(V0) ATC_SAME_FIELD(V_end)
    ATC_SAME_FIELD(max_V_increase) ATC_SAME_FIELD(max_V_rate_claimed) ATC_SAME_FIELD(max_V_rate)
    ATC_SAME_FIELD(peak_tau) ATC_SAME_FIELD(convergence_time) ATC_SAME_FIELD(control_effort) ATC_SAME_FIELD(verified)
    ATC_SAME_FIELD(failed_checks) ATC_SAME_FIELD(identity_residual) ATC_SAME_FIELD(outside_theory) ATC_SAME_FIELD(method)
#undef ATC_SAME_FIELD
    EXPECT_EQ(differ, "") << "row " << r << " of " << a_path << " vs " << b_path;
    EXPECT_EQ(a.draws[r], b.draws[r]) << "draws of row " << r;
  }
}

class AtcSweepTest : public atc::testing::ScratchDirTest {
 protected:
  int Atc(const std::string& args) const {
    return Shell(kAtc + " " + args + " >>'" + dir_ + "/log' 2>&1 </dev/null");
  }
  std::string Log() const { return atc::testing::Slurp(dir_ + "/log"); }
  /// The uninterrupted reference sweep.
  std::string Reference() {
    const std::string ref = Path("ref.h5");
    if (!Exists(ref)) {
      EXPECT_EQ(Atc("sweep -q --threads 1 -o " + ref + kSweep), 3) << Log();
    }
    return ref;
  }
};

TEST_F(AtcSweepTest, SameResultsOnOneAndTwoThreads) {
  const std::string ref = Reference();
  ASSERT_EQ(Atc("sweep -q --threads 2 -o " + Path("t2.h5") + kSweep), 3) << Log();
  ExpectSameData(ref, Path("t2.h5"));
  const atc::testing::RunFile f = atc::testing::ReadRunFile(ref);
  EXPECT_EQ(f.meta.sweep_runs, 24);
  EXPECT_EQ(f.meta.draw_names.size(), 9u);
  EXPECT_EQ(f.trajectories.at("theta_k_hat").shape, (std::vector<size_t>{24, 101, 4}));
  for (size_t r = 0; r < f.runs.size(); ++r) EXPECT_EQ(f.runs[r].run, static_cast<int64_t>(r));
}

// ASAN_OPTIONS=detect_leaks=0: under the sanitizers, LeakSanitizer reports OpenMPI's own
// allocations at exit (its MCA components, never freed by MPI_Finalize) and aborts the rank.
const std::string kMpirun =
    "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 ASAN_OPTIONS=detect_leaks=0 mpirun --oversubscribe ";
#if defined(__SANITIZE_ADDRESS__)
constexpr int kSlowdown = 5;  // the sanitized build runs about 5x slower
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
constexpr int kSlowdown = 5;
#else
constexpr int kSlowdown = 1;
#endif
#else
constexpr int kSlowdown = 1;
#endif

TEST_F(AtcSweepTest, SameResultsOnOneAndThreeMpiRanks) {
  if (kAtcMpi.empty()) GTEST_SKIP() << "built without MPI (ATC_WITH_MPI=OFF): no atc-mpi";
  if (Shell("command -v mpirun >/dev/null") != 0) GTEST_SKIP() << "mpirun is not installed";
  const std::string ref = Reference();
  for (int n : {1, 3}) {
    const std::string out = Path("mpi" + std::to_string(n) + ".h5");
    Shell(kMpirun + "-n " + std::to_string(n) + " " + kAtcMpi + " sweep -q -o " + out + kSweep + " >>'" + dir_ +
          "/log' 2>&1 </dev/null");
    ASSERT_TRUE(Exists(out)) << Log();
    ExpectSameData(ref, out);
  }
}

// atc itself has no MPI: started as 2 of 2 processes, each would run the whole sweep. It says to
// use atc-mpi and writes nothing.
TEST_F(AtcSweepTest, AtcWithoutMpiRefusesSeveralMpiProcesses) {
  if (Shell("command -v mpirun >/dev/null") != 0) GTEST_SKIP() << "mpirun is not installed";
  const std::string out = Path("no-mpi.h5");
  EXPECT_NE(Shell(kMpirun + "-n 2 " + kAtc + " sweep -q -o " + out + kSweep + " >>'" + dir_ + "/log' 2>&1 </dev/null"), 0);
  EXPECT_NE(Log().find("this atc is built without MPI: run atc-mpi under mpirun"), std::string::npos) << Log();
  EXPECT_FALSE(Exists(out));
  EXPECT_FALSE(Exists(out + ".parts"));
}

// atc-mpi run/merge/analyze under mpirun -n 2: every rank did the whole job (and raced to write
// the same output). Only sweep shares work among ranks; the others refuse, one line, no file.
TEST_F(AtcSweepTest, OnlySweepRunsOnSeveralMpiRanks) {
  if (kAtcMpi.empty()) GTEST_SKIP() << "built without MPI (ATC_WITH_MPI=OFF): no atc-mpi";
  if (Shell("command -v mpirun >/dev/null") != 0) GTEST_SKIP() << "mpirun is not installed";
  const std::string ref = Reference();
  const struct {
    const char* what;
    std::string args, out;
  } cases[] = {
      {"run", "run -q -o " + Path("r.h5") + " --solver.t_final=0.1", Path("r.h5")},
      {"merge", "merge -q " + Path("m.h5") + " " + ref, Path("m.h5")},
      {"analyze", "analyze -q " + ref + " --json " + Path("a.json"), Path("a.json")},
  };
  for (const auto& c : cases) {
    const std::string log = dir_ + "/log-" + c.what;
    EXPECT_NE(Shell(kMpirun + "-n 2 " + kAtcMpi + " " + c.args + " >'" + log + "' 2>&1 </dev/null"), 0) << c.what;
    std::ifstream in(log);
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    size_t lines = 0;
    for (size_t at = 0; (at = text.find("atc: error: atc ", at)) != std::string::npos; ++at) ++lines;
    EXPECT_EQ(lines, 1u) << c.what << ": " << text;
    EXPECT_NE(text.find("under mpirun it needs -n 1"), std::string::npos) << c.what << ": " << text;
    EXPECT_FALSE(Exists(c.out)) << c.what;
  }
}

TEST_F(AtcSweepTest, ReplayOfOneRunEqualsItsRow) {
  const std::string ref = Reference();
  const atc::testing::RunFile f = atc::testing::ReadRunFile(ref);
  for (int k : {0, 7, 23}) {
    const std::string one = Path("one" + std::to_string(k) + ".h5");
    Atc("run -q --from " + ref + " --run " + std::to_string(k) + " -o " + one);
    const atc::testing::RunFile g = atc::testing::ReadRunFile(one);
    for (const auto& [name, d] : f.trajectories) {
      const size_t per_run = d.data.size() / 24;
      const std::vector<double> row(d.data.begin() + k * per_run, d.data.begin() + (k + 1) * per_run);
      EXPECT_TRUE(SameValues(row, g.trajectories.at(name).data)) << name << " of run " << k;
    }
    EXPECT_STREQ(g.runs[0].status, f.runs[k].status);
    EXPECT_EQ(g.runs[0].steps, f.runs[k].steps);
  }
  EXPECT_EQ(Atc("run -q --from " + ref + " --run 24 -o " + Path("none.h5")), 2);
  EXPECT_EQ(Atc("run -q --from " + ref + " --run 1 --controller.kp=2 -o " + Path("none.h5")), 2);
  EXPECT_FALSE(Exists(Path("none.h5")));
}

/// Starts a sweep, sends `sig` after `delay`, and returns its exit code.
/// Whether process `pid` has handlers for both SIGINT and SIGTERM (Linux: the SigCgt mask of
/// /proc/PID/status), as atc sweep has once it installed its own. Both: /bin/sh (dash), which
/// the pid is until its exec, catches SIGINT but not SIGTERM.
bool CatchesIntAndTerm(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  const unsigned long long both = (1ull << (SIGINT - 1)) | (1ull << (SIGTERM - 1));
  for (std::string line; std::getline(in, line);)
    if (line.rfind("SigCgt:", 0) == 0) return (std::stoull(line.substr(7), nullptr, 16) & both) == both;
  return false;
}

/// Runs cmd, sends it `sig` `delay` after it started or, for SIGINT and SIGTERM, `delay` after
/// it installed its handler (atc sweep does so before it touches the output): the delay alone
/// raced atc's start on a loaded machine, and a signal before the handler kills any process.
/// SIGHUP waits for the same moment: atc sweep installs its three handlers together. If
/// `seconds_to_exit` is given, it receives the time from the signal to the process's end.
int Interrupt(const std::string& cmd, int sig, std::chrono::milliseconds delay, double* seconds_to_exit = nullptr) {
  const pid_t pid = fork();
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", ("exec " + cmd).c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  if (sig == SIGINT || sig == SIGTERM || sig == SIGHUP) {
    const auto limit = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    for (;;) {
      siginfo_t info{};  // still running? (WNOWAIT: leave the exit status to waitpid below)
      if (waitid(P_PID, static_cast<id_t>(pid), &info, WEXITED | WNOHANG | WNOWAIT) != 0 || info.si_pid != 0) break;
      if (CatchesIntAndTerm(pid) || std::chrono::steady_clock::now() > limit) break;
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
  }
  std::this_thread::sleep_for(delay);
  kill(pid, sig);
  const auto sent = std::chrono::steady_clock::now();
  int status = 0;
  waitpid(pid, &status, 0);
  if (seconds_to_exit) *seconds_to_exit = std::chrono::duration<double>(std::chrono::steady_clock::now() - sent).count();
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

/// kill -9, SIGINT and SIGTERM at 12 random moments of one sweep (a fixed-seed generator picks
/// the signal and the delay): after each, what is on disk reads, and the last --resume ends with
/// the same data as an uninterrupted sweep.
TEST_F(AtcSweepTest, RepeatedlyKilledSweepResumesToTheSameData) {
  // 1200 runs: long enough for 12 interruptions of 30-150 ms with margin (600 ran out of work
  // after about 12 once the solver got twice as fast).
  const std::string sweep = " --runs 1200 --solver.t_final=3 --output.rate_hz=20 --sweep.seed=5"
                            " '--sweep.initial.theta_k_hat=factor uniform 0.5 1.5'";
  const std::string ref = Path("kill_ref.h5");
  const int ref_code = Atc("sweep -q --threads 2 -o " + ref + sweep);  // 3 if some runs fail
  ASSERT_TRUE(ref_code == 0 || ref_code == 3) << Log();
  const std::string out = Path("killed.h5");
  std::mt19937 rng(1234);
  int kills = 0, clean_stops = 0;
  for (int round = 0; round < 12; ++round) {
    const int sig = std::array<int, 3>{SIGKILL, SIGINT, SIGTERM}[rng() % 3];
    const auto delay = std::chrono::milliseconds(30 + rng() % 120);
    const std::string cmd = kAtc + " sweep -q --threads 2 --checkpoint-seconds 0.05 --resume -o " + out + sweep +
                            " >>'" + dir_ + "/log' 2>&1 </dev/null";
    const int code = Interrupt(cmd, sig, delay);
    if (code == ref_code) break;  // it finished (or got as far as publishing its file) before the signal
    if (sig == SIGKILL) {
      EXPECT_EQ(code, 128 + SIGKILL);
      ++kills;
    } else {
      EXPECT_EQ(code, 1) << Log();  // stopped cleanly, resumable
      ++clean_stops;
    }
    if (Exists(out)) break;  // killed after publishing the output, before removing its parts
    EXPECT_EQ(Shell("for f in '" + out + ".parts'/batch-*.h5; do [ -e \"$f\" ] || continue; h5ls \"$f\"/runs >/dev/null || exit 1; done"), 0)
        << "round " << round;
  }
  std::printf("[ measured ] interruptions: %d kill -9, %d SIGINT/SIGTERM\n", kills, clean_stops);
  EXPECT_GE(kills + clean_stops, 10);
  if (Exists(out + ".parts")) {
    // A parts folder with a finished batch is refused without --resume. One without (every
    // signal came before the first batch closed, as on a loaded machine under ASan: 12 of 12
    // once) holds no run to lose, and a sweep without --resume starts afresh over it.
    const bool finished = Shell("ls '" + out + ".parts'/batch-*.h5 >/dev/null 2>&1") == 0;
    std::printf("[ measured ] the parts folder holds %s\n", finished ? "finished batches" : "no finished batch");
    if (!Exists(out) && finished) {
      EXPECT_EQ(Atc("sweep -q -o " + out + sweep), 2) << "an interrupted sweep needs --resume";
    }
    EXPECT_EQ(Atc("sweep -q --resume -o " + out + sweep), ref_code) << Log();
  }
  EXPECT_FALSE(Exists(out + ".parts"));
  ExpectSameData(ref, out);
}

TEST_F(AtcSweepTest, InterruptedSweepStopsCleanlyAndResumes) {
  // 240 runs (about 0.8 s on one thread), so that the signal, 150 ms after atc installed its
  // handler, lands mid-sweep. With kSweep (0.1 s in all) the sweep used to finish first, and the
  // test then checked nothing.
  const std::string sweep = " --runs 240 --solver.t_final=2 --output.rate_hz=50 --sweep.seed=2020"
                            " '--sweep.initial.theta_d_hat=factor uniform 0.2 1.8'";
  const std::string ref = Path("int_ref.h5");
  const int ref_code = Atc("sweep -q --threads 1 -o " + ref + sweep);
  ASSERT_TRUE(ref_code == 0 || ref_code == 3) << Log();
  // Delay 0: the signal comes while the parts folder is being created, before the first run.
  for (const auto& [sig, ms] :
       {std::pair{SIGINT, 150}, std::pair{SIGTERM, 150}, std::pair{SIGHUP, 150}, std::pair{SIGINT, 0}}) {
    const std::string out = Path("int" + std::to_string(sig) + "_" + std::to_string(ms) + ".h5");
    const std::string cmd = kAtc + " sweep -q --threads 1 -o " + out + sweep + " >>'" + dir_ + "/log' 2>&1 </dev/null";
    ASSERT_EQ(Interrupt(cmd, sig, std::chrono::milliseconds(ms)), 1) << "signal " << sig << " after " << ms << " ms\n" << Log();
    EXPECT_NE(Log().find("--resume"), std::string::npos);
    EXPECT_FALSE(Exists(out)) << "an interrupted sweep published its file";
    EXPECT_EQ(Atc("sweep -q --resume -o " + out + sweep), ref_code) << Log();
    ExpectSameData(ref, out);
  }
}

/// issue 22 §3: SIGINT, SIGTERM and SIGHUP each stop a sweep whose runs are stuck in long
/// integrations within a bounded time, and keep its finished runs; the runs in flight are
/// cancelled and not stored (a resumed sweep runs them again). experiments/robustness/torque.ini
/// (gains that the torque limits allow) with a grid over actuator.rate_hz: runs 0, 2, 4 are
/// continuous (0.5 s each), runs 1, 3, 5 hold the torque at 1 kHz with rtol = atol = 1e-12 for
/// 300 s (300,000 restarts: minutes each). Before, a sweep waited for its runs in flight to
/// finish (SIGINT, SIGTERM: minutes), and SIGHUP killed it (exit 129, its open batch lost).
TEST_F(AtcSweepTest, EachStopSignalStopsASweepOfStuckRunsInBoundedTime) {
  const std::string sweep = " -q --threads 2 --runs 3 --checkpoint-seconds 0.05 --config '" + std::string(ATC_SOURCE_DIR) +
                            "/experiments/robustness/torque.ini' --solver.t_final=300 --output.rate_hz=1"
                            " --solver.rtol=1e-12 --solver.atol=1e-12 --solver.max_steps=100000000"
                            " '--sweep.actuator.rate_hz=grid 0 1000'";
  for (const int sig : {SIGINT, SIGTERM, SIGHUP}) {
    const std::string out = Path("stuck" + std::to_string(sig) + ".h5");
    const std::string cmd = kAtc + " sweep -o " + out + sweep + " >>'" + dir_ + "/log' 2>&1 </dev/null";
    double seconds = -1;
    // 3 s after the handlers are installed (5 times that under the sanitizers): the quick runs
    // are done, both threads are in long runs.
    ASSERT_EQ(Interrupt(cmd, sig, std::chrono::milliseconds(3000 * kSlowdown), &seconds), 1) << "signal " << sig << "\n" << Log();
    std::printf("[ measured ] signal %d to exit: %.3f s (runs in flight: two of minutes each)\n", sig, seconds);
    EXPECT_LT(seconds, 10.0) << "signal " << sig;
    EXPECT_FALSE(Exists(out));
    std::vector<long> stored;
    const std::string list = Path("batches");
    ASSERT_EQ(Shell("ls '" + out + ".parts' | grep '^batch-.*\\.h5$' > '" + list + "' || true"), 0);
    std::ifstream in(list);
    for (std::string name; std::getline(in, name);) {
      const atc::io::RunFileReader batch(out + ".parts/" + name);
      for (const atc::io::RunRow& row : batch.runs()) {
        stored.push_back(row.run);
        EXPECT_STREQ(row.status, "ok") << "run " << row.run;
      }
    }
    for (long r : stored) EXPECT_EQ(r % 2, 0) << "run " << r << " (1 kHz hold) was stored: it was in flight";
    EXPECT_FALSE(stored.empty()) << "the finished runs were not kept\n" << Log();
  }
}

TEST_F(AtcSweepTest, ASecondSweepOnTheSameOutputRefuses) {
  const std::string out = Path("busy.h5");
  // Long enough (about 1.5 s on one thread) that the first sweep still holds the lock when the
  // second starts, with margin: at 40 runs it took 0.15 s once the solver got faster, and the
  // test raced under ctest -j2.
  constexpr int kRuns = 400;
  const std::string slow = " --runs " + std::to_string(kRuns) +
                           " --solver.t_final=10 --output.rate_hz=10 '--sweep.controller.kp=uniform 0.9 1.1'";
  const pid_t pid = fork();
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", ("exec " + kAtc + " sweep -q --threads 1 -o " + out + slow + " >/dev/null 2>&1").c_str(),
          static_cast<char*>(nullptr));
    _exit(127);
  }
  for (int i = 0; i < 100 && !Exists(out + ".parts/lock"); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_EQ(Atc("sweep -q --resume -o " + out + slow), 2);
  EXPECT_NE(Log().find("another sweep is writing"), std::string::npos) << Log();
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);  // the first one is unharmed
  EXPECT_EQ(atc::testing::ReadRunFile(out).runs.size(), static_cast<size_t>(kRuns));
}

TEST_F(AtcSweepTest, ThreeShardsMergeToTheUnshardedSweep) {
  const std::string ref = Reference();
  std::string shards;
  for (int i = 0; i < 3; ++i) {
    const std::string s = Path("shard" + std::to_string(i) + ".h5");
    Atc("sweep -q --shard " + std::to_string(i) + "/3 -o " + s + kSweep);
    ASSERT_TRUE(Exists(s)) << Log();
    EXPECT_EQ(atc::testing::ReadRunFile(s).meta.shard, std::to_string(i) + "/3");
    shards += " " + s;
  }
  EXPECT_EQ(Atc("merge -q " + Path("merged.h5") + shards), 3) << Log();
  ExpectSameData(ref, Path("merged.h5"));
  // Missing, overlapping and foreign shards are refused, and nothing is written.
  EXPECT_EQ(Atc("merge -q " + Path("bad.h5") + " " + Path("shard0.h5") + " " + Path("shard1.h5")), 2);
  EXPECT_EQ(Atc("merge -q " + Path("bad.h5") + shards + " " + Path("shard1.h5")), 2);
  // (Another seed: --seed with --sweep.seed on one command line is refused, so the key is changed.)
  std::string foreign = kSweep;
  foreign.replace(foreign.find("--sweep.seed=2020"), 17, "--sweep.seed=9");
  Atc("sweep -q --shard 2/3 -o " + Path("foreign.h5") + foreign);
  EXPECT_EQ(Atc("merge -q " + Path("bad.h5") + " " + Path("shard0.h5") + " " + Path("shard1.h5") + " " +
                Path("foreign.h5")),
            2);
  EXPECT_NE(Log().find("another sweep"), std::string::npos);
  EXPECT_FALSE(Exists(Path("bad.h5")));
}

TEST_F(AtcSweepTest, ForcedFailuresGetTheirStatusesAndTheSweepCompletes) {
  struct Case {
    std::string args, status;
  };
  const std::vector<Case> cases = {
      {"'--sweep.solver.max_steps=uniform 100 300'", "CV_TOO_MUCH_WORK"},
      {"'--sweep.controller.kp=uniform 100 200' --allow-unstable-gains", "diverged"},
      {"'--sweep.trajectory.omega=uniform 3.999 4.001'"
       " '--initial.theta_d_hat=4.00939737271433 1.2705026394589243 1.2413282344942416 1.7358727963023646 0.999468328420663'"
       " '--initial.theta_k_hat=682.1978801036171 250.52405815654228 890.5751209761698 847.9736275236658'",
       "singular_jacobian_estimate"},
      {"'--sweep.controller.kp=uniform 100 200'", "invalid_config"},
      // issue 22 §3: an exception inside a run (TESTING ONLY solver.fault = throw) is its result.
      {"--solver.fault=throw '--sweep.solver.fault_time=uniform 0 1'", "internal_error"},
  };
  int i = 0;
  for (const Case& c : cases) {
    const std::string out = Path("fail" + std::to_string(i++) + ".h5");
    EXPECT_EQ(Atc("sweep -q --runs 3 --solver.t_final=2 --output.rate_hz=10 -o " + out + " " + c.args), 3) << Log();
    const atc::testing::RunFile f = atc::testing::ReadRunFile(out);
    ASSERT_EQ(f.runs.size(), 3u);
    for (const auto& row : f.runs) EXPECT_EQ(std::string(row.status), c.status) << c.args;
    if (c.status == "internal_error") {  // no samples: NaN in the file; the message says what happened
      for (const auto& row : f.runs) EXPECT_NE(std::string(row.message).find("solver.fault = throw"), std::string::npos);
      for (const auto& [name, d] : f.trajectories)
        for (double v : d.data) ASSERT_TRUE(std::isnan(v)) << name;
    }
  }
}

TEST_F(AtcSweepTest, SummaryModeKeepsOnlyTheRunsTable) {
  ASSERT_EQ(Atc("sweep -q --output.save=summary -o " + Path("s.h5") + kSweep), 3) << Log();
  const atc::testing::RunFile f = atc::testing::ReadRunFile(Path("s.h5"));
  EXPECT_TRUE(f.trajectories.empty());
  EXPECT_EQ(f.runs.size(), 24u);
  const atc::testing::RunFile ref = atc::testing::ReadRunFile(Reference());
  for (size_t r = 0; r < 24; ++r) EXPECT_EQ(f.Figure(r, "final_e_x"), ref.Figure(r, "final_e_x"));
}

TEST_F(AtcSweepTest, BadSweepArgumentsExitTwoAndWriteNothing) {
  for (const std::string args : {"--threads 0", "--shard 3/2", "--shard 1", "--runs 0", "--runs -5", "--seed x",
                                 "--checkpoint-seconds 0", "'--sweep.controller.kp=uniform 2 1'",
                                 "'--sweep.solver.method=uniform 0 1'"}) {
    EXPECT_EQ(Atc("sweep -q -o " + Path("bad.h5") + kSweep + " " + args), 2) << args;
    EXPECT_FALSE(Exists(Path("bad.h5"))) << args;
    EXPECT_FALSE(Exists(Path("bad.h5.parts"))) << args;
  }
  EXPECT_EQ(Atc("sweep -q -o " + Path("bad.h5")), 2);  // no [sweep] runs
}

}  // namespace

// ---- grid sweeps

// 2 x 2 grid points (controller.kp; controller.projection, a word key) times 3 draws of
// theta_k^(0), within both projection sets: 12 runs of 2 s at 50 Hz.
const std::string kGridSweep =
    " --runs 3 --solver.t_final=2 --output.rate_hz=50 --sweep.seed=2021 --controller.projection=box"
    " '--initial.theta_k_hat=400 480 500 600' '--sweep.initial.theta_k_hat=factor uniform 0.95 1.05'"
    " '--sweep.controller.kp=grid 0.5 1' '--sweep.controller.projection=grid box ratio_wedge'";

std::string Num(double v) {
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%.17g", v);
  return buf;
}

/// Run k of the file at `path` (one row of every trajectory).
std::vector<double> Row(const atc::testing::Dataset& d, size_t runs, size_t k) {
  const size_t per_run = d.data.size() / runs;
  return std::vector<double>(d.data.begin() + k * per_run, d.data.begin() + (k + 1) * per_run);
}

TEST_F(AtcSweepTest, GridSweepEqualsItsRunsOneByOneAndIsPaired) {
  const std::string ref = Path("grid.h5");
  ASSERT_EQ(Atc("sweep -q --threads 2 -o " + ref + kGridSweep), 0) << Log();
  const atc::testing::RunFile f = atc::testing::ReadRunFile(ref);
  ASSERT_EQ(f.runs.size(), 12u);
  EXPECT_EQ(f.meta.sweep_runs, 12);
  EXPECT_EQ(f.meta.draw_names, (std::vector<std::string>{"controller.kp", "controller.projection", "initial.theta_k_hat[0]",
                                                         "initial.theta_k_hat[1]", "initial.theta_k_hat[2]",
                                                         "initial.theta_k_hat[3]"}));
  EXPECT_NE(f.meta.config.find("controller.projection = grid box ratio_wedge"), std::string::npos);
  for (size_t k = 0; k < 12; ++k) {
    const std::vector<double>& d = f.draws[k];
    ASSERT_EQ(d.size(), 6u);
    EXPECT_EQ(d[0], k % 4 < 2 ? 0.5 : 1.0) << k;
    EXPECT_EQ(d[1], static_cast<double>(k % 2)) << k;  // the index of the word in the grid
    // Paired: every grid point of draw k / 4 has the same theta_k^(0).
    EXPECT_EQ(std::vector<double>(d.begin() + 2, d.end()), std::vector<double>(f.draws[k / 4 * 4].begin() + 2, f.draws[k / 4 * 4].end())) << k;
    if (k >= 4) {
      EXPECT_NE(d[2], f.draws[k - 4][2]) << k;
    }
    // The same run as a plain `atc run`, its values given as keys: bit for bit.
    const std::string one = Path("one" + std::to_string(k) + ".h5");
    ASSERT_EQ(Atc("run -q -o " + one + " --solver.t_final=2 --output.rate_hz=50 --controller.kp=" + Num(d[0]) +
                  " --controller.projection=" + (d[1] == 0 ? "box" : "ratio_wedge") + " '--initial.theta_k_hat=" +
                  Num(d[2]) + " " + Num(d[3]) + " " + Num(d[4]) + " " + Num(d[5]) + "'"),
              0)
        << Log();
    const atc::testing::RunFile g = atc::testing::ReadRunFile(one);
    for (const auto& [name, data] : f.trajectories)
      EXPECT_TRUE(SameValues(Row(data, 12, k), g.trajectories.at(name).data)) << name << " of run " << k;
    EXPECT_EQ(g.runs[0].steps, f.runs[k].steps);
    // And replayed from the file.
    if (k % 5 == 0) {
      const std::string replay = Path("replay" + std::to_string(k) + ".h5");
      ASSERT_EQ(Atc("run -q --from " + ref + " --run " + std::to_string(k) + " -o " + replay), 0) << Log();
      const atc::testing::RunFile h = atc::testing::ReadRunFile(replay);
      for (const auto& [name, data] : f.trajectories)
        EXPECT_TRUE(SameValues(Row(data, 12, k), h.trajectories.at(name).data)) << name << " of replayed run " << k;
    }
  }
  EXPECT_EQ(Atc("analyze -q " + ref), 0) << Log();
}

TEST_F(AtcSweepTest, GridSweepShardsMergeAndMpiEqualOneProcess) {
  const std::string ref = Path("grid_ref.h5");
  ASSERT_EQ(Atc("sweep -q --threads 1 -o " + ref + kGridSweep), 0) << Log();
  std::string shards;
  for (int i = 0; i < 3; ++i) {
    const std::string s = Path("grid_shard" + std::to_string(i) + ".h5");
    ASSERT_EQ(Atc("sweep -q --shard " + std::to_string(i) + "/3 -o " + s + kGridSweep), 0) << Log();
    shards += " " + s;
  }
  ASSERT_EQ(Atc("merge -q " + Path("grid_merged.h5") + shards), 0) << Log();
  ExpectSameData(ref, Path("grid_merged.h5"));
  // Another grid is another sweep: its shard does not merge with these.
  std::string foreign = kGridSweep;
  foreign.replace(foreign.find("grid 0.5 1'"), 11, "grid 0.5 2'");
  ASSERT_EQ(Atc("sweep -q --shard 2/3 -o " + Path("grid_foreign.h5") + foreign), 0) << Log();
  EXPECT_EQ(Atc("merge -q " + Path("grid_bad.h5") + " " + Path("grid_shard0.h5") + " " + Path("grid_shard1.h5") + " " +
                Path("grid_foreign.h5")),
            2);
  EXPECT_NE(Log().find("grid_foreign.h5"), std::string::npos) << Log();
  EXPECT_FALSE(Exists(Path("grid_bad.h5")));
  if (!kAtcMpi.empty() && Shell("command -v mpirun >/dev/null") == 0) {
    const std::string out = Path("grid_mpi.h5");
    Shell(kMpirun + "-n 2 " + kAtcMpi + " sweep -q -o " + out + kGridSweep + " >>'" + dir_ + "/log' 2>&1 </dev/null");
    ASSERT_TRUE(Exists(out)) << Log();
    ExpectSameData(ref, out);
  }
}

// Pixel noise (experiment/events.h) is keyed by (sweep seed, camera.noise_seed) and the run's
// draw: a noisy sweep gives the same bits on 1 and 2 threads, on 2 MPI ranks, and in a replay of
// any of its runs; runs of one draw at different grid points see the same noise (paired).
const std::string kNoisySweep =
    " --runs 3 --solver.t_final=0.3 --output.rate_hz=100 --sweep.seed=11 --camera.fps=1000 --camera.pixel_noise=0.3"
    " --controller.kp=0.03 --controller.kv=0.01 --controller.alpha=1 --controller.gamma_d=0.1 --controller.gamma_k=30"
    " '--sweep.initial.theta_k_hat=factor uniform 0.8 1.2' '--sweep.camera.innovation=grid naive delay_matched'";

TEST_F(AtcSweepTest, PixelNoiseIsTheSameOnThreadsRanksAndReplay) {
  const std::string ref = Path("noise_ref.h5");
  // Exit 5: a sampled camera is outside the theory, its runs not judged (analysis/verification.h).
  ASSERT_EQ(Atc("sweep -q --threads 1 -o " + ref + kNoisySweep), 5) << Log();
  ASSERT_EQ(Atc("sweep -q --threads 2 -o " + Path("noise_t2.h5") + kNoisySweep), 5) << Log();
  ExpectSameData(ref, Path("noise_t2.h5"));
  if (!kAtcMpi.empty() && Shell("command -v mpirun >/dev/null") == 0) {
    const std::string out = Path("noise_mpi.h5");
    Shell(kMpirun + "-n 2 " + kAtcMpi + " sweep -q -o " + out + kNoisySweep + " >>'" + dir_ + "/log' 2>&1 </dev/null");
    ASSERT_TRUE(Exists(out)) << Log();
    ExpectSameData(ref, out);
  }
  const atc::testing::RunFile f = atc::testing::ReadRunFile(ref);
  ASSERT_EQ(f.runs.size(), 6u);
  const auto& held = f.trajectories.at("x_held");
  const size_t per_run = held.data.size() / 6;
  for (int k : {0, 3, 5}) {
    const std::string one = Path("noise_one" + std::to_string(k) + ".h5");
    ASSERT_EQ(Atc("run -q --from " + ref + " --run " + std::to_string(k) + " -o " + one), 5) << Log();
    const atc::testing::RunFile g = atc::testing::ReadRunFile(one);
    for (const auto& [name, d] : f.trajectories) {
      const size_t n = d.data.size() / 6;
      const std::vector<double> row(d.data.begin() + k * n, d.data.begin() + (k + 1) * n);
      EXPECT_TRUE(SameValues(row, g.trajectories.at(name).data)) << name << " of run " << k;
    }
  }
  // Runs 0 and 1 (draw 0, naive and delay-matched) hold the same noisy frame 0; draws differ.
  EXPECT_EQ(held.data[0], held.data[per_run]);
  EXPECT_NE(held.data[0], held.data[2 * per_run]);
  // And the noise is there: frame 0 differs from the true x(q(0)) of the channel.
  EXPECT_NE(held.data[0], f.trajectories.at("x").data[0]);
}

TEST_F(AtcSweepTest, InterruptedGridSweepResumesToTheSameData) {
  // 2 x 2 grid points x 60 draws (about 0.8 s on one thread), interrupted mid-sweep.
  const std::string sweep = " --runs 60 --solver.t_final=2 --output.rate_hz=50 --sweep.seed=2020"
                            " '--sweep.initial.theta_d_hat=factor uniform 0.2 1.8' '--sweep.controller.kp=grid 1 2'"
                            " '--sweep.solver.method=grid bdf adams'";
  const std::string ref = Path("grid_int_ref.h5");
  const int ref_code = Atc("sweep -q --threads 1 -o " + ref + sweep);
  ASSERT_TRUE(ref_code == 0 || ref_code == 3) << Log();
  EXPECT_EQ(atc::testing::ReadRunFile(ref).runs.size(), 240u);
  const std::string out = Path("grid_int.h5");
  const std::string cmd = kAtc + " sweep -q --threads 1 -o " + out + sweep + " >>'" + dir_ + "/log' 2>&1 </dev/null";
  ASSERT_EQ(Interrupt(cmd, SIGINT, std::chrono::milliseconds(150)), 1) << Log();
  EXPECT_FALSE(Exists(out));
  EXPECT_EQ(Atc("sweep -q --resume -o " + out + sweep), ref_code) << Log();
  ExpectSameData(ref, out);
}

// --fail-on (cli_support.h): a study records failed runs as results. The reference sweep has
// diverging runs (exit 3); with --fail-on none or checks it exits 0 with the same file, with
// failed the default's 3. A run that fails a Lyapunov check (a sign-flipped law, exit 4) is 4
// under checks and 0 under none; a failed run (a NaN fault, exit 3) is 0 under checks. analyze
// follows the same rule.
TEST_F(AtcSweepTest, FailOnDecidesWhichOutcomesGiveANonZeroExit) {
  const std::string ref = Reference();
  for (const auto& [mode, code] : std::vector<std::pair<std::string, int>>{{"none", 0}, {"checks", 0}, {"failed", 3}}) {
    const std::string out = Path("fail_on_" + mode + ".h5");
    EXPECT_EQ(Atc("sweep -q --threads 2 --fail-on " + mode + " -o " + out + kSweep), code) << mode << "\n" << Log();
    ExpectSameData(ref, out);
  }
  const std::string flipped = " --solver.t_final=0.3 --controller.mutation=feedback_sign";
  EXPECT_EQ(Atc("run -q -o " + Path("flip.h5") + flipped), 4) << Log();
  EXPECT_EQ(Atc("run -q --fail-on checks -o " + Path("flip_c.h5") + flipped), 4) << Log();
  EXPECT_EQ(Atc("run -q --fail-on none -o " + Path("flip_n.h5") + flipped), 0) << Log();
  EXPECT_TRUE(Exists(Path("flip_n.h5")));
  const std::string nan = " --solver.t_final=0.3 --solver.fault=nan --solver.fault_time=0.1";
  EXPECT_EQ(Atc("run -q -o " + Path("nan.h5") + nan), 3) << Log();
  EXPECT_EQ(Atc("run -q --fail-on checks -o " + Path("nan_c.h5") + nan), 0) << Log();
  EXPECT_EQ(Atc("analyze -q " + Path("flip.h5")), 4) << Log();
  EXPECT_EQ(Atc("analyze -q --fail-on checks " + Path("flip.h5")), 4) << Log();
  EXPECT_EQ(Atc("analyze -q --fail-on none " + Path("flip.h5")), 0) << Log();
  // Bad input is never masked.
  EXPECT_EQ(Atc("run -q --fail-on none -o " + Path("bad.h5") + " --robot.m1=-1"), 2) << Log();
  EXPECT_FALSE(Exists(Path("bad.h5")));
}

// atc-mpi under mpirun -n 2 ends with the sweep's exit code, after MPI_Finalize on every rank:
// mpirun passes exit 3 on without its "exiting improperly" report of a rank that did not
// finalize; with --fail-on none the sweep of failed runs exits 0 and mpirun prints nothing at
// all (OpenMPI 4.1's mpirun prints its "non-zero exit code" banner for any non-zero exit).
TEST_F(AtcSweepTest, AtcMpiEndsWithTheSweepsExitCodeAfterFinalize) {
  if (kAtcMpi.empty()) GTEST_SKIP() << "built without MPI (ATC_WITH_MPI=OFF): no atc-mpi";
  if (Shell("command -v mpirun >/dev/null") != 0) GTEST_SKIP() << "mpirun is not installed";
  const std::string ref = Reference();
  const std::string log3 = Path("mpi3.log"), log0 = Path("mpi0.log");
  EXPECT_EQ(Shell(kMpirun + "-n 2 " + kAtcMpi + " sweep -q -o " + Path("mpi_exit3.h5") + kSweep + " >'" + log3 +
                  "' 2>&1 </dev/null"),
            3);
  const std::string text3 = atc::testing::Slurp(log3);
  EXPECT_EQ(text3.find("exiting improperly"), std::string::npos) << text3;
  EXPECT_EQ(text3.find("MPI_ABORT"), std::string::npos) << text3;
  ExpectSameData(ref, Path("mpi_exit3.h5"));
  EXPECT_EQ(Shell(kMpirun + "-n 2 " + kAtcMpi + " sweep -q --fail-on none -o " + Path("mpi_exit0.h5") + kSweep +
                  " >'" + log0 + "' 2>&1 </dev/null"),
            0);
  const std::string text0 = atc::testing::Slurp(log0);
  EXPECT_EQ(text0, "") << text0;
  ExpectSameData(ref, Path("mpi_exit0.h5"));
}
