#pragma once
/// @file
/// Layer 4 (closed loop): the loop of a law with the effects the paper leaves out
/// (docs/effects.md): a sampled camera with latency and noise, torque
/// limits, a zero-order hold of the torque, joint friction and a payload. It wraps the ideal
/// loop (closed_loop.h) and has the same interface, so that one model class (effects_model.h)
/// and the Lyapunov tools (lyapunov.h) serve it.
///
/// State: z = [the ideal loop's integrated states; the held inputs (kHeldBlocks)]. The held
/// inputs are discrete state: constant between events, changed only by them
/// (experiment/events.h), and stored with the samples like any block, so that f(t, z) is a
/// function of the stored state alone and every check of the verifier reads them from the file.
///
///   what the law sees     x = the held frame (camera.fps > 0), else x(q);
///                         x' = the held backward difference (camera.velocity = difference),
///                              else J(q, theta_k) q';
///                         x^ at capture for the innovation (camera.innovation = delay_matched)
///   torque                tau_in = the held torque (actuator.rate_hz > 0), else the law's tau;
///                         tau_applied_i = clamp(tau_in_i, -tau_max_i, tau_max_i)
///   plant                 M q'' + C q' + G = tau_applied - tau_f,
///                         tau_f = b ∘ q' + c ∘ tanh(q' / w)   (w = robot.friction_smoothing:
///                         the Coulomb term smoothed so that f stays Lipschitz, slope c / w at 0)
///   payload               from robot.payload_time on, the true theta_d (plant and truth) is
///                         model::PayloadThetaD; the law is not told.
///
/// Certificate (the analyst's, with the TRUE parameters and the TRUE image position): V is the
/// ideal loop's V at the state (so it does not depend on what the camera delivered), with the
/// truth of the current payload. For a law whose V holds 1/2 v^T M v (v = s, or q' for the
/// transpose law: the law's PowerVelocity), a torque other than the law's and friction change
/// only q'', so exactly
///   V' = D_ideal + v^T (tau_applied - tau - tau_f)
/// which is the claimed rate: with limits, hold and friction the identity check stays exact and
/// V' <= 0 is a measured statement. A sampled camera also changes the law's own rates; there
/// the claim omits that term, the theory claims nothing, and the run is outside the theory.

#include <array>
#include <cmath>
#include <limits>

#include <Eigen/Core>
#include <unsupported/Eigen/AutoDiff>

#include "atc/closed_loop/closed_loop.h"
#include "atc/closed_loop/model.h"

