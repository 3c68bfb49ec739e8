// desired_compensation: a control law for atc, made by `atc law new desired_compensation --from slotine_li_known_kinematics` (docs/writing-a-law.md).
// This file is yours: edit the law below, then
//   atc law build DIR              compiles it into DIR/desired_compensation.so (about a minute)
//   atc law check desired_compensation --law-path DIR   the property suite (certificate, Jacobian, q_r'', mutations)
//   atc run --config DIR/desired_compensation.ini --output desired_compensation.h5
// What to fill in (control/declarations.h and control/registration.h list every declaration):
//   Calc()        the law: its torque tau and the rates of its own states;
//   V(), Dissipation(), Defect(), MarginNorm2(), MarginCoefficient(), SatisfiesGainCondition():
//                 its Lyapunov certificate, with dV/dt + grad V . f = Dissipation + Defect at every state;
//   kMutations    deliberate sign errors that `atc law check` must catch;
//   kGainKeys     the [controller] keys it reads into its Gains; kSummary, kBlocks, kChannels, kFigures;
//   ValidateLaw() (at the end) what only this law checks in a configuration.
// Its C++ types live in namespace atc::control::law_desired_compensation, so that they are not the built-in law's.

#pragma once
/// @file
/// The worked example of docs/writing-a-law.md: Slotine and Li's adaptive law with the regressor
/// evaluated on the desired trajectory ("desired compensation", after N. Sadegh and R. Horowitz,
/// IJRR 9(3), 1990), in task space with the known camera, as a law module:
/// `controller.type = desired_compensation`. Made by
///   atc law new desired_compensation --dir examples/laws/desired_compensation --from slotine_li_known_kinematics
/// and then edited in three places (Terms, Calc, Defect). Notation: Δx = x - x_d, Δx' = x' - x_d'.
///
///   q_r'  = J^-1 (x_d' - alpha Δx),  q_r'' = J^-1 (x_d'' - alpha Δx' - J' q_r'),  s = q' - q_r'
///   q_d with x(q_d) = x_d (the two-link inverse kinematics with the known camera, the image
///       offset measured as x - x(q), on the elbow branch of the measured q)
///   q_d' = J(q_d)^-1 x_d',  q_d'' = J(q_d)^-1 (x_d'' - J'(q_d, q_d') q_d')
///   Y_d = Y(q_d, q_d', q_d', q_d'')       the regressor on the desired trajectory alone
///   tau = -J^T (kv Δx' + kp Δx) + Y_d theta_d^
///   theta_d^' = -Gamma_d Y_d^T s
///
/// Certificate (the same V as slotine_li_known_kinematics):
///   V  = 1/2 s^T M s + 1/2 (kp + alpha kv) |Δx|^2 + 1/2 theta_d~^T Gamma_d^-1 theta_d~
///   V' = -kv |Δx'|^2 - alpha kp |Δx|^2  +  s^T (Y_d - Y_r) theta_d
///        (dissipation)                     (defect: what Y_d misses of Y_r, not sign-definite)
/// The theta~ terms cancel because the update uses Y_d too. The desired-compensation proofs bound
/// the defect with gains large enough near the trajectory; this law claims only the identity.

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include <Eigen/Core>

#include "atc/camera/fixed_camera.h"
#include "atc/control/declarations.h"
#include "atc/control/registration.h"
#include "atc/control/trajectory.h"
#include "atc/model/two_link_arm.h"

