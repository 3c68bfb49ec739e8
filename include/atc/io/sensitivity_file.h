#pragma once
/// @file
/// Layer 8 (io): the /sensitivities group of a run file (schema atc.run/4; io/hdf5_file.h):
///   /sensitivities            attributes: status (the sensitivity run's: ok, or why it stopped),
///                             corrector (staggered | simultaneous), rtol, cost_from, det_d0
///     parameters (P) strings  the parameters, e.g. controller.kp, initial.theta_k_hat[2]
///     values     (P)          their values
///     costs      (C) strings  the costs (pinned names, experiment/sensitivity.h)
///     value      (C)          each cost's value (NaN if the run stopped)
///     gradient   (C, P)       d cost / d parameter
///     state      (N, n, P)    dz/dp at /time, n the state size (blocks as /trajectories lists
///                             them); only with output.save = full; NaN after a stop
/// The rest of the file is the run as `atc run` writes it (cli::RunToFile: its own bare solve).
/// Files without /sensitivities (every other atc.run/4 file, and atc.run/1-3) read as before.

#include <string>
#include <vector>

#include "atc/io/hdf5_file.h"

namespace atc::io {

struct SensitivitiesRecord {
  std::string status = "ok";
  std::string corrector = "staggered";
  double rtol = 0.0, cost_from = 0.0, det_d0 = 0.0;
  std::vector<std::string> parameters;
  std::vector<double> values;
  std::vector<std::string> costs;
  std::vector<double> cost_values;
  std::vector<double> gradients;  ///< C x P, row-major
  /// N x n x P (row-major), or empty: no /sensitivities/state.
  std::vector<double> state;
  int samples = 0, state_size = 0;
};

/// Adds /sensitivities from rec to the closed run file at path (`atc sens --output` calls it on
/// the file cli::RunToFile wrote under its temporary name, before it is published). Throws
/// FileError if the group cannot be written; std::invalid_argument for a record whose sizes do
/// not match.
void WriteSensitivities(const std::string& path, const SensitivitiesRecord& rec);

/// Reads /sensitivities of a run file into rec (the state too if it is there). Returns false if
/// the file has none; FileError for a file that cannot be read or a damaged group.
bool ReadSensitivities(const std::string& path, SensitivitiesRecord* rec);

}  // namespace atc::io
