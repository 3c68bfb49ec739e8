#pragma once
/// @file
/// Layer 2 (camera): a fixed camera looking at the arm's plane (Yih & Wu 2020, Section 5.1).
///
///   x = diag(v1, v2) p(q) + x0,   p(q) = [l1 c1 + l2 c12, l1 s1 + l2 s12]
///   x' = J(q, theta_k) q' = Y_k(q, q') theta_k                          (Property 4)
///
/// theta_k = [v1 l1, v1 l2, v2 l1, v2 l2] (px). J is linear in theta_k, which is what lets the
/// controller use J^ = J(q, theta_k^). x0 is measured through x and never enters the controller.

#include <cmath>

#include <Eigen/Core>

#include "atc/model/two_link_arm.h"

namespace atc::camera {

using model::Mat2;
using model::Vec2;
/// Entries of theta_k (the camera/kinematic parameters).
inline constexpr int kKinematicParameters = 4;
template <typename T> using Vec4 = Eigen::Matrix<T, kKinematicParameters, 1>;
template <typename T> using KinematicRegressor = Eigen::Matrix<T, 2, kKinematicParameters>;
/// theta_k as numbers.
using ThetaK = Vec4<double>;

/// Camera constants: scale factors v1, v2 (px/m) and the image offset x0 (px). S: double, or
/// an AD scalar (as model::ArmParametersT).
template <typename S = double> struct CameraParametersT {
  S v1 = 400.0;
  S v2 = 500.0;
  Eigen::Matrix<S, 2, 1> x0 = Eigen::Matrix<S, 2, 1>(S(100.0), S(200.0));
};
using CameraParameters = CameraParametersT<>;

/// theta_k = [v1 l1, v1 l2, v2 l1, v2 l2]; the paper's values give [400, 480, 500, 600].
template <typename S, typename L> Vec4<S> KinematicParameters(const CameraParametersT<S>& c, const L& l1, const L& l2) {
  return Vec4<S>(c.v1 * l1, c.v1 * l2, c.v2 * l1, c.v2 * l2);
}

/// Image Jacobian, 2x2, linear in theta_k:
///   J(q, k) = [[-k1 s1 - k2 s12, -k2 s12], [k3 c1 + k4 c12, k4 c12]]
template <typename T, typename P>
Mat2<T> ImageJacobian(const model::JointTrig<T>& tr, const Eigen::MatrixBase<P>& k) {
  Mat2<T> J;
  J(0, 0) = -k(0) * tr.s1 - k(1) * tr.s12;
  J(0, 1) = -k(1) * tr.s12;
  J(1, 0) = k(2) * tr.c1 + k(3) * tr.c12;
  J(1, 1) = k(3) * tr.c12;
  return J;
}
template <typename T, typename P>
Mat2<T> ImageJacobian(const Vec2<T>& q, const Eigen::MatrixBase<P>& k) {
  return ImageJacobian(model::JointTrig<T>::From(q), k);
}

/// det of a 2x2 matrix, the one formula for det J and det J^ everywhere.
template <typename T> T Determinant(const Mat2<T>& J) { return J(0, 0) * J(1, 1) - J(0, 1) * J(1, 0); }

/// det J(q, k) = k2 k3 s12 c1 - k1 k4 s1 c12 (the s12 c12 terms cancel). It equals
/// v1 v2 l1 l2 sin q2 only when k2 k3 = k1 k4, so an adapting estimate can make J^ singular away
/// from the true arm's singularities.
template <typename T, typename P>
T JacobianDeterminant(const model::JointTrig<T>& tr, const Eigen::MatrixBase<P>& k) {
  return Determinant(ImageJacobian(tr, k));
}
template <typename T, typename P>
T JacobianDeterminant(const Vec2<T>& q, const Eigen::MatrixBase<P>& k) {
  return JacobianDeterminant(model::JointTrig<T>::From(q), k);
}

/// Time derivative of J(q(t), k(t)) along (q', k'); J is linear in k, so
///   J' = sum_i dJ/dq_i(q, k) q_i' + J(q, k')
/// which needs no joint acceleration.
template <typename T, typename P, typename PD>
Mat2<T> ImageJacobianRate(const model::JointTrig<T>& tr, const Vec2<T>& qd, const Eigen::MatrixBase<P>& k,
                          const Eigen::MatrixBase<PD>& kd) {
  const T w = qd(0) + qd(1);
  Mat2<T> Jd;
  Jd(0, 0) = -k(0) * tr.c1 * qd(0) - k(1) * tr.c12 * w;
  Jd(0, 1) = -k(1) * tr.c12 * w;
  Jd(1, 0) = -k(2) * tr.s1 * qd(0) - k(3) * tr.s12 * w;
  Jd(1, 1) = -k(3) * tr.s12 * w;
  return Jd + ImageJacobian(tr, kd);
}
template <typename T, typename P, typename PD>
Mat2<T> ImageJacobianRate(const Vec2<T>& q, const Vec2<T>& qd, const Eigen::MatrixBase<P>& k,
                          const Eigen::MatrixBase<PD>& kd) {
  return ImageJacobianRate(model::JointTrig<T>::From(q), qd, k, kd);
}

/// Kinematic regressor, 2x4: Y_k(q, q') theta_k = J(q, theta_k) q'.
///   Y_k = [[-s1 q1', -s12 (q1' + q2'), 0, 0], [0, 0, c1 q1', c12 (q1' + q2')]]
template <typename T>
KinematicRegressor<T> KinematicRegressorMatrix(const model::JointTrig<T>& tr, const Vec2<T>& qd) {
  const T w = qd(0) + qd(1);
  KinematicRegressor<T> Y = KinematicRegressor<T>::Zero();
  Y(0, 0) = -tr.s1 * qd(0);
  Y(0, 1) = -tr.s12 * w;
  Y(1, 2) = tr.c1 * qd(0);
  Y(1, 3) = tr.c12 * w;
  return Y;
}
template <typename T>
KinematicRegressor<T> KinematicRegressorMatrix(const Vec2<T>& q, const Vec2<T>& qd) {
  return KinematicRegressorMatrix(model::JointTrig<T>::From(q), qd);
}

/// The camera as a model object: its constants, the arm's link lengths, and the true theta_k
/// (S: the scalar of its parameters, as CameraParametersT's).
template <typename S = double> class FixedCameraT {
 public:
  FixedCameraT(const CameraParametersT<S>& c, const S& l1, const S& l2)
      : params_(c), l1_(l1), l2_(l2), theta_k_(KinematicParameters(c, l1, l2)) {}

  const CameraParametersT<S>& params() const { return params_; }
  const Vec4<S>& theta_k() const { return theta_k_; }

  /// Image position of the end effector, x = diag(v1, v2) p(q) + x0 (px).
  template <typename T> Vec2<T> Position(const model::JointTrig<T>& tr) const {
    Vec2<T> x;
    x(0) = params_.v1 * (l1_ * tr.c1 + l2_ * tr.c12) + params_.x0(0);
    x(1) = params_.v2 * (l1_ * tr.s1 + l2_ * tr.s12) + params_.x0(1);
    return x;
  }
  template <typename T> Vec2<T> Position(const Vec2<T>& q) const { return Position(model::JointTrig<T>::From(q)); }

 private:
  CameraParametersT<S> params_;
  S l1_, l2_;
  Vec4<S> theta_k_;
};
using FixedCamera = FixedCameraT<>;

}  // namespace atc::camera
