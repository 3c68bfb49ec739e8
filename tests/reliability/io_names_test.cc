// The names atc gives its files, and the files it leaves when something fails: issue 22 §5
// (resume in containers) and the io items of §8 (a failed create, legal names of 241-255
// bytes, messages cut before their reason, control bytes of file names on stdout).
//   - In a PID namespace every atc has the same PID. Batch files (OUT.h5.parts/batch-W-PID-SEQ.h5),
//     temporary names (OUT.h5.tmp-PID) and the writability probe (OUT.h5.probe-PID) carried it, so
//     a resumed sweep's first batch took the killed one's name and the resume failed on every try
//     ("cannot create it (File exists)", exit 1), and a probe left by a killed atc blocked every
//     later one (exit 2). The PID is made constant here by an LD_PRELOAD shim (constant_pid.c) and,
//     as root, by a real PID namespace (unshare --pid --fork).
//   - A create that fails (ulimit -f 0: the superblock cannot be written) left an empty
//     OUT.h5.tmp-PID behind, and merge exited 2 ("bad input") for it.
//   - A legal file name of 241-255 bytes was refused: the temporary name added up to 12 bytes
//     and went past NAME_MAX (255).
//   - Messages are one line of at most 4000 bytes: one naming two long paths lost its reason.
//   - A merged file's name was printed raw in the merge summary.
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "../run_file.h"
#include "fixtures.h"
#include "reliability_support.h"

namespace atc::reliability {
namespace {

const std::string kShim = ATC_CONSTANT_PID_SHIM;

/// Environment that gives atc the constant PID `pid` (ASan must not insist on coming first).
std::string SamePid(int pid) {
  return "env LD_PRELOAD=" + Q(kShim) + " ATC_TEST_PID=" + std::to_string(pid) +
         " ASAN_OPTIONS=verify_asan_link_order=0:detect_leaks=0";
}

/// Whether `unshare --pid --fork` works here (root, and a kernel that allows it).
bool HavePidNamespaces() {
  TempDir d("unshare");
  return IsRoot() && Shell("unshare --pid --fork --kill-child true", d.path()).exit_code == 0;
}

/// A name of exactly `bytes` bytes ending in `.h5` (letters and a UTF-8 letter, as a user may).
std::string NameOf(size_t bytes) {
  std::string n = "r\xc3\xa9sultat-";  // "résultat-": a 2-byte character, so cuts must respect UTF-8
  while (n.size() + 3 < bytes) n += static_cast<char>('a' + n.size() % 26);
  return n + ".h5";
}

/// Runs every atc leaves besides `keep`: names under `dir`.
std::vector<std::string> Others(const std::string& dir, const std::set<std::string>& keep) {
  std::vector<std::string> out;
  for (const auto& [name, size] : Snapshot(dir))
    if (!keep.count(name)) out.push_back(name);
  return out;
}

std::string Join(const std::vector<std::string>& v) {
  std::string s;
  for (const std::string& x : v) s += (s.empty() ? "" : ", ") + x;
  return s.empty() ? "(nothing)" : s;
}

class ReliabilityNames : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(dir_.ok());
    ASSERT_TRUE(SharedFixtures::Get().ok()) << SharedFixtures::Get().error();
  }
  Outcome Run(const std::string& args, const std::string& env = "") { return Atc(args, scratch_.path(), env); }
  TempDir dir_{"names"};
  TempDir scratch_{"names_log"};
};

// 400 runs of about 2 ms: the first batch closes after 20 ms, the sweep ends after about 0.5 s.
const std::string kSweep =
    " -q --threads 2 --seed 3 --runs 400 --solver.t_final=1 --output.rate_hz=50 "
    "'--sweep.controller.kp=factor uniform 0.9 1.1' --checkpoint-seconds 0.02";

