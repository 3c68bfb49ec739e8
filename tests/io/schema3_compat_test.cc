// Files of schema atc.run/3 (tests/data/schema3, written by commit 071486c, the last with CVODE
// and before atc.run/4; README there): they keep opening, read as before (no /sensitivities), and
// the loops reproduce their states bit for bit, kinks at torque limits included.
#include <cmath>
#include <cstring>

#include <gtest/gtest.h>

#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"
#include "atc/io/hdf5_file.h"
#include "atc/io/sensitivity_file.h"

namespace atc::io {
namespace {

std::string Data(const std::string& name) { return std::string(ATC_SOURCE_DIR) + "/tests/data/schema3/" + name; }

bool SameBits(const double* a, const double* b, size_t n) { return std::memcmp(a, b, n * sizeof(double)) == 0; }

TEST(Schema3CompatTest, OpensAsBeforeWithoutSensitivities) {
  for (const char* name : {"paper_tracking.h5", "torque_limits_600.h5"}) {
    SCOPED_TRACE(name);
    const RunFileReader f(Data(name));
    EXPECT_EQ(f.schema_version(), 3);
    EXPECT_EQ(f.attributes().at("schema"), kSchemaV3);
    EXPECT_EQ(f.meta().controller, "yih_wu_2020");
    EXPECT_EQ(f.runs().size(), 1u);
    EXPECT_EQ(f.runs()[0].outside_theory, 0);
    SensitivitiesRecord rec;
    EXPECT_FALSE(ReadSensitivities(Data(name), &rec));
    experiment::Config cfg;
    experiment::ApplyIni(cfg, f.meta().config, "stored");
    EXPECT_NO_THROW(CheckFileMatchesModel(f, *experiment::MakeModel(cfg), true));  // figures of that release: a prefix
  }
}

/// The switch from CVODE to CVODES keeps the state's algorithm: the same steps, the same stored
/// states and channels, bit for bit, for the ideal loop and for the loop with effects (kinks).
TEST(Schema3CompatTest, RunsAreBitIdenticalToTheCvodeRelease) {
  for (const char* name : {"paper_tracking.h5", "torque_limits_600.h5"}) {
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
  }
}

}  // namespace
}  // namespace atc::io
