#include "atc/experiment/config.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <algorithm>
#include <fstream>
#include <cfloat>
#include <set>
#include <sstream>

#include "atc/experiment/registry.h"

namespace atc::experiment {
namespace {

/// The shortest of %.15g, %.16g, %.17g that reads back as the same double.
std::string FormatDouble(double v) {
  char buf[40];
  for (int digits = 15; digits <= 17; ++digits) {
    std::snprintf(buf, sizeof(buf), "%.*g", digits, v);
    if (std::strtod(buf, nullptr) == v) break;
  }
  return buf;
}

template <typename V> std::string FormatVector(const V& v) {
  std::string out;
  for (int i = 0; i < static_cast<int>(v.size()); ++i) {
    if (i) out += ' ';
    out += FormatDouble(v[i]);
  }
  return out;
}

[[noreturn]] void Fail(const std::string& key, const std::string& value, const std::string& why) {
  throw ConfigError(ShowValue(key) + " = '" + ShowValue(value) + "': " + why);
}

/// Parses one finite number; the whole token must be consumed.
double ParseNumber(const std::string& key, const std::string& value, const std::string& token) {
  if (token.empty()) Fail(key, value, "expected a number");
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(token.c_str(), &end);
  const std::string shown = "'" + ShowValue(token) + "'";
  if (end != token.c_str() + token.size()) Fail(key, value, shown + " is not a number");
  if (errno == ERANGE && std::isinf(v)) Fail(key, value, shown + " is beyond the largest number (1.8e308)");
  if (!std::isfinite(v)) Fail(key, value, shown + " is not a finite number");
  if (errno == ERANGE)  // glibc: a subnormal result, or an underflow to 0
    Fail(key, value, shown + " is below the smallest normal number (2.2e-308) in magnitude: write 0 or a larger value");
  return v;
}

std::vector<double> ParseList(const std::string& key, const std::string& value) {
  std::vector<double> out;
  std::string token;
  auto flush = [&] {
    if (!token.empty()) out.push_back(ParseNumber(key, value, token));
    token.clear();
  };
  for (char ch : value) {
    if (ch == ' ' || ch == ',' || ch == '\t') flush();
    else token += ch;
  }
  flush();
  return out;
}

std::vector<double> ParseFixed(const std::string& key, const std::string& value, int n) {
  std::vector<double> v = ParseList(key, value);
  if (static_cast<int>(v.size()) != n)
    Fail(key, value, "expected " + std::to_string(n) + " numbers, got " + std::to_string(v.size()));
  return v;
}

/// One number, or `n` numbers (a diagonal given as a vector, or a scalar times identity).
std::vector<double> ParseScalarOrN(const std::string& key, const std::string& value, int n) {
  std::vector<double> v = ParseList(key, value);
  if (v.size() == 1) v.assign(n, v[0]);
  if (static_cast<int>(v.size()) != n)
    Fail(key, value, "expected 1 or " + std::to_string(n) + " numbers, got " + std::to_string(v.size()));
  return v;
}

double ParseScalar(const std::string& key, const std::string& value) {
  return ParseFixed(key, value, 1)[0];
}

long ParseInteger(const std::string& key, const std::string& value) {
  const double v = ParseScalar(key, value);
  if (v != std::floor(v) || std::fabs(v) > 9.0e15) Fail(key, value, "expected an integer");
  return static_cast<long>(v);
}

bool ParseBool(const std::string& key, const std::string& value) {
  if (value == "true" || value == "1" || value == "yes" || value == "on") return true;
  if (value == "false" || value == "0" || value == "no" || value == "off") return false;
  Fail(key, value, "expected true or false");
}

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

bool IsProjectionKey(const std::string& name) {
  for (const char* k : {"controller.projection", "controller.theta_k_min", "controller.theta_k_max", "controller.link_ratio",
                        "controller.theta_k_floor", "controller.projection_width", "controller.workspace_sin_q2"})
    if (name == k) return true;
  return false;
}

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
      ATC_SCALAR("camera.v1", camera.v1, "px/m", "horizontal scale factor"),
      ATC_SCALAR("camera.v2", camera.v2, "px/m", "vertical scale factor"),
      ATC_FIXED("camera.x0", camera.x0, 2, "px", "image offset (measured; never used by the controller)"),
      KeySpec{"controller.type", "", "the control law (see the list of types below)",
              [](Config& c, const std::string&, const std::string& v) { c.controller.type = FindControllerType(v).name; },
              [](const Config& c) { return c.controller.type; }},
      ATC_SCALAR("controller.kp", controller.kp, "", "position gain (yih_wu_2020 (11))"),
      ATC_SCALAR("controller.kv", controller.kv, "", "velocity gain (yih_wu_2020 (11))"),
      ATC_SCALAR("controller.alpha", controller.alpha, "1/s", "reference gain (yih_wu_2020 (7))"),
      ATC_SCALAR("controller.lambda", controller.lambda, "1/s", "observer gain (yih_wu_2020 (14))"),
      ATC_SCALAR("controller.k_s", controller.k_s, "N m s/rad", "damping on the sliding variable s, >= 0 (cheah_liu_slotine_2006)"),
      ATC_SCALAR("controller.kd", controller.kd, "N m s/rad", "joint damping (transpose_jacobian_adaptive)"),
      ATC_DIAG("controller.gamma_d", controller.gamma_d, 5, "", "Gamma_d of the dynamic update ((12)): 1 value (times I5) or the 5 diagonal entries; transpose_jacobian_adaptive adapts theta_g = [t4, t5] with its entries 4 and 5"),
      ATC_DIAG("controller.gamma_k", controller.gamma_k, 4, "", "Gamma_k of the kinematic update ((13)): 1 value (times I4) or the 4 diagonal entries"),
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
      ATC_FIXED("initial.theta_k_hat", initial.theta_k_hat, 4, "px", "theta_k^(0) (a type that does not estimate theta_k ignores it)"),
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
      KeySpec{"solver.method", "", "bdf | adams (both with Newton iteration and a dense linear solver)",
              [](Config& c, const std::string& key, const std::string& v) {
                if (v == "bdf") c.solver.method = solver::Method::kBdf;
                else if (v == "adams") c.solver.method = solver::Method::kAdams;
                else Fail(key, v, "allowed: bdf, adams");
              },
              [](const Config& c) { return std::string(c.solver.method == solver::Method::kBdf ? "bdf" : "adams"); }},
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
      KeySpec{"solver.fault", "", "TESTING ONLY, fault injection from solver.fault_time on: none|recoverable_once|"
              "recoverable_always|nan|unrecoverable",
              [](Config& c, const std::string& key, const std::string& v) {
                using F = SolverConfig::Fault;
                const std::pair<const char*, F> names[] = {{"none", F::kNone}, {"recoverable_once", F::kRecoverableOnce},
                                                           {"recoverable_always", F::kRecoverableAlways},
                                                           {"nan", F::kNaN}, {"unrecoverable", F::kUnrecoverable}};
                for (const auto& [name, f] : names)
                  if (v == name) { c.solver.fault = f; return; }
                Fail(key, v, "allowed: none, recoverable_once, recoverable_always, nan, unrecoverable");
              },
              [](const Config& c) {
                const char* names[] = {"none", "recoverable_once", "recoverable_always", "nan", "unrecoverable"};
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

const KeySpec* FindKey(const std::string& name) {
  for (const KeySpec& k : ConfigKeys())
    if (k.name == name) return &k;
  return nullptr;
}

std::string Section(const std::string& name) { return name.substr(0, name.find('.')); }

/// `sweep.SECTION.KEY = SPEC`: a swept key. Returns false if name is not of that form.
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

struct IniEntry {
  std::string key;  ///< SECTION.KEY (the key alone before any [section])
  std::string value;
};

/// Trims the whitespace Boost's config-file reader trimmed (" \t\r\n").
std::string TrimWs(const std::string& s) {
  const size_t b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return "";
  return s.substr(b, s.find_last_not_of(" \t\r\n") - b + 1);
}

/// A line as an error message may quote it: at most 60 bytes, control bytes shown as '?'.
std::string Quote(const std::string& line) { return ShowValue(line); }

/// The INI grammar (the one Boost.Program_options' parse_config_file reads): per line, '#'
/// starts a comment, blank lines are skipped, `[section]` prefixes the keys below it, and
/// `key = value` is split at the first '='. Our own reader, because Boost 1.74's error message
/// for an invalid line loops forever when the line contains the text "%invalid_line%" (found by
/// fuzz/config_fuzzer) and its reader reads before the string on "[]".
std::vector<IniEntry> ReadIni(const std::string& text, const std::string& origin) {
  std::vector<IniEntry> out;
  std::string prefix;
  // A UTF-8 byte order mark at the start (Windows editors write one) is not part of line 1.
  size_t start = text.compare(0, 3, "\xEF\xBB\xBF") == 0 ? 3 : 0;
  for (int line_no = 1; start < text.size(); ++line_no) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    std::string line = text.substr(start, end - start);
    start = end + 1;
    line = TrimWs(line.substr(0, line.find('#')));
    if (line.empty()) continue;
    const std::string where = origin + ":" + std::to_string(line_no) + ": ";
    if (line.front() == '[' && line.back() == ']') {
      prefix = TrimWs(line.substr(1, line.size() - 2));
      if (prefix.empty()) throw ConfigError(where + "empty section name '" + Quote(line) + "'");
      if (prefix.back() != '.') prefix += '.';
      continue;
    }
    const size_t eq = line.find('=');
    if (eq == std::string::npos)
      throw ConfigError(where + "invalid line '" + Quote(line) +
                        "' (expected 'key = value', '[section]', a '#' comment or a blank line)");
    const std::string key = TrimWs(line.substr(0, eq));
    if (key.empty()) throw ConfigError(where + "no key before '=' in '" + Quote(line) + "'");
    out.push_back({prefix + key, TrimWs(line.substr(eq + 1))});
  }
  return out;
}

void Require(bool ok, const std::string& key, const std::string& value, const std::string& why) {
  if (!ok) Fail(key, value, why);
}

std::string Get(const Config& c, const std::string& key) { return FindKey(key)->get(c); }

}  // namespace

std::string ShowValue(const std::string& value, size_t max) {
  std::string out;
  size_t i = 0;
  auto hex = [&](unsigned c) {
    char buf[8];
    std::snprintf(buf, sizeof buf, "\\x%02x", c);
    out += buf;
  };
  for (; i < value.size() && i < max;) {
    const auto c = static_cast<unsigned char>(value[i]);
    if (c < 0x20 || c == 0x7f) {
      hex(c);
      ++i;
      continue;
    }
    if (c < 0x80) {
      out += static_cast<char>(c);
      ++i;
      continue;
    }
    // A UTF-8 sequence: its length from the lead byte, continuation bytes 10xxxxxx.
    const int n = (c & 0xE0) == 0xC0 ? 2 : (c & 0xF0) == 0xE0 ? 3 : (c & 0xF8) == 0xF0 ? 4 : 0;
    bool valid = n > 0 && i + n <= value.size();
    unsigned cp = n == 2 ? c & 0x1F : n == 3 ? c & 0x0F : c & 0x07;
    for (int k = 1; valid && k < n; ++k) {
      const auto cc = static_cast<unsigned char>(value[i + k]);
      valid = (cc & 0xC0) == 0x80;
      cp = (cp << 6) | (cc & 0x3F);
    }
    if (valid && ((n == 2 && cp < 0x80) || (n == 3 && cp < 0x800) || (n == 4 && (cp < 0x10000 || cp > 0x10FFFF)) ||
                  (cp >= 0xD800 && cp <= 0xDFFF)))
      valid = false;  // overlong, out of range, or a surrogate
    if (!valid) {
      hex(c);
      ++i;
      continue;
    }
    const bool invisible = cp == 0xFEFF || cp == 0x00A0 || (cp >= 0x200B && cp <= 0x200F) || cp == 0x2060 ||
                           (cp >= 0x2028 && cp <= 0x202E) || (cp >= 0x80 && cp < 0xA0);
    if (invisible) {
      char buf[12];
      std::snprintf(buf, sizeof buf, "\\u%04X", cp);
      out += buf;
    } else {
      out.append(value, i, n);
    }
    i += n;
  }
  if (i < value.size()) out += "... (" + std::to_string(value.size()) + " bytes)";
  return out;
}

const std::vector<KeySpec>& ConfigKeys() {
  static const std::vector<KeySpec> keys = BuildKeys();
  return keys;
}

void ApplyIni(Config& cfg, const std::string& ini_text, const std::string& origin) {
  std::set<std::string> seen;
  for (const IniEntry& e : ReadIni(ini_text, origin)) {
    if (!seen.insert(e.key).second) throw ConfigError(origin + ": key '" + e.key + "' is given more than once");
    if (e.value.empty()) throw ConfigError(origin + ": " + e.key + " has an empty value");
    if (ApplySweptKey(cfg, e.key, e.value)) continue;
    const KeySpec* k = FindKey(e.key);
    if (k == nullptr) UnknownKey(e.key, origin);
    k->set(cfg, e.key, e.value);
    if (Section(e.key) == "controller") cfg.explicit_keys.insert(e.key);
  }
}

void ApplyIniFile(Config& cfg, const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) throw ConfigError("--config: cannot read '" + path + "' (" + std::strerror(errno) + ")");
  if (!S_ISREG(st.st_mode)) throw ConfigError("--config: '" + path + "' is not a regular file");
  if (st.st_size > (1 << 24)) throw ConfigError("--config: '" + path + "' is larger than 16 MiB; not a configuration");
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw ConfigError("--config: cannot read '" + path + "' (" + std::strerror(errno) + ")");
  std::string text;
  char buf[65536];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof(buf));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int err = errno;
      ::close(fd);
      throw ConfigError("--config: cannot read '" + path + "' (" + std::strerror(err) + ")");
    }
    if (n == 0) break;
    text.append(buf, static_cast<size_t>(n));
  }
  ::close(fd);
  ApplyIni(cfg, text, path);
}

