#pragma once
/// @file
/// Layer 3 (control): adaptive Jacobian tracking with the measured image velocity, after C. C.
/// Cheah, C. Liu, J.-J. E. Slotine, "Adaptive Tracking Control for Robots with Unknown Kinematic
/// and Dynamic Properties", IJRR 25(3):283-296, 2006 (the paper's [7]); docs/controllers.md
/// section 3; `controller.type = cheah_liu_slotine_2006`. Notation: Δx = x - x_d,
/// Δx' = x' - x_d' with the camera's x' = J(q, theta_k) q'; J^ = J(q, theta_k^).
///
///   q_r'  = J^^-1 (x_d' - alpha Δx)
///   q_r'' = J^^-1 (x_d'' - alpha Δx' - J^' q_r'),   J^' = sum_i dJ/dq_i q_i' + J(q, theta_k^')
///   s = q' - q_r'
///   tau = -J^^T (kv Δx' + kp Δx) - k_s s + Y_r(q, q', q_r', q_r'') theta_d^      (k_s >= 0)
///   theta_d^' = -Gamma_d Y_r^T s
///   theta_k^' = +Gamma_k Y_k(q, q')^T (kv Δx' + kp Δx)
///
/// Certificate: with J^ q' = x' + Y_k theta_k~, J^ s = Δx' + alpha Δx + Y_k theta_k~, so
///   V  = 1/2 s^T M s + 1/2 (kp + alpha kv) |Δx|^2 + 1/2 theta_d~^T Gamma_d^-1 theta_d~
///        + 1/2 theta_k~^T Gamma_k^-1 theta_k~
///   V' = -k_s |s|^2 - kv |Δx'|^2 - alpha kp |Δx|^2    (no defect) <= 0 for any positive gains.
/// Yih & Wu is this law with the observer's x^ in place of the measured x, k_s = 0, and the
/// kinematic update driven by x~.
///
/// Projected variant (kProjected, `controller.projection = box | ratio_wedge`, control/projection.h):
/// theta_k^' = Proj(theta_k^, Gamma_k Y_k^T (kv Δx' + kp Δx)), used in J^' too; then exactly
///   V' = -k_s |s|^2 - kv |Δx'|^2 - alpha kp |Δx|^2 + theta_k~^T Gamma_k^-1 (Proj - tau)   (defect <= 0).

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include <Eigen/Core>

#include "atc/camera/fixed_camera.h"
#include "atc/control/declarations.h"
#include "atc/control/projection.h"
#include "atc/control/registration.h"
#include "atc/control/trajectory.h"
#include "atc/model/two_link_arm.h"

