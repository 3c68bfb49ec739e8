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
#include "atc/experiment/sweep.h"
#include "atc/io/sweep_store.h"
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
  /// The metadata of a sweep of cfg (its [sweep] section) as the sweep writes it: the readers
  /// check the identity against /config.
  static FileMeta SweepMeta(const experiment::Config& c, const closed_loop::Model& m, const std::string& kind) {
    FileMeta meta = MakeMeta(c, m, kind, "test", Provenance{});
    meta.sweep_runs = experiment::SweepRuns(c);
    meta.sweep_seed = c.sweep.seed;
    meta.config_hash = experiment::ConfigHash(c);
    meta.draw_names = experiment::DrawNames(c);
    return meta;
  }
};

TEST_F(Hdf5FileTest, WriteThenReadBack) {
  for (const experiment::ControllerType& type : experiment::Registry()) {
    SCOPED_TRACE(type.name);
    experiment::Config c;
    c.controller.type = type.name;
    c.solver.t_final = 1.0;
    c.solver.max_steps = 300;  // stops early: exercises the NaN padding
    // The reader validates a file's /config: a set-point law gets a set point.
    try {
      experiment::Validate(c);
    } catch (const experiment::ConfigError&) {
      experiment::ApplyOverrides(c, {{"trajectory.type", "setpoint"}});
    }
    experiment::Validate(c);
    const experiment::RunResult r = Simulate(c);
    ASSERT_EQ(r.summary.status, "CV_TOO_MUCH_WORK");
    const std::string path = Path(type.name + ".h5");
    WriteOne(path, c, r);

    const RunFileReader f(path);
    const std::unique_ptr<closed_loop::Model> m = experiment::MakeModel(c);
    EXPECT_EQ(f.attributes().at("schema"), kSchema);
    EXPECT_EQ(f.schema_version(), kSchemaVersion);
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
  experiment::ApplyOverrides(c, {{"sweep.runs", "2"}});  // two runs: a sweep's (kind run holds one)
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
      RunFileWriter w(path, SweepMeta(c, *m, "batch"), *m, r.time, expected, false);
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

/// The merge's block copy: ReadStoredRows of any increasing set of slots gives, dataset by
/// dataset, the rows ReadSamples gives run by run; WriteStoredRows and AppendRows (through
/// MergeSweepFiles) write them so that the merged file reads as the runs did, in run order, from
/// a batch (extendible) whose runs came out of order, in two windows of runs (a 1 MiB budget).
TEST_F(Hdf5FileTest, StoredRowsCopyRunsAsReadSamplesReadsThem) {
  experiment::Config c;
  c.solver.t_final = 0.3;
  experiment::ApplyOverrides(c, {{"sweep.runs", "5"}, {"sweep.seed", "3"},
                                 {"sweep.controller.kp", "factor uniform 0.9 1.1"}});
  experiment::Validate(c);
  const std::unique_ptr<closed_loop::Model> m = experiment::MakeModel(c);
  const FileMeta meta = SweepMeta(c, *m, "batch");
  const std::vector<double> time = experiment::SampleTimes(c);
  const size_t N = time.size();
  std::vector<experiment::RunResult> results(5);
  const std::vector<int> order = {4, 1, 3, 0, 2};  // as the workers finished them
  {
    RunFileWriter w(Path("batch.h5"), meta, *m, time, 0, false);
    for (int k : order) {
      experiment::Draws d;
      experiment::Config ck = experiment::DrawRun(c, k, &d);
      if (k == 3) ck.solver.max_steps = 40;  // stops early: NaN padding
      results[k] = Simulate(ck);
      w.Append(MakeRunRow(k, 3, results[k].summary, {}), results[k].summary.figures, results[k].log, d.values);
    }
    w.Close();
  }
  auto same = [](double a, double b) { return a == b || (std::isnan(a) && std::isnan(b)); };
  const RunFileReader in(Path("batch.h5"));
  ASSERT_EQ(in.stored_datasets(), m->blocks().size() + m->channels().size());
  for (const std::vector<size_t>& slots : {std::vector<size_t>{0, 1, 2, 3, 4}, {1, 3, 4}, {2}, {0, 4}}) {
    size_t at_state = 0, at_channel = 0;
    for (size_t j = 0; j < in.stored_datasets(); ++j) {
      const size_t k = static_cast<size_t>(in.stored_size(j));
      const bool block = j < m->blocks().size();
      std::vector<double> rows(slots.size() * N * k);
      in.ReadStoredRows(j, slots, rows.data());
      for (size_t q = 0; q < slots.size(); ++q) {
        const experiment::SampleLog& want = results[order[slots[q]]].log;
        for (size_t n = 0; n < N; ++n)
          for (size_t e = 0; e < k; ++e) {
            const double ref = block ? want.states[n * want.state_size + at_state + e]
                                     : want.channels[n * want.channel_size + at_channel + e];
            ASSERT_TRUE(same(rows[(q * N + n) * k + e], ref)) << "dataset " << j << ", slot " << slots[q] << ", sample " << n;
          }
      }
      (block ? at_state : at_channel) += k;
    }
  }
  EXPECT_THROW(in.ReadStoredRows(0, {3, 1}, nullptr), std::out_of_range);  // not increasing
  EXPECT_THROW(in.ReadStoredRows(0, {5}, nullptr), std::out_of_range);     // not in the file

  // Merged in run order, a window of a few runs at a time (the window is 1/16 of the budget:
  // 32 KiB, 4 runs of 31 samples x 31 values).
  {
    struct Budget {
      Budget() { setenv("ATC_MEMORY_BUDGET_MB", "0.5", 1); }
      ~Budget() { unsetenv("ATC_MEMORY_BUDGET_MB"); }
    } budget;
    MergeSweepFiles({Path("batch.h5")}, Path("merged.h5"), "sweep", {0, 1, 2, 3, 4}, "test", false);
  }
  const RunFileReader out(Path("merged.h5"));
  ASSERT_EQ(out.runs().size(), 5u);
  for (size_t k = 0; k < 5; ++k) {
    EXPECT_EQ(out.runs()[k].run, static_cast<int64_t>(k));
    EXPECT_EQ(out.runs()[k].steps, results[k].summary.stats.steps);
    EXPECT_TRUE(SameBits(out.figures(k), results[k].summary.figures));
    experiment::SampleLog log;
    out.ReadSamples(k, &log);
    EXPECT_TRUE(SameBits(log.states, results[k].log.states)) << "run " << k;
    EXPECT_TRUE(SameBits(log.channels, results[k].log.channels)) << "run " << k;
  }
}

/// A run's message longer than its /runs field (200 bytes) keeps its end, where the reason is.
TEST(RunRowTest, ALongMessageKeepsItsReason) {
  experiment::RunSummary s;
  s.message = "initial.theta_k_hat = '" + std::string(150, '4') + "': must be positive (the camera's gains)";
  const RunRow r = MakeRunRow(0, 0, s, {});
  const std::string m = r.message;
  EXPECT_LT(m.size(), sizeof(r.message));
  EXPECT_EQ(m.rfind("initial.theta_k_hat = '", 0), 0u) << m;
  EXPECT_NE(m.find("': must be positive (the camera's gains)"), std::string::npos) << m;
  s.message = "short";
  EXPECT_STREQ(MakeRunRow(0, 0, s, {}).message, "short");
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