void ApplyOverrides(Config& cfg, const std::vector<std::pair<std::string, std::string>>& kv) {
  std::set<std::string> seen;
  for (const auto& [key, value] : kv) {
    if (value.empty()) throw ConfigError("--" + ShowValue(key) + " has an empty value");
    // As in an INI file: a key given twice is refused, not silently the last value.
    if (!seen.insert(key).second) throw ConfigError("--" + ShowValue(key) + " is given more than once on the command line");
    if (ApplySweptKey(cfg, key, value)) continue;
    const KeySpec* k = FindKey(key);
    if (k == nullptr) UnknownKey(key, "command line");
    k->set(cfg, key, value);
    if (Section(key) == "controller") cfg.explicit_keys.insert(key);
  }
}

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
  const int order_max = s.method == solver::Method::kBdf ? 5 : 12;
  Require(s.max_order >= 0 && s.max_order <= order_max, "solver.max_order", Get(c, "solver.max_order"),
          "must be in [0, " + std::to_string(order_max) + "] for this method");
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
  const std::unique_ptr<closed_loop::Model> model = type.make(c);
  const size_t blocks = model->blocks().size();
  if (s.linear_solver == solver::LinearSolver::kFixed && model->size() > solver::kMaxFixedSize)
    Fail("solver.linear_solver", Get(c, "solver.linear_solver"),
         "fixed serves at most " + std::to_string(solver::kMaxFixedSize) + " states; " + type.name + " has " +
             std::to_string(model->size()) + " (use dense)");
  if (s.atol.size() != 1 && s.atol.size() != blocks)
    Fail("solver.atol", Get(c, "solver.atol"),
         "expected 1 number or " + std::to_string(blocks) + " (one per state block of " + type.name + ")");
}