namespace atc::control {

/// S: double, or an AD scalar (as YihWu2020GainsT).
template <typename S = double> struct CheahLiuSlotineGainsT {
  S kp = 1.0;
  S kv = 0.1;
  S alpha = 10.0;
  S k_s = 0.0;
  model::Vec5<S> gamma_d = model::Vec5<S>::Constant(S(0.5));
  camera::Vec4<S> gamma_k = camera::Vec4<S>::Constant(S(100.0));

  /// The differentiable gains: f(KEY, i, scalar), KEY the [controller] key, i its entry (-1: scalar).
  template <typename F> void ForEachScalar(F&& f) {
    f("kp", -1, kp);
    f("kv", -1, kv);
    f("alpha", -1, alpha);
    f("k_s", -1, k_s);
    for (int i = 0; i < model::kDynamicParameters; ++i) f("gamma_d", i, gamma_d(i));
    for (int i = 0; i < camera::kKinematicParameters; ++i) f("gamma_k", i, gamma_k(i));
  }
};
using CheahLiuSlotineGains = CheahLiuSlotineGainsT<>;

template <typename T> struct CheahLiuSlotineTerms {
  model::JointTrig<T> trig;
  model::Vec2<T> x, xdot;    ///< measured image position and velocity
  DesiredSample<T> desired;
  model::Vec2<T> dx, dxdot;  ///< Δx, Δx'
  model::Mat2<T> J_hat;
  T det_J_hat;
  model::Vec2<T> qr_dot, qr_ddot, s;
  model::Regressor<T> Y_r;
  model::Vec2<T> tau;
  Eigen::Matrix<T, model::kDynamicParameters + camera::kKinematicParameters, 1> rates;  ///< [theta_d^'; theta_k^']
  // Projected variant only:
  camera::Vec4<T> theta_k_hat;            ///< the estimate the projection was evaluated at
  camera::Vec4<T> projection_correction;  ///< Proj - tau
  bool projection_active = false;
};

/// Deliberate sign errors (tests only; separate instantiations, see YihWu2020Mutation).
/// The last two are of the projected variant only (as YihWu2020Mutation's).
enum class CheahLiuSlotineMutation {
  kNone,
  kDynamicUpdateSign,
  kKinematicUpdateSign,
  kFeedbackSign,
  kProjectionCorrectionSign,
  kProjectionUnprojectedRate,
};

template <CheahLiuSlotineMutation kMutation = CheahLiuSlotineMutation::kNone, bool kProjectedLaw = false,
          typename S = double>
class CheahLiuSlotineLaw {
 public:
  static constexpr const char* kType = "cheah_liu_slotine_2006";
  static constexpr bool kProjected = kProjectedLaw;
  static constexpr int kStates = model::kDynamicParameters + camera::kKinematicParameters;
  static constexpr std::array<BlockSpec, 2> kBlocks{{
      {"theta_d_hat", model::kDynamicParameters, "kg m^2 | kg m", 1.0},
      {"theta_k_hat", camera::kKinematicParameters, "px/rad", 1000.0},
  }};
  static constexpr int kThetaDAt = OffsetOf(kBlocks, "theta_d_hat"), kThetaKAt = OffsetOf(kBlocks, "theta_k_hat");
  static constexpr std::array<ChannelSpec, 1> kBaseChannels{{{"det_J_hat", 1, "px^2"}}};
  static constexpr auto kChannels = AppendIf<kProjected>(kBaseChannels, kProjectionChannels);
  static constexpr int kDetJHatChannel = OffsetOf(kChannels, "det_J_hat"), kSetFChannel = OffsetOf(kChannels, "set_f");
  static constexpr std::array<StopSpec, 1> kStops{{
      {"singular_jacobian_estimate", "|det J^| fell below solver.det_threshold * |det J(q(0))|"},
  }};
  static constexpr std::array<const char*, 3> kBaseFigures{{
      "final_theta_k_rel_error",  ///< |theta_k^ - theta_k| / |theta_k| at the last sample
      "final_theta_d_rel_error",  ///< |theta_d^ - theta_d| / |theta_d|
      "min_det_ratio",            ///< min_k |det J^| / |det J(q(0))|
  }};
  static constexpr auto kFigures = AppendIf<kProjected>(kBaseFigures, kProjectionFigures);
  static constexpr bool kNeedsImageVelocity = true;
  static constexpr const char* kGainCondition = "kp, kv, alpha, gamma_d, gamma_k > 0 and k_s >= 0";
  static constexpr const char* kDissipation = "-k_s |s|^2 - kv |x' - x_d'|^2 - alpha kp |x - x_d|^2";
  template <typename T> using Terms = CheahLiuSlotineTerms<T>;
  using Gains = CheahLiuSlotineGainsT<S>;

  // ---- Registration (control/registration.h) -------------------------------------------------
  static constexpr const char* kSummary =
      "Cheah, Liu & Slotine (2006): adaptive J^ and dynamics with the measured x' (theta_d^, theta_k^; 13 states)";
  static constexpr const char* kIgnores = "initial.x_tilde (it has no observer)";
  static constexpr const char* kObserverBlock = nullptr;
  using Mutation = CheahLiuSlotineMutation;
  static constexpr bool kTesting = kMutation != Mutation::kNone;
  template <Mutation M> using WithMutation = CheahLiuSlotineLaw<M, kProjectedLaw>;
  using Projected = CheahLiuSlotineLaw<Mutation::kNone, true>;
  static constexpr std::array<MutationSpec<Mutation>, 3> kMutations{{
      {"dynamic_update_sign", Mutation::kDynamicUpdateSign},
      {"kinematic_update_sign", Mutation::kKinematicUpdateSign},
      {"feedback_sign", Mutation::kFeedbackSign},
  }};
  static constexpr std::array<MutationSpec<Mutation>, 2> kProjectionMutations{{
      {"projection_correction_sign", Mutation::kProjectionCorrectionSign},
      {"projection_unprojected_rate", Mutation::kProjectionUnprojectedRate},
  }};
  static constexpr auto kGainKeys = std::make_tuple(
      GainKey{"kp", &Gains::kp}, GainKey{"kv", &Gains::kv}, GainKey{"alpha", &Gains::alpha},
      GainKey{"k_s", &Gains::k_s, GainBound::kNonNegative}, GainKey{"gamma_d", &Gains::gamma_d}, GainKey{"gamma_k", &Gains::gamma_k});

