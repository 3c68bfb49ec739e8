#pragma once
// Shared fixtures for the property tests (Crocoddyl style): every property test runs over the
// closed-loop variants of every registered controller type (experiment::Registry(), and its
// compile-time twin experiment::RegisteredLaws), so registering a law adds its cases with no new
// test code; and random states drawn from a fixed-seed generator (no unseeded randomness).

#include <cmath>
#include <cstdio>
#include <gtest/gtest.h>
#include <memory>
#include <ostream>
#include <random>
#include <string>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include "atc/closed_loop/model.h"
#include "atc/experiment/config.h"
#include "atc/experiment/law_list.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"

namespace atc::testing {

/// A named configuration.
struct Variant {
  std::string name;
  experiment::Config config;
};

inline void PrintTo(const Variant& v, std::ostream* os) { *os << v.name; }

/// Prints a measured figure so that the test log records it (ctest --verbose shows it).
inline void Report(const std::string& what, double value) {
  std::printf("[ measured ] %s = %.3e\n", what.c_str(), value);
}

/// The two plants (arm and camera) the model-layer tests run over: the paper's, and another
/// one, so that nothing depends on the paper's numbers.
inline std::vector<Variant> PlantVariants() {
  std::vector<Variant> v;
  v.push_back({"paper_arm_camera", experiment::Config{}});
  experiment::Config arm;
  arm.robot = {1.5, 0.7, 0.8, 0.9, 0.35, 0.4, 0.05, 0.08, 9.81};
  arm.camera.v1 = 350.0;
  arm.camera.v2 = 420.0;
  arm.camera.x0 = {50.0, -30.0};
  v.push_back({"other_arm_camera", arm});
  return v;
}

/// The closed-loop variants of one controller type: the paper's tracking and set-point runs, a
/// sum-of-sines trajectory with other gains, and another arm and camera (tracking and set
/// point); those the type refuses (a set-point law refuses tracking) are left out.
inline std::vector<Variant> LoopVariants(const std::string& type) {
  std::vector<Variant> v;
  experiment::Config base;
  base.controller.type = type;
  v.push_back({type + "__paper_tracking", base});
  experiment::Config sp = base;
  sp.trajectory.type = "setpoint";
  v.push_back({type + "__paper_setpoint", sp});
  experiment::Config sines = base;
  sines.trajectory.type = "sines";
  sines.trajectory.offset = {450.0, 250.0};
  sines.trajectory.u_sines = {80.0, 2.0, 0.3, 20.0, 7.0, 1.0};
  sines.trajectory.v_sines = {60.0, 3.0, -0.5};
  sines.controller.kp = 2.0;
  sines.controller.kv = 0.5;
  sines.controller.alpha = 5.0;
  sines.controller.lambda = 2.0;
  sines.controller.k_s = 3.0;
  sines.controller.kd = 50.0;
  sines.controller.gamma_d << 0.1, 0.2, 0.3, 0.4, 0.5;
  sines.controller.gamma_k << 10.0, 20.0, 30.0, 40.0;
  v.push_back({type + "__sines_other_gains", sines});
  experiment::Config sp_gains = sines;  // the other gains on a set point
  sp_gains.trajectory.type = "setpoint";
  sp_gains.trajectory.point = {500.0, 300.0};
  v.push_back({type + "__setpoint_other_gains", sp_gains});
  experiment::Config arm = PlantVariants()[1].config;
  arm.controller.type = type;
  v.push_back({type + "__other_arm_camera", arm});
  experiment::Config arm_sp = arm;
  arm_sp.trajectory.type = "setpoint";
  v.push_back({type + "__other_arm_camera_setpoint", arm_sp});
  std::vector<Variant> accepted;
  for (Variant& x : v) {
    try {
      experiment::Validate(x.config);
      accepted.push_back(std::move(x));
    } catch (const experiment::ConfigError&) {
    }
  }
  return accepted;
}

/// The projected variants of a type that supports controller.projection (none otherwise): the
/// paper's tracking run with the box (+-20 % of the truth) and with the ratio wedge (rho in
/// [0.9, 1.6], floors 0.2 of the truth), and the wedge on the sum of sines with other gains
/// (a non-uniform Gamma_k, whose metric the projection uses).
inline std::vector<Variant> ProjectedVariants(const std::string& type) {
  std::vector<Variant> v;
  const experiment::ControllerType& t = experiment::FindControllerType(type);
  if (t.projection_mutations.empty()) return v;
  const std::vector<Variant> plain = LoopVariants(type);
  for (const Variant& base : plain) {
    const bool tracking = base.name == type + "__paper_tracking", sines = base.name == type + "__sines_other_gains";
    if (!tracking && !sines) continue;
    for (const char* kind : {"box", "ratio_wedge"}) {
      if (sines && std::string(kind) == "box") continue;
      Variant x{base.name + "_" + kind, base.config};
      x.config.controller.projection = kind;
      experiment::Validate(x.config);  // these must be accepted
      v.push_back(std::move(x));
    }
  }
  return v;
}

/// The variants of a compile-time law: its type's LoopVariants, or ProjectedVariants for a
/// projected instantiation (Law::kProjected).
template <class Law, class = void> struct IsProjectedLaw : std::false_type {};
template <class Law> struct IsProjectedLaw<Law, std::enable_if_t<Law::kProjected>> : std::true_type {};
template <class Law> std::vector<Variant> LoopVariantsOf() {
  return IsProjectedLaw<Law>::value ? ProjectedVariants(Law::kType) : LoopVariants(Law::kType);
}

/// LoopVariants and ProjectedVariants of every registered type.
inline std::vector<Variant> ClosedLoopVariants() {
  std::vector<Variant> v;
  for (const experiment::ControllerType& t : experiment::Registry()) {
    for (Variant& x : LoopVariants(t.name)) v.push_back(std::move(x));
    for (Variant& x : ProjectedVariants(t.name)) v.push_back(std::move(x));
  }
  return v;
}

/// Random closed-loop states around the arm's workspace, for any model, from its declared
/// blocks: q, q' uniform; an estimate of a true parameter (a block named after one,
/// "<parameter>_hat") within a factor [0.2, 1.8] of the truth; a block holding an estimate of
/// x (x_hat) within 40 px of x(q); any other block within +-1 of its declared scale. With a
/// projection (controller.projection), theta_k^ is then moved into the reachable Omega1 (Omega1
/// is forward invariant): onto the set, plus up to 1.2 eps outward along the ray it came from,
/// kept where f <= 1 (about half the states in the boundary layer, where the correction acts).
/// States at which a stop condition is close (e.g. J^ nearly singular) are drawn again.
class StateSampler {
 public:
  StateSampler(const experiment::Config& cfg, unsigned long seed = 20201)
      : rng_(seed), projection_(experiment::MakeProjection(cfg)), gamma_k_(cfg.controller.gamma_k) {
    experiment::Config probe = cfg;
    probe.solver.det_threshold = 0.1;  // draw away from singular Jacobians (|det| > 0.1 |det J(q(0))|)
    probe.solver.qdot_max = 1e6;
    model_ = experiment::MakeModel(probe);
    cam_ = std::make_unique<camera::FixedCamera>(cfg.camera, cfg.robot.l1, cfg.robot.l2);
  }

