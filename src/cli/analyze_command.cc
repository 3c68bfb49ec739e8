// `atc analyze`: the Lyapunov checks run by run from a stored file (analysis/verification.h), the
// audit of the worst runs (analysis/audit.h), the reports (text on stdout, JSON: analyze_report.h).
// In four steps: the selection (the file, its configuration, the runs asked for), the
// verification (threads), the audit, and the two reports.
#include "cli_support.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <sstream>
#include <system_error>
#include <thread>
#include <utility>
#include <vector>

#include "atc/analysis/audit.h"
#include "atc/analysis/verification.h"
#include "atc/experiment/config.h"
#include "atc/experiment/memory.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"
#include "atc/experiment/sweep.h"
#include "atc/io/hdf5_file.h"
#include "atc/io/output_file.h"
#include "atc/experiment/parallel.h"
#include "analyze_report.h"
#include "law_support.h"

namespace atc::cli {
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

// ---- The selection: what was asked, and the file it asks about.

struct Selection {
  Args args;
  std::unique_ptr<io::RunFileReader> in;
  experiment::Config base;      ///< the file's /config, validated
  std::vector<size_t> slots;    ///< the runs to analyse (indices into in->runs())
  int threads = std::max(1u, std::thread::hardware_concurrency());
  long audit = 0;
  FailOn fail_on = FailOn::kFailed;
  const std::string& file() const { return args.positional.front(); }
  /// A run's own configuration (its draws applied to the file's base).
  experiment::Config RunConfig(size_t slot) const {
    return experiment::StoredRunConfig(base, in->meta().draw_names, in->draws(slot), static_cast<long>(in->runs()[slot].run));
  }
};

/// Opens the file and checks that it can be analysed: runs with trajectories, a /config that
/// validates, draw names and a layout that agree with it.
void OpenFile(Selection* s) {
  const std::string& f = s->file();
  const bool allow = s->args.has("allow-law-mismatch");
  s->in = std::make_unique<io::RunFileReader>(f, true, [&](const io::FileMeta& meta) { LoadLawOfFile(meta, f, allow); });
  if (s->in->run_count() == 0) throw io::FileError("'" + f + "' holds no runs: nothing to analyse");
  if (!s->in->has_trajectories())
    throw io::FileError("'" + f + "' holds no trajectories (save = summary): atc analyze needs a file written with save = full"
                        " (replay one run with atc run --from " + f + " --run K -o RUN_K.h5)");
  try {
    experiment::ApplyIni(s->base, s->in->meta().config, f + ":/config");
    experiment::Validate(s->base);
  } catch (const experiment::ConfigError& e) {
    throw io::FileError(f + ": the stored configuration is not valid: " + e.what());
  }
  if (s->in->meta().draw_names != experiment::DrawNames(s->base))
    throw io::FileError("'" + f + "': /sweep/draw_names do not match the stored [sweep] section");
  io::CheckFileMatchesModel(*s->in, *experiment::MakeModel(s->base), true);  // an earlier release's figures: the first ones
}

/// The runs of --runs (all by default); every listed run must be in the file.
void SelectRuns(Selection* s) {
  std::vector<std::pair<long, long>> wanted;
  if (s->args.has("runs")) wanted = ParseRunList(s->args.str("runs"));
  auto listed = [&](long r) {
    for (const auto& [lo, hi] : wanted)
      if (lo <= r && r <= hi) return true;
    return false;
  };
  std::set<long> present;
  const std::vector<io::RunRow>& rows = s->in->runs();
  for (size_t k = 0; k < rows.size(); ++k) {
    present.insert(rows[k].run);
    if (wanted.empty() || listed(rows[k].run)) s->slots.push_back(k);
  }
  // A range is walked only while its runs are present, so this takes at most as many steps per
  // range as the file has runs.
  for (const auto& [lo, hi] : wanted)
    for (long r = lo; r <= hi; ++r)
      if (!present.count(r))
        throw UsageError("--runs: run " + std::to_string(r) + " is not in '" + s->file() + "' (it holds " +
                         std::to_string(present.size()) + " runs)");
}

/// Parses the command line into s; kContinue, or the exit code (help, bad input).
int Select(const std::vector<std::string>& words, Selection* s) {
  const po::options_description opts = CommandOptions("analyze");
  return GuardBadInput([&] {
    Args& a = s->args;
    a = Parse(words, opts, true, false, "analyze");
    if (a.has("help")) {
      std::cout << "usage: atc analyze FILE.h5 [--json OUT.json] [--runs LIST] [--audit K] [--threads T]\n"
                   "  recomputes V, V' and the checks of include/atc/analysis/verification.h from the stored\n"
                   "  states and configuration; exit 0 if every analysed run passes, 4 if one fails a check,\n"
                   "  5 if none fails but one is not judged (outside the theory, or a check judged nothing)\n\n"
                << opts;
      return kExitOk;
    }
    if (a.positional.size() != 1) throw UsageError("usage: atc analyze FILE.h5 [options] (one file)");
    s->fail_on = ParseFailOn(a);
    if (a.has("threads")) s->threads = ParseCount<int>("threads", a.str("threads"), 1, kMaxThreads);
    if (a.has("audit")) s->audit = ParseCount<long>("audit", a.str("audit"), 1, kMaxRuns);
    if (a.has("json") && a.str("json") != "-") {  // `--json -`: stdout
      io::CheckOutputPath(a.str("json"), a.has("force"), "--json");
      io::RefuseInputAsOutput(a.str("json"), a.positional, "--json");
    }
    OpenFile(s);
    SelectRuns(s);
    // Each thread verifies one run at a time; the rows are read whole; an audit re-simulates.
    const double verifying = std::min<double>(s->threads, s->slots.size()) * experiment::RunBytes(s->base, true);
    experiment::RequireWithinBudget(
        verifying + s->in->run_count() * experiment::kBytesPerRunRow +
            (s->audit > 0 ? experiment::RunBytes(s->base, true, true) : 0),
        "analyzing '" + s->file() + "'",
        std::to_string(s->slots.size()) + " runs of " + SamplesText(s->base) + ", " + std::to_string(s->threads) +
            " thread(s)" + (s->audit > 0 ? ", an audit" : ""));
    return kContinue;
  });
}

// ---- The verification.

/// Verifies the selected runs on s.threads threads into results (in selection order); kContinue,
/// or the exit code of a failure (a file that cannot be read: 2; a thread that cannot start: 1).
/// (experiment::ParallelFor, the pool atc sweep uses too.)
int VerifySelected(const Selection& s, std::vector<AnalysedRun>* results, long* samples_out) {
  results->assign(s.slots.size(), AnalysedRun{});
  std::mutex read_lock;  // HDF5 is not thread safe: one reader at a time
  std::atomic<long> samples{0};
  std::vector<experiment::SampleLog> logs(static_cast<size_t>(std::max(1, s.threads)));  // one per worker
  try {
    experiment::ParallelFor(s.slots.size(), s.threads, [&](size_t i, int worker) {
      experiment::SampleLog& log = logs[static_cast<size_t>(worker)];
      {
        std::lock_guard<std::mutex> lock(read_lock);
        s.in->ReadSamples(s.slots[i], &log);
      }
      AnalysedRun& r = (*results)[i];
      r.row = s.in->runs()[s.slots[i]];
      const experiment::Config c = s.RunConfig(s.slots[i]);
      r.v = analysis::VerifyRun(c, *experiment::MakeModel(c), s.in->time(), log);
      analysis::JudgeCompleteness(analysis::ImpliedSamples(s.in->time(), std::string(r.row.status) == "ok", r.row.t_end),
                                  &r.v);
      samples += r.v.samples;
      return true;
    });
  } catch (const experiment::ThreadStartError& e) {  // a process limit: stop, and say so (no std::terminate)
    *samples_out = samples.load();
    std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
    return kExitError;
  } catch (const std::exception& e) {
    *samples_out = samples.load();
    std::cerr << "atc: error: " << OneLine(s.file() + ": " + e.what()) << "\n";
    return kExitBadInput;
  }
  *samples_out = samples.load();
  return kContinue;
}

/// The audit: the K runs whose V rose most, or K runs spread over the file if V never rose.
void Audit(const Selection& s, std::vector<AnalysedRun>* results) {
  std::vector<AnalysedRun>& r = *results;
  std::vector<size_t> order(r.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t x, size_t y) { return r[x].v.max_V_increase_rel > r[y].v.max_V_increase_rel; });
  const bool rises = !r.empty() && r[order[0]].v.max_V_increase_rel > 0.0;
  std::vector<size_t> pick;
  for (size_t i = 0; i < order.size() && static_cast<long>(pick.size()) < s.audit; ++i)
    if (!rises || r[order[i]].v.max_V_increase_rel > 0.0 || r[order[i]].v.failed()) pick.push_back(order[i]);
  if (!rises) {
    pick.clear();
    const size_t k = std::min<size_t>(s.audit, r.size());
    for (size_t i = 0; i < k; ++i) pick.push_back(i * r.size() / k);
  }
  for (size_t i : pick) {
    // Re-simulated only as Validate accepts it: a crafted /sweep/draws value (a 1 GHz camera,
    // say) is refused as a crafted /config is (exit 2), not allocated and run.
    const experiment::Config c = s.RunConfig(s.slots[i]);
    try {
      experiment::Validate(c);
    } catch (const experiment::ConfigError& e) {
      if (std::string(r[i].row.status) == experiment::status::kInvalidConfig) {
        r[i].audit = "not audited (its configuration was refused when it ran)";
        continue;
      }
      throw experiment::ConfigError(s.file() + ", run " + std::to_string(r[i].row.run) +
                                    ": the stored configuration is not valid: " + e.what());
    }
    analysis::AuditResult au = analysis::AuditRun(c, r[i].v);
    r[i].audit = std::move(au.verdict);
    r[i].audit_checks = std::move(au.checks);
  }
}

