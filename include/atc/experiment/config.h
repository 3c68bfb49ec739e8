#pragma once
/// @file
/// Layer 7 (experiment): the configuration of one simulation, as a plain struct with the paper's
/// defaults (Section 5.2, trajectory tracking), read from INI text.
///
/// Keys are `section.key`; sections are robot, camera, actuator, controller, initial, trajectory,
/// solver, output (and sweep). Vectors are space- or comma-separated numbers. Every key has a default, a unit and a
/// help line in ConfigKeys(), which drives parsing, `atc run --help` and ToIni() alike. The INI
/// text is read by atc's own reader (ApplyIni), not by Boost.

#include <cmath>
#include <map>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "atc/camera/fixed_camera.h"
#include "atc/control/trajectory.h"
#include "atc/model/two_link_arm.h"
#include "atc/solver/settings.h"

namespace atc::experiment {

/// A user error in the configuration: what() is one line that names the key and what is allowed.
class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The [controller] section: the law (`type`, a name of the registry, experiment/registry.h) and
/// the gains of every law; a law reads the ones it declares and refuses the others.
struct ControllerConfig {
  std::string type = "yih_wu_2020";
  /// Directories (':'-separated) searched for a law module NAME.so when type is no built-in law,
  /// before the environment's ATC_LAW_PATH (experiment/law_modules.h). Not part of the result:
  /// ToIni leaves it out (a run's file records the module's path and hash in its provenance).
  std::string law_path;
  double kp = 1.0;
  double kv = 0.1;
  double alpha = 10.0;
  double lambda = 4.0;
  double k_s = 0.0;     ///< cheah_liu_slotine_2006: joint-space damping on s (>= 0)
  double kd = 1000.0;   ///< transpose_jacobian_adaptive: joint damping, N m s/rad
  model::ThetaD gamma_d = model::ThetaD::Constant(0.5);
  Eigen::Matrix<double, 4, 1> gamma_k = Eigen::Matrix<double, 4, 1>::Constant(100.0);
  /// transpose_jacobian_adaptive: Gamma_g (2 entries), or empty when not given: the law then reads
  /// entries 4 and 5 of gamma_d, the legacy spelling (registry.h ControllerType::legacy_keys).
  std::vector<double> gamma_g;
  /// TESTING ONLY: a deliberate sign error of the law ("none" or one the type declares).
  std::string mutation = "none";
  /// The projection of the kinematic update (control/projection.h; yih_wu_2020 and
  /// cheah_liu_slotine_2006): none | box | ratio_wedge.
  std::string projection = "none";
  camera::ThetaK theta_k_min{320.0, 384.0, 400.0, 480.0};  ///< box: lower corner (px/rad), here -20 % of the paper's truth
  camera::ThetaK theta_k_max{480.0, 576.0, 600.0, 720.0};  ///< box: upper corner, +20 %
  Eigen::Vector2d link_ratio{0.9, 1.6};                    ///< ratio_wedge: rho_lo rho_hi, the prior on l2 / l1
  Eigen::Vector2d theta_k_floor{80.0, 100.0};              ///< ratio_wedge: m1 m3, floors of k1 and k3 (px/rad)
  double projection_width = 2.0;                           ///< eps, the boundary layer (px/rad)
  double workspace_sin_q2 = 0.409;                         ///< sigma: the band |sin q2| >= sigma of the guarantee
};

struct InitialConfig {
  Eigen::Vector2d q{0.78539816339744830962, -0.78539816339744830962};  ///< rad
  Eigen::Vector2d qdot{0.0, 0.0};                                       ///< rad/s
  Eigen::Vector2d x_tilde{0.0, 0.0};  ///< px: x~(0) = x(0) - x^(0); the paper starts at 0
  model::ThetaD theta_d_hat{1.67, 0.485, 0.6, 0.125, 0.6};
  camera::ThetaK theta_k_hat{200.0, 400.0, 250.0, 300.0};
};

struct TrajectoryConfig {
  std::string type = "circle";  ///< circle | setpoint | sines
  Eigen::Vector2d center{420.0, 200.0};  ///< circle, px
  Eigen::Vector2d radius{120.0, 150.0};  ///< circle, px
  double omega = 4.0;                    ///< circle, rad/s
  Eigen::Vector2d point{540.0, 200.0};   ///< setpoint, px
  Eigen::Vector2d offset{0.0, 0.0};      ///< sines: the constant term, px
  std::vector<double> u_sines;           ///< sines: amplitude omega phase, repeated
  std::vector<double> v_sines;
};

struct SolverConfig {
  /// bdf | adams (CVODE) | erk | dirk (ARKODE) | auto (one per run; solver/integrator.h)
  solver::Method method = solver::Method::kBdf;
  /// erk, dirk: ARKODE's Butcher table by name; "default": the method's (solver::DefaultRkTable)
  std::string rk_table = "default";
  double rtol = 1e-8;
  /// One value, or one per state block of the controller type (e.g. five for yih_wu_2020:
  /// q, q', x^, theta_d^, theta_k^).
  std::vector<double> atol{1e-8};
  double t_final = 10.0;       ///< s
  double max_step = 0.0;       ///< s, 0: no limit
  double initial_step = 0.0;   ///< s, 0: CVODE's estimate
  int max_order = 0;           ///< 0: the method's maximum
  long max_steps = 1000000;    ///< over the whole run
  double det_threshold = 1e-3; ///< stop when |det J^| < det_threshold |det J(q(0))|
  double qdot_max = 1e3;       ///< rad/s: stop as diverged above this joint speed
  bool ad_jacobian = true;     ///< `jacobian = ad`: ∂f/∂z by automatic differentiation; false: `dq`
  solver::LinearSolver linear_solver = solver::LinearSolver::kFixed;  ///< `fixed` | `dense`
  // CVODE's tuning knobs (0 / false: CVODE's own default); see solver::SolverOptions. The
  // defaults are the measured fastest at equal accuracy on the paper's runs (bench/atc_tune,
  // docs/performance.md): a tighter Newton test (0.01, CVODE's is 0.1) and a fresher Jacobian
  // (every 10 steps, CVODE's is 51) halve the steps of the tracking run, because the looser
  // Newton error spoiled CVODE's local error estimates (7x the error-test failures).
  long jac_eval_frequency = 10;
  long lsetup_frequency = 0;
  double nonlin_conv_coef = 0.01;
  int max_nonlin_iters = 0;
  bool stab_lim_det = false;
  /// dirk (issue 27): at a restart after an event keep the Jacobian of the Newton matrix (only
  /// held inputs jumped; solver.jacobian_at_restart = keep) or evaluate a new one (new: what
  /// ARKStepReset alone does). bdf and adams always evaluate a new one after CVodeReInit.
  bool keep_jacobian_at_restart = true;
  /// TESTING ONLY: makes the right-hand side fail from t >= fault_time on (kThrow: the run
  /// throws, an internal error; kStall: every evaluation of f is slowed down, a stuck run;
  /// experiment::FaultInjectingSystem).
  enum class Fault { kNone, kRecoverableOnce, kRecoverableAlways, kNaN, kUnrecoverable, kThrow, kStall };
  Fault fault = Fault::kNone;
  double fault_time = 0.0;
};

struct OutputConfig {
  double rate_hz = 1000.0;  ///< stored samples per second
  bool save_trajectories = true;  ///< `save = full`; false is `save = summary` (only /runs)
  double converged_px = 1.0;      ///< |x - x_d| below which a run counts as converged
  bool compress = false;          ///< deflate the datasets (measured: 25 % smaller, several times slower)
  bool verify = true;             ///< verify each run's Lyapunov checks as it is written
};

/// The effects the paper leaves out (docs/effects.md, and
/// include/atc/closed_loop/effects.h for the models): all off by default, and with all of them
/// off every controller's results are bit for bit those of the ideal loop.
struct EffectsConfig {
  // [camera]: frame k is captured at k / fps, delivered at k / fps + latency, held until the next.
  double fps = 0.0;          ///< camera.fps, Hz; 0: continuous and exact (the paper's camera)
  double latency = 0.0;      ///< camera.latency, s (needs fps > 0)
  double latency_frames = 0.0;  ///< camera.latency_frames: more latency, in frames of 1 / fps (needs fps > 0)
  /// The whole latency, s.
  double total_latency() const { return fps > 0.0 ? latency + latency_frames / fps : latency; }
  double pixel_noise = 0.0;  ///< camera.pixel_noise, px: sigma per axis per frame (needs fps > 0)
  bool quantize = false;     ///< camera.quantize: round each frame to whole pixels (needs fps > 0)
  /// camera.innovation (yih_wu_2020): naive x~ = x_meas(t_k) - x^(t), or delay_matched
  /// x~ = x_meas(t_k) - x^(t_k) with x^ at the capture time.
  enum class Innovation { kNaive, kDelayMatched };
  Innovation innovation = Innovation::kNaive;
  /// camera.velocity, for laws that need x': exact J(q, theta_k) q', or difference: the backward
  /// difference of the last two delivered frames (needs fps > 0).
  enum class Velocity { kExact, kDifference };
  Velocity velocity = Velocity::kExact;
  unsigned long long noise_seed = 0;  ///< camera.noise_seed: keys the pixel noise with the run
  // [actuator]
  Eigen::Vector2d tau_max{0.0, 0.0};  ///< actuator.tau_max, N m per joint; 0: no limit
  double rate_hz = 0.0;               ///< actuator.rate_hz; 0: continuous torque, else a zero-order hold
  // [robot]: unmodelled dynamics
  Eigen::Vector2d friction_viscous{0.0, 0.0};  ///< robot.friction_viscous, N m s/rad per joint
  Eigen::Vector2d friction_coulomb{0.0, 0.0};  ///< robot.friction_coulomb, N m per joint
  double friction_smoothing = 0.01;  ///< robot.friction_smoothing, rad/s: Coulomb c tanh(q' / this)
  double payload_mass = 0.0;         ///< robot.payload_mass, kg: a point mass at the tip
  double payload_time = 0.0;         ///< robot.payload_time, s: from this time on

