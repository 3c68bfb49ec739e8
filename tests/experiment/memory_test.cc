// The memory estimates of experiment/memory.h that are not measured peaks: the event loop's
// frame ring, which RunBytes adds per run (the camera's ring is floor(latency x fps) + 3 frames,
// src/experiment/events.cc; 987 MB at 1 MHz and a latency of 25 s, under a 100 MiB budget, when
// RunBytes did not count it), and the rows a reader loads.
#include "atc/experiment/memory.h"

#include <gtest/gtest.h>

#include <cmath>

namespace atc::experiment {
namespace {

TEST(MemoryTest, RunBytesCountsTheCameraRingOfFramesInFlight) {
  Config c;
  c.solver.t_final = 1.0;
  const double without = RunBytes(c, false);
  EXPECT_EQ(EventLoopBytes(c), 0.0);  // the paper's camera: continuous, no frames
  c.effects.fps = 1.0e6;
  c.effects.latency = 25.0;
  const double ring = (std::floor(25.0 * 1.0e6) + 3) * kBytesPerFrameInFlight;
  EXPECT_EQ(EventLoopBytes(c), ring);
  EXPECT_GE(RunBytes(c, false), without + ring);  // ~1.2 GB: what the ring takes
  EXPECT_GT(RunBytes(c, false), 1.0e9);
  c.effects.latency_frames = 2;  // latency in frames counts too (total_latency)
  EXPECT_EQ(EventLoopBytes(c), (std::floor((25.0 + 2 / 1.0e6) * 1.0e6) + 3) * kBytesPerFrameInFlight);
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
