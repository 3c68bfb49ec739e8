// `atc analyze --json` against its schema, docs/analyze-report.schema.json: real reports of the
// built binary, validated by Debian's python3-jsonschema (tests/cli/check_analyze_report.py).
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "../scratch_dir.h"
namespace {

const std::string kAtc = ATC_BINARY;
const std::string kPython = ATC_PYTHON;
const std::string kSchema = std::string(ATC_SOURCE_DIR) + "/docs/analyze-report.schema.json";
const std::string kChecker = std::string(ATC_SOURCE_DIR) + "/tests/cli/check_analyze_report.py";

using atc::testing::Slurp;

std::string Hex(const std::string& s) {
  std::string out;
  char buf[3];
  for (unsigned char c : s) {
    std::snprintf(buf, sizeof(buf), "%02x", c);
    out += buf;
  }
  return out;
}

class AtcAnalyzeReportTest : public atc::testing::ScratchDirTest {
 protected:
  /// Runs argv (no shell: any bytes pass through) with stdout and stderr to files; the exit code.
  int Exec(const std::vector<std::string>& argv) const {
    const std::string out = Path("out"), err = Path("err");
    const pid_t pid = fork();
    if (pid == 0) {
      const int o = open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      const int e = open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      const int in = open("/dev/null", O_RDONLY);
      if (o < 0 || e < 0 || in < 0) _exit(127);
      dup2(o, 1);
      dup2(e, 2);
      dup2(in, 0);
      std::vector<char*> args;
      for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
      args.push_back(nullptr);
      execv(args[0], args.data());
      _exit(127);
    }
    int status = 0;
    if (pid < 0 || waitpid(pid, &status, 0) != pid) return -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }
  int Atc(std::vector<std::string> args) const {
    args.insert(args.begin(), kAtc);
    return Exec(args);
  }
  /// check_analyze_report.py MODE SCHEMA REPORT ARGS...: 0 when every check holds.
  int Check(const std::string& mode, const std::string& report, std::vector<std::string> args = {}) const {
    args.insert(args.begin(), {kPython, kChecker, mode, kSchema, report});
    return Exec(args);
  }
  std::string Out() const { return Slurp(Path("out")); }
  std::string Err() const { return Slurp(Path("err")); }
  /// A one-line Python expression over the report j.
  std::string Json(const std::string& report, const std::string& expr) const {
    Exec({kPython, "-c", "import json, sys\nj = json.load(open(sys.argv[1], encoding='utf-8'))\nprint(" + expr + ")",
          report});
    std::string s = Out();
    while (!s.empty() && s.back() == '\n') s.pop_back();
    return s;
  }
};

/// A report of a run of each controller type validates, and names the type and its figures.
TEST_F(AtcAnalyzeReportTest, EachControllerTypesReportValidates) {
  for (const std::string type :
       {"yih_wu_2020", "slotine_li_known_kinematics", "cheah_liu_slotine_2006", "transpose_jacobian_adaptive"}) {
    SCOPED_TRACE(type);
    const std::string f = Path(type + ".h5"), j = Path(type + ".json");
    std::vector<std::string> run = {"run", "-q", "-o", f, "--controller.type=" + type, "--trajectory.type=setpoint",
                                    "--solver.t_final=1"};
    if (type == "transpose_jacobian_adaptive") run.push_back("--controller.gamma_k=0.01");  // experiments/compare
    ASSERT_EQ(Atc(run), 0) << Err();
    ASSERT_EQ(Atc({"analyze", f, "--json", j}), 0) << Out() << Err();
    EXPECT_EQ(Check("validate", j), 0) << Out();
    EXPECT_EQ(Json(j, "j['controller'], j['schema'], len(j['runs'][0]['figures']) > 0"), type + " atc.run/4 True");
  }
}

TEST_F(AtcAnalyzeReportTest, APaperRunsReportValidates) {
  const std::string f = Path("paper.h5"), j = Path("paper.json");
  ASSERT_EQ(Atc({"run", "-q", "-o", f, "--solver.t_final=1"}), 0) << Err();
  ASSERT_EQ(Atc({"analyze", f, "--json", j}), 0) << Out() << Err();
  EXPECT_EQ(Check("validate", j, {"--raw", "file", Hex(f), "--raw", "runs.0.status", Hex("ok")}), 0) << Out();
  EXPECT_EQ(Json(j, "j['report_schema'], j['report_schema_version'], j['schema'], 'file_hex' in j"),
            "atc.analyze-report/2 2 atc.run/4 False");
  EXPECT_EQ(Json(j, "j['runs_analysed'], j['runs_passed'], j['failing_runs'], j['check_failures']"), "1 1 [] {}");
  // The checks may not fail on it: the broken copies of a real report are each rejected.
  EXPECT_EQ(Check("reject", j), 0) << Out();
}

/// A run outside the theory (a 60 Hz camera): its theorem checks are exceeded and reported, never
/// counted as failures (check_failures used to count them, so the text printed "passed every
/// check" beside "failed identity"), and its verdict is not_judged (exit 5), never pass.
TEST_F(AtcAnalyzeReportTest, AnOutsideTheTheoryRunIsNotJudgedAndItsReportValidates) {
  const std::string f = Path("camera.h5"), j = Path("camera.json");
  ASSERT_EQ(Atc({"run", "-q", "-o", f, "--config", std::string(ATC_SOURCE_DIR) + "/experiments/robustness/camera.ini",
                 "--solver.t_final=1", "--output.save=full"}),
            5)
      << Err();
  ASSERT_EQ(Atc({"analyze", f, "--json", j}), 5) << Out() << Err();
  const std::string text = Out();
  EXPECT_EQ(Check("validate", j), 0) << Out();
  EXPECT_EQ(Json(j, "j['runs'][0]['verdict'], j['runs'][0]['pass'], j['runs_passed'], j['runs_not_judged']"),
            "not_judged False 0 1");
  EXPECT_EQ(Json(j, "j['check_failures'], j['checks_exceeded'].get('identity')"), "{} 1");
  EXPECT_EQ(Json(j, "j['runs'][0]['checks']['identity']['status'], j['runs'][0]['checks']['segments']['status']"),
            "exceeded pass");
  EXPECT_EQ(Json(j, "sorted(j['runs'][0]['robustness'])[:2]"), "['V_rate_positive_fraction', 'V_rise_max_rel']");
  EXPECT_EQ(text.find("failed identity"), std::string::npos) << text;
  EXPECT_NE(text.find("exceeded identity"), std::string::npos) << text;
  EXPECT_NE(text.find("0 passed, 1 not judged, 0 failed"), std::string::npos) << text;
  EXPECT_NE(text.find("in its place: V' > 0 at"), std::string::npos) << text;
  EXPECT_EQ(Check("reject", j), 0) << Out();
}

TEST_F(AtcAnalyzeReportTest, ASweepWithFailuresAndAnAuditValidates) {
  // Gains partly outside (26), and a step budget too small for some draws: runs that fail a
  // check (rate), runs stopped by CVODE (CV_TOO_MUCH_WORK), runs that never converge (null).
  const std::string f = Path("sweep.h5"), j = Path("sweep.json");
  ASSERT_EQ(Atc({"sweep", "-q", "-o", f, "--runs", "8", "--sweep.seed=7", "--solver.t_final=1",
                 "--output.rate_hz=100", "--allow-unstable-gains", "--sweep.controller.lambda=uniform 10 60",
                 "--sweep.solver.max_steps=uniform 200 1000"}),
            4)
      << Err();
  ASSERT_EQ(Atc({"analyze", f, "--audit", "2", "--threads", "2", "--json", j}), 4) << Out() << Err();
  EXPECT_EQ(Check("validate", j), 0) << Out();
  EXPECT_EQ(Json(j, "j['runs_analysed'], len(j['failing_runs']) > 0, j['check_failures'].get('rate', 0) > 0"),
            "8 True True");
  EXPECT_EQ(Json(j, "any(r['status'] == 'CV_TOO_MUCH_WORK' and r['message'] != '' for r in j['runs'])"), "True");
  EXPECT_EQ(Json(j, "sum('audit' in r for r in j['runs']), all(r['pass'] for r in j['runs'] if 'audit' in r)"),
            "2 False");
  EXPECT_EQ(Json(j, "sum(r['status'] == 'ok' and r['pass'] for r in j['runs']) > 0"), "True");
  EXPECT_EQ(Json(j, "any(v is None for r in j['runs'] for v in r['stats'].values())"), "True")
      << "no null in the report: the null rule is not exercised";
  EXPECT_EQ(Check("reject", j), 0) << Out();

  // The manual's example (docs/verification.md) lists the failing runs of this report, one line each.
  const std::string doc = Slurp(std::string(ATC_SOURCE_DIR) + "/docs/verification.md");
  const size_t begin = doc.find("```python\nimport json, sys\n");
  ASSERT_NE(begin, std::string::npos) << "the manual's JSON example is gone";
  const size_t code = doc.find('\n', begin) + 1, end = doc.find("```", code);
  ASSERT_NE(end, std::string::npos);
  std::ofstream(Path("failing.py")) << doc.substr(code, end - code);
  ASSERT_EQ(Exec({kPython, Path("failing.py"), j}), 0) << Err();
  const std::string listed = Out();
  EXPECT_EQ(Json(j, "len(j['failing_runs'])"), std::to_string(std::count(listed.begin(), listed.end(), '\n')))
      << listed;
  EXPECT_EQ(listed.substr(0, listed.find(' ')), Json(j, "j['failing_runs'][0]")) << listed;
}

TEST_F(AtcAnalyzeReportTest, HostileNamesAndStoredTextRoundTripLosslessly) {
  const std::string plain = Path("plain.h5");
  ASSERT_EQ(Atc({"run", "-q", "-o", plain, "--solver.t_final=0.5", "--output.rate_hz=100"}), 0) << Err();
  // Not UTF-8 (\xff\xfe, a lone continuation byte, a truncated sequence, an overlong '/', a
  // surrogate), control characters, quotes, a backslash, and valid non-ASCII (é, U+1F600).
  const std::vector<std::string> names = {
      "\xff\xfe.h5",
      "ctl\x01\x1f\t\n\x7f.h5",
      "q\"uo'te\\back\\\\slash.h5",
      "mix \xc3\xa9 \xf0\x9f\x98\x80 \x80 \xe2\x82 \xc0\xaf \xed\xa0\x80 \\xff.h5",
  };
  int k = 0;
  for (const std::string& name : names) {
    const std::string f = Path(name), j = Path("report" + std::to_string(k++) + ".json");
    ASSERT_EQ(std::rename(plain.c_str(), f.c_str()), 0) << Hex(name);
    ASSERT_EQ(Atc({"analyze", f, "--json", j}), 0) << Hex(name) << " " << Err();
    EXPECT_EQ(Check("validate", j, {"--raw", "file", Hex(f)}), 0) << Hex(name) << "\n" << Out();
    ASSERT_EQ(std::rename(f.c_str(), plain.c_str()), 0);
  }
  // The first and last names are not UTF-8: file_hex is there. The others are: it is not.
  EXPECT_EQ(Json(Path("report0.json"), "j['file'].endswith('/\\\\xff\\\\xfe.h5'), 'file_hex' in j"), "True True");
  EXPECT_EQ(Json(Path("report1.json"), "'file_hex' in j"), "False");
  EXPECT_EQ(Json(Path("report2.json"), "'file_hex' in j"), "False");
  EXPECT_EQ(Json(Path("report3.json"), "'file_hex' in j"), "True");

  // Status and message stored in /runs that are not UTF-8 (doctored with h5py).
  const std::string doctored = Path("doctored.h5"), j = Path("doctored.json");
  ASSERT_EQ(Atc({"run", "-q", "-o", doctored, "--solver.t_final=0.5", "--output.rate_hz=100"}), 0) << Err();
  const std::string status = "ok\xff", message = "bad \xfe\x01\"q\"\\ \xc3";
  ASSERT_EQ(Exec({kPython, "-c",
                  "import sys, h5py\nh = h5py.File(sys.argv[1], 'r+')\nr = h['runs'][0]\n"
                  "r['status'] = bytes.fromhex(sys.argv[2])\nr['message'] = bytes.fromhex(sys.argv[3])\n"
                  "h['runs'][0] = r\nh.close()",
                  doctored, Hex(status), Hex(message)}),
            0)
      << Err();
  ASSERT_EQ(Atc({"analyze", doctored, "--json", j}), 0) << Out() << Err();
  EXPECT_EQ(Check("validate", j, {"--raw", "runs.0.status", Hex(status), "--raw", "runs.0.message", Hex(message)}), 0)
      << Out();
  EXPECT_EQ(Json(j, "j['runs'][0]['status'], j['runs'][0]['status_hex']"), "ok\\xff 6f6bff");
}

TEST_F(AtcAnalyzeReportTest, TheValidatorRejectsAReportThatIsNotUtf8) {
  // What the hand-written report of before gave for a file named "\xff.h5": the raw byte.
  const std::string j = Path("raw.json");
  ASSERT_EQ(Atc({"run", "-q", "-o", Path("a.h5"), "--solver.t_final=0.5", "--output.rate_hz=100"}), 0) << Err();
  ASSERT_EQ(Atc({"analyze", Path("a.h5"), "--json", j}), 0) << Err();
  std::string text = Slurp(j);
  const size_t at = text.find("a.h5");
  ASSERT_NE(at, std::string::npos);
  text.replace(at, 1, "\xff");
  std::FILE* out = std::fopen(j.c_str(), "wb");
  ASSERT_NE(out, nullptr);
  std::fwrite(text.data(), 1, text.size(), out);
  std::fclose(out);
  EXPECT_EQ(Check("validate", j), 1) << Out();
  EXPECT_NE(Out().find("not UTF-8 JSON"), std::string::npos) << Out();
}

}  // namespace
