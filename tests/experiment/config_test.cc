#include "atc/experiment/config.h"

#include <cmath>
#include <limits>
#include <set>

#include "atc/experiment/sweep.h"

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
        BadCase{"key_before_any_section", "m1 = 3\n", {}, "'m1'"},
        // The effects (EffectsConfig): signs, finiteness, words, what needs frames, times, laws.
        BadCase{"camera_fps_negative", "[camera]\nfps = -30\n", {}, "camera.fps = '-30': must be >= 0"},
        BadCase{"camera_fps_inf", "", {{"camera.fps", "inf"}}, "camera.fps"},
        BadCase{"camera_latency_negative", "[camera]\nfps = 30\nlatency = -0.01\n", {}, "camera.latency = '-0.01'"},
        BadCase{"camera_latency_nan", "", {{"camera.latency", "nan"}}, "camera.latency"},
        BadCase{"camera_latency_without_fps", "[camera]\nlatency = 0.01\n", {}, "camera.latency = '0.01': a latency needs camera.fps > 0"},
        BadCase{"camera_latency_beyond_t_final", "[camera]\nfps = 30\nlatency = 10\n", {},
                "camera.latency = '10': must be smaller than solver.t_final (10 s)"},
        BadCase{"camera_pixel_noise_negative", "[camera]\nfps = 30\npixel_noise = -1\n", {}, "camera.pixel_noise = '-1'"},
        BadCase{"camera_pixel_noise_without_fps", "", {{"camera.pixel_noise", "0.5"}}, "camera.pixel_noise = '0.5': pixel noise needs camera.fps > 0"},
        BadCase{"camera_quantize_word", "[camera]\nquantize = round\n", {}, "camera.quantize = 'round': expected true or false"},
        BadCase{"camera_quantize_without_fps", "[camera]\nquantize = true\n", {}, "camera.quantize = 'true': quantization needs camera.fps > 0"},
        BadCase{"camera_innovation_word", "[camera]\ninnovation = smith\n", {}, "camera.innovation = 'smith': allowed: naive, delay_matched"},
        BadCase{"camera_innovation_without_fps", "[camera]\ninnovation = delay_matched\n", {}, "camera.innovation = 'delay_matched': a delay-matched innovation needs camera.fps > 0"},
        BadCase{"camera_innovation_without_observer", "[camera]\nfps = 30\ninnovation = delay_matched\n[controller]\ntype = cheah_liu_slotine_2006\n", {},
                "camera.innovation = 'delay_matched': applies to a law with an observer (controller.type = yih_wu_2020), not cheah_liu_slotine_2006"},
        BadCase{"camera_velocity_word", "", {{"camera.velocity", "measured"}}, "camera.velocity = 'measured': allowed: exact, difference"},
        BadCase{"camera_velocity_without_fps", "[camera]\nvelocity = difference\n[controller]\ntype = cheah_liu_slotine_2006\n", {},
                "camera.velocity = 'difference': a difference of frames needs camera.fps > 0"},
        BadCase{"camera_velocity_law_without_x_dot", "[camera]\nfps = 30\nvelocity = difference\n", {},
                "camera.velocity = 'difference': applies to a law that uses the image velocity x' (controller.type = slotine_li_known_kinematics, cheah_liu_slotine_2006), not yih_wu_2020"},
        BadCase{"camera_noise_seed_negative", "[camera]\nnoise_seed = -1\n", {}, "camera.noise_seed = '-1': expected an integer in [0, 9e15]"},
        BadCase{"camera_noise_seed_fraction", "", {{"camera.noise_seed", "1.5"}}, "camera.noise_seed"},
        BadCase{"actuator_tau_max_negative", "[actuator]\ntau_max = 60 -1\n", {}, "actuator.tau_max = '60 -1': every entry must be >= 0"},
        BadCase{"actuator_tau_max_one_number", "[actuator]\ntau_max = 60\n", {}, "actuator.tau_max = '60': expected 2 numbers"},
        BadCase{"actuator_tau_max_inf", "", {{"actuator.tau_max", "60 inf"}}, "actuator.tau_max"},
        BadCase{"actuator_rate_negative", "[actuator]\nrate_hz = -100\n", {}, "actuator.rate_hz = '-100': must be >= 0"},
        BadCase{"actuator_unknown_key", "[actuator]\nslew = 3\n", {}, "unknown key 'actuator.slew' (keys of [actuator]: tau_max, rate_hz)"},
        BadCase{"friction_viscous_negative", "[robot]\nfriction_viscous = 0.1 -0.1\n", {}, "robot.friction_viscous = '0.1 -0.1': every entry must be >= 0"},
        BadCase{"friction_coulomb_negative", "", {{"robot.friction_coulomb", "-0.2 0"}}, "robot.friction_coulomb = '-0.2 0'"},
        BadCase{"friction_coulomb_nan", "", {{"robot.friction_coulomb", "nan 0"}}, "robot.friction_coulomb"},
        BadCase{"friction_smoothing_zero", "[robot]\nfriction_smoothing = 0\n", {}, "robot.friction_smoothing = '0': must be > 0"},
        BadCase{"payload_mass_negative", "[robot]\npayload_mass = -0.5\n", {}, "robot.payload_mass = '-0.5': must be >= 0"},
        BadCase{"payload_time_negative", "", {{"robot.payload_time", "-1"}}, "robot.payload_time = '-1': must be >= 0"},
        BadCase{"payload_time_beyond_t_final", "[robot]\npayload_mass = 0.5\npayload_time = 12\n", {},
                "robot.payload_time = '12': must be smaller than solver.t_final (10 s) when robot.payload_mass > 0"}),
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

