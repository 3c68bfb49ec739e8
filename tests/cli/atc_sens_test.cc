// End-to-end tests of `atc sens`: the printed and JSON results, the run file with
// /sensitivities (atc.run/4, read by atc analyze), --check-gradient's verdict (and that it catches a
// deliberate fault), and bad input (exit 2, one line, nothing written).
#include <sys/stat.h>
#include <sys/wait.h>

#include <algorithm>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "../scratch_dir.h"
#include "atc/io/hdf5_file.h"
#include "atc/io/sensitivity_file.h"

namespace {

using atc::testing::Slurp;

struct Outcome {
  int exit_code;
  std::string out, err;
};

bool Exists(const std::string& path) {
  struct stat st {};
  return stat(path.c_str(), &st) == 0;
}

class AtcSensTest : public atc::testing::ScratchDirTest {
 protected:
  Outcome Atc(const std::string& args) const {
    const std::string o = dir_ + "/stdout", e = dir_ + "/stderr";
    const int status = std::system((std::string(ATC_BINARY) + " " + args + " >'" + o + "' 2>'" + e + "' </dev/null").c_str());
    return {WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status), Slurp(o), Slurp(e)};
  }
};

const char* kShort = " --solver.t_final=0.3 --output.rate_hz=100";

TEST_F(AtcSensTest, PrintsValuesGradientsAndWritesTheJsonShape) {
  const Outcome r = Atc("sens --params controller.kp,controller.kv,initial.theta_k_hat[1] --json " + Path("s.json") + kShort);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* s : {"tracking_ise =", "final_error =", "effort =", "controller.kp", "(p/c) dc/dp", "initial.theta_k_hat[1]"})
    EXPECT_NE(r.out.find(s), std::string::npos) << s << "\n" << r.out;
  const nlohmann::json j = nlohmann::json::parse(Slurp(Path("s.json")));
  EXPECT_EQ(j["params"], nlohmann::json({"controller.kp", "controller.kv", "initial.theta_k_hat[1]"}));
  ASSERT_TRUE(j["costs"].is_object());
  for (const char* c : {"tracking_ise", "final_error", "effort"}) {
    ASSERT_TRUE(j["costs"].contains(c)) << c;
    EXPECT_TRUE(j["costs"][c]["value"].is_number()) << c;
    ASSERT_EQ(j["costs"][c]["gradient"].size(), 3u) << c;
    for (const auto& g : j["costs"][c]["gradient"]) EXPECT_TRUE(g.is_number());
  }
  EXPECT_FALSE(j["costs"].contains("det_margin"));
}

TEST_F(AtcSensTest, OutputIsARunFileWithSensitivitiesThatAnalyzeReads) {
  const Outcome r = Atc("sens -q --params controller.alpha,camera.v1 --costs tracking_ise,det_margin -o " + Path("s.h5") + kShort);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const atc::io::RunFileReader f(Path("s.h5"));
  EXPECT_EQ(f.schema_version(), 4);
  EXPECT_EQ(f.attributes().at("schema"), "atc.run/4");
  atc::io::SensitivitiesRecord rec;
  ASSERT_TRUE(atc::io::ReadSensitivities(Path("s.h5"), &rec));
  EXPECT_EQ(rec.parameters, (std::vector<std::string>{"controller.alpha", "camera.v1"}));
  EXPECT_EQ(rec.costs, (std::vector<std::string>{"tracking_ise", "det_margin"}));
  EXPECT_EQ(rec.gradients.size(), 4u);
  EXPECT_EQ(rec.samples, 31);  // output.save = full: dz/dp at the samples
  EXPECT_EQ(rec.state_size, 15);
  EXPECT_EQ(rec.state.size(), 31u * 15u * 2u);
  for (double v : rec.state) EXPECT_TRUE(std::isfinite(v));
  // dz/dp(0): the camera's v1 sets x^(0) = x(q(0)), nothing else.
  EXPECT_NE(rec.state[4 * 2 + 1], 0.0);
  EXPECT_EQ(rec.state[4 * 2 + 0], 0.0);
  const Outcome a = Atc("analyze -q " + Path("s.h5"));
  EXPECT_EQ(a.exit_code, 0) << a.err << a.out;
  // save = summary: no state sensitivities.
  ASSERT_EQ(Atc("sens -q --params controller.alpha -o " + Path("t.h5") + " --output.save=summary" + kShort).exit_code, 0);
  ASSERT_TRUE(atc::io::ReadSensitivities(Path("t.h5"), &rec));
  EXPECT_TRUE(rec.state.empty());
  // A run file of atc run has no /sensitivities.
  ASSERT_EQ(Atc(std::string("run -q -o ") + Path("run.h5") + kShort).exit_code, 0);
  EXPECT_FALSE(atc::io::ReadSensitivities(Path("run.h5"), &rec));
}

