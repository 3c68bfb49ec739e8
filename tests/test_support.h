#pragma once
// Shared fixtures for the property tests: the closed-loop variants every identity test runs
// over (Crocoddyl style: add a variant here and every property test covers it), and random
// states drawn from a fixed-seed generator (no unseeded randomness anywhere).

#include <cmath>
#include <cstdio>
#include <ostream>
#include <random>
#include <string>
#include <vector>

#include "atc/closed_loop/closed_loop.h"
#include "atc/experiment/config.h"
#include "atc/experiment/simulation.h"

namespace atc::testing {

/// A named closed-loop configuration.
struct Variant {
  std::string name;
  experiment::Config config;
};

inline void PrintTo(const Variant& v, std::ostream* os) { *os << v.name; }

/// Prints a measured figure so that the test log records it (ctest --verbose shows it).
inline void Report(const std::string& what, double value) {
  std::printf("[ measured ] %s = %.3e\n", what.c_str(), value);
}

inline std::vector<Variant> ClosedLoopVariants() {
  std::vector<Variant> v;
  v.push_back({"paper_tracking", experiment::Config{}});
  experiment::Config sp;
  sp.trajectory.type = "setpoint";
  v.push_back({"paper_setpoint", sp});
  experiment::Config sines;
  sines.trajectory.type = "sines";
  sines.trajectory.offset = {450.0, 250.0};
  sines.trajectory.u_sines = {80.0, 2.0, 0.3, 20.0, 7.0, 1.0};
  sines.trajectory.v_sines = {60.0, 3.0, -0.5};
  sines.controller.kp = 2.0;
  sines.controller.kv = 0.5;
  sines.controller.alpha = 5.0;
  sines.controller.lambda = 2.0;
  sines.controller.gamma_d << 0.1, 0.2, 0.3, 0.4, 0.5;
  sines.controller.gamma_k << 10.0, 20.0, 30.0, 40.0;
  v.push_back({"sines_other_gains", sines});
  experiment::Config arm;  // another arm and camera, so nothing depends on the paper's numbers
  arm.robot = {1.5, 0.7, 0.8, 0.9, 0.35, 0.4, 0.05, 0.08, 9.81};
  arm.camera.v1 = 350.0;
  arm.camera.v2 = 420.0;
  arm.camera.x0 = {50.0, -30.0};
  v.push_back({"other_arm_camera", arm});
  return v;
}

/// Random closed-loop states around the arm's workspace, with estimates within a factor
/// [0.2, 1.8] of the truth and J^ safely away from singular.
class StateSampler {
 public:
  explicit StateSampler(const closed_loop::ClosedLoop& loop, unsigned long seed = 20201)
      : loop_(loop), rng_(seed) {}

  double Uniform(double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng_); }

  closed_loop::State<double> Draw() {
    using L = closed_loop::StateLayout;
    closed_loop::State<double> z;
    for (;;) {
      for (int i = 0; i < 2; ++i) {
        z(L::kQ + i) = Uniform(-M_PI, M_PI);
        z(L::kQdot + i) = Uniform(-3.0, 3.0);
      }
      const Eigen::Vector2d x = loop_.camera().Position<double>(z.segment<2>(L::kQ));
      for (int i = 0; i < 2; ++i) z(L::kXHat + i) = x(i) + Uniform(-40.0, 40.0);
      for (int i = 0; i < 5; ++i) z(L::kThetaDHat + i) = loop_.arm().theta_d()(i) * Uniform(0.2, 1.8);
      for (int i = 0; i < 4; ++i) z(L::kThetaKHat + i) = loop_.camera().theta_k()(i) * Uniform(0.2, 1.8);
      const double det = camera::JacobianDeterminant<double>(z.segment<2>(L::kQ), z.segment<4>(L::kThetaKHat));
      const double nominal = loop_.camera().theta_k()(0) * loop_.camera().theta_k()(3);
      if (std::fabs(det) > 0.05 * nominal) return z;
    }
  }
  double DrawTime() { return Uniform(0.0, 10.0); }

 private:
  const closed_loop::ClosedLoop& loop_;
  std::mt19937_64 rng_;
};

inline constexpr int kRandomStates = 1000;

}  // namespace atc::testing
