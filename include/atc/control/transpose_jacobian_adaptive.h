#pragma once
/// @file
/// Layer 3 (control): set-point control with the transpose of the estimated Jacobian and
/// adaptive gravity, after Cheah, Hirano, Kawamura, Arimoto (IEEE T-RA 19(4), 2003) and Cheah,
/// Liu, Slotine (ICRA 2004); docs/controllers.md section 4; `controller.type =
/// transpose_jacobian_adaptive`. Constant x_d only (tracking is outside its theory: refused).
/// Δx = x - x_d; J^ = J(q, theta_k^); theta_g = [t4, t5], the gravity entries of theta_d.
///
///   tau = -J^^T kp Δx - kd q' + Y_g(q) theta_g^,     Y_g = g [[c1, c12], [0, c12]]
///   theta_k^' = +Gamma_k Y_k(q, q')^T kp Δx
///   theta_g^' = -Gamma_g Y_g^T q'
///
/// Certificate (x_d' = 0; J^ q' = x' + Y_k theta_k~):
///   V  = 1/2 q'^T M q' + 1/2 kp |Δx|^2 + 1/2 theta_k~^T Gamma_k^-1 theta_k~ + 1/2 theta_g~^T Gamma_g^-1 theta_g~
///   V' = -kd |q'|^2   (no defect)
/// kd is a JOINT damping (N m s/rad). No J^^-1 and no x': the torque stays bounded where J^ is
/// singular, so a singular J^ is no stop for this law (det J^ is still logged and its minimum
/// recorded). Gamma_g is controller.gamma_g; a configuration without it takes entries 4 and 5 of
/// controller.gamma_d (the legacy spelling, which configurations written before gamma_g use).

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
template <typename S = double> struct TransposeJacobianGainsT {
  S kp = 1.0;
  S kd = 1000.0;  ///< N m s/rad
  camera::Vec4<S> gamma_k = camera::Vec4<S>::Constant(S(100.0));
  model::Vec2<S> gamma_g = model::Vec2<S>::Constant(S(0.5));

  /// The differentiable gains: f(KEY, i, scalar), KEY the [controller] key, i its entry (-1: scalar).
  /// Gamma_g is set by entries 4 and 5 of controller.gamma_d (indices 3 and 4).
  template <typename F> void ForEachScalar(F&& f) {
    f("kp", -1, kp);
    f("kd", -1, kd);
    for (int i = 0; i < camera::kKinematicParameters; ++i) f("gamma_k", i, gamma_k(i));
    for (int i = 0; i < model::kGravityParameters; ++i) f("gamma_d", model::kGravityAt + i, gamma_g(i));
  }
};
using TransposeJacobianGains = TransposeJacobianGainsT<>;

template <typename T> struct TransposeJacobianTerms {
  model::JointTrig<T> trig;
  model::Vec2<T> x;
  DesiredSample<T> desired;
  model::Vec2<T> dx;  ///< Δx
  model::Mat2<T> J_hat;
  T det_J_hat;
  model::Vec2<T> qd;  ///< q' (the margin's y)
  model::GravityRegressor<T> Y_g;
  model::Vec2<T> tau;
  Eigen::Matrix<T, camera::kKinematicParameters + model::kGravityParameters, 1> rates;  ///< [theta_k^'; theta_g^']
};

/// Deliberate sign errors (tests only; separate instantiations, see YihWu2020Mutation).
enum class TransposeJacobianMutation { kNone, kKinematicUpdateSign, kGravityUpdateSign, kFeedbackSign };

