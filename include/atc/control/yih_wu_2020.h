#pragma once
/// @file
/// Layer 3 (control): the adaptive task-space controller of Yih & Wu (2020), Section 3,
/// with the signs restored in docs/model.md and docs/controllers.md; `controller.type = yih_wu_2020`.
///
///   x~ = x - x^                                                          (4)
///   e_x = x^ - x_d,  e_v = x^' - x_d'                                    (5)-(6)
///   q_r'  = J^^-1 (x_d' - alpha e_x)                                     (7)
///   q_r'' = J^^-1 (x_d'' - alpha e_v - J^' q_r')                         (8)
///   s = q' - q_r'                                                        (9)
///   tau = -J^^T (kv e_v + kp e_x) + Y_r theta_d^                         (11)
///   theta_d^' = -Gamma_d Y_r^T s                                         (12)
///   theta_k^' =  Gamma_k Y_k^T x~                                        (13)
///   x^' = J^ q' + lambda x~                                              (14)
///
/// with J^ = J(q, theta_k^). (8) is the exact time derivative of (7): d/dt J^^-1 =
/// -J^^-1 J^' J^^-1, and J^' includes the theta_k^' term (camera::ImageJacobianRate).
/// The controller sees q, q' and the camera's x, never x' nor the true parameters.
///
/// Certificate (Section 4):
///   V = 1/2 s^T M s + 1/2 (kp + alpha kv) |e_x|^2 + 1/2 theta_d~^T Gamma_d^-1 theta_d~
///       + 1/2 theta_k~^T Gamma_k^-1 theta_k~ + 1/2 |x~|^2                       (18)
///   ∀z, V'(t, z) = ∂V/∂t + ∂V/∂z f(t, z) = -y^T A y,   y = [e_x; e_v; x~]       (24)
///   A = [[alpha kp, 0, -lambda kp/2], [0, kv, -lambda kv/2],
///        [-lambda kp/2, -lambda kv/2, lambda]] ⊗ I2                              (25)
///   A > 0  <=>  lambda kv < 4  and  alpha > lambda kp / (4 - lambda kv)          (26)
/// The defect term is zero: (24) is an identity of the vector field.
///
/// Projected variant (kProjected, `controller.projection = box | ratio_wedge`, control/projection.h):
///   theta_k^' = Proj(theta_k^, Gamma_k Y_k^T x~)                                  (13P)
/// and (8) uses this projected rate in J^'. Then, exactly,
///   V' = -y^T A y + theta_k~^T Gamma_k^-1 (Proj - tau)  <=  -y^T A y
/// (the defect is <= 0 while the truth is in Omega0 and theta_k^ in Omega1).

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include "atc/camera/fixed_camera.h"
#include "atc/control/declarations.h"
#include "atc/control/projection.h"
#include "atc/control/registration.h"
#include "atc/control/trajectory.h"
#include "atc/model/two_link_arm.h"

