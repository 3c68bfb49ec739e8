// The key table (every key: its name, unit, help, parser and formatter), the swept keys, ToIni.
#include "atc/experiment/config.h"

#include <algorithm>
#include <iterator>
#include <set>
#include <sstream>
#include <utility>

#include "atc/experiment/law_modules.h"
#include "atc/experiment/registry.h"
#include "atc/solver/integrator.h"

#include "config_internal.h"

namespace atc::experiment {
using namespace detail;
namespace {

template <typename Vec> void Assign(Vec& dst, const std::vector<double>& src) {
  for (int i = 0; i < static_cast<int>(src.size()); ++i) dst[i] = src[i];
}

// Field accessors, one macro per value type, so that the key table below stays one line a key.
#define ATC_SCALAR(NAME, FIELD, UNIT, HELP)                                                    \
  KeySpec {                                                                                    \
    NAME, UNIT, HELP,                                                                          \
        [](Config& c, const std::string& k, const std::string& v) { c.FIELD = ParseScalar(k, v); }, \
        [](const Config& c) { return FormatDouble(c.FIELD); }                                  \
  }
#define ATC_INTEGER(NAME, FIELD, UNIT, HELP)                                                   \
  KeySpec {                                                                                    \
    NAME, UNIT, HELP,                                                                          \
        [](Config& c, const std::string& k, const std::string& v) { c.FIELD = ParseInteger(k, v); }, \
        [](const Config& c) { return std::to_string(c.FIELD); }, true                          \
  }
/// An int key in [LO, HI]; RANGE says so in the error.
#define ATC_BOUNDED_INT(NAME, FIELD, LO, HI, RANGE, UNIT, HELP)                                \
  KeySpec {                                                                                    \
    NAME, UNIT, HELP,                                                                          \
        [](Config& c, const std::string& k, const std::string& v) {                            \
          const long n = ParseInteger(k, v);                                                   \
          if (n < (LO) || n > (HI)) Fail(k, v, RANGE);                                         \
          c.FIELD = static_cast<int>(n);                                                       \
        },                                                                                     \
        [](const Config& c) { return std::to_string(c.FIELD); }, true                          \
  }
#define ATC_FIXED(NAME, FIELD, N, UNIT, HELP)                                                  \
  KeySpec {                                                                                    \
    NAME, UNIT, HELP,                                                                          \
        [](Config& c, const std::string& k, const std::string& v) { Assign(c.FIELD, ParseFixed(k, v, N)); }, \
        [](const Config& c) { return FormatVector(c.FIELD); }                                  \
  }
#define ATC_DIAG(NAME, FIELD, N, UNIT, HELP)                                                   \
  KeySpec {                                                                                    \
    NAME, UNIT, HELP,                                                                          \
        [](Config& c, const std::string& k, const std::string& v) { Assign(c.FIELD, ParseScalarOrN(k, v, N)); }, \
        [](const Config& c) { return FormatVector(c.FIELD); }                                  \
  }

}  // namespace

namespace detail {

const char* TrajectoryKeyType(const std::string& name) {
  static const std::pair<const char*, const char*> kOwners[] = {
      {"trajectory.center", "circle"}, {"trajectory.radius", "circle"},   {"trajectory.omega", "circle"},
      {"trajectory.point", "setpoint"}, {"trajectory.offset", "sines"},   {"trajectory.u_sines", "sines"},
      {"trajectory.v_sines", "sines"}};
  for (const auto& [key, type] : kOwners)
    if (name == key) return type;
  return nullptr;
}

bool OtherTrajectoryKeyRefused(const Config& cfg, const std::string& key) {
  for (const SweptKey& s : cfg.sweep.keys)
    if (s.key == "trajectory.type") {  // by value: the runs of a grid over types take several
      static const Config defaults;
      return FindKey(key)->get(cfg) != FindKey(key)->get(defaults);
    }
  return cfg.explicit_keys.count(key) > 0;
}

std::set<std::string> TrajectoryTypes(const Config& cfg) {
  std::set<std::string> types = {cfg.trajectory.type};
  for (const SweptKey& s : cfg.sweep.keys)
    if (s.key == "trajectory.type") types.insert(s.words.begin(), s.words.end());
  return types;
}

bool IsProjectionKey(const std::string& name) {
  for (const char* k : {"controller.projection", "controller.theta_k_min", "controller.theta_k_max", "controller.link_ratio",
                        "controller.theta_k_floor", "controller.projection_width", "controller.workspace_sin_q2"})
    if (name == k) return true;
  return false;
}

/// The table of every configuration key, in --help order. Long by nature: one entry per key
/// (its name, default, unit, help text and accessors), and nothing else.
std::vector<KeySpec> BuildKeys() {
  std::vector<KeySpec> k = {
      ATC_SCALAR("robot.m1", robot.m1, "kg", "mass of link 1"),
      ATC_SCALAR("robot.m2", robot.m2, "kg", "mass of link 2"),
      ATC_SCALAR("robot.l1", robot.l1, "m", "length of link 1"),
      ATC_SCALAR("robot.l2", robot.l2, "m", "length of link 2"),
      ATC_SCALAR("robot.lc1", robot.lc1, "m", "joint 1 to the centre of mass of link 1"),
      ATC_SCALAR("robot.lc2", robot.lc2, "m", "joint 2 to the centre of mass of link 2"),
      ATC_SCALAR("robot.I1", robot.I1, "kg m^2", "inertia of link 1 about its centre of mass"),
      ATC_SCALAR("robot.I2", robot.I2, "kg m^2", "inertia of link 2 about its centre of mass"),
      ATC_SCALAR("robot.g", robot.g, "m/s^2", "gravity"),
      ATC_FIXED("robot.friction_viscous", effects.friction_viscous, 2, "N m s/rad",
                "viscous joint friction b per joint, -b q' (no law models it; 0: none)"),
      ATC_FIXED("robot.friction_coulomb", effects.friction_coulomb, 2, "N m",
                "Coulomb joint friction c per joint, -c tanh(q' / robot.friction_smoothing) (no law models it; 0: none)"),
      ATC_SCALAR("robot.friction_smoothing", effects.friction_smoothing, "rad/s",
                 "joint speed s of the smoothed Coulomb term c tanh(q' / s), > 0"),
      ATC_SCALAR("robot.payload_mass", effects.payload_mass, "kg",
                 "point mass added at the tip from robot.payload_time on (no law models it; 0: none)"),
      ATC_SCALAR("robot.payload_time", effects.payload_time, "s",
                 "when robot.payload_mass is added, < solver.t_final"),
      ATC_SCALAR("camera.v1", camera.v1, "px/m", "horizontal scale factor"),
      ATC_SCALAR("camera.v2", camera.v2, "px/m", "vertical scale factor"),
      ATC_FIXED("camera.x0", camera.x0, 2, "px", "image offset (measured; never used by the controller)"),
      ATC_SCALAR("camera.fps", effects.fps, "Hz",
                 "frame rate: frame k is captured at k/fps, delivered at k/fps + camera.latency and held until the "
                 "next (0: continuous and exact, the paper's camera)"),
      ATC_SCALAR("camera.latency", effects.latency, "s", "capture to delivery of every frame (needs camera.fps > 0; 0: none)"),
      ATC_SCALAR("camera.latency_frames", effects.latency_frames, "frames",
                 "more latency, in frames of 1/camera.fps, added to camera.latency (needs camera.fps > 0; 0: none)"),
      ATC_SCALAR("camera.pixel_noise", effects.pixel_noise, "px",
                 "sigma of the Gaussian noise of a frame, per axis (needs camera.fps > 0; 0: none)"),
      KeySpec{"camera.quantize", "", "true | false: round every frame to whole pixels (needs camera.fps > 0)",
              [](Config& c, const std::string& key, const std::string& v) { c.effects.quantize = ParseBool(key, v); },
              [](const Config& c) { return std::string(c.effects.quantize ? "true" : "false"); }},
      KeySpec{"camera.innovation", "",
              "naive (x~ = x(t_k) - x^(t)) | delay_matched (x~ = x(t_k) - x^(t_k), x^ at the frame's capture time; "
              "yih_wu_2020, needs camera.fps > 0)",
              [](Config& c, const std::string& key, const std::string& v) {
                using I = EffectsConfig::Innovation;
                if (v == "naive") c.effects.innovation = I::kNaive;
                else if (v == "delay_matched") c.effects.innovation = I::kDelayMatched;
                else Fail(key, v, "allowed: naive, delay_matched");
              },
              [](const Config& c) {
                return std::string(c.effects.innovation == EffectsConfig::Innovation::kNaive ? "naive" : "delay_matched");
              }},
      KeySpec{"camera.velocity", "",
              "exact (x' = J(q, theta_k) q') | difference (the backward difference of the last two delivered frames; "
              "laws that use x', needs camera.fps > 0)",
              [](Config& c, const std::string& key, const std::string& v) {
                using V = EffectsConfig::Velocity;
                if (v == "exact") c.effects.velocity = V::kExact;
                else if (v == "difference") c.effects.velocity = V::kDifference;
                else Fail(key, v, "allowed: exact, difference");
              },
              [](const Config& c) {
                return std::string(c.effects.velocity == EffectsConfig::Velocity::kExact ? "exact" : "difference");
              }},
      KeySpec{"camera.noise_seed", "", "seed of camera.pixel_noise, an integer in [0, 9e15]: with sweep.seed and the run's draw it keys the noise",
              [](Config& c, const std::string& key, const std::string& v) {
                const double d = ParseScalar(key, v);
                if (d < 0 || d != std::floor(d) || d > 9.0e15) Fail(key, v, "expected an integer in [0, 9e15]");
                c.effects.noise_seed = static_cast<unsigned long long>(d);
              },
              [](const Config& c) { return std::to_string(c.effects.noise_seed); }, true},
      ATC_FIXED("actuator.tau_max", effects.tau_max, 2, "N m",
                "torque limit per joint, tau clipped to [-tau_max, tau_max] (0: no limit on that joint)"),
      ATC_SCALAR("actuator.rate_hz", effects.rate_hz, "Hz",
                 "torque update rate: tau computed at k/rate_hz and held until the next (0: continuous)"),
      KeySpec{"controller.type", "", "the control law (see the list of types below), or the name of a law module NAME.so (atc law build) on controller.law_path or ATC_LAW_PATH",
              [](Config& c, const std::string&, const std::string& v) {
                // A module is loaded by Validate, once controller.law_path is known too.
                c.controller.type = IsLawModuleName(v) && !IsBuiltInLaw(v) ? v : FindControllerType(v).name;
              },
              [](const Config& c) { return c.controller.type; }},
      KeySpec{"controller.law_path", "", "directories (':'-separated) searched for the law module controller.type.so before ATC_LAW_PATH; not written to a file's /config (its provenance records the module's path and hash)",
              [](Config& c, const std::string&, const std::string& v) { c.controller.law_path = v; },
              [](const Config& c) { return c.controller.law_path; }},
      ATC_SCALAR("controller.kp", controller.kp, "", "position gain (yih_wu_2020 (11))"),
      ATC_SCALAR("controller.kv", controller.kv, "", "velocity gain (yih_wu_2020 (11))"),
      ATC_SCALAR("controller.alpha", controller.alpha, "1/s", "reference gain (yih_wu_2020 (7))"),
      ATC_SCALAR("controller.lambda", controller.lambda, "1/s", "observer gain (yih_wu_2020 (14))"),
      ATC_SCALAR("controller.k_s", controller.k_s, "N m s/rad", "damping on the sliding variable s, >= 0 (cheah_liu_slotine_2006)"),
      ATC_SCALAR("controller.kd", controller.kd, "N m s/rad", "joint damping (transpose_jacobian_adaptive)"),
      ATC_DIAG("controller.gamma_d", controller.gamma_d, 5, "", "Gamma_d of the dynamic update ((12)): 1 value (times I5) or the 5 diagonal entries; for transpose_jacobian_adaptive the legacy spelling of controller.gamma_g (its entries 4 and 5)"),
      ATC_DIAG("controller.gamma_k", controller.gamma_k, 4, "", "Gamma_k of the kinematic update ((13)): 1 value (times I4) or the 4 diagonal entries"),
      KeySpec{"controller.gamma_g", "", "Gamma_g of transpose_jacobian_adaptive's gravity update theta_g^' = -Gamma_g Y_g^T q': 1 value (times I2) or the 2 diagonal entries; not given: entries 4 and 5 of controller.gamma_d (its legacy spelling; giving both is refused)",
              [](Config& c, const std::string& k, const std::string& v) { c.controller.gamma_g = ParseScalarOrN(k, v, 2); },
              [](const Config& c) { return FormatVector(c.controller.gamma_g); }},
      KeySpec{"controller.allow_unstable_gains", "", "run even if the gains violate the type's gain condition ((26) for yih_wu_2020; also --allow-unstable-gains)",
              [](Config& c, const std::string& key, const std::string& v) { c.allow_unstable_gains = ParseBool(key, v); },
              [](const Config& c) { return std::string(c.allow_unstable_gains ? "true" : "false"); }},
      KeySpec{"controller.mutation", "", "TESTING ONLY, a deliberate sign error of the law: none, or one of the type's (listed with the types below)",
              [](Config& c, const std::string& key, const std::string& v) {
                // One of the words some type declares (Validate checks it against the type's own).
                std::string allowed = "none";
                bool known = v == "none";
                for (const ControllerType& t : Registry())
                  for (const auto* list : {&t.mutations, &t.projection_mutations})
                    for (const std::string& m : *list) {
                      if (allowed.find(m) == std::string::npos) allowed += ", " + m;
                      known = known || m == v;
                    }
                // A law module's own mutations: Validate checks them against its entry.
                known = known || (IsLawModuleName(v) && !IsBuiltInLaw(c.controller.type));
                if (!known) Fail(key, v, "allowed: " + allowed);
                c.controller.mutation = v;
              },
              [](const Config& c) { return c.controller.mutation; }},
      KeySpec{"controller.projection", "", "projection of the kinematic update onto a set that keeps J^ invertible: none | box | ratio_wedge (yih_wu_2020, cheah_liu_slotine_2006)",
              [](Config& c, const std::string& key, const std::string& v) {
                if (v != "none" && v != "box" && v != "ratio_wedge") Fail(key, v, "allowed: none, box, ratio_wedge");
                c.controller.projection = v;
              },
              [](const Config& c) { return c.controller.projection; }},
      ATC_FIXED("controller.theta_k_min", controller.theta_k_min, 4, "px/rad", "projection = box: the lower corner of the box of theta_k^"),
      ATC_FIXED("controller.theta_k_max", controller.theta_k_max, 4, "px/rad", "projection = box: the upper corner of the box of theta_k^"),
      ATC_FIXED("controller.link_ratio", controller.link_ratio, 2, "", "projection = ratio_wedge: rho_lo rho_hi, the bounds of k2/k1 and k4/k3 (a prior on l2/l1)"),
      ATC_FIXED("controller.theta_k_floor", controller.theta_k_floor, 2, "px/rad", "projection = ratio_wedge: m1 m3, the floors of k1 and k3"),
      ATC_SCALAR("controller.projection_width", controller.projection_width, "px/rad", "projection: the operator's boundary-layer width eps (Omega1 reaches eps (1 + ln n / 10) beyond the set's faces)"),
      ATC_SCALAR("controller.workspace_sin_q2", controller.workspace_sin_q2, "", "projection: sigma of the band |sin q2| >= sigma on which |det J^| is guaranteed (0.409 holds the paper's poses)"),
      ATC_FIXED("initial.q", initial.q, 2, "rad", "q(0)"),
      ATC_FIXED("initial.qdot", initial.qdot, 2, "rad/s", "q'(0)"),
      ATC_FIXED("initial.x_tilde", initial.x_tilde, 2, "px", "observer error x(0) - x^(0) (types with an observer)"),
      ATC_FIXED("initial.theta_d_hat", initial.theta_d_hat, 5, "", "theta_d^(0) (every type starts from it; a type that does not estimate theta_d ignores it)"),
      ATC_FIXED("initial.theta_k_hat", initial.theta_k_hat, 4, "px/rad", "theta_k^(0) (a type that does not estimate theta_k ignores it)"),
      KeySpec{"trajectory.type", "", "circle | setpoint | sines",
              [](Config& c, const std::string& key, const std::string& v) {
                if (v != "circle" && v != "setpoint" && v != "sines") Fail(key, v, "allowed: circle, setpoint, sines");
                c.trajectory.type = v;
              },
              [](const Config& c) { return c.trajectory.type; }},
      ATC_FIXED("trajectory.center", trajectory.center, 2, "px", "circle: x_d = center + [r1 cos(w t), r2 sin(w t)]"),
      ATC_FIXED("trajectory.radius", trajectory.radius, 2, "px", "circle: [r1, r2]"),
      ATC_SCALAR("trajectory.omega", trajectory.omega, "rad/s", "circle: w"),
      ATC_FIXED("trajectory.point", trajectory.point, 2, "px", "setpoint: x_d = point"),
      ATC_FIXED("trajectory.offset", trajectory.offset, 2, "px", "sines: constant term c of x_d,i = c_i + sum a sin(w t + phi)"),
      KeySpec{"trajectory.u_sines", "px rad/s rad", "sines: horizontal terms as triples 'a w phi', at most 8",
              [](Config& c, const std::string& key, const std::string& v) { c.trajectory.u_sines = ParseList(key, v); },
              [](const Config& c) { return FormatVector(c.trajectory.u_sines); }},
      KeySpec{"trajectory.v_sines", "px rad/s rad", "sines: vertical terms as triples 'a w phi', at most 8",
              [](Config& c, const std::string& key, const std::string& v) { c.trajectory.v_sines = ParseList(key, v); },
              [](const Config& c) { return FormatVector(c.trajectory.v_sines); }},
      // ---- issue 27 (arkode): solver.method (bdf | adams | erk | dirk | auto) and solver.rk_table
      KeySpec{"solver.method", "",
              "bdf | adams (CVODE, Newton iteration with a dense linear solver) | erk (ARKODE explicit Runge-Kutta) | "
              "dirk (ARKODE diagonally implicit Runge-Kutta, Newton as bdf) | auto (per run: bdf without held-input "
              "events, else erk while the stiffness times the event interval is <= 40, else bdf; docs/hybrid-methods.md)",
              [](Config& c, const std::string& key, const std::string& v) {
                using M = solver::Method;
                for (M m : {M::kBdf, M::kAdams, M::kErk, M::kDirk, M::kAuto})
                  if (v == solver::MethodName(m)) {
                    c.solver.method = m;
                    return;
                  }
                Fail(key, v, "allowed: bdf, adams, erk, dirk, auto");
              },
              [](const Config& c) { return std::string(solver::MethodName(c.solver.method)); }},
      KeySpec{"solver.rk_table", "",
              std::string("erk, dirk: ARKODE's Butcher table by name, or default (erk: ") +
                  solver::DefaultRkTable(solver::Method::kErk) + ", dirk: " + solver::DefaultRkTable(solver::Method::kDirk) +
                  "); the method's tables are listed when a wrong one is given",
              [](Config& c, const std::string& key, const std::string& v) {
                using M = solver::Method;
                bool known = v == "default";
                for (M m : {M::kErk, M::kDirk})
                  for (const std::string& name : solver::RkTableNames(m)) known = known || v == name;
                if (!known) {
                  std::string allowed = "default";
                  for (M m : {M::kErk, M::kDirk})
                    for (const std::string& name : solver::RkTableNames(m)) allowed += ", " + name;
                  Fail(key, v, "allowed: " + allowed);
                }
                c.solver.rk_table = v;
              },
              [](const Config& c) { return c.solver.rk_table; }},
      // ---- end of issue 27's keys
      ATC_SCALAR("solver.rtol", solver.rtol, "", "relative tolerance"),
      KeySpec{"solver.atol", "", "absolute tolerance: 1 value, or 1 per state block of the controller type (yih_wu_2020: 5, for q, q', x^, theta_d^, theta_k^)",
              [](Config& c, const std::string& key, const std::string& v) {
                std::vector<double> a = ParseList(key, v);
                if (a.empty() || a.size() > 16) Fail(key, v, "expected 1 number, or 1 per state block");
                c.solver.atol = a;
              },
              [](const Config& c) { return FormatVector(c.solver.atol); }},
      ATC_SCALAR("solver.t_final", solver.t_final, "s", "end time"),
      ATC_SCALAR("solver.max_step", solver.max_step, "s", "largest step, 0 for no limit"),
      ATC_SCALAR("solver.initial_step", solver.initial_step, "s", "first step, 0 for CVODE's estimate"),
      ATC_BOUNDED_INT("solver.max_order", solver.max_order, 0, 12, "must be in [0, 5] for bdf, [0, 12] for adams", "",
                      "largest method order, 0 for the maximum (BDF 5, Adams 12)"),
      ATC_INTEGER("solver.max_steps", solver.max_steps, "", "most steps over the whole run (CVODE's own default, 500 per call, is far too low)"),
      ATC_SCALAR("solver.det_threshold", solver.det_threshold, "", "stop with singular_jacobian_estimate when |det J^| < this * |det J(q(0))| (0: never)"),
      ATC_SCALAR("solver.qdot_max", solver.qdot_max, "rad/s", "stop with diverged when |q'| exceeds this"),
      KeySpec{"solver.jacobian", "", "ad (df/dz by automatic differentiation, given to CVODE) | dq (CVODE's difference quotients)",
              [](Config& c, const std::string& key, const std::string& v) {
                if (v != "ad" && v != "dq") Fail(key, v, "allowed: ad, dq");
                c.solver.ad_jacobian = v == "ad";
              },
              [](const Config& c) { return std::string(c.solver.ad_jacobian ? "ad" : "dq"); }},
      KeySpec{"solver.linear_solver", "", "fixed (LU of the 15 x 15 Newton matrix with compile-time sizes) | dense (SUNDIALS' dense LU)",
              [](Config& c, const std::string& key, const std::string& v) {
                if (v == "fixed") c.solver.linear_solver = solver::LinearSolver::kFixed;
                else if (v == "dense") c.solver.linear_solver = solver::LinearSolver::kDense;
                else Fail(key, v, "allowed: fixed, dense");
              },
              [](const Config& c) {
                return std::string(c.solver.linear_solver == solver::LinearSolver::kFixed ? "fixed" : "dense");
              }},
      ATC_INTEGER("solver.jac_eval_frequency", solver.jac_eval_frequency, "steps", "most steps between Jacobian evaluations (CVodeSetJacEvalFrequency), 0 for CVODE's 51"),
      ATC_INTEGER("solver.lsetup_frequency", solver.lsetup_frequency, "steps", "most steps between linear-solver setups (CVodeSetLSetupFrequency), 0 for CVODE's 20"),
      ATC_SCALAR("solver.nonlin_conv_coef", solver.nonlin_conv_coef, "", "Newton convergence test coefficient (CVodeSetNonlinConvCoef), 0 for CVODE's 0.1"),
      ATC_BOUNDED_INT("solver.max_nonlin_iters", solver.max_nonlin_iters, 0, 100, "must be in [0, 100]", "",
                      "Newton iterations per step attempt (CVodeSetMaxNonlinIters), 0 for CVODE's 3"),
      KeySpec{"solver.stab_lim_det", "", "true | false: BDF stability limit detection (CVodeSetStabLimDet)",
              [](Config& c, const std::string& key, const std::string& v) { c.solver.stab_lim_det = ParseBool(key, v); },
              [](const Config& c) { return std::string(c.solver.stab_lim_det ? "true" : "false"); }},
      // issue 27 (arkode)
      KeySpec{"solver.jacobian_at_restart", "",
              "keep | new: dirk, at a restart after an event, reuses the Jacobian of its Newton matrix (only the held "
              "inputs jumped) or evaluates a new one (ARKStepReset's own behaviour); bdf and adams always evaluate a new "
              "one after CVodeReInit",
              [](Config& c, const std::string& key, const std::string& v) {
                if (v == "keep") c.solver.keep_jacobian_at_restart = true;
                else if (v == "new") c.solver.keep_jacobian_at_restart = false;
                else Fail(key, v, "allowed: keep, new");
              },
              [](const Config& c) { return std::string(c.solver.keep_jacobian_at_restart ? "keep" : "new"); }},
      KeySpec{"solver.fault", "", "TESTING ONLY, fault injection from solver.fault_time on: none|recoverable_once|"
              "recoverable_always|nan|unrecoverable|throw (an internal error)|stall (a stuck run)",
              [](Config& c, const std::string& key, const std::string& v) {
                using F = SolverConfig::Fault;
                const std::pair<const char*, F> names[] = {{"none", F::kNone}, {"recoverable_once", F::kRecoverableOnce},
                                                           {"recoverable_always", F::kRecoverableAlways},
                                                           {"nan", F::kNaN}, {"unrecoverable", F::kUnrecoverable},
                                                           {"throw", F::kThrow}, {"stall", F::kStall}};
                for (const auto& [name, f] : names)
                  if (v == name) { c.solver.fault = f; return; }
                Fail(key, v, "allowed: none, recoverable_once, recoverable_always, nan, unrecoverable, throw, stall");
              },
              [](const Config& c) {
                const char* names[] = {"none", "recoverable_once", "recoverable_always", "nan", "unrecoverable",
                                       "throw", "stall"};
                return std::string(names[static_cast<int>(c.solver.fault)]);
              }},
      ATC_SCALAR("solver.fault_time", solver.fault_time, "s", "TESTING ONLY: when solver.fault starts"),
      ATC_SCALAR("output.rate_hz", output.rate_hz, "Hz", "stored samples per second"),
      KeySpec{"output.save", "", "full (trajectories and /runs) | summary (only the /runs table and per-run metrics)",
              [](Config& c, const std::string& key, const std::string& v) {
                if (v != "full" && v != "summary") Fail(key, v, "allowed: full, summary");
                c.output.save_trajectories = v == "full";
              },
              [](const Config& c) { return std::string(c.output.save_trajectories ? "full" : "summary"); }},
      ATC_SCALAR("output.converged_px", output.converged_px, "px", "convergence time: first t after which |x - x_d| stays below this"),
      KeySpec{"output.compress", "", "deflate the datasets (true|false): about 25 % smaller files, several times slower to write",
              [](Config& c, const std::string& key, const std::string& v) { c.output.compress = ParseBool(key, v); },
              [](const Config& c) { return std::string(c.output.compress ? "true" : "false"); }},
      KeySpec{"output.verify", "", "run the Lyapunov checks of atc analyze on every run as it is written (true|false)",
              [](Config& c, const std::string& key, const std::string& v) { c.output.verify = ParseBool(key, v); },
              [](const Config& c) { return std::string(c.output.verify ? "true" : "false"); }},
      KeySpec{"sweep.runs", "", "number of runs of `atc sweep` (0: not a sweep)",
              [](Config& c, const std::string& key, const std::string& v) { c.sweep.runs = ParseInteger(key, v); },
              [](const Config& c) { return std::to_string(c.sweep.runs); }},
      KeySpec{"sweep.seed", "", "seed of the sweep: run K draws from the Philox stream (seed, K) alone",
              [](Config& c, const std::string& key, const std::string& v) {
                const double d = ParseScalar(key, v);
                if (d < 0 || d != std::floor(d) || d > 9.0e15) Fail(key, v, "expected an integer in [0, 9e15]");
                c.sweep.seed = static_cast<unsigned long long>(d);
              },
              [](const Config& c) { return std::to_string(c.sweep.seed); }},
  };
  for (KeySpec& key : k) {
    if (key.name == "initial.theta_d_hat")
      key.reference = [](const Config& c) { const auto t = TrueThetaD(c); return std::vector<double>(t.data(), t.data() + 5); };
    if (key.name == "initial.theta_k_hat")
      key.reference = [](const Config& c) { const auto t = TrueThetaK(c); return std::vector<double>(t.data(), t.data() + 4); };
  }
  return k;
}

#undef ATC_SCALAR
#undef ATC_INTEGER
#undef ATC_BOUNDED_INT
#undef ATC_FIXED
#undef ATC_DIAG

namespace {
/// Effect keys at their off value are left out of ToIni (like the projection's keys without a
/// projection), so that the resolved INI of a configuration without effects, and the ConfigHash
/// of its sweep, stay byte for byte what they were before the effects.
bool AtDefault(const KeySpec& k, const Config& cfg) {
  static const Config defaults;
  return k.get(cfg) == k.get(defaults);
}
}  // namespace

const KeySpec* FindKey(const std::string& name) {
  for (const KeySpec& k : ConfigKeys())
    if (k.name == name) return &k;
  return nullptr;
}

std::string Section(const std::string& name) { return name.substr(0, name.find('.')); }

bool ApplySweptKey(Config& cfg, const std::string& name, const std::string& value) {
  if (name.rfind("sweep.", 0) != 0 || FindKey(name) != nullptr) return false;
  const std::string key = name.substr(6);
  const KeySpec* k = FindKey(key);
  if (k == nullptr || Section(key) == "sweep") return false;
  // Every run of a sweep is stored on one output grid: a swept grid used to be accepted and to
  // fail at the first batch ("the log is not of this file's model and grid ... pass --resume").
  if (key == "solver.t_final" || key == "output.rate_hz")
    throw ConfigError(name + ": " + key + " cannot be swept: every run of a sweep is stored on one output grid "
                      "(solver.t_final x output.rate_hz); run one sweep per value");
  // What is one for the whole file cannot vary between its runs (random sweeps refuse these
  // keys already as words; a grid could take their words).
  if (key == "controller.type")
    throw ConfigError(name + ": controller.type cannot be swept: a sweep's file stores one law's states and "
                      "figures (and each law has its own gains); run one sweep per type");
  if (key == "output.save" || key == "output.compress" || key == "output.verify")
    throw ConfigError(name + ": " + key + " cannot be swept: it says how the sweep's file is written and checked, "
                      "the same for every run; run one sweep per value");
  SweptKey swept = ParseSweptKey(key, value);
  // Keep the table's order, one entry per key (a later line replaces an earlier one).
  std::vector<SweptKey>& keys = cfg.sweep.keys;
  keys.erase(std::remove_if(keys.begin(), keys.end(), [&](const SweptKey& s) { return s.key == key; }), keys.end());
  keys.push_back(swept);
  const auto& table = ConfigKeys();
  auto rank = [&](const std::string& n) {
    for (size_t i = 0; i < table.size(); ++i)
      if (table[i].name == n) return i;
    return table.size();
  };
  std::stable_sort(keys.begin(), keys.end(), [&](const SweptKey& x, const SweptKey& y) { return rank(x.key) < rank(y.key); });
  return true;
}

[[noreturn]] void UnknownKey(const std::string& name, const std::string& origin) {
  const std::string section = Section(name);
  std::string allowed;
  std::set<std::string> sections;
  for (const KeySpec& k : ConfigKeys()) {
    sections.insert(Section(k.name));
    if (Section(k.name) == section) allowed += (allowed.empty() ? "" : ", ") + k.name.substr(section.size() + 1);
  }
  if (allowed.empty()) {
    std::string all;
    for (const std::string& s : sections) all += (all.empty() ? "" : ", ") + s;
    throw ConfigError(origin + ": unknown section or key '" + ShowValue(name) + "' (sections: " + all + ")");
  }
  throw ConfigError(origin + ": unknown key '" + ShowValue(name) + "' (keys of [" + section + "]: " + allowed + ")");
}

}  // namespace detail

const std::vector<KeySpec>& ConfigKeys() {
  static const std::vector<KeySpec> keys = BuildKeys();
  return keys;
}

bool IsEffectKey(const std::string& key) {
  if (Section(key) == "actuator") return true;
  if (key.rfind("robot.friction_", 0) == 0 || key.rfind("robot.payload_", 0) == 0) return true;
  for (const char* k : {"camera.fps", "camera.latency", "camera.latency_frames", "camera.pixel_noise", "camera.quantize", "camera.innovation",
                        "camera.velocity", "camera.noise_seed"})
    if (key == k) return true;
  return false;
}

bool UsesEffectsLoop(const Config& cfg) {
  if (cfg.effects.any() || cfg.effects_loop) return true;
  for (const SweptKey& s : cfg.sweep.keys)
    if (IsEffectKey(s.key)) return true;
  return false;
}


namespace {

/// ToIni, and with every_trajectory_key the keys of the other trajectory types too (IdentityIni).
std::string WriteIni(const Config& cfg, bool every_trajectory_key) {
  std::string out, section;
  const std::set<std::string> trajectory_types = TrajectoryTypes(cfg);
  // The law's keys, if the type is one atc has (built in or already loaded): ToIni never loads
  // a module, and an unknown type (refused by Validate) writes
  // the keys that were given.
  const ControllerType* found = FindLoadedLaw(cfg.controller.type);
  for (const ControllerType& t : Registry())
    if (t.name == cfg.controller.type) found = &t;
  auto unused_gain = [&](const std::string& name) {
    if (Section(name) != "controller" || cfg.explicit_keys.count(name)) return false;
    const std::string gain = name.substr(11);
    if (gain == "type" || gain == "allow_unstable_gains" || gain == "mutation") return false;
    // Without a projection its keys are left out (not given: what was written before them stays byte for byte).
    if (cfg.controller.projection == "none" && IsProjectionKey(name)) return true;
    if (found == nullptr) return !IsProjectionKey(name);  // an unknown law: only what was given, and the projection
    const ControllerType& type = *found;
    // A legacy spelling, not given, is left out once the key it spells is given.
    for (const auto& [legacy, key] : type.legacy_keys)
      if (legacy == gain && !FindKey("controller." + key)->get(cfg).empty()) return true;
    for (const std::string& k : type.keys)
      if (k == gain) return false;
    return true;
  };
  // Keys of a trajectory type this configuration never takes are left out, unless Validate
  // refuses them (OtherTrajectoryKeyRefused), so that the text is refused too: the round trip
  // keeps the verdict. The five keys center, radius, omega, point and offset together are the
  // complete section of earlier releases, whose other types' keys ApplyIni does not mark as given
  // (the legacy rule): so that a given key is not ignored after a round trip, the last given one
  // is left out then (the refusal names the first in the key table's order, which stays; without a grid
  // over trajectory.type a complete section has at least two keys of other types).
  std::set<std::string> left_out;
  if (!every_trajectory_key) {
    std::vector<std::string> written, given;
    for (const KeySpec& k : ConfigKeys()) {
      const char* owner = TrajectoryKeyType(k.name);
      if (owner == nullptr || k.get(cfg).empty()) continue;
      const bool other = trajectory_types.count(owner) == 0;
      if (other && !OtherTrajectoryKeyRefused(cfg, k.name)) {
        left_out.insert(k.name);
        continue;
      }
      if (k.name != "trajectory.u_sines" && k.name != "trajectory.v_sines") written.push_back(k.name);
      if (other) given.push_back(k.name);
    }
    if (written.size() == 5 && given.size() > 1) left_out.insert(given.back());
  }
  for (const KeySpec& k : ConfigKeys()) {
    if (k.name == "controller.law_path") continue;  // where the module is, not what was run
    if (unused_gain(k.name)) continue;  // another type's gain, not given: replaying must not set it
    if (left_out.count(k.name)) continue;
    if (IsEffectKey(k.name) && AtDefault(k, cfg)) continue;  // an effect that is off
    if ((k.name == "solver.rk_table" || k.name == "solver.jacobian_at_restart") && AtDefault(k, cfg))
      continue;  // issue 27: files without them stay byte for byte  // issue 27: files without it stay byte for byte
    const std::string sec = Section(k.name);
    if (sec != section) {
      out += (section.empty() ? "[" : "\n[") + sec + "]\n";
      section = sec;
    }
    const std::string value = k.get(cfg);
    if (value.empty()) continue;  // empty lists (unused sines) are left out
    out += k.name.substr(sec.size() + 1) + " = " + value + "\n";
  }
  for (const SweptKey& s : cfg.sweep.keys) out += s.key + " = " + s.spec + "\n";  // in [sweep], last
  return out;
}

}  // namespace

std::string ToIni(const Config& cfg) { return WriteIni(cfg, false); }

std::string IdentityIni(const Config& cfg) { return WriteIni(cfg, true); }

void ForgetOtherTrajectoryKeys(Config& cfg) {
  const std::set<std::string> types = TrajectoryTypes(cfg);
  for (auto it = cfg.explicit_keys.begin(); it != cfg.explicit_keys.end();) {
    const char* owner = TrajectoryKeyType(*it);
    it = owner != nullptr && types.count(owner) == 0 ? cfg.explicit_keys.erase(it) : std::next(it);
  }
}

namespace {

/// Whether the values of `key` are numbers (a random draw or a numeric grid), not words.
bool NumericKey(const KeySpec& k) {
  Config probe;
  const std::string v = k.get(probe);
  if (v == "true" || v == "false") return false;
  try {
    ParseList(k.name, v);
  } catch (const ConfigError&) {
    return false;
  }
  return true;
}

/// The part of a key's own error message after "KEY = 'VALUE': ".
std::string Why(const ConfigError& e) {
  const std::string w = e.what();
  const size_t at = w.find("': ");
  return at == std::string::npos ? w : w.substr(at + 3);
}

/// `[factor] grid V1 V2 ...` of `key` (words[i] is "grid").
void ParseGrid(SweptKey& s, const KeySpec& k, const std::string& spec, const std::vector<std::string>& words, size_t i) {
  const std::string name = "sweep." + s.key;
  s.distribution = SweptKey::Distribution::kGrid;
  ++i;
  if (i >= words.size()) Fail(name, spec, "a grid needs at least one value: [factor] grid V1 V2 ...");
  const bool numeric = NumericKey(k);
  if (!numeric && s.factor) Fail(name, spec, "factor needs a numeric key; " + s.key + " takes words");
  Config probe;
  const bool scalar = numeric && ParseList(k.name, k.get(probe)).size() == 1;
  for (; i < words.size(); ++i) {
    const std::string& w = words[i];
    if (numeric) {
      const double x = ParseNumber(name, spec, w);
      // A scalar's own limits (an integer, a range) hold for each value; a factor's product
      // and a vector's elements are checked per run, as random draws are.
      if (scalar && !s.factor) {
        try {
          k.set(probe, k.name, w);
        } catch (const ConfigError& e) {
          Fail(name, spec, "value '" + ShowValue(w) + "' is refused: " + Why(e));
        }
      }
      if (std::find(s.grid.begin(), s.grid.end(), x) != s.grid.end())
        Fail(name, spec, "value '" + ShowValue(w) + "' is given twice");
      s.grid.push_back(x);
    } else {
      try {
        k.set(probe, k.name, w);
      } catch (const ConfigError& e) {
        Fail(name, spec, "unknown word '" + ShowValue(w) + "' (" + Why(e) + ")");
      }
      if (std::find(s.words.begin(), s.words.end(), w) != s.words.end())
        Fail(name, spec, "value '" + ShowValue(w) + "' is given twice");
      s.grid.push_back(static_cast<double>(s.words.size()));
      s.words.push_back(w);
    }
  }
}

}  // namespace

SweptKey ParseSweptKey(const std::string& key, const std::string& spec) {
  const std::string name = "sweep." + key;
  std::istringstream in(spec);
  std::vector<std::string> words;
  for (std::string w; in >> w;) words.push_back(w);
  SweptKey s;
  s.key = key;
  size_t i = 0;
  if (i < words.size() && words[i] == "factor") {
    s.factor = true;
    ++i;
  }
  const char* grammar = "expected [factor] uniform LO HI | loguniform LO HI | normal MEAN SD [LO HI] | [factor] grid V1 V2 ...";
  if (i >= words.size()) Fail(name, spec, grammar);
  const KeySpec* k = FindKey(key);
  if (words[i] == "grid") {
    ParseGrid(s, *k, spec, words, i);
  } else {
    const std::string dist = words[i++];
    std::vector<double> args;
    for (; i < words.size(); ++i) args.push_back(ParseNumber(name, spec, words[i]));
    if (dist == "uniform" || dist == "loguniform") {
      if (args.size() != 2) Fail(name, spec, grammar);
      s.distribution = dist == "uniform" ? SweptKey::Distribution::kUniform : SweptKey::Distribution::kLogUniform;
      s.a = args[0];
      s.b = args[1];
      if (!(s.a < s.b)) Fail(name, spec, "needs LO < HI");
      if (dist == "loguniform" && !(s.a > 0)) Fail(name, spec, "loguniform needs 0 < LO < HI");
    } else if (dist == "normal") {
      if (args.size() != 2 && args.size() != 4) Fail(name, spec, grammar);
      s.distribution = SweptKey::Distribution::kNormal;
      s.a = args[0];
      s.b = args[1];
      if (!(s.b > 0)) Fail(name, spec, "normal needs SD > 0");
      if (args.size() == 4) {
        s.lo = args[2];
        s.hi = args[3];
        if (!(s.lo < s.hi)) Fail(name, spec, "needs LO < HI");
      }
    } else {
      Fail(name, spec, grammar);
    }
    // Only numbers can be drawn at random.
    if (!NumericKey(*k)) Fail(name, spec, "only numeric keys can be swept at random; a word key takes a grid: grid W1 W2 ...");
  }
  // Normalised, so that the resolved INI (and the sweep's identity) does not depend on spacing.
  s.spec.clear();
  for (const std::string& w : words) s.spec += (s.spec.empty() ? "" : " ") + w;
  return s;
}

}  // namespace atc::experiment
