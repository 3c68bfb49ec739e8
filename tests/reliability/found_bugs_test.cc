// Regression tests for bugs found by the reliability tests and the fuzzers in the C++ code
// outside this folder, that no other reliability test covers. Each one failed when it was
// written (the behaviour then is in its comment) and was fixed the same day.
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>

#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include "fixtures.h"
#include "reliability_support.h"

#if defined(__SANITIZE_ADDRESS__)  // g++
#define ATC_UNDER_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)  // clang
#define ATC_UNDER_ASAN 1
#endif
#endif

namespace atc::reliability {
namespace {

class ReliabilityFoundBug : public ::testing::Test {
 protected:
  void SetUp() override { ASSERT_TRUE(dir_.ok()); }
  Outcome Run(const std::string& args) { return Atc(args, scratch_.path()); }
  TempDir dir_{"bug"};
  TempDir scratch_{"bug_log"};
};

/// --force replaced whatever the output path was, not only a regular file: a FIFO here, and as
/// root `atc run -o /dev/full --force` replaced the device node /dev/full with an HDF5 file
/// (CheckOutputPath, then in src/io/hdf5_file.cc, refused only folders).
TEST_F(ReliabilityFoundBug, ForceDoesNotReplaceANonRegularFile) {
  const std::string fifo = dir_ / "fifo";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0);
  const Outcome r = Run("run -q --force -o " + Q(fifo) + " --solver.t_final=0.1");
  struct stat st {};
  ASSERT_EQ(lstat(fifo.c_str(), &st), 0);
  EXPECT_TRUE(S_ISFIFO(st.st_mode)) << "the FIFO was replaced by a regular file (exit " << r.exit_code << ")";
  EXPECT_EQ(r.exit_code, 2) << r.err;
}

/// A run whose state is not finite from the start (initial.qdot = 1e308, far above
/// solver.qdot_max) was accepted by Validate, stopped at t = 0 with non_finite_state, and then
/// "failed the Lyapunov checks" identity, rate, margin, logged on V(0) = inf: exit 4, which says
/// the controller broke the Lyapunov argument. Expected: refused (2), or a failed run (3).
TEST_F(ReliabilityFoundBug, NonFiniteStartIsNotReportedAsALyapunovViolation) {
  const Outcome r = Run("run -o " + Q(dir_ / "inf.h5") + " --solver.t_final=0.1 '--initial.qdot=1e308 1'");
  EXPECT_TRUE(r.exit_code == 2 || r.exit_code == 3) << "exit " << r.exit_code << "\n" << r.out << r.err;
}

/// Found by fuzz/overrides_fuzzer: a swept key's spec was kept verbatim (ParseSweptKey in
/// src/experiment/config.cc: `s.spec = spec`), so `--sweep.controller.kp='uniform 1 2 '` (a
/// trailing space) was written by ToIni with the space, the INI parser trims it on reading back,
/// and ToIni -> ApplyIni -> ToIni was not the identity the header promises. The spec is also
/// part of ConfigHash: two shards of the very same sweep, one given the spec with a trailing
/// space, "belonged to another sweep" and atc merge refused them.
TEST_F(ReliabilityFoundBug, WhitespaceInASweptSpecKeepsTheSweepIdentity) {
  const std::string common = " -q --runs 4 --threads 1 --solver.t_final=0.1 --output.rate_hz=100";
  ASSERT_EQ(
      Run("sweep -o " + Q(dir_ / "s0.h5") + common + " --shard 0/2 '--sweep.controller.kp=uniform 1 2 '")
          .exit_code,
      0);
  ASSERT_EQ(Run("sweep -o " + Q(dir_ / "s1.h5") + common + " --shard 1/2 '--sweep.controller.kp=uniform 1 2'")
                .exit_code,
            0);
  const Outcome r = Run("merge -q " + Q(dir_ / "m.h5") + " " + Q(dir_ / "s0.h5") + " " + Q(dir_ / "s1.h5"));
  EXPECT_EQ(r.exit_code, 0) << r.err;
}

/// The summaries printed "median -nan" when the values were all +inf (no run converged):
/// Quantile (now src/cli/summaries.cc) interpolated inf + 0 * (inf - inf) = NaN.
TEST_F(ReliabilityFoundBug, SummaryQuantilesOfInfinitiesAreNotNaN) {
  const Outcome s =
      Run("sweep -o " + Q(dir_ / "s.h5") + " --runs 2 --threads 1 --solver.t_final=0.2 --output.rate_hz=100");
  ASSERT_EQ(s.exit_code, 0) << s.err;
  EXPECT_EQ(s.out.find("nan"), std::string::npos) << s.out;
  const Outcome a = Run("analyze " + Q(dir_ / "s.h5"));
  EXPECT_EQ(a.out.find("nan"), std::string::npos) << a.out;
}

/// Found by fuzz/config_fuzzer: a configuration file with a line such as `junk %invalid_line%`
/// made `atc run --config` hang, growing its memory without bound. Boost.Program_options 1.74,
/// which read the INI files then, builds its "invalid line '%invalid_line%'" message by
/// replacing the placeholder until none is left, and the quoted line brought it back each time.
/// ApplyIni in src/experiment/config.cc now reads the INI text itself.
TEST_F(ReliabilityFoundBug, InvalidIniLineQuotingBoostsPlaceholderIsRefusedAtOnce) {
  const std::string ini = dir_ / "bad.ini";
  FILE* f = std::fopen(ini.c_str(), "w");
  ASSERT_NE(f, nullptr);
  std::fputs("[controller]\nkp = 3\njunk %invalid_line% %canonical_option%\n", f);
  std::fclose(f);
  const Outcome r = Run("run -q -o " + Q(dir_ / "out.h5") + " --config " + Q(ini));
  EXPECT_EQ(r.exit_code, 2) << "exit " << r.exit_code << " (124: hung)\n" << r.err;
  EXPECT_NE(r.err.find("bad.ini:3: invalid line"), std::string::npos) << r.err;
  struct stat st {};
  EXPECT_NE(stat((dir_ / "out.h5").c_str(), &st), 0) << "an output file was written";
}

/// Found while checking the bug above on the command line: `atc run '--%canonical_option%='`
/// hung the same way in Boost's command-line parser, for every command. Parse in
/// src/cli/arguments.cc now hides every '%' from Boost; a '%' in a file name or a value still
/// reaches atc unchanged.
TEST_F(ReliabilityFoundBug, OptionQuotingBoostsPlaceholderIsRefusedAtOnce) {
  for (const char* cmd : {"run", "sweep", "analyze", "merge"}) {
    const Outcome r = Run(std::string(cmd) + " '--%canonical_option%=' '--%option%.x=' '--%value%'");
    EXPECT_EQ(r.exit_code, 2) << cmd << ": exit " << r.exit_code << " (124: hung)\n" << r.err;
    EXPECT_NE(r.err.find("'--%canonical_option%'"), std::string::npos) << cmd << ": " << r.err;
  }
  const std::string out = dir_ / "a%canonical_option%b%1%.h5";
  const Outcome ok = Run("run -q -o " + Q(out) + " --solver.t_final=0.1 --output.rate_hz=100");
  ASSERT_EQ(ok.exit_code, 0) << ok.err;
  struct stat st {};
  EXPECT_EQ(stat(out.c_str(), &st), 0) << "not written under the name given";
  const Outcome bad = Run("run -q -o " + Q(dir_ / "x.h5") + " '--trajectory.type=%prefix%\x1fp'");
  EXPECT_EQ(bad.exit_code, 2) << bad.err;
  // The 0x1f byte came through as itself (not as '%'), and the message shows it as \x1f.
  EXPECT_NE(bad.err.find("trajectory.type = '%prefix%\\x1fp'"), std::string::npos) << bad.err;
}

/// `analyze --runs 0-999999999` expanded the range into a set of 1e9 runs before looking at the
/// file (38 s, 3.9 GB). Ranges are now checked against the file's runs without being expanded.
TEST_F(ReliabilityFoundBug, RunListRangesAreCheckedWithoutExpandingThem) {
  ASSERT_TRUE(SharedFixtures::Get().ok()) << SharedFixtures::Get().error();
  const auto start = std::chrono::steady_clock::now();
  const Outcome r = Run("analyze " + Q(SharedFixtures::Get() / "sweep.h5") + " --runs 0-999999999,5");
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_EQ(RefusalProblems(r), "") << r.err;
  EXPECT_NE(r.err.find("run 2 is not in"), std::string::npos) << r.err;
  EXPECT_LT(seconds, 10.0);
  struct rusage ru {};
  ASSERT_EQ(getrusage(RUSAGE_CHILDREN, &ru), 0);
  EXPECT_LT(ru.ru_maxrss, 400L * 1024) << "peak " << ru.ru_maxrss / 1024 << " MB";
  const Outcome ok = Run("analyze -q " + Q(SharedFixtures::Get() / "sweep.h5") + " --runs 1,0-1");
  EXPECT_EQ(ok.exit_code, 0) << ok.err;
}

/// A thread that could not start (`--threads 1000` under a memory or process limit) and an
/// exception inside a worker (std::bad_alloc for 1e7 samples under `ulimit -v`) ended in
/// std::terminate (exit 134, no message, the open batch lost). A thread that cannot start is now
/// an error: one line, exit 1, and a sweep keeps the runs that finished, and completes with
/// --resume and fewer threads. An exception inside one run is that run's result (issue 22 §3):
/// status internal_error, and the sweep goes on to its file (exit 3, runs failed).
TEST_F(ReliabilityFoundBug, ThreadFailuresAreReportedNotTerminate) {
#if defined(ATC_UNDER_ASAN)
  GTEST_SKIP() << "ulimit -v cannot be combined with AddressSanitizer's shadow memory";
#endif
  ASSERT_TRUE(SharedFixtures::Get().ok()) << SharedFixtures::Get().error();
  const std::string limited = "ulimit -v 3000000; ";
  auto limited_atc = [&](const std::string& args) {
    return Shell("(" + limited + "ATC_MEMORY_BUDGET_MB=1000000 timeout -k 5 120 " + Q(kAtc) + " " + args + ")",
                 scratch_.path());
  };
  auto expect_one_line_exit_1 = [&](const Outcome& r, const std::string& what) {
    EXPECT_EQ(r.exit_code, 1) << what << ": " << r.err;
    EXPECT_EQ(Count(r.err, '\n'), 1) << what << ": " << r.err;
    EXPECT_EQ(r.err.rfind("atc: error: ", 0), 0u) << what << ": " << r.err;
  };
  const std::string sweep = "sweep -q -o " + Q(dir_ / "a.h5") + " --runs 3000 --solver.t_final=0.2 --output.rate_hz=100";
  expect_one_line_exit_1(limited_atc(sweep + " --threads 1000"), "sweep, 1000 threads");
  bool batch = false;
  for (const auto& [name, size] : Snapshot(dir_ / "a.h5.parts")) batch |= name.rfind("batch-", 0) == 0;
  EXPECT_TRUE(batch) << "the finished runs were not kept: " << Describe(Snapshot(dir_ / "a.h5.parts"));
  // The advice "fix the cause and pass --resume" works: the cause (too many threads) is not
  // part of the sweep's identity.
  const Outcome resumed = limited_atc(sweep + " --threads 2 --resume");
  EXPECT_TRUE(resumed.exit_code == 0 || resumed.exit_code == 3) << resumed.err;
  EXPECT_FALSE(Exists(dir_ / "a.h5.parts")) << resumed.err;
  // analyze starts no more threads than the file has runs: 1000 threads for its 3000.
  expect_one_line_exit_1(limited_atc("analyze -q " + Q(dir_ / "a.h5") + " --threads 1000"), "analyze, 1000 threads");
  // The memory budget refuses this up front (WhatCannotFitInMemoryIsRefusedUpFront); lifted
  // here, so that the run's bad_alloc is what stops it. save = summary: the file stores no
  // samples, so that writing it needs no memory the limit does not give.
  const Outcome bad_alloc = Shell("(" + limited + "ATC_MEMORY_BUDGET_MB=1000000 timeout -k 5 120 " + Q(kAtc) +
                                      " sweep -o " + Q(dir_ / "b.h5") + " --runs 2 --threads 1 --solver.t_final=1 "
                                      "--output.rate_hz=9999999 --output.save=summary)",
                                  scratch_.path());
  EXPECT_EQ(bad_alloc.exit_code, 3) << bad_alloc.err;
  EXPECT_NE(bad_alloc.out.find("failed           2 internal_error"), std::string::npos) << bad_alloc.out << bad_alloc.err;
  EXPECT_TRUE(Exists(dir_ / "b.h5")) << bad_alloc.err;
}

/// With stdout or stderr a closed pipe (`| true`, `2>&1 | head -c1`), atc died of SIGPIPE (exit
/// 141): run lost its verdict and a sweep died at its next progress line, leaving its parts.
/// SIGPIPE is ignored now; the verdict stays in the exit code.
TEST_F(ReliabilityFoundBug, AClosedPipeDoesNotKillTheVerdict) {
  const struct {
    std::string what, args, pipe, output;
  } cases[] = {
      {"run | true", "run -o " + Q(dir_ / "r.h5") + " --solver.t_final=0.2", " | true", dir_ / "r.h5"},
      {"sweep 2>&1 | head -c1",
       "sweep -o " + Q(dir_ / "s.h5") + " --runs 2 --threads 1 --solver.t_final=0.2 --output.rate_hz=100",
       " 2>&1 | head -c1 >/dev/null", dir_ / "s.h5"},
  };
  for (const auto& c : cases) {
    const Outcome r =
        Shell("bash -c " + Q(Q(kAtc) + " " + c.args + c.pipe + "; exit ${PIPESTATUS[0]}"), scratch_.path());
    EXPECT_EQ(r.exit_code, 0) << c.what << ": " << r.err;
    EXPECT_TRUE(Exists(c.output)) << c.what;
    EXPECT_FALSE(Exists(c.output + ".parts")) << c.what;
  }
}

/// atc writes OUT.tmp-PID beside its output and, when that failed, deleted whatever was at that
/// name: a stale entry that was not atc's (another process's of the same PID, or the user's) was
/// deleted by run and merge, and written through (a symbolic link's target truncated) by
/// analyze --json. atc now picks a name at which nothing exists and deletes only what it created.
TEST_F(ReliabilityFoundBug, AStaleEntryAtTheTemporaryNameIsNotDeletedOrWrittenThrough) {
  ASSERT_TRUE(SharedFixtures::Get().ok()) << SharedFixtures::Get().error();
  const SharedFixtures& fx = SharedFixtures::Get();
  const std::string mine = dir_ / "mine.txt";
  const struct {
    std::string what, out, args;
  } cases[] = {
      {"run", dir_ / "r.h5", "run -q -o " + Q(dir_ / "r.h5") + " --solver.t_final=0.2"},
      {"merge", dir_ / "m.h5", "merge -q " + Q(dir_ / "m.h5") + " " + Q(fx / "shard0.h5") + " " + Q(fx / "shard1.h5")},
      {"analyze --json", dir_ / "a.json", "analyze -q " + Q(fx / "run.h5") + " --json " + Q(dir_ / "a.json")},
  };
  for (const auto& c : cases) {
    for (const bool link : {false, true}) {
      { std::ofstream(mine) << "mine\n"; }
      ::unlink(c.out.c_str());
      // exec keeps the shell's PID, so $$ is the PID atc will have.
      const std::string stale = c.out + ".tmp-$$";
      const std::string make = link ? "ln -s " + Q(mine) + " " + stale : "echo theirs > " + stale;
      const Outcome r = Shell("sh -c " + Q(make + "; exec " + Q(kAtc) + " " + c.args), scratch_.path());
      EXPECT_EQ(r.exit_code, 0) << c.what << (link ? " (link)" : "") << ": " << r.err;
      EXPECT_TRUE(Exists(c.out)) << c.what;
      EXPECT_EQ(Slurp(mine), "mine\n") << c.what << ": the link's target was written through";
      int stale_entries = 0;
      for (const auto& [name, size] : Snapshot(dir_.path()))
        if (name.find(".tmp-") != std::string::npos) ++stale_entries;
      EXPECT_EQ(stale_entries, 1) << c.what << (link ? " (link)" : "") << ": the stale entry was deleted: "
                                  << Describe(Snapshot(dir_.path()));
      Shell("rm -f " + Q(c.out) + ".tmp-*", scratch_.path());
    }
  }
}

/// Ctrl-C, SIGTERM or SIGHUP while `run`, `merge` or `analyze --json` wrote its output left
/// OUT.tmp-PID behind (960 MB once): only `sweep` handled signals. Every output is now a
/// PendingOutput (src/io/output_file.cc), whose temporary file a signal handler deletes before
/// the process ends with that signal (exit status 128 + signal, as before). A signal that was
/// ignored when atc started (nohup) stays ignored.
TEST_F(ReliabilityFoundBug, ASignalWhileWritingLeavesNoTemporaryFile) {
  // merge needs inputs big enough to be caught in the act: 2 x 60 runs of 1000 samples (14 MB).
  const std::string common = " -q --runs 120 --threads 2 --solver.t_final=1 --output.rate_hz=1000";
  ASSERT_EQ(Run("sweep -o " + Q(dir_ / "s0.h5") + common + " --shard 0/2").exit_code, 0);
  ASSERT_EQ(Run("sweep -o " + Q(dir_ / "s1.h5") + common + " --shard 1/2").exit_code, 0);
  const struct {
    std::string what, out, args;
  } cases[] = {
      {"run", dir_ / "r.h5", "run -q -o " + Q(dir_ / "r.h5") + " --solver.t_final=300"},
      {"merge", dir_ / "m.h5", "merge -q " + Q(dir_ / "m.h5") + " " + Q(dir_ / "s0.h5") + " " + Q(dir_ / "s1.h5")},
  };
  const struct {
    const char* name;
    int number;
  } signals[] = {{"INT", 2}, {"TERM", 15}, {"HUP", 1}};
  for (const auto& c : cases) {
    for (const auto& sig : signals) {
      const std::string label = std::string(c.what) + ", SIG" + sig.name;
      // set -m: a background job of a script would otherwise start with SIGINT ignored.
      const std::string script = "set -m; " + Q(kAtc) + " " + c.args + " & p=$!; seen=0; for i in $(seq 1 4000); do " +
                                 "if ls " + Q(c.out) + ".tmp-* >/dev/null 2>&1; then seen=1; break; fi; sleep 0.002; done; " +
                                 "kill -" + sig.name + " $p; wait $p; echo \"$seen $?\"";
      const Outcome r = Shell("bash -c " + Q(script), scratch_.path());
      int seen = -1, rc = -1;
      ASSERT_EQ(std::sscanf(r.out.c_str(), "%d %d", &seen, &rc), 2) << label << ": " << r.out << r.err;
      ASSERT_EQ(seen, 1) << label << ": the temporary file never appeared (finished before the signal?)";
      EXPECT_EQ(rc, 128 + sig.number) << label << ": " << r.err;
      EXPECT_FALSE(Exists(c.out)) << label;
      for (const auto& [name, size] : Snapshot(dir_.path()))
        EXPECT_EQ(name.find(".tmp-"), std::string::npos) << label << ": left behind: " << name << " (" << size << " B)";
    }
  }
  // nohup: SIGHUP ignored by the parent stays ignored; the run finishes and publishes its file.
  const std::string out = dir_ / "n.h5";
  const Outcome r = Shell("bash -c " + Q("trap '' HUP; " + Q(kAtc) + " run -q -o " + Q(out) +
                                         " --solver.t_final=1 & p=$!; sleep 0.2; kill -HUP $p; wait $p"),
                          scratch_.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(Exists(out));
}

/// `sweep --runs 1e9` was accepted and then spent minutes building its index of runs before
/// bad_alloc (16 B per run running, ~900 B per run merging); a run at the allowed 1e7 samples
/// needs about 7 GB to verify. Each command now estimates its peak memory before it allocates
/// (src/experiment/memory.cc, constants measured) and refuses, exit 2, what exceeds the budget:
/// 80 % of the machine's memory or of ulimit -v, or ATC_MEMORY_BUDGET_MB.
TEST_F(ReliabilityFoundBug, WhatCannotFitInMemoryIsRefusedUpFront) {
  struct Case {
    std::string what, env, args;
  };
  std::vector<Case> cases = {
      {"sweep, 1e9 runs", "", "sweep -q -o " + Q(dir_ / "a.h5") + " --runs 1000000000 --solver.t_final=0.1"},
      {"run, a budget of 1 MiB", "ATC_MEMORY_BUDGET_MB=1 ", "run -q -o " + Q(dir_ / "b.h5") + " --solver.t_final=10"},
      {"merge, a budget of 0.001 MiB", "ATC_MEMORY_BUDGET_MB=0.001 ",
       "merge -q " + Q(dir_ / "c.h5") + " " + Q(dir_ / "s.h5")},
  };
#if !defined(ATC_UNDER_ASAN)  // ulimit -v and ASan's shadow memory do not mix
  cases.push_back({"run, 1e7 samples under ulimit -v 3000000", "ulimit -v 3000000; ",
                   "run -q -o " + Q(dir_ / "d.h5") + " --solver.t_final=9999 --output.rate_hz=1000"});
#endif
  ASSERT_EQ(Run("sweep -q -o " + Q(dir_ / "s.h5") + " --runs 2 --threads 1 --solver.t_final=0.1 --output.rate_hz=100").exit_code, 0);
  for (const Case& c : cases) {
    const auto t0 = std::chrono::steady_clock::now();
    const Outcome r = Shell("(" + c.env + "timeout -k 5 60 " + Q(kAtc) + " " + c.args + ")", scratch_.path());
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    EXPECT_EQ(r.exit_code, 2) << c.what << ": " << r.err;
    EXPECT_EQ(Count(r.err, '\n'), 1) << c.what << ": " << r.err;
    EXPECT_NE(r.err.find("the memory budget is"), std::string::npos) << c.what << ": " << r.err;
    EXPECT_LT(seconds, 10) << c.what << ": refused only after " << seconds << " s";
  }
  for (const char* name : {"a.h5", "b.h5", "c.h5", "d.h5"}) EXPECT_FALSE(Exists(dir_ / name)) << name;
  EXPECT_FALSE(Exists(dir_ / "a.h5.parts"));
  // A budget that is not a number is refused naming the variable.
  const Outcome bad = Shell("ATC_MEMORY_BUDGET_MB=lots " + Q(kAtc) + " run -q -o " + Q(dir_ / "e.h5") + " --solver.t_final=0.1",
                            scratch_.path());
  EXPECT_EQ(bad.exit_code, 2) << bad.err;
  EXPECT_NE(bad.err.find("ATC_MEMORY_BUDGET_MB = 'lots'"), std::string::npos) << bad.err;
}

}  // namespace
}  // namespace atc::reliability
