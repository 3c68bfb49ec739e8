// End-to-end tests of the `atc` executable, as a user runs it.
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "../scratch_dir.h"
#include "atc/io/hdf5_file.h"
#include "../run_file.h"

namespace {

using atc::testing::Slurp;

struct Outcome {
  int exit_code;
  std::string out, err;
};

bool Exists(const std::string& path) {
  struct stat st {};
  return stat(path.c_str(), &st) == 0;
}

class AtcCliTest : public atc::testing::ScratchDirTest {
 protected:
  /// Runs `atc ARGS` (a shell fragment), capturing stdout and stderr.
  Outcome Atc(const std::string& args) const { return Shell(std::string(ATC_BINARY) + " " + args); }
  Outcome Shell(const std::string& cmd) const {
    const std::string o = dir_ + "/stdout", e = dir_ + "/stderr";
    const int status = std::system((cmd + " >'" + o + "' 2>'" + e + "' </dev/null").c_str());
    return {WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status), Slurp(o), Slurp(e)};
  }
  static std::string Experiment(const std::string& name) {
    return std::string(ATC_SOURCE_DIR) + "/experiments/" + name;
  }
};

TEST_F(AtcCliTest, HelpListsCommandsAndEveryKeyWithDefaultAndUnit) {
  const Outcome top = Atc("--help");
  EXPECT_EQ(top.exit_code, 0);
  EXPECT_NE(top.out.find("run"), std::string::npos);
  const Outcome run = Atc("run --help");
  EXPECT_EQ(run.exit_code, 0);
  for (const char* s : {"controller.kp = 1", "solver.rtol = 1e-08", "initial.theta_d_hat = 1.67 0.485 0.6 0.125 0.6",
                        "[rad/s]", "--force", "--allow-unstable-gains"})
    EXPECT_NE(run.out.find(s), std::string::npos) << s;
  EXPECT_EQ(Atc("").exit_code, 2);
  EXPECT_EQ(Atc("fly").exit_code, 2);
}

TEST_F(AtcCliTest, PaperRunsEndToEnd) {
  for (const std::string name : {"paper_tracking", "paper_setpoint"}) {
    const std::string out = Path(name + ".h5");
    const Outcome r = Atc("run --config " + Experiment(name + ".ini") + " --output " + out);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("status           ok"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("V(0)"), std::string::npos);
    EXPECT_NE(r.out.find("RHS evals"), std::string::npos);
    const atc::testing::RunFile f = atc::testing::ReadRunFile(out);
    EXPECT_EQ(f.time.size(), 10001u);
    EXPECT_EQ(f.trajectories.at("x").shape, (std::vector<size_t>{1, 10001, 2}));
    EXPECT_EQ(f.trajectories.at("theta_d_hat").shape, (std::vector<size_t>{1, 10001, 5}));
    EXPECT_EQ(f.trajectories.at("det_J_hat").shape, (std::vector<size_t>{1, 10001}));
    EXPECT_STREQ(f.runs.at(0).status, "ok");
    EXPECT_NE(f.attributes.at("command_line").find(name + ".ini"), std::string::npos);
    EXPECT_NE(f.config.find(name == "paper_setpoint" ? "type = setpoint" : "type = circle"), std::string::npos);
  }
}

TEST_F(AtcCliTest, OverridesApplyAndAreRecorded) {
  const Outcome r = Atc("run --output " + Path("o.h5") + " --solver.t_final=0.5 --output.rate_hz 100");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const atc::testing::RunFile f = atc::testing::ReadRunFile(Path("o.h5"));
  EXPECT_EQ(f.time.size(), 51u);
  EXPECT_NE(f.config.find("t_final = 0.5"), std::string::npos);
}

struct BadRun {
  const char* name;
  std::string args;
  const char* must_mention;
};

class AtcCliBadInputTest : public AtcCliTest, public ::testing::WithParamInterface<BadRun> {};

/// Bad input: exit code 2, one line naming the setting, and no output file.
TEST_P(AtcCliBadInputTest, ExitsTwoWithOneLineAndWritesNothing) {
  { std::ofstream(Path("dup.ini")) << "[controller]\nkp = 1\nkp = 2\n"; }
  { std::ofstream(Path("unknown.ini")) << "[camera]\nfocal = 2\n"; }
  const std::string args = GetParam().args;
  std::string expanded;
  for (size_t i = 0; i < args.size(); ++i) {  // @ stands for the test's folder
    if (args[i] == '@') expanded += dir_;
    else expanded += args[i];
  }
  const Outcome r = Atc(expanded);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find(GetParam().must_mention), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_EQ(r.err.rfind("atc: error: ", 0), 0u) << r.err;
  EXPECT_FALSE(Exists(Path("out.h5")));
}

