#pragma once
// Internal to layer 8 (analysis): the checks `segments` and `held` of verification.h, which judge
// a stored run's held inputs (closed_loop/effects.h) against the event schedule its /config
// implies (experiment/event_schedule.h). verification.cc calls them; the header
// (include/atc/analysis/verification.h) states what they check and with which tolerance.

#include <vector>

#include <Eigen/Core>

#include "atc/analysis/verification.h"
#include "atc/closed_loop/model.h"
#include "atc/experiment/config.h"
#include "atc/solver/cvode_integrator.h"

namespace atc::analysis::detail {

/// The stored samples the two checks read.
struct StoredRun {
  const experiment::Config& cfg;
  const closed_loop::Model& model;
  const std::vector<double>& time;
  const double* z;               ///< the states, column k = z_k (model.size() numbers each)
  int n = 0;                     ///< usable samples
  const Eigen::VectorXd& nu;     ///< the noise bound of each state (verification.h)
  const solver::SolverOptions& so;
};

/// Whether the model has held inputs (a `segment` block): the two checks apply.
bool HasHeldInputs(const closed_loop::Model& model);

/// Judges run's segments and held values; segments and held are the checks to fill (made by
/// the caller with their names). Cost: O(samples + scheduled updates), plus one re-integration
/// of each sample interval whose kinks the switching functions at its ends do not explain.
void CheckHeldInputs(const StoredRun& run, CheckResult* segments, CheckResult* held);

}  // namespace atc::analysis::detail