template <TransposeJacobianMutation kMutation = TransposeJacobianMutation::kNone, typename S = double>
class TransposeJacobianLaw {
 public:
  static constexpr const char* kType = "transpose_jacobian_adaptive";
  static constexpr int kStates = camera::kKinematicParameters + model::kGravityParameters;
  static constexpr std::array<BlockSpec, 2> kBlocks{{
      {"theta_k_hat", camera::kKinematicParameters, "px/rad", 1000.0},
      {"theta_g_hat", model::kGravityParameters, "kg m", 1.0},
  }};
  static constexpr int kThetaKAt = OffsetOf(kBlocks, "theta_k_hat"), kThetaGAt = OffsetOf(kBlocks, "theta_g_hat");
  static constexpr std::array<ChannelSpec, 1> kChannels{{{"det_J_hat", 1, "px^2"}}};
  static constexpr std::array<StopSpec, 0> kStops{};  // no J^^-1: a singular J^ stops nothing
  static constexpr std::array<const char*, 3> kFigures{{
      "final_theta_k_rel_error",  ///< |theta_k^ - theta_k| / |theta_k| at the last sample
      "final_theta_g_rel_error",  ///< |theta_g^ - theta_g| / |theta_g|
      "min_det_ratio",            ///< min_k |det J^| / |det J(q(0))| (recorded, not a stop)
  }};
  static constexpr bool kNeedsImageVelocity = false;
  static constexpr const char* kGainCondition = "kp, kd, gamma_k, gamma_g > 0 and a constant x_d";
  static constexpr const char* kDissipation = "-kd |q'|^2";
  template <typename T> using Terms = TransposeJacobianTerms<T>;
  using Gains = TransposeJacobianGainsT<S>;

  // ---- Registration (control/registration.h) -------------------------------------------------
  static constexpr const char* kSummary =
      "set-point control with J^^T and adaptive gravity, no J^ inverse (theta_k^, theta_g^; 10 states); set-point only";
  static constexpr const char* kIgnores =
      "initial.x_tilde and entries 1-3 of initial.theta_d_hat (entries 4, 5 start theta_g^)";
  static constexpr const char* kObserverBlock = nullptr;
  using Mutation = TransposeJacobianMutation;
  static constexpr bool kTesting = kMutation != Mutation::kNone;
  template <Mutation M> using WithMutation = TransposeJacobianLaw<M>;
  static constexpr std::array<MutationSpec<Mutation>, 3> kMutations{{
      {"kinematic_update_sign", Mutation::kKinematicUpdateSign},
      {"gravity_update_sign", Mutation::kGravityUpdateSign},
      {"feedback_sign", Mutation::kFeedbackSign},
  }};
  /// Gamma_g is controller.gamma_g, or (legacy, when gamma_g is not given) entries 4 and 5 of
  /// controller.gamma_d, every entry of which must then be > 0 as before.
  static constexpr auto kGainKeys =
      std::make_tuple(GainKey{"kp", &Gains::kp}, GainKey{"kd", &Gains::kd}, GainKey{"gamma_k", &Gains::gamma_k},
                      GainKey{"gamma_g", &Gains::gamma_g},
                      GainKey{"gamma_d", &Gains::gamma_g, GainBound::kPositive, model::kGravityAt, "gamma_g"});

  TransposeJacobianLaw(const Gains& gains, double g) : gains_(gains), g_(g) {}
  TransposeJacobianLaw(const Gains& gains, const LawContext& context) : TransposeJacobianLaw(gains, context.g) {}
  const Gains& gains() const { return gains_; }
  /// The same law with gains of scalar S2 (as YihWu2020Law's).
  template <typename S2> using Rebound = TransposeJacobianLaw<kMutation, S2>;
  template <typename S2> Rebound<S2> Rebind(const TransposeJacobianGainsT<S2>& gains, const camera::Vec4<S2>& /*theta_k*/) const {
    return Rebound<S2>(gains, g_);
  }

  template <typename T, typename Derived>
  Terms<T> Calc(const Measurement<T>& m, const Eigen::MatrixBase<Derived>& own, const DesiredSample<T>& desired) const {
    constexpr double fb = kMutation == TransposeJacobianMutation::kFeedbackSign ? 1.0 : -1.0;
    constexpr double kin = kMutation == TransposeJacobianMutation::kKinematicUpdateSign ? -1.0 : 1.0;
    constexpr double grav = kMutation == TransposeJacobianMutation::kGravityUpdateSign ? 1.0 : -1.0;
    const Gains& k = gains_;
    const camera::Vec4<T> theta_k_hat = own.template segment<camera::kKinematicParameters>(kThetaKAt);
    const model::Vec2<T> theta_g_hat = own.template segment<model::kGravityParameters>(kThetaGAt);
    Terms<T> c;
    c.trig = m.trig;
    c.x = m.x;
    c.desired = desired;
    c.qd = m.qd;
    c.dx = m.x - desired.x;
    c.J_hat = camera::ImageJacobian(m.trig, theta_k_hat);
    c.det_J_hat = camera::Determinant(c.J_hat);
    c.Y_g = model::GravityRegressorMatrix(m.trig, g_);
    c.tau = fb * (c.J_hat.transpose() * (k.kp * c.dx)) - k.kd * m.qd + c.Y_g * theta_g_hat;
    c.rates.template segment<camera::kKinematicParameters>(kThetaKAt) =
        kin * (k.gamma_k.template cast<T>().asDiagonal() *
               (camera::KinematicRegressorMatrix(m.trig, m.qd).transpose() * (k.kp * c.dx)));
    c.rates.template segment<model::kGravityParameters>(kThetaGAt) =
        grav * (k.gamma_g.template cast<T>().asDiagonal() * (c.Y_g.transpose() * m.qd));
    return c;
  }