  bool camera_sampled() const { return fps > 0.0; }
  bool torque_limited() const { return tau_max(0) > 0.0 || tau_max(1) > 0.0; }
  bool torque_held() const { return rate_hz > 0.0; }
  bool friction() const { return (friction_viscous.array() != 0.0).any() || (friction_coulomb.array() != 0.0).any(); }
  bool payload() const { return payload_mass > 0.0; }
  /// Any effect on: the run uses the loop with effects (closed_loop/effects.h).
  bool any() const { return camera_sampled() || torque_limited() || torque_held() || friction() || payload(); }
  /// Sampling, latency, noise or a held torque: the loop itself changes, the theorem claims
  /// nothing, and the run is marked outside the theory.
  bool outside_theory() const { return camera_sampled() || torque_held(); }
};

/// Which draw of which sweep a run is (set by DrawRun and StoredRunConfig, never a key): with
/// camera.noise_seed it keys the pixel noise, so that replay, threads and ranks give the same bits.
struct NoiseStream {
  unsigned long long sweep_seed = 0;  ///< sweep.seed (0 for a single run)
  long draw = 0;                      ///< the run's draw, run / grid points (0 for a single run)
};

/// How one swept key is drawn, per element, independently:
///   [factor] uniform LO HI | loguniform LO HI | normal MEAN SD [LO HI]  (normal: clipped)
/// With `factor` the draw multiplies the key's reference value: the TRUE parameters for
/// initial.theta_d_hat and initial.theta_k_hat, the configured value for any other key.
///
/// Or a grid, `[factor] grid V1 V2 ...` (numbers) or `grid W1 W2 ...` (the words a word key
/// takes, e.g. controller.projection): every element of the key is its own axis over the values
/// (a 4-vector with 3 values is 81 grid points), and the sweep runs the Cartesian product of
/// every grid axis, times sweep.runs random draws (sweep.h says how runs are numbered).
struct SweptKey {
  enum class Distribution { kUniform, kLogUniform, kNormal, kGrid };
  std::string key;   ///< e.g. "initial.theta_k_hat"
  bool factor = false;
  Distribution distribution = Distribution::kUniform;
  double a = 0.0, b = 0.0;           ///< lo hi, or mean sd
  double lo = -HUGE_VAL, hi = HUGE_VAL;  ///< clipping of the normal
  /// kGrid: the values (numbers), or for a word key 0 .. n-1, the indices into `words`; a word
  /// is stored in /sweep/draws as its index.
  std::vector<double> grid;
  std::vector<std::string> words;  ///< kGrid of a word key: the words, in the order given
  std::string spec;  ///< the text it was read from
};

/// The [sweep] section: how many runs, the seed, and what is drawn for each run.
/// The most runs a sweep may have (sweep.runs, and grid points x sweep.runs): the one place the
/// limit is written. Validate, the CLI's count options and the file reader all use it.
inline constexpr long kMaxRuns = 1000000000L;
inline constexpr const char* kMaxRunsText = "1e9";  ///< kMaxRuns as the messages write it

struct SweepConfig {
  long runs = 0;          ///< 0: no sweep section; with grids, the draws per grid point (at most kMaxRuns)
  unsigned long long seed = 0;
  std::vector<SweptKey> keys;  ///< in the order of ConfigKeys()
};

struct Config {
  model::ArmParameters robot;
  camera::CameraParameters camera;
  ControllerConfig controller;
  bool allow_unstable_gains = false;  ///< run even if the type's gain condition ((26) for yih_wu_2020) fails
  InitialConfig initial;
  TrajectoryConfig trajectory;
  SolverConfig solver;
  OutputConfig output;
  EffectsConfig effects;
  NoiseStream noise_stream;
  /// Not a key: set by DrawRun and StoredRunConfig when the base sweeps an effect, so that every
  /// run of the sweep uses the loop with effects, those whose values are off included.
  bool effects_loop = false;
  SweepConfig sweep;
  /// Keys of [controller] and [trajectory] given explicitly (INI or command line): a key the
  /// law or the trajectory type does not read is refused by Validate, naming the type. (The
  /// complete [trajectory] section that atc wrote before it left other types' keys out of
  /// ToIni marks only the keys of its own type: ApplyIni, docs/input-ranges.md.)
  std::set<std::string> explicit_keys;
};

/// One configuration key: its name, unit and help, and how to read and write it.
struct KeySpec {
  std::string name;  ///< "section.key"
  std::string unit;
  std::string help;
  void (*set)(Config&, const std::string& key, const std::string& value);
  std::string (*get)(const Config&);
  bool integer = false;  ///< a swept draw is rounded to the nearest integer
  /// What `factor` multiplies in a sweep: the true parameters for the initial estimates; null
  /// for the configured value.
  std::vector<double> (*reference)(const Config&) = nullptr;
};

/// Every key, in section order. Section names are the part before the dot.
const std::vector<KeySpec>& ConfigKeys();

/// A value as an error message shows it: control bytes (NUL included) and bytes that are not
/// UTF-8 as \xHH, invisible characters (a BOM U+FEFF, zero-width spaces, U+00A0) as \uXXXX,
/// and at most `max` bytes of the value followed by "... (N bytes)". Messages are one line that
/// a C string can carry whole.
std::string ShowValue(const std::string& value, size_t max = 60);

/// Applies INI text (file contents) to cfg. Per line: '#' starts a comment, blank lines are
/// skipped, `[section]` prefixes the keys below it, `key = value` splits at the first '=';
/// whitespace around names and values is trimmed. Throws ConfigError on any other line (naming
/// `origin:LINE`), on unknown or duplicated keys, unknown sections and unparsable values.
void ApplyIni(Config& cfg, const std::string& ini_text, const std::string& origin);
/// Reads a file and applies it. Throws ConfigError if it cannot be read.
void ApplyIniFile(Config& cfg, const std::string& path);
/// Applies `section.key = value` overrides, in order.
void ApplyOverrides(Config& cfg, const std::vector<std::pair<std::string, std::string>>& kv);
/// Checks every constraint that is not a matter of syntax (signs, ranges, (26), J^ at t = 0).
/// Throws ConfigError naming the key.
void Validate(const Config& cfg);
/// Refuses (ConfigError naming solver.method) a configuration whose method cannot give forward
/// sensitivities (solver::HasSensitivities: erk, dirk, auto), for `command` ("atc sens", "atc tune").
void RequireSensitivities(const Config& cfg, const std::string& command);
/// solver.method's word for m: "bdf", "adams", "erk", "dirk" or "auto" (solver::MethodName, for
/// the layers that do not include the solver: io writes it into /runs `method`).
const char* MethodWord(solver::Method m);
/// The fully resolved configuration as INI text; ApplyIni(Config{}, ToIni(c)) gives back c
/// exactly (numbers are written with 17 significant digits). Keys of a trajectory type the
/// configuration never takes (trajectory.radius with type = setpoint) are not written.
std::string ToIni(const Config& cfg);
/// The text a sweep's identity (ConfigHash) is a hash of: ToIni's, with the keys of every
/// trajectory type, as ToIni wrote them before it left those out. So the hash of a sweep is what
/// it was when it was started, whichever release resumes it.
std::string IdentityIni(const Config& cfg);
/// Keys of the trajectory types cfg does not take are no longer marked as given (a run of a
/// sweep whose grid of trajectory.type gave the base keys of several types).
void ForgetOtherTrajectoryKeys(Config& cfg);

/// The value of `key` in cfg, as ToIni writes it.
std::string KeyValue(const Config& cfg, const std::string& key);
/// Throws ConfigError "KEY = 'VALUE': WHY" with the key's value in cfg.
[[noreturn]] void RefuseKey(const Config& cfg, const std::string& key, const std::string& why);
/// Refuses (RefuseKey) a `key` whose value v is not > 0, or has an entry that is not.
void RequirePositive(const Config& cfg, const std::string& key, const double* v, int n = 1);

/// Whether a run of cfg uses the loop with effects (closed_loop/effects.h), and so its state
/// layout: an effect is on (cfg.effects.any()), or cfg's [sweep] section sweeps or grids an
/// effect key (any key of [actuator]; camera.fps, latency, pixel_noise, quantize, innovation,
/// velocity, noise_seed; robot.friction_*, robot.payload_*), or cfg.effects_loop is set. Of a
/// sweep's base it is the same for every run, the runs whose effects are off included.
bool UsesEffectsLoop(const Config& cfg);
/// Whether `key` ("section.key") is one of the effect keys UsesEffectsLoop names.
bool IsEffectKey(const std::string& key);

/// Parses a distribution spec of [sweep] for `key` (throws ConfigError naming sweep.KEY).
SweptKey ParseSweptKey(const std::string& key, const std::string& spec);

/// The objects of the closed loop that a configuration describes.
control::DesiredTrajectory MakeTrajectory(const TrajectoryConfig& t);
/// The solver options for a loop with these state blocks (sizes in order; solver.atol per block).
solver::SolverOptions MakeSolverOptions(const SolverConfig& s, const std::vector<int>& block_sizes);

}  // namespace atc::experiment
