#pragma once
// The memory a command will need, estimated before it allocates, and the budget it must fit.
//
// atc holds one run's samples in memory per worker thread (the solver's output grid, then the
// verifier's per-sample quantities), and one /runs row per run when it merges or summarises a
// sweep. A command whose estimate exceeds the budget is refused up front (ConfigError, exit 2)
// with the estimate, what it is made of and the budget, instead of failing with bad_alloc after
// minutes, or driving the machine into swap. The constants are measured peaks (/usr/bin/time
// -f %M, docs/sweeps.md "Memory budget"), rounded up.
#include <string>

#include "atc/experiment/config.h"

namespace atc::closed_loop {
class Model;
}

namespace atc::experiment {

/// Bytes per stored value of one sample (time, the loop's states and its channels): 8 B each.
/// A run that only simulates and writes holds about 1.05 of them (measured: 259 MB for 1e6
/// samples of the 31-value yih_wu_2020 loop), one that also verifies 2.94 (729 MB), and an
/// audit another 1.55 (1105 MB). These factors add a margin.
constexpr double kWriteFactor = 1.25;
constexpr double kVerifyFactor = 3.25;
constexpr double kAuditFactor = 1.75;
/// A sweep's index of runs (to do, done): 16 B per run (measured: +64 MB for 4e6 runs).
constexpr double kBytesPerIndexedRun = 20;
/// The end of a sweep, merging its small batch files: 270 B per run (measured: 27 MB for 2000
/// runs, 53 MB for 100,000).
constexpr double kBytesPerSweepMergeRun = 300;
/// Reading a file's /runs whole (merge, analyze): the rows, figures, draws and HDF5's conversion
/// buffers, 4.6 KB per run (measured: 463 MB to merge one 100,000-run file).
constexpr double kBytesPerRunRow = 5000;

/// Reading a file's /runs, /figures/values and /sweep/draws whole (io::RunFileReader, before it
/// allocates them): per row the RunRow (504 B), 16 B for the check of its run index and 8 B per
/// figure and draw, plus what libhdf5 keeps for the block of (at most 4096) rows it reads at once:
/// its conversion buffers, chunk bookkeeping and free lists, 26 MB measured for a block of 4096
/// rows, so 8 KB per row of the block. Measured: docs/reliability-io.md "Budgets".
constexpr double kBytesPerStoredRow = 600;
constexpr double kBytesPerBlockRow = 8192;
constexpr double kRowsPerBlock = 4096;  ///< io reads tables in blocks of this many rows
inline double StoredRowsBytes(double rows, size_t figures, size_t draws) {
  return rows * (kBytesPerStoredRow + 8.0 * static_cast<double>(figures + draws)) +
         (rows < kRowsPerBlock ? rows : kRowsPerBlock) * kBytesPerBlockRow;
}

/// Peak bytes of one run of `cfg` in one thread: samples x values x 8 B x factor, plus the
/// camera's ring of frames in flight (floor(L fps) + 3 frames of Events::kFrameBytes, for the
/// largest camera.fps, latency and latency_frames of cfg's [sweep]; at most kMaxFramesInFlight).
double RunBytes(const Config& cfg, bool verify, bool audit = false);
/// The same for the loop `model` of cfg, already made (a RunPlan's: no MakeModel).
double RunBytes(const Config& cfg, const closed_loop::Model& model, bool verify, bool audit = false);

/// The budget in bytes: ATC_MEMORY_BUDGET_MB if set (a positive number of MiB; otherwise a
/// ConfigError naming it), else 80 % of the smaller of the machine's physical memory and the
/// process's address-space limit (ulimit -v).
double MemoryBudget();

/// Refuses (ConfigError) `bytes` over MemoryBudget(): "<what> needs about X GB (<detail>);
/// the memory budget is Y GB (...)".
void RequireWithinBudget(double bytes, const std::string& what, const std::string& detail);

}  // namespace atc::experiment
