// Files that excuse their own run (issue 22 section 1): atc analyze took the held-input blocks
// (`segment`, which decides the windows skipped as "across events", and the held values) and the
// /config (which decides "outside the theory") from the file it judged, and never checked them
// against the physics. make_hostile_files.py --excuses writes the class from four real runs of the
// loop with effects; each file must fail (exit 4) naming the check that sees the forgery.
#include <gtest/gtest.h>

#include <string>

#include "reliability_support.h"

namespace atc::reliability {
namespace {

class ReliabilityExcuse : public ::testing::Test {
 protected:
  void SetUp() override { ASSERT_TRUE(dir_.ok()); }
  std::string Make() {
    const std::string common = " -q --solver.t_final=1 --output.rate_hz=200";
    const struct {
      const char* name;
      std::string args;
      int expected;
    } runs[] = {
        {"unstable.h5", common + " --controller.lambda=60 --allow-unstable-gains '--robot.friction_viscous=0.001 0'", 4},
        {"setpoint.h5", common + " --trajectory.type=setpoint '--robot.friction_viscous=2 1'", 0},
        {"good.h5", common + " '--robot.friction_viscous=2 1' --robot.payload_mass=0.5 --robot.payload_time=0.5", 0},
        {"camera.h5",
         " -q --config " + Q(kSourceDir + "/experiments/robustness/camera.ini") +
             " --solver.t_final=0.5 --output.rate_hz=300 --camera.latency_frames=1 --camera.pixel_noise=0.3 --output.save=full",
         5},
    };
    for (const auto& r : runs) {
      const Outcome o = Atc("run -o " + Q(dir_ / r.name) + r.args, dir_.path());
      if (o.exit_code != r.expected) return std::string(r.name) + ": exit " + std::to_string(o.exit_code) + " " + o.err;
    }
    const Outcome gen = Shell(Q(kPython) + " " + Q(kHere + "/make_hostile_files.py") + " --excuses " +
                                  Q(dir_ / "unstable.h5") + " " + Q(dir_ / "setpoint.h5") + " " + Q(dir_ / "good.h5") +
                                  " " + Q(dir_ / "camera.h5") + " " + Q(dir_.path()),
                              dir_.path());
    return gen.exit_code == 0 ? "" : "make_hostile_files.py: " + gen.err;
  }
  TempDir dir_{"excuse"};
};

/// Each forgery and the check that must fail it. Measured before these checks existed (the
/// release's atc analyze on the same files): excuse_time_reversed_relabelled, excuse_tau_held_*,
/// excuse_segment_not_a_whole_number and excuse_config_declares_another_frame_rate exited 0
/// ("passed every check"); the others failed only through a check that a forger who recomputes the
/// logged channels would pass (logged) or through the failure they were meant to hide (rate).
TEST_F(ReliabilityExcuse, HeldInputsAndTheConfigAreJudgedAgainstTheEventSchedule) {
  ASSERT_EQ(Make(), "");
  const struct {
    const char* file;
    const char* check;
  } cases[] = {
      {"excuse_segments_relabelled", "segments"},
      {"excuse_segments_relabelled_hold_declared", "segments"},
      {"excuse_hold_declared", "segments"},
      {"excuse_time_reversed", "derivative"},
      {"excuse_time_reversed_relabelled", "segments"},
      {"excuse_time_reversed_relabelled_hold_declared", "segments"},
      {"excuse_tau_held_changed_mid_run", "held"},
      {"excuse_payload_on_before_its_time", "held"},
      {"excuse_segment_not_a_whole_number", "segments"},
      {"excuse_segments_hide_an_event", "segments"},
      {"excuse_frame_value_off_by_a_pixel", "held"},
      {"excuse_config_declares_another_frame_rate", "segments"},
  };
  int judged = 0;
  for (const auto& c : cases) {
    const Outcome r = Atc("analyze " + Q(dir_ / (std::string(c.file) + ".h5")) + " --threads 1", dir_.path());
    EXPECT_EQ(r.exit_code, 4) << c.file << "\n" << r.out << r.err;
    EXPECT_NE(r.out.find(std::string("  failed ") + c.check + ":"), std::string::npos) << c.file << ":\n" << r.out;
    EXPECT_EQ(r.out.find("0 failed (of"), std::string::npos) << c.file << ":\n" << r.out;
    judged += r.exit_code == 4;
  }
  std::printf("[ measured ] %d of %zu forgeries failed\n", judged, sizeof(cases) / sizeof(cases[0]));
  // The genuine runs they were made from keep their verdicts.
  EXPECT_EQ(Atc("analyze " + Q(dir_ / "setpoint.h5"), dir_.path()).exit_code, 0);
  EXPECT_EQ(Atc("analyze " + Q(dir_ / "good.h5"), dir_.path()).exit_code, 0);
  EXPECT_EQ(Atc("analyze " + Q(dir_ / "unstable.h5"), dir_.path()).exit_code, 4);
  EXPECT_EQ(Atc("analyze " + Q(dir_ / "camera.h5"), dir_.path()).exit_code, 5) << "outside the theory: not judged";
}

}  // namespace
}  // namespace atc::reliability
