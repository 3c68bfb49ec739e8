// Files of schema atc.run/1, written by atc before controller.type (tests/data/schema1, made by
// commit 77a47b2; how: tests/data/schema1/README.md): they keep opening, and the yih_wu_2020
// loop reproduces them.
#include <cmath>
#include <cstring>

#include <gtest/gtest.h>

#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"
#include "atc/io/hdf5_file.h"

namespace atc::io {
namespace {

std::string Data(const std::string& name) { return std::string(ATC_SOURCE_DIR) + "/tests/data/schema1/" + name; }

bool SameBits(const double* a, const double* b, size_t n) { return std::memcmp(a, b, n * sizeof(double)) == 0; }

/// The reader maps atc.run/1 to the current layout: yih_wu_2020's blocks and channels (Vdot is
/// the claimed rate), its figures from the old /runs columns, max_V_rate unknown (NaN).
TEST(Schema1CompatTest, ReaderMapsTheOldLayout) {
  const RunFileReader f(Data("paper_tracking.h5"));
  EXPECT_EQ(f.schema_version(), 1);
  EXPECT_EQ(f.meta().controller, "yih_wu_2020");
  experiment::Config cfg;
  experiment::ApplyIni(cfg, f.meta().config, "stored");
  const std::unique_ptr<closed_loop::Model> m = experiment::MakeModel(cfg);
  ASSERT_EQ(f.blocks().size(), m->blocks().size());
  for (size_t i = 0; i < m->blocks().size(); ++i) {
    EXPECT_EQ(f.blocks()[i].name, m->blocks()[i].name);
    EXPECT_EQ(f.blocks()[i].offset, m->blocks()[i].offset);
    EXPECT_EQ(f.blocks()[i].size, m->blocks()[i].size);
  }
  ASSERT_EQ(f.channels().size(), m->channels().size());
  for (size_t i = 0; i < m->channels().size(); ++i) EXPECT_EQ(f.channels()[i].name, m->channels()[i].name);
  EXPECT_EQ(f.meta().figure_names, m->figures());
  EXPECT_TRUE(std::isnan(f.runs()[0].max_V_rate));
  EXPECT_LT(f.runs()[0].max_V_rate_claimed, 0.0);  // the old max_Vdot
  EXPECT_NEAR(f.figures(0)[0], 0.0918, 1e-3);       // final_e_x, as printed by that release
}

/// yih_wu_2020 must not change: both paper runs give the same steps and the same stored states
/// (and channels) as the files written before controller.type existed, bit for bit. The one
/// change of arithmetic, a single det J^ formula (the 2x2 one) in the stop function, moves no
/// stored bit; min_det_ratio, a figure, may differ in its last bits.
TEST(Schema1CompatTest, PaperRunsAreBitIdenticalToTheRelease) {
  for (const char* name : {"paper_tracking.h5", "paper_setpoint.h5"}) {
    SCOPED_TRACE(name);
    const RunFileReader f(Data(name));
    experiment::Config cfg;
    experiment::ApplyIni(cfg, f.meta().config, "stored");
    experiment::Validate(cfg);
    experiment::Simulator sim;
    experiment::RunResult r;
    sim.Run(cfg, r);
    experiment::SampleLog old;
    f.ReadSamples(0, &old);
    EXPECT_EQ(r.summary.stats.steps, f.runs()[0].steps);
    EXPECT_EQ(r.summary.stats.rhs_evals, f.runs()[0].rhs_evals);
    EXPECT_EQ(r.summary.stats.jac_evals, f.runs()[0].jac_evals);
    ASSERT_EQ(r.log.states.size(), old.states.size());
    EXPECT_TRUE(SameBits(r.log.states.data(), old.states.data(), old.states.size()));
    ASSERT_EQ(r.log.channels.size(), old.channels.size());
    EXPECT_TRUE(SameBits(r.log.channels.data(), old.channels.data(), old.channels.size()));
    const std::vector<double> figures = f.figures(0);
    for (size_t i = 0; i < figures.size(); ++i)
      EXPECT_NEAR(r.summary.figures[i], figures[i], 1e-12 * (1.0 + std::fabs(figures[i]))) << f.meta().figure_names[i];
  }
}

}  // namespace
}  // namespace atc::io
