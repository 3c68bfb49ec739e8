// Write failures while a result is written: a file size limit (`ulimit -f`) makes write() fail
// part way through the HDF5 file. By default the kernel then sends SIGXFSZ, which kills a
// process that does not ignore it; with SIGXFSZ ignored, write() fails with EFBIG instead. atc
// must report the failure either way (exit 1, an `atc: error: ` line: it ignores SIGXFSZ), keep
// earlier results in the same folder intact, publish no file under its final name, and leave at
// most a temporary file that `atc analyze` refuses, or complete batches from which
// `atc sweep --resume` finishes the sweep.
// (When these tests were written, atc died of SIGXFSZ (exit 153), and with SIGXFSZ ignored it
// reported the error and then died of SIGSEGV in HDF5's atexit handler (exit 139).)
#include <gtest/gtest.h>

#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <string>

#include "atc/io/hdf5_file.h"
#include "../run_file.h"
#include "reliability_support.h"

namespace atc::reliability {
namespace {

/// `atc ARGS` in bash under a file size limit of `kib` KiB, SIGXFSZ default or ignored.
std::string Limited(int kib, bool ignore_sigxfsz, const std::string& args) {
  return "bash -c " + Q("ulimit -f " + std::to_string(kib) + "; " + (ignore_sigxfsz ? "trap '' XFSZ; " : "") +
                        "exec timeout -k 5 60 " + Q(kAtc) + " " + args);
}

std::string SignalName(int code) {
  if (code < 128) return "exit " + std::to_string(code);
  const char* n = strsignal(code - 128);
  return "killed by signal " + std::to_string(code - 128) + " (" + (n ? n : "?") + ")";
}

class ReliabilityDiskFull : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(dir_.ok());
    // An earlier result in the same folder.
    ASSERT_EQ(
        Atc("run -q -o " + Q(dir_ / "previous.h5") + " --solver.t_final=0.5", scratch_.path()).exit_code, 0);
    previous_ = Checksum(dir_ / "previous.h5");
  }
  void ExpectPreviousIntact() {
    EXPECT_EQ(Checksum(dir_ / "previous.h5"), previous_) << "an earlier result changed";
    EXPECT_EQ(Atc("analyze -q " + Q(dir_ / "previous.h5"), scratch_.path()).exit_code, 0);
  }
  /// Every file left in the folder besides previous.h5: its name, and analyze's exit code on it.
  std::vector<std::pair<std::string, int>> Leftovers(const std::string& folder) {
    std::vector<std::pair<std::string, int>> out;
    for (const auto& [name, size] : Snapshot(folder)) {
      if (name == "previous.h5" || name.back() == '/') continue;
      const int code = Atc("analyze -q " + Q(folder + "/" + name), scratch_.path()).exit_code;
      out.emplace_back(name, code);
    }
    return out;
  }
  TempDir dir_{"diskfull"};
  TempDir scratch_{"diskfull_log"};
  std::string previous_;
};

TEST_F(ReliabilityDiskFull, RunOverTheFileSizeLimitLeavesNoFileUnderItsFinalName) {
  for (const bool ignore : {false, true}) {
    SCOPED_TRACE(ignore ? "SIGXFSZ ignored" : "SIGXFSZ default");
    const Outcome r =
        Shell(Limited(100, ignore, "run -o " + Q(dir_ / "big.h5") + " --solver.t_final=10"), scratch_.path());
    std::printf("[ measured ] atc run under ulimit -f 100 (%s): %s; stderr: %s\n",
                ignore ? "SIGXFSZ ignored" : "SIGXFSZ default", SignalName(r.exit_code).c_str(),
                r.err.empty() ? "(nothing)\n" : r.err.c_str());
    EXPECT_EQ(r.exit_code, 1) << SignalName(r.exit_code)
                              << "; a write failure is error 1, not bad input or a crash";
    EXPECT_FALSE(Exists(dir_ / "big.h5")) << "a partial file was published under the final name";
    EXPECT_EQ(r.err.rfind("atc: error: ", 0), 0u) << "no error message: " << r.err;
    EXPECT_EQ(Count(r.err, '\n'), 1) << r.err;
    for (const auto& [name, code] : Leftovers(dir_.path())) {
      EXPECT_EQ(name.rfind("big.h5.tmp-", 0), 0u) << "unexpected file " << name;
      EXPECT_EQ(code, 2) << "atc analyze accepted the partial file " << name;
      std::printf("[ measured ] left behind: %s (atc analyze exits %d on it)\n", name.c_str(), code);
      ::unlink((dir_ / name).c_str());
    }
    ExpectPreviousIntact();
  }
}