namespace atc::control {

using camera::Vec4;
using model::Mat2;
using model::Regressor;
using model::Vec2;
using model::Vec5;

/// Gains of (7)-(14). Gamma_d and Gamma_k are diagonal, stored as their diagonals. S: double,
/// or an AD scalar seeded at a sensitivity analysis's directions (sensitivity/loop_sensitivity.h).
template <typename S = double> struct YihWu2020GainsT {
  S kp = 1.0;
  S kv = 0.1;
  S alpha = 10.0;
  S lambda = 4.0;
  model::Vec5<S> gamma_d = model::Vec5<S>::Constant(S(0.5));
  camera::Vec4<S> gamma_k = camera::Vec4<S>::Constant(S(100.0));

  /// The differentiable gains: f(KEY, i, scalar) for each, KEY the [controller] key that sets it
  /// and i its entry (-1 for a scalar key), in this order.
  template <typename F> void ForEachScalar(F&& f) {
    f("kp", -1, kp);
    f("kv", -1, kv);
    f("alpha", -1, alpha);
    f("lambda", -1, lambda);
    for (int i = 0; i < model::kDynamicParameters; ++i) f("gamma_d", i, gamma_d(i));
    for (int i = 0; i < camera::kKinematicParameters; ++i) f("gamma_k", i, gamma_k(i));
  }
};
using YihWu2020Gains = YihWu2020GainsT<>;

/// Everything the law computes at one instant; the closed loop, the certificate and the logger
/// all read from here so that no quantity is computed in two places.
template <typename T> struct YihWu2020Terms {
  model::JointTrig<T> trig;  ///< sin/cos of the joint angles, shared with the plant and V
  Vec2<T> x;             ///< measured image position (px)
  Vec2<T> x_tilde;       ///< (4) observer error x - x^
  DesiredSample<T> desired;
  Vec2<T> e_x;           ///< (5)
  Vec2<T> x_hat_dot;     ///< (14)
  Vec2<T> e_v;           ///< (6)
  Mat2<T> J_hat;         ///< J(q, theta_k^)
  T det_J_hat;
  Vec2<T> qr_dot;        ///< (7)
  Vec2<T> qr_ddot;       ///< (8)
  Vec2<T> s;             ///< (9)
  Regressor<T> Y_r;      ///< Y_r(q, q', q_r', q_r'')
  Vec2<T> tau;           ///< (11)
  Eigen::Matrix<T, 11, 1> rates;  ///< [x^' (14); theta_d^' (12); theta_k^' (13)]
  // Projected variant only (zero / false otherwise):
  Vec4<T> theta_k_hat;            ///< the estimate the projection was evaluated at
  Vec4<T> projection_correction;  ///< Proj - tau of (13P)
  bool projection_active = false;
};

/// Deliberate sign errors of this law (template argument of YihWu2020Law), for the tests that
/// prove the identity tests can fail and for the analysis tests that must detect a run made by
/// a wrong controller. Each is a separate instantiation: the production law has no test branch.
enum class YihWu2020Mutation {
  kNone,
  kObserverSign,        ///< (14) with -lambda x~
  kDynamicUpdateSign,   ///< (12) with +Gamma_d
  kKinematicUpdateSign, ///< (13) with -Gamma_k
  kFeedbackSign,        ///< (11) with +J^^T (kv e_v + kp e_x)
  // Of the projected variant only:
  kProjectionCorrectionSign,  ///< (13P) with the correction's sign flipped: the defect turns positive
  kProjectionUnprojectedRate, ///< (8) with the unprojected theta_k^' in J^': q_r'' is no longer d/dt q_r'
};

template <YihWu2020Mutation kMutation = YihWu2020Mutation::kNone, bool kProjectedLaw = false, typename S = double>
class YihWu2020Law {
 public:
  static constexpr const char* kType = "yih_wu_2020";
  /// Whether theta_k^' is projected (13P); `controller.projection` other than none.
  static constexpr bool kProjected = kProjectedLaw;
  static constexpr int kStates = 11;
  static constexpr std::array<BlockSpec, 3> kBlocks{{
      {"x_hat", 2, "px", 1000.0},
      {"theta_d_hat", model::kDynamicParameters, "kg m^2 | kg m", 1.0},
      {"theta_k_hat", camera::kKinematicParameters, "px/rad", 1000.0},
  }};
  /// Offsets of the blocks in the law's own states [x^ (2); theta_d^ (5); theta_k^ (4)].
  static constexpr int kXHatAt = OffsetOf(kBlocks, "x_hat"), kThetaDAt = OffsetOf(kBlocks, "theta_d_hat"),
                       kThetaKAt = OffsetOf(kBlocks, "theta_k_hat");
  static constexpr std::array<ChannelSpec, 2> kBaseChannels{{
      {"x_hat_dot", 2, "px/s"},
      {"det_J_hat", 1, "px^2"},
  }};
  static constexpr auto kChannels = AppendIf<kProjected>(kBaseChannels, kProjectionChannels);
  /// Offsets in the law's own channels.
  static constexpr int kXHatDotChannel = OffsetOf(kChannels, "x_hat_dot"), kDetJHatChannel = OffsetOf(kChannels, "det_J_hat"),
                       kSetFChannel = OffsetOf(kChannels, "set_f");
  static constexpr std::array<StopSpec, 1> kStops{{
      {"singular_jacobian_estimate", "|det J^| fell below solver.det_threshold * |det J(q(0))|"},
  }};
  /// Per-run figures, at the last stored sample unless said otherwise.
  static constexpr std::array<const char*, 7> kBaseFigures{{
      "final_e_x",                ///< |x^ - x_d| (px)
      "final_e_v",                ///< |x^' - x_d'| (px/s)
      "final_x_tilde",            ///< |x - x^| (px)
      "final_theta_k_rel_error",  ///< |theta_k^ - theta_k| / |theta_k|
      "final_theta_d_rel_error",  ///< |theta_d^ - theta_d| / |theta_d|
      "min_det_ratio",            ///< min_k |det J^| / |det J(q(0))|
      "pe_index",                 ///< lambda_min(int Y_k^T Y_k dt) / T: persistency of excitation
  }};
  /// The projected variant adds kProjectionFigures.
  static constexpr auto kFigures = AppendIf<kProjected>(kBaseFigures, kProjectionFigures);
  static constexpr bool kNeedsImageVelocity = false;
  static constexpr const char* kGainCondition = "(26): lambda kv < 4 and alpha > lambda kp / (4 - lambda kv)";
  static constexpr const char* kDissipation = "-y^T A y, y = [e_x; e_v; x~]  (24)";
  template <typename T> using Terms = YihWu2020Terms<T>;
  using Gains = YihWu2020GainsT<S>;

