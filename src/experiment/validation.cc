// Validate: the physics and settings a configuration must satisfy, each refusal naming its key.
#include "atc/experiment/config.h"

#include <algorithm>
#include <cmath>
#include <cfloat>
#include <set>

#include "atc/experiment/registry.h"
#include "atc/experiment/sweep.h"

#include "config_internal.h"

namespace atc::experiment {
using namespace detail;
namespace {

std::string Get(const Config& c, const std::string& key) { return FindKey(key)->get(c); }

/// What a sweep's file holds once for all its runs: the state's blocks, the channels, the stops
/// and the figures.
std::string Shape(const closed_loop::Model& m) {
  std::string out;
  for (const auto* slices : {&m.blocks(), &m.channels()})
    for (const closed_loop::Slice& s : *slices) out += s.name + ":" + std::to_string(s.size) + " ";
  for (const closed_loop::Stop& s : m.stops()) out += s.status + " ";
  for (const std::string& f : m.figures()) out += f + " ";
  return out;
}

/// The grids of [sweep]: the total of runs within sweep.runs' limit, and no grid value that
/// changes what the file stores once (a projection adds channels and figures, for instance).
void ValidateGrids(const Config& c) {
  std::string grids;
  for (const SweptKey& s : c.sweep.keys) {
    if (s.distribution != SweptKey::Distribution::kGrid) continue;
    grids += (grids.empty() ? "" : ", ") + s.key;
    // An empty list (trajectory.u_sines unset) has no element to take the values.
    if (s.words.empty() && ParseList(s.key, FindKey(s.key)->get(c)).empty())
      Fail("sweep." + s.key, s.spec, s.key + " is empty here, so the grid has no element to set; give " + s.key + " first");
  }
  if (grids.empty()) return;
  const double points = GridPoints(c);
  if (points * static_cast<double>(c.sweep.runs) > 1e9)
    Fail("sweep.runs", Get(c, "sweep.runs"),
         "the grids (" + grids + ") have " + FormatDouble(points) + " points, times sweep.runs draws is more than "
         "1e9 runs; use fewer grid values or draws");
  const std::string shape = Shape(*FindControllerType(c.controller.type).make(c));
  for (const SweptKey& s : c.sweep.keys) {
    if (s.distribution != SweptKey::Distribution::kGrid) continue;
    const KeySpec* k = FindKey(s.key);
    for (size_t i = 0; i < s.grid.size(); ++i) {
      Config v = c;
      std::string value = s.words.empty() ? FormatDouble(s.grid[i]) : s.words[i];
      try {
        if (s.words.empty() && !s.factor) {
          // Every element at this value: the shape cannot depend on which element has it.
          const size_t n = ParseList(s.key, k->get(c)).size();
          std::string all;
          for (size_t e = 0; e < n; ++e) all += (e ? " " : "") + value;
          if (n > 0) k->set(v, s.key, all);
        } else if (!s.words.empty()) {
          k->set(v, s.key, value);
        }
        if (Shape(*FindControllerType(v.controller.type).make(v)) != shape)
          Fail("sweep." + s.key, s.spec,
               "'" + value + "' gives runs other states, channels or figures than the base " + s.key + " = " +
                   k->get(c) + ", and a sweep's file stores one set (set " + s.key +
                   " to a grid value of the same shape, or run one sweep per value)");
      } catch (const ConfigError& e) {
        if (std::string(e.what()).rfind("sweep." + s.key + " = ", 0) == 0) throw;
        // A value the run's own validation refuses: recorded per run, as a refused draw is.
      }
    }
  }
}

// ---- issue 27 (arkode): solver.method and solver.rk_table
/// What applies to which method: max_order to CVODE's, rk_table to ARKODE's (one of the
/// method's own tables), stab_lim_det to bdf.
void ValidateMethod(const Config& c) {
  const SolverConfig& s = c.solver;
  using M = solver::Method;
  const bool cvode = s.method == M::kBdf || s.method == M::kAdams;
  if (cvode) {
    const int order_max = s.method == M::kBdf ? 5 : 12;
    Require(s.max_order >= 0 && s.max_order <= order_max, "solver.max_order", Get(c, "solver.max_order"),
            "must be in [0, " + std::to_string(order_max) + "] for this method");
  } else {
    Require(s.max_order == 0, "solver.max_order", Get(c, "solver.max_order"),
            std::string("applies to solver.method = bdf or adams; ") + solver::MethodName(s.method) +
                " takes its order from its Butcher table (solver.rk_table); allowed: 0");
  }
  if (!s.keep_jacobian_at_restart && s.method != M::kDirk && s.method != M::kAuto)
    RefuseKey(c, "solver.jacobian_at_restart",
              std::string("applies to solver.method = dirk (or auto), not ") + solver::MethodName(s.method) +
                  " (CVODE evaluates a new Jacobian after every restart; erk has none); allowed: keep");
  if (s.rk_table != "default") {
    if (s.method != M::kErk && s.method != M::kDirk)
      RefuseKey(c, "solver.rk_table", std::string("applies to solver.method = erk or dirk, not ") +
                                          solver::MethodName(s.method) + "; allowed: default");
    const std::vector<std::string>& names = solver::RkTableNames(s.method);
    if (std::find(names.begin(), names.end(), s.rk_table) == names.end()) {
      std::string allowed = "default";
      for (const std::string& n : names) allowed += ", " + n;
      RefuseKey(c, "solver.rk_table",
                std::string("is not a table of solver.method = ") + solver::MethodName(s.method) + "; allowed: " + allowed);
    }
  }
}

// ---- end of issue 27's checks

/// The effects (EffectsConfig): signs and finiteness, what needs a sampled camera, the times
/// within the run, and what applies to some laws only (the registry's declarations).
void ValidateEffects(const Config& c, const ControllerType& type) {
  const EffectsConfig& e = c.effects;
  auto nonnegative = [&](const char* key, const double* v, int n, const std::string& off) {
    for (int i = 0; i < n; ++i)
      if (!(v[i] >= 0.0 && std::isfinite(v[i])))
        Fail(key, Get(c, key), std::string(n == 1 ? "must be" : "every entry must be") + " >= 0 and finite (0: " + off + ")");
  };
  nonnegative("camera.fps", &e.fps, 1, "continuous");
  nonnegative("camera.latency", &e.latency, 1, "none");
  nonnegative("camera.latency_frames", &e.latency_frames, 1, "none");
  nonnegative("camera.pixel_noise", &e.pixel_noise, 1, "none");
  nonnegative("actuator.tau_max", e.tau_max.data(), 2, "no limit on that joint");
  nonnegative("actuator.rate_hz", &e.rate_hz, 1, "continuous");
  nonnegative("robot.friction_viscous", e.friction_viscous.data(), 2, "none");
  nonnegative("robot.friction_coulomb", e.friction_coulomb.data(), 2, "none");
  Require(e.friction_smoothing > 0.0 && std::isfinite(e.friction_smoothing), "robot.friction_smoothing",
          Get(c, "robot.friction_smoothing"), "must be > 0 and finite");
  nonnegative("robot.payload_mass", &e.payload_mass, 1, "none");
  nonnegative("robot.payload_time", &e.payload_time, 1, "from the start");

  // What acts on frames needs frames: with camera.fps = 0 the camera is continuous and exact.
  auto sampled = [&](const char* key, bool on, const char* what) {
    if (on && !e.camera_sampled())
      RefuseKey(c, key, std::string(what) + " needs camera.fps > 0 (camera.fps = 0 is the continuous, exact camera)");
  };
  sampled("camera.latency", e.latency > 0.0, "a latency");
  sampled("camera.latency_frames", e.latency_frames > 0.0, "a latency");
  sampled("camera.pixel_noise", e.pixel_noise > 0.0, "pixel noise");
  sampled("camera.quantize", e.quantize, "quantization");
  sampled("camera.velocity", e.velocity == EffectsConfig::Velocity::kDifference, "a difference of frames");
  sampled("camera.innovation", e.innovation == EffectsConfig::Innovation::kDelayMatched, "a delay-matched innovation");

  Require(e.latency < c.solver.t_final, "camera.latency", Get(c, "camera.latency"),
          "must be smaller than solver.t_final (" + Get(c, "solver.t_final") + " s)");
  Require(e.total_latency() < c.solver.t_final, "camera.latency_frames", Get(c, "camera.latency_frames"),
          "with camera.latency, the latency (" + std::to_string(e.total_latency()) + " s) must be smaller than solver.t_final (" +
              Get(c, "solver.t_final") + " s)");
  if (e.payload())
    Require(e.payload_time < c.solver.t_final, "robot.payload_time", Get(c, "robot.payload_time"),
            "must be smaller than solver.t_final (" + Get(c, "solver.t_final") + " s) when robot.payload_mass > 0");

  // What applies to some laws only, by what the registry declares of them.
  auto laws = [](bool ControllerType::*flag) {
    std::string out;
    for (const ControllerType& t : Registry())
      if (t.*flag) out += (out.empty() ? "" : ", ") + t.name;
    return out;
  };
  if (e.innovation == EffectsConfig::Innovation::kDelayMatched && !type.observer)
    RefuseKey(c, "camera.innovation",
              "applies to a law with an observer (controller.type = " + laws(&ControllerType::observer) + "), not " +
                  type.name + "; allowed: naive");
  if (e.velocity == EffectsConfig::Velocity::kDifference && !type.needs_image_velocity)
    RefuseKey(c, "camera.velocity",
              "applies to a law that uses the image velocity x' (controller.type = " +
                  laws(&ControllerType::needs_image_velocity) + "), not " + type.name + "; allowed: exact");
}

}  // namespace

void Validate(const Config& c) {
  auto positive = [&](const char* key, double v) { Require(v > 0.0, key, Get(c, key), "must be > 0"); };
  auto positive_all = [&](const char* key, const auto& v) {
    for (int i = 0; i < static_cast<int>(v.size()); ++i)
      Require(v[i] > 0.0, key, Get(c, key), "every entry must be > 0");
  };
  for (const char* key : {"robot.m1", "robot.m2", "robot.l1", "robot.l2", "robot.lc1", "robot.lc2",
                          "robot.I1", "robot.I2"})
    positive(key, ParseScalar(key, Get(c, key)));
  Require(c.robot.g >= 0.0, "robot.g", Get(c, "robot.g"), "must be >= 0");
  positive("camera.v1", c.camera.v1);
  positive("camera.v2", c.camera.v2);
  positive_all("initial.theta_d_hat", c.initial.theta_d_hat);
  positive_all("initial.theta_k_hat", c.initial.theta_k_hat);

  const SolverConfig& s = c.solver;
  Require(s.rtol > 0.0 && s.rtol < 1.0, "solver.rtol", Get(c, "solver.rtol"), "must be in (0, 1)");
  positive_all("solver.atol", s.atol);
  Require(s.t_final > 0.0 && s.t_final <= 1e6, "solver.t_final", Get(c, "solver.t_final"), "must be in (0, 1e6] s");
  Require(s.max_step >= 0.0, "solver.max_step", Get(c, "solver.max_step"), "must be >= 0 (0: no limit)");
  Require(s.initial_step >= 0.0, "solver.initial_step", Get(c, "solver.initial_step"), "must be >= 0 (0: CVODE's estimate)");
  ValidateMethod(c);
  Require(s.max_steps > 0, "solver.max_steps", Get(c, "solver.max_steps"), "must be > 0");
  Require(s.jac_eval_frequency >= 0, "solver.jac_eval_frequency", Get(c, "solver.jac_eval_frequency"),
          "must be >= 0 (0: CVODE's default)");
  Require(s.lsetup_frequency >= 0, "solver.lsetup_frequency", Get(c, "solver.lsetup_frequency"),
          "must be >= 0 (0: CVODE's default)");
  Require(s.nonlin_conv_coef >= 0.0 && s.nonlin_conv_coef < 1.0, "solver.nonlin_conv_coef",
          Get(c, "solver.nonlin_conv_coef"), "must be in [0, 1) (0: CVODE's default)");
  Require(!s.stab_lim_det || s.method == solver::Method::kBdf, "solver.stab_lim_det", Get(c, "solver.stab_lim_det"),
          "applies to solver.method = bdf only");
  // The stop rules compare squares (|det J^|^2 with (det_threshold |det J(q(0))|)^2, |q'|^2 with
  // qdot_max^2): a threshold whose square underflows to 0 or overflows to inf silently stops
  // nothing (solver.qdot_max = 1e-300 used to be accepted and never stopped a run).
  Require(s.det_threshold == 0.0 || (s.det_threshold >= 1e-12 && s.det_threshold < 1.0), "solver.det_threshold",
          Get(c, "solver.det_threshold"), "must be 0 (no singularity stop) or in [1e-12, 1)");
  Require(s.qdot_max >= 1e-6 && s.qdot_max <= 1e12, "solver.qdot_max", Get(c, "solver.qdot_max"),
          "must be in [1e-6, 1e12] rad/s (its square must stay a normal number)");
  positive("output.rate_hz", c.output.rate_hz);
  positive("output.converged_px", c.output.converged_px);
  const double samples = std::floor(s.t_final * c.output.rate_hz + 1e-9) + 1.0;
  Require(samples >= 2.0, "output.rate_hz", Get(c, "output.rate_hz"), "must give at least 2 samples over solver.t_final");
  Require(samples <= 1e7, "output.rate_hz", Get(c, "output.rate_hz"),
          "solver.t_final * output.rate_hz must be at most 1e7 samples");

  const TrajectoryConfig& t = c.trajectory;
  for (const char* key : {"trajectory.u_sines", "trajectory.v_sines"}) {
    const std::vector<double>& v = key[11] == 'u' ? t.u_sines : t.v_sines;
    Require(v.size() % 3 == 0, key, Get(c, key), "expected triples 'amplitude omega phase'");
    Require(v.size() / 3 <= static_cast<size_t>(control::DesiredTrajectory::kMaxTerms), key, Get(c, key),
            "at most 8 terms");
  }

  Require(c.sweep.runs >= 0 && c.sweep.runs <= 1000000000L, "sweep.runs", Get(c, "sweep.runs"), "must be in [0, 1e9]");

  const ControllerType& type = FindControllerType(c.controller.type);
  ValidateEffects(c, type);
  auto uses = [&](const std::string& key) {
    const std::string gain = key.substr(key.find('.') + 1);
    for (const std::string& k : type.keys)
      if (k == gain) return true;
    return gain == "type" || gain == "allow_unstable_gains" || gain == "mutation";
  };
  std::string its_keys;
  for (const std::string& k : type.keys) its_keys += (its_keys.empty() ? "" : ", ") + k;
  auto refuse_unused = [&](const std::string& key, const std::string& how) {
    throw ConfigError(how + key + " is not a key of controller.type = " + type.name + " (its keys: " + its_keys + ")");
  };
  for (const std::string& key : c.explicit_keys)
    if (!uses(key)) refuse_unused(key, "");
  for (const SweptKey& sk : c.sweep.keys)
    if (Section(sk.key) == "controller" && !uses(sk.key)) refuse_unused(sk.key, "sweep.");
  if (c.controller.mutation != "none") {
    std::string allowed = "none";
    bool known = false;
    const bool projected = c.controller.projection != "none";
    for (const std::string& m : type.mutations) {
      allowed += ", " + m + (type.projection_mutations.empty() ? "" : " (without a projection)");
      known = known || (m == c.controller.mutation && !projected);
    }
    for (const std::string& m : type.projection_mutations) {
      allowed += ", " + m + " (with a projection)";
      known = known || (m == c.controller.mutation && c.controller.projection != "none");
    }
    if (!known) RefuseKey(c, "controller.mutation", "allowed for " + type.name + ": " + allowed);
  }

  if (!(c.initial.qdot.norm() < s.qdot_max))
    Fail("initial.qdot", Get(c, "initial.qdot"), "|q'(0)| must be below solver.qdot_max (" + Get(c, "solver.qdot_max") + " rad/s)");

  // The true J at q(0).
  if (TrueDetJ0(c) < 1e-9 * c.camera.v1 * c.camera.v2 * c.robot.l1 * c.robot.l2)
    Fail("initial.q", Get(c, "initial.q"), "the arm is at a kinematic singularity (det J = 0)");

  // What only the law can check: its gains, its gain condition, its state at t = 0.
  type.validate(c);
  const std::unique_ptr<closed_loop::Model> model = MakeModel(c);  // refuses a testing mutation with effects
  size_t blocks = 0;  // the integrated ones: the held inputs of the loop with effects have no atol
  for (const closed_loop::Slice& b : model->blocks()) blocks += b.discrete ? 0 : 1;
  if (s.linear_solver == solver::LinearSolver::kFixed && model->integrated_size() > solver::kMaxFixedSize)
    Fail("solver.linear_solver", Get(c, "solver.linear_solver"),
         "fixed serves at most " + std::to_string(solver::kMaxFixedSize) + " states; " + type.name + " has " +
             std::to_string(model->integrated_size()) + " (use dense)");
  if (s.atol.size() != 1 && s.atol.size() != blocks)
    Fail("solver.atol", Get(c, "solver.atol"),
         "expected 1 number or " + std::to_string(blocks) + " (one per state block of " + type.name + ")");
  ValidateGrids(c);
}

// ---- issue 27 (arkode)
void RequireSensitivities(const Config& c, const std::string& command) {
  if (!solver::HasSensitivities(c.solver.method))
    RefuseKey(c, "solver.method",
              command + " needs CVODES' forward sensitivities, which solver.method = " +
                  solver::MethodName(c.solver.method) +
                  " cannot give (ARKODE 6.4.1 has none; auto may pick ARKODE); allowed: bdf, adams");
}
// ---- end of issue 27's refusal

std::string KeyValue(const Config& cfg, const std::string& key) { return Get(cfg, key); }

void RefuseKey(const Config& cfg, const std::string& key, const std::string& why) { Fail(key, Get(cfg, key), why); }

void RequirePositive(const Config& cfg, const std::string& key, const double* v, int n) {
  for (int i = 0; i < n; ++i)
    if (!(v[i] > 0.0)) Fail(key, Get(cfg, key), n == 1 ? "must be > 0" : "every entry must be > 0");
}

}  // namespace atc::experiment
