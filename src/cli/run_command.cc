// `atc run`: one simulation to one file, verified.
#include "cli_support.h"


#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <iostream>
#include <map>
#include <fstream>
#include <functional>
#include <mutex>
#include <set>
#include <sstream>
#include <system_error>
#include <thread>
#include <utility>
#include <vector>

#include <boost/program_options.hpp>

#include "atc/analysis/verification.h"
#include "atc/experiment/config.h"
#include "atc/experiment/simulation.h"
#include "atc/experiment/sweep.h"
#include "atc/io/hdf5_file.h"
#include "atc/io/sweep_store.h"
#include "atc/experiment/memory.h"
#include "atc/experiment/registry.h"
#include "analyze_report.h"
#include "mpi_support.h"


namespace atc::cli {

// ---- atc run

int RunCommand(const std::vector<std::string>& words, const std::string& command_line) {
  const po::options_description opts = CommandOptions("run");
  Args a;
  experiment::Config cfg;
  const int input = GuardBadInput([&] {
    a = Parse(words, opts, false, true, "run");
    if (a.has("help")) {
      std::cout << "usage: atc run --config FILE --output OUT.h5 [options] [--section.key=value ...]\n"
                   "       atc run --from SWEEP.h5 --run K --output ONE.h5\n\n"
                << opts << "\n" << KeysHelp();
      return kExitOk;
    }
    if (!a.has("output")) throw UsageError("--output is required (the HDF5 file to write)");
    if (a.has("from")) {
      if (a.has("config") || !a.overrides.empty())
        throw UsageError("--from replays a stored run: --config and --section.key overrides are not allowed with it");
      if (!a.has("run")) throw UsageError("--from needs --run K (the run index)");
      const long k = ParseCount<long>("run", a.str("run"), 0, kMaxRuns - 1);
      const io::RunFileReader in(a.str("from"));
      size_t slot = in.runs().size();
      for (size_t i = 0; i < in.runs().size(); ++i)
        if (in.runs()[i].run == k) slot = i;
      if (slot == in.runs().size())
        throw UsageError("--run " + std::to_string(k) + ": no such run in '" + a.str("from") + "'");
      try {
        experiment::Config base;
        experiment::ApplyIni(base, in.meta().config, a.str("from") + ":/config");
        io::CheckFileMatchesModel(in, *experiment::MakeModel(base), true);  // an earlier release's figures: the first ones
        cfg = experiment::StoredRunConfig(base, in.meta().draw_names, in.draws(slot), static_cast<long>(in.runs()[slot].run));
        cfg.output.save_trajectories = true;
        experiment::Validate(cfg);
      } catch (const experiment::ConfigError& e) {
        throw io::FileError("'" + a.str("from") + "', run " + std::to_string(k) + ": the stored configuration is not valid: " + e.what());
      }
    } else {
      if (a.has("run")) throw UsageError("--run goes with --from");
      cfg = LoadConfig(a);
    }
    experiment::Validate(cfg);  // a [sweep] section too: a bad one is refused, as in atc sweep
    // A single run is not a sweep: a [sweep] section of the configuration (experiments/compare/
    // has them) is not run and not stored, or the file's /config would announce draws it does
    // not hold (atc analyze refused such a file).
    cfg.sweep = experiment::SweepConfig{};
    experiment::RequireWithinBudget(experiment::RunBytes(cfg, cfg.output.verify), "this run",
                                    SamplesText(cfg) + (cfg.output.verify ? ", verified" : ""));
    io::CheckOutputPath(a.str("output"), a.has("force"));
    io::RefuseInputAsOutput(a.str("output"), {a.has("from") ? a.str("from") : a.str("config")});
    return kContinue;
  });
  if (input != kContinue) return input;

  experiment::Simulator sim;
  experiment::RunResult result;
  io::WriteOptions wo;
  wo.command_line = command_line;
  wo.force = a.has("force");
  try {
    io::SimulateToFile(sim, cfg, a.str("output"), wo, &result, [&](experiment::RunResult& r) {
      if (cfg.output.verify) analysis::VerifyInto(cfg, &r);
    });
  } catch (const io::FileError& e) {
    std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
    return kExitError;
  }
  if (!a.has("quiet")) PrintSummary(std::cout, cfg, sim.model(), result, a.str("output"));
  if (result.summary.verified == 0) return kExitCheckFailed;
  return result.summary.ok() ? kExitOk : kExitRunFailed;
}

}  // namespace atc::cli
