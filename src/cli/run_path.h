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
};

/// What one run to one file gives.
struct FinishedRun {
  experiment::RunResult result;
  experiment::RunVerdict verdict;  ///< not verified (verified = -1) unless plan.config.output.verify
};

/// The provenance strings of this build (the SUNDIALS version and how it was built), which the
/// caller hands to io::MakeMeta.
io::Provenance BuildProvenance();

/// Simulates plan with sim, verifies the result if plan.config.output.verify, and writes the run
/// file at path atomically. Throws io::FileError if the file cannot be written, and whatever
/// the run throws (an internal error); nothing is left under path or the temporary name then.
void RunToFile(const experiment::RunPlan& plan, experiment::Simulator& sim, const std::string& path,
               const RunFileOptions& opt, FinishedRun* out);

}  // namespace atc::cli
