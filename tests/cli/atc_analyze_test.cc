// End-to-end tests of `atc analyze` and analysis/report.py on real and doctored files.
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "../scratch_dir.h"
namespace {

const std::string kAtc = ATC_BINARY;
const std::string kPython = ATC_PYTHON;

int Shell(const std::string& cmd) {
  const int status = std::system(cmd.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

using atc::testing::Slurp;

class AtcAnalyzeTest : public atc::testing::ScratchDirTest {
 protected:
  int Atc(const std::string& args) const { return Shell(kAtc + " " + args + " >'" + dir_ + "/out' 2>'" + dir_ + "/err' </dev/null"); }
  std::string Out() const { return Slurp(dir_ + "/out"); }
  std::string Err() const { return Slurp(dir_ + "/err"); }
  /// Runs a Python snippet with h5py; `F` is the file's path.
  int Py(const std::string& file, const std::string& code) const {
    std::ofstream(Path("edit.py")) << "import sys, json, h5py, numpy as np\nF = sys.argv[1]\n" << code << "\n";
    return Shell(kPython + " " + Path("edit.py") + " '" + file + "' >>'" + dir_ + "/py' 2>&1");
  }
  /// A JSON field read back by Python's json module (proves the report parses).
  std::string Json(const std::string& file, const std::string& expr) const {
    std::ofstream(Path("read_report.py")) << "import json, sys\nj = json.load(open(sys.argv[1]))\nprint(" << expr << ")\n";
    Shell(kPython + " " + Path("read_report.py") + " '" + file + "' >'" + dir_ + "/json.out' 2>&1");
    std::string s = Slurp(dir_ + "/json.out");
    while (!s.empty() && s.back() == '\n') s.pop_back();
    return s;
  }
};

TEST_F(AtcAnalyzeTest, PaperRunsPassAndTheJsonReportParses) {
  for (const std::string type : {"circle", "setpoint"}) {
    const std::string f = Path(type + ".h5"), j = Path(type + ".json");
    ASSERT_EQ(Atc("run -q -o " + f + " --trajectory.type=" + type), 0) << Err();
    const std::string before = Slurp(f);
    EXPECT_EQ(Atc("analyze " + f + " --json " + j), 0) << Out() << Err();
    EXPECT_EQ(Slurp(f), before) << "analyze modified its input";
    EXPECT_EQ(Json(j, "j['runs_analysed'], j['runs_passed'], j['failing_runs']"), "1 1 []");
    EXPECT_EQ(Json(j, "sorted(j['runs'][0]['checks'].keys())"),
              "['balance', 'complete', 'derivative', 'identity', 'logged', 'margin', 'monotone', 'rate']");
    EXPECT_EQ(Json(j, "all(c['pass'] for c in j['runs'][0]['checks'].values())"), "True");
    EXPECT_EQ(Json(j, "j['runs'][0]['samples']"), "10001");
    EXPECT_EQ(Json(j, "j['runs'][0]['checks']['identity']['worst'] < 1e-10"), "True");
    EXPECT_EQ(Json(j, "sorted(j['runs'][0]['stats'].keys())[:3]"), "['V0', 'V_end', 'control_effort']");
    EXPECT_EQ(Json(j, "j['runs'][0]['stats']['peak_tau'] > 1e4"), "True");
  }
  EXPECT_EQ(Atc("analyze " + Path("circle.h5") + " --json " + Path("circle.json")), 2) << "json exists";
}

TEST_F(AtcAnalyzeTest, ADoctoredSampleFailsWithTheRightReport) {
  const std::string f = Path("doctored.h5"), j = Path("doctored.json");
  ASSERT_EQ(Atc("run -q -o " + f), 0);
  ASSERT_EQ(Py(f, "h = h5py.File(F, 'r+'); h['trajectories/theta_k_hat'][0, 5000, 0] += 5.0; h.close()"), 0);
  EXPECT_EQ(Atc("analyze " + f + " --json " + j), 4) << Out();
  EXPECT_EQ(Json(j, "j['failing_runs']"), "[0]");
  EXPECT_EQ(Json(j, "j['runs'][0]['checks']['monotone']['pass'], j['runs'][0]['checks']['balance']['pass']"),
            "False False");
  EXPECT_EQ(Json(j, "abs(j['runs'][0]['checks']['balance']['t_worst'] - 5.0) < 0.002"), "True");
  EXPECT_EQ(Json(j, "j['runs'][0]['checks']['logged']['pass']"), "False");  // the logged V disagrees
  EXPECT_EQ(Json(j, "j['runs'][0]['checks']['identity']['pass']"), "True");
}

TEST_F(AtcAnalyzeTest, ARunOfAFlippedObserverLabelledAsTheTrueControllerFails) {
  const std::string f = Path("flipped.h5"), j = Path("flipped.json");
  ASSERT_EQ(Atc("run -q -o " + f + " --controller.mutation=observer_sign --solver.t_final=2"), 4)
      << "its own checks already fail: the paper's V is no Lyapunov function for it";
  ASSERT_EQ(Py(f, "h = h5py.File(F, 'r+'); c = h['config'][()].decode(); del h['config']\n"
                  "h['config'] = c.replace('mutation = observer_sign', 'mutation = none'); h.close()"),
            0);
  EXPECT_EQ(Atc("analyze " + f + " --json " + j), 4) << Out();
  EXPECT_EQ(Json(j, "j['runs'][0]['checks']['balance']['pass'], j['runs'][0]['checks']['derivative']['pass']"),
            "False False");
}

TEST_F(AtcAnalyzeTest, GainsOutsideTheConditionGiveARealViolationThatTheAuditConfirms) {
  const std::string f = Path("unstable.h5"), j = Path("unstable.json");
  ASSERT_EQ(Atc("run -q -o " + f + " --controller.lambda=60 --allow-unstable-gains --solver.t_final=2"), 4);
  EXPECT_EQ(Atc("analyze " + f + " --audit 1 --json " + j), 4) << Out();
  EXPECT_EQ(Json(j, "j['runs'][0]['checks']['rate']['pass'], j['runs'][0]['checks']['rate']['worst'] > 0"),
            "False True");
  EXPECT_EQ(Json(j, "j['runs'][0]['audit']['verdict']"), "real violation");
  EXPECT_NE(Out().find("real (persists"), std::string::npos) << Out();
}

/// Issue 22: a negligible effect (a 100 kHz torque hold) put a real violation (lambda = 60, exit 4)
/// outside the theory, and atc run said "Lyapunov checks pass" and exited 0, as did analyze. Now
/// the run is not judged (exit 5), the rate violation is reported, and the robustness figures
/// stand in the verdict's place.
TEST_F(AtcAnalyzeTest, ANegligibleEffectDoesNotTurnAViolationIntoAPass) {
  const std::string f = Path("hold.h5");
  EXPECT_EQ(Atc("run -o " + f + " --controller.lambda=60 --allow-unstable-gains --solver.t_final=1 --output.rate_hz=200"
                " --actuator.rate_hz=100000"),
            5)
      << Out() << Err();
  EXPECT_NE(Out().find("Lyapunov checks  not judged: outside the theory"), std::string::npos) << Out();
  EXPECT_NE(Out().find("in its place     V' > 0 at"), std::string::npos) << Out();
  EXPECT_EQ(Out().find("pass"), std::string::npos) << Out();
  EXPECT_EQ(Atc("analyze " + f), 5) << Out();
  EXPECT_NE(Out().find("exceeded rate (outside the theory: reported, not failed): 1 runs"), std::string::npos) << Out();
  EXPECT_NE(Out().find("0 passed, 1 not judged, 0 failed"), std::string::npos) << Out();
  EXPECT_EQ(Out().find("failed rate"), std::string::npos) << Out();
}

/// The sweep's hint works for its save mode: with trajectories, `atc analyze FILE --runs LIST`;
/// without (save = summary, the default), `atc run --from FILE --run K`, which replays the run
/// into a file atc analyze judges; and `run --from` a one-run file needs no --run.
TEST_F(AtcAnalyzeTest, TheSweepsHintWorksForEverySaveMode) {
  const std::string sweep = " --runs 4 --sweep.seed=7 --solver.t_final=2 --output.rate_hz=100 --allow-unstable-gains"
                            " '--sweep.controller.lambda=uniform 40 60'";
  for (const std::string save : {"summary", "full"}) {
    const std::string f = Path(save + ".h5");
    ASSERT_EQ(Atc("sweep -o " + f + sweep + " --output.save=" + save), 4) << Out() << Err();
    const std::string out = Out();
    const size_t failed = out.find("    failed         ");
    ASSERT_NE(failed, std::string::npos) << out;
    const std::string first = out.substr(failed + 19, out.find_first_of(" \n", failed + 19) - failed - 19);
    if (save == "full") {
      ASSERT_NE(out.find("details: atc analyze " + f + " --runs LIST"), std::string::npos) << out;
      EXPECT_EQ(Atc("analyze " + f + " --runs " + first), 4) << Out();
    } else {
      ASSERT_NE(out.find("replay one with atc run --from " + f + " --run K -o RUN_K.h5"), std::string::npos) << out;
      const std::string one = Path("run_" + first + ".h5");
      EXPECT_EQ(Atc("run --from " + f + " --run " + first + " -o " + one), 4) << Out() << Err();
      EXPECT_EQ(Atc("analyze " + one), 4) << Out();
      EXPECT_EQ(Atc("run -q --from " + one + " -o " + Path("again.h5")), 4) << "one run: --run may be left out; " << Err();
      EXPECT_EQ(Atc("run -q --from " + f + " -o " + Path("nope.h5")), 2) << "4 runs: --run is needed";
      EXPECT_NE(Err().find("--run"), std::string::npos) << Err();
    }
  }
}

TEST_F(AtcAnalyzeTest, AuditOfAPassingSweepSaysNoise) {
  const std::string f = Path("sweep.h5");
  ASSERT_EQ(Atc("sweep -q -o " + f + " --runs 6 --solver.t_final=2 --output.rate_hz=100"
                " '--sweep.initial.theta_k_hat=factor uniform 0.8 1.2'"),
            0)
      << Err();
  EXPECT_EQ(Atc("analyze " + f + " --audit 2 --threads 2 --runs 0-3"), 0) << Out();
  EXPECT_NE(Out().find("4 runs"), std::string::npos) << Out();
  EXPECT_NE(Out().find("audit: integration noise"), std::string::npos) << Out();
  EXPECT_EQ(Atc("analyze " + f + " --runs 7"), 2);
  EXPECT_EQ(Atc("analyze " + f + " --runs 3-1"), 2);
  EXPECT_EQ(Atc("analyze " + f + " --threads 0"), 2);
}

TEST_F(AtcAnalyzeTest, UnreadableTruncatedAndForeignFilesGiveOneLineAndExitTwo) {
  const std::string good = Path("good.h5");
  ASSERT_EQ(Atc("run -q -o " + good + " --solver.t_final=1"), 0);
  ASSERT_EQ(Shell("head -c 20000 '" + good + "' > '" + Path("cut.h5") + "'"), 0);
  ASSERT_EQ(Shell(": > '" + Path("empty.h5") + "' && echo text > '" + Path("text.h5") + "'"), 0);
  ASSERT_EQ(Py(Path("foreign.h5"), "h = h5py.File(F, 'w'); h.attrs['schema'] = 'other/1'; h['x'] = [1]; h.close()"), 0);
  ASSERT_EQ(Shell("cp '" + good + "' '" + Path("nodata.h5") + "'"), 0);
  ASSERT_EQ(Py(Path("nodata.h5"), "h = h5py.File(F, 'r+'); del h['channels/V']; h.close()"), 0);
  ASSERT_EQ(Atc("run -q -o " + Path("summary.h5") + " --solver.t_final=1 --output.save=summary"), 0);
  for (const std::string name : {"cut.h5", "empty.h5", "text.h5", "foreign.h5", "nodata.h5", "summary.h5", "absent.h5"}) {
    EXPECT_EQ(Atc("analyze " + Path(name)), 2) << name << ": " << Err();
    const std::string err = Err();
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << name << ": " << err;
    EXPECT_NE(err.find(name), std::string::npos) << err;
  }
  EXPECT_EQ(Atc("analyze"), 2);
  EXPECT_EQ(Atc("analyze " + good + " " + good), 2);
}

TEST_F(AtcAnalyzeTest, ReportScriptWritesFiguresAndMarkdownForASweep) {
  const std::string f = Path("rep.h5");
  ASSERT_EQ(Atc("sweep -q -o " + f + " --runs 8 --solver.t_final=2 --output.rate_hz=50"
                " '--sweep.initial.theta_k_hat=factor uniform 0.5 1.5'"),
            0)
      << Err();
  ASSERT_EQ(Shell("MPLBACKEND=Agg " + kPython + " " + ATC_SOURCE_DIR + "/analysis/report.py " + f + " --outdir " +
                  Path("rep") + " >'" + dir_ + "/out' 2>&1"),
            0)
      << Out();
  for (const char* png : {"ecdf_convergence_time", "ecdf_final_error", "lyapunov_envelope", "initial_estimates_scatter",
                          "kinematic_estimates"}) {
    struct stat st {};
    const std::string p = Path(std::string("rep/") + png + ".png");
    ASSERT_EQ(stat(p.c_str(), &st), 0) << p << "\n" << Out();
    EXPECT_GT(st.st_size, 10000) << p;
  }
  EXPECT_NE(Slurp(Path("rep/rep_report.md")).find("ecdf_convergence_time.png"), std::string::npos);
}

}  // namespace
