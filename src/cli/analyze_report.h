#pragma once
/// @file
/// Layer 9 (cli): the JSON report of `atc analyze --json`, schema `atc.analyze-report/2`
/// (docs/analyze-report.schema.json, which documents version 1 too). This file builds the
/// report's text and the totals both reports print (Tally); the command writes them.
///
/// Two rules make it readable by any JSON parser:
/// - Text. Every string is valid UTF-8. A string that is not (a file name, or a status or message
///   stored in /runs) is written with each byte that is not part of a valid UTF-8 sequence as the
///   four characters `\xHH`, and a sibling field `<name>_hex` holds the raw bytes in lowercase hex.
///   The sibling is present only then, so the raw value is `<name>_hex` if present, else `<name>`.
/// - Numbers. A non-finite number (NaN, +-inf) is written as null. Integers (counts, run indices)
///   are always finite; any other number may be null.

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "atc/analysis/verification.h"
#include "atc/io/hdf5_file.h"

namespace atc::cli {

inline constexpr const char* kReportSchema = "atc.analyze-report/2";
inline constexpr int kReportSchemaVersion = 2;

/// One analysed run: its stored row, the verification, and the audit if it was audited.
struct AnalysedRun {
  io::RunRow row;
  analysis::RunVerification v;
  std::string audit;                                              ///< the audit's verdict, if audited
  std::vector<std::pair<std::string, std::string>> audit_checks;  ///< check -> noise | real
};

/// median, p95 and max of one figure over the runs (NaN if there are none).
struct QuantileRow {
  std::string name;   ///< the report's key
  std::string label;  ///< the text report's
  std::string unit;   ///< the text report's, after the numbers
  double median, p95, max;
};

/// What the report says about the whole file, besides its runs.
struct ReportTotals {
  std::string file;  ///< the analysed file as named on the command line (raw bytes)
  std::string file_schema;  ///< its schema, e.g. "atc.run/2"
  std::string controller;   ///< its controller.type
  std::vector<std::string> figure_names;  ///< the law's per-run figures (RunSummary::figures)
  long samples = 0;
  double seconds = 0.0;
  // Counted by atc analyze (analyze_command.cc Tally) for both reports:
  long passed = 0, not_judged = 0, failed = 0;  ///< runs by verdict (RunVerification::outcome)
  std::map<std::string, long> check_failures;   ///< check -> runs that failed it (checks that count only)
  std::map<std::string, long> checks_exceeded;  ///< check -> runs outside the theory that exceeded it (reported)
  double worst_rise = 0.0;                      ///< max_V_increase_rel over the runs
  long worst_rise_run = -1;
  std::vector<QuantileRow> quantiles;
};

/// The report as JSON text (UTF-8, ending in a newline).
std::string AnalyzeReportJson(const ReportTotals& totals, const std::vector<AnalysedRun>& runs);

/// One run's object of the report's `runs` list, as JSON text (the Python atc.run's verdict).
std::string AnalysedRunJson(const AnalysedRun& run, const std::vector<std::string>& figure_names);

/// True if s is valid UTF-8 (RFC 3629: no overlong forms, no surrogates, at most U+10FFFF).
bool IsValidUtf8(const std::string& s);
/// s with every byte that is not part of a valid UTF-8 sequence written as `\xHH`: valid UTF-8.
std::string Utf8Rendering(const std::string& s);
/// The bytes of s as lowercase hex, two digits each.
std::string Hex(const std::string& s);

}  // namespace atc::cli