  /// The velocity of 1/2 qd^T M qd in V: an applied torque other than tau, and friction, add
  /// exactly qd^T (tau_applied - tau - tau_f) to V' (declarations.h).
  template <typename T> const Vec2<T>& PowerVelocity(const Terms<T>& c) const { return c.qd; }
  /// theta_k^(0) and theta_g^(0) = entries 4 and 5 of initial.theta_d_hat.
  template <typename E>
  Eigen::Matrix<E, kStates, 1> InitialState(const model::Vec2<E>&, const InitialEstimatesT<E>& e) const {
    Eigen::Matrix<E, kStates, 1> own;
    own << e.theta_k_hat, e.theta_d_hat.template segment<model::kGravityParameters>(model::kGravityAt);
    return own;
  }

  // ---- Certificate --------------------------------------------------------------------------
  template <typename T, typename Derived>
  T V(const Terms<T>& c, const Eigen::MatrixBase<Derived>& own, const Truth<T>& truth) const {
    const Gains& k = gains_;
    const camera::Vec4<T> tk =
        own.template segment<camera::kKinematicParameters>(kThetaKAt) - truth.theta_k.template cast<T>();
    const model::Vec2<T> tg = own.template segment<model::kGravityParameters>(kThetaGAt) -
                              truth.theta_d.template segment<model::kGravityParameters>(model::kGravityAt).template cast<T>();
    T V = 0.5 * c.qd.dot(truth.M * c.qd) + 0.5 * k.kp * c.dx.squaredNorm();
    for (int i = 0; i < camera::kKinematicParameters; ++i) V += 0.5 * tk(i) * tk(i) / k.gamma_k(i);
    for (int i = 0; i < model::kGravityParameters; ++i) V += 0.5 * tg(i) * tg(i) / k.gamma_g(i);
    return V;
  }
  template <typename T> T Dissipation(const Terms<T>& c) const { return -gains_.kd * c.qd.squaredNorm(); }
  template <typename T, typename Derived>
  T Defect(const Terms<T>&, const Eigen::MatrixBase<Derived>&, const Truth<T>&) const {
    return T(0.0);
  }
  template <typename T> T MarginNorm2(const Terms<T>& c) const { return c.qd.squaredNorm(); }
  double MarginCoefficient() const { return gains_.kd; }
  bool SatisfiesGainCondition() const {
    const Gains& k = gains_;
    return k.kp > 0 && k.kd > 0 && (k.gamma_k.array() > 0).all() && (k.gamma_g.array() > 0).all();
  }

  // ---- Declared outputs ---------------------------------------------------------------------
  void Channels(const Terms<double>& c, double* out) const { out[0] = c.det_J_hat; }
  void Figures(const SampleLogView& log, const FigureContext& ctx, double* out) const {
    const int last = log.last(), o = ctx.own_state_offset;
    out[0] = RelativeError(log.state<camera::kKinematicParameters>(last, o + kThetaKAt), ctx.theta_k);
    const Eigen::Vector2d tg = ctx.theta_d.segment<model::kGravityParameters>(model::kGravityAt);
    out[1] = RelativeError(log.state<model::kGravityParameters>(last, o + kThetaGAt), tg);
    out[2] = log.MinAbsRatio(ctx.own_channel_offset, ctx.det0);
  }
  template <typename Derived>
  void Stops(const model::JointTrig<double>&, const Eigen::MatrixBase<Derived>&, double, double*) const {}

 private:
  Gains gains_;
  double g_;
};

using TransposeJacobianAdaptive = TransposeJacobianLaw<>;

}  // namespace atc::control
