#pragma once
/// @file
/// Layer 8 (io): the HDF5 run file. The only header whose implementation includes HDF5.
///
/// Layout (schema "atc.run/1"; the README shows how to read it with h5py):
///   /                  attributes: schema, schema_version, atc_version, git_commit,
///                      sundials_version, hdf5_version, eigen_version, created_utc,
///                      command_line, allow_unstable_gains
///   /config            string: the fully resolved configuration as INI text (replays the run)
///   /time              (N)            s
///   /parameters/theta_d (5), /parameters/theta_k (4)   the true values
///   /trajectories/X    (R, N, k)      q qdot x x_hat x_d xdot x_hat_dot x_d_dot tau (k = 2),
///                                     theta_d_hat (5), theta_k_hat (4);
///                      (R, N)         V Vdot det_J_hat.  NaN after a run stopped.
///   /runs              (R) compound   one row per run (RunRow)
/// Files are written under a temporary name in the same folder and renamed when complete, so a
/// file with the final name is always whole.

#include <cstdint>
#include <map>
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
};

RunRow MakeRunRow(int64_t run, uint64_t seed, const experiment::Config& cfg,
                  const experiment::RunSummary& s);

/// Refuses (FileError) an output path whose folder is missing or not writable, or that exists
/// already unless force is set. Call before simulating, so bad input costs nothing.
void CheckOutputPath(const std::string& path, bool force);

struct WriteOptions {
  std::string command_line;
  bool force = false;
};

/// Writes one file holding `runs` (all of the same configuration grid) atomically.
void WriteRunFile(const std::string& path, const experiment::Config& cfg,
                  const std::vector<const experiment::RunResult*>& runs, const WriteOptions& opt);

/// A run file read back whole.
struct Dataset {
  std::vector<size_t> shape;
  std::vector<double> data;
};
struct RunFile {
  std::map<std::string, std::string> attributes;  ///< string attributes of /
  std::string config;
  std::vector<double> time;
  std::vector<double> theta_d, theta_k;
  std::map<std::string, Dataset> trajectories;
  std::vector<RunRow> runs;
};

/// Reads a run file; FileError with one line for a missing, unreadable, foreign or damaged file.
RunFile ReadRunFile(const std::string& path);

/// The HDF5 library's version, "1.10.8".
std::string Hdf5Version();

}  // namespace atc::io