  CheahLiuSlotineLaw(const Gains& gains, double g, const ProjectionSetup& projection = {})
      : gains_(gains), g_(g), projection_(projection) {}
  CheahLiuSlotineLaw(const Gains& gains, const LawContext& context) : CheahLiuSlotineLaw(gains, context.g, context.projection) {}
  const Gains& gains() const { return gains_; }
  const ProjectionSetup& projection() const { return projection_; }
  /// The same law with gains of scalar S2 (as YihWu2020Law's).
  template <typename S2> using Rebound = CheahLiuSlotineLaw<kMutation, kProjectedLaw, S2>;
  template <typename S2> Rebound<S2> Rebind(const CheahLiuSlotineGainsT<S2>& gains, const camera::Vec4<S2>& /*theta_k*/) const {
    return Rebound<S2>(gains, g_, projection_);
  }

  template <typename T, typename Derived>
  Terms<T> Calc(const Measurement<T>& m, const Eigen::MatrixBase<Derived>& own, const DesiredSample<T>& desired) const {
    constexpr double fb = kMutation == CheahLiuSlotineMutation::kFeedbackSign ? 1.0 : -1.0;
    constexpr double dyn = kMutation == CheahLiuSlotineMutation::kDynamicUpdateSign ? 1.0 : -1.0;
    constexpr double kin = kMutation == CheahLiuSlotineMutation::kKinematicUpdateSign ? -1.0 : 1.0;
    const Gains& k = gains_;
    const model::Vec5<T> theta_d_hat = own.template segment<model::kDynamicParameters>(kThetaDAt);
    const camera::Vec4<T> theta_k_hat = own.template segment<camera::kKinematicParameters>(kThetaKAt);
    Terms<T> c;
    c.trig = m.trig;
    c.x = m.x;
    c.xdot = m.xdot;
    c.desired = desired;
    c.dx = m.x - desired.x;
    c.dxdot = m.xdot - desired.xdot;
    const model::Vec2<T> e = k.kv * c.dxdot + k.kp * c.dx;  // kv Δx' + kp Δx
    c.J_hat = camera::ImageJacobian(m.trig, theta_k_hat);
    c.det_J_hat = camera::Determinant(c.J_hat);
    const camera::Vec4<T> theta_k_hat_tau =
        kin * (k.gamma_k.template cast<T>().asDiagonal() * (camera::KinematicRegressorMatrix(m.trig, m.qd).transpose() * e));
    camera::Vec4<T> theta_k_hat_dot = theta_k_hat_tau;
    if constexpr (kProjected) {
      constexpr double sign = kMutation == CheahLiuSlotineMutation::kProjectionCorrectionSign ? 1.0 : -1.0;
      const ProjectedUpdate<T> p = Project(projection_.set, theta_k_hat, theta_k_hat_tau, k.gamma_k, sign);
      theta_k_hat_dot = p.rate;
      c.theta_k_hat = theta_k_hat;
      c.projection_correction = p.correction;
      c.projection_active = p.active;
    }
    constexpr bool unprojected_in_jdot = kMutation == CheahLiuSlotineMutation::kProjectionUnprojectedRate;
    const model::Mat2<T> J_inv = Inverse2(c.J_hat, c.det_J_hat);
    c.qr_dot = J_inv * (desired.xdot - k.alpha * c.dx);
    const model::Mat2<T> J_hat_dot =
        camera::ImageJacobianRate(m.trig, m.qd, theta_k_hat, unprojected_in_jdot ? theta_k_hat_tau : theta_k_hat_dot);
    c.qr_ddot = J_inv * (desired.xddot - k.alpha * c.dxdot - J_hat_dot * c.qr_dot);
    c.s = m.qd - c.qr_dot;
    c.Y_r = model::DynamicRegressor(m.trig, m.qd, c.qr_dot, c.qr_ddot, g_);
    c.tau = fb * (c.J_hat.transpose() * e) - k.k_s * c.s + c.Y_r * theta_d_hat;
    c.rates.template segment<model::kDynamicParameters>(kThetaDAt) =
        dyn * (k.gamma_d.template cast<T>().asDiagonal() * (c.Y_r.transpose() * c.s));
    c.rates.template segment<camera::kKinematicParameters>(kThetaKAt) = theta_k_hat_dot;
    return c;
  }

  template <typename E>
  Eigen::Matrix<E, kStates, 1> InitialState(const model::Vec2<E>&, const InitialEstimatesT<E>& e) const {
    Eigen::Matrix<E, kStates, 1> own;
    own << e.theta_d_hat, e.theta_k_hat;
    return own;
  }

