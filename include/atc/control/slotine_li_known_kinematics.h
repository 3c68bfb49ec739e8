#pragma once
/// @file
/// Layer 3 (control): the baseline that knows the camera, after J.-J. E. Slotine, W. Li, "On the
/// Adaptive Control of Robot Manipulators", IJRR 6(3):49-59, 1987, mapped to task space with the
/// exact J = J(q, theta_k) (docs/controllers.md section 2); `controller.type =
/// slotine_li_known_kinematics`. Notation: Δx = x - x_d, Δx' = x' - x_d', x' = J q' (the ideal
/// camera's image velocity).
///
///   q_r'  = J^-1 (x_d' - alpha Δx)
///   q_r'' = J^-1 (x_d'' - alpha Δx' - J' q_r'),    J' = sum_i dJ/dq_i q_i'
///   s = q' - q_r'
///   tau = -J^T (kv Δx' + kp Δx) + Y_r(q, q', q_r', q_r'') theta_d^
///   theta_d^' = -Gamma_d Y_r^T s
///
/// Certificate:
///   V  = 1/2 s^T M s + 1/2 (kp + alpha kv) |Δx|^2 + 1/2 theta_d~^T Gamma_d^-1 theta_d~
///   V' = -kv |Δx'|^2 - alpha kp |Δx|^2      (J s = Δx' + alpha Δx), no defect,
/// so V' <= -min(alpha kp, kv) |y|^2 with y = [Δx; Δx'], for any positive gains.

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

namespace atc::control {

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
  model::Vec2<T> tau;
  model::Vec5<T> rates;  ///< theta_d^'
};

/// Deliberate sign errors (tests only; separate instantiations, see YihWu2020Mutation).
enum class SlotineLiMutation { kNone, kDynamicUpdateSign, kFeedbackSign, kVelocityErrorSign };

template <SlotineLiMutation kMutation = SlotineLiMutation::kNone, typename S = double> class SlotineLiLaw {
 public:
  static constexpr const char* kType = "slotine_li_known_kinematics";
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
      "Slotine & Li (1987) in task space with the exact J: knows the camera (theta_d^; 9 states)";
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
    const model::Vec5<T> theta_d_hat = own.template segment<5>(0);
    c.tau = fb * (c.J.transpose() * (k.kv * c.dxdot + k.kp * c.dx)) + c.Y_r * theta_d_hat;
    c.rates = dyn * (k.gamma_d.template cast<T>().asDiagonal() * (c.Y_r.transpose() * c.s));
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
  template <typename T, typename Derived>
  T Defect(const Terms<T>&, const Eigen::MatrixBase<Derived>&, const Truth<T>&) const {
    return T(0.0);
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
