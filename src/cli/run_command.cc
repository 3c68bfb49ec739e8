// `atc run`: one simulation to one file, verified (the run path: run_path.h).
#include "cli_support.h"

#include <iostream>
#include <string>
#include <vector>

#include <boost/program_options.hpp>

#include "atc/experiment/config.h"
#include "atc/experiment/memory.h"
#include "atc/experiment/run_plan.h"
#include "atc/experiment/simulation.h"
#include "atc/experiment/sweep.h"
#include "atc/io/hdf5_file.h"
#include "law_support.h"
#include "run_path.h"

namespace atc::cli {
namespace {

/// The plan of run `given` of the stored file `from` (atc run --from; -1: the one run of a file of
/// one run): the file's base configuration
/// with the run's stored draws, validated, and the file checked against the plan's model.
experiment::RunPlan StoredRunPlan(const std::string& from, long given, bool allow_law_mismatch) {
  const io::RunFileReader in(from, true,
                            [&](const io::FileMeta& meta) { LoadLawOfFile(meta, from, allow_law_mismatch); });
  if (given < 0 && in.runs().size() != 1)  // a file of one run needs no --run
    throw UsageError("--from needs --run K (the run index): '" + from + "' holds " + std::to_string(in.runs().size()) +
                     " runs");
  const long k = given >= 0 ? given : in.runs()[0].run;
  size_t slot = in.runs().size();
  for (size_t i = 0; i < in.runs().size(); ++i)
    if (in.runs()[i].run == k) slot = i;
  if (slot == in.runs().size()) throw UsageError("--run " + std::to_string(k) + ": no such run in '" + from + "'");
  experiment::RunPlan plan;
  try {
    experiment::Config base;
    experiment::ApplyIni(base, in.meta().config, from + ":/config");
    experiment::Config cfg =
        experiment::StoredRunConfig(base, in.meta().draw_names, in.draws(slot), static_cast<long>(in.runs()[slot].run));
    cfg.output.save_trajectories = true;
    plan = experiment::MakeRunPlan(cfg);
  } catch (const experiment::ConfigError& e) {
    throw io::FileError("'" + from + "', run " + std::to_string(k) + ": the stored configuration is not valid: " + e.what());
  }
  // A run's model has the shape of its sweep's (experiment/sweep.h), which the file stores.
  io::CheckFileMatchesModel(in, *plan.model, true);  // an earlier release's figures: the first ones
  return plan;
}

}  // namespace

// ---- atc run

int RunCommand(const std::vector<std::string>& words, const std::string& command_line) {
  const po::options_description opts = CommandOptions("run");
  Args a;
  experiment::RunPlan plan;
  FailOn fail_on = FailOn::kFailed;
  const int input = GuardBadInput([&] {
    a = Parse(words, opts, false, true, "run");
    fail_on = ParseFailOn(a);
    if (a.has("help")) {
      std::cout << "usage: atc run --config FILE --output OUT.h5 [options] [--section.key=value ...]\n"
                   "       atc run --from SWEEP.h5 --run K --output ONE.h5   (--run may be left out for a file of one run)\n\n"
                << opts << "\n" << KeysHelp();
      return kExitOk;
    }
    if (a.has("help-markdown")) {
      std::cout << KeysMarkdown();
      return kExitOk;
    }
    if (!a.has("output")) throw UsageError("--output is required (the HDF5 file to write)");
    if (a.has("from")) {
      if (a.has("config") || !a.overrides.empty())
        throw UsageError("--from replays a stored run: --config and --section.key overrides are not allowed with it");
      plan = StoredRunPlan(a.str("from"), a.has("run") ? ParseCount<long>("run", a.str("run"), 0, kMaxRuns - 1) : -1,
                           a.has("allow-law-mismatch"));
    } else {
      if (a.has("run")) throw UsageError("--run goes with --from");
      plan = SingleRunPlan(LoadConfig(a));  // a [sweep] section validated and dropped; the budget
    }
    if (a.has("from")) RequireRunBudget(plan);
    io::CheckOutputPath(a.str("output"), a.has("force"));
    io::RefuseInputAsOutput(a.str("output"), {a.has("from") ? a.str("from") : a.str("config")});
    return kContinue;
  });
  if (input != kContinue) return input;

  experiment::Simulator sim;
  FinishedRun run;
  RunFileOptions wo;
  wo.command_line = command_line;
  wo.force = a.has("force");
  try {
    RunToFile(plan, sim, a.str("output"), wo, &run);
  } catch (const io::FileError& e) {
    std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
    return kExitError;
  }
  if (!a.has("quiet")) PrintSummary(std::cout, plan.config, *plan.model, run.result, run.verdict, a.str("output"));
  return ApplyFailOn(RunExitCode(run.result.summary, run.verdict), fail_on);
}

}  // namespace atc::cli
