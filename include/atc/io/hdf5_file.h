#pragma once
/// @file
/// Layer 8 (io): the HDF5 run file. The only layer whose implementation includes HDF5.
///
/// One layout (schema "atc.run/1") serves a single run, a sweep, a shard of a sweep and the
/// batch files of a sweep in progress; the README shows how to read it with h5py.
///   /                  attributes: schema, schema_version, atc_version, git_commit,
///                      sundials_version, hdf5_version, eigen_version, created_utc,
///                      command_line, allow_unstable_gains, kind (run | sweep | shard | batch),
///                      save (full | summary), sweep_runs, sweep_seed, config_hash, shard
///   /config            string: the fully resolved base configuration as INI text
///   /time              (N)            s
///   /parameters/theta_d (5), /parameters/theta_k (4)   the true values
///   /trajectories/X    (R, N, k)      q qdot x x_hat x_d xdot x_hat_dot x_d_dot tau (k = 2),
///                                     theta_d_hat (5), theta_k_hat (4);
///                      (R, N)         V Vdot det_J_hat.  NaN after a run stopped.
///                      (absent with save = summary)
///   /runs              (R) compound   one row per run (RunRow), `run` = index in the sweep
///   /sweep/draw_names  (D) strings, /sweep/draws (R, D): the values drawn for each run
/// Files are written under a temporary name in the same folder and renamed when complete, so a
/// file with its final name is always whole.

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "atc/experiment/simulation.h"

namespace atc::io {

inline constexpr const char* kSchema = "atc.run/1";
inline constexpr int kSchemaVersion = 1;

/// A problem with a file the user named (unreadable, foreign, truncated, exists already...).
class FileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// One row of /runs.
struct RunRow {
  int64_t run = 0;
  char status[48] = {0};
  char message[200] = {0};
  double t_end = 0.0;
  uint64_t seed = 0;
  double theta_d_hat0[5] = {0};
  double theta_k_hat0[4] = {0};
  int64_t steps = 0, rhs_evals = 0, lin_rhs_evals = 0, jac_evals = 0, err_test_fails = 0,
          nonlin_iters = 0, nonlin_conv_fails = 0;
  double last_step = 0.0, wall_time_s = 0.0;
  double final_e_x = 0.0, final_position_error = 0.0, final_x_tilde = 0.0,
         final_theta_k_rel_error = 0.0, final_theta_d_rel_error = 0.0;
  double V0 = 0.0, V_end = 0.0, max_V_increase = 0.0, max_Vdot = 0.0, peak_tau = 0.0,
         min_det_ratio = 0.0;
  double convergence_time = 0.0, final_e_v = 0.0, pe_index = 0.0, control_effort = 0.0;
  int32_t verified = -1;          ///< Lyapunov checks: 1 all passed, 0 some failed, -1 not run
  char failed_checks[64] = {0};   ///< their names, comma-separated
  double identity_residual = 0.0;
};

RunRow MakeRunRow(int64_t run, uint64_t seed, const experiment::Config& run_config,
                  const experiment::RunSummary& s);

/// What a file says about itself, besides its runs.
struct FileMeta {
  std::string kind = "run";      ///< run | sweep | shard | batch
  std::string command_line;
  std::string config;            ///< resolved base configuration (INI)
  bool allow_unstable_gains = false;
  bool save_trajectories = true;
  int64_t sweep_runs = 0;        ///< runs in the whole sweep (0 for a single run)
  uint64_t sweep_seed = 0;
  std::string config_hash;
  std::string shard;             ///< "I/K" for a shard
  std::vector<std::string> draw_names;
};

/// Metadata of a single run or sweep of `cfg`.
FileMeta MakeMeta(const experiment::Config& cfg, const std::string& kind, const std::string& command_line);

/// Refuses (FileError) an output path whose folder is missing or not writable, or that exists
/// already unless force is set. Call before simulating, so bad input costs nothing.
/// `option` names the setting in messages ("--output", "--json").
void CheckOutputPath(const std::string& path, bool force, const std::string& option = "--output");

/// Refuses (FileError) an output that is one of the inputs: the same file (device and inode),
/// also through a symbolic or hard link. --force replaces an output, never an input.
void RefuseInputAsOutput(const std::string& output, const std::vector<std::string>& inputs,
                         const std::string& option = "--output");

/// A temporary name beside `path` at which nothing exists yet: PATH.tmp-PID, or PATH.tmp-PID-N if
/// a stale entry (another process's, or the user's) has that name. Never deleted unless created.
std::string TemporaryName(const std::string& path);

/// Moves a finished temporary file onto its final name; without force it never replaces a file.
void Publish(const std::string& tmp, const std::string& path, bool force);

/// Writes a run file one run at a time (memory does not grow with the number of runs). The file
/// is only valid after Close(); use a temporary name and Publish.
///
/// Layout: with `expected_runs` > 0 and no compression the trajectory datasets are contiguous
/// (no chunk index to build or hold in memory, and writes go straight from the caller's
/// buffer); extendible or compressed datasets are chunked, one run's row per chunk.
class RunFileWriter {
 public:
  /// `expected_runs` > 0 sizes the datasets; 0 makes them extendible (batch files).
  RunFileWriter(const std::string& path, const FileMeta& meta, const experiment::Config& base,
                const std::vector<double>& time, size_t expected_runs, bool compress);
  ~RunFileWriter();
  RunFileWriter(const RunFileWriter&) = delete;
  RunFileWriter& operator=(const RunFileWriter&) = delete;

