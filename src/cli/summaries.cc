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

std::string RobustnessText(const std::vector<std::string>& names, const std::vector<double>& values) {
  std::string out;
  for (const auto& [name, label] : analysis::VerdictRobustnessFigures())
    for (size_t i = 0; i < names.size() && i < values.size(); ++i) {
      if (names[i] != name) continue;
      const double v = values[i];
      std::string text = name == "V_rate_positive_fraction" ? "V' > 0 at " + Fmt("%.3g", 100.0 * v) + " % of the samples"
                         : name == "V_rise_max_rel"         ? "largest rise of V " + Fmt("%.3g", v) + " V(0)"
                                                            : "ultimate bound " + Fmt("%.3g", v) + " px";
      out += (out.empty() ? "" : ", ") + text;
      (void)label;
    }
  return out;
}

int RunExitCode(const experiment::RunSummary& s, const analysis::Verdict& verdict) {
  using State = analysis::Verdict::State;
  if (verdict.state == State::kFail) return kExitCheckFailed;
  if (!s.ok()) return kExitRunFailed;
  return verdict.state == State::kNotJudged ? kExitNotJudged : kExitOk;
}

void PrintSummary(std::ostream& os, const experiment::Config& cfg, const closed_loop::Model& model,
                  const experiment::RunResult& r, const analysis::Verdict& verdict, const std::string& output) {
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
  using State = analysis::Verdict::State;
  const std::string details = "details: atc analyze " + shown;
  switch (verdict.state) {
    case State::kNotRun:
      os << "  Lyapunov checks  not run (output.verify = false; atc analyze " << shown << " runs them)\n";
      break;
    case State::kPass:
      os << "  Lyapunov checks  pass (identity residual " << Fmt("%.2g", verdict.identity_residual) << "; " << details << ")\n";
      break;
    case State::kFail:
      os << "  Lyapunov checks  FAILED: " << verdict.failed_checks << " (identity residual "
         << Fmt("%.2g", verdict.identity_residual) << "; " << details << ")\n";
      break;
    case State::kNotJudged: {
      os << "  Lyapunov checks  not judged: " << verdict.reason << " (" << details << ")\n";
      const std::string robust = RobustnessText(model.figures(), s.figures);
      if (!robust.empty()) os << "  in its place     " << robust << "\n";
      break;
    }
  }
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

/// The hint after the sweep's list of failed runs, by what the file holds.
std::string DetailsHint(const std::string& path, bool trajectories) {
  if (trajectories) return "details: atc analyze " + path + " --runs LIST";
  return "the file holds no trajectories (save = summary): replay one with atc run --from " + path +
         " --run K -o RUN_K.h5, then atc analyze RUN_K.h5";
}

/// Prints the sweep summary from a finished file's /runs table.
SweepOutcome PrintSweepSummary(std::ostream& os, const std::string& path) {
  std::map<std::string, long> reasons;
  const io::RunFileReader reader(path, false);
  const std::vector<std::string> figure_names = reader.meta().figure_names;
  experiment::Config stored;
  try {
    experiment::ApplyIni(stored, reader.meta().config, path + ":/config");
  } catch (const experiment::ConfigError&) {  // an earlier release's keys: the runs were verified as by default
  }
  std::vector<std::vector<double>> figures(figure_names.size());
  std::vector<double> position, wall, conv;
  std::vector<long> violators;
  long total = 0, passed = 0, outside = 0, nothing = 0;
  io::ScanRuns(path, [&](const io::RunRow& row, const std::vector<double>& figs) {
    ++total;
    reasons[OneLine(row.status)]++;  // a file's text: control bytes shown, not sent to the terminal
    switch (analysis::StoredState(row.verified, row.outside_theory != 0)) {
      case analysis::Verdict::State::kFail: violators.push_back(row.run); break;
      case analysis::Verdict::State::kPass: ++passed; break;
      default: ++(row.verified == 1 ? outside : nothing); break;
    }
    wall.push_back(row.wall_time_s);
    if (std::string(row.status) != "ok") return;
    conv.push_back(row.convergence_time);
    position.push_back(row.final_position_error);
    for (size_t i = 0; i < figs.size() && i < figures.size(); ++i) figures[i].push_back(figs[i]);
  });
  const long ok = reasons.count("ok") ? reasons["ok"] : 0;
  os << "atc sweep: " << OneLine(path) << "\n";
  os << "  runs             " << total << ", succeeded " << ok << " (" << Fmt("%.1f", 100.0 * ok / std::max(1L, total))
     << " %)\n";
  for (const auto& [reason, n] : reasons)
    if (reason != "ok") os << "  failed           " << n << " " << reason << "\n";
  SweepOutcome out;
  out.failures = total - ok;
  out.check_failures = static_cast<long>(violators.size());
  if (!stored.output.verify) {
    os << "  Lyapunov checks  not run (output.verify = false)\n";
  } else {
    out.not_judged = outside + nothing;
    os << "  Lyapunov checks  " << passed << " runs passed, " << out.not_judged << " not judged, " << violators.size()
       << " failed\n";
    if (outside > 0)
      os << "    not judged     " << outside
         << " outside the theory (a sampled camera or a held torque): their robustness figures stand in the verdict's place\n";
    if (nothing > 0) os << "    not judged     " << nothing << " with a check that judged nothing (or no usable sample)\n";
    if (!violators.empty()) {
      os << "    failed         ";
      for (size_t i = 0; i < violators.size() && i < 20; ++i) os << (i ? " " : "") << violators[i];
      os << (violators.size() > 20 ? " ..." : "") << "\n";
      os << "                   " << OneLine(DetailsHint(path, reader.has_trajectories())) << "\n";
    }
  }
  os << "  over the successful runs:\n";
  PrintQuantiles(os, "convergence time ", conv, " s");
  PrintQuantiles(os, "final |x - x_d|  ", position, " px");
  for (size_t i = 0; i < figure_names.size(); ++i) {
    const std::string label = figure_names[i] + std::string(figure_names[i].size() < 24 ? 24 - figure_names[i].size() : 1, ' ');
    PrintQuantiles(os, label.c_str(), figures[i], "");
  }
  os << "  over all runs:\n";
  PrintQuantiles(os, "wall time / run  ", wall, " s");
  return out;
}

}  // namespace atc::cli