namespace atc::control::law_desired_compensation {

/// S: double, or an AD scalar (as YihWu2020GainsT).
template <typename S = double> struct SlotineLiGainsT {
  S kp = 1.0;
  S kv = 0.1;
  S alpha = 10.0;
  model::Vec5<S> gamma_d = model::Vec5<S>::Constant(S(0.5));

  /// The differentiable gains: f(KEY, i, scalar), KEY the [controller] key, i its entry (-1: scalar).
  template <typename F> void ForEachScalar(F&& f) {
    f("kp", -1, kp);
    f("kv", -1, kv);
    f("alpha", -1, alpha);
    for (int i = 0; i < model::kDynamicParameters; ++i) f("gamma_d", i, gamma_d(i));
  }
};
using SlotineLiGains = SlotineLiGainsT<>;

template <typename T> struct SlotineLiTerms {
  model::JointTrig<T> trig;
  model::Vec2<T> x;          ///< measured image position (px)
  model::Vec2<T> xdot;       ///< measured image velocity J q' (px/s)
  DesiredSample<T> desired;
  model::Vec2<T> dx;         ///< Δx = x - x_d
  model::Vec2<T> dxdot;      ///< Δx' = x' - x_d'
  model::Mat2<T> J;          ///< J(q, theta_k), exact
  T det_J;
  model::Vec2<T> qr_dot, qr_ddot, s;
  model::Regressor<T> Y_r;
  model::JointTrig<T> trig_d;  ///< sin/cos of q_d, the joint angles with x(q_d) = x_d (known camera)
  model::Vec2<T> qd_dot, qd_ddot;  ///< q_d' = J(q_d)^-1 x_d', q_d'' = J(q_d)^-1 (x_d'' - J'(q_d, q_d') q_d')
  model::Regressor<T> Y_d;     ///< Y(q_d, q_d', q_d', q_d''): the regressor on the desired trajectory
  model::Vec2<T> tau;
  model::Vec5<T> rates;  ///< theta_d^'
};

/// Deliberate sign errors (tests only; separate instantiations, see YihWu2020Mutation).
enum class SlotineLiMutation { kNone, kDynamicUpdateSign, kFeedbackSign, kVelocityErrorSign };

template <SlotineLiMutation kMutation = SlotineLiMutation::kNone, typename S = double> class SlotineLiLaw {
 public:
  static constexpr const char* kType = "desired_compensation";
  static constexpr int kStates = 5;
  static constexpr std::array<BlockSpec, 1> kBlocks{{{"theta_d_hat", 5, "kg m^2 | kg m", 1.0}}};
  static constexpr std::array<ChannelSpec, 1> kChannels{{{"det_J", 1, "px^2"}}};
  static constexpr std::array<StopSpec, 1> kStops{{
      {"singular_jacobian", "|det J| fell below solver.det_threshold * |det J(q(0))|"},
  }};
  static constexpr std::array<const char*, 2> kFigures{{
      "final_theta_d_rel_error",  ///< |theta_d^ - theta_d| / |theta_d| at the last sample
      "min_det_ratio",            ///< min_k |det J| / |det J(q(0))|
  }};
  static constexpr bool kNeedsImageVelocity = true;
  static constexpr const char* kGainCondition = "kp, kv, alpha, gamma_d > 0";
  static constexpr const char* kDissipation = "-kv |x' - x_d'|^2 - alpha kp |x - x_d|^2";
  template <typename T> using Terms = SlotineLiTerms<T>;
  using Gains = SlotineLiGainsT<S>;

  // ---- Registration (control/registration.h) -------------------------------------------------
  static constexpr const char* kSummary =
      "desired compensation: Slotine & Li with the regressor on the desired trajectory (a law module; 9 states)";
  static constexpr const char* kIgnores =
      "initial.theta_k_hat and initial.x_tilde (it knows theta_k and has no observer)";
  static constexpr const char* kObserverBlock = nullptr;
  using Mutation = SlotineLiMutation;
  static constexpr bool kTesting = kMutation != Mutation::kNone;
  template <Mutation M> using WithMutation = SlotineLiLaw<M>;
  static constexpr std::array<MutationSpec<Mutation>, 3> kMutations{{
      {"dynamic_update_sign", Mutation::kDynamicUpdateSign},
      {"feedback_sign", Mutation::kFeedbackSign},
      {"velocity_error_sign", Mutation::kVelocityErrorSign},
  }};
  static constexpr auto kGainKeys = std::make_tuple(GainKey{"kp", &Gains::kp}, GainKey{"kv", &Gains::kv},
                                                    GainKey{"alpha", &Gains::alpha}, GainKey{"gamma_d", &Gains::gamma_d});

  /// The velocity of 1/2 s^T M s in V: an applied torque other than tau, and friction, add
  /// exactly s^T (tau_applied - tau - tau_f) to V' (declarations.h).
  template <typename T> const Vec2<T>& PowerVelocity(const Terms<T>& c) const { return c.s; }
  /// theta_k: the TRUE kinematic parameters, which this law knows.
  SlotineLiLaw(const Gains& gains, double g, const camera::Vec4<S>& theta_k) : gains_(gains), g_(g), theta_k_(theta_k) {}
  /// The law that knows the camera takes the true theta_k of the context.
  SlotineLiLaw(const Gains& gains, const LawContext& context) : SlotineLiLaw(gains, context.g, context.theta_k) {}
  const Gains& gains() const { return gains_; }
  /// The same law with gains, and the true theta_k it knows, of scalar S2 (as YihWu2020Law's).
  template <typename S2> using Rebound = SlotineLiLaw<kMutation, S2>;
  template <typename S2> Rebound<S2> Rebind(const SlotineLiGainsT<S2>& gains, const camera::Vec4<S2>& theta_k) const {
    return Rebound<S2>(gains, g_, theta_k);
  }

  template <typename T, typename Derived>
  Terms<T> Calc(const Measurement<T>& m, const Eigen::MatrixBase<Derived>& own, const DesiredSample<T>& desired) const {
    constexpr double fb = kMutation == SlotineLiMutation::kFeedbackSign ? 1.0 : -1.0;
    constexpr double dyn = kMutation == SlotineLiMutation::kDynamicUpdateSign ? 1.0 : -1.0;
    constexpr double vel = kMutation == SlotineLiMutation::kVelocityErrorSign ? -1.0 : 1.0;
    const Gains& k = gains_;
    Terms<T> c;
    c.trig = m.trig;
    c.x = m.x;
    c.xdot = m.xdot;
    c.desired = desired;
    c.dx = m.x - desired.x;
    c.dxdot = vel * m.xdot - desired.xdot;
    c.J = camera::ImageJacobian(m.trig, theta_k_);
    c.det_J = camera::Determinant(c.J);
    const model::Mat2<T> J_inv = Inverse2(c.J, c.det_J);
    c.qr_dot = J_inv * (desired.xdot - k.alpha * c.dx);
    const model::Mat2<T> J_dot = camera::ImageJacobianRate(m.trig, m.qd, theta_k_, camera::ThetaK::Zero());
    c.qr_ddot = J_inv * (desired.xddot - k.alpha * c.dxdot - J_dot * c.qr_dot);
    c.s = m.qd - c.qr_dot;
    c.Y_r = model::DynamicRegressor(m.trig, m.qd, c.qr_dot, c.qr_ddot, g_);
    // The desired joint trajectory q_d(t), from x_d with the known camera: the image offset x0 =
    // x - x(q) as measured (x0 is constant, so q_d depends on t only), then the two-link inverse
    // kinematics in units of l1, on the elbow branch of the measured q (the sign of sin q2).
    using std::sqrt;
    const T px = (desired.x(0) - m.x(0)) / theta_k_(0) + m.trig.c1 + theta_k_(1) / theta_k_(0) * m.trig.c12;
    const T py = (desired.x(1) - m.x(1)) / theta_k_(2) + m.trig.s1 + theta_k_(3) / theta_k_(2) * m.trig.s12;
    const S rho = theta_k_(1) / theta_k_(0);  // l2 / l1
    model::JointTrig<T> d;
    d.c2 = (px * px + py * py - 1.0 - rho * rho) / (2.0 * rho);
    d.s2 = (m.trig.s2 < 0.0 ? -1.0 : 1.0) * sqrt(1.0 - d.c2 * d.c2);
    const T a = 1.0 + rho * d.c2, b = rho * d.s2, n2 = a * a + b * b;
    d.c1 = (a * px + b * py) / n2;
    d.s1 = (a * py - b * px) / n2;
    d.c12 = d.c1 * d.c2 - d.s1 * d.s2;
    d.s12 = d.s1 * d.c2 + d.c1 * d.s2;
    c.trig_d = d;
    const model::Mat2<T> J_d = camera::ImageJacobian(d, theta_k_);
    const model::Mat2<T> J_d_inv = Inverse2(J_d, camera::Determinant(J_d));
    c.qd_dot = J_d_inv * desired.xdot;
    const model::Mat2<T> J_d_dot = camera::ImageJacobianRate(d, c.qd_dot, theta_k_, camera::ThetaK::Zero());
    c.qd_ddot = J_d_inv * (desired.xddot - J_d_dot * c.qd_dot);
    c.Y_d = model::DynamicRegressor(d, c.qd_dot, c.qd_dot, c.qd_ddot, g_);
    const model::Vec5<T> theta_d_hat = own.template segment<5>(0);
    c.tau = fb * (c.J.transpose() * (k.kv * c.dxdot + k.kp * c.dx)) + c.Y_d * theta_d_hat;
    c.rates = dyn * (k.gamma_d.template cast<T>().asDiagonal() * (c.Y_d.transpose() * c.s));
    return c;
  }

  template <typename E>
  Eigen::Matrix<E, kStates, 1> InitialState(const model::Vec2<E>&, const InitialEstimatesT<E>& e) const {
    return e.theta_d_hat;
  }

  // ---- Certificate --------------------------------------------------------------------------
  template <typename T, typename Derived>
  T V(const Terms<T>& c, const Eigen::MatrixBase<Derived>& own, const Truth<T>& truth) const {
    const Gains& k = gains_;
    const model::Vec5<T> td = own.template segment<5>(0) - truth.theta_d.template cast<T>();
    T V = 0.5 * c.s.dot(truth.M * c.s) + 0.5 * (k.kp + k.alpha * k.kv) * c.dx.squaredNorm();
    for (int i = 0; i < 5; ++i) V += 0.5 * td(i) * td(i) / k.gamma_d(i);
    return V;
  }
  template <typename T> T Dissipation(const Terms<T>& c) const {
    return -gains_.kv * c.dxdot.squaredNorm() - gains_.alpha * gains_.kp * c.dx.squaredNorm();
  }
  /// s^T (Y_d - Y_r) theta_d: the torque the regressor on the desired trajectory misses of the
  /// one Slotine-Li would apply with the true parameters. Not sign-definite: the desired
  /// compensation's proofs bound it with gains large enough on a neighbourhood of the trajectory.
  template <typename T, typename Derived>
  T Defect(const Terms<T>& c, const Eigen::MatrixBase<Derived>&, const Truth<T>& truth) const {
    return c.s.dot((c.Y_d - c.Y_r) * truth.theta_d.template cast<T>());
  }
  template <typename T> T MarginNorm2(const Terms<T>& c) const { return c.dx.squaredNorm() + c.dxdot.squaredNorm(); }
  double MarginCoefficient() const { return std::min(gains_.alpha * gains_.kp, gains_.kv); }
  bool SatisfiesGainCondition() const {
    return gains_.kp > 0 && gains_.kv > 0 && gains_.alpha > 0 && (gains_.gamma_d.array() > 0).all();
  }

  // ---- Declared outputs ---------------------------------------------------------------------
  void Channels(const Terms<double>& c, double* out) const { out[0] = c.det_J; }
  void Figures(const SampleLogView& log, const FigureContext& ctx, double* out) const {
    const int last = log.last();
    out[0] = RelativeError(log.state<model::kDynamicParameters>(last, ctx.own_state_offset), ctx.theta_d);
    out[1] = log.MinAbsRatio(ctx.own_channel_offset, ctx.det0);
  }
  template <typename Derived>
  void Stops(const model::JointTrig<double>& tr, const Eigen::MatrixBase<Derived>&, double det_floor_sq,
             double* g) const {
    const double det = camera::JacobianDeterminant(tr, theta_k_);
    g[0] = det * det - det_floor_sq;
  }

 private:
  Gains gains_;
  double g_;
  camera::Vec4<S> theta_k_;
};

using SlotineLiKnownKinematics = SlotineLiLaw<>;

}  // namespace atc::control

// ---- Registration: what atc law build compiles (experiment/law_module.h) ----------------------

#include "atc/experiment/config.h"
#include "atc/experiment/registered_laws.h"

namespace atc_law_desired_compensation {
using namespace ::atc;
using namespace ::atc::experiment;

/// The production law, registered as controller.type = desired_compensation.
using Law = ::atc::control::law_desired_compensation::SlotineLiKnownKinematics;

// What only this law checks in a configuration (ConfigError naming the key); its gains are checked as
// its kGainKeys declare. Copied from atc's src/experiment/registry_slotine_li.cc.
namespace {

void ValidateLaw(const Config&) {}

}  // namespace

}  // namespace atc_law_desired_compensation
