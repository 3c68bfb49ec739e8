#include "atc/io/hdf5_file.h"

#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <fstream>

#include <gtest/gtest.h>

#include "../scratch_dir.h"
namespace atc::io {
namespace {

/// Equal element by element, NaN matching NaN.
bool SameValues(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i)
    if (!(a[i] == b[i] || (std::isnan(a[i]) && std::isnan(b[i])))) return false;
  return true;
}

class Hdf5FileTest : public atc::testing::ScratchDirTest {
 protected:

  static experiment::RunResult Simulate(const experiment::Config& c) {
    experiment::Simulator sim;
    experiment::RunResult r;
    sim.Run(c, r);
    return r;
  }
};

TEST_F(Hdf5FileTest, WriteThenReadBack) {
  experiment::Config c;
  c.solver.t_final = 1.0;
  c.solver.max_steps = 300;  // stops early: exercises the NaN padding
  const experiment::RunResult r = Simulate(c);
  ASSERT_EQ(r.summary.status, "CV_TOO_MUCH_WORK");
  WriteOptions o;
  o.command_line = "atc run --test";
  WriteRunFile(Path("a.h5"), c, {&r}, o);

  const RunFile f = ReadRunFile(Path("a.h5"));
  EXPECT_EQ(f.attributes.at("schema"), kSchema);
  EXPECT_EQ(f.attributes.at("command_line"), "atc run --test");
  EXPECT_EQ(f.attributes.at("sundials_version").substr(0, 2), "6.");
  EXPECT_EQ(f.config, experiment::ToIni(c));
  EXPECT_EQ(f.time, r.time);
  ASSERT_EQ(f.trajectories.at("theta_k_hat").shape, (std::vector<size_t>{1, r.time.size(), 4}));
  ASSERT_EQ(f.trajectories.at("V").shape, (std::vector<size_t>{1, r.time.size()}));
  EXPECT_TRUE(SameValues(f.trajectories.at("theta_k_hat").data, r.traj.theta_k_hat));
  EXPECT_TRUE(SameValues(f.trajectories.at("V").data, r.traj.V));
  EXPECT_TRUE(std::isnan(r.traj.V.back()));
  EXPECT_EQ(f.trajectories.at("tau").data.size(), r.traj.tau.size());
  ASSERT_EQ(f.runs.size(), 1u);
  EXPECT_STREQ(f.runs[0].status, "CV_TOO_MUCH_WORK");
  EXPECT_EQ(f.runs[0].t_end, r.summary.t_end);
  EXPECT_EQ(f.runs[0].steps, r.summary.stats.steps);
  EXPECT_EQ(f.runs[0].theta_d_hat0[3], 0.125);
  EXPECT_EQ(f.theta_k, (std::vector<double>{400, 480, 500, 600}));
  // The stored configuration replays the run exactly.
  experiment::Config replay;
  experiment::ApplyIni(replay, f.config, "stored");
  const experiment::RunResult again = Simulate(replay);
  EXPECT_TRUE(SameValues(again.traj.theta_k_hat, r.traj.theta_k_hat));
}

/// `atc run`'s file (SimulateToFile; written after the run, or streamed block by block from a
/// second thread while the solver runs) holds the same values as a file written from the
/// finished result, for a complete run and for one that stopped early (its NaN padding
/// included), and the row carries what before_row set.
TEST_F(Hdf5FileTest, SimulatedFileEqualsTheFinishedResult) {
  experiment::Config done;
  done.solver.t_final = 1.0;
  experiment::Config stopped = done;
  stopped.solver.max_steps = 150;
  for (bool concurrent : {false, true})
  for (const experiment::Config& c : {done, stopped}) {
    const experiment::RunResult whole = Simulate(c);
    EXPECT_EQ(whole.summary.ok(), c.solver.max_steps == done.solver.max_steps) << "the stopped case must stop";
    WriteOptions o;
    WriteRunFile(Path("whole.h5"), c, {&whole}, o);
    experiment::Simulator sim;
    experiment::RunResult streamed;
    o.concurrent = concurrent;
    SimulateToFile(sim, c, Path("streamed.h5"), o, &streamed,
                   [](experiment::RunResult& r) { r.summary.identity_residual = 42.0; });
    const RunFile a = ReadRunFile(Path("whole.h5")), b = ReadRunFile(Path("streamed.h5"));
    SCOPED_TRACE(whole.summary.status + (concurrent ? " concurrent" : " after the run"));
    for (const auto& [name, ds] : a.trajectories) {
      EXPECT_EQ(ds.shape, b.trajectories.at(name).shape) << name;
      EXPECT_TRUE(SameValues(ds.data, b.trajectories.at(name).data)) << name;
    }
    EXPECT_EQ(a.time, b.time);
    ASSERT_EQ(b.runs.size(), 1u);
    EXPECT_STREQ(a.runs[0].status, b.runs[0].status);
    EXPECT_EQ(a.runs[0].steps, b.runs[0].steps);
    EXPECT_EQ(b.runs[0].identity_residual, 42.0);
    std::remove(Path("whole.h5").c_str());
    std::remove(Path("streamed.h5").c_str());
  }
}

/// An error while the file is written (here: before_row throws) leaves nothing behind.
TEST_F(Hdf5FileTest, SimulatedFileLeavesNothingOnError) {
  experiment::Config c;
  c.solver.t_final = 0.5;
  experiment::Simulator sim;
  experiment::RunResult r;
  EXPECT_THROW(SimulateToFile(sim, c, Path("x.h5"), WriteOptions{}, &r,
                              [](experiment::RunResult&) { throw FileError("no space"); }),
               FileError);
  struct stat st {};
  EXPECT_NE(stat(Path("x.h5").c_str(), &st), 0);
  EXPECT_EQ(std::system(("test -z \"$(ls -A '" + dir_ + "')\"").c_str()), 0) << "a temporary file was left";
}

TEST_F(Hdf5FileTest, NeverOverwritesWithoutForce) {
  experiment::Config c;
  c.solver.t_final = 0.05;
  const experiment::RunResult r = Simulate(c);
  { std::ofstream(Path("keep.h5")) << "precious"; }
  EXPECT_THROW(WriteRunFile(Path("keep.h5"), c, {&r}, {}), FileError);
  std::ifstream in(Path("keep.h5"));
  std::string content;
  in >> content;
  EXPECT_EQ(content, "precious");
  WriteOptions force;
  force.force = true;
  WriteRunFile(Path("keep.h5"), c, {&r}, force);
  EXPECT_NO_THROW(ReadRunFile(Path("keep.h5")));
  // No temporary file is left behind.
  EXPECT_NE(access(Path("keep.h5.tmp-" + std::to_string(getpid())).c_str(), F_OK), 0);
}

TEST_F(Hdf5FileTest, RefusesBadOutputPaths) {
  EXPECT_THROW(CheckOutputPath(Path("missing/x.h5"), false), FileError);
  EXPECT_THROW(CheckOutputPath(dir_, true), FileError);  // a folder
  EXPECT_THROW(CheckOutputPath("", false), FileError);
  EXPECT_NO_THROW(CheckOutputPath(Path("new.h5"), false));
}

TEST_F(Hdf5FileTest, RefusesForeignAndDamagedFiles) {
  { std::ofstream(Path("text.h5")) << "not hdf5\n"; }
  { std::ofstream(Path("empty.h5")); }
  EXPECT_THROW(ReadRunFile(Path("text.h5")), FileError);
  EXPECT_THROW(ReadRunFile(Path("empty.h5")), FileError);
  EXPECT_THROW(ReadRunFile(Path("absent.h5")), FileError);
  // A truncated copy of a good file.
  experiment::Config c;
  c.solver.t_final = 0.5;
  const experiment::RunResult r = Simulate(c);
  WriteRunFile(Path("good.h5"), c, {&r}, {});
  struct stat st {};
  ASSERT_EQ(stat(Path("good.h5").c_str(), &st), 0);
  ASSERT_EQ(std::system(("head -c " + std::to_string(st.st_size / 2) + " '" + Path("good.h5") + "' > '" +
                         Path("cut.h5") + "'").c_str()), 0);
  try {
    ReadRunFile(Path("cut.h5"));
    FAIL() << "a truncated file was accepted";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("cut.h5"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace atc::io
