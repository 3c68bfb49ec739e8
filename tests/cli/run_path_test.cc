// The run path of atc run (src/cli/run_path.h): the plan made once, simulated, verified and
// written, and the same plan run without io (what a Python module does).
#include "../../src/cli/run_path.h"

#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <cstring>
#include <fstream>
#include <stdexcept>

#include <gtest/gtest.h>

#include "../scratch_dir.h"
#include "atc/analysis/verification.h"
#include "atc/experiment/registry.h"

namespace atc::cli {
namespace {

/// Equal bit for bit (NaN padding included).
bool SameBits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

class RunPathTest : public atc::testing::ScratchDirTest {};

/// The file RunToFile writes holds what the plan's run, simulated and verified without io,
/// gives: the samples (NaN padding of a run that stopped early included), the row, and the
/// verdict; for a complete run and for one that stopped early, verified or not.
TEST_F(RunPathTest, TheFileHoldsThePlansRunAndVerdictAsComputedWithoutIo) {
  experiment::Config done;
  done.solver.t_final = 1.0;
  experiment::Config stopped = done;
  stopped.solver.max_steps = 150;
  experiment::Config unverified = done;
  unverified.output.verify = false;
  for (const experiment::Config& c : {done, stopped, unverified}) {
    // Without io: a plan, a simulation, a verdict.
    const experiment::RunPlan plan = experiment::MakeRunPlan(c);
    experiment::Simulator sim;
    experiment::RunResult alone;
    sim.Run(plan, alone);
    const experiment::RunVerdict verdict =
        c.output.verify ? analysis::VerifyResult(plan, alone) : experiment::RunVerdict{};
    SCOPED_TRACE(alone.summary.status + (c.output.verify ? " verified" : " not verified"));
    EXPECT_EQ(alone.summary.ok(), c.solver.max_steps == done.solver.max_steps) << "the stopped case must stop";
    // Verified or not (a stopped run may be judged or not judged: verification.h's rule).
    EXPECT_EQ(verdict.state == experiment::RunVerdict::State::kNotRun, !c.output.verify) << verdict.reason;
    // The run path.
    FinishedRun written;
    RunToFile(plan, sim, Path("run.h5"), RunFileOptions{"atc run --test", false}, &written);
    EXPECT_TRUE(SameBits(written.result.log.states, alone.log.states));
    EXPECT_EQ(written.verdict.stored(), verdict.stored());
    EXPECT_EQ(0, std::memcmp(&written.verdict.max_V_rate, &verdict.max_V_rate, sizeof(double)));
    const io::RunFileReader f(Path("run.h5"));
    experiment::SampleLog log;
    f.ReadSamples(0, &log);
    EXPECT_TRUE(SameBits(log.states, alone.log.states));
    EXPECT_TRUE(SameBits(log.channels, alone.log.channels));
    EXPECT_EQ(f.time(), plan.time);
    ASSERT_EQ(f.runs().size(), 1u);
    EXPECT_STREQ(f.runs()[0].status, alone.summary.status.c_str());
    EXPECT_EQ(f.runs()[0].steps, alone.summary.stats.steps);
    EXPECT_EQ(f.runs()[0].verified, verdict.stored());
    EXPECT_EQ(f.runs()[0].identity_residual, verdict.identity_residual);
    EXPECT_EQ(0, std::memcmp(&f.runs()[0].max_V_rate, &verdict.max_V_rate, sizeof(double)));
    EXPECT_EQ(f.attributes().at("sundials_version"), BuildProvenance().sundials_version);
    EXPECT_EQ(f.attributes().at("command_line"), "atc run --test");
    std::remove(Path("run.h5").c_str());
  }
}

/// An exception inside the run (solver.fault = throw, an internal error) reaches the caller, and
/// nothing is left behind: the file was created before the run, under its temporary name.
TEST_F(RunPathTest, AnInternalErrorInTheRunLeavesNothingBehind) {
  experiment::Config c;
  c.solver.t_final = 0.5;
  c.solver.fault = experiment::SolverConfig::Fault::kThrow;
  c.solver.fault_time = 0.1;
  experiment::Simulator sim;
  FinishedRun r;
  EXPECT_THROW(RunToFile(experiment::MakeRunPlan(c), sim, Path("x.h5"), RunFileOptions{}, &r), std::runtime_error);
  struct stat st {};
  EXPECT_NE(stat(Path("x.h5").c_str(), &st), 0);
  EXPECT_EQ(std::system(("test -z \"$(ls -A '" + dir_ + "')\"").c_str()), 0) << "a temporary file was left";
}

TEST_F(RunPathTest, NeverOverwritesWithoutForce) {
  experiment::Config c;
  c.solver.t_final = 0.05;
  const experiment::RunPlan plan = experiment::MakeRunPlan(c);
  { std::ofstream(Path("keep.h5")) << "precious"; }
  experiment::Simulator sim;
  FinishedRun r;
  EXPECT_THROW(RunToFile(plan, sim, Path("keep.h5"), RunFileOptions{}, &r), io::FileError);
  std::ifstream in(Path("keep.h5"));
  std::string content;
  in >> content;
  EXPECT_EQ(content, "precious");
  RunToFile(plan, sim, Path("keep.h5"), RunFileOptions{"", true}, &r);
  EXPECT_NO_THROW(io::RunFileReader(Path("keep.h5")));
  // No temporary file is left behind.
  EXPECT_NE(access(Path("keep.h5.tmp-" + std::to_string(getpid())).c_str(), F_OK), 0);
}

/// A plan validates: MakeRunPlan refuses what Validate refuses, naming the key, and its model is
/// the configuration's (the simulator uses it, not one of its own).
TEST(RunPlanTest, MakeRunPlanValidatesAndTheSimulatorRunsThePlansModel) {
  experiment::Config bad;
  bad.solver.rtol = -1;
  try {
    experiment::MakeRunPlan(bad);
    FAIL() << "a negative rtol was accepted";
  } catch (const experiment::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("solver.rtol"), std::string::npos) << e.what();
  }
  experiment::Config c;
  c.controller.type = "slotine_li_known_kinematics";
  c.solver.t_final = 0.1;
  const experiment::RunPlan plan = experiment::MakeRunPlan(c);
  EXPECT_EQ(plan.model->type(), "slotine_li_known_kinematics");
  EXPECT_EQ(plan.time, experiment::SampleTimes(c));
  experiment::Simulator sim;
  experiment::RunResult r;
  sim.Run(plan, r);
  EXPECT_EQ(&sim.model(), plan.model.get());
  EXPECT_TRUE(r.summary.ok()) << r.summary.status;
}

}  // namespace
}  // namespace atc::cli