  // ---- Registration (control/registration.h) -------------------------------------------------
  static constexpr const char* kSummary =
      "Yih & Wu (2020): adaptive J^ and dynamics with a task-space observer (x^, theta_d^, theta_k^; 15 states)";
  static constexpr const char* kIgnores = "";
  static constexpr const char* kObserverBlock = "x_hat";  ///< x^ of (14)
  using Mutation = YihWu2020Mutation;
  static constexpr bool kTesting = kMutation != Mutation::kNone;
  template <Mutation M> using WithMutation = YihWu2020Law<M, kProjectedLaw>;
  using Projected = YihWu2020Law<Mutation::kNone, true>;
  static constexpr std::array<MutationSpec<Mutation>, 4> kMutations{{
      {"observer_sign", Mutation::kObserverSign},
      {"dynamic_update_sign", Mutation::kDynamicUpdateSign},
      {"kinematic_update_sign", Mutation::kKinematicUpdateSign},
      {"feedback_sign", Mutation::kFeedbackSign},
  }};
  static constexpr std::array<MutationSpec<Mutation>, 2> kProjectionMutations{{
      {"projection_correction_sign", Mutation::kProjectionCorrectionSign},
      {"projection_unprojected_rate", Mutation::kProjectionUnprojectedRate},
  }};
  static constexpr auto kGainKeys =
      std::make_tuple(GainKey{"kp", &Gains::kp}, GainKey{"kv", &Gains::kv}, GainKey{"alpha", &Gains::alpha},
                      GainKey{"lambda", &Gains::lambda}, GainKey{"gamma_d", &Gains::gamma_d}, GainKey{"gamma_k", &Gains::gamma_k});

  YihWu2020Law(const Gains& gains, double g, const ProjectionSetup& projection = {})
      : gains_(gains), g_(g), projection_(projection) {}
  YihWu2020Law(const Gains& gains, const LawContext& context) : YihWu2020Law(gains, context.g, context.projection) {}
  const Gains& gains() const { return gains_; }
  const ProjectionSetup& projection() const { return projection_; }
  /// The same law with gains of scalar S2 (sensitivity/loop_sensitivity.h seeds them as AD
  /// directions); theta_k is the true one, which this law does not know.
  template <typename S2> using Rebound = YihWu2020Law<kMutation, kProjectedLaw, S2>;
  template <typename S2> Rebound<S2> Rebind(const YihWu2020GainsT<S2>& gains, const camera::Vec4<S2>& /*theta_k*/) const {
    return Rebound<S2>(gains, g_, projection_);
  }