// ---- The reports.

/// The verdicts, the counts by check and the quantiles over the runs, into totals (whose
/// figure_names are set): what both reports print.
void Tally(const std::vector<AnalysedRun>& results, ReportTotals* t) {
  std::vector<double> identity, rise, conv, position;
  std::vector<std::vector<double>> figures(t->figure_names.size());
  for (const AnalysedRun& r : results) {
    const analysis::Outcome o = r.v.outcome();
    ++(o == analysis::Outcome::kPass ? t->passed : o == analysis::Outcome::kFail ? t->failed : t->not_judged);
    for (const analysis::CheckResult& c : r.v.checks)
      if (!c.pass) ++(r.v.counts(c) ? t->check_failures : t->checks_exceeded)[c.name];
    identity.push_back(r.v.worst_identity_rel);
    rise.push_back(r.v.max_V_increase_rel);
    if (r.v.max_V_increase_rel > t->worst_rise) {
      t->worst_rise = r.v.max_V_increase_rel;
      t->worst_rise_run = r.row.run;
    }
    if (std::string(r.row.status) != "ok") continue;
    conv.push_back(r.v.stats.convergence_time);
    position.push_back(r.v.stats.final_position_error);
    for (size_t i = 0; i < figures.size() && i < r.v.stats.figures.size(); ++i) figures[i].push_back(r.v.stats.figures[i]);
  }
  auto add = [&](const std::string& name, const std::string& label, const std::string& unit, const std::vector<double>& v) {
    t->quantiles.push_back({name, label, unit, Quantile(v, 0.5), Quantile(v, 0.95),
                            v.empty() ? NAN : *std::max_element(v.begin(), v.end())});
  };
  add("identity_residual", "identity residual", " (relative)", identity);
  add("max_V_increase_rel", "V increase / V(0)", "", rise);
  add("convergence_time", "convergence time", " s", conv);
  add("final_position_error", "final |x - x_d|", " px", position);
  for (size_t i = 0; i < t->figure_names.size(); ++i) add(t->figure_names[i], t->figure_names[i], "", figures[i]);
}

