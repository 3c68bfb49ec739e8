// The report writer of `atc analyze --json` (src/cli/analyze_report.h): the UTF-8 rule and
// the null rule, on reports built in memory. tests/cli/atc_analyze_report_test.cc checks real
// reports of the binary against the schema.
#include "../../src/cli/analyze_report.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

namespace {

using atc::cli::Hex;
using atc::cli::IsValidUtf8;
using atc::cli::Utf8Rendering;

TEST(AnalyzeReport, Utf8ValidityFollowsRfc3629) {
  for (const char* ok : {"", "plain.h5", "\xc3\xa9", "\xe2\x82\xac", "\xf0\x9f\x98\x80", "\xf4\x8f\xbf\xbf",
                         "\xed\x9f\xbf", "\xee\x80\x80", "ctl\x01\x7f"})
    EXPECT_TRUE(IsValidUtf8(ok)) << Hex(ok);
  for (const char* bad : {"\xff", "\xfe", "\x80", "\xc3", "\xe2\x82", "\xc0\xaf", "\xc1\xbf", "\xe0\x80\xaf",
                          "\xed\xa0\x80", "\xf0\x80\x80\xaf", "\xf4\x90\x80\x80", "\xf5\x80\x80\x80", "a\xc3(b"})
    EXPECT_FALSE(IsValidUtf8(bad)) << Hex(bad);
}

TEST(AnalyzeReport, RenderingEscapesExactlyTheInvalidBytes) {
  EXPECT_EQ(Utf8Rendering("\xff\xfe.h5"), "\\xff\\xfe.h5");
  EXPECT_EQ(Utf8Rendering("\xc3\xa9 \xe2\x82 \xed\xa0\x80"), "\xc3\xa9 \\xe2\\x82 \\xed\\xa0\\x80");
  EXPECT_EQ(Utf8Rendering("valid \\x41"), "valid \\x41");
  EXPECT_EQ(Hex(std::string("\x00\xff a", 4)), "00ff2061");
  std::mt19937 rng(16);
  for (int i = 0; i < 2000; ++i) {
    std::string s(rng() % 12, '\0');
    for (char& c : s) c = static_cast<char>(rng() % 4 ? rng() % 256 : 0x80 + rng() % 64);
    EXPECT_TRUE(IsValidUtf8(Utf8Rendering(s))) << Hex(s);
    if (IsValidUtf8(s)) {
      EXPECT_EQ(Utf8Rendering(s), s);
    }
  }
}

atc::cli::AnalysedRun MakeRun(long run, const char* status, double convergence_time) {
  atc::cli::AnalysedRun r;
  r.row.run = run;
  std::snprintf(r.row.status, sizeof(r.row.status), "%s", status);
  std::memset(r.row.message, 'm', sizeof(r.row.message));  // no NUL: the field is full
  r.row.t_end = 1.0;
  r.v.samples = 11;
  for (const std::string& name : atc::analysis::CheckNames()) {
    atc::analysis::CheckResult c;
    c.name = name;
    c.judged = 11;
    c.worst = name == "rate" ? NAN : 1e-12;
    r.v.checks.push_back(c);
  }
  r.v.stats.convergence_time = convergence_time;
  return r;
}

TEST(AnalyzeReport, NonFiniteNumbersAreNullAndRawTextIsKept) {
  atc::cli::ReportTotals totals;
  totals.file = "dir/\xff\xfe.h5";
  totals.quantiles.push_back({"final_e_x", "final_e_x", "", NAN, INFINITY, -INFINITY});
  const std::vector<atc::cli::AnalysedRun> runs = {MakeRun(0, "ok", INFINITY), MakeRun(3, "diverged\xc3", 0.5)};
  const nlohmann::json j = nlohmann::json::parse(atc::cli::AnalyzeReportJson(totals, runs));
  EXPECT_EQ(j["report_schema"], "atc.analyze-report/2");
  EXPECT_EQ(j["file"], "dir/\\xff\\xfe.h5");
  EXPECT_EQ(j["file_hex"], Hex(totals.file));
  EXPECT_TRUE(j["quantiles"]["final_e_x"]["median"].is_null());
  EXPECT_TRUE(j["quantiles"]["final_e_x"]["p95"].is_null());
  EXPECT_TRUE(j["quantiles"]["final_e_x"]["max"].is_null());
  EXPECT_TRUE(j["runs"][0]["stats"]["convergence_time"].is_null());
  EXPECT_EQ(j["runs"][1]["stats"]["convergence_time"], 0.5);
  EXPECT_TRUE(j["runs"][0]["checks"]["rate"]["worst"].is_null());
  EXPECT_EQ(j["runs"][0]["checks"]["identity"]["worst"], 1e-12);
  EXPECT_FALSE(j["runs"][0].contains("status_hex"));
  EXPECT_EQ(j["runs"][1]["status"], "diverged\\xc3");
  EXPECT_EQ(j["runs"][1]["status_hex"], Hex("diverged\xc3"));
  EXPECT_EQ(j["runs"][0]["message"], std::string(200, 'm'));
  EXPECT_EQ(j["runs"][0]["samples"], 11);
  EXPECT_EQ(j["runs_passed"], 2);
  EXPECT_EQ(j["failing_runs"], nlohmann::json::array());
  EXPECT_EQ(j["runs"][0]["verdict"], "pass");
  EXPECT_EQ(j["runs"][0]["checks"]["rate"]["judged"], 11);
  EXPECT_TRUE(j["runs"][0]["checks"]["rate"]["ratio"].is_null());
}

/// The verdicts in the report: a check that judged nothing makes a run not judged (never pass);
/// outside the theory a failed theorem check is "exceeded" and counted in checks_exceeded, not
/// in check_failures; a failed check that counts fails the run.
TEST(AnalyzeReport, VerdictsSayWhatWasJudged) {
  atc::cli::ReportTotals totals;
  totals.file = "f.h5";
  std::vector<atc::cli::AnalysedRun> runs = {MakeRun(0, "ok", 1.0), MakeRun(1, "ok", 1.0), MakeRun(2, "ok", 1.0),
                                             MakeRun(3, "ok", 1.0)};
  runs[1].v.checks[4].judged = 0;  // balance: every window across events
  runs[2].v.outside_theory = true;
  for (atc::analysis::CheckResult& c : runs[2].v.checks)
    if (c.name == "rate") c.pass = false, c.theorem = true;
  for (atc::analysis::CheckResult& c : runs[3].v.checks)
    if (c.name == "derivative") c.pass = false;
  const nlohmann::json j = nlohmann::json::parse(atc::cli::AnalyzeReportJson(totals, runs));
  EXPECT_EQ(j["runs"][0]["verdict"], "pass");
  EXPECT_EQ(j["runs"][1]["verdict"], "not_judged");
  EXPECT_EQ(j["runs"][1]["checks"]["balance"]["status"], "not_judged");
  EXPECT_FALSE(j["runs"][1]["pass"]);
  EXPECT_NE(j["runs"][1]["verdict_reason"].get<std::string>().find("balance judged nothing"), std::string::npos);
  EXPECT_EQ(j["runs"][2]["verdict"], "not_judged");
  EXPECT_EQ(j["runs"][2]["checks"]["rate"]["status"], "exceeded");
  EXPECT_EQ(j["runs"][3]["verdict"], "fail");
  EXPECT_EQ(j["runs_passed"], 1);
  EXPECT_EQ(j["runs_not_judged"], 2);
  EXPECT_EQ(j["runs_failed"], 1);
  EXPECT_EQ(j["failing_runs"], nlohmann::json::array({3}));
  EXPECT_EQ(j["not_judged_runs"], nlohmann::json::array({1, 2}));
  EXPECT_EQ(j["check_failures"], nlohmann::json({{"derivative", 1}}));  // not rate: reported only
  EXPECT_EQ(j["checks_exceeded"], nlohmann::json({{"rate", 1}}));
}

}  // namespace
