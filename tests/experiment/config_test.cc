#include "atc/experiment/config.h"

#include <set>

#include <gtest/gtest.h>

namespace atc::experiment {
namespace {

std::string Experiment(const std::string& name) { return std::string(ATC_SOURCE_DIR) + "/experiments/" + name; }

/// The one-line error a configuration gives, or "" if it is accepted.
std::string ErrorOf(const std::string& ini, const std::vector<std::pair<std::string, std::string>>& kv = {}) {
  try {
    Config c;
    ApplyIni(c, ini, "test.ini");
    ApplyOverrides(c, kv);
    Validate(c);
    return "";
  } catch (const ConfigError& e) {
    return e.what();
  }
}

TEST(ConfigTest, DefaultsAreThePaperTrackingRunAndValid) {
  Config file;
  ApplyIniFile(file, Experiment("paper_tracking.ini"));
  EXPECT_EQ(ToIni(file), ToIni(Config{}));
  EXPECT_NO_THROW(Validate(file));
}

TEST(ConfigTest, PaperFilesDifferOnlyWhereTheyShould) {
  Config sp, t4;
  ApplyIniFile(sp, Experiment("paper_setpoint.ini"));
  ApplyIniFile(t4, Experiment("paper_tracking_t4_1.25.ini"));
  EXPECT_EQ(sp.trajectory.type, "setpoint");
  EXPECT_EQ(sp.trajectory.point, Eigen::Vector2d(540, 200));
  EXPECT_EQ(t4.initial.theta_d_hat(3), 1.25);
  t4.initial.theta_d_hat(3) = 0.125;
  EXPECT_EQ(ToIni(t4), ToIni(Config{}));
}

TEST(ConfigTest, ResolvedIniRoundTripsExactly) {
  Config c;
  ApplyOverrides(c, {{"initial.q", "0.1234567890123456789 -2.5"}, {"controller.gamma_d", "0.1 0.2 0.3 0.4 0.5"},
                     {"trajectory.type", "sines"}, {"trajectory.u_sines", "1 2 3, 4 5 6"},
                     {"solver.atol", "1e-9 1e-8 1e-6 1e-7 1e-5"}, {"solver.method", "adams"}});
  Config back;
  ApplyIni(back, ToIni(c), "resolved");
  EXPECT_EQ(ToIni(back), ToIni(c));
  EXPECT_EQ(back.initial.q, c.initial.q);
  EXPECT_EQ(back.trajectory.u_sines, c.trajectory.u_sines);
  EXPECT_EQ(back.solver.atol.size(), 5u);
}

TEST(ConfigTest, ScalarGammaMeansScalarTimesIdentity) {
  Config c;
  ApplyOverrides(c, {{"controller.gamma_k", "7"}});
  EXPECT_EQ(c.controller.gamma_k, Eigen::Vector4d::Constant(7.0));
}

TEST(ConfigTest, VectorsTakeSpacesOrCommas) {
  Config c;
  ApplyOverrides(c, {{"camera.x0", "1,2"}});
  EXPECT_EQ(c.camera.x0, Eigen::Vector2d(1, 2));
  ApplyOverrides(c, {{"camera.x0", " 3 , 4 "}});
  EXPECT_EQ(c.camera.x0, Eigen::Vector2d(3, 4));
}

struct BadCase {
  const char* name;
  std::string ini;
  std::vector<std::pair<std::string, std::string>> overrides;
  const char* must_mention;
};

class ConfigErrorTest : public ::testing::TestWithParam<BadCase> {};

TEST_P(ConfigErrorTest, GivesOneLineNamingTheKey) {
  const std::string err = ErrorOf(GetParam().ini, GetParam().overrides);
  EXPECT_NE(err, "") << "accepted";
  EXPECT_NE(err.find(GetParam().must_mention), std::string::npos) << err;
  EXPECT_EQ(err.find('\n'), std::string::npos) << err;
}

INSTANTIATE_TEST_SUITE_P(
    Cases, ConfigErrorTest,
    ::testing::Values(
        BadCase{"unknown_key", "[robot]\nmass = 3\n", {}, "robot.mass"},
        BadCase{"unknown_section", "[robots]\nm1 = 3\n", {}, "robots.m1"},
        BadCase{"unknown_override", "", {{"controller.kq", "1"}}, "controller.kq"},
        BadCase{"duplicated_key", "[robot]\nm1 = 1\nm1 = 2\n", {}, "robot.m1"},
        BadCase{"empty_value", "[robot]\nm1 =\n", {}, "robot.m1"},
        BadCase{"text_for_number", "[controller]\nkp = fast\n", {}, "controller.kp"},
        BadCase{"trailing_garbage", "[controller]\nkp = 1.0x\n", {}, "controller.kp"},
        BadCase{"nan", "[controller]\nkv = nan\n", {}, "controller.kv"},
        BadCase{"inf", "[solver]\nrtol = inf\n", {}, "solver.rtol"},
        BadCase{"overflow", "[solver]\nt_final = 1e999\n", {}, "solver.t_final"},
        BadCase{"wrong_vector_length", "[initial]\nq = 1 2 3\n", {}, "initial.q"},
        BadCase{"wrong_gamma_length", "[controller]\ngamma_d = 1 2\n", {}, "controller.gamma_d"},
        BadCase{"wrong_atol_length", "[solver]\natol = 1e-8 1e-8\n", {}, "solver.atol"},
        BadCase{"zero_gain", "[controller]\nkp = 0\n", {}, "controller.kp"},
        BadCase{"negative_gain", "[controller]\nlambda = -4\n", {}, "controller.lambda"},
        BadCase{"negative_gamma", "[controller]\ngamma_k = 100 100 -1 100\n", {}, "controller.gamma_k"},
        BadCase{"zero_rtol", "[solver]\nrtol = 0\n", {}, "solver.rtol"},
        BadCase{"negative_atol", "[solver]\natol = -1e-8\n", {}, "solver.atol"},
        BadCase{"zero_t_final", "[solver]\nt_final = 0\n", {}, "solver.t_final"},
        BadCase{"negative_t_final", "", {{"solver.t_final", "-1"}}, "solver.t_final"},
        BadCase{"zero_rate", "[output]\nrate_hz = 0\n", {}, "output.rate_hz"},
        BadCase{"too_many_samples", "[output]\nrate_hz = 1e9\n", {}, "output.rate_hz"},
        BadCase{"bad_method", "[solver]\nmethod = rk4\n", {}, "solver.method"},
        BadCase{"bad_trajectory", "[trajectory]\ntype = square\n", {}, "trajectory.type"},
        BadCase{"sines_not_triples", "[trajectory]\ntype = sines\nu_sines = 1 2\n", {}, "trajectory.u_sines"},
        BadCase{"non_integer_steps", "[solver]\nmax_steps = 10.5\n", {}, "solver.max_steps"},
        BadCase{"zero_mass", "[robot]\nm2 = 0\n", {}, "robot.m2"},
        BadCase{"singular_J_hat_at_start", "[initial]\ntheta_k_hat = 400 1e-9 500 1e-9\n", {},
                "initial.theta_k_hat"},
        BadCase{"arm_singular_at_start", "[initial]\nq = 0.3 0\n", {}, "initial.q"},
        BadCase{"gains_violate_26", "[controller]\nalpha = 1\n", {}, "(26)"},
        BadCase{"lambda_kv_too_large", "[controller]\nkv = 1\n", {}, "(26)"},
        BadCase{"invalid_line", "# a comment\n[robot]\nm1 3\n", {}, "test.ini:3: invalid line 'm1 3'"},
        BadCase{"invalid_line_quoting_a_placeholder", "\n%invalid_line%\n", {}, "test.ini:2: invalid line"},
        BadCase{"empty_section", "[]\nm1 = 3\n", {}, "test.ini:1: empty section name"},
        BadCase{"no_key", "[robot]\n = 3\n", {}, "test.ini:2: no key before '='"},
        BadCase{"key_before_any_section", "m1 = 3\n", {}, "'m1'"}),
    [](const auto& info) { return std::string(info.param.name); });

/// The INI grammar: '#' starts a comment anywhere, whitespace around keys, values and section
/// names is trimmed, CRLF line ends are fine, a section may end with '.', '=' splits at the first.
TEST(ConfigTest, IniGrammarCommentsWhitespaceAndLineEnds) {
  Config c;
  ApplyIni(c,
           "  # leading comment\r\n\r\n[ controller ]\r\n\tkp =  7 # gain\r\n[trajectory.]\ntype=setpoint\n"
           "[solver]\nmethod=adams",
           "grammar.ini");
  EXPECT_EQ(c.controller.kp, 7.0);
  EXPECT_EQ(c.trajectory.type, "setpoint");
  EXPECT_EQ(c.solver.method, solver::Method::kAdams);
  EXPECT_NE(ErrorOf("[solver]\nmethod = bdf=x\n").find("solver.method = 'bdf=x'"), std::string::npos);
  EXPECT_EQ(ErrorOf(""), "");
  EXPECT_EQ(ErrorOf("# only a comment"), "");
}

TEST(ConfigTest, UnstableGainsAreAllowedOnRequest) {
  EXPECT_EQ(ErrorOf("[controller]\nalpha = 1\nallow_unstable_gains = true\n"), "");
}

TEST(ConfigTest, MissingFileIsAConfigError) {
  Config c;
  try {
    ApplyIniFile(c, "/nonexistent/x.ini");
    FAIL() << "accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/x.ini"), std::string::npos);
  }
}