/// "identity   pass  worst ... (what); judged 10001 samples ..." for one check of run r.
void PrintCheck(std::ostream& os, const analysis::RunVerification& v, const analysis::CheckResult& c) {
  const char* unit = c.id == analysis::Check::kMonotone                                        ? "sample pairs"
                     : c.id == analysis::Check::kBalance || c.id == analysis::Check::kDerivative ? "windows"
                     : c.id == analysis::Check::kComplete                                       ? "runs"
                                                                                                : "samples";
  const std::string status = c.pass ? (c.judged_nothing() ? "not judged" : "pass") : v.counts(c) ? "FAIL" : "exceeded (reported)";
  const bool ratio_is_worst = c.id == analysis::Check::kBalance || c.id == analysis::Check::kDerivative ||
                              c.id == analysis::Check::kHeld;
  os << "    " << c.name << std::string(11 - std::min<size_t>(10, c.name.size()), ' ') << status << "  worst "
     << Fmt("%.3g", c.worst) << " at t = " << Fmt("%.4g", c.t_worst) << "  (" << c.worst_what << ")"
     << (std::isfinite(c.ratio) && !ratio_is_worst ? ", " + Fmt("%.3g", c.ratio) + " of the tolerance" : "")
     << "; judged " << c.judged << " " << unit
     << (c.violations ? ", " + std::to_string(c.violations) + " violations" : "")
     << (c.unresolved ? ", " + std::to_string(c.unresolved) + " unresolved windows skipped" : "")
     << (c.reintegrated ? ", " + std::to_string(c.reintegrated) + " confirmed by re-integration" : "")
     << (c.across_events ? ", " + std::to_string(c.across_events) + " across events skipped" : "")
     << (c.between_samples ? ", " + std::to_string(c.between_samples) + " events between samples not judged" : "")
     << "\n";
}