/// Every effect key: a value other than its default is written by ToIni and read back exactly,
/// in its section ([actuator] after [camera]); at their defaults they are left out, so that the
/// resolved INI without effects is what it was before them.
TEST(ConfigTest, EffectKeysRoundTripExactly) {
  const std::string defaults = ToIni(Config{});
  EXPECT_EQ(defaults.find("[actuator]"), std::string::npos) << defaults;
  for (const KeySpec& k : ConfigKeys())
    if (IsEffectKey(k.name) && k.name.rfind("actuator.", 0) != 0) {  // [actuator]'s are covered above
      EXPECT_EQ(defaults.find("\n" + k.name.substr(k.name.find('.') + 1) + " ="), std::string::npos) << k.name;
    }
  Config c;
  ApplyOverrides(c, {{"camera.fps", "29.97"}, {"camera.latency", "0.0333333333333333333"}, {"camera.pixel_noise", "0.7"},
                     {"camera.quantize", "yes"}, {"camera.innovation", "delay_matched"}, {"camera.velocity", "difference"},
                     {"camera.noise_seed", "9000000000000000"}, {"actuator.tau_max", "60 0.1"}, {"actuator.rate_hz", "500"},
                     {"robot.friction_viscous", "0.3 1e-7"}, {"robot.friction_coulomb", "0.2,0.1"},
                     {"robot.friction_smoothing", "0.05"}, {"robot.payload_mass", "0.5"}, {"robot.payload_time", "2.5"}});
  const std::string ini = ToIni(c);
  Config back;
  ApplyIni(back, ini, "resolved");
  EXPECT_EQ(ToIni(back), ini);
  const EffectsConfig& e = back.effects;
  EXPECT_EQ(e.fps, 29.97);
  EXPECT_EQ(e.latency, 0.0333333333333333333);
  EXPECT_EQ(e.pixel_noise, 0.7);
  EXPECT_TRUE(e.quantize);
  EXPECT_EQ(e.innovation, EffectsConfig::Innovation::kDelayMatched);
  EXPECT_EQ(e.velocity, EffectsConfig::Velocity::kDifference);
  EXPECT_EQ(e.noise_seed, 9000000000000000ULL);
  EXPECT_EQ(e.tau_max, Eigen::Vector2d(60, 0.1));
  EXPECT_EQ(e.rate_hz, 500.0);
  EXPECT_EQ(e.friction_viscous, Eigen::Vector2d(0.3, 1e-7));
  EXPECT_EQ(e.friction_coulomb, Eigen::Vector2d(0.2, 0.1));
  EXPECT_EQ(e.friction_smoothing, 0.05);
  EXPECT_EQ(e.payload_mass, 0.5);
  EXPECT_EQ(e.payload_time, 2.5);
  for (const KeySpec& k : ConfigKeys())
    if (IsEffectKey(k.name)) {
      EXPECT_EQ(k.get(back), k.get(c)) << k.name;
    }
  // Section order: [robot] (with the friction and payload) [camera] [actuator] [controller].
  auto at = [&](const std::string& text) {
    const size_t p = ini.find(text);
    EXPECT_NE(p, std::string::npos) << text << " not in\n" << ini;
    return p;
  };
  EXPECT_LT(at("[robot]"), at("\nfriction_viscous = 0.3 1e-07\n"));
  EXPECT_LT(at("\npayload_time = 2.5\n"), at("[camera]"));
  EXPECT_LT(at("[camera]"), at("\nnoise_seed = 9000000000000000\n"));
  EXPECT_LT(at("\nnoise_seed = "), at("\n[actuator]\ntau_max = 60 0.1\nrate_hz = 500\n\n[controller]"));
  // The off values given explicitly: the same resolved INI as none given.
  Config off;
  ApplyIni(off, "[camera]\nfps = 0\ninnovation = naive\nquantize = false\n[actuator]\ntau_max = 0 0\n", "off.ini");
  EXPECT_EQ(ToIni(off), defaults);
}

