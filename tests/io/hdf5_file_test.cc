#include "atc/io/hdf5_file.h"

#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>

#include <gtest/gtest.h>

#include "../scratch_dir.h"
#include "atc/experiment/registry.h"

namespace atc::io {
namespace {

/// Equal bit for bit (NaN padding included).
bool SameBits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

class Hdf5FileTest : public atc::testing::ScratchDirTest {
 protected:
  static experiment::RunResult Simulate(const experiment::Config& c) {
    experiment::Simulator sim;
    experiment::RunResult r;
    sim.Run(c, r);
    return r;
  }
  /// A one-run file of a finished result, written directly with RunFileWriter.
  void WriteOne(const std::string& path, const experiment::Config& c, const experiment::RunResult& r) {
    const std::unique_ptr<closed_loop::Model> m = experiment::MakeModel(c);
    RunFileWriter w(path, MakeMeta(c, *m, "run", "atc run --test"), *m, r.time, 1, false);
    w.Append(MakeRunRow(0, 0, r.summary), r.summary.figures, r.log, {});
    w.Close();
  }
};

TEST_F(Hdf5FileTest, WriteThenReadBack) {
  for (const experiment::ControllerType& type : experiment::Registry()) {
    SCOPED_TRACE(type.name);
    experiment::Config c;
    c.controller.type = type.name;
    c.solver.t_final = 1.0;
    c.solver.max_steps = 300;  // stops early: exercises the NaN padding
    const experiment::RunResult r = Simulate(c);
    ASSERT_EQ(r.summary.status, "CV_TOO_MUCH_WORK");
    const std::string path = Path(type.name + ".h5");
    WriteOne(path, c, r);

    const RunFileReader f(path);
    const std::unique_ptr<closed_loop::Model> m = experiment::MakeModel(c);
    EXPECT_EQ(f.attributes().at("schema"), kSchema);
    EXPECT_EQ(f.schema_version(), 4);
    EXPECT_EQ(f.attributes().at("controller"), type.name);
    EXPECT_EQ(f.meta().controller, type.name);
    EXPECT_EQ(f.attributes().at("command_line"), "atc run --test");
    EXPECT_EQ(f.attributes().at("sundials_version").substr(0, 2), "6.");
    EXPECT_EQ(f.meta().config, experiment::ToIni(c));
    EXPECT_EQ(f.time(), r.time);
    // The file names the model's blocks, channels and figures, in order.
    ASSERT_EQ(f.blocks().size(), m->blocks().size());
    for (size_t i = 0; i < f.blocks().size(); ++i) {
      EXPECT_EQ(f.blocks()[i].name, m->blocks()[i].name);
      EXPECT_EQ(f.blocks()[i].offset, m->blocks()[i].offset);
    }
    ASSERT_EQ(f.channels().size(), m->channels().size());
    EXPECT_EQ(f.meta().figure_names, m->figures());
    experiment::SampleLog log;
    f.ReadSamples(0, &log);
    EXPECT_TRUE(SameBits(log.states, r.log.states));
    EXPECT_TRUE(SameBits(log.channels, r.log.channels));
    EXPECT_TRUE(std::isnan(log.states.back()));
    ASSERT_EQ(f.runs().size(), 1u);
    EXPECT_STREQ(f.runs()[0].status, "CV_TOO_MUCH_WORK");
    EXPECT_EQ(f.runs()[0].t_end, r.summary.t_end);
    EXPECT_EQ(f.runs()[0].steps, r.summary.stats.steps);
    EXPECT_TRUE(SameBits(f.figures(0), r.summary.figures));
    EXPECT_EQ(f.parameter("theta_k"), (std::vector<double>{400, 480, 500, 600}));
    // The stored configuration replays the run exactly.
    experiment::Config replay;
    experiment::ApplyIni(replay, f.meta().config, "stored");
    const experiment::RunResult again = Simulate(replay);
    EXPECT_TRUE(SameBits(again.log.states, r.log.states));
  }
}

/// `atc run`'s file (SimulateToFile) holds the same values as a file written from the finished
/// result, for a complete run and for one that stopped early (its NaN padding included), and
/// the row carries what before_row set.
TEST_F(Hdf5FileTest, SimulatedFileEqualsTheFinishedResult) {
  experiment::Config done;
  done.solver.t_final = 1.0;
  experiment::Config stopped = done;
  stopped.solver.max_steps = 150;
  for (const experiment::Config& c : {done, stopped}) {
    const experiment::RunResult whole = Simulate(c);
    EXPECT_EQ(whole.summary.ok(), c.solver.max_steps == done.solver.max_steps) << "the stopped case must stop";
    WriteOne(Path("whole.h5"), c, whole);
    experiment::Simulator sim;
    experiment::RunResult streamed;
    SimulateToFile(sim, c, Path("streamed.h5"), WriteOptions{}, &streamed,
                   [](experiment::RunResult& r) { r.summary.identity_residual = 42.0; });
    const RunFileReader a(Path("whole.h5")), b(Path("streamed.h5"));
    SCOPED_TRACE(whole.summary.status);
    experiment::SampleLog la, lb;
    a.ReadSamples(0, &la);
    b.ReadSamples(0, &lb);
    EXPECT_TRUE(SameBits(la.states, lb.states));
    EXPECT_TRUE(SameBits(la.channels, lb.channels));
    EXPECT_EQ(a.time(), b.time());
    ASSERT_EQ(b.runs().size(), 1u);
    EXPECT_STREQ(a.runs()[0].status, b.runs()[0].status);
    EXPECT_EQ(a.runs()[0].steps, b.runs()[0].steps);
    EXPECT_EQ(b.runs()[0].identity_residual, 42.0);
    std::remove(Path("whole.h5").c_str());
    std::remove(Path("streamed.h5").c_str());
  }
}

/// ScanRuns gives every row with its figures, as the reader does.
TEST_F(Hdf5FileTest, ScanRunsGivesRowsAndFigures) {
  experiment::Config c;
  c.solver.t_final = 0.2;
  const experiment::RunResult r = Simulate(c);
  WriteOne(Path("s.h5"), c, r);
  int rows = 0;
  ScanRuns(Path("s.h5"), [&](const RunRow& row, const std::vector<double>& figures) {
    ++rows;
    EXPECT_EQ(row.steps, r.summary.stats.steps);
    EXPECT_TRUE(SameBits(figures, r.summary.figures));
  });
  EXPECT_EQ(rows, 1);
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
  { std::ofstream(Path("keep.h5")) << "precious"; }
  experiment::Simulator sim;
  experiment::RunResult r;
  EXPECT_THROW(SimulateToFile(sim, c, Path("keep.h5"), WriteOptions{}, &r), FileError);
  std::ifstream in(Path("keep.h5"));
  std::string content;
  in >> content;
  EXPECT_EQ(content, "precious");
  WriteOptions force;
  force.force = true;
  SimulateToFile(sim, c, Path("keep.h5"), force, &r);
  EXPECT_NO_THROW(RunFileReader(Path("keep.h5")));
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
  EXPECT_THROW(RunFileReader(Path("text.h5")), FileError);
  EXPECT_THROW(RunFileReader(Path("empty.h5")), FileError);
  EXPECT_THROW(RunFileReader(Path("absent.h5")), FileError);
  // A truncated copy of a good file.
  experiment::Config c;
  c.solver.t_final = 0.5;
  experiment::Simulator sim;
  experiment::RunResult r;
  SimulateToFile(sim, c, Path("good.h5"), WriteOptions{}, &r);
  struct stat st {};
  ASSERT_EQ(stat(Path("good.h5").c_str(), &st), 0);
  ASSERT_EQ(std::system(("head -c " + std::to_string(st.st_size / 2) + " '" + Path("good.h5") + "' > '" +
                         Path("cut.h5") + "'").c_str()), 0);
  try {
    const RunFileReader cut(Path("cut.h5"));
    experiment::SampleLog log;
    cut.ReadSamples(0, &log);
    FAIL() << "a truncated file was accepted";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("cut.h5"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace atc::io