/// One run's verdict line and, when listed in full or not a pass, its checks.
void PrintRun(std::ostream& os, const ReportTotals& totals, const AnalysedRun& r, bool list_all) {
  const analysis::Outcome o = r.v.outcome();
  os << "  run " << r.row.run << " [" << OneLine(r.row.status)
     << (std::string(r.row.status) == "ok" ? "" : ", t_end " + Fmt("%.4g", r.row.t_end)) << "]: "
     << (o == analysis::Outcome::kPass ? "pass" : o == analysis::Outcome::kFail ? "FAIL" : "not judged");
  if (o == analysis::Outcome::kNotJudged) os << " (" << r.v.not_judged_reason() << ")";
  os << "\n";
  if (r.v.outside_theory) {
    const std::string robust = RobustnessText(totals.figure_names, r.v.stats.figures);
    if (!robust.empty()) os << "    in its place: " << robust << "\n";
  }
  for (const analysis::CheckResult& c : r.v.checks)
    if (list_all || !c.pass || c.judged_nothing()) PrintCheck(os, r.v, c);
  if (!r.audit.empty()) {
    os << "    audit: " << r.audit << "\n";
    for (const auto& [name, verdict] : r.audit_checks) os << "      " << name << ": " << verdict << "\n";
  }
}

void PrintText(std::ostream& os, const Selection& s, const ReportTotals& t, const std::vector<AnalysedRun>& results) {
  os << "atc analyze: " << experiment::ShowValue(s.file(), 4096) << "  (" << results.size() << " runs, " << t.samples << " samples, "
     << Fmt("%.3g", t.seconds) << " s, " << Fmt("%.3g", t.samples / std::max(t.seconds, 1e-9)) << " samples/s)\n";
  const bool quiet = s.args.has("quiet");
  const bool list_all = results.size() <= 10 && !quiet;
  for (const AnalysedRun& r : results) {
    const bool pass = r.v.pass();
    if ((!list_all && pass && r.audit.empty()) || (quiet && pass)) continue;
    PrintRun(os, t, r, list_all);
  }
  os << "  verdicts: " << t.passed << " passed, " << t.not_judged << " not judged, " << t.failed << " failed (of "
     << results.size() << " runs; pass: every check judged something and held, within the theory)\n";
  for (const auto& [name, n] : t.check_failures) os << "  failed " << name << ": " << n << " runs\n";
  for (const auto& [name, n] : t.checks_exceeded)
    os << "  exceeded " << name << " (outside the theory: reported, not failed): " << n << " runs\n";
  for (const QuantileRow& q : t.quantiles) {
    if (q.name == "convergence_time") os << "  over the runs that finished ok:\n";
    const std::string label = q.label + std::string(q.label.size() < 24 ? 24 - q.label.size() : 1, ' ');
    os << "  " << label << "median " << Fmt("%.3g", q.median) << "  p95 " << Fmt("%.3g", q.p95) << "  max "
       << Fmt("%.3g", q.max) << q.unit << "\n";
    if (q.name == "max_V_increase_rel")
      os << "  largest V increase between samples: " << Fmt("%.3g", t.worst_rise) << " of V(0)"
         << (t.worst_rise_run >= 0 ? " (run " + std::to_string(t.worst_rise_run) + ")" : "") << "\n";
  }
}

