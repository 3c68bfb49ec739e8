#pragma once
/// @file
/// Layer 8 (io): the HDF5 run file. The only layer whose implementation includes HDF5. io only
/// reads and writes files: it does not run the simulator, call the verifier or include the solver
/// (what it stores of them, a RunResult, a RunVerdict and the Provenance strings, comes in as
/// data; the composition is the caller's: src/cli/run_path.h, docs/architecture.md).
///
/// One layout (schema "atc.run/4") serves a single run, a sweep, a shard of a sweep and the
/// batch files of a sweep in progress. Everything that depends on the controller is named in
/// the file, from the model's declarations (closed_loop::Model): the state blocks in
/// /trajectories, the channels in /channels, the law's figures in /figures, one /runs row
/// (RunRow) per run, the draws in /sweep. atc.run/4 added /runs `method` (the integrator) and
/// an optional group /sensitivities (io/sensitivity_file.h: the gradients of `atc sens`); files
/// of schemas "atc.run/3" (/runs without `method`, no /sensitivities), "atc.run/2" and
/// "atc.run/1" are read too. The layout, field by field, and the older schemas:
/// docs/hdf5-schema.md (its one description, shared with python/atc/h5.py).
/// Files are written under a temporary name in the same folder and renamed when complete, so a
/// file with its final name is always whole.

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "atc/experiment/run_result.h"
#include "atc/io/output_file.h"

namespace atc::io {

inline constexpr const char* kSchema = "atc.run/4";
inline constexpr int kSchemaVersion = 4;
inline constexpr const char* kSchemaV3 = "atc.run/3";  ///< still read: /runs without `method`, no /sensitivities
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

/// The row of a run: its summary and its verdict (experiment::RunVerdict{} if not verified).
RunRow MakeRunRow(int64_t run, uint64_t seed, const experiment::RunSummary& s, const experiment::RunVerdict& v);

/// What made a file's data besides atc itself (whose version and commit io stamps), as the
/// caller knows it: io does not include the solver. Stored as root attributes.
struct Provenance {
  std::string sundials_version;  ///< `sundials_version`, the library's own version string ("6.4.1")
  std::string sundials_build;    ///< `sundials_build`, how that library was built
  /// A law module's run (experiment/law_modules.h; empty for a built-in law): `law_module` (its
  /// name), `law_module_hash` (of the module file) and `law_module_path` (where it was loaded
  /// from). atc analyze and atc run --from refuse another module of that name.
  std::string law_module, law_module_hash, law_module_path;
};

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
  Provenance provenance;                   ///< read back from the attributes (a merge keeps its inputs')
};

/// Metadata of a single run or sweep of `cfg`, whose loop is `model`.
FileMeta MakeMeta(const experiment::Config& cfg, const closed_loop::Model& model, const std::string& kind,
                  const std::string& command_line, const Provenance& provenance);

/// Writes a run file one run at a time (memory does not grow with the number of runs). The file
/// is only valid after Close(); write it under a PendingOutput's temporary name.
///
/// Layout: with `expected_runs` > 0 and no compression the trajectory datasets are contiguous
/// (no chunk index to build or hold in memory, and writes go straight from the caller's
/// buffer); extendible or compressed datasets are chunked, one run's row per chunk. The tables
/// are chunked by 256 rows; with compression /runs is deflated, /figures/values and /sweep/draws
/// are not (a table of NaN would pack beyond the ratio the readers accept of a table).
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
  /// A log without samples (a sweep's run that has no result: experiment::SweepRecord) writes
  /// NaN there, a piece at a time (no buffer of the run's size).
  void WriteSamples(const experiment::SampleLog& log, size_t k0, size_t k1);
  /// Appends the row, figures and draws of a run whose samples went through WriteSamples.
  void AppendRow(const RunRow& row, const std::vector<double>& figures, const std::vector<double>& draws);
  size_t count() const;
  /// Flushes and closes; throws FileError if the data could not be written (disk full...).
  void Close();

  // Block copies (a merge): the runs [count(), count() + n) at once, dataset by dataset as a
  // RunFileReader's ReadStoredRows gives them, then their rows. One hyperslab per dataset.
  /// Writes trajectory dataset `dataset` (the model's blocks, then its channels, in order) of the
  /// next n runs from `data`: n x N x size values, row-major (ignored with save = summary).
  void WriteStoredRows(size_t dataset, size_t n, const double* data);
  /// Appends the n rows of /runs, /figures/values (n x F) and /sweep/draws (n x D) of those runs.
  void AppendRows(const std::vector<RunRow>& rows, const std::vector<double>& figures,
                  const std::vector<double>& draws);

 private:
  void CreateLayout(const std::string& path, const FileMeta& meta, const closed_loop::Model& model,
                    const std::vector<double>& time, bool compress);
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Reads a run file: metadata and /runs at once, trajectories one run at a time.
class RunFileReader {
 public:
  /// Called with the root attributes (meta().provenance among them) before /config is read and
  /// validated: what must be registered for the stored configuration to validate (a law module)
  /// is loaded there. What it throws propagates.
  using BeforeConfig = std::function<void(const FileMeta&)>;
  /// FileError with one line for a missing, unreadable, foreign or damaged file. With
  /// read_rows = false, /runs and /sweep/draws are not loaded (runs() is empty; see ScanRuns).
  explicit RunFileReader(const std::string& path, bool read_rows = true, const BeforeConfig& before_config = {});
  ~RunFileReader();
  RunFileReader(const RunFileReader&) = delete;
  RunFileReader& operator=(const RunFileReader&) = delete;

  const std::string& path() const;
  const FileMeta& meta() const;
  const std::map<std::string, std::string>& attributes() const;
  /// The file's /config, parsed and validated (the base configuration of a sweep).
  const experiment::Config& config() const;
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
  /// Trajectory datasets: the blocks, then the channels, in order (0 with save = summary).
  size_t stored_datasets() const;
  /// Values per sample of stored dataset `dataset` (its slice's size).
  int stored_size(size_t dataset) const;
  /// Reads stored dataset `dataset` of the runs at `slots` (increasing) into `out`, as stored:
  /// slots.size() x N x size values, row-major. One hyperslab read (consecutive slots joined),
  /// whole chunks: no read per sample (a merge).
  void ReadStoredRows(size_t dataset, const std::vector<size_t>& slots, double* out) const;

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
