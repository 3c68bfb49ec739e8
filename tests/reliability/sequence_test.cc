// Hostile sequences: what a user's commands, in an unlucky order, must never do to their files.
//   - An interrupted sweep's parts are never discarded without --force (finish, force, kill -9,
//     resume, with other run counts and seeds).
//   - atc deletes only files it created: never through a symlinked parts folder, never a file of
//     the user's inside it.
//   - An output that is one of the inputs (the same inode, also via a symbolic or hard link) is
//     refused even with --force.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <fstream>
#include <string>
#include <vector>

#include "atc/io/hdf5_file.h"
#include "fixtures.h"
#include "reliability_support.h"

namespace atc::reliability {
namespace {

const std::string kQuick = " -q --threads 1 --solver.t_final=0.2 --output.rate_hz=100";

class ReliabilitySequence : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(dir_.ok());
    ASSERT_TRUE(SharedFixtures::Get().ok()) << SharedFixtures::Get().error();
  }
  Outcome Run(const std::string& args) { return Atc(args, scratch_.path()); }
  /// Starts `atc ARGS` and kills it with SIGKILL once `parts` holds a complete batch.
  void KillAfterFirstBatch(const std::string& args, const std::string& parts) {
    const Outcome r = Shell("(" + Q(kAtc) + " " + args + " & p=$!; for i in $(seq 1 500); do " +
                                "ls " + Q(parts) + "/batch-*.h5 >/dev/null 2>&1 && break; sleep 0.02; done; " +
                                "kill -9 $p; wait $p; exit 0)",
                            scratch_.path());
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  std::vector<std::string> Batches(const std::string& parts) {
    std::vector<std::string> out;
    for (const auto& [name, size] : Snapshot(parts))
      if (name.rfind("batch-", 0) == 0 && name.size() > 3 && name.compare(name.size() - 3, 3, ".h5") == 0)
        out.push_back(name);
    return out;
  }
  TempDir dir_{"seq"};
  TempDir scratch_{"seq_log"};
};

struct SweepId {
  long runs;
  int seed;
  std::string args() const { return " --runs " + std::to_string(runs) + " --seed " + std::to_string(seed); }
  std::string name() const { return std::to_string(runs) + " runs, seed " + std::to_string(seed); }
};

/// Finish sweep A into out.h5; start sweep B (other runs or seed) with --force and kill it after
/// its first batch; then resume B, resume A, and resume B with --force. After each step without
/// --force, B's batches must all be there, unless out.h5 is then B's finished sweep. Before the
/// fix, `--resume` with A's configuration found out.h5 "already finished" (the identity compared
/// only the configuration hash and seed, not the number of runs, and not the parts' identity),
/// printed A's summary, exited 0 and deleted B's finished batches; with more runs and the same
/// seed, B's own --resume did the same.
TEST_F(ReliabilitySequence, InterruptedSweepsPartsAreNeverDiscardedWithoutForce) {
  const struct {
    SweepId a, b;
  } walks[] = {
      {{4, 1}, {400, 1}},  // more runs, same seed
      {{4, 1}, {400, 2}},  // other seed
      {{400, 1}, {300, 1}},  // fewer runs
  };
  int walk = 0;
  for (const auto& w : walks) {
    const std::string d = dir_ / ("walk" + std::to_string(walk++));
    ASSERT_EQ(::mkdir(d.c_str(), 0755), 0);
    const std::string out = d + "/out.h5", parts = out + ".parts";
    const std::string base = "sweep -o " + Q(out) + kQuick + " --checkpoint-seconds 0.05";
    const std::string label = "A = " + w.a.name() + ", B = " + w.b.name();
    ASSERT_EQ(Run(base + w.a.args()).exit_code, 0) << label;
    KillAfterFirstBatch(base + w.b.args() + " --force", parts);
    const std::vector<std::string> batches = Batches(parts);
    ASSERT_FALSE(batches.empty()) << label << ": B was killed before its first batch";
    auto check = [&](const std::string& step, const Outcome& r) {
      const std::vector<std::string> now = Batches(parts);
      bool all = true;
      for (const std::string& b : batches) all &= std::find(now.begin(), now.end(), b) != now.end();
      if (all) return;
      // B's batches are gone: only acceptable if out.h5 is now B's finished sweep.
      try {
        const io::RunFileReader f(out, false);
        EXPECT_TRUE(r.exit_code == 0 && f.meta().sweep_runs == w.b.runs &&
                    f.meta().sweep_seed == static_cast<uint64_t>(w.b.seed))
            << label << ", " << step << ": B's batches were deleted, and out.h5 holds " << f.meta().sweep_runs
            << " runs of seed " << f.meta().sweep_seed << " (exit " << r.exit_code << ")\n"
            << r.out << r.err;
      } catch (const io::FileError& e) {
        ADD_FAILURE() << label << ", " << step << ": B's batches were deleted and out.h5 is unreadable: " << e.what();
      }
    };
    const Outcome resume_b = Run(base + w.b.args() + " --resume");
    check("resume B", resume_b);
    const Outcome resume_a = Run(base + w.a.args() + " --resume");
    check("resume A", resume_a);
    EXPECT_NE(resume_a.exit_code, 0) << label << ": resuming A reported success over B's interrupted sweep\n"
                                     << resume_a.out;
    const Outcome force_b = Run(base + w.b.args() + " --resume --force");
    EXPECT_EQ(force_b.exit_code, 0) << label << ": " << force_b.err;
    check("resume B with --force", force_b);
    const io::RunFileReader f(out, false);
    EXPECT_EQ(f.meta().sweep_runs, w.b.runs) << label;
    EXPECT_EQ(f.run_count(), static_cast<size_t>(w.b.runs)) << label;
    EXPECT_FALSE(Exists(parts)) << label << ": " << Describe(Snapshot(parts));
  }
}

/// The end of a sweep unlinked every entry of OUT.h5.parts: where that was a symbolic link to a
/// folder of the user's, their files went. And a file of the user's inside a real parts folder
/// went too. A symlinked parts folder is now refused; atc deletes only the files it created
/// (by name, regular files, batches by content).
TEST_F(ReliabilitySequence, SweepDeletesOnlyWhatItCreated) {
  const std::string victim = dir_ / "mine";
  ASSERT_EQ(::mkdir(victim.c_str(), 0755), 0);
  { std::ofstream(victim + "/thesis.txt") << "years of work\n"; }
  { std::ofstream(victim + "/batch-mine.h5") << "not an atc file\n"; }
  ASSERT_EQ(::symlink(victim.c_str(), (dir_ / "out.h5.parts").c_str()), 0);
  const Outcome r = Run("sweep -o " + Q(dir_ / "out.h5") + kQuick + " --runs 3");
  EXPECT_EQ(r.exit_code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find("symbolic link"), std::string::npos) << r.err;
  EXPECT_TRUE(Exists(victim + "/thesis.txt"));
  EXPECT_TRUE(Exists(victim + "/batch-mine.h5"));
  EXPECT_FALSE(Exists(dir_ / "out.h5"));
  const Outcome forced = Run("sweep -o " + Q(dir_ / "out.h5") + kQuick + " --runs 3 --force");
  EXPECT_EQ(forced.exit_code, 2) << forced.err;
  EXPECT_TRUE(Exists(victim + "/thesis.txt"));

  // A real parts folder holding a file of the user's, and a stale temporary name that is a
  // symbolic link to another of their files.
  const std::string out2 = dir_ / "two.h5", parts2 = out2 + ".parts";
  ASSERT_EQ(::mkdir(parts2.c_str(), 0755), 0);
  { std::ofstream(parts2 + "/notes.txt") << "mine\n"; }
  ASSERT_EQ(::symlink((victim + "/thesis.txt").c_str(), (parts2 + "/batch-x.h5.tmp").c_str()), 0);
  const Outcome s = Run("sweep -o " + Q(out2) + kQuick + " --runs 3");
  EXPECT_EQ(s.exit_code, 0) << s.err;
  EXPECT_TRUE(Exists(out2));
  EXPECT_TRUE(Exists(parts2 + "/notes.txt")) << Describe(Snapshot(parts2));
  EXPECT_EQ(Slurp(victim + "/thesis.txt"), "years of work\n");
}

/// `analyze g.h5 --json g.h5 --force`, `run --from g.h5 --output g.h5 --force` and `merge --force
/// s0.h5 s0.h5 s1.h5` replaced their input; so did --config c.ini -o c.ini. An output that is an
/// input (also through a symbolic or hard link) is refused even with --force, and the input is
/// left as it was.
TEST_F(ReliabilitySequence, AnOutputThatIsAnInputIsRefusedEvenWithForce) {
  const SharedFixtures& fx = SharedFixtures::Get();
  const std::string g = dir_ / "g.h5", s0 = dir_ / "s0.h5", s1 = dir_ / "s1.h5", ini = dir_ / "c.ini";
  ASSERT_EQ(Shell("cp " + Q(fx / "sweep.h5") + " " + Q(g) + " && cp " + Q(fx / "shard0.h5") + " " + Q(s0) +
                      " && cp " + Q(fx / "shard1.h5") + " " + Q(s1),
                  scratch_.path())
                .exit_code,
            0);
  { std::ofstream(ini) << "[solver]\nt_final = 0.1\n"; }
  ASSERT_EQ(::link(g.c_str(), (dir_ / "hard.h5").c_str()), 0);
  ASSERT_EQ(::symlink(g.c_str(), (dir_ / "soft.h5").c_str()), 0);
  ASSERT_EQ(::symlink(s0.c_str(), (dir_ / "s0link.h5").c_str()), 0);
  const std::string before_g = Checksum(g), before_s0 = Checksum(s0), before_ini = Checksum(ini);
  const std::vector<std::string> cases = {
      "analyze " + Q(g) + " --json " + Q(g) + " --force",
      "analyze " + Q(g) + " --json " + Q(dir_ / "hard.h5") + " --force",
      "analyze " + Q(dir_ / "soft.h5") + " --json " + Q(g) + " --force",
      "run --from " + Q(g) + " --run 0 --output " + Q(g) + " --force",
      "run --from " + Q(dir_ / "soft.h5") + " --run 0 --output " + Q(g) + " --force",
      "run --from " + Q(g) + " --run 0 --output " + Q(dir_ / "hard.h5") + " --force",
      "merge --force " + Q(s0) + " " + Q(s0) + " " + Q(s1),
      "merge --force " + Q(s0) + " " + Q(dir_ / "s0link.h5") + " " + Q(s1),
      "run -q --config " + Q(ini) + " -o " + Q(ini) + " --force",
      "sweep --config " + Q(ini) + " -o " + Q(ini) + " --force" + kQuick + " --runs 2",
  };
  for (const std::string& c : cases) {
    const Outcome r = Run(c);
    EXPECT_EQ(RefusalProblems(r), "") << c << "\n" << r.out << r.err;
    EXPECT_NE(r.err.find("never replaced"), std::string::npos) << c << ": " << r.err;
  }
  EXPECT_EQ(Checksum(g), before_g);
  EXPECT_EQ(Checksum(s0), before_s0);
  EXPECT_EQ(Checksum(ini), before_ini);
}

}  // namespace
}  // namespace atc::reliability
