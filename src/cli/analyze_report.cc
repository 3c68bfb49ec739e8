#include "analyze_report.h"

#include "atc/experiment/run_result.h"

#include <cmath>
#include <cstring>
#include <map>

#include <nlohmann/json.hpp>

namespace atc::cli {
namespace {

using Json = nlohmann::ordered_json;  // fields in the order written here, checks in report order

/// Length of the valid UTF-8 sequence that starts at s[i], or 0 if none does (RFC 3629 table 3-7).
size_t SequenceLength(const std::string& s, size_t i) {
  const auto byte = [&](size_t k) { return static_cast<unsigned char>(s[k]); };
  const unsigned char c = byte(i);
  if (c < 0x80) return 1;
  size_t n = 0;
  unsigned char lo = 0x80, hi = 0xbf;  // range of the second byte
  if (c >= 0xc2 && c <= 0xdf) n = 2;
  else if (c == 0xe0) n = 3, lo = 0xa0;                 // no overlong 3-byte forms
  else if ((c >= 0xe1 && c <= 0xec) || c == 0xee || c == 0xef) n = 3;
  else if (c == 0xed) n = 3, hi = 0x9f;                 // no surrogates
  else if (c == 0xf0) n = 4, lo = 0x90;                 // no overlong 4-byte forms
  else if (c >= 0xf1 && c <= 0xf3) n = 4;
  else if (c == 0xf4) n = 4, hi = 0x8f;                 // at most U+10FFFF
  else return 0;
  if (i + n > s.size() || byte(i + 1) < lo || byte(i + 1) > hi) return 0;
  for (size_t k = 2; k < n; ++k)
    if (byte(i + k) < 0x80 || byte(i + k) > 0xbf) return 0;
  return n;
}

/// A number, or null if it is not finite.
Json Number(double v) { return std::isfinite(v) ? Json(v) : Json(nullptr); }

/// Puts text under key, and its raw bytes under key_hex if it is not valid UTF-8.
void PutText(Json& obj, const std::string& key, const std::string& raw) {
  if (IsValidUtf8(raw)) {
    obj[key] = raw;
  } else {
    obj[key] = Utf8Rendering(raw);
    obj[key + "_hex"] = Hex(raw);
  }
}

/// An object key: atc's own names, ASCII; rendered like any text should one ever not be UTF-8.
std::string Key(const std::string& raw) { return IsValidUtf8(raw) ? raw : Utf8Rendering(raw); }

/// A fixed-size char field of /runs, up to its first NUL (the field need not hold one).
template <size_t N>
std::string Field(const char (&f)[N]) {
  return std::string(f, strnlen(f, N));
}

Json RunJson(const AnalysedRun& a, const std::vector<std::string>& figure_names) {
  Json run;
  run["run"] = a.row.run;
  PutText(run, "status", Field(a.row.status));
  PutText(run, "message", Field(a.row.message));
  run["t_end"] = Number(a.row.t_end);
  run["samples"] = a.v.samples;
  const analysis::Outcome outcome = a.v.outcome();
  run["verdict"] = analysis::OutcomeName(outcome);
  if (outcome == analysis::Outcome::kNotJudged) PutText(run, "verdict_reason", a.v.not_judged_reason());
  run["pass"] = outcome == analysis::Outcome::kPass;
  Json checks = Json::object();
  for (const analysis::CheckResult& c : a.v.checks) {
    Json check;
    check["pass"] = c.pass;
    check["status"] = !c.pass ? (a.v.counts(c) ? "fail" : "exceeded") : c.judged_nothing() ? "not_judged" : "pass";
    check["judged"] = c.judged;
    check["violations"] = c.violations;
    check["unresolved"] = c.unresolved;
    check["reintegrated"] = c.reintegrated;
    if (c.across_events > 0) check["across_events"] = c.across_events;
    if (c.between_samples > 0) check["between_samples"] = c.between_samples;
    if (!a.v.counts(c)) check["reported_only"] = true;  // outside the theory: not failed
    check["worst"] = Number(c.worst);
    check["t_worst"] = Number(c.t_worst);
    check["ratio"] = Number(c.ratio);
    PutText(check, "measures", c.worst_what);
    checks[Key(c.name)] = check;
  }
  run["checks"] = checks;
  run["max_V_increase_rel"] = Number(a.v.max_V_increase_rel);
  const experiment::RunSummary& s = a.v.stats;
  run["stats"] = Json{{"convergence_time", Number(s.convergence_time)},
                      {"final_position_error", Number(s.final_position_error)},
                      {"control_effort", Number(s.control_effort)},
                      {"peak_tau", Number(s.peak_tau)},
                      {"V0", Number(s.V0)},
                      {"V_end", Number(s.V_end)},
                      {"max_V_rate", Number(a.v.max_V_rate)}};
  Json figures = Json::object();
  for (size_t i = 0; i < figure_names.size() && i < s.figures.size(); ++i) figures[Key(figure_names[i])] = Number(s.figures[i]);
  run["figures"] = figures;
  // The loop with effects (closed_loop/effects.h): whether the theorem applies, and the
  // robustness figures (experiment::RobustnessFigureNames) by name.
  run["theory"] = a.v.outside_theory ? "outside" : "within";
  Json robustness = Json::object();
  for (const std::string& name : experiment::RobustnessFigureNames())
    for (size_t i = 0; i < figure_names.size() && i < s.figures.size(); ++i)
      if (figure_names[i] == name) robustness[name] = Number(s.figures[i]);
  if (!robustness.empty()) run["robustness"] = robustness;
  if (!a.audit.empty()) {
    Json audit;
    audit["verdict"] = a.audit;
    Json verdicts = Json::object();
    for (const auto& [name, verdict] : a.audit_checks) verdicts[Key(name)] = verdict;
    audit["checks"] = verdicts;
    run["audit"] = audit;
  }
  return run;
}

}  // namespace

bool IsValidUtf8(const std::string& s) {
  for (size_t i = 0; i < s.size();) {
    const size_t n = SequenceLength(s, i);
    if (n == 0) return false;
    i += n;
  }
  return true;
}

std::string Utf8Rendering(const std::string& s) {
  static const char* const kDigits = "0123456789abcdef";
  std::string out;
  for (size_t i = 0; i < s.size();) {
    const size_t n = SequenceLength(s, i);
    if (n > 0) {
      out.append(s, i, n);
      i += n;
    } else {
      const auto b = static_cast<unsigned char>(s[i++]);
      out += "\\x";
      out += kDigits[b >> 4];
      out += kDigits[b & 15];
    }
  }
  return out;
}

std::string Hex(const std::string& s) {
  static const char* const kDigits = "0123456789abcdef";
  std::string out;
  out.reserve(2 * s.size());
  for (char ch : s) {
    const auto b = static_cast<unsigned char>(ch);
    out += kDigits[b >> 4];
    out += kDigits[b & 15];
  }
  return out;
}

std::string AnalysedRunJson(const AnalysedRun& run, const std::vector<std::string>& figure_names) {
  return RunJson(run, figure_names).dump(-1, ' ', false, Json::error_handler_t::strict);
}

std::string AnalyzeReportJson(const ReportTotals& totals, const std::vector<AnalysedRun>& runs) {
  Json j;
  j["report_schema"] = kReportSchema;
  j["report_schema_version"] = kReportSchemaVersion;
  PutText(j, "file", totals.file);
  j["schema"] = totals.file_schema;  // the analysed file's schema
  PutText(j, "controller", totals.controller);
  j["runs_analysed"] = runs.size();
  j["samples"] = totals.samples;
  j["seconds"] = Number(totals.seconds);
  Json failing = Json::array(), not_judged = Json::array();
  for (const AnalysedRun& r : runs) {
    const analysis::Outcome o = r.v.outcome();
    if (o == analysis::Outcome::kFail) failing.push_back(r.row.run);
    if (o == analysis::Outcome::kNotJudged) not_judged.push_back(r.row.run);
  }
  j["runs_passed"] = runs.size() - failing.size() - not_judged.size();
  j["runs_not_judged"] = not_judged.size();
  j["runs_failed"] = failing.size();
  j["failing_runs"] = failing;
  j["not_judged_runs"] = not_judged;
  // check -> runs, sorted by name: the checks that count (a failure fails the run), and the
  // theorem's checks of runs outside the theory, which are reported only.
  std::map<std::string, long> check_failures, checks_exceeded;
  for (const AnalysedRun& r : runs)
    for (const analysis::CheckResult& c : r.v.checks)
      if (!c.pass) ++(r.v.counts(c) ? check_failures : checks_exceeded)[Key(c.name)];
  j["check_failures"] = Json::object();
  for (const auto& [name, n] : check_failures) j["check_failures"][name] = n;
  j["checks_exceeded"] = Json::object();
  for (const auto& [name, n] : checks_exceeded) j["checks_exceeded"][name] = n;
  Json quantiles = Json::object();
  for (const QuantileRow& q : totals.quantiles)
    quantiles[Key(q.name)] = Json{{"median", Number(q.median)}, {"p95", Number(q.p95)}, {"max", Number(q.max)}};
  j["quantiles"] = quantiles;
  Json list = Json::array();
  for (const AnalysedRun& r : runs) list.push_back(RunJson(r, totals.figure_names));
  j["runs"] = list;
  // strict: a string that is not UTF-8 here is a bug of this file, not something to write.
  return j.dump(2, ' ', false, Json::error_handler_t::strict) + "\n";
}

}  // namespace atc::cli