  /// Evaluates (4)-(14) from the measurement, the law's own states [x^; theta_d^; theta_k^]
  /// and the desired sample.
  template <typename T, typename Derived>
  Terms<T> Calc(const Measurement<T>& m, const Eigen::MatrixBase<Derived>& own, const DesiredSample<T>& desired) const {
    constexpr double obs = kMutation == YihWu2020Mutation::kObserverSign ? -1.0 : 1.0;
    constexpr double kin = kMutation == YihWu2020Mutation::kKinematicUpdateSign ? -1.0 : 1.0;
    constexpr double fb = kMutation == YihWu2020Mutation::kFeedbackSign ? 1.0 : -1.0;
    constexpr double dyn = kMutation == YihWu2020Mutation::kDynamicUpdateSign ? 1.0 : -1.0;
    const Gains& k = gains_;
    const model::JointTrig<T>& tr = m.trig;
    const Vec2<T>& qd = m.qd;
    const Vec2<T> x_hat = own.template segment<2>(kXHatAt);
    const Vec5<T> theta_d_hat = own.template segment<model::kDynamicParameters>(kThetaDAt);
    const Vec4<T> theta_k_hat = own.template segment<camera::kKinematicParameters>(kThetaKAt);
    Terms<T> c;
    c.trig = tr;
    c.x = m.x;
    c.desired = desired;
    // (4); camera.innovation = delay_matched: x^ at the held frame's capture (an option, not the paper's law)
    c.x_tilde = m.x - (m.has_x_hat_at_capture ? m.x_hat_at_capture : x_hat);
    c.e_x = x_hat - desired.x;                                               // (5)
    c.J_hat = camera::ImageJacobian(tr, theta_k_hat);
    c.det_J_hat = camera::Determinant(c.J_hat);
    c.x_hat_dot = c.J_hat * qd + obs * k.lambda * c.x_tilde;                 // (14)
    c.e_v = c.x_hat_dot - desired.xdot;                                      // (6)

    const camera::KinematicRegressor<T> Y_k = camera::KinematicRegressorMatrix(tr, qd);
    const Vec4<T> theta_k_hat_tau =
        kin * (k.gamma_k.template cast<T>().asDiagonal() * (Y_k.transpose() * c.x_tilde));  // (13)
    Vec4<T> theta_k_hat_dot = theta_k_hat_tau;
    if constexpr (kProjected) {
      constexpr double sign = kMutation == YihWu2020Mutation::kProjectionCorrectionSign ? 1.0 : -1.0;
      const ProjectedUpdate<T> p = Project(projection_.set, theta_k_hat, theta_k_hat_tau, k.gamma_k, sign);  // (13P)
      theta_k_hat_dot = p.rate;
      c.theta_k_hat = theta_k_hat;
      c.projection_correction = p.correction;
      c.projection_active = p.active;
    }
    constexpr bool unprojected_in_8 = kMutation == YihWu2020Mutation::kProjectionUnprojectedRate;

    const Mat2<T> J_inv = Inverse2(c.J_hat, c.det_J_hat);
    c.qr_dot = J_inv * (desired.xdot - k.alpha * c.e_x);                     // (7)
    const Mat2<T> J_hat_dot =
        camera::ImageJacobianRate(tr, qd, theta_k_hat, unprojected_in_8 ? theta_k_hat_tau : theta_k_hat_dot);
    c.qr_ddot = J_inv * (desired.xddot - k.alpha * c.e_v - J_hat_dot * c.qr_dot);  // (8)
    c.s = qd - c.qr_dot;                                                     // (9)

    c.Y_r = model::DynamicRegressor(tr, qd, c.qr_dot, c.qr_ddot, g_);
    c.tau = fb * (c.J_hat.transpose() * (k.kv * c.e_v + k.kp * c.e_x)) + c.Y_r * theta_d_hat;  // (11)
    c.rates.template segment<2>(kXHatAt) = c.x_hat_dot;                                             // (14)
    c.rates.template segment<model::kDynamicParameters>(kThetaDAt) =
        dyn * (k.gamma_d.template cast<T>().asDiagonal() * (c.Y_r.transpose() * c.s));         // (12)
    c.rates.template segment<camera::kKinematicParameters>(kThetaKAt) = theta_k_hat_dot;                                         // (13)
    return c;
  }

  /// The law's states at t = 0: x^(0) = x(q(0)) - x~(0), and the initial estimates (any scalar E).
  template <typename E>
  Eigen::Matrix<E, kStates, 1> InitialState(const Vec2<E>& x0, const InitialEstimatesT<E>& e) const {
    Eigen::Matrix<E, kStates, 1> own;
    own << x0 - e.x_tilde, e.theta_d_hat, e.theta_k_hat;
    return own;
  }

  // ---- Certificate --------------------------------------------------------------------------

  /// V of (18) (the analyst's: true parameters in `truth`).
  template <typename T, typename Derived>
  T V(const Terms<T>& c, const Eigen::MatrixBase<Derived>& own, const Truth<T>& truth) const {
    const Gains& k = gains_;
    const Vec5<T> td = own.template segment<model::kDynamicParameters>(kThetaDAt) - truth.theta_d.template cast<T>();
    const Vec4<T> tk = own.template segment<camera::kKinematicParameters>(kThetaKAt) - truth.theta_k.template cast<T>();
    T V = 0.5 * c.s.dot(truth.M * c.s) + 0.5 * (k.kp + k.alpha * k.kv) * c.e_x.squaredNorm() +
          0.5 * c.x_tilde.squaredNorm();
    for (int i = 0; i < 5; ++i) V += 0.5 * td(i) * td(i) / k.gamma_d(i);
    for (int i = 0; i < 4; ++i) V += 0.5 * tk(i) * tk(i) / k.gamma_k(i);
    return V;
  }

  /// The 3x3 core of A (25); the full A is this matrix Kronecker I2.
  Eigen::Matrix3d DissipationCore() const {
    const Gains& k = gains_;
    Eigen::Matrix3d A;
    A << k.alpha * k.kp, 0.0, -k.lambda * k.kp / 2.0,  //
        0.0, k.kv, -k.lambda * k.kv / 2.0,             //
        -k.lambda * k.kp / 2.0, -k.lambda * k.kv / 2.0, k.lambda;
    return A;
  }