INSTANTIATE_TEST_SUITE_P(
    Cases, AtcCliBadInputTest,
    ::testing::Values(BadRun{"no_output", "run", "--output"},
                      BadRun{"unknown_option", "run -o @/out.h5 --frobnicate", "--frobnicate"},
                      BadRun{"stray_argument", "run -o @/out.h5 stray", "stray"},
                      BadRun{"unknown_key", "run -o @/out.h5 --solver.rtoll=1e-6", "solver.rtoll"},
                      BadRun{"unknown_key_in_file", "run -o @/out.h5 --config @/unknown.ini", "camera.focal"},
                      BadRun{"duplicated_key_in_file", "run -o @/out.h5 --config @/dup.ini", "controller.kp"},
                      BadRun{"missing_config", "run -o @/out.h5 --config @/nope.ini", "nope.ini"},
                      BadRun{"bad_number", "run -o @/out.h5 --controller.kv=abc", "controller.kv"},
                      BadRun{"nan", "run -o @/out.h5 --controller.alpha=nan", "controller.alpha"},
                      BadRun{"wrong_length", "run -o @/out.h5 '--initial.theta_k_hat=1 2 3'", "initial.theta_k_hat"},
                      BadRun{"nonpositive_gain", "run -o @/out.h5 --controller.gamma_k=0", "controller.gamma_k"},
                      BadRun{"nonpositive_tolerance", "run -o @/out.h5 --solver.atol=0", "solver.atol"},
                      BadRun{"t_final_zero", "run -o @/out.h5 --solver.t_final=0", "solver.t_final"},
                      BadRun{"rate_zero", "run -o @/out.h5 --output.rate_hz=0", "output.rate_hz"},
                      BadRun{"singular_start", "run -o @/out.h5 '--initial.theta_k_hat=400 1e-9 500 1e-9'",
                             "initial.theta_k_hat"},
                      BadRun{"gains_violate_26", "run -o @/out.h5 --controller.alpha=0.5", "--allow-unstable-gains"},
                      BadRun{"missing_folder", "run -o @/no/such/out.h5", "does not exist"},
                      BadRun{"empty_value", "run -o @/out.h5 --controller.kp=", "controller.kp"}),
    [](const auto& info) { return std::string(info.param.name); });

TEST_F(AtcCliTest, ExistingOutputIsKeptWithoutForce) {
  { std::ofstream(Path("mine.h5")) << "my data"; }
  const Outcome r = Atc("run --solver.t_final=0.1 -o " + Path("mine.h5"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--force"), std::string::npos);
  EXPECT_EQ(Slurp(Path("mine.h5")), "my data");
  EXPECT_EQ(Atc("run --solver.t_final=0.1 --force -q -o " + Path("mine.h5")).exit_code, 0);
  EXPECT_NO_THROW(atc::testing::ReadRunFile(Path("mine.h5")));
}

// A configuration with a [sweep] section (as in experiments/compare/) run by atc run is one run:
// its file stores no [sweep] and atc analyze and atc run --from take it (they refused it before).
TEST_F(AtcCliTest, ASingleRunOfASweepConfigurationIsAnalysable) {
  { std::ofstream(Path("s.ini")) << "[solver]\nt_final = 0.2\n[sweep]\nruns = 5\ninitial.theta_k_hat = factor uniform 0.9 1.1\n"; }
  ASSERT_EQ(Atc("run -q --config " + Path("s.ini") + " -o " + Path("one.h5")).exit_code, 0);
  const atc::testing::RunFile f = atc::testing::ReadRunFile(Path("one.h5"));
  EXPECT_EQ(f.config.find("factor uniform"), std::string::npos) << f.config;  // no swept key (runs = 0)
  const Outcome r = Atc("analyze " + Path("one.h5"));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(Atc("run -q --from " + Path("one.h5") + " --run 0 -o " + Path("again.h5")).exit_code, 0);
}

TEST_F(AtcCliTest, FailedRunExitsThreeWithACompleteFile) {
  const Outcome r = Atc("run -o " + Path("fail.h5") + " --solver.qdot_max=1");
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.out.find("diverged"), std::string::npos) << r.out;
  const atc::testing::RunFile f = atc::testing::ReadRunFile(Path("fail.h5"));
  EXPECT_STREQ(f.runs.at(0).status, "diverged");
  EXPECT_LT(f.runs.at(0).t_end, 10.0);
}

TEST_F(AtcCliTest, UnstableGainsRunOnlyWhenAllowedAndSaySo) {
  const Outcome r = Atc("run -o " + Path("u.h5") + " --controller.alpha=0.5 --solver.t_final=1 --allow-unstable-gains");
  EXPECT_NE(r.exit_code, 2) << r.err;
  EXPECT_NE(r.out.find("violate (26)"), std::string::npos) << r.out;
  const atc::testing::RunFile f = atc::testing::ReadRunFile(Path("u.h5"));
  EXPECT_NE(f.config.find("allow_unstable_gains = true"), std::string::npos);
}

/// analysis/plot_paper.py draws the paper's figures from a run file, headless.
TEST_F(AtcCliTest, FigureScriptWritesTheImages) {
  ASSERT_EQ(Atc("run -q -o " + Path("fig.h5") + " --solver.t_final=1").exit_code, 0);
  const Outcome r = Shell(std::string("MPLBACKEND=Agg ") + ATC_PYTHON + " " + ATC_SOURCE_DIR +
                          "/analysis/plot_paper.py " + Path("fig.h5") + " --outdir " + dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* key : {"task_path", "position_error", "velocity_error", "dynamic_estimates", "kinematic_estimates",
                          "observer_position_error", "observer_velocity_error", "torques", "lyapunov"}) {
    struct stat st {};
    const std::string png = Path(std::string("fig_") + key + ".png");
    ASSERT_EQ(stat(png.c_str(), &st), 0) << png;
    EXPECT_GT(st.st_size, 10000) << png;
  }
  const Outcome bad = Shell(std::string(ATC_PYTHON) + " " + ATC_SOURCE_DIR + "/analysis/plot_paper.py " +
                            Path("none.h5"));
  EXPECT_EQ(bad.exit_code, 2);
}

}  // namespace