  // ---- Certificate --------------------------------------------------------------------------
  template <typename T, typename Derived>
  T V(const Terms<T>& c, const Eigen::MatrixBase<Derived>& own, const Truth<T>& truth) const {
    const Gains& k = gains_;
    const model::Vec5<T> td = own.template segment<model::kDynamicParameters>(kThetaDAt) - truth.theta_d.template cast<T>();
    const camera::Vec4<T> tk =
        own.template segment<camera::kKinematicParameters>(kThetaKAt) - truth.theta_k.template cast<T>();
    T V = 0.5 * c.s.dot(truth.M * c.s) + 0.5 * (k.kp + k.alpha * k.kv) * c.dx.squaredNorm();
    for (int i = 0; i < model::kDynamicParameters; ++i) V += 0.5 * td(i) * td(i) / k.gamma_d(i);
    for (int i = 0; i < camera::kKinematicParameters; ++i) V += 0.5 * tk(i) * tk(i) / k.gamma_k(i);
    return V;
  }
  template <typename T> T Dissipation(const Terms<T>& c) const {
    const Gains& k = gains_;
    return -k.k_s * c.s.squaredNorm() - k.kv * c.dxdot.squaredNorm() - k.alpha * k.kp * c.dx.squaredNorm();
  }
  /// Zero; projected, theta_k~^T Gamma_k^-1 (Proj - tau).
  template <typename T, typename Derived>
  T Defect(const Terms<T>& c, const Eigen::MatrixBase<Derived>& own, const Truth<T>& truth) const {
    if constexpr (kProjected)
      return ProjectionDefect(c.projection_correction, own.template segment<camera::kKinematicParameters>(kThetaKAt),
                              truth.theta_k, gains_.gamma_k);
    else
      return T(0.0);
  }
  /// The velocity of 1/2 s^T M s in V: an applied torque other than tau, and friction, add
  /// exactly s^T (tau_applied - tau - tau_f) to V' (declarations.h).
  template <typename T> const Vec2<T>& PowerVelocity(const Terms<T>& c) const { return c.s; }
  /// |y|^2 with y = [Δx; Δx'] (and s when k_s > 0).
  template <typename T> T MarginNorm2(const Terms<T>& c) const {
    return c.dx.squaredNorm() + c.dxdot.squaredNorm() + (gains_.k_s > 0 ? c.s.squaredNorm() : T(0.0));
  }
  double MarginCoefficient() const {
    const double m = std::min(gains_.alpha * gains_.kp, gains_.kv);
    return gains_.k_s > 0 ? std::min(m, gains_.k_s) : m;
  }
  bool SatisfiesGainCondition() const {
    const Gains& k = gains_;
    return k.kp > 0 && k.kv > 0 && k.alpha > 0 && k.k_s >= 0 && (k.gamma_d.array() > 0).all() &&
           (k.gamma_k.array() > 0).all();
  }

  // ---- Declared outputs ---------------------------------------------------------------------
  void Channels(const Terms<double>& c, double* out) const {
    out[kDetJHatChannel] = c.det_J_hat;
    if constexpr (kProjected) {
      out[kSetFChannel] = projection_.set.F<double>(c.theta_k_hat);
      out[kSetFChannel + 1] = c.projection_active ? 1.0 : 0.0;
    }
  }
  void Figures(const SampleLogView& log, const FigureContext& ctx, double* out) const {
    const int last = log.last(), o = ctx.own_state_offset;
    out[0] = RelativeError(log.state<camera::kKinematicParameters>(last, o + kThetaKAt), ctx.theta_k);
    out[1] = RelativeError(log.state<model::kDynamicParameters>(last, o + kThetaDAt), ctx.theta_d);
    out[2] = log.MinAbsRatio(ctx.own_channel_offset + kDetJHatChannel, ctx.det0);
    if constexpr (kProjected)
      ProjectionFigures(log, projection_, o + kThetaKAt, ctx.own_channel_offset + kDetJHatChannel,
                        ctx.own_channel_offset + kSetFChannel, out + kBaseFigures.size());
  }
  template <typename Derived>
  void Stops(const model::JointTrig<double>& tr, const Eigen::MatrixBase<Derived>& own, double det_floor_sq,
             double* g) const {
    const double det = camera::JacobianDeterminant(tr, own.template segment<camera::kKinematicParameters>(kThetaKAt));
    g[0] = det * det - det_floor_sq;
  }

 private:
  Gains gains_;
  double g_;
  ProjectionSetup projection_;
};

using CheahLiuSlotine2006 = CheahLiuSlotineLaw<>;
using CheahLiuSlotine2006Projected = CheahLiuSlotineLaw<CheahLiuSlotineMutation::kNone, true>;

}  // namespace atc::control