TEST_F(AtcSensTest, CheckGradientPassesAndCatchesAWrongSign) {
  const std::string args = "sens --params controller.kp,controller.lambda --costs tracking_ise,final_error --check-gradient" +
                           std::string(kShort);
  const Outcome good = Atc(args + " --json " + Path("c.json"));
  EXPECT_EQ(good.exit_code, 0) << good.out << good.err;
  EXPECT_NE(good.out.find("gradient check: pass"), std::string::npos) << good.out;
  const nlohmann::json j = nlohmann::json::parse(Slurp(Path("c.json")));
  EXPECT_EQ(j["check_gradient"]["pass"], true);
  EXPECT_EQ(j["check_gradient"]["rows"].size(), 4u);
  const Outcome bad = Atc(args + " --testing-mutation flip_dfdp");
  EXPECT_EQ(bad.exit_code, 4) << bad.out;
  EXPECT_NE(bad.out.find("DISAGREE"), std::string::npos) << bad.out;
  // Behind a 1 kHz camera, without the held frame's jump.
  const Outcome held = Atc("sens --params controller.kp,camera.v1 --costs tracking_ise --check-gradient --camera.fps=1000 "
                           "--testing-mutation skip_held_jump" + std::string(kShort));
  EXPECT_EQ(held.exit_code, 4) << held.out;
}

TEST_F(AtcSensTest, AStoppedRunExitsThreeAndIsNotDifferentiated) {
  const Outcome r = Atc("sens --params controller.kp --json " + Path("stop.json") + " --solver.qdot_max=1 --solver.t_final=1");
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.out.find("diverged"), std::string::npos) << r.out;
  const nlohmann::json j = nlohmann::json::parse(Slurp(Path("stop.json")));
  EXPECT_EQ(j["status"], "diverged");
  EXPECT_TRUE(j["costs"]["tracking_ise"]["value"].is_null());
}

struct BadSens {
  const char* name;
  std::string args;
  const char* must_mention;
};
class AtcSensBadInputTest : public AtcSensTest, public ::testing::WithParamInterface<BadSens> {};

TEST_P(AtcSensBadInputTest, ExitsTwoWithOneLineAndWritesNothing) {
  std::string expanded;
  for (char ch : GetParam().args) {
    if (ch == '@') expanded += dir_;
    else expanded += ch;
  }
  const std::string json = expanded.find("--json") == std::string::npos ? " --json " + Path("out.json") : "";
  const Outcome r = Atc(expanded + json + " -o " + Path("out.h5") + kShort);
  EXPECT_EQ(r.exit_code, 2) << r.err << r.out;
  EXPECT_NE(r.err.find(GetParam().must_mention), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_FALSE(Exists(Path("out.json")));
  EXPECT_FALSE(Exists(Path("out.h5")));
}

INSTANTIATE_TEST_SUITE_P(
    Cases, AtcSensBadInputTest,
    ::testing::Values(
        BadSens{"no_params", "sens", "--params"},
        BadSens{"not_differentiable", "sens --params controller.kd", "differentiable: controller.kp"},
        BadSens{"solver_key", "sens --params solver.rtol", "is not differentiable"},
        BadSens{"unknown_key", "sens --params controller.kpp", "is not a configuration key"},
        BadSens{"vector_without_entry", "sens --params controller.gamma_d", "controller.gamma_d[0] .. controller.gamma_d[4]"},
        BadSens{"entry_out_of_range", "sens --params camera.x0[2]", "has no such entry"},
        BadSens{"quantize", "sens --params camera.quantize", "has no meaningful gradient"},
        BadSens{"quantized_run", "sens --params controller.kp --camera.fps=100 --camera.quantize=true", "camera.quantize"},
        BadSens{"unread_estimate", "sens --params initial.x_tilde[0] --controller.type=slotine_li_known_kinematics",
                "is not read by"},
        BadSens{"duplicate", "sens --params controller.kp,controller.kp", "given twice"},
        BadSens{"empty_name", "sens --params controller.kp,,controller.kv", "an empty name"},
        BadSens{"unknown_cost", "sens --params controller.kp --costs tracking", "is not a cost"},
        BadSens{"cost_from", "sens --params controller.kp --cost-from 5", "--cost-from"},
        BadSens{"det_d0", "sens --params controller.kp --det-d0 -1", "--det-d0"},
        BadSens{"bad_number", "sens --params controller.kp --det-d0 abc", "--det-d0"},
        BadSens{"corrector", "sens --params controller.kp --corrector fast", "--corrector"},
        BadSens{"mutation", "sens --params controller.kp --controller.mutation=feedback_sign", "controller.mutation"},
        BadSens{"bad_config_value", "sens --params controller.kp --controller.kv=-1", "controller.kv"},
        BadSens{"missing_folder", "sens --params controller.kp --json @/no/such/x.json", "does not exist"},
        BadSens{"missing_config", "sens --params controller.kp --config @/nope.ini", "nope.ini"},
        BadSens{"unknown_option", "sens --params controller.kp --frobnicate", "--frobnicate"}),
    [](const auto& info) { return std::string(info.param.name); });

TEST_F(AtcSensTest, ExistingOutputsAreKeptWithoutForce) {
  { std::ofstream(Path("mine.json")) << "my data"; }
  const Outcome r = Atc("sens --params controller.kp --json " + Path("mine.json") + kShort);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_EQ(Slurp(Path("mine.json")), "my data");
  EXPECT_EQ(Atc("sens -q --force --params controller.kp --json " + Path("mine.json") + kShort).exit_code, 0);
  EXPECT_NE(Slurp(Path("mine.json")).find("\"params\""), std::string::npos);
}

}  // namespace
