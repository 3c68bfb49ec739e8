// The memory estimates of experiment/memory.h that are not measured peaks: the camera's ring of
// frames in flight, which RunBytes adds per run (Events::RingBytes: floor(latency x fps) + 3
// frames; 987 MB under a 100 MiB budget when RunBytes did not count it), and the rows a reader
// loads (StoredRowsBytes, checked by io::RunFileReader before it reads them).
#include "atc/experiment/memory.h"

#include <gtest/gtest.h>

#include <cmath>

#include "atc/experiment/events.h"

namespace atc::experiment {
namespace {

TEST(MemoryTest, RunBytesCountsTheCameraRingOfFramesInFlight) {
  Config c;
  c.solver.t_final = 1.0;
  const double without = RunBytes(c, false);
  EXPECT_EQ(Events::RingFrames(c), 0.0);  // the paper's camera: continuous, no frames
  c.effects.fps = 1.0e5;
  c.effects.latency = 25.0;
  const double ring = (std::floor(25.0 * 1.0e5) + 3) * Events::kFrameBytes;
  EXPECT_EQ(Events::RingBytes(c), ring);
  EXPECT_GE(RunBytes(c, false), without + ring);  // ~100 MB: what the ring takes
  EXPECT_GT(RunBytes(c, false), 1.0e8);
  // The largest frame rate of the sweep's runs counts, not the base configuration's.
  Config s = c;
  s.effects.fps = 10.0;
  ApplyOverrides(s, {{"sweep.runs", "2"}, {"sweep.camera.fps", "grid 10 100000"}});
  EXPECT_GE(RunBytes(s, false), without + ring);
}

TEST(MemoryTest, StoredRowsBytesGrowsWithRowsFiguresAndDraws) {
  EXPECT_EQ(StoredRowsBytes(0, 0, 0), 0.0);
  EXPECT_EQ(StoredRowsBytes(1000, 7, 9), 1000 * (kBytesPerStoredRow + 8.0 * 16 + kBytesPerBlockRow));
  // Beyond one block, libhdf5's share stays that of a block (26 MB measured for 4096 rows).
  EXPECT_EQ(StoredRowsBytes(1e6, 7, 9) - StoredRowsBytes(1e5, 7, 9), 9e5 * (kBytesPerStoredRow + 8.0 * 16));
  EXPECT_GE(kRowsPerBlock * kBytesPerBlockRow, 26e6);
  EXPECT_GT(kBytesPerStoredRow, 504 + 16);  // a RunRow and the index check
}

}  // namespace
}  // namespace atc::experiment
