// `atc analyze`: the Lyapunov checks run by run from a stored file (analysis/verification.h), the
// audit of the worst runs (analysis/audit.h), the report (analyze_report.h).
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

#include "atc/analysis/audit.h"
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

// ---- atc analyze

namespace {

/// "0,3,5-9" -> [0, 0], [3, 3], [5, 9]. Ranges stay ranges: `0-1000000000` is checked against
/// the file's runs, never expanded (it used to build a set of 1e9 runs first: 38 s, 3.9 GB).
std::vector<std::pair<long, long>> ParseRunList(const std::string& text) {
  std::vector<std::pair<long, long>> out;
  std::stringstream ss(text);
  for (std::string item; std::getline(ss, item, ',');) {
    const size_t dash = item.find('-');
    if (dash == std::string::npos) {
      const long r = ParseCount<long>("runs", item, 0, kMaxRuns - 1);
      out.emplace_back(r, r);
    } else {
      const long a = ParseCount<long>("runs", item.substr(0, dash), 0, kMaxRuns - 1),
                 b = ParseCount<long>("runs", item.substr(dash + 1), 0, kMaxRuns - 1);
      if (b < a) throw UsageError("--runs = '" + text + "': a range must go up (" + item + ")");
      out.emplace_back(a, b);
    }
  }
  if (out.empty()) throw UsageError("--runs = '" + text + "': expected a list such as 0,3,5-9");
  return out;
}

}  // namespace

