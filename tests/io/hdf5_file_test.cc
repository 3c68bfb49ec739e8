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
#include "atc/experiment/simulation.h"
#include "atc/solver/cvode_integrator.h"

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
  void WriteOne(const std::string& path, const experiment::Config& c, const experiment::RunResult& r,
                const experiment::RunVerdict& verdict = {}) {
    const std::unique_ptr<closed_loop::Model> m = experiment::MakeModel(c);
    const Provenance provenance{solver::CvodeIntegrator::SundialsVersion(), "the test's"};
    RunFileWriter w(path, MakeMeta(c, *m, "run", "atc run --test", provenance), *m, r.time, 1, false);
    w.Append(MakeRunRow(0, 0, r.summary, verdict), r.summary.figures, r.log, {});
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
    EXPECT_EQ(f.schema_version(), 3);
    EXPECT_EQ(f.attributes().at("controller"), type.name);
    EXPECT_EQ(f.meta().controller, type.name);
    EXPECT_EQ(f.attributes().at("command_line"), "atc run --test");
    EXPECT_EQ(f.attributes().at("sundials_version").substr(0, 2), "6.");  // the caller's Provenance
    EXPECT_EQ(f.attributes().at("sundials_build"), "the test's");
    EXPECT_EQ(f.meta().provenance.sundials_build, "the test's");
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

/// The row stores the verdict it is given (not the summary's: the verdict is its own type), and
/// a log without samples (a sweep's run that has no result) writes NaN, in an extendible batch
/// file as in a fixed-size contiguous one, so that the reader's storage checks hold.
TEST_F(Hdf5FileTest, RowsTakeTheVerdictAndALogWithoutSamplesIsNaN) {
  experiment::Config c;
  c.solver.t_final = 0.5;
  const experiment::RunResult r = Simulate(c);
  experiment::RunVerdict verdict;
  verdict.state = experiment::RunVerdict::State::kFail;
  verdict.failed_checks = "rate,margin";
  verdict.identity_residual = 42.0;
  verdict.max_V_rate = 3.5;
  const std::unique_ptr<closed_loop::Model> m = experiment::MakeModel(c);
  experiment::RunResult none;
  none.log.Resize(0, m->size(), m->channel_size());
  none.summary.status = experiment::status::kInternalError;
  none.summary.figures.assign(m->figures().size(), std::nan(""));
  for (const size_t expected : {size_t{0}, size_t{2}}) {  // 0: extendible (a batch), 2: contiguous
    SCOPED_TRACE(expected ? "contiguous" : "extendible");
    const std::string path = Path("rows" + std::to_string(expected) + ".h5");
    {
      RunFileWriter w(path, MakeMeta(c, *m, "run", "test", Provenance{}), *m, r.time, expected, false);
      w.Append(MakeRunRow(0, 0, r.summary, verdict), r.summary.figures, r.log, {});
      w.Append(MakeRunRow(1, 0, none.summary, {}), none.summary.figures, none.log, {});
      w.Close();
    }
    const RunFileReader f(path);
    ASSERT_EQ(f.runs().size(), 2u);
    EXPECT_EQ(f.runs()[0].verified, 0);
    EXPECT_STREQ(f.runs()[0].failed_checks, "rate,margin");
    EXPECT_EQ(f.runs()[0].identity_residual, 42.0);
    EXPECT_EQ(f.runs()[0].max_V_rate, 3.5);
    EXPECT_EQ(f.runs()[1].verified, -1);
    EXPECT_TRUE(std::isnan(f.runs()[1].max_V_rate));
    experiment::SampleLog log;
    f.ReadSamples(0, &log);
    EXPECT_TRUE(SameBits(log.states, r.log.states));
    f.ReadSamples(1, &log);
    ASSERT_EQ(log.states.size(), r.log.states.size());
    for (double v : log.states) ASSERT_TRUE(std::isnan(v));
    for (double v : log.channels) ASSERT_TRUE(std::isnan(v));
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
  WriteOne(Path("good.h5"), c, Simulate(c));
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
