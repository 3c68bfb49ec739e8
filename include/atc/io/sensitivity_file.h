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
/// The rest of the file is the run as `atc run` writes it (the same simulation, its own solve).
/// Files without /sensitivities (every other atc.run/4 file, and atc.run/1-3) read as before.

#include <functional>
#include <string>
#include <vector>

#include "atc/experiment/config.h"
#include "atc/experiment/simulation.h"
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

/// `atc sens --output`: simulates cfg (validated) with sim as `atc run` does (SimulateToFile),
/// then adds /sensitivities from rec, and publishes the file atomically (a temporary name,
/// renamed when complete). Throws FileError if the file cannot be written; nothing is left
/// under path or the temporary name then.
void SimulateWithSensitivitiesToFile(experiment::Simulator& sim, const experiment::Config& cfg, const std::string& path,
                                     const WriteOptions& opt, experiment::RunResult* result,
                                     const std::function<void(experiment::RunResult&)>& before_row,
                                     const SensitivitiesRecord& rec);

/// Reads /sensitivities of a run file into rec (the state too if it is there). Returns false if
/// the file has none; FileError for a file that cannot be read or a damaged group.
bool ReadSensitivities(const std::string& path, SensitivitiesRecord* rec);

}  // namespace atc::io