/// Batches of 1-2 runs (~300 KB) fit under the limit, the merged file (~700 KB) does not: the
/// sweep fails in its last step. The batches survive and --resume finishes the same sweep.
TEST_F(ReliabilityDiskFull, SweepOverTheFileSizeLimitKeepsBatchesAndResumes) {
  const std::string sweep =
      " -q --runs 30 --threads 1 --seed 5 --solver.t_final=1 --output.rate_hz=100"
      " '--sweep.controller.kp=factor uniform 0.9 1.1'";
  const std::string out = dir_ / "sweep.h5";
  TempDir ref_dir("diskfull_ref");
  ASSERT_EQ(Atc("sweep -o " + Q(ref_dir / "ref.h5") + sweep, scratch_.path()).exit_code, 0);
  const atc::testing::RunFile ref = atc::testing::ReadRunFile(ref_dir / "ref.h5");
  for (const bool ignore : {false, true}) {
    SCOPED_TRACE(ignore ? "SIGXFSZ ignored" : "SIGXFSZ default");
    const Outcome r = Shell(
        Limited(500, ignore, "sweep -o " + Q(out) + " --checkpoint-seconds 0.001" + sweep), scratch_.path());
    std::printf("[ measured ] atc sweep under ulimit -f 500 (%s): %s; stderr: %s\n",
                ignore ? "SIGXFSZ ignored" : "SIGXFSZ default", SignalName(r.exit_code).c_str(),
                r.err.empty() ? "(nothing)\n" : r.err.c_str());
    EXPECT_EQ(r.exit_code, 1) << SignalName(r.exit_code);
    EXPECT_FALSE(Exists(out)) << "a partial sweep was published under the final name";
    EXPECT_NE(r.err.find("atc: error: "), std::string::npos) << r.err;
    int batches = 0;
    for (const auto& [name, code] : Leftovers(out + ".parts")) {
      if (name == "lock") continue;
      const bool batch =
          name.rfind("batch-", 0) == 0 && name.size() > 3 && name.compare(name.size() - 3, 3, ".h5") == 0;
      if (batch) {
        ++batches;
        EXPECT_NE(code, 2) << "a complete batch is refused: " << name;
      } else {
        EXPECT_EQ(name.substr(name.size() - 4), ".tmp") << "unexpected file " << name;
        EXPECT_EQ(code, 2) << "atc analyze accepted the partial file " << name;
        std::printf("[ measured ] left behind: %s.parts/%s (atc analyze exits %d on it)\n", "sweep.h5",
                    name.c_str(), code);
      }
    }
    EXPECT_GT(batches, 0) << "no complete batch survived";
    ExpectPreviousIntact();
    // Without the limit, --resume completes the same sweep from the batches.
    const Outcome resumed = Atc("sweep -o " + Q(out) + " --resume" + sweep, scratch_.path());
    ASSERT_EQ(resumed.exit_code, 0) << resumed.err;
    const atc::testing::RunFile f = atc::testing::ReadRunFile(out);
    ASSERT_EQ(f.runs.size(), ref.runs.size());
    for (size_t k = 0; k < f.runs.size(); ++k) {
      EXPECT_EQ(f.runs[k].run, ref.runs[k].run);
      EXPECT_STREQ(f.runs[k].status, ref.runs[k].status);
      EXPECT_EQ(f.draws[k], ref.draws[k]);
    }
    for (const char* name : {"q", "theta_k_hat", "V"}) {
      const std::vector<double>&a = f.trajectories.at(name).data, &b = ref.trajectories.at(name).data;
      ASSERT_EQ(a.size(), b.size()) << name;
      size_t differ = 0;
      for (size_t i = 0; i < a.size(); ++i)
        differ += !(a[i] == b[i] || (std::isnan(a[i]) && std::isnan(b[i])));
      EXPECT_EQ(differ, 0u) << name << ": the resumed sweep differs from a clean one";
    }
    EXPECT_FALSE(Exists(out + ".parts"));
    ::unlink(out.c_str());
  }
}