/// Validate refuses a non-finite value that did not come from the text (a program's, or a draw's).
TEST(ConfigTest, EffectsRefuseNonFiniteValues) {
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = HUGE_VAL;
  const std::pair<const char*, void (*)(Config&, double)> cases[] = {
      {"camera.fps", [](Config& c, double v) { c.effects.fps = v; }},
      {"camera.latency", [](Config& c, double v) { c.effects.fps = 30; c.effects.latency = v; }},
      {"camera.pixel_noise", [](Config& c, double v) { c.effects.fps = 30; c.effects.pixel_noise = v; }},
      {"actuator.tau_max", [](Config& c, double v) { c.effects.tau_max(1) = v; }},
      {"actuator.rate_hz", [](Config& c, double v) { c.effects.rate_hz = v; }},
      {"robot.friction_viscous", [](Config& c, double v) { c.effects.friction_viscous(0) = v; }},
      {"robot.friction_coulomb", [](Config& c, double v) { c.effects.friction_coulomb(1) = v; }},
      {"robot.friction_smoothing", [](Config& c, double v) { c.effects.friction_smoothing = v; }},
      {"robot.payload_mass", [](Config& c, double v) { c.effects.payload_mass = v; }},
      {"robot.payload_time", [](Config& c, double v) { c.effects.payload_time = v; }},
  };
  for (const auto& [key, set] : cases)
    for (double v : {nan, inf, -inf, -1.0}) {
      Config c;
      set(c, v);
      try {
        Validate(c);
        ADD_FAILURE() << key << " = " << v << " accepted";
      } catch (const ConfigError& e) {
        const std::string what = e.what();
        EXPECT_EQ(what.rfind(std::string(key) + " = '", 0), 0u) << what;
        EXPECT_EQ(what.find('\n'), std::string::npos) << what;
      }
    }
}

TEST(ConfigTest, EffectsThatAreOnAreValid) {
  EXPECT_EQ(ErrorOf("[camera]\nfps = 30\nlatency = 0.05\npixel_noise = 0.5\nquantize = true\ninnovation = delay_matched\n"
                    "noise_seed = 3\n[actuator]\ntau_max = 60 30\nrate_hz = 1000\n"
                    "[robot]\nfriction_viscous = 0.1 0.1\nfriction_coulomb = 0.2 0.2\nfriction_smoothing = 0.1\n"
                    "payload_mass = 0.5\npayload_time = 5\n"),
            "");
  EXPECT_EQ(ErrorOf("[camera]\nfps = 60\nvelocity = difference\n[controller]\ntype = cheah_liu_slotine_2006\n"), "");
  EXPECT_EQ(ErrorOf("[camera]\nfps = 60\nvelocity = difference\n[controller]\ntype = slotine_li_known_kinematics\n"), "");
  // Without a payload its time is not checked against the run's end.
  EXPECT_EQ(ErrorOf("[robot]\npayload_time = 20\n"), "");
}

TEST(ConfigTest, UsesEffectsLoop) {
  Config c;
  EXPECT_FALSE(UsesEffectsLoop(c));
  EXPECT_FALSE(c.effects.any());
  for (const auto& [key, value] : std::vector<std::pair<std::string, std::string>>{
           {"camera.fps", "30"}, {"actuator.tau_max", "0 60"}, {"actuator.rate_hz", "500"},
           {"robot.friction_viscous", "0.1 0"}, {"robot.friction_coulomb", "0 0.1"}, {"robot.payload_mass", "0.5"}}) {
    Config on;
    ApplyOverrides(on, {{key, value}});
    EXPECT_TRUE(UsesEffectsLoop(on)) << key;
  }
  // Not effects by themselves: their off values, and what only acts with another effect on.
  Config off;
  ApplyOverrides(off, {{"camera.fps", "0"}, {"actuator.tau_max", "0 0"}, {"robot.friction_smoothing", "0.5"},
                       {"robot.payload_time", "3"}, {"camera.noise_seed", "5"}, {"controller.kp", "2"}});
  EXPECT_FALSE(UsesEffectsLoop(off));
  Config flagged;
  flagged.effects_loop = true;
  EXPECT_TRUE(UsesEffectsLoop(flagged));
  // A sweep of any effect key, random or grid, even over its off value only.
  for (const char* key : {"camera.fps", "camera.latency", "camera.pixel_noise", "camera.quantize", "camera.innovation",
                          "camera.velocity", "camera.noise_seed", "actuator.tau_max", "actuator.rate_hz",
                          "robot.friction_viscous", "robot.friction_coulomb", "robot.friction_smoothing",
                          "robot.payload_mass", "robot.payload_time"}) {
    EXPECT_TRUE(IsEffectKey(key)) << key;
    Config swept;
    const KeySpec* k = nullptr;
    for (const KeySpec& s : ConfigKeys())
      if (s.name == key) k = &s;
    ASSERT_NE(k, nullptr) << key;
    const std::string value = k->get(Config{});
    const bool words = value.find_first_not_of("0123456789.e- ") != std::string::npos;
    ApplyIni(swept, std::string("[sweep]\nruns = 1\n") + key + " = grid " + (words ? value : "0") + "\n", "sweep.ini");
    EXPECT_TRUE(UsesEffectsLoop(swept)) << key;
  }
  for (const char* key : {"camera.v1", "robot.m1", "controller.kp", "solver.rtol", "output.converged_px"})
    EXPECT_FALSE(IsEffectKey(key)) << key;
  Config random;
  ApplyIni(random, "[sweep]\nruns = 4\nrobot.payload_mass = uniform 0 1\n", "sweep.ini");
  EXPECT_TRUE(UsesEffectsLoop(random));
  Config other;
  ApplyIni(other, "[sweep]\nruns = 4\ncontroller.kp = uniform 0.5 1\n", "sweep.ini");
  EXPECT_FALSE(UsesEffectsLoop(other));
}