int AnalyzeCommand(const std::vector<std::string>& words, const std::string& command_line) {
  (void)command_line;
  const po::options_description opts = CommandOptions("analyze");
  Args a;
  std::unique_ptr<io::RunFileReader> in;
  experiment::Config base;
  std::vector<size_t> slots;
  int threads = std::max(1u, std::thread::hardware_concurrency());
  long audit = 0;
  const int input = GuardBadInput([&] {
    a = Parse(words, opts, true, false, "analyze");
    if (a.has("help")) {
      std::cout << "usage: atc analyze FILE.h5 [--json OUT.json] [--runs LIST] [--audit K] [--threads T]\n"
                   "  recomputes V, V' and the checks of include/atc/analysis/verification.h from the stored\n"
                   "  states and configuration; exit 0 if every analysed run passes, 4 if one fails a check\n\n"
                << opts;
      return kExitOk;
    }
    if (a.positional.size() != 1) throw UsageError("usage: atc analyze FILE.h5 [options] (one file)");
    if (a.has("threads")) threads = ParseCount<int>("threads", a.str("threads"), 1, kMaxThreads);
    if (a.has("audit")) audit = ParseCount<long>("audit", a.str("audit"), 1, kMaxRuns);
    if (a.has("json")) {
      const std::string j = a.str("json");
      io::CheckOutputPath(j, a.has("force"), "--json");
      io::RefuseInputAsOutput(j, a.positional, "--json");
    }
    in = std::make_unique<io::RunFileReader>(a.positional.front());
    if (in->run_count() == 0)
      throw io::FileError("'" + a.positional.front() + "' holds no runs: nothing to analyse");
    if (!in->has_trajectories())
      throw io::FileError("'" + a.positional.front() +
                          "' holds no trajectories (save = summary): atc analyze needs a file written with save = full");
    try {
      experiment::ApplyIni(base, in->meta().config, a.positional.front() + ":/config");
      experiment::Validate(base);
    } catch (const experiment::ConfigError& e) {
      throw io::FileError(a.positional.front() + ": the stored configuration is not valid: " + e.what());
    }
    if (in->meta().draw_names != experiment::DrawNames(base))
      throw io::FileError("'" + a.positional.front() + "': /sweep/draw_names do not match the stored [sweep] section");
    io::CheckFileMatchesModel(*in, *experiment::MakeModel(base), true);  // an earlier release's figures: the first ones
    std::vector<std::pair<long, long>> wanted;
    if (a.has("runs")) wanted = ParseRunList(a.str("runs"));
    auto listed = [&](long r) {
      for (const auto& [lo, hi] : wanted)
        if (lo <= r && r <= hi) return true;
      return false;
    };
    std::set<long> present;
    for (size_t k = 0; k < in->runs().size(); ++k) {
      present.insert(in->runs()[k].run);
      if (wanted.empty() || listed(in->runs()[k].run)) slots.push_back(k);
    }
    // Every listed run must be in the file: a range is walked only while its runs are present,
    // so this takes at most as many steps per range as the file has runs.
    for (const auto& [lo, hi] : wanted)
      for (long r = lo; r <= hi; ++r)
        if (!present.count(r))
          throw UsageError("--runs: run " + std::to_string(r) + " is not in '" + a.positional.front() + "' (it holds " +
                           std::to_string(present.size()) + " runs)");
    // Each thread verifies one run at a time; the rows are read whole; an audit re-simulates.
    const double verifying = std::min<double>(threads, slots.size()) * experiment::RunBytes(base, true);
    experiment::RequireWithinBudget(
        verifying + in->run_count() * experiment::kBytesPerRunRow + (audit > 0 ? experiment::RunBytes(base, true, true) : 0),
        "analyzing '" + a.positional.front() + "'",
        std::to_string(slots.size()) + " runs of " + SamplesText(base) + ", " + std::to_string(threads) + " thread(s)" +
            (audit > 0 ? ", an audit" : ""));
    return kContinue;
  });
  if (input != kContinue) return input;

  const auto start = std::chrono::steady_clock::now();
  auto run_config = [&](size_t slot) {
    return experiment::StoredRunConfig(base, in->meta().draw_names, in->draws(slot), static_cast<long>(in->runs()[slot].run));
  };
  std::vector<AnalysedRun> results(slots.size());
  std::mutex read_lock;  // HDF5 is not thread safe: one reader at a time
  std::atomic<size_t> next{0};
  std::atomic<long> samples{0};
  std::exception_ptr error;
  std::mutex error_lock;
  auto worker = [&] {
    experiment::SampleLog log;
    for (size_t i; (i = next.fetch_add(1)) < slots.size();) {
      try {
        {
          std::lock_guard<std::mutex> lock(read_lock);
          in->ReadSamples(slots[i], &log);
        }
        results[i].row = in->runs()[slots[i]];
        const experiment::Config c = run_config(slots[i]);
        results[i].v = analysis::VerifyRun(c, *experiment::MakeModel(c), in->time(), log);
        const io::RunRow& row = results[i].row;
        analysis::JudgeCompleteness(
            analysis::ImpliedSamples(in->time(), std::string(row.status) == "ok", row.t_end), &results[i].v);
        samples += results[i].v.samples;
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_lock);
        if (!error) error = std::current_exception();
      }
    }
  };
  std::vector<std::thread> pool;
  std::string start_error;
  try {
    for (int t = 0; t < threads; ++t) pool.emplace_back(worker);
  } catch (const std::system_error& e) {  // a process limit: stop, and say so (no std::terminate)
    next.store(slots.size());
    start_error = "could not start worker thread " + std::to_string(pool.size() + 1) + " of " +
                  std::to_string(threads) + " (" + e.what() + "); pass fewer --threads";
  }
  for (std::thread& t : pool) t.join();
  if (!start_error.empty()) {
    std::cerr << "atc: error: " << OneLine(start_error) << "\n";
    return kExitError;
  }
  if (error) {
    try {
      std::rethrow_exception(error);
    } catch (const std::exception& e) {
      std::cerr << "atc: error: " << OneLine(a.positional.front() + ": " + e.what()) << "\n";
      return kExitBadInput;
    }
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

  // The audit: the K runs whose V rose most, or K runs spread over the file if V never rose.
  if (audit > 0) {
    std::vector<size_t> order(results.size());
    for (size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::stable_sort(order.begin(), order.end(), [&](size_t x, size_t y) {
      return results[x].v.max_V_increase_rel > results[y].v.max_V_increase_rel;
    });
    const bool rises = !results.empty() && results[order[0]].v.max_V_increase_rel > 0.0;
    std::vector<size_t> pick;
    for (size_t i = 0; i < order.size() && static_cast<long>(pick.size()) < audit; ++i)
      if (!rises || results[order[i]].v.max_V_increase_rel > 0.0 || !results[order[i]].v.pass()) pick.push_back(order[i]);
    if (!rises) {
      pick.clear();
      const size_t k = std::min<size_t>(audit, results.size());
      for (size_t i = 0; i < k; ++i) pick.push_back(i * results.size() / k);
    }
    for (size_t i : pick) {
      analysis::AuditResult au = analysis::AuditRun(run_config(slots[i]), results[i].v);
      results[i].audit = std::move(au.verdict);
      results[i].audit_checks = std::move(au.checks);
    }
  }

  // Report.
  long failing = 0;
  std::map<std::string, long> check_failures;
  std::vector<double> identity, rise, conv, position;
  const std::vector<std::string>& figure_names = in->meta().figure_names;
  std::vector<std::vector<double>> figures(figure_names.size());
  double worst_rise = 0.0;
  long worst_rise_run = -1;
  for (const AnalysedRun& r : results) {
    if (!r.v.pass()) ++failing;
    for (const analysis::CheckResult& c : r.v.checks)
      if (!c.pass) check_failures[c.name]++;
    identity.push_back(r.v.worst_identity_rel);
    rise.push_back(r.v.max_V_increase_rel);
    if (r.v.max_V_increase_rel > worst_rise) {
      worst_rise = r.v.max_V_increase_rel;
      worst_rise_run = r.row.run;
    }
    if (std::string(r.row.status) == "ok") {
      conv.push_back(r.v.stats.convergence_time);
      position.push_back(r.v.stats.final_position_error);
      for (size_t i = 0; i < figures.size() && i < r.v.stats.figures.size(); ++i) figures[i].push_back(r.v.stats.figures[i]);
    }
  }
  std::ostream& os = std::cout;
  os << "atc analyze: " << a.positional.front() << "  (" << results.size() << " runs, " << samples.load()
     << " samples, " << Fmt("%.3g", seconds) << " s, " << Fmt("%.3g", samples.load() / std::max(seconds, 1e-9))
     << " samples/s)\n";
  const bool list_all = results.size() <= 10 && !a.has("quiet");
  for (const AnalysedRun& r : results) {
    if (!list_all && r.v.pass() && r.audit.empty()) continue;
    if (a.has("quiet") && r.v.pass()) continue;
    os << "  run " << r.row.run << " [" << OneLine(r.row.status) << (std::string(r.row.status) == "ok" ? "" : ", t_end " + Fmt("%.4g", r.row.t_end))
       << "]: " << (r.v.pass() ? "pass" : "FAIL")
       << (r.v.outside_theory ? "  (outside the theory: sampling or a held torque; the theorem's checks are reported, not failed)" : "")
       << "\n";
    for (const analysis::CheckResult& c : r.v.checks) {
      if (c.pass && !list_all) continue;
      const bool reported = r.v.outside_theory && c.theorem;
      os << "    " << c.name << std::string(11 - std::min<size_t>(10, c.name.size()), ' ')
         << (c.pass ? "pass" : reported ? "exceeded (reported)" : "FAIL")
         << "  worst " << Fmt("%.3g", c.worst) << " at t = " << Fmt("%.4g", c.t_worst) << "  (" << c.worst_what << ")"
         << (c.violations ? ", " + std::to_string(c.violations) + " violations" : "")
         << (c.unresolved ? ", " + std::to_string(c.unresolved) + " unresolved windows skipped" : "")
         << (c.reintegrated ? ", " + std::to_string(c.reintegrated) + " confirmed by re-integration" : "")
         << (c.across_events ? ", " + std::to_string(c.across_events) + " across events skipped" : "") << "\n";
    }
    if (!r.audit.empty()) {
      os << "    audit: " << r.audit << "\n";
      for (const auto& [name, verdict] : r.audit_checks) os << "      " << name << ": " << verdict << "\n";
    }
  }
  os << "  passed every check: " << results.size() - failing << " of " << results.size() << " runs\n";
  for (const auto& [name, n] : check_failures) os << "  failed " << name << ": " << n << " runs\n";
  PrintQuantiles(os, "identity residual ", identity, " (relative)");
  os << "  largest V increase between samples: " << Fmt("%.3g", worst_rise) << " of V(0)"
     << (worst_rise_run >= 0 ? " (run " + std::to_string(worst_rise_run) + ")" : "") << "\n";
  os << "  over the runs that finished ok:\n";
  PrintQuantiles(os, "convergence time  ", conv, " s");
  PrintQuantiles(os, "final |x - x_d|   ", position, " px");
  for (size_t i = 0; i < figure_names.size(); ++i) {
    const std::string label = figure_names[i] + std::string(figure_names[i].size() < 24 ? 24 - figure_names[i].size() : 1, ' ');
    PrintQuantiles(os, label.c_str(), figures[i], "");
  }

  if (a.has("json")) {
    const std::string path = a.str("json");
    try {
      io::PendingOutput out(path, a.has("force"));
      // Created here (O_EXCL): an entry at that name, a link to a file of the user's included,
      // is never written through.
      ::close(out.CreateExclusive());
      ReportTotals totals;
      totals.file = a.positional.front();
      totals.samples = samples.load();
      totals.seconds = seconds;
      auto quantiles = [&](const char* name, const std::vector<double>& v) {
        totals.quantiles.push_back(
            {name, Quantile(v, 0.5), Quantile(v, 0.95), v.empty() ? NAN : *std::max_element(v.begin(), v.end())});
      };
      quantiles("identity_residual", identity);
      quantiles("max_V_increase_rel", rise);
      quantiles("convergence_time", conv);
      quantiles("final_position_error", position);
      for (size_t i = 0; i < figure_names.size(); ++i) quantiles(figure_names[i].c_str(), figures[i]);
      totals.file_schema = in->schema_version() == 1   ? io::kSchemaV1
                           : in->schema_version() == 2 ? io::kSchemaV2
                           : in->schema_version() == 3 ? io::kSchemaV3
                                                       : io::kSchema;
      totals.controller = in->meta().controller;
      totals.figure_names = figure_names;
      const std::string text = AnalyzeReportJson(totals, results);
      std::ofstream js(out.tmp());
      js << text;
      js.close();  // a failed final flush counts too
      if (!js) throw io::FileError("cannot write '" + path + "'");
      out.Commit();
    } catch (const io::FileError& e) {
      std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
      return kExitError;
    }
  }
  return failing > 0 ? kExitCheckFailed : kExitOk;
}


}  // namespace atc::cli