/// Compares two sweep files' runs and trajectories bit for bit.
void ExpectSameSweep(const std::string& a, const std::string& b, const std::string& label) {
  const atc::testing::RunFile x = atc::testing::ReadRunFile(a), y = atc::testing::ReadRunFile(b);
  ASSERT_EQ(x.runs.size(), y.runs.size()) << label;
  for (size_t k = 0; k < x.runs.size(); ++k) {
    EXPECT_EQ(x.runs[k].run, y.runs[k].run) << label;
    EXPECT_STREQ(x.runs[k].status, y.runs[k].status) << label;
    EXPECT_EQ(x.draws[k], y.draws[k]) << label;
  }
  for (const char* name : {"q", "theta_k_hat", "V"}) {
    const std::vector<double>&p = x.trajectories.at(name).data, &q = y.trajectories.at(name).data;
    ASSERT_EQ(p.size(), q.size()) << label << " " << name;
    size_t differ = 0;
    for (size_t i = 0; i < p.size(); ++i) differ += !(p[i] == q[i] || (p[i] != p[i] && q[i] != q[i]));
    EXPECT_EQ(differ, 0u) << label << ": " << name << " differs from the uninterrupted sweep";
  }
}

/// Kill -9 a sweep once it has written a complete batch, then resume it: every process with the
/// same PID (prefix: how atc is started, the shim or a PID namespace). The resumed file must be
/// the uninterrupted one's.
void KillAndResume(const std::string& prefix, const std::string& dir, const std::string& scratch,
                   const std::string& label) {
  const std::string ref = dir + "/ref.h5", out = dir + "/out.h5";
  ASSERT_EQ(Shell(Q(kAtc) + " sweep -o " + Q(ref) + kSweep, scratch).exit_code, 0);
  // Started in the background and killed (SIGKILL: nothing runs in atc after it) as soon as
  // the parts folder holds a complete batch.
  const std::string script = "set -m; " + prefix + " " + Q(kAtc) + " sweep -o " + Q(out) + kSweep +
                             " & p=$!; for i in $(seq 1 3000); do "
                             "if ls " + Q(out) + ".parts/batch-*.h5 >/dev/null 2>&1; then break; fi; sleep 0.005; done; "
                             "kill -9 $p; wait $p; ls " + Q(out) + ".parts";
  const Outcome killed = Shell("bash -c " + Q(script), scratch);
  ASSERT_NE(killed.out.find("batch-"), std::string::npos) << label << ": no batch before the kill: " << killed.out;
  ASSERT_FALSE(Exists(out)) << label << ": the sweep finished before it was killed";
  const Outcome resumed = Shell(prefix + " " + Q(kAtc) + " sweep --resume -o " + Q(out) + kSweep, scratch);
  ASSERT_EQ(resumed.exit_code, 0) << label << ": the resume with the same PID failed: " << resumed.err;
  ExpectSameSweep(out, ref, label);
  EXPECT_FALSE(Exists(out + ".parts")) << label;
}

TEST_F(ReliabilityNames, ASweepKilledAndResumedWithTheSamePidFinishes) {
  KillAndResume(SamePid(4242), dir_.path(), scratch_.path(), "LD_PRELOAD getpid = 4242");
}

TEST_F(ReliabilityNames, ASweepKilledAndResumedInAPidNamespaceFinishes) {
  if (!HavePidNamespaces()) GTEST_SKIP() << "unshare --pid --fork needs root (the LD_PRELOAD variant above runs)";
  // atc is PID 1 of a new namespace each time, as in a container.
  KillAndResume("unshare --pid --fork --kill-child", dir_.path(), scratch_.path(), "unshare --pid");
}