/// A grid over every effect key parses and validates, and every run of it (the off value's
/// included, actuator.tau_max = grid 0 60) is marked for the effects' loop by DrawRun and
/// StoredRunConfig: one layout for the whole sweep, so no grid value "changes the layout".
TEST(ConfigTest, EveryEffectKeyTakesAGrid) {
  const std::pair<const char*, const char*> grids[] = {
      {"camera.fps", "grid 0 30 60 120"},       {"camera.latency", "grid 0 0.01"},
      {"camera.pixel_noise", "grid 0 0.5"},     {"camera.quantize", "grid false true"},
      {"camera.innovation", "grid naive delay_matched"}, {"camera.noise_seed", "grid 1 2 3"},
      {"actuator.tau_max", "grid 0 60"},        {"actuator.rate_hz", "grid 0 500"},
      {"robot.friction_viscous", "grid 0 0.5"}, {"robot.friction_coulomb", "grid 0 0.2"},
      {"robot.friction_smoothing", "grid 0.01 0.1"}, {"robot.payload_mass", "grid 0 0.5"},
      {"robot.payload_time", "grid 1 2"},       {"camera.velocity", "grid exact difference"},
  };
  for (const auto& [key, spec] : grids) {
    Config c;
    const std::string type = std::string(key) == "camera.velocity" ? "cheah_liu_slotine_2006" : "yih_wu_2020";
    ApplyIni(c, "[camera]\nfps = 60\n[controller]\ntype = " + type + "\n[sweep]\nruns = 1\n" + key + " = " + spec + "\n",
             "grid.ini");
    ASSERT_EQ(c.sweep.keys.size(), 1u) << key;
    EXPECT_EQ(c.sweep.keys[0].distribution, SweptKey::Distribution::kGrid) << key;
    EXPECT_NO_THROW(Validate(c)) << key;
    Config back;
    ApplyIni(back, ToIni(c), "resolved");
    EXPECT_EQ(ToIni(back), ToIni(c)) << key;
    const long runs = SweepRuns(c);
    EXPECT_GE(runs, 2) << key;
    for (long r = 0; r < runs; ++r) {
      Draws d;
      const Config run = DrawRun(c, r, &d);
      EXPECT_TRUE(run.effects_loop) << key << " run " << r;
      EXPECT_NO_THROW(Validate(run)) << key << " run " << r;
      const Config stored = StoredRunConfig(c, d.names, d.values, r);
      EXPECT_TRUE(stored.effects_loop) << key << " run " << r;
      EXPECT_TRUE(stored.sweep.keys.empty());
      EXPECT_EQ(ToIni(stored), ToIni(StoredRunConfig(run, {}, {}, r))) << key << " run " << r;
    }
  }
  // The off value alone is a grid too; the base without effects then still uses their loop.
  Config off;
  ApplyIni(off, "[sweep]\nruns = 2\nactuator.tau_max = grid 0 60\n", "grid.ini");
  EXPECT_FALSE(off.effects.any());
  EXPECT_NO_THROW(Validate(off));
  Draws d;
  const Config first = DrawRun(off, 0, &d);
  EXPECT_EQ(first.effects.tau_max, Eigen::Vector2d(0, 0));
  EXPECT_TRUE(first.effects_loop);
  EXPECT_TRUE(StoredRunConfig(off, d.names, d.values, 0).effects_loop);
  // A single run's stored configuration is marked only if it has an effect on.
  EXPECT_FALSE(StoredRunConfig(Config{}, {}, {}, 0).effects_loop);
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
