// Validate: the physics and settings a configuration must satisfy, each refusal naming its key.
#include "atc/experiment/config.h"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdio>
#include <limits>
#include <set>
#include <utility>
#include <vector>

#include "atc/experiment/law_modules.h"
#include "atc/experiment/events.h"
#include "atc/experiment/registry.h"
#include "atc/solver/integrator.h"
#include "atc/experiment/sweep.h"

#include "config_internal.h"

namespace atc::experiment {
using namespace detail;
namespace {

/// The range of the arm's and the camera's constants (ValidateMagnitudes).
constexpr double kMinMagnitude = 1e-9, kMaxMagnitude = 1e9;
/// A trajectory point must be reachable with |sin q2| at least this (ValidateTrajectory): |det J|
/// at least 5 % of its largest value v1 v2 l1 l2 (q2 at least 2.9 degrees from straight or folded).
constexpr double kReachSinMargin = 0.05;
/// The path check clears an interval once cos q2 can move by less than this within it.
constexpr double kReachTolerance = 1e-4;
constexpr long kReachEvaluations = 1000000;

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
  if (points * static_cast<double>(c.sweep.runs) > static_cast<double>(kMaxRuns))
    Fail("sweep.runs", Get(c, "sweep.runs"),
         "the grids (" + grids + ") have " + FormatDouble(points) + " points, times sweep.runs draws is more than " +
             kMaxRunsText + " runs; use fewer grid values or draws");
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

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

/// What the event loop of the effects (events.h) can carry, docs/input-ranges.md:
///   - frames and ticks at least kMinEventSpacing (1 + t_final) apart, 1000 times the tolerance
///     1e-12 (1 + t) within which two times are one instant (closer frames were captured after
///     their own delivery: an internal error);
///   - each delivery and each tick stops the integrator, so costs at least one step of the run's
///     budget: (t_final - L) fps deliveries and t_final rate_hz ticks, each at most
///     solver.max_steps (a run beyond it cannot finish, and used to count ticks for hours);
///   - at most kMaxFramesInFlight frames in flight (the ring of frames, per run and thread,
///     RunBytes: 987 MB were allocated under a 100 MiB budget).
void ValidateEventLoop(const Config& c) {
  const EffectsConfig& e = c.effects;
  const double t_final = c.solver.t_final, spacing = kMinEventSpacing * (1.0 + t_final);
  const double steps = static_cast<double>(c.solver.max_steps);
  const std::string tf = " with solver.t_final = " + Get(c, "solver.t_final") + " s";
  if (e.fps > 0.0) {
    Require(1.0 / e.fps >= spacing, "camera.fps", Get(c, "camera.fps"),
            "frames must be at least 1e-9 (1 + solver.t_final) = " + Num(spacing) +
                " s apart (1000 times the event tolerance 1e-12 (1 + t)): at most " + Num(1.0 / spacing) + " Hz" + tf);
    const double deliveries = (t_final - e.total_latency()) * e.fps;
    Require(deliveries <= steps, "camera.fps", Get(c, "camera.fps"),
            "the run delivers about " + Num(deliveries) + " frames, and each stops the solver for at least one step: "
            "more than solver.max_steps = " + Get(c, "solver.max_steps") + " (at most " + Num(steps / t_final) + " Hz" + tf +
                "; or raise solver.max_steps)");
    const double in_flight = Events::RingFrames(c);
    if (in_flight > kMaxFramesInFlight) {
      const char* key = e.latency_frames > 0.0 ? "camera.latency_frames" : "camera.latency";
      Fail(key, Get(c, key),
           "with camera.fps = " + Get(c, "camera.fps") + " Hz, " + Num(in_flight) + " frames are in flight (latency x fps), "
           "more than the " + Num(kMaxFramesInFlight) + " the ring of frames may hold (" +
               Num(Events::RingBytes(c) / 1e9) + " GB per run and thread)");
    }
  }
  if (e.rate_hz > 0.0) {
    Require(1.0 / e.rate_hz >= spacing, "actuator.rate_hz", Get(c, "actuator.rate_hz"),
            "torque ticks must be at least 1e-9 (1 + solver.t_final) = " + Num(spacing) +
                " s apart (1000 times the event tolerance 1e-12 (1 + t)): at most " + Num(1.0 / spacing) + " Hz" + tf);
    const double ticks = t_final * e.rate_hz;
    Require(ticks <= steps, "actuator.rate_hz", Get(c, "actuator.rate_hz"),
            "the run has about " + Num(ticks) + " torque ticks, and each stops the solver for at least one step: more than "
            "solver.max_steps = " + Get(c, "solver.max_steps") + " (at most " + Num(steps / t_final) + " Hz" + tf +
                "; or raise solver.max_steps)");
  }
}

/// The arm's and the camera's constants (docs/input-ranges.md): within [1e-9, 1e9] in their
/// units, so that every product the model forms of them stays a normal, finite number: theta_k
/// = v_i l_j, theta_d (m l^2, m l g), det J = v1 v2 l1 l2 sin q2, and the stop test's square of
/// det J (eight factors: within 1e+-72). l1 = l2 = 1e-200 used to underflow det J(q(0)) to 0 and
/// the singularity check with it (0 < 0), so a singular arm was accepted.
void ValidateMagnitudes(const Config& c) {
  for (const char* key : {"robot.m1", "robot.m2", "robot.l1", "robot.l2", "robot.lc1", "robot.lc2", "robot.I1",
                          "robot.I2", "camera.v1", "camera.v2"}) {
    const double v = ParseScalar(key, Get(c, key));
    Require(v >= kMinMagnitude && v <= kMaxMagnitude, key, Get(c, key),
            "must be in [1e-9, 1e9] (products of the arm's and the camera's constants must stay finite and nonzero)");
  }
  Require(c.robot.g <= kMaxMagnitude, "robot.g", Get(c, "robot.g"), "must be in [0, 1e9]");
}

/// A projection's set (docs/input-ranges.md): its corners, floors and ratios at most 1e9 and its
/// width eps in [1e-9, 1e9] px/rad, so that the guaranteed bound (products of two entries of
/// Omega1, which reaches eps (1 + ln n / 10) beyond the set) and the set function (offsets over
/// eps) are finite. Positivity and the rest are the law's checks (ValidateProjection).
void ValidateProjectionRanges(const Config& c) {
  const ControllerConfig& k = c.controller;
  const std::string why = "every entry must be at most 1e9 (the projection's guaranteed bound multiplies two of them)";
  auto at_most = [&](const char* key, const double* v, int n) {
    for (int i = 0; i < n; ++i) Require(v[i] <= kMaxMagnitude, key, Get(c, key), why);
  };
  if (k.projection == "box") {
    at_most("controller.theta_k_min", k.theta_k_min.data(), 4);
    at_most("controller.theta_k_max", k.theta_k_max.data(), 4);
  } else if (k.projection == "ratio_wedge") {
    at_most("controller.link_ratio", k.link_ratio.data(), 2);
    at_most("controller.theta_k_floor", k.theta_k_floor.data(), 2);
  }
  const double w = k.projection_width;
  if (w > 0.0)
    Require(w >= kMinMagnitude && w <= kMaxMagnitude, "controller.projection_width", Get(c, "controller.projection_width"),
            "must be in [1e-9, 1e9] px/rad (the set function divides by it, its guaranteed bound reaches it beyond the set)");
}

/// Where x_d may go: the image of the annulus |l1 - l2| <= |p| <= l1 + l2 under the camera map
/// x = diag(v1, v2) p + x0, less a margin around its edges, where the arm reaching x_d is
/// stretched or folded (sin q2 = 0) and J is singular: the point must be reachable with
/// |sin q2| >= kReachSinMargin, that is cos q2 = (|p|^2 - l1^2 - l2^2) / (2 l1 l2) within
/// +-sqrt(1 - margin^2).
struct Reach {
  double l1, l2, v1, v2, x01, x02, cos_max;
  explicit Reach(const Config& c)
      : l1(c.robot.l1), l2(c.robot.l2), v1(c.camera.v1), v2(c.camera.v2), x01(c.camera.x0(0)), x02(c.camera.x0(1)),
        cos_max(std::sqrt(1.0 - kReachSinMargin * kReachSinMargin)) {}
  /// cos q2 of the pose that puts the tip at image point x.
  double CosQ2(const Eigen::Vector2d& x) const {
    const double p1 = (x(0) - x01) / v1, p2 = (x(1) - x02) / v2;
    return (p1 * p1 + p2 * p2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
  }
  bool Inside(const Eigen::Vector2d& x) const { return std::fabs(CosQ2(x)) <= cos_max; }
  /// Whether every p of the box [a1, b1] x [a2, b2] is within the reach: its nearest and farthest
  /// points from the base within the annulus.
  bool BoxInside(double a1, double b1, double a2, double b2) const {
    const double n1 = std::max(a1, std::min(0.0, b1)), n2 = std::max(a2, std::min(0.0, b2));
    const double f1 = std::max(std::fabs(a1), std::fabs(b1)), f2 = std::max(std::fabs(a2), std::fabs(b2));
    const double near2 = n1 * n1 + n2 * n2, far2 = f1 * f1 + f2 * f2, k = 2.0 * l1 * l2;
    return std::fabs((near2 - l1 * l1 - l2 * l2) / k) <= cos_max && std::fabs((far2 - l1 * l1 - l2 * l2) / k) <= cos_max;
  }
  /// "the arm reaches |l1 - l2| <= |p| <= l1 + l2 ...".
  std::string Range() const {
    // |p|^2 = l1^2 + l2^2 + 2 l1 l2 cos q2, at cos q2 = +-cos_max.
    const double lo = std::sqrt(std::max(0.0, l1 * l1 + l2 * l2 - 2 * l1 * l2 * cos_max));
    const double hi = std::sqrt(l1 * l1 + l2 * l2 + 2 * l1 * l2 * cos_max);
    return "the arm reaches |l1 - l2| = " + Num(std::fabs(l1 - l2)) + " m <= |p| <= l1 + l2 = " + Num(l1 + l2) +
           " m, less the margin |sin q2| >= " + Num(kReachSinMargin) + " at its singular edges: |p| in [" + Num(lo) +
           ", " + Num(hi) + "] m, with p = diag(1/v1, 1/v2) (x_d - x0)";
  }
  /// "x_d = (X, Y) px is the tip at |p| = R m, outside the reach: ...".
  std::string Describe(const Eigen::Vector2d& x) const {
    const double p1 = (x(0) - x01) / v1, p2 = (x(1) - x02) / v2;
    return "x_d = (" + Num(x(0)) + ", " + Num(x(1)) + ") px is the tip at |p| = " + Num(std::hypot(p1, p2)) +
           " m, outside the reach: " + Range();
  }
};

/// The trajectory's keys and path: keys of a type the configuration never takes are refused,
/// `sines` needs a term, and x_d(t) stays within the arm's reach over [0, t_final] (Reach).
/// The path is checked by bisection of [0, t_final] with a bound on the rate of cos q2 along it,
/// |d cos q2 / dt| <= |p| |p'| / (l1 l2) (the terms' amplitudes and a omega give the bounds of
/// |p| and |p'|): an interval is cleared when its midpoint's cos q2 is within the band by more
/// than the bound allows it to move, or when it can move by less than kReachTolerance; a
/// midpoint outside is refused with its time. At most kReachEvaluations evaluations.
void ValidateTrajectory(const Config& c) {
  const TrajectoryConfig& t = c.trajectory;
  const std::set<std::string> types = TrajectoryTypes(c);
  auto type_list = [&] {
    std::string out;
    for (const std::string& ty : types) out += (out.empty() ? "" : ", ") + ty;
    return out;
  };
  auto refuse_other = [&](const std::string& key, const std::string& shown, const std::string& value) {
    Fail(shown, value,
         std::string("is read by trajectory.type = ") + TrajectoryKeyType(key) + " only, and this configuration's " +
             (types.size() == 1 ? "is " : "are ") + type_list() + " (leave it out, or set trajectory.type)");
  };
  for (const KeySpec& k : ConfigKeys())
    if (TrajectoryKeyType(k.name) != nullptr && !types.count(TrajectoryKeyType(k.name)) && OtherTrajectoryKeyRefused(c, k.name))
      refuse_other(k.name, k.name, Get(c, k.name));
  for (const SweptKey& sk : c.sweep.keys)
    if (TrajectoryKeyType(sk.key) != nullptr && !types.count(TrajectoryKeyType(sk.key)))
      refuse_other(sk.key, "sweep." + sk.key, sk.spec);
  // (A grid over an empty list of terms is refused by ValidateGrids, naming the grid.)
  bool terms_swept = false;
  for (const SweptKey& sk : c.sweep.keys) terms_swept |= sk.key == "trajectory.u_sines" || sk.key == "trajectory.v_sines";
  if (t.type == "sines" && t.u_sines.empty() && t.v_sines.empty() && !terms_swept)
    Fail("trajectory.u_sines", "", "trajectory.type = sines needs at least one term in trajectory.u_sines or "
                                   "trajectory.v_sines (triples 'amplitude omega phase'); for a constant x_d use "
                                   "trajectory.type = setpoint");

  const Reach reach(c);
  const control::DesiredTrajectory path = MakeTrajectory(t);
  // Bounds over all t of |x_d - offset| and |x_d'| per axis, from the terms.
  double amp[2] = {0, 0}, rate[2] = {0, 0};
  for (int axis = 0; axis < 2; ++axis)
    for (int j = 0; j < path.term_count(axis); ++j) {
      amp[axis] += std::fabs(path.term(axis, j).amplitude);
      rate[axis] += std::fabs(path.term(axis, j).amplitude * path.term(axis, j).omega);
    }
  const Eigen::Vector2d o = path.offset();
  // The key named: the constant part if it is outside the reach itself, else the moving part.
  const bool centre_inside = reach.Inside(o);
  const char* path_key = t.type == "setpoint" ? "trajectory.point"
                         : t.type == "circle" ? (centre_inside ? "trajectory.radius" : "trajectory.center")
                         : !centre_inside ? "trajectory.offset"
                         : !t.u_sines.empty() ? "trajectory.u_sines" : "trajectory.v_sines";
  if (amp[0] == 0.0 && amp[1] == 0.0) {  // a set point, or terms of zero amplitude
    if (!centre_inside) Fail(path_key, Get(c, path_key), reach.Describe(o));
    return;
  }
  const double p_max = std::hypot((std::fabs(o(0) - reach.x01) + amp[0]) / reach.v1,
                                  (std::fabs(o(1) - reach.x02) + amp[1]) / reach.v2);
  const double pd_max = std::hypot(rate[0] / reach.v1, rate[1] / reach.v2);
  const double lipschitz = p_max * pd_max / (reach.l1 * reach.l2);  // of cos q2 along the path
  if (!std::isfinite(lipschitz))
    Fail(path_key, Get(c, path_key), "the path's bounds (amplitude times omega) are not finite numbers");
  // The whole box offset +- amplitudes within the reach: every x_d(t) is (the usual case).
  if (reach.BoxInside((o(0) - amp[0] - reach.x01) / reach.v1, (o(0) + amp[0] - reach.x01) / reach.v1,
                      (o(1) - amp[1] - reach.x02) / reach.v2, (o(1) + amp[1] - reach.x02) / reach.v2))
    return;
  const double T = c.solver.t_final;
  auto refuse_at = [&](double time) {
    const Eigen::Vector2d x = path.Evaluate(time).x;
    Fail(path_key, Get(c, path_key), "at t = " + Num(time) + " s, " + reach.Describe(x));
  };
  if (!reach.Inside(path.Evaluate(0.0).x)) refuse_at(0.0);
  // Depth first, earlier halves first, looking only before the earliest point found outside: the
  // refusal names the first time x_d leaves the reach (to within kReachTolerance).
  double earliest = reach.Inside(path.Evaluate(T).x) ? std::numeric_limits<double>::infinity() : T;
  std::vector<std::pair<double, double>> todo = {{0.0, T}};
  long evaluations = 0;
  while (!todo.empty()) {
    const auto [a, b] = todo.back();
    todo.pop_back();
    if (a >= earliest) continue;
    const double m = 0.5 * (a + b), move = lipschitz * 0.5 * (b - a);
    if (!(a < m && m < b)) continue;  // the interval is one double wide
    if (++evaluations > kReachEvaluations) {
      if (std::isfinite(earliest)) break;
      Fail(path_key, Get(c, path_key),
           "x_d(t) comes so close to the edge of the arm's reach so often over solver.t_final, or moves so fast "
           "(|d cos q2 / dt| up to " + Num(lipschitz) + "/s), that " + Num(kReachEvaluations) +
               " evaluations cannot check it; keep it further inside: " + reach.Range());
    }
    const double cm = reach.CosQ2(path.Evaluate(m).x);
    if (!(std::fabs(cm) <= reach.cos_max)) {
      earliest = m;
      todo.push_back({a, m});  // an earlier one?
      continue;
    }
    if (std::fabs(cm) + move <= reach.cos_max || move <= kReachTolerance) continue;
    todo.push_back({m, b});
    todo.push_back({a, m});  // popped first
  }
  if (std::isfinite(earliest)) refuse_at(earliest);
}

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
  ValidateEventLoop(c);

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

void Validate(const Config& c) { ValidateAndMakeModel(c); }

// About 120 lines: the checks of every section in the order --help lists the keys, one
// Require per rule; each section's own checks that need more than a line are the functions above.
std::unique_ptr<closed_loop::Model> detail::ValidateAndMakeModel(const Config& c) {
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
  ValidateMagnitudes(c);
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
  ValidateTrajectory(c);

  Require(c.sweep.runs >= 0 && c.sweep.runs <= kMaxRuns, "sweep.runs", Get(c, "sweep.runs"),
          std::string("must be in [0, ") + kMaxRunsText + "]");

  const ControllerType& type =
      IsBuiltInLaw(c.controller.type) ? FindControllerType(c.controller.type) : LoadLaw(c.controller.type, c.controller.law_path);
  ValidateEffects(c, type);
  auto uses = [&](const std::string& key) {
    const std::string gain = key.substr(key.find('.') + 1);
    for (const std::string& k : type.keys)
      if (k == gain) return true;
    return gain == "type" || gain == "allow_unstable_gains" || gain == "mutation" || gain == "law_path";
  };
  std::string its_keys;
  for (const std::string& k : type.keys) its_keys += (its_keys.empty() ? "" : ", ") + k;
  auto refuse_unused = [&](const std::string& key, const std::string& how) {
    throw ConfigError(how + key + " is not a key of controller.type = " + type.name + " (its keys: " + its_keys + ")");
  };
  for (const std::string& key : c.explicit_keys)
    if (Section(key) == "controller" && !uses(key)) refuse_unused(key, "");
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
  if (c.controller.projection != "none") ValidateProjectionRanges(c);
  type.validate(c);
  if (c.controller.projection != "none") {
    // The law's check wants the bound > 0; a bound that overflowed to +inf (a width of 1e200
    // used to be accepted, and the file recorded det_bound = inf) guarantees nothing either.
    const double bound = detail::ProjectionDetBound(c);
    if (!std::isfinite(bound))
      RefuseKey(c, "controller.projection_width",
                "the set's guaranteed lower bound of |det J^| on the band is " + Num(bound) +
                    ", not a finite number: the set guarantees nothing (docs/input-ranges.md)");
  }
  std::unique_ptr<closed_loop::Model> model = MakeModel(c);  // refuses a testing mutation with effects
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
  return model;
}

// ---- issue 27 (arkode)
const char* MethodWord(solver::Method m) { return solver::MethodName(m); }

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
