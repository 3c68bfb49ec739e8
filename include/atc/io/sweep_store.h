#pragma once
/// @file
/// Layer 8 (io): crash-safe storage of a sweep in progress, and merging of sweep files.
///
/// Mechanism. While `atc sweep --output OUT.h5` runs, finished runs go into batch files in the
/// folder OUT.h5.parts/ (PartsFolder). A batch is written under a temporary name (`*.h5.tmp`) and
/// renamed to `batch-W-NONCE-SEQ.h5` once closed (W the writer, NONCE random per process, SEQ
/// after the highest in the folder: unique without the PID, which containers repeat), at most
/// `checkpoint_seconds` after its first run; HDF5 files are not
/// crash safe while open, but a renamed batch is complete. So a sweep killed at any moment
/// (kill -9 included) loses only the runs of its open batch; every `batch-*.h5` on disk opens
/// and reads, and `--resume` runs exactly the runs that no complete batch holds. At the end the
/// batches are merged, in run order, into OUT.h5 (again via a temporary name) and the folder is
/// removed. Runs are deterministic, so a resumed sweep's data equal an uninterrupted one's
/// bit for bit (only wall times, creation time and command line differ).
/// An exclusive flock() on OUT.h5.parts/lock keeps a second sweep off the same output; the
/// kernel releases it when the process dies, so a killed sweep never leaves a stale lock.

#include <memory>
#include <set>
#include <string>
#include <vector>

#include "atc/experiment/sweep.h"
#include "atc/io/hdf5_file.h"

namespace atc::io {

class SweepStore {
 public:
  struct Options {
    bool resume = false;
    bool force = false;
    bool take_lock = true;          ///< false for MPI ranks other than 0 (rank 0 holds it)
    bool create = true;             ///< false: the folder must exist (MPI ranks other than 0)
    std::string writer_id = "0";    ///< distinguishes the batch files of concurrent writers
    double checkpoint_seconds = 1.0;
  };

  /// Opens the parts folder of `output` for the sweep described by meta/base. Throws FileError
  /// if output exists (without force), another sweep holds the lock, or an interrupted sweep's
  /// parts exist and neither resume nor force is given, or they belong to another sweep.
  SweepStore(const std::string& output, const FileMeta& meta, const experiment::Config& base,
             const std::vector<double>& time, const Options& options);

  /// With --resume: true if `output` is already this sweep's finished file (a sweep killed
  /// after publishing it, before removing its parts). Removes the leftover parts then.
  static bool AlreadyFinished(const std::string& output, const FileMeta& meta);
  ~SweepStore();

  const std::string& parts_dir() const;
  /// Runs held by complete batch files (what a resume skips).
  std::set<long> CompletedRuns() const;
  /// Adds a finished run to the open batch; commits the batch when it is old enough.
  void Add(const experiment::SweepRecord& rec);
  /// Closes and publishes the open batch, if any.
  void Commit();
  /// Merges every batch into the output (expected: runs 0 .. sweep_runs-1) and removes the
  /// parts folder. Throws FileError, leaving the parts in place, if runs are missing.
  void Finish(const std::string& kind, const std::vector<long>& expected, const std::string& command_line);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Merges run files of one sweep (shards or batches) into `output`, in run order. Checks that
/// they belong to the same sweep (config hash and seed) and together hold each run of
/// `expected` exactly once. Writes via a temporary name; never replaces output without force.
/// `tmp` is the temporary name to write under (default: TemporaryName(output)). Copies a window
/// of runs at a time, each dataset in one hyperslab (docs/reliability-io.md, section 5).
void MergeSweepFiles(const std::vector<std::string>& inputs, const std::string& output, const std::string& kind,
                     const std::vector<long>& expected, const std::string& command_line, bool force,
                     const std::string& shard = "", const std::string& tmp = "");

/// The parts folder of a sweep writing `output`: OUTPUT.parts, or for a file name too long for
/// that suffix (NAME_MAX), a shortened name with a hash of the whole (DerivedName).
std::string PartsFolder(const std::string& output);

/// Runs of a sweep of `runs` runs that shard I of K holds: those with index % K == I.
std::vector<long> ShardRuns(long runs, int shard, int shards);

}  // namespace atc::io