  /// Appends one run: its row, its trajectory (ignored with save = summary) and its draws.
  void Append(const RunRow& row, const experiment::Trajectory& traj, const std::vector<double>& draws);
  /// Streams samples [k0, k1) of the trajectory of the run that the next AppendRow completes
  /// (ignored with save = summary). Any order; unwritten samples stay NaN only in chunked files.
  void WriteSamples(const experiment::Trajectory& traj, size_t k0, size_t k1);
  /// Appends the row and draws of a run whose trajectory went through WriteSamples.
  void AppendRow(const RunRow& row, const std::vector<double>& draws);
  size_t count() const;
  /// Flushes and closes; throws FileError if the data could not be written (disk full...).
  void Close();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Writes one file holding `runs` of one configuration atomically (the `atc run` file).
struct WriteOptions {
  std::string command_line;
  bool force = false;
  /// SimulateToFile: record the trajectory and write it block by block from a second thread
  /// while the solver runs (on machines with more than one core), instead of writing it whole
  /// after the run. Off by default: on the 2-vCPU machine this was measured on, the second
  /// thread slowed the solver's, and the run took 8.4 ms against 7.6 ms (bench BM_AtcRun, README).
  bool concurrent = false;
};
void WriteRunFile(const std::string& path, const experiment::Config& cfg,
                  const std::vector<const experiment::RunResult*>& runs, const WriteOptions& opt);

/// `atc run`: simulates cfg (validated) with sim and writes the run file at path atomically
/// (a temporary name, published when complete; the file is created before the run starts).
/// `before_row`, if given, is applied to the finished result before its row is written (the
/// Lyapunov verification). Throws FileError if the file cannot be written; nothing is left
/// under path or the temporary name then.
void SimulateToFile(experiment::Simulator& sim, const experiment::Config& cfg, const std::string& path,
                    const WriteOptions& opt, experiment::RunResult* result,
                    const std::function<void(experiment::RunResult&)>& before_row = {});

/// Reads a run file: metadata and /runs at once, trajectories one run at a time.
class RunFileReader {
 public:
  /// FileError with one line for a missing, unreadable, foreign or damaged file. With
  /// read_rows = false, /runs and /sweep/draws are not loaded (runs() is empty; see ScanRuns).
  explicit RunFileReader(const std::string& path, bool read_rows = true);
  ~RunFileReader();
  RunFileReader(const RunFileReader&) = delete;
  RunFileReader& operator=(const RunFileReader&) = delete;

  const std::string& path() const;
  const FileMeta& meta() const;
  const std::map<std::string, std::string>& attributes() const;
  const std::vector<double>& time() const;
  const std::vector<double>& theta_d() const;
  const std::vector<double>& theta_k() const;
  const std::vector<RunRow>& runs() const;
  size_t run_count() const;  ///< rows of /runs, also when they were not loaded
  /// Draws of the run at `slot` (row order of /runs).
  std::vector<double> draws(size_t slot) const;
  bool has_trajectories() const;
  /// The trajectory of the run at `slot`.
  void ReadTrajectory(size_t slot, experiment::Trajectory* out) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Calls fn for every row of /runs of a run file, reading 4096 rows at a time (memory does not
/// grow with the number of runs).
void ScanRuns(const std::string& path, const std::function<void(const RunRow&)>& fn);

/// A run file read back whole (tests, small files).
struct Dataset {
  std::vector<size_t> shape;
  std::vector<double> data;
};
struct RunFile {
  std::map<std::string, std::string> attributes;  ///< string attributes of /
  FileMeta meta;
  std::string config;
  std::vector<double> time;
  std::vector<double> theta_d, theta_k;
  std::map<std::string, Dataset> trajectories;
  std::vector<RunRow> runs;
  std::vector<std::vector<double>> draws;  ///< per run
};
RunFile ReadRunFile(const std::string& path);

/// The per-run datasets of /trajectories, in file order, with their components per sample
/// (0: one value per sample).
struct TrajectoryField {
  const char* name;
  int k;
  std::vector<double> experiment::Trajectory::*member;
};
const std::vector<TrajectoryField>& TrajectoryFields();

/// RunFileReader reads a file's metadata under a deadline (default 10 s, 0: none): libhdf5
/// 1.10.8 loops forever on some damaged heaps, and then the process prints one error line naming
/// the file and exits 2 (SIGALRM; call from the main thread only). The fuzzers turn it off
/// (libFuzzer's own -timeout uses SIGALRM).
void SetReadDeadlineSeconds(unsigned seconds);

/// The HDF5 library's version, "1.10.8".
std::string Hdf5Version();

}  // namespace atc::io