  double Uniform(double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng_); }

  Eigen::VectorXd Draw() {
    const int n = model_->size();
    Eigen::VectorXd z(n), g(model_->stops().size());
    for (;;) {
      bool redraw = false;
      for (const closed_loop::Slice& b : model_->blocks()) {
        const closed_loop::Parameter* truth = nullptr;
        for (const closed_loop::Parameter& p : model_->true_parameters())
          if (b.name == p.name + "_hat" && static_cast<int>(p.value.size()) == b.size) truth = &p;
        for (int i = 0; i < b.size; ++i) {
          const int j = b.offset + i;
          if (b.name == "q") z(j) = Uniform(-M_PI, M_PI);
          else if (b.name == "qdot") z(j) = Uniform(-3.0, 3.0);
          else if (truth) z(j) = truth->value[i] * Uniform(0.2, 1.8);
          else if (b.name == "x_hat") z(j) = cam_->Position<double>(Eigen::Vector2d(z(0), z(1)))(i) + Uniform(-40.0, 40.0);
          else z(j) = b.scale * Uniform(-1.0, 1.0);
        }
        if (b.name == "theta_k_hat" && projection_.set.kind != control::ProjectionKind::kNone && !IntoOmega1(z, b.offset))
          redraw = true;
      }
      if (redraw) continue;
      model_->CalcStops(0.0, z.data(), g.data());
      if ((g.array() > 0.0).all()) return z;
    }
  }
  double DrawTime() { return Uniform(0.0, 10.0); }