/// Writes the JSON report (analyze_report.h) if --json was given; kContinue, or exit 1.
int WriteJson(const Selection& s, const ReportTotals& totals, const std::vector<AnalysedRun>& results) {
  if (!s.args.has("json")) return kContinue;
  const std::string path = s.args.str("json");
  if (path == "-") {  // the report on stdout (the text report went to stderr); a lost stdout is main()'s exit 1
    std::cout << AnalyzeReportJson(totals, results) << std::flush;
    return kContinue;
  }
  try {
    io::PendingOutput out(path, s.args.has("force"));
    // Created here (O_EXCL): an entry at that name, a link to a file of the user's included,
    // is never written through.
    ::close(out.CreateExclusive());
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
  return kContinue;
}

}  // namespace

int AnalyzeCommand(const std::vector<std::string>& words, const std::string& command_line) {
  (void)command_line;
  Selection s;
  const int input = Select(words, &s);
  if (input != kContinue) return input;

  const auto start = std::chrono::steady_clock::now();
  std::vector<AnalysedRun> results;
  long samples = 0;
  const int verified = VerifySelected(s, &results, &samples);
  if (verified != kContinue) return verified;
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (s.audit > 0) {
    try {
      Audit(s, &results);
    } catch (const experiment::ConfigError& e) {  // a crafted /sweep/draws value: bad input, as a crafted /config
      std::cerr << "atc: error: " << OneLine(e.what()) << "\n";
      return kExitBadInput;
    }
  }

  ReportTotals totals;
  totals.file = s.file();
  totals.samples = samples;
  totals.seconds = seconds;
  totals.file_schema = s.in->schema_version() == 1   ? io::kSchemaV1
                       : s.in->schema_version() == 2 ? io::kSchemaV2
                       : s.in->schema_version() == 3 ? io::kSchemaV3
                                                     : io::kSchema;
  totals.controller = s.in->meta().controller;
  totals.figure_names = s.in->meta().figure_names;
  Tally(results, &totals);
  // With `--json -` stdout holds the JSON report alone, and the text report goes to stderr.
  PrintText(s.args.str("json") == "-" ? std::cerr : std::cout, s, totals, results);
  const int json = WriteJson(s, totals, results);
  if (json != kContinue) return json;
  return ApplyFailOn(totals.failed > 0 ? kExitCheckFailed : totals.not_judged > 0 ? kExitNotJudged : kExitOk, s.fail_on);
}

}  // namespace atc::cli