TEST(ConfigTest, EveryKeyHasHelpAndAUniqueName) {
  std::set<std::string> names;
  for (const KeySpec& k : ConfigKeys()) {
    EXPECT_FALSE(k.help.empty()) << k.name;
    EXPECT_TRUE(names.insert(k.name).second) << k.name;
    EXPECT_NE(k.name.find('.'), std::string::npos) << k.name;
  }
  for (const char* fixed : {"solver.method", "solver.rtol", "solver.atol", "solver.t_final", "output.rate_hz",
                            "controller.kp", "controller.kv", "controller.alpha", "controller.lambda",
                            "controller.gamma_d", "controller.gamma_k", "initial.q", "initial.qdot",
                            "initial.theta_d_hat", "initial.theta_k_hat"})
    EXPECT_EQ(names.count(fixed), 1u) << fixed;
}

}  // namespace
/// What an error message shows of a value (ShowValue): everything a reader cannot see or a C
/// string cannot carry is written out, and long values are cut with their size.
TEST(ConfigTest, ShowValueMakesEveryByteVisibleAndBoundsTheLength) {
  EXPECT_EQ(ShowValue(std::string("1\0zz", 4)), "1\\x00zz");                // NUL no longer ends the message
  EXPECT_EQ(ShowValue("\x1b[2J\r\n\t\x7f"), "\\x1b[2J\\x0d\\x0a\\x09\\x7f");  // control bytes
  EXPECT_EQ(ShowValue("\xEF\xBB\xBF" "1"), "\\uFEFF1");                     // a BOM
  EXPECT_EQ(ShowValue("1\xE2\x80\x8B"), "1\\u200B");                        // a zero-width space
  EXPECT_EQ(ShowValue("\xC2\xA0" "1"), "\\u00A01");                         // a no-break space
  EXPECT_EQ(ShowValue("1\xff\xc3"), "1\\xff\\xc3");                         // not UTF-8, truncated sequence
  EXPECT_EQ(ShowValue("\xC0\xAF"), "\\xc0\\xaf");                           // overlong
  EXPECT_EQ(ShowValue("\xED\xA0\x80"), "\\xed\\xa0\\x80");                  // a surrogate
  EXPECT_EQ(ShowValue("\xC2\xB5m \xE2\x86\x92 px"), "\xC2\xB5m \xE2\x86\x92 px");  // UTF-8 text stays
  const std::string big(10000000, '9');
  EXPECT_EQ(ShowValue(big), std::string(60, '9') + "... (10000000 bytes)");
  try {
    Config c;
    ApplyIni(c, "[controller]\nkp = " + big + "\n", "big.ini");
    ADD_FAILURE() << "a 10 MB number was accepted";
  } catch (const ConfigError& e) {
    EXPECT_LT(std::string(e.what()).size(), 400u) << "the message echoes the value whole";
  }
  // A UTF-8 byte order mark at the start of a file is not part of its first line.
  Config c;
  EXPECT_NO_THROW(ApplyIni(c, "\xEF\xBB\xBF[controller]\nkp = 7\n", "bom.ini"));
  EXPECT_EQ(c.controller.kp, 7.0);
}

}  // namespace atc::experiment
