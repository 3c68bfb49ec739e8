#pragma once
/// @file
/// Layer 8 (io): the HDF5 run file. The only layer whose implementation includes HDF5.
///
/// One layout (schema "atc.run/4") serves a single run, a sweep, a shard of a sweep and the
/// batch files of a sweep in progress; the README shows how to read it with h5py. Everything
/// that depends on the controller is named in the file, from the model's declarations
/// (closed_loop::Model):
///   /                  attributes: schema, schema_version, atc_version, git_commit,
///                      sundials_version, sundials_build, hdf5_version, eigen_version,
///                      created_utc, command_line, allow_unstable_gains, kind (run | sweep |
///                      shard | batch), save (full | summary), sweep_runs, sweep_seed,
///                      config_hash, shard, controller (the controller.type)
///   /config            string: the fully resolved base configuration as INI text
///   /time              (N)            s
///   /parameters/NAME   the true parameters (theta_d (5), theta_k (4))
///   /trajectories/B    (R, N, k)      one dataset per state block B of the model, in state order
///                                     (yih_wu_2020: q qdot x_hat theta_d_hat theta_k_hat);
///                                     group attribute `names` lists them in that order, and each
///                                     dataset has attributes `unit` and `scale`.
///   /channels/C        (R, N, k)      one per logged channel (k = 1 is stored as (R, N)), in order:
///                                     x x_d xdot x_d_dot tau V V_rate_claimed, then the law's own
///                                     (yih_wu_2020: x_hat_dot det_J_hat); attribute `names`.
///                      NaN after a run stopped; both groups absent with save = summary.
///   /runs              (R) compound   one row per run (RunRow: what every controller has),
///                                     `run` = index in the sweep
///   /figures/names (F) strings, /figures/values (R, F): the law's own per-run figures
///   /sweep/draw_names  (D) strings, /sweep/draws (R, D): the values drawn for each run, and
///                      its grid values (a word as its index into the grid's words, which the
///                      [sweep] section of /config lists; experiment/sweep.h)
/// A loop with effects (closed_loop/effects.h) has its held inputs as blocks after the integrated
/// ones, its effect channels after the law's, and the robustness figures after the law's figures;
/// /runs has `outside_theory` (atc.run/3) and `method`, the integration method that ran
/// (atc.run/4: solver.method, or with auto the one it chose). Files of schema "atc.run/3" (no
/// `method`, read as ""; the run's method is its solver.method, bdf or adams) and "atc.run/2"
/// (before the effects; no `outside_theory`, read as 0) are read too, and so are
/// files of schema "atc.run/1" (atc before controller.type; always yih_wu_2020):
/// their /trajectories holds the blocks and channels together, `Vdot` is the claimed rate, and
/// the law's figures are columns of /runs.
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
#include "atc/io/output_file.h"

namespace atc::io {

inline constexpr const char* kSchema = "atc.run/4";
inline constexpr int kSchemaVersion = 4;
inline constexpr const char* kSchemaV3 = "atc.run/3";  ///< still read: /runs without `method`
inline constexpr const char* kSchemaV2 = "atc.run/2";  ///< still read: /runs without `outside_theory`
inline constexpr const char* kSchemaV1 = "atc.run/1";  ///< still read

/// A problem with a file the user named (unreadable, foreign, truncated, exists already...).

/// One row of /runs: what every run has, whatever its controller.
struct RunRow {
  int64_t run = 0;
  char status[48] = {0};
  char message[200] = {0};
  double t_end = 0.0;
  uint64_t seed = 0;
  int64_t steps = 0, rhs_evals = 0, lin_rhs_evals = 0, jac_evals = 0, err_test_fails = 0,
          nonlin_iters = 0, nonlin_conv_fails = 0;
  double last_step = 0.0, wall_time_s = 0.0;
  double final_position_error = 0.0;
  double V0 = 0.0, V_end = 0.0, max_V_increase = 0.0;
  double max_V_rate_claimed = 0.0;  ///< max of the certificate's claimed V' (atc.run/1: `max_Vdot`)
  double max_V_rate = 0.0;          ///< max of V' by AD (NaN: not verified, or an atc.run/1 file)
  double peak_tau = 0.0;
  double convergence_time = 0.0, control_effort = 0.0;
  int32_t verified = -1;          ///< Lyapunov checks: 1 all passed, 0 some failed, -1 not run
  char failed_checks[64] = {0};   ///< their names, comma-separated
  double identity_residual = 0.0;
  /// atc.run/3: 1 if the run's loop is outside the theory (camera sampling, latency, noise, a
  /// held torque: closed_loop/effects.h), its theorem checks reported, not failed; 0 in older files.
  int32_t outside_theory = 0;
  /// atc.run/4 (issue 27): the method that integrated the run, "bdf", "adams", "erk" or "dirk"
  /// (solver.method = auto: the one it chose); "" in older files.
  char method[8] = {0};
};

RunRow MakeRunRow(int64_t run, uint64_t seed, const experiment::RunSummary& s);

/// What a file says about itself, besides its runs.
struct FileMeta {
  std::string kind = "run";      ///< run | sweep | shard | batch
  std::string command_line;
  std::string config;            ///< resolved base configuration (INI)
  bool allow_unstable_gains = false;
  bool save_trajectories = true;
  int64_t sweep_runs = 0;        ///< runs in the whole sweep, grid points x draws (0 for a single run)
  uint64_t sweep_seed = 0;
  std::string config_hash;
  std::string shard;             ///< "I/K" for a shard
  std::vector<std::string> draw_names;
  std::string controller = "yih_wu_2020";  ///< controller.type
  std::vector<std::string> figure_names;   ///< the law's per-run figures
};

/// Metadata of a single run or sweep of `cfg`, whose loop is `model`.
FileMeta MakeMeta(const experiment::Config& cfg, const closed_loop::Model& model, const std::string& kind,
                  const std::string& command_line);

/// Writes a run file one run at a time (memory does not grow with the number of runs). The file
/// is only valid after Close(); write it under a PendingOutput's temporary name.
///
/// Layout: with `expected_runs` > 0 and no compression the trajectory datasets are contiguous
/// (no chunk index to build or hold in memory, and writes go straight from the caller's
/// buffer); extendible or compressed datasets are chunked, one run's row per chunk.
class RunFileWriter {
 public:
  /// `expected_runs` > 0 sizes the datasets; 0 makes them extendible (batch files). The blocks,
  /// channels and true parameters are model's.
  RunFileWriter(const std::string& path, const FileMeta& meta, const closed_loop::Model& model,
                const std::vector<double>& time, size_t expected_runs, bool compress);
  ~RunFileWriter();
  RunFileWriter(const RunFileWriter&) = delete;
  RunFileWriter& operator=(const RunFileWriter&) = delete;

