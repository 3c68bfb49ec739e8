#pragma once
/// @file
/// Layer 9 (cli): the one run path of `atc run` and `atc run --from`, the composition of the
/// layers below it, going one way:
///
///   cli: the Config ─> experiment::MakeRunPlan ─> experiment::Simulator::Run ─> analysis::VerifyResult ─> io::RunFileWriter
///
/// io only writes (it neither simulates nor verifies); the verdict and the provenance strings
/// reach it as data. The file is created (under its temporary name) before the run starts, so
/// that an output that cannot be written is refused before a long simulation, and published only
/// when complete (io/output_file.h). The benchmarks' "atc run as shipped" calls this too.

#include <functional>
#include <string>

#include "atc/experiment/run_plan.h"
#include "atc/experiment/run_result.h"
#include "atc/experiment/simulation.h"
#include "atc/io/hdf5_file.h"

namespace atc::cli {

/// How `atc run` writes its file.
struct RunFileOptions {
  std::string command_line;  ///< stored as the `command_line` attribute
  bool force = false;        ///< replace an existing output
  /// Called with the closed file's temporary name before it is published (atc sens adds
  /// /sensitivities there); what it throws leaves nothing behind, as a write error does.
  std::function<void(const std::string& tmp_path)> before_publish;
};

/// What one run to one file gives.
struct FinishedRun {
  experiment::RunResult result;
  experiment::RunVerdict verdict;  ///< not verified (verified = -1) unless plan.config.output.verify
};

/// The plan of one run of cfg, as `atc run` makes it (and atc.run in Python): a [sweep] section is
/// validated as atc sweep would (a bad one is refused), but a single run is not a sweep, so the
/// section is then dropped (not run and not stored: the file's /config would announce draws it
/// does not hold); then experiment::MakeRunPlan, and the memory the run needs against the budget
/// (experiment/memory.h). Throws experiment::ConfigError naming the key.
experiment::RunPlan SingleRunPlan(experiment::Config cfg);
/// Refuses (ConfigError) a plan whose run would need more memory than the budget.
void RequireRunBudget(const experiment::RunPlan& plan);

/// The provenance strings of this build (the SUNDIALS version and how it was built) and of the
/// run's law if it is a module (its name, hash and path), which the caller hands to io::MakeMeta.
io::Provenance BuildProvenance(const std::string& controller_type = "");

/// Simulates plan with sim, verifies the result if plan.config.output.verify, and writes the run
/// file at path atomically. Throws io::FileError if the file cannot be written, and whatever
/// the run throws (an internal error); nothing is left under path or the temporary name then.
void RunToFile(const experiment::RunPlan& plan, experiment::Simulator& sim, const std::string& path,
               const RunFileOptions& opt, FinishedRun* out);

}  // namespace atc::cli
