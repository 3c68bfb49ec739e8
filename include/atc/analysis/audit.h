#pragma once
/// @file
/// Layer 8 (analysis): tells integration noise from a real violation. A run that fails a check of
/// verification.h (or, if none failed, its largest rise of V) is simulated again at 100x tighter
/// tolerances and verified again: noise shrinks about 100x with the tolerance, a real violation
/// stays. `atc analyze --audit K` calls it on the K runs whose V rose most.

#include <string>
#include <utility>
#include <vector>

#include "atc/analysis/verification.h"
#include "atc/experiment/config.h"

namespace atc::analysis {

struct AuditResult {
  std::string verdict;                                      ///< "real violation" or "integration noise"
  std::vector<std::pair<std::string, std::string>> checks;  ///< check -> noise | real, with why
};

/// cfg: the run's own (drawn) configuration; v: its verification from the stored data.
AuditResult AuditRun(const experiment::Config& cfg, const RunVerification& v);

}  // namespace atc::analysis
