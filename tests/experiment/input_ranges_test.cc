// Finite but absurd inputs (docs/input-ranges.md): every accepted value is one the code can
// compute with. The event loop's rates and latencies (frames and ticks apart by more than the
// event tolerance, events within the step budget, the ring of frames bounded), O(1) event
// advancing with the old schedule bit for bit, the projection's finite guaranteed bound, the
// arm's and the camera's magnitudes, and the trajectory's reach, terms and keys.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "atc/experiment/config.h"
#include "atc/experiment/events.h"
#include "atc/experiment/memory.h"
#include "atc/experiment/registered_laws.h"  // MakeProjection
#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"
#include "atc/experiment/sweep.h"
#include "atc/experiment/tune.h"

namespace atc::experiment {
namespace {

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

struct Case {
  const char* name;
  std::string ini;
  std::vector<std::pair<std::string, std::string>> overrides;
  const char* must;  ///< "" : accepted
};
void PrintTo(const Case& c, std::ostream* os) { *os << c.name; }

class InputRangeTest : public ::testing::TestWithParam<Case> {};

TEST_P(InputRangeTest, RefusedNamingTheKeyOrAccepted) {
  const std::string err = ErrorOf(GetParam().ini, GetParam().overrides);
  if (std::string(GetParam().must).empty()) {
    EXPECT_EQ(err, "");
  } else {
    EXPECT_NE(err, "") << "accepted";
    EXPECT_NE(err.find(GetParam().must), std::string::npos) << err;
    EXPECT_EQ(err.find('\n'), std::string::npos) << err;
  }
}

const std::string kSetpoint = "[trajectory]\ntype = setpoint\n";

INSTANTIATE_TEST_SUITE_P(
    EventLoop, InputRangeTest,
    ::testing::Values(
        // Frames and ticks closer than 1e-9 (1 + t_final): 1000 times the event tolerance.
        Case{"frames_closer_than_the_tolerance", "", {{"camera.fps", "1e13"}}, "camera.fps = '10000000000000': frames must be at least"},
        Case{"frames_at_the_spacing_limit_but_over_budget", "", {{"camera.fps", "9e7"}}, "solver.max_steps"},
        Case{"frames_at_the_spacing_limit", "", {{"camera.fps", "9e7"}, {"solver.max_steps", "1e9"}, {"solver.t_final", "10"}}, ""},
        Case{"frames_just_closer", "", {{"camera.fps", "9.1e7"}, {"solver.max_steps", "1e9"}}, "camera.fps"},
        Case{"ticks_closer_than_the_tolerance", "", {{"actuator.rate_hz", "1e15"}}, "actuator.rate_hz = '1e+15': torque ticks"},
        Case{"ticks_of_a_ghz_hold", "", {{"actuator.rate_hz", "1e9"}, {"solver.max_steps", "9e15"}}, "actuator.rate_hz"},
        // Each delivery and each tick stops the solver: at most solver.max_steps of them.
        Case{"ticks_beyond_the_step_budget", "", {{"actuator.rate_hz", "2e5"}}, "more than solver.max_steps = 1000000"},
        Case{"ticks_within_the_step_budget", "", {{"actuator.rate_hz", "1e5"}}, ""},
        Case{"frames_beyond_the_step_budget", "", {{"camera.fps", "5e5"}}, "frames, and each stops the solver"},
        Case{"frames_beyond_a_small_budget", "", {{"camera.fps", "60"}, {"solver.max_steps", "100"}}, "camera.fps"},
        // The ring of frames in flight: at most 1e7 frames (0.4 GB per run and thread).
        Case{"frames_in_flight_by_latency", "", {{"camera.fps", "2e6"}, {"camera.latency", "9"}, {"solver.max_steps", "1e8"}},
             "camera.latency = '9': with camera.fps = 2000000 Hz, 1.8e+07 frames are in flight"},
        Case{"frames_in_flight_by_latency_frames", "",
             {{"camera.fps", "4e6"}, {"camera.latency_frames", "2e7"}, {"solver.max_steps", "1e9"}}, "camera.latency_frames"},
        Case{"frames_in_flight_at_the_limit", "", {{"camera.fps", "1e6"}, {"camera.latency", "9.9"}, {"solver.max_steps", "1e8"}}, ""}));

INSTANTIATE_TEST_SUITE_P(
    Magnitudes, InputRangeTest,
    ::testing::Values(
        // det J(q(0)) underflowed to 0 and so did the singularity check's threshold: accepted.
        Case{"arm_lengths_that_underflow", "", {{"robot.l1", "1e-200"}, {"robot.l2", "1e-200"}}, "robot.l1 = '1e-200': must be in [1e-9, 1e9]"},
        Case{"camera_scale_that_overflows", "", {{"camera.v1", "1e300"}}, "camera.v1"},
        Case{"mass_that_overflows", "", {{"robot.m2", "1e200"}}, "robot.m2"},
        Case{"gravity_that_overflows", "", {{"robot.g", "1e300"}}, "robot.g = '1e+300': must be in [0, 1e9]"}));

INSTANTIATE_TEST_SUITE_P(
    Projection, InputRangeTest,
    ::testing::Values(
        // The guaranteed bound overflowed to +inf (NaN products skipped by the minimum): accepted,
        // and the file recorded det_bound = inf.
        Case{"width_whose_bound_overflows", "", {{"controller.projection", "box"}, {"controller.projection_width", "1e200"}},
             "controller.projection_width = '1e+200': must be in [1e-9, 1e9]"},
        Case{"width_that_overflows_the_set_function", "", {{"controller.projection", "box"}, {"controller.projection_width", "1e-300"}},
             "controller.projection_width"},
        Case{"box_corner_that_overflows", "", {{"controller.projection", "box"}, {"controller.theta_k_max", "1e200 576 600 720"}},
             "controller.theta_k_max"},
        Case{"wedge_floor_that_overflows", "",
             {{"controller.projection", "ratio_wedge"}, {"controller.theta_k_floor", "80 1e300"}}, "controller.theta_k_floor"},
        Case{"box_of_the_paper", "", {{"controller.projection", "box"}}, ""}));

INSTANTIATE_TEST_SUITE_P(
    Trajectory, InputRangeTest,
    ::testing::Values(
        // The reach of the paper's arm: l1 = 1, l2 = 1.2 m, seen at v = (400, 500) px/m from
        // x0 = (100, 200) px; with the margin |sin q2| >= 0.05, |p| in [0.2074, 2.1993] m.
        Case{"setpoint_far_outside", kSetpoint, {{"trajectory.point", "2000 200"}},
             "trajectory.point = '2000 200': x_d = (2000, 200) px is the tip at |p| = 4.75 m, outside the reach"},
        Case{"setpoint_at_the_base", kSetpoint, {{"trajectory.point", "100 200"}}, "|p| = 0 m"},
        Case{"setpoint_on_the_outer_edge", kSetpoint, {{"trajectory.point", "980 200"}}, "|sin q2| >= 0.05"},
        Case{"setpoint_within_the_margin_outside", kSetpoint, {{"trajectory.point", "979.8 200"}}, "trajectory.point"},
        Case{"setpoint_just_inside_the_margin", kSetpoint, {{"trajectory.point", "979.6 200"}}, ""},
        Case{"setpoint_on_the_inner_edge", kSetpoint, {{"trajectory.point", "180 200"}}, "trajectory.point"},
        Case{"setpoint_of_the_paper", kSetpoint, {}, ""},
        Case{"circle_outside", "", {{"trajectory.radius", "600 150"}}, "trajectory.radius = '600 150': at t = 0 s"},
        // This circle leaves the reach first at t = 0.24498 s (|p| = 2.1993 m; it tops 2.25 m at
        // w t = pi / 2), between the ends of [0, t_final]: found by the bisection, the first time.
        Case{"circle_outside_between_the_ends", "", {{"trajectory.center", "100 1150"}, {"trajectory.radius", "140 175"}},
             "trajectory.radius = '140 175': at t = 0.24"},
        Case{"circle_outside_only_after_t_final", "",
             {{"trajectory.center", "100 1150"}, {"trajectory.radius", "140 175"}, {"solver.t_final", "0.2"}}, ""},
        // A circle around the base, in the hole of the annulus, never visits its centre.
        Case{"circle_around_the_base", "", {{"trajectory.center", "100 200"}, {"trajectory.radius", "400 500"}}, ""},
        Case{"circle_of_the_paper", "", {}, ""},
        Case{"sines_outside", "[trajectory]\ntype = sines\noffset = 300 200\n", {{"trajectory.u_sines", "700 1 0"}},
             "trajectory.u_sines = '700 1 0': at t = "},
        Case{"sines_inside", "[trajectory]\ntype = sines\noffset = 420 200\n", {{"trajectory.u_sines", "100 2 0 20 7 1"}}, ""},
        Case{"sines_fast_but_small", "[trajectory]\ntype = sines\noffset = 420 200\n", {{"trajectory.v_sines", "5 1e12 0"}}, ""},
        Case{"sines_without_terms", "[trajectory]\ntype = sines\noffset = 420 200\n", {},
             "trajectory.type = sines needs at least one term"},
        Case{"sines_offset_outside_without_amplitude", "[trajectory]\ntype = sines\noffset = 2000 200\nu_sines = 0 1 0\n", {},
             "trajectory.offset"},
        // Keys of another type, named with the type that reads them.
        Case{"radius_with_a_setpoint", kSetpoint + "radius = 100 100\n", {},
             "trajectory.radius = '100 100': is read by trajectory.type = circle only, and this configuration's is setpoint"},
        Case{"point_with_a_circle", "", {{"trajectory.point", "500 200"}}, "trajectory.point"},
        Case{"offset_with_a_circle", "", {{"trajectory.offset", "1 1"}}, "is read by trajectory.type = sines only"},
        Case{"sines_terms_with_a_setpoint", kSetpoint, {{"trajectory.v_sines", "1 1 0"}}, "trajectory.v_sines"},
        Case{"swept_key_of_another_type", kSetpoint + "[sweep]\nruns = 2\ntrajectory.omega = grid 1 2\n", {},
             "sweep.trajectory.omega = 'grid 1 2': is read by trajectory.type = circle"},
        Case{"keys_of_every_type_a_grid_takes", "[trajectory]\npoint = 540 200\n[sweep]\nruns = 1\ntrajectory.type = grid circle setpoint\n", {}, ""},
        // ToIni wrote every trajectory key, whatever the type, before: such a text opens.
        Case{"the_complete_section_of_earlier_files",
             kSetpoint + "center = 420 200\nradius = 120 150\nomega = 4\npoint = 540 200\noffset = 0 0\n", {}, ""}));

/// Every configuration of experiments/ is within the ranges (and its ToIni text round-trips).
TEST(InputRanges, EveryExperimentFileValidates) {
  int files = 0, tune_files = 0;
  for (const auto& e : std::filesystem::recursive_directory_iterator(std::string(ATC_SOURCE_DIR) + "/experiments")) {
    if (e.path().extension() != ".ini") continue;
    // A tuning study's file (experiments/tune) holds a [tune] section, which atc tune parses
    // apart (experiment/tune.h): the rest must validate, and the section must parse against it.
    std::ifstream in(e.path());
    std::stringstream text;
    text << in.rdbuf();
    std::string rest;
    const std::string tune = ExtractTuneSection(text.str(), &rest);
    Config c;
    ApplyIni(c, rest, e.path().string());
    EXPECT_NO_THROW(Validate(c)) << e.path();
    if (!tune.empty()) {
      EXPECT_NO_THROW(ParseTuneSettings(tune, e.path().string(), {}, c)) << e.path();
      ++tune_files;
    }
    Config back;
    ApplyIni(back, ToIni(c), "resolved");
    EXPECT_EQ(ToIni(back), ToIni(c)) << e.path();
    EXPECT_EQ(ConfigHash(back), ConfigHash(c)) << e.path();
    ++files;
  }
  EXPECT_GE(files, 20);
  EXPECT_GE(tune_files, 3);
}

/// The legacy rule and ToIni: a resolved text of an earlier release (every trajectory key) reads
/// and validates; ToIni leaves other types' keys out; the sweep's identity (ConfigHash) is that of
/// the complete text, so it is what the release computed.
TEST(InputRanges, TrajectoryKeysOfOtherTypesAreNotWrittenAndHashesStay) {
  Config sp;
  ApplyIni(sp, "[trajectory]\ntype = setpoint\ncenter = 420 200\nradius = 120 150\nomega = 4\npoint = 540 200\noffset = 0 0\n",
           "stored");
  EXPECT_NO_THROW(Validate(sp));
  const std::string ini = ToIni(sp);
  EXPECT_EQ(ini.find("radius"), std::string::npos) << ini;
  EXPECT_EQ(ini.find("offset"), std::string::npos) << ini;
  EXPECT_NE(ini.find("point = 540 200"), std::string::npos) << ini;
  EXPECT_NE(IdentityIni(sp).find("radius = 120 150"), std::string::npos);
  Config back;
  ApplyIni(back, ini, "resolved");
  EXPECT_EQ(ToIni(back), ini);
  EXPECT_EQ(ConfigHash(back), ConfigHash(sp));
  // The circle: center, radius and omega only.
  const std::string circle = ToIni(Config{});
  EXPECT_EQ(circle.find("point ="), std::string::npos) << circle;
  EXPECT_NE(circle.find("radius = 120 150"), std::string::npos);
  // The hash the release recorded for a sweep of the paper's run and one of a grid over types.
  Config swept;
  ApplyIni(swept, "[sweep]\nruns = 3\nseed = 5\ntrajectory.type = grid circle setpoint\n", "test");
  const std::string types = ToIni(swept);
  EXPECT_NE(types.find("radius"), std::string::npos);
  EXPECT_NE(types.find("point"), std::string::npos);
  EXPECT_EQ(types.find("offset"), std::string::npos);
  // Runs of that grid replay: a setpoint run of it does not carry the circle's keys as given.
  Config stored;
  ApplyIni(stored, types, "stored");
  const Config run = StoredRunConfig(stored, DrawNames(stored), {1.0}, 1);
  EXPECT_EQ(run.trajectory.type, "setpoint");
  EXPECT_NO_THROW(Validate(run));
}

/// The schedule of the updates, independently of Events: every tick j / rate, every delivery
/// k / fps + L (k >= 1, and frame 0 at L if L > 0) and the payload, before t_final and not within
/// the tolerance of it, times within 1e-12 (1 + t) after the first of a group being one update.
std::vector<double> ReferenceSchedule(const Config& c, long limit) {
  const EffectsConfig& e = c.effects;
  const double T = c.solver.t_final;
  auto tol = [](double t) { return 1e-12 * (1.0 + std::fabs(t)); };
  std::vector<double> times;
  for (long j = 1; e.rate_hz > 0 && static_cast<double>(j) / e.rate_hz < T && (long)times.size() < limit; ++j)
    times.push_back(static_cast<double>(j) / e.rate_hz);
  const double L = e.total_latency();
  for (long k = L > 0 ? 0 : 1; e.fps > 0 && static_cast<double>(k) / e.fps + L < T && (long)times.size() < 2 * limit; ++k)
    times.push_back(static_cast<double>(k) / e.fps + L);
  if (e.payload() && e.payload_time > 0) times.push_back(e.payload_time);
  std::sort(times.begin(), times.end());
  std::vector<double> out;
  for (const double t : times) {
    if (T <= t + tol(t)) continue;  // due at t_final: not applied
    if (!out.empty() && t <= out.back() + tol(out.back())) continue;  // one instant with the previous
    out.push_back(t);
  }
  if ((long)out.size() > limit) out.resize(limit);
  return out;
}

/// Walks Events as Simulator::Run drives it (captures due by the next update first) from the
/// initial state, without the solver; returns the update times.
std::vector<double> Walk(const Config& c, long limit) {
  const std::unique_ptr<closed_loop::Model> m = MakeModel(c);
  Events ev(c, *m);
  std::vector<double> z(m->size());
  m->InitialState(z.data());
  ev.Start(z.data());
  std::vector<double> out;
  while ((long)out.size() < limit) {
    const double cap = ev.next_capture(), up = ev.next_update();
    if (std::isinf(cap) && std::isinf(up)) break;
    if (cap <= up) {
      ev.Capture(z.data());
    } else {
      ev.Update(up, z.data());
      out.push_back(up);
    }
  }
  return out;
}

Config Effects(double fps, double latency, double rate, double t_final) {
  Config c;
  c.solver.t_final = t_final;
  c.effects.fps = fps;
  c.effects.latency = latency;
  c.effects.rate_hz = rate;
  c.effects_loop = true;
  return c;
}

/// The update times of the experiments' effects (camera 30 ... 1000 Hz with latency, holds of
/// 250 Hz ... 100 kHz) are the independent schedule's, bit for bit.
TEST(InputRanges, EventScheduleIsTheReferenceBitForBit) {
  long compared = 0;
  for (const double fps : {0.0, 29.97, 30.0, 60.0, 100.0, 120.0, 250.0, 1000.0})
    for (const double latency : {0.0, 0.0123, 1.0 / 60.0})
      for (const double rate : {0.0, 250.0, 500.0, 1000.0, 1.0 / (0.01 - 5e-13), 1e5}) {
        if (fps == 0 && latency > 0) continue;
        if (fps == 0 && rate == 0) continue;
        const Config c = Effects(fps, latency, rate, 0.5);
        const std::vector<double> got = Walk(c, 400000), want = ReferenceSchedule(c, 400000);
        ASSERT_EQ(got.size(), want.size()) << "fps " << fps << " L " << latency << " rate " << rate;
        for (size_t i = 0; i < got.size(); ++i)
          ASSERT_EQ(got[i], want[i]) << "fps " << fps << " L " << latency << " rate " << rate << " update " << i;
        compared += static_cast<long>(got.size());
      }
  std::printf("[ measured ] %ld update times equal to the reference schedule\n", compared);
  EXPECT_GT(compared, 50000);
}

/// O(1) per event: a hold whose ticks are far closer than the tolerance (no Validate: Events
/// alone) skips the ticks within each instant arithmetically. The old loop counted them one by
/// one (1e18 per update at 1e30 Hz: forever, and its counter wrapped).
TEST(InputRanges, TicksWithinOneInstantAreSkippedWithoutCountingThem) {
  for (const double rate : {1e15, 1e20, 1e30, 1e300}) {
    const Config c = Effects(0.0, 0.0, rate, 1.0);
    const std::vector<double> got = Walk(c, 200);
    ASSERT_FALSE(got.empty()) << rate;
    for (size_t i = 1; i < got.size(); ++i) {
      // Each update is the first tick after the previous instant (t + 1e-12 (1 + t)).
      const double prev = got[i - 1], limit = prev + 1e-12 * (1.0 + prev);
      EXPECT_GT(got[i], limit) << rate << " update " << i;
      EXPECT_LE(got[i] - limit, 2.0 / rate + 1e-15 * limit) << rate << " update " << i;
    }
  }
}

/// A frame due, within the tolerance, at an update before its capture time (a tick 5e-13 s
/// before a frame of a camera without latency) is captured at that instant: the run goes on as
/// the run whose ticks fall exactly on the frames. It used to end in "Events: a frame is due for
/// delivery before its capture" (an internal error, exit 1).
TEST(InputRanges, AFrameDueWithinTheToleranceOfATickIsCapturedThen) {
  auto run = [](double rate) {
    Config c = Effects(100.0, 0.0, rate, 0.05);
    c.controller.kp = 0.03, c.controller.kv = 0.01, c.controller.alpha = 1;
    c.controller.gamma_d.setConstant(0.1);
    c.effects_loop = false;
    Validate(c);
    Simulator sim;
    RunResult r;
    sim.Run(c, r);
    return r;
  };
  RunResult near, exact;
  ASSERT_NO_THROW(near = run(1.0 / (0.01 - 5e-13)));
  ASSERT_NO_THROW(exact = run(100.0));
  EXPECT_EQ(near.summary.status, exact.summary.status);
  EXPECT_NEAR(near.summary.t_end, exact.summary.t_end, 1e-9);
  EXPECT_GT(near.samples_reached, 10);  // past the first frames and ticks
}

/// The camera's ring of frames in flight is part of a run's memory estimate, for the largest
/// camera.fps and latency of a sweep too, and refused over the budget before it is allocated.
TEST(InputRanges, RunBytesCountTheRingOfFrames) {
  Config c = Effects(1e6, 5.0, 0.0, 10.0);
  c.effects_loop = false;
  c.solver.max_steps = 100000000;
  ASSERT_NO_THROW(Validate(c));
  const double ring = (std::floor(5.0 * 1e6) + 3) * Events::kFrameBytes;
  Config off = c;
  off.effects.fps = 0, off.effects.latency = 0, off.effects_loop = true;
  EXPECT_NEAR(RunBytes(c, false) - RunBytes(off, false), ring, 1.0);
  EXPECT_GT(ring, 1.9e8);
  Config grid = off;
  ApplyIni(grid, "[camera]\nfps = 30\nlatency = 0.1\n[sweep]\nruns = 1\ncamera.fps = grid 30 1e5\ncamera.latency = grid 0.1 2\n", "grid");
  EXPECT_NEAR(RunBytes(grid, false) - RunBytes(off, false), (2.0 * 1e5 + 3) * Events::kFrameBytes, 1.0);
  setenv("ATC_MEMORY_BUDGET_MB", "100", 1);
  try {
    RequireWithinBudget(RunBytes(c, false), "this run", "test");
    ADD_FAILURE() << "a 200 MB ring was accepted under a 100 MiB budget";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("needs about 0."), std::string::npos) << e.what();
  }
  unsetenv("ATC_MEMORY_BUDGET_MB");
}

/// A projection's recorded bound is finite for every accepted set (it was +inf for a width of
/// 1e200, and the file said det_bound = inf).
TEST(InputRanges, AcceptedProjectionsHaveAFiniteBound) {
  for (const char* width : {"1e-9", "0.5", "2", "30"}) {
    Config c;
    ApplyOverrides(c, {{"controller.projection", "box"}, {"controller.projection_width", width}});
    try {
      Validate(c);
    } catch (const ConfigError&) {
      continue;  // a width whose set guarantees nothing: refused, as before
    }
    const double bound = MakeProjection(c).det_bound;
    EXPECT_TRUE(std::isfinite(bound) && bound > 0) << width << ": " << bound;
  }
}

}  // namespace
}  // namespace atc::experiment