 private:
  bool IntoOmega1(Eigen::VectorXd& z, int at) {
    const camera::ThetaK drawn = z.segment<4>(at), on = projection_.set.ProjectOnto(drawn, gamma_k_);
    const camera::ThetaK out = drawn == on ? camera::ThetaK(camera::ThetaK::Zero()) : camera::ThetaK((drawn - on).normalized());
    for (int tries = 0; tries < 20; ++tries) {
      const camera::ThetaK th = on + out * (projection_.set.width * 1.2 * Uniform(0.0, 1.0));
      if (projection_.set.F<double>(th) <= 1.0) {
        z.segment<4>(at) = th;
        return true;
      }
    }
    return false;
  }
  std::mt19937_64 rng_;
  control::ProjectionSetup projection_;
  camera::ThetaK gamma_k_;
  std::unique_ptr<closed_loop::Model> model_;
  std::unique_ptr<camera::FixedCamera> cam_;
};

inline constexpr int kRandomStates = 1000;

}  // namespace atc::testing

namespace atc::testing {

/// Index of figure `name` of a model (-1 if it has none).
inline int FigureIndex(const closed_loop::Model& m, const std::string& name) {
  for (size_t i = 0; i < m.figures().size(); ++i)
    if (m.figures()[i] == name) return static_cast<int>(i);
  return -1;
}
/// Figure `name` of a run of model m (NaN if the model has none).
inline double Figure(const closed_loop::Model& m, const experiment::RunSummary& s, const std::string& name) {
  const int i = FigureIndex(m, name);
  return i < 0 || i >= static_cast<int>(s.figures.size()) ? NAN : s.figures[i];
}
/// The slice of that name among `slices` (a test failure if there is none).
inline const closed_loop::Slice& SliceNamed(const std::vector<closed_loop::Slice>& slices, const std::string& name) {
  for (const closed_loop::Slice& s : slices)
    if (s.name == name) return s;
  static const closed_loop::Slice none{"(none)", 0, 0, "", 1.0};
  ADD_FAILURE() << "no slice named " << name;
  return none;
}
/// Every value of block `name` over all samples of a log, sample by sample.
inline std::vector<double> BlockValues(const closed_loop::Model& m, const experiment::SampleLog& log,
                                       const std::string& name) {
  const closed_loop::Slice& b = SliceNamed(m.blocks(), name);
  std::vector<double> out;
  for (int k = 0; k < log.samples(); ++k) out.insert(out.end(), log.state(k) + b.offset, log.state(k) + b.offset + b.size);
  return out;
}
/// Every value of channel `name` over all samples of a log.
inline std::vector<double> ChannelValues(const closed_loop::Model& m, const experiment::SampleLog& log,
                                         const std::string& name) {
  const closed_loop::Slice& c = SliceNamed(m.channels(), name);
  std::vector<double> out;
  for (int k = 0; k < log.samples(); ++k)
    out.insert(out.end(), log.channel(k) + c.offset, log.channel(k) + c.offset + c.size);
  return out;
}

}  // namespace atc::testing