std::string KeyValue(const Config& cfg, const std::string& key) { return Get(cfg, key); }

void RefuseKey(const Config& cfg, const std::string& key, const std::string& why) { Fail(key, Get(cfg, key), why); }

void RequirePositive(const Config& cfg, const std::string& key, const double* v, int n) {
  for (int i = 0; i < n; ++i)
    if (!(v[i] > 0.0)) Fail(key, Get(cfg, key), n == 1 ? "must be > 0" : "every entry must be > 0");
}

std::string ToIni(const Config& cfg) {
  std::string out, section;
  const ControllerType& type = FindControllerType(cfg.controller.type);
  auto unused_gain = [&](const std::string& name) {
    if (Section(name) != "controller" || cfg.explicit_keys.count(name)) return false;
    const std::string gain = name.substr(11);
    if (gain == "type" || gain == "allow_unstable_gains" || gain == "mutation") return false;
    // Without a projection its keys are left out (not given: what was written before them stays byte for byte).
    if (cfg.controller.projection == "none" && IsProjectionKey(name)) return true;
    for (const std::string& k : type.keys)
      if (k == gain) return false;
    return true;
  };
  for (const KeySpec& k : ConfigKeys()) {
    if (unused_gain(k.name)) continue;  // another type's gain, not given: replaying must not set it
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
  const char* grammar = "expected [factor] uniform LO HI | loguniform LO HI | normal MEAN SD [LO HI]";
  if (i >= words.size()) Fail(name, spec, grammar);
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
  // Only numeric keys can be swept.
  const KeySpec* k = FindKey(key);
  Config probe;
  try {
    ParseList(name, k->get(probe));
  } catch (const ConfigError&) {
    Fail(name, spec, "only numeric keys can be swept");
  }
  if (k->get(probe) == "true" || k->get(probe) == "false") Fail(name, spec, "only numeric keys can be swept");
  // Normalised, so that the resolved INI (and the sweep's identity) does not depend on spacing.
  s.spec.clear();
  for (const std::string& w : words) s.spec += (s.spec.empty() ? "" : " ") + w;
  return s;
}

control::DesiredTrajectory MakeTrajectory(const TrajectoryConfig& t) {
  if (t.type == "circle") return control::DesiredTrajectory::Circle(t.center, t.radius, t.omega);
  if (t.type == "setpoint") return control::DesiredTrajectory::SetPoint(t.point);
  control::DesiredTrajectory d;
  d.set_offset(t.offset);
  const std::vector<double>* axes[2] = {&t.u_sines, &t.v_sines};
  for (int axis = 0; axis < 2; ++axis)
    for (size_t j = 0; j + 2 < axes[axis]->size(); j += 3)
      d.AddTerm(axis, {(*axes[axis])[j], (*axes[axis])[j + 1], (*axes[axis])[j + 2]});
  return d;
}

solver::SolverOptions MakeSolverOptions(const SolverConfig& s, const std::vector<int>& block_sizes) {
  solver::SolverOptions o;
  o.method = s.method;
  o.rtol = s.rtol;
  if (s.atol.size() == 1) {
    o.atol = s.atol;
  } else {  // per block: expand to one value per state component
    o.atol.clear();
    for (size_t b = 0; b < block_sizes.size() && b < s.atol.size(); ++b)
      for (int i = 0; i < block_sizes[b]; ++i) o.atol.push_back(s.atol[b]);
  }
  o.max_step = s.max_step;
  o.initial_step = s.initial_step;
  o.max_order = s.max_order;
  o.max_total_steps = s.max_steps;
  o.analytic_jacobian = s.ad_jacobian;
  o.linear_solver = s.linear_solver;
  o.jac_eval_frequency = s.jac_eval_frequency;
  o.lsetup_frequency = s.lsetup_frequency;
  o.nonlin_conv_coef = s.nonlin_conv_coef;
  o.max_nonlin_iters = s.max_nonlin_iters;
  o.stab_lim_det = s.stab_lim_det;
  return o;
}

}  // namespace atc::experiment
