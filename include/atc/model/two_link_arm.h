#pragma once
/// @file
/// Layer 1 (model): the planar two-link arm of Yih & Wu (2020), Section 5.1.
///
///   M(q) q'' + C(q, q') q' + G(q) = tau                                  (1)
///
/// Every function is a template on the scalar type so that the same code runs with
/// double and with Eigen's AutoDiffScalar. Nothing here allocates.

#include <cmath>

#include <Eigen/Core>

namespace atc::model {

/// Physical constants of the arm. Lengths in m, masses in kg, inertias in kg m^2 (about
/// each link's centre of mass), g in m/s^2. Defaults are the paper's Section 5.1. S is the
/// scalar of the masses, lengths and inertias: double, or an AD scalar whose derivatives are the
/// directions of a sensitivity analysis (sensitivity/loop_sensitivity.h); g is a constant.
template <typename S = double> struct ArmParametersT {
  S m1 = 1.0;
  S m2 = 2.0;
  S l1 = 1.0;
  S l2 = 1.2;
  S lc1 = 0.5;
  S lc2 = 0.6;
  S I1 = 0.12;
  S I2 = 0.25;
  double g = 9.81;
};
using ArmParameters = ArmParametersT<>;

template <typename T> using Vec2 = Eigen::Matrix<T, 2, 1>;
template <typename T> using Mat2 = Eigen::Matrix<T, 2, 2>;
/// Joints of the arm and entries of theta_d (the dynamic parameters).
inline constexpr int kJoints = 2;
inline constexpr int kDynamicParameters = 5;
template <typename T> using Vec5 = Eigen::Matrix<T, kDynamicParameters, 1>;
template <typename T> using Regressor = Eigen::Matrix<T, kJoints, kDynamicParameters>;
/// theta_d as numbers.
using ThetaD = Vec5<double>;

/// The minimal dynamic parameter vector (Property 3), size 5:
///   theta_d = [I1 + I2 + m1 lc1^2 + m2 (l1^2 + lc2^2),  I2 + m2 lc2^2,  m2 l1 lc2,
///              m1 lc1 + m2 l1,  m2 lc2]
/// The paper's values give [3.34, 0.97, 1.2, 2.5, 1.2].
template <typename S> Vec5<S> DynamicParameters(const ArmParametersT<S>& a) {
  Vec5<S> t;
  t << a.I1 + a.I2 + a.m1 * a.lc1 * a.lc1 + a.m2 * (a.l1 * a.l1 + a.lc2 * a.lc2),
      a.I2 + a.m2 * a.lc2 * a.lc2, a.m2 * a.l1 * a.lc2, a.m1 * a.lc1 + a.m2 * a.l1, a.m2 * a.lc2;
  return t;
}

/// theta_d of the arm carrying a point mass m_p at the tip (l2 from joint 2):
///   theta_d + m_p [l1^2 + l2^2, l2^2, l1 l2, l1, l2]
/// (a point mass has no inertia about its own centre, so it adds m_p |r|^2 terms only).
template <typename S, typename M> Vec5<S> PayloadThetaD(const ArmParametersT<S>& a, const M& m_p) {
  Vec5<S> d;
  d << a.l1 * a.l1 + a.l2 * a.l2, a.l2 * a.l2, a.l1 * a.l2, a.l1, a.l2;
  return DynamicParameters(a) + S(m_p) * d;
}

/// The sines and cosines of the joint angles that the model, the camera and the controller all
/// need: computed once per evaluation of the closed loop (3 sincos instead of 11 trig calls).
template <typename T> struct JointTrig {
  T s1, c1, s2, c2, s12, c12;  ///< sin/cos of q1, q2 and q1 + q2

  static JointTrig From(const Vec2<T>& q) {
    using std::cos;
    using std::sin;
    JointTrig t;
    t.s1 = sin(q(0));
    t.c1 = cos(q(0));
    t.s2 = sin(q(1));
    t.c2 = cos(q(1));
    const T q12 = q(0) + q(1);
    t.s12 = sin(q12);
    t.c12 = cos(q12);
    return t;
  }
};

/// Inertia matrix, 2x2, symmetric positive definite:
///   M = [[t1 + 2 t3 c2, t2 + t3 c2], [t2 + t3 c2, t2]]
template <typename T, typename P>
Mat2<T> InertiaMatrix(const JointTrig<T>& tr, const Eigen::MatrixBase<P>& theta) {
  Mat2<T> M;
  M(0, 0) = theta(0) + 2.0 * theta(2) * tr.c2;
  M(0, 1) = theta(1) + theta(2) * tr.c2;
  M(1, 0) = M(0, 1);
  M(1, 1) = T(theta(1));
  return M;
}
template <typename T, typename P>
Mat2<T> InertiaMatrix(const Vec2<T>& q, const Eigen::MatrixBase<P>& theta) {
  return InertiaMatrix(JointTrig<T>::From(q), theta);
}

/// Coriolis and centrifugal matrix in Christoffel form, so that M' - 2C is skew-symmetric:
///   C = [[-t3 s2 q2', -t3 s2 (q1' + q2')], [t3 s2 q1', 0]]
template <typename T, typename P>
Mat2<T> CoriolisMatrix(const JointTrig<T>& tr, const Vec2<T>& qd, const Eigen::MatrixBase<P>& theta) {
  const T h = theta(2) * tr.s2;
  Mat2<T> C;
  C(0, 0) = -h * qd(1);
  C(0, 1) = -h * (qd(0) + qd(1));
  C(1, 0) = h * qd(0);
  C(1, 1) = T(0.0);
  return C;
}
template <typename T, typename P>
Mat2<T> CoriolisMatrix(const Vec2<T>& q, const Vec2<T>& qd, const Eigen::MatrixBase<P>& theta) {
  return CoriolisMatrix(JointTrig<T>::From(q), qd, theta);
}

/// Gravity torque: G = [t4 g c1 + t5 g c12, t5 g c12].
template <typename T, typename P>
Vec2<T> GravityVector(const JointTrig<T>& tr, const Eigen::MatrixBase<P>& theta, double g) {
  Vec2<T> G;
  G(0) = theta(3) * g * tr.c1 + theta(4) * g * tr.c12;
  G(1) = theta(4) * g * tr.c12;
  return G;
}
template <typename T, typename P>
Vec2<T> GravityVector(const Vec2<T>& q, const Eigen::MatrixBase<P>& theta, double g) {
  return GravityVector(JointTrig<T>::From(q), theta, g);
}

/// The gravity parameters theta_g = [t4, t5] (entries 4 and 5 of theta_d) and their regressor:
///   G(q) = Y_g(q) theta_g,   Y_g = g [[c1, c12], [0, c12]]
inline constexpr int kGravityParameters = 2;
inline constexpr int kGravityAt = 3;  ///< theta_g = theta_d.segment<2>(3)
template <typename T> using GravityRegressor = Eigen::Matrix<T, kJoints, kGravityParameters>;
template <typename T> GravityRegressor<T> GravityRegressorMatrix(const JointTrig<T>& tr, double g) {
  GravityRegressor<T> Y;
  Y(0, 0) = g * tr.c1;
  Y(0, 1) = g * tr.c12;
  Y(1, 0) = T(0.0);
  Y(1, 1) = g * tr.c12;
  return Y;
}

/// Dynamic regressor (Property 3), 2x5, linear in theta_d:
///   Y_r(q, q', q_r', q_r'') theta_d = M(q) q_r'' + C(q, q') q_r' + G(q)
///   row 1 = [a1, a2, (2 a1 + a2) c2 - (q2' v1 + (q1' + q2') v2) s2, g c1, g c12]
///   row 2 = [0, a1 + a2, s2 q1' v1 + c2 a1, 0, g c12]
/// with v = q_r', a = q_r''.
template <typename T>
Regressor<T> DynamicRegressor(const JointTrig<T>& tr, const Vec2<T>& qd, const Vec2<T>& v, const Vec2<T>& a,
                              double g) {
  Regressor<T> Y;
  Y(0, 0) = a(0);
  Y(0, 1) = a(1);
  Y(0, 2) = (2.0 * a(0) + a(1)) * tr.c2 - (qd(1) * v(0) + (qd(0) + qd(1)) * v(1)) * tr.s2;
  Y(0, 3) = g * tr.c1;
  Y(0, 4) = g * tr.c12;
  Y(1, 0) = T(0.0);
  Y(1, 1) = a(0) + a(1);
  Y(1, 2) = tr.s2 * qd(0) * v(0) + tr.c2 * a(0);
  Y(1, 3) = T(0.0);
  Y(1, 4) = g * tr.c12;
  return Y;
}
template <typename T>
Regressor<T> DynamicRegressor(const Vec2<T>& q, const Vec2<T>& qd, const Vec2<T>& v, const Vec2<T>& a,
                              double g) {
  return DynamicRegressor(JointTrig<T>::From(q), qd, v, a, g);
}

/// The arm as a model object: its constants and the true theta_d derived from them (S: the
/// scalar of its parameters, as ArmParametersT's).
template <typename S = double> class TwoLinkArmT {
 public:
  explicit TwoLinkArmT(const ArmParametersT<S>& p = {}) : params_(p), theta_d_(DynamicParameters(p)) {}
  /// The arm with these constants but another true theta_d (e.g. PayloadThetaD).
  TwoLinkArmT(const ArmParametersT<S>& p, const Vec5<S>& theta_d) : params_(p), theta_d_(theta_d) {}

  const ArmParametersT<S>& params() const { return params_; }
  const Vec5<S>& theta_d() const { return theta_d_; }
  double g() const { return params_.g; }

  /// Forward dynamics with the true parameters: q'' = M^-1 (tau - C q' - G).
  template <typename T>
  Vec2<T> Acceleration(const JointTrig<T>& tr, const Vec2<T>& qd, const Vec2<T>& tau) const {
    const Vec5<T> th = theta_d_.template cast<T>();
    const Mat2<T> M = InertiaMatrix(tr, th);
    const Vec2<T> rhs = tau - CoriolisMatrix(tr, qd, th) * qd - GravityVector(tr, th, params_.g);
    // Closed-form 2x2 solve: cheaper than a factorization and AutoDiff friendly.
    const T det = M(0, 0) * M(1, 1) - M(0, 1) * M(1, 0);
    Vec2<T> out;
    out(0) = (M(1, 1) * rhs(0) - M(0, 1) * rhs(1)) / det;
    out(1) = (M(0, 0) * rhs(1) - M(1, 0) * rhs(0)) / det;
    return out;
  }
  template <typename T>
  Vec2<T> Acceleration(const Vec2<T>& q, const Vec2<T>& qd, const Vec2<T>& tau) const {
    return Acceleration(JointTrig<T>::From(q), qd, tau);
  }

 private:
  ArmParametersT<S> params_;
  Vec5<S> theta_d_;
};
using TwoLinkArm = TwoLinkArmT<>;

}  // namespace atc::model