/// A killed atc's leftovers at its PID's old names (OUT.h5.probe-PID, OUT.h5.tmp-PID, a batch of
/// the parts folder) block no later atc with the same PID: run, sweep, merge and analyze --json
/// each succeed and leave the stale entries alone.
TEST_F(ReliabilityNames, LeftoversOfAKilledAtcWithTheSamePidBlockNothing) {
  const SharedFixtures& fx = SharedFixtures::Get();
  const struct {
    std::string what, out, args;
  } cases[] = {
      {"run", dir_ / "r.h5", "run -q -o " + Q(dir_ / "r.h5") + " --solver.t_final=0.2"},
      {"sweep", dir_ / "s.h5", "sweep -q -o " + Q(dir_ / "s.h5") + " --runs 2 --threads 1 --solver.t_final=0.2"},
      {"merge", dir_ / "m.h5", "merge -q " + Q(dir_ / "m.h5") + " " + Q(fx / "shard0.h5") + " " + Q(fx / "shard1.h5")},
      {"analyze --json", dir_ / "a.json", "analyze -q " + Q(fx / "run.h5") + " --json " + Q(dir_ / "a.json")},
  };
  for (const auto& c : cases) {
    for (const std::string& stale : {c.out + ".probe-4242", c.out + ".tmp-4242"}) {
      { std::ofstream(stale) << "a killed atc's\n"; }
      const Outcome r = Run(c.args, SamePid(4242));
      EXPECT_EQ(r.exit_code, 0) << c.what << " with " << stale.substr(stale.rfind('/') + 1) << " there: " << r.err;
      EXPECT_TRUE(Exists(c.out)) << c.what;
      EXPECT_EQ(Slurp(stale), "a killed atc's\n") << c.what << ": the stale entry was touched";
      ::unlink(stale.c_str());
      ::unlink(c.out.c_str());
    }
  }
}

/// Legal file names of 241-255 bytes (NAME_MAX) are written by every command under exactly that
/// name, and nothing else is left; a name of 256 bytes is refused naming its length.
TEST_F(ReliabilityNames, LegalNamesUpToNameMaxAreWritten) {
  const SharedFixtures& fx = SharedFixtures::Get();
  for (const size_t bytes : {size_t{241}, size_t{246}, size_t{250}, size_t{255}}) {
    const std::string name = NameOf(bytes), out = dir_ / name;
    ASSERT_EQ(name.size(), bytes);
    const struct {
      std::string what, args;
    } cases[] = {
        {"run", "run -q -o " + Q(out) + " --solver.t_final=0.2"},
        {"sweep", "sweep -q -o " + Q(out) + " --runs 2 --threads 1 --solver.t_final=0.2"},
        {"merge", "merge -q " + Q(out) + " " + Q(fx / "shard0.h5") + " " + Q(fx / "shard1.h5")},
        {"analyze --json", "analyze -q " + Q(fx / "run.h5") + " --json " + Q(out)},
    };
    for (const auto& c : cases) {
      const Outcome r = Run(c.args);
      EXPECT_EQ(r.exit_code, 0) << c.what << ", a name of " << bytes << " bytes: " << r.err;
      EXPECT_TRUE(Exists(out)) << c.what << ", " << bytes << " bytes";
      EXPECT_EQ(Join(Others(dir_.path(), {name})), "(nothing)") << c.what << ", " << bytes << " bytes: left behind";
      ::unlink(out.c_str());
    }
  }
  const Outcome r = Run("run -q -o " + Q(dir_ / NameOf(256)) + " --solver.t_final=0.2");
  EXPECT_TRUE(RefusalProblems(r).empty()) << RefusalProblems(r) << ": " << r.err;
  EXPECT_NE(r.err.find("256 bytes long, at most 255"), std::string::npos) << r.err;
}