  /// Appends one run: its row, its figures, its samples (ignored with save = summary) and its draws.
  void Append(const RunRow& row, const std::vector<double>& figures, const experiment::SampleLog& log,
              const std::vector<double>& draws);
  /// Streams samples [k0, k1) of the log of the run that the next AppendRow completes
  /// (ignored with save = summary). Any order; unwritten samples stay NaN only in chunked files.
  void WriteSamples(const experiment::SampleLog& log, size_t k0, size_t k1);
  /// Appends the row, figures and draws of a run whose samples went through WriteSamples.
  void AppendRow(const RunRow& row, const std::vector<double>& figures, const std::vector<double>& draws);
  size_t count() const;
  /// Flushes and closes; throws FileError if the data could not be written (disk full...).
  void Close();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// How `atc run` writes its file.
struct WriteOptions {
  std::string command_line;
  bool force = false;
};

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
  /// The true parameter `name` (/parameters/NAME), or FileError.
  const std::vector<double>& parameter(const std::string& name) const;
  int schema_version() const;
  /// The state blocks and channels the file stores (offsets in a SampleLog row); empty with
  /// save = summary.
  const std::vector<closed_loop::Slice>& blocks() const;
  const std::vector<closed_loop::Slice>& channels() const;
  const std::vector<RunRow>& runs() const;
  /// The law's figures of the run at `slot` (names: meta().figure_names).
  std::vector<double> figures(size_t slot) const;
  size_t run_count() const;  ///< rows of /runs, also when they were not loaded
  /// Draws of the run at `slot` (row order of /runs).
  std::vector<double> draws(size_t slot) const;
  bool has_trajectories() const;
  /// The stored samples of the run at `slot`: states (blocks in order) and channels.
  void ReadSamples(size_t slot, experiment::SampleLog* out) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Calls fn for every row of /runs of a run file with its figures (names: meta().figure_names),
/// reading 4096 rows at a time (memory does not grow with the number of runs).
void ScanRuns(const std::string& path, const std::function<void(const RunRow&, const std::vector<double>& figures)>& fn);

/// RunFileReader reads a file's metadata under a deadline (default 10 s, 0: none): libhdf5
/// 1.10.8 loops forever on some damaged heaps, and then the process prints one error line naming
/// the file and exits 2 (SIGALRM; call from the main thread only). The fuzzers turn it off
/// (libFuzzer's own -timeout uses SIGALRM).
void SetReadDeadlineSeconds(unsigned seconds);

/// Refuses (FileError naming the file) a file whose controller, stored blocks, channels or
/// figures are not those of `model`, the loop its /config describes. With `older_figures`
/// (what reads a file, `atc analyze` and `atc run --from`) the stored figures may be the first
/// ones of the model's list: a release that wrote the file before figures were added at the end
/// of a loop's list (the loop with effects' tau_held_* of issue 27). Writing runs into a file
/// (a resumed sweep, a merge) needs the same list.
void CheckFileMatchesModel(const RunFileReader& in, const closed_loop::Model& model, bool older_figures = false);

/// The HDF5 library's version, "1.10.8".
std::string Hdf5Version();

}  // namespace atc::io