namespace atc::closed_loop {

/// Which effects are on, in the loop's terms (experiment::EffectsConfig is the user's side).
struct EffectSettings {
  bool camera_sampled = false;       ///< the law sees the held frame
  bool delay_matched = false;        ///< its innovation uses x^ at the frame's capture
  bool velocity_difference = false;  ///< its x' is the held backward difference of frames
  bool torque_held = false;          ///< zero-order hold of the torque
  Eigen::Vector2d tau_max{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity()};
  bool friction = false;
  Eigen::Vector2d viscous{0.0, 0.0}, coulomb{0.0, 0.0};
  double smoothing = 0.01;           ///< rad/s
  model::ThetaD theta_d_payload = model::ThetaD::Zero();  ///< the truth with the payload on
  bool torque_limited() const { return std::isfinite(tau_max(0)) || std::isfinite(tau_max(1)); }
  /// What the law sees is what the ideal camera gives: its terms are the ideal loop's.
  bool sensor_ideal() const { return !camera_sampled && !velocity_difference && !delay_matched; }
  bool outside_theory() const { return camera_sampled || torque_held; }
};

/// The held inputs, after the integrated states, in this order.
inline constexpr std::array<control::BlockSpec, 6> kHeldBlocks{{
    {"x_held", 2, "px", 1000.0},           ///< the frame the law holds (camera.fps > 0)
    {"x_hat_at_capture", 2, "px", 1000.0}, ///< x^ when that frame was captured (delay_matched)
    {"xdot_held", 2, "px/s", 1000.0},      ///< (x_k - x_k-1) fps of the last two frames (difference)
    {"tau_held", 2, "N m", 100.0},         ///< the held commanded torque (actuator.rate_hz > 0)
    {"payload_mass", 1, "kg", 1.0},        ///< 0 before robot.payload_time, then robot.payload_mass
    {"segment", 1, "", 1.0},               ///< events so far: samples with equal values lie between the same events
}};
inline constexpr int kHeldStates = control::TotalSize(kHeldBlocks);
/// Offsets of the held inputs among them, from kHeldBlocks.
namespace held {
inline constexpr int kX = control::OffsetOf(kHeldBlocks, "x_held"), kXHat = control::OffsetOf(kHeldBlocks, "x_hat_at_capture"),
                     kXdot = control::OffsetOf(kHeldBlocks, "xdot_held"), kTau = control::OffsetOf(kHeldBlocks, "tau_held"),
                     kPayload = control::OffsetOf(kHeldBlocks, "payload_mass"),
                     kSegment = control::OffsetOf(kHeldBlocks, "segment");
static_assert(control::SizeOf(kHeldBlocks, "x_held") == 2 && control::SizeOf(kHeldBlocks, "x_hat_at_capture") == 2 &&
                  control::SizeOf(kHeldBlocks, "xdot_held") == 2 && control::SizeOf(kHeldBlocks, "tau_held") == 2 &&
                  control::SizeOf(kHeldBlocks, "payload_mass") == 1 && control::SizeOf(kHeldBlocks, "segment") == 1,
              "the held inputs have the sizes their readers assume");
}  // namespace held
/// The layout (Model::held_layout) of held inputs that start at `at` in the state.
constexpr HeldLayout HeldLayoutAt(int at) {
  return {at + held::kX, at + held::kXHat, at + held::kXdot, at + held::kTau, at + held::kPayload, at + held::kSegment};
}
/// The channels the loop with effects logs after the law's own.
inline constexpr std::array<control::ChannelSpec, 4> kEffectChannels{{
    {"x_measured", 2, "px"},      ///< the image position the law used (the held frame, or x(q))
    {"tau_commanded", 2, "N m"},  ///< the law's tau at the sample (before the hold and the limit)
    {"tau_friction", 2, "N m"},   ///< tau_f
    {"saturated", 1, ""},         ///< joints at their torque limit
}};
/// Offsets of the effect channels among them, from kEffectChannels.
namespace effect_channel {
inline constexpr int kXMeasured = control::OffsetOf(kEffectChannels, "x_measured"),
                     kTauCommanded = control::OffsetOf(kEffectChannels, "tau_commanded"),
                     kTauFriction = control::OffsetOf(kEffectChannels, "tau_friction"),
                     kSaturated = control::OffsetOf(kEffectChannels, "saturated");
static_assert(control::SizeOf(kEffectChannels, "x_measured") == 2 && control::SizeOf(kEffectChannels, "tau_commanded") == 2 &&
                  control::SizeOf(kEffectChannels, "tau_friction") == 2 && control::SizeOf(kEffectChannels, "saturated") == 1,
              "the effect channels have the sizes their writers assume");
}  // namespace effect_channel

inline double ValueOf(double x) { return x; }
template <class D> double ValueOf(const Eigen::AutoDiffScalar<D>& x) { return x.value(); }

/// What reaches the joints at one instant.
template <typename T> struct Drive {
  model::Vec2<T> tau_applied;  ///< after the hold and the limit
  model::Vec2<T> tau_f;        ///< friction
  int saturated = 0;           ///< joints at their limit
};

/// Plant and Sensor: as ClosedLoop's (their parameters' scalar is double but for a sensitivity
/// analysis, sensitivity/loop_sensitivity.h).
template <class Law, class Plant = model::TwoLinkArm, class Sensor = camera::FixedCamera> class EffectsLoop {
 public:
  using Ideal = ClosedLoop<Law, Plant, Sensor>;
  static constexpr int kIntegrated = Ideal::kSize;
  static constexpr int kHeldAt = kIntegrated;
  static constexpr int kSize = kIntegrated + kHeldStates;
  static constexpr int kOwn = Ideal::kOwn;
  template <typename T> using State = Eigen::Matrix<T, kSize, 1>;
  template <typename T> using Terms = typename Ideal::template Terms<T>;

  EffectsLoop(const Ideal& ideal, const EffectSettings& s)
      : ideal_(ideal), payload_arm_(ideal.arm().params(), s.theta_d_payload), s_(s) {}
  /// With the plant that carries the payload given (its true theta_d is not s.theta_d_payload's
  /// scalar in a sensitivity analysis).
  EffectsLoop(const Ideal& ideal, const EffectSettings& s, const Plant& payload_plant)
      : ideal_(ideal), payload_arm_(payload_plant), s_(s) {}

  const Ideal& ideal() const { return ideal_; }
  const EffectSettings& settings() const { return s_; }
  const Plant& arm() const { return ideal_.arm(); }
  const Plant& payload_arm() const { return payload_arm_; }
  const Sensor& camera() const { return ideal_.camera(); }
  const Law& law() const { return ideal_.law(); }
  const control::DesiredTrajectory& trajectory() const { return ideal_.trajectory(); }

  template <typename Derived> static bool PayloadOn(const Eigen::MatrixBase<Derived>& z) {
    return ValueOf(z(kHeldAt + held::kPayload)) > 0.0;
  }
  /// The true theta_d at z (the payload's once it is on).
  template <typename Derived> const model::ThetaD& TrueThetaD(const Eigen::MatrixBase<Derived>& z) const {
    return PayloadOn(z) ? payload_arm_.theta_d() : ideal_.arm().theta_d();
  }

  /// What the sensors deliver at z: the ideal measurement with the held values in place.
  template <typename T, typename Derived> control::Measurement<T> Measure(const Eigen::MatrixBase<Derived>& z) const {
    control::Measurement<T> m = ideal_.template Measure<T>(z);
    if (s_.camera_sampled) m.x = z.template segment<2>(kHeldAt + held::kX);
    if constexpr (Law::kNeedsImageVelocity)
      if (s_.velocity_difference) m.xdot = z.template segment<2>(kHeldAt + held::kXdot);
    if (s_.delay_matched) {
      m.has_x_hat_at_capture = true;
      m.x_hat_at_capture = z.template segment<2>(kHeldAt + held::kXHat);
    }
    return m;
  }
  /// The law's terms at (t, z), from what the sensors delivered.
  template <typename T, typename Derived> Terms<T> CalcControl(const T& t, const Eigen::MatrixBase<Derived>& z) const {
    return law().Calc(Measure<T>(z), z.template segment<kOwn>(kPlantStates), trajectory().template Evaluate<T>(t));
  }
  /// The ideal loop's terms at (t, z): the true x and x', what V is a function of.
  template <typename T, typename Derived> Terms<T> CalcIdealControl(const T& t, const Eigen::MatrixBase<Derived>& z) const {
    return ideal_.CalcControl(t, z);
  }

  /// The torque that reaches the joints, and friction, for the law's torque tau at z.
  template <typename T, typename Derived> Drive<T> Actuate(const model::Vec2<T>& tau, const Eigen::MatrixBase<Derived>& z) const {
    Drive<T> d;
    if (s_.torque_held)
      d.tau_applied = z.template segment<2>(kHeldAt + held::kTau);
    else
      d.tau_applied = tau;
    for (int i = 0; i < 2; ++i) {
      if (ValueOf(d.tau_applied(i)) > s_.tau_max(i)) {
        d.tau_applied(i) = T(s_.tau_max(i));
        ++d.saturated;
      } else if (ValueOf(d.tau_applied(i)) < -s_.tau_max(i)) {
        d.tau_applied(i) = T(-s_.tau_max(i));
        ++d.saturated;
      }
    }
    if (s_.friction) {
      using std::tanh;
      const model::Vec2<T> qd = z.template segment<2>(kQdot);
      for (int i = 0; i < 2; ++i) d.tau_f(i) = s_.viscous(i) * qd(i) + s_.coulomb(i) * tanh(qd(i) / s_.smoothing);
    } else {
      d.tau_f.setZero();
    }
    return d;
  }

  /// z' = f(t, z); the held inputs' rates are 0. Returns the law's terms.
  template <typename T, typename Derived, typename DerivedOut>
  Terms<T> CalcDerivatives(const T& t, const Eigen::MatrixBase<Derived>& z, Eigen::MatrixBase<DerivedOut>& zdot) const {
    const Terms<T> c = CalcControl(t, z);
    const Drive<T> d = Actuate(c.tau, z);
    const model::Vec2<T> qd = z.template segment<2>(kQdot);
    const Plant& plant = PayloadOn(z) ? payload_arm_ : ideal_.arm();
    zdot.template segment<2>(kQ) = qd;
    zdot.template segment<2>(kQdot) = plant.Acceleration(c.trig, qd, model::Vec2<T>(d.tau_applied - d.tau_f));
    zdot.template segment<kOwn>(kPlantStates) = c.rates;
    for (int i = kIntegrated; i < kSize; ++i) zdot(i) = T(0.0);
    return c;
  }

  /// ∂f/∂z of the integrated states (kIntegrated squared), the held inputs constant.
  Eigen::Matrix<double, kIntegrated, kIntegrated> Jacobian(double t, const State<double>& z) const {
    using Deriv = Eigen::Matrix<double, kIntegrated, 1>;
    using AD = Eigen::AutoDiffScalar<Deriv>;
    State<AD> za, fa;
    for (int i = 0; i < kIntegrated; ++i) za(i) = AD(z(i), kIntegrated, i);
    for (int i = kIntegrated; i < kSize; ++i) za(i) = AD(z(i), Deriv::Zero());
    CalcDerivatives(AD(t), za, fa);
    Eigen::Matrix<double, kIntegrated, kIntegrated> J;
    for (int i = 0; i < kIntegrated; ++i) J.row(i) = fa(i).derivatives().transpose();
    return J;
  }

  /// The truth at z for the analyst's V.
  template <typename T, typename Derived> control::Truth<T> TruthAt(const Terms<T>& ideal_terms, const Eigen::MatrixBase<Derived>& z) const {
    const model::ThetaD& td = TrueThetaD(z);
    return {model::InertiaMatrix(ideal_terms.trig, td), td, camera().theta_k()};
  }
  /// V at z from the ideal terms there.
  template <typename T, typename Derived> T LyapunovValue(const Terms<T>& ideal_terms, const Eigen::MatrixBase<Derived>& z) const {
    return law().V(ideal_terms, z.template segment<kOwn>(kPlantStates), TruthAt(ideal_terms, z));
  }
  /// V(t, z); any scalar type (AutoDiff gives its gradient).
  template <typename T, typename Derived> T LyapunovValue(const T& t, const Eigen::MatrixBase<Derived>& z) const {
    return LyapunovValue(CalcIdealControl(t, z), z);
  }
  /// The ideal certificate's defect plus the actuator's v^T (tau_applied - tau - tau_f), with the
  /// ideal terms and the drive of the law's actual torque.
  template <typename Derived>
  double Defect(const Terms<double>& ideal_terms, const Drive<double>& d, const Eigen::MatrixBase<Derived>& z) const {
    const double ideal = law().Defect(ideal_terms, z.template segment<kOwn>(kPlantStates), TruthAt(ideal_terms, z));
    const model::Vec2<double>& v = law().PowerVelocity(ideal_terms);
    return ideal + v.dot(d.tau_applied - ideal_terms.tau - d.tau_f);
  }

  State<double> InitialState(const Eigen::Vector2d& q0, const Eigen::Vector2d& qd0,
                             const control::InitialEstimates& estimates) const {
    State<double> z = State<double>::Zero();
    z.template head<kIntegrated>() = ideal_.InitialState(q0, qd0, estimates);
    return z;
  }

 private:
  Ideal ideal_;
  Plant payload_arm_;
  EffectSettings s_;
};

}  // namespace atc::closed_loop