/// ulimit -f 0: the file is created, its first bytes cannot be written. Every command must exit
/// 1 (the input was fine), print one error line, and leave nothing but what was there (a sweep
/// keeps its parts folder and lock, for --resume).
TEST_F(ReliabilityNames, AFailedCreateLeavesNothingAndExitsOne) {
  const SharedFixtures& fx = SharedFixtures::Get();
  const struct {
    std::string what, args;
    std::set<std::string> may_stay;
  } cases[] = {
      {"run", "run -q -o " + Q(dir_ / "r.h5") + " --solver.t_final=0.2", {}},
      {"sweep", "sweep -q -o " + Q(dir_ / "s.h5") + " --runs 2 --threads 1 --solver.t_final=0.2",
       {"s.h5.parts/", "s.h5.parts/lock"}},
      {"merge", "merge -q " + Q(dir_ / "m.h5") + " " + Q(fx / "shard0.h5") + " " + Q(fx / "shard1.h5"), {}},
      {"analyze --json", "analyze -q " + Q(fx / "run.h5") + " --json " + Q(dir_ / "a.json"), {}},
  };
  for (const auto& c : cases) {
    for (const bool ignore : {false, true}) {
      // The limit is atc's alone: its error line goes through a pipe to `cat`, which has none
      // (under ulimit -f 0 nothing could be written to the captured stderr file).
      const Outcome r = Shell("bash -c " + Q(std::string("set -o pipefail; ( ulimit -f 0; ") + (ignore ? "trap '' XFSZ; " : "") +
                                             "exec timeout -k 5 60 " + Q(kAtc) + " " + c.args + " ) 2>&1 >/dev/null | cat >&2"),
                              scratch_.path());
      const std::string label = c.what + (ignore ? " (SIGXFSZ ignored)" : "");
      EXPECT_EQ(r.exit_code, 1) << label << ": " << r.err;
      EXPECT_EQ(r.err.rfind("atc: error: ", 0), 0u) << label << ": " << r.err;
      EXPECT_EQ(Count(r.err, '\n'), 1) << label << ": " << r.err;
      EXPECT_EQ(Join(Others(dir_.path(), c.may_stay)), "(nothing)") << label << ": left behind";
      RemoveTree(dir_ / "s.h5.parts");
    }
  }
}

/// A path of ~3900 bytes in a message that names two of them (merge: "belongs to another
/// sweep"), or one and its reason: the line keeps the file name and the reason.
TEST_F(ReliabilityNames, LongPathsKeepTheReasonOfTheirMessage) {
  const SharedFixtures& fx = SharedFixtures::Get();
  std::string deep = dir_.path();
  while (deep.size() < 3850) {
    deep += "/" + std::string(200, 'd');
    ASSERT_EQ(::mkdir(deep.c_str(), 0755), 0) << deep.size();
  }
  for (const char* f : {"shard0.h5", "other1.h5"})
    ASSERT_EQ(Shell("cp " + Q(fx / f) + " " + Q(deep + "/" + f), scratch_.path()).exit_code, 0);
  const struct {
    std::string what, args, reason;
  } cases[] = {
      {"merge of two sweeps", "merge " + Q(deep + "/m.h5") + " " + Q(deep + "/shard0.h5") + " " + Q(deep + "/other1.h5"),
       "belongs to another sweep"},
      {"analyze of a missing file", "analyze " + Q(deep + "/missing.h5"), "cannot read it"},
      {"run over an existing file", "run -o " + Q(deep + "/shard0.h5") + " --solver.t_final=0.1", "exists already"},
  };
  for (const auto& c : cases) {
    const Outcome r = Run(c.args);
    EXPECT_TRUE(RefusalProblems(r).empty()) << c.what << ": " << RefusalProblems(r);
    EXPECT_NE(r.err.find(c.reason), std::string::npos) << c.what << ": the reason was cut: ..."
                                                       << r.err.substr(r.err.size() > 300 ? r.err.size() - 300 : 0);
    EXPECT_LT(r.err.size(), 4200u) << c.what;
  }
}

/// The merged file's name, with control bytes in it, reaches stdout escaped.
TEST_F(ReliabilityNames, ControlBytesOfFileNamesAreEscapedInTheMergeSummary) {
  const SharedFixtures& fx = SharedFixtures::Get();
  const Outcome r = Run("merge \"" + dir_.path() + "/$(printf 'm\\033[2J\\a\\r\\tx').h5\" " + Q(fx / "shard0.h5") + " " +
                        Q(fx / "shard1.h5"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("m\\x1b[2J\\x07\\r\\tx.h5"), std::string::npos) << r.out;  // as cli::OneLine shows them
  for (char ch : r.out) {
    const auto u = static_cast<unsigned char>(ch);
    if ((u < 0x20 && ch != '\n') || u == 0x7f) {
      ADD_FAILURE() << "a raw control byte 0x" << std::hex << int(u) << " on stdout:\n" << r.out;
      break;
    }
  }
}

}  // namespace
}  // namespace atc::reliability