/// The limit below the size of one batch (a batch's /runs chunk alone is 256 rows, ~160 KB): the
/// first batch cannot be written; the sweep stops with an error, publishes nothing, and a
/// --resume without the limit completes it.
TEST_F(ReliabilityDiskFull, SweepWhoseFirstBatchCannotBeWrittenStopsCleanly) {
  const std::string sweep = " -q --runs 3 --threads 1 --solver.t_final=2";
  const std::string out = dir_ / "s.h5";
  for (const bool ignore : {false, true}) {
    SCOPED_TRACE(ignore ? "SIGXFSZ ignored" : "SIGXFSZ default");
    const Outcome r = Shell(Limited(100, ignore, "sweep -o " + Q(out) + sweep), scratch_.path());
    std::printf("[ measured ] atc sweep, first batch over ulimit -f 100 (%s): %s; stderr: %s\n",
                ignore ? "SIGXFSZ ignored" : "SIGXFSZ default", SignalName(r.exit_code).c_str(),
                r.err.empty() ? "(nothing)\n" : r.err.c_str());
    EXPECT_EQ(r.exit_code, 1) << SignalName(r.exit_code);
    EXPECT_EQ(r.err.rfind("atc: error: ", 0), 0u) << r.err;
    EXPECT_FALSE(Exists(out));
    for (const auto& [name, code] : Leftovers(out + ".parts")) {
      if (name == "lock") continue;
      EXPECT_EQ(code, 2) << "atc analyze accepted the partial file " << name;
    }
    ExpectPreviousIntact();
    const Outcome resumed = Atc("sweep -o " + Q(out) + " --resume" + sweep, scratch_.path());
    EXPECT_EQ(resumed.exit_code, 0) << resumed.err;
    EXPECT_EQ(atc::testing::ReadRunFile(out).runs.size(), 3u);
    ::unlink(out.c_str());
  }
}

/// `merge` on a full disk exited 2 ("bad input") though its inputs were fine: the writer's
/// failures were FileErrors, which the input guard maps to 2. They are io::WriteError now: exit 1.
TEST_F(ReliabilityDiskFull, MergeOverTheFileSizeLimitExitsOneAndLeavesNothing) {
  const std::string common = " -q --runs 20 --threads 1 --solver.t_final=1 --output.rate_hz=100";
  for (int i = 0; i < 2; ++i)
    ASSERT_EQ(Atc("sweep -o " + Q(dir_ / ("s" + std::to_string(i) + ".h5")) + common + " --shard " + std::to_string(i) + "/2",
                  scratch_.path())
                  .exit_code,
              0);
  const std::string out = dir_ / "merged.h5";
  for (const bool ignore : {false, true}) {
    SCOPED_TRACE(ignore ? "SIGXFSZ ignored" : "SIGXFSZ default");
    const Outcome r = Shell(Limited(300, ignore, "merge " + Q(out) + " " + Q(dir_ / "s0.h5") + " " + Q(dir_ / "s1.h5")),
                            scratch_.path());
    EXPECT_EQ(r.exit_code, 1) << SignalName(r.exit_code) << ": " << r.err;
    EXPECT_EQ(r.err.rfind("atc: error: ", 0), 0u) << r.err;
    EXPECT_FALSE(Exists(out));
    for (const auto& [name, code] : Leftovers(dir_.path()))
      EXPECT_EQ(name.find(".tmp-"), std::string::npos) << "left behind: " << name;
  }
  ExpectPreviousIntact();
}

}  // namespace
}  // namespace atc::reliability
