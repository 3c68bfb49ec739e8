// The summaries atc prints on stdout: one run, and a finished sweep from its /runs table.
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

/// "1000001 samples at 1000 Hz" (the output grid of one run).
std::string SamplesText(const experiment::Config& cfg) {
  return std::to_string(experiment::SampleCount(cfg)) + " samples";
}

std::string Fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), f, v);
  return buf;
}

void PrintSummary(std::ostream& os, const experiment::Config& cfg, const closed_loop::Model& model,
                  const experiment::RunResult& r, const std::string& output) {
  const experiment::RunSummary& s = r.summary;
  char buf[512];
  const std::string shown = experiment::ShowValue(output, 4096);  // control bytes of a file name escaped
  os << "atc run: " << shown << "\n";
  os << "  controller       " << model.type() << "\n";
  os << "  status           " << s.status << (s.ok() ? "" : "  (" + s.message + ")") << "\n";
  if (cfg.allow_unstable_gains && !model.certificate().gain_condition_holds)
    os << "  WARNING          the gains violate " << model.certificate().gain_condition
       << " (--allow-unstable-gains): V' <= 0 is not guaranteed\n";
  std::snprintf(buf, sizeof(buf), "  t_end            %.6g s\n", s.t_end);
  os << buf;
  std::snprintf(buf, sizeof(buf),
                "  final |x - x_d|  %.6g px\n"
                "  V(0)             %.6g   V(T) %.6g   largest V increase between samples %.3g\n"
                "  peak |tau|       %.6g N m\n",
                s.final_position_error, s.V0, s.V_end, s.max_V_increase, s.peak_tau);
  os << buf;
  for (size_t i = 0; i < model.figures().size() && i < s.figures.size(); ++i) {
    const std::string& name = model.figures()[i];
    os << "  " << name << std::string(name.size() < 24 ? 24 - name.size() : 1, ' ') << Fmt("%.6g", s.figures[i]) << "\n";
  }
  std::snprintf(buf, sizeof(buf),
                "  solver           %ld steps, %ld RHS evals (+%ld for Jacobians), %ld Jacobians, "
                "%ld error-test fails, %ld nonlinear conv. fails, last step %.3g s\n",
                s.stats.steps, s.stats.rhs_evals, s.stats.lin_rhs_evals, s.stats.jac_evals,
                s.stats.err_test_fails, s.stats.nonlin_conv_fails, s.stats.last_step);
  os << buf;
  std::snprintf(buf, sizeof(buf), "  wall time        %.3f s\n", s.wall_time_s);
  os << buf;
  if (s.verified < 0)
    os << "  Lyapunov checks  not run (output.verify = false; atc analyze " << shown << " runs them)\n";
  else
    os << "  Lyapunov checks  "
       << (s.verified == 1 ? (s.outside_theory ? "pass (outside the theory: the theorem's checks are reported, not failed)" : "all pass")
                           : "FAILED: " + s.failed_checks)
       << " (identity residual " << Fmt("%.2g", s.identity_residual) << "; details: atc analyze " << shown << ")\n";
}

double Quantile(std::vector<double> v, double p) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const double pos = p * (v.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  if (i + 1 >= v.size() || v[i] == v[i + 1]) return v[i];
  if (!std::isfinite(v[i]) || !std::isfinite(v[i + 1])) return pos == i ? v[i] : v[i + 1];  // inf - inf
  return v[i] + (pos - i) * (v[i + 1] - v[i]);
}

/// One line "NAME median M  p95 P  max X UNIT".
void PrintQuantiles(std::ostream& os, const char* name, const std::vector<double>& v, const char* unit) {
  os << "  " << name << "median " << Fmt("%.3g", Quantile(v, 0.5)) << "  p95 " << Fmt("%.3g", Quantile(v, 0.95))
     << "  max " << Fmt("%.3g", v.empty() ? NAN : *std::max_element(v.begin(), v.end())) << unit << "\n";
}

/// Prints the sweep summary from a finished file's /runs table.
SweepOutcome PrintSweepSummary(std::ostream& os, const std::string& path) {
  std::map<std::string, long> reasons;
  const std::vector<std::string> figure_names = io::RunFileReader(path, false).meta().figure_names;
  std::vector<std::vector<double>> figures(figure_names.size());
  std::vector<double> position, wall, conv;
  std::vector<long> violators;
  long total = 0;
  io::ScanRuns(path, [&](const io::RunRow& row, const std::vector<double>& figs) {
    ++total;
    reasons[OneLine(row.status)]++;  // a file's text: control bytes shown, not sent to the terminal
    if (row.verified == 0) violators.push_back(row.run);
    wall.push_back(row.wall_time_s);
    if (std::string(row.status) != "ok") return;
    conv.push_back(row.convergence_time);
    position.push_back(row.final_position_error);
    for (size_t i = 0; i < figs.size() && i < figures.size(); ++i) figures[i].push_back(figs[i]);
  });
  const long ok = reasons.count("ok") ? reasons["ok"] : 0;
  os << "atc sweep: " << experiment::ShowValue(path, 4096) << "\n";
  os << "  runs             " << total << ", succeeded " << ok << " (" << Fmt("%.1f", 100.0 * ok / std::max(1L, total))
     << " %)\n";
  for (const auto& [reason, n] : reasons)
    if (reason != "ok") os << "  failed           " << n << " " << reason << "\n";
  os << "  Lyapunov checks  " << (violators.empty() ? "every run passed" : std::to_string(violators.size()) + " runs failed:");
  for (size_t i = 0; i < violators.size() && i < 20; ++i) os << " " << violators[i];
  os << (violators.size() > 20 ? " ..." : "") << (violators.empty() ? "" : " (atc analyze FILE --runs LIST for details)")
     << "\n";
  os << "  over the successful runs:\n";
  PrintQuantiles(os, "convergence time ", conv, " s");
  PrintQuantiles(os, "final |x - x_d|  ", position, " px");
  for (size_t i = 0; i < figure_names.size(); ++i) {
    const std::string label = figure_names[i] + std::string(figure_names[i].size() < 24 ? 24 - figure_names[i].size() : 1, ' ');
    PrintQuantiles(os, label.c_str(), figures[i], "");
  }
  os << "  over all runs:\n";
  PrintQuantiles(os, "wall time / run  ", wall, " s");
  SweepOutcome out;
  out.failures = total - ok;
  out.check_failures = static_cast<long>(violators.size());
  return out;
}

}  // namespace atc::cli
