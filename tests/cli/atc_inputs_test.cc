// The command line's input classes of issue 22 (sections 2, 4, 6 and 8) and issue 26 (section 5),
// end to end: a crafted /config (and crafted /sweep/draws) through `atc run --from` and
// `atc analyze --audit` is refused as the same values on the command line are (exit 2, one line,
// no file); an option and the configuration key it sets, both given, are refused; output lost
// to a full disk exits 1; control bytes of file names are escaped on stdout; the camera's ring
// of frames counts against the memory budget; `atc sweep --check-output` says whose a file is.
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "../scratch_dir.h"

namespace {

using atc::testing::Slurp;

struct Outcome {
  int exit_code;
  std::string out, err;
};

bool Exists(const std::string& path) {
  struct stat st {};
  return lstat(path.c_str(), &st) == 0;
}

int Lines(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

std::string Q(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

class AtcInputsTest : public atc::testing::ScratchDirTest {
 protected:
  Outcome Shell(const std::string& cmd) const {
    const std::string o = dir_ + "/.stdout", e = dir_ + "/.stderr";
    const int status = std::system(("(" + cmd + ") >'" + o + "' 2>'" + e + "' </dev/null").c_str());
    return {WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status), Slurp(o), Slurp(e)};
  }
  Outcome Atc(const std::string& args) const { return Shell("timeout -k 5 120 " + std::string(ATC_BINARY) + " " + args); }
  /// Rewrites `file`'s /config: for each "section.key=value", the key's line in its section
  /// (added at the section's end if absent).
  void Craft(const std::string& file, const std::vector<std::string>& edits) const {
    std::string py =
        "import sys, h5py\n"
        "f = h5py.File(sys.argv[1], 'r+')\n"
        "text = f['config'][()].decode()\n"
        "for edit in sys.argv[2:]:\n"
        "    key, value = edit.split('=', 1)\n"
        "    sec, name = key.split('.', 1)\n"
        "    out, section, done = [], None, False\n"
        "    for line in text.split('\\n'):\n"
        "        if line.startswith('['):\n"
        "            if section == sec and not done: out.append(name + ' = ' + value); done = True\n"
        "            section = line.strip('[]')\n"
        "        elif section == sec and line.split('=')[0].strip() == name:\n"
        "            line = name + ' = ' + value; done = True\n"
        "        out.append(line)\n"
        "    if not done: out += ['[' + sec + ']', name + ' = ' + value]\n"
        "    text = '\\n'.join(out)\n"
        "del f['config']\n"
        "f.create_dataset('config', data=text, dtype=h5py.string_dtype('utf-8'))\n";
    std::ofstream(dir_ + "/craft.py") << py;
    std::string cmd = std::string(ATC_PYTHON) + " " + Q(dir_ + "/craft.py") + " " + Q(file);
    for (const std::string& e : edits) cmd += " " + Q(e);
    const Outcome r = Shell(cmd);
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  void ExpectRefused(const Outcome& r, const std::string& must, const std::string& what) const {
    EXPECT_EQ(r.exit_code, 2) << what << ": " << r.err;
    EXPECT_EQ(Lines(r.err), 1) << what << ": " << r.err;
    EXPECT_EQ(r.err.rfind("atc: error: ", 0), 0u) << what << ": " << r.err;
    EXPECT_NE(r.err.find(must), std::string::npos) << what << ": " << r.err;
  }
};

/// The values of the configuration classes, crafted into a file's /config: `run --from` and
/// `analyze` refuse them with the message the command line gives (exit 2), and write nothing.
TEST_F(AtcInputsTest, CraftedConfigTextsAreRefusedAsTheCommandLineIs) {
  const std::string effects = "--solver.t_final=0.2 --output.rate_hz=100 --camera.fps=60 --actuator.rate_hz=500";
  const std::string base = Path("base.h5"), projected = Path("projected.h5");
  ASSERT_LE(Atc("run -q -o " + base + " " + effects).exit_code, 4);
  ASSERT_LE(Atc("run -q -o " + projected + " --solver.t_final=0.2 --output.rate_hz=100 --controller.projection=box").exit_code, 4);
  struct Hostile {
    const char* name;
    std::string file;
    std::vector<std::string> edits;
    const char* must;
  };
  const std::vector<Hostile> cases = {
      {"frames_closer_than_the_tolerance", base, {"camera.fps=1e13"}, "camera.fps = '10000000000000': frames must be at least"},
      {"ticks_closer_than_the_tolerance", base, {"actuator.rate_hz=1e15"}, "actuator.rate_hz = '1e+15'"},
      {"ticks_beyond_the_step_budget", base, {"solver.max_steps=50"}, "more than solver.max_steps = 50"},
      {"frames_in_flight", base, {"camera.fps=1e8", "camera.latency=0.19", "solver.max_steps=1e8"}, "frames are in flight"},
      {"arm_that_underflows", base, {"robot.l1=1e-200", "robot.l2=1e-200"}, "robot.l1 = '1e-200'"},
      {"width_whose_bound_overflows", projected, {"controller.projection_width=1e200"}, "controller.projection_width"},
      // (With all five trajectory keys: the complete section of earlier releases, whose keys of
      // other types are ignored, docs/input-ranges.md.)
      {"setpoint_out_of_reach", base, {"trajectory.type=setpoint", "trajectory.point=2000 200", "trajectory.offset=0 0"},
       "trajectory.point = '2000 200': x_d = (2000, 200) px is the tip at |p| = 4.75 m, outside the reach"},
      {"circle_out_of_reach", base, {"trajectory.radius=600 150"}, "trajectory.radius = '600 150'"},
      {"key_of_another_trajectory_type", base, {"trajectory.offset=1 1"}, "is read by trajectory.type = sines only"},
      {"sines_without_terms", base, {"trajectory.type=sines", "trajectory.offset=420 200", "trajectory.point=540 200"},
       "needs at least one term"},
      {"radius_of_a_setpoint", base, {"trajectory.type=setpoint", "trajectory.point=540 200"},
       "trajectory.center = '420 200': is read by trajectory.type = circle only"},
  };
  for (const Hostile& h : cases) {
    const std::string crafted = Path(std::string(h.name) + ".h5");
    ASSERT_EQ(Shell("cp " + h.file + " " + crafted).exit_code, 0);
    Craft(crafted, h.edits);
    const std::string out = Path(std::string(h.name) + ".replay.h5");
    ExpectRefused(Atc("run --from " + crafted + " --run 0 -o " + out), h.must, std::string(h.name) + " (run --from)");
    EXPECT_FALSE(Exists(out)) << h.name;
    ExpectRefused(Atc("analyze -q --audit 1 " + crafted), h.must, std::string(h.name) + " (analyze --audit)");
  }
}

/// A crafted value of /sweep/draws (a grid value of camera.fps made 1e13) is refused before the
/// audit re-simulates it: the reader finds it differs from the grid value its /config gives that
/// run (docs/reliability-io.md), before any run is verified.
TEST_F(AtcInputsTest, CraftedDrawsAreRefusedBeforeTheAuditSimulatesThem) {
  const std::string sweep = Path("grid.h5");
  const Outcome made = Atc("sweep -q --threads 1 -o " + sweep + " --runs 1 --solver.t_final=0.2 --output.rate_hz=100 "
                           "--camera.fps=60 '--sweep.camera.fps=grid 30 60'");
  ASSERT_LE(made.exit_code, 4) << made.err;
  const std::string py = std::string(ATC_PYTHON) +
                         " -c \"import h5py, sys; f = h5py.File(sys.argv[1], 'r+'); d = f['sweep/draws']; v = d[()]; "
                         "v[:, 0] = 1e13; d[...] = v\" " + sweep;
  ASSERT_EQ(Shell(py).exit_code, 0);
  ExpectRefused(Atc("analyze -q --audit 2 " + sweep), "/sweep/draws row 0 (run 0) has camera.fps = 1", "crafted draws");
}

/// An option and the key it sets, both on one command line: refused naming both.
TEST_F(AtcInputsTest, AnOptionAndItsKeyTogetherAreRefused) {
  const std::string out = Path("o.h5");
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"sweep -q -o " + out + " --runs 3 --sweep.runs=4", "--runs and --sweep.runs"},
      {"sweep -q -o " + out + " --runs 3 --sweep.runs 3", "--runs and --sweep.runs"},
      {"sweep -q -o " + out + " --runs 3 --seed 1 --sweep.seed=2", "--seed and --sweep.seed"},
      {"run -q -o " + out + " --allow-unstable-gains --controller.allow_unstable_gains=false",
       "--allow-unstable-gains and --controller.allow_unstable_gains"},
      {"sweep -q -o " + out + " --runs 2 --allow-unstable-gains --controller.allow_unstable_gains=true",
       "--allow-unstable-gains and --controller.allow_unstable_gains"},
  };
  for (const auto& [args, must] : cases) {
    ExpectRefused(Atc(args), must, args);
    EXPECT_FALSE(Exists(out)) << args;
  }
}

/// Output to a full disk is lost: exit 1 and one line on stderr, for every command (it was 0).
/// A reader that closed the pipe keeps the command's own code.
TEST_F(AtcInputsTest, OutputLostToAFullDiskExitsOne) {
  if (!Exists("/dev/full")) GTEST_SKIP() << "no /dev/full";
  const std::string run = Path("r.h5"), sweep = Path("s.h5");
  ASSERT_EQ(Atc("run -q -o " + run + " --solver.t_final=0.1 --output.rate_hz=100").exit_code, 0);
  ASSERT_EQ(Atc("sweep -q --threads 1 -o " + sweep + " --runs 2 --solver.t_final=0.1 --output.rate_hz=100 "
                "'--sweep.controller.kp=uniform 0.9 1.1'").exit_code, 0);
  const std::vector<std::string> commands = {
      "--help", "--version", "run --help", "sweep --help", "analyze --help", "merge --help",
      "run -o " + Path("r2.h5") + " --solver.t_final=0.1 --output.rate_hz=100",
      "sweep --threads 1 -o " + Path("s2.h5") + " --runs 2 --solver.t_final=0.1 --output.rate_hz=100 "
      "'--sweep.controller.kp=uniform 0.9 1.1'",
      "analyze " + run, "merge " + Path("m.h5") + " " + Path("s0.h5") + " " + Path("s1.h5")};
  for (const char* shard : {"0", "1"})
    ASSERT_EQ(Atc("sweep -q --threads 1 -o " + Path(std::string("s") + shard + ".h5") + " --shard " + shard +
                  "/2 --runs 2 --solver.t_final=0.1 --output.rate_hz=100 '--sweep.controller.kp=uniform 0.9 1.1'").exit_code, 0);
  for (const std::string& c : commands) {
    const Outcome r = Shell(std::string(ATC_BINARY) + " " + c + " >/dev/full");
    EXPECT_EQ(r.exit_code, 1) << c << ": " << r.err;
    // One error line, the last (a sweep's progress lines come before it).
    const std::string last = r.err.substr(r.err.rfind('\n', r.err.size() - 2) + 1);
    EXPECT_EQ(last, "atc: error: writing to stdout failed (No space left on device): the output is lost\n") << c << ": " << r.err;
    EXPECT_EQ(r.err.find("atc: error: "), r.err.rfind("atc: error: ")) << c << ": " << r.err;
  }
  // A closed pipe (the reader stopped reading): the code is the command's.
  EXPECT_EQ(Shell(std::string(ATC_BINARY) + " run --help | true").exit_code, 0);
  EXPECT_EQ(Shell("bash -c " + Q(std::string(ATC_BINARY) + " analyze " + run + " | head -c 1 >/dev/null; exit ${PIPESTATUS[0]}"))
                .exit_code,
            0);
}

/// Control bytes of a file name are escaped on stdout (the run and sweep summaries, analyze's
/// banner): a name with a newline and an ANSI escape is one line, shown as \x0a and \x1b.
TEST_F(AtcInputsTest, ControlBytesOfFileNamesAreEscapedOnStdout) {
  const std::string name = Path("a\nb\x1b[31mc.h5");
  const std::string quoted = Q(name);
  const Outcome run = Atc("run -o " + quoted + " --solver.t_final=0.1 --output.rate_hz=100");
  ASSERT_EQ(run.exit_code, 0) << run.err;
  const Outcome sweep = Atc("sweep --threads 1 -o " + Q(Path("s\x07w.h5")) +
                            " --runs 2 --solver.t_final=0.1 --output.rate_hz=100 '--sweep.controller.kp=uniform 0.9 1.1'");
  ASSERT_EQ(sweep.exit_code, 0) << sweep.err;
  const Outcome analyze = Atc("analyze " + quoted);
  ASSERT_EQ(analyze.exit_code, 0) << analyze.err;
  for (const Outcome* r : {&run, &sweep, &analyze}) {
    EXPECT_EQ(r->out.find('\x1b'), std::string::npos) << r->out;
    EXPECT_EQ(r->out.find('\x07'), std::string::npos) << r->out;
  }
  EXPECT_NE(run.out.find("a\\x0ab\\x1b[31mc.h5\n"), std::string::npos) << run.out;
  EXPECT_NE(sweep.out.find("s\\x07w.h5\n"), std::string::npos) << sweep.out;
  EXPECT_NE(analyze.out.find("a\\x0ab\\x1b[31mc.h5  ("), std::string::npos) << analyze.out;
}

/// The camera's ring of frames (fps x latency, per thread) is in the memory estimate: refused
/// under the budget before anything is allocated or written (it used to allocate it: 987 MB
/// under a 100 MiB budget, std::bad_alloc beyond).
TEST_F(AtcInputsTest, TheRingOfFramesCountsAgainstTheBudget) {
  const std::string out = Path("ring.h5");
  const std::string args = "run -o " + out + " --camera.fps=1e6 --camera.latency=5 --solver.max_steps=1e8";
  const Outcome r = Shell("ATC_MEMORY_BUDGET_MB=100 timeout -k 5 60 " + std::string(ATC_BINARY) + " " + args);
  ExpectRefused(r, "this run needs about 0.2", "ring");
  EXPECT_FALSE(Exists(out));
  const Outcome sweep = Shell("ATC_MEMORY_BUDGET_MB=100 timeout -k 5 60 " + std::string(ATC_BINARY) + " sweep --threads 2 -o " +
                              out + " --runs 1 --solver.max_steps=1e8 --camera.fps=30 '--sweep.camera.fps=grid 30 1e6' "
                              "'--sweep.camera.latency=grid 0 5'");
  ExpectRefused(sweep, "this sweep needs about 0.4", "ring of a grid");
  EXPECT_FALSE(Exists(out));
}

/// `atc sweep --check-output`: absent, finished, partial; another sweep's file or parts: exit 2
/// with one line naming both identities. Nothing is run or written.
TEST_F(AtcInputsTest, CheckOutputSaysWhoseAFileIs) {
  const std::string sweep = "sweep --threads 1 --output.rate_hz=100 '--sweep.controller.kp=uniform 0.9 1.1'";
  const std::string out = Path("s.h5");
  const std::string t = " --solver.t_final=0.1";
  Outcome r = Atc(sweep + t + " --runs 4 -o " + out + " --check-output");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out, "absent\n");
  EXPECT_FALSE(Exists(out));
  ASSERT_EQ(Atc(sweep + t + " -q --runs 4 -o " + out).exit_code, 0);
  r = Atc(sweep + t + " --runs 4 -o " + out + " --check-output");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out, "finished\n");
  const std::vector<std::string> others = {" --runs 5" + t, " --runs 4 --seed 9" + t, " --runs 4 --solver.t_final=0.2",
                                           " --runs 4 --shard 0/2" + t};
  for (const std::string& other : others) {
    r = Atc(sweep + other + " -o " + out + " --check-output");
    ExpectRefused(r, "belongs to another sweep", other);
    EXPECT_NE(r.err.find("not to this one"), std::string::npos) << r.err;
    EXPECT_EQ(r.out, "");
  }
  // Parts of this sweep, then of another one.
  const std::string part = Path("p.h5");
  ASSERT_EQ(Shell("mkdir " + part + ".parts && cp " + out + " " + part + ".parts/batch-r0-000001.h5").exit_code, 0);
  r = Atc(sweep + t + " --runs 4 -o " + part + " --check-output");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out, "partial\n");
  ExpectRefused(Atc(sweep + t + " --runs 4 --seed 3 -o " + part + " --check-output"), "batch-r0-000001.h5' belongs to another sweep",
                "parts of another sweep");
  // Not a file of atc.
  std::ofstream(Path("t.h5")) << "text";
  ExpectRefused(Atc(sweep + t + " --runs 4 -o " + Path("t.h5") + " --check-output"), "is not a finished file of this sweep",
                "not atc's");
}

/// The sweep identity of a file of an earlier release (tests/data/schema2/sweep6.h5, written at
/// cc267c9, whose /config gives every trajectory key) is what atc computes from its /config now:
/// ToIni leaves other types' keys out, and ConfigHash hashes the complete form (IdentityIni).
TEST_F(AtcInputsTest, TheSweepIdentityOfAnEarlierReleasesFileIsUnchanged) {
  const std::string file = std::string(ATC_SOURCE_DIR) + "/tests/data/schema2/sweep6.h5", ini = Path("sweep6.ini");
  ASSERT_EQ(Shell(std::string(ATC_PYTHON) + " -c \"import h5py, sys; open(sys.argv[2], 'w').write(h5py.File(sys.argv[1], 'r')"
                  "['config'][()].decode())\" " + Q(file) + " " + Q(ini)).exit_code, 0);
  ASSERT_NE(Slurp(ini).find("point = 540 200"), std::string::npos);  // a circle's /config with the set point's key
  const Outcome r = Atc("sweep --config " + Q(ini) + " --output " + Q(file) + " --check-output");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out, "finished\n") << r.err;
}

}  // namespace
