#pragma once
/// @file
/// Layer 3 (control): the adaptive task-space controller of Yih & Wu (2020), Section 3,
/// with the signs restored in shared/docs/equations.md.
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

#include <Eigen/Core>

#include "atc/camera/fixed_camera.h"
#include "atc/control/trajectory.h"
#include "atc/model/two_link_arm.h"

namespace atc::control {

using camera::Vec4;
using model::Mat2;
using model::Regressor;
using model::Vec5;

/// Deliberate sign errors, for the tests that prove the identity tests can fail and for the
/// analysis tests that must detect a run made by a wrong controller. Never for research use.
enum class Mutation {
  kNone,
  kObserverSign,       ///< (14) with -lambda x~
  kDynamicUpdateSign,  ///< (12) with +Gamma_d
  kKinematicUpdateSign,///< (13) with -Gamma_k
  kFeedbackSign,       ///< (11) with +J^^T (kv e_v + kp e_x)
};

/// Gains of (7)-(14). Gamma_d and Gamma_k are diagonal, stored as their diagonals.
struct Gains {
  double kp = 1.0;
  double kv = 0.1;
  double alpha = 10.0;
  double lambda = 4.0;
  Eigen::Matrix<double, 5, 1> gamma_d = Eigen::Matrix<double, 5, 1>::Constant(0.5);
  Eigen::Matrix<double, 4, 1> gamma_k = Eigen::Matrix<double, 4, 1>::Constant(100.0);
  Mutation mutation = Mutation::kNone;
};

/// Everything the control law computes at one instant; the closed loop, the Lyapunov layer and
/// the logger all read from here so that no quantity is computed in two places.
template <typename T> struct ControlTerms {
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
  Vec5<T> theta_d_hat_dot;  ///< (12)
  Vec4<T> theta_k_hat_dot;  ///< (13)
};

/// Inverse of a 2x2 matrix in closed form (AutoDiff friendly, no pivoting needed at this size).
template <typename T> Mat2<T> Inverse2(const Mat2<T>& A, const T& det) {
  Mat2<T> inv;
  inv(0, 0) = A(1, 1) / det;
  inv(0, 1) = -A(0, 1) / det;
  inv(1, 0) = -A(1, 0) / det;
  inv(1, 1) = A(0, 0) / det;
  return inv;
}

class AdaptiveController {
 public:
  AdaptiveController(const Gains& gains, double g) : gains_(gains), g_(g) {}

  const Gains& gains() const { return gains_; }

  /// Evaluates (4)-(14) from the measured x, the joint state and the controller's own states.
  template <typename T>
  ControlTerms<T> Calc(const Vec2<T>& q, const Vec2<T>& qd, const Vec2<T>& x, const Vec2<T>& x_hat,
                       const Vec5<T>& theta_d_hat, const Vec4<T>& theta_k_hat,
                       const DesiredSample<T>& desired) const {
    return Calc(model::JointTrig<T>::From(q), qd, x, x_hat, theta_d_hat, theta_k_hat, desired);
  }
  /// The same from the joint angles' sines and cosines (tr = JointTrig::From(q)).
  template <typename T>
  ControlTerms<T> Calc(const model::JointTrig<T>& tr, const Vec2<T>& qd, const Vec2<T>& x, const Vec2<T>& x_hat,
                       const Vec5<T>& theta_d_hat, const Vec4<T>& theta_k_hat,
                       const DesiredSample<T>& desired) const {
    const Gains& k = gains_;
    ControlTerms<T> c;
    c.trig = tr;
    c.x = x;
    c.desired = desired;
    c.x_tilde = x - x_hat;                                                   // (4)
    c.e_x = x_hat - desired.x;                                               // (5)
    c.J_hat = camera::ImageJacobian(tr, theta_k_hat);
    c.det_J_hat = c.J_hat(0, 0) * c.J_hat(1, 1) - c.J_hat(0, 1) * c.J_hat(1, 0);
    const double obs = k.mutation == Mutation::kObserverSign ? -1.0 : 1.0;
    c.x_hat_dot = c.J_hat * qd + obs * k.lambda * c.x_tilde;                 // (14)
    c.e_v = c.x_hat_dot - desired.xdot;                                      // (6)

    const double kin = k.mutation == Mutation::kKinematicUpdateSign ? -1.0 : 1.0;
    const camera::KinematicRegressor<T> Y_k = camera::KinematicRegressorMatrix(tr, qd);
    c.theta_k_hat_dot = kin * (k.gamma_k.template cast<T>().asDiagonal() *
                               (Y_k.transpose() * c.x_tilde));               // (13)

    const Mat2<T> J_inv = Inverse2(c.J_hat, c.det_J_hat);
    c.qr_dot = J_inv * (desired.xdot - k.alpha * c.e_x);                     // (7)
    const Mat2<T> J_hat_dot = camera::ImageJacobianRate(tr, qd, theta_k_hat, c.theta_k_hat_dot);
    c.qr_ddot = J_inv * (desired.xddot - k.alpha * c.e_v - J_hat_dot * c.qr_dot);  // (8)
    c.s = qd - c.qr_dot;                                                     // (9)

    c.Y_r = model::DynamicRegressor(tr, qd, c.qr_dot, c.qr_ddot, g_);
    const double fb = k.mutation == Mutation::kFeedbackSign ? 1.0 : -1.0;
    c.tau = fb * (c.J_hat.transpose() * (k.kv * c.e_v + k.kp * c.e_x)) +
            c.Y_r * theta_d_hat;                                             // (11)
    const double dyn = k.mutation == Mutation::kDynamicUpdateSign ? 1.0 : -1.0;
    c.theta_d_hat_dot =
        dyn * (k.gamma_d.template cast<T>().asDiagonal() * (c.Y_r.transpose() * c.s));  // (12)
    return c;
  }

 private:
  Gains gains_;
  double g_;
};

}  // namespace atc::control