  /// -y^T A y with y = [e_x; e_v; x~] (24).
  template <typename T> T Dissipation(const Terms<T>& c) const {
    const Eigen::Matrix3d A = DissipationCore();
    T out = T(0.0);
    for (int axis = 0; axis < 2; ++axis) {
      const T y[3] = {c.e_x(axis), c.e_v(axis), c.x_tilde(axis)};
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) out -= A(i, j) * y[i] * y[j];
    }
    return out;
  }
  /// Zero: (24) has no defect; projected, theta_k~^T Gamma_k^-1 (Proj - tau) (13P).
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
  /// |y|^2 of the margin  V' <= -lambda_min(A) |y|^2.
  template <typename T> T MarginNorm2(const Terms<T>& c) const {
    return c.e_x.squaredNorm() + c.e_v.squaredNorm() + c.x_tilde.squaredNorm();
  }
  /// lambda_min(A); A ⊗ I2 has the same eigenvalues as its core.
  double MarginCoefficient() const {
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(DissipationCore(), Eigen::EigenvaluesOnly);
    return es.eigenvalues()(0);
  }
  /// The paper's condition (26) for A > 0.
  bool SatisfiesGainCondition() const {
    const Gains& k = gains_;
    return k.lambda * k.kv < 4.0 && k.alpha > k.lambda * k.kp / (4.0 - k.lambda * k.kv);
  }

  // ---- Declared outputs ---------------------------------------------------------------------

  /// kChannels at one instant.
  void Channels(const Terms<double>& c, double* out) const {
    out[kXHatDotChannel] = c.x_hat_dot(0);
    out[kXHatDotChannel + 1] = c.x_hat_dot(1);
    out[kDetJHatChannel] = c.det_J_hat;
    if constexpr (kProjected) {
      out[kSetFChannel] = projection_.set.F<double>(c.theta_k_hat);
      out[kSetFChannel + 1] = c.projection_active ? 1.0 : 0.0;
    }
  }
  /// kFigures from the stored samples.
  void Figures(const SampleLogView& log, const FigureContext& ctx, double* out) const {
    const int last = log.last(), o = ctx.own_state_offset, oc = ctx.own_channel_offset;
    const Eigen::Vector2d x_hat = log.state<2>(last, o + kXHatAt), x_d = log.channel<2>(last, ctx.x_d_channel);
    out[0] = (x_hat - x_d).norm();
    out[1] = (log.channel<2>(last, oc + kXHatDotChannel) - log.channel<2>(last, ctx.x_d_dot_channel)).norm();
    out[2] = (log.channel<2>(last, ctx.x_channel) - x_hat).norm();
    out[3] = RelativeError(log.state<camera::kKinematicParameters>(last, o + kThetaKAt), ctx.theta_k);
    out[4] = RelativeError(log.state<model::kDynamicParameters>(last, o + kThetaDAt), ctx.theta_d);
    double min_det = std::numeric_limits<double>::infinity();
    Eigen::Matrix4d gram = Eigen::Matrix4d::Zero(), prev = Eigen::Matrix4d::Zero();
    for (int k = 0; k <= last; ++k) {
      const Eigen::Vector2d q = log.state<2>(k, 0), qd = log.state<2>(k, 2);
      const Eigen::Matrix<double, 2, 4> Yk = camera::KinematicRegressorMatrix<double>(q, qd);
      const Eigen::Matrix4d YtY = Yk.transpose() * Yk;
      if (k > 0) gram += 0.5 * (log.time[k] - log.time[k - 1]) * (YtY + prev);  // trapezoid
      prev = YtY;
      min_det = std::min(min_det, std::fabs(log.channel<1>(k, oc + kDetJHatChannel)(0)) / ctx.det0);
    }
    out[5] = min_det;
    const double T = log.time[last] - log.time[0];
    out[6] = T > 0 ? Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d>(gram, Eigen::EigenvaluesOnly).eigenvalues()(0) / T
                   : 0.0;
    if constexpr (kProjected)
      ProjectionFigures(log, projection_, o + kThetaKAt, oc + kDetJHatChannel, oc + kSetFChannel, out + kBaseFigures.size());
  }
  /// kStops' root functions: det(J^)^2 - (det_threshold det J(q(0)))^2, decreasing.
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

using YihWu2020 = YihWu2020Law<>;
/// The production law with the projected kinematic update (13P).
using YihWu2020Projected = YihWu2020Law<YihWu2020Mutation::kNone, true>;

}  // namespace atc::control
