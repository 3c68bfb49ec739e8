// `atc merge`: the shards of one sweep into one file.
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
#include "law_support.h"
#include "mpi_support.h"


namespace atc::cli {

// ---- atc merge

int MergeCommand(const std::vector<std::string>& words, const std::string& command_line) {
  const po::options_description opts = CommandOptions("merge");
  return GuardBadInput([&] {
    const Args a = Parse(words, opts, true, false, "merge");
    if (a.has("help")) {
      std::cout << "usage: atc merge OUT.h5 SHARD.h5 [SHARD.h5 ...]\n"
                   "  joins the shards of one sweep (atc sweep --shard I/K); they must share the configuration\n"
                   "  and seed and hold every run exactly once\n\n"
                << opts;
      return kExitOk;
    }
    if (a.positional.size() < 2) throw UsageError("usage: atc merge OUT.h5 SHARD.h5 [SHARD.h5 ...]");
    const std::string& output = a.positional.front();
    const std::vector<std::string> inputs(a.positional.begin() + 1, a.positional.end());
    io::RefuseInputAsOutput(output, inputs, "the output");
    long runs = 0, held = 0;
    double samples = 0;  // one run's samples, copied a window at a time (at most 64 MiB)
    // A shard written with a law module: the module it recorded is loaded (ATC_LAW_PATH, then the
    // recorded file, its hash checked) before its configuration is validated, as atc analyze does.
    const bool allow = a.has("allow-law-mismatch");
    for (const std::string& in : inputs) {
      const io::RunFileReader r(in, false, [&](const io::FileMeta& meta) { LoadLawOfFile(meta, in, allow); });
      if (&in == &inputs.front()) {
        runs = r.meta().sweep_runs;
        samples = experiment::RunBytes(r.config(), false);
      }
      if (r.meta().sweep_runs <= 0) throw io::FileError("'" + io::ShowPath(in) + "' is not part of a sweep");
      held += static_cast<long>(r.run_count());
    }
    if (held != runs) {
      std::string files;
      for (size_t i = 0; i < inputs.size() && i < 3; ++i) files += (i ? ", '" : "'") + io::ShowPath(inputs[i]) + "'";
      if (inputs.size() > 3) files += " and " + std::to_string(inputs.size() - 3) + " more";
      throw io::FileError((inputs.size() == 1 ? files + " holds " : "the files " + files + " hold ") + std::to_string(held) +
                          " runs, the sweep has " + std::to_string(runs) + " (missing or overlapping shards?)");
    }
    // The rows of every run (read whole, input by input), one run's samples and the copy window.
    experiment::RequireWithinBudget(static_cast<double>(runs) * experiment::kBytesPerRunRow + 2 * samples, "this merge",
                                    std::to_string(runs) + " runs");
    std::vector<long> all(runs);
    for (long r = 0; r < runs; ++r) all[r] = r;
    io::MergeSweepFiles(inputs, output, "sweep", all, command_line, a.has("force"));
    std::ostringstream summary;
    const SweepOutcome outcome = PrintSweepSummary(summary, output);
    if (!a.has("quiet")) std::cout << summary.str();  // names the file with its control bytes shown (OneLine)
    return outcome.exit_code();
  });
}

}  // namespace atc::cli
