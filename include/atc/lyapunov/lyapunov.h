#pragma once
/// @file
/// Layer 5 (Lyapunov): the paper's Lyapunov function and its derivative (Section 4).
///
///   V = 1/2 s^T M s + 1/2 (kp + alpha kv) |e_x|^2 + 1/2 theta_d~^T Gamma_d^-1 theta_d~
///       + 1/2 theta_k~^T Gamma_k^-1 theta_k~ + 1/2 |x~|^2                       (18)
///   ∀z, V'(t, z) = ∂V/∂t + ∂V/∂z f(t, z) = -y^T A y,   y = [e_x; e_v; x~]       (24)
///   A = [[alpha kp, 0, -lambda kp/2], [0, kv, -lambda kv/2],
///        [-lambda kp/2, -lambda kv/2, lambda]] ⊗ I2                              (25)
///   A > 0  <=>  lambda kv < 4  and  alpha > lambda kp / (4 - lambda kv)          (26)
///
/// theta~ = theta^ - theta. V uses the TRUE theta_d and theta_k: it is the analyst's tool,
/// not the controller's. (24) is an identity of the vector field, so it holds at every state.

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <unsupported/Eigen/AutoDiff>

#include "atc/closed_loop/closed_loop.h"

namespace atc::lyapunov {

using closed_loop::ClosedLoop;
using closed_loop::State;
using closed_loop::StateLayout;

/// V of (18) from the control terms c at (t, z) (so that a caller that has them does not
/// compute them twice); any scalar type.
template <typename T, typename Derived>
T LyapunovValueFromTerms(const ClosedLoop& loop, const control::ControlTerms<T>& c,
                         const Eigen::MatrixBase<Derived>& z) {
  const control::Gains& k = loop.controller().gains();
  const model::Vec5<T> td = z.template segment<5>(StateLayout::kThetaDHat) -
                            loop.arm().theta_d().template cast<T>();
  const camera::Vec4<T> tk = z.template segment<4>(StateLayout::kThetaKHat) -
                             loop.camera().theta_k().template cast<T>();
  const model::Mat2<T> M = model::InertiaMatrix(c.trig, loop.arm().theta_d());
  T V = 0.5 * c.s.dot(M * c.s) + 0.5 * (k.kp + k.alpha * k.kv) * c.e_x.squaredNorm() +
        0.5 * c.x_tilde.squaredNorm();
  for (int i = 0; i < 5; ++i) V += 0.5 * td(i) * td(i) / k.gamma_d(i);
  for (int i = 0; i < 4; ++i) V += 0.5 * tk(i) * tk(i) / k.gamma_k(i);
  return V;
}

/// V(t, z) of (18); any scalar type (AutoDiff gives its gradient).
template <typename T, typename Derived>
T LyapunovValue(const ClosedLoop& loop, const T& t, const Eigen::MatrixBase<Derived>& z) {
  return LyapunovValueFromTerms(loop, loop.CalcControl(t, z), z);
}

/// The 3x3 core of A (25); the full A is this matrix Kronecker I2.
inline Eigen::Matrix3d DissipationCore(const control::Gains& k) {
  Eigen::Matrix3d A;
  A << k.alpha * k.kp, 0.0, -k.lambda * k.kp / 2.0,  //
      0.0, k.kv, -k.lambda * k.kv / 2.0,             //
      -k.lambda * k.kp / 2.0, -k.lambda * k.kv / 2.0, k.lambda;
  return A;
}

/// lambda_min(A); A ⊗ I2 has the same eigenvalues as its core.
inline double MinEigenvalue(const control::Gains& k) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(DissipationCore(k), Eigen::EigenvaluesOnly);
  return es.eigenvalues()(0);
}

/// The paper's condition (26) for A > 0: lambda kv < 4 and alpha > lambda kp / (4 - lambda kv).
inline bool SatisfiesStabilityCondition(const control::Gains& k) {
  return k.lambda * k.kv < 4.0 && k.alpha > k.lambda * k.kp / (4.0 - k.lambda * k.kv);
}

/// -y^T A y with y = [e_x; e_v; x~] (24): the right-hand side of the identity.
template <typename T>
T DissipationRate(const control::ControlTerms<T>& c, const control::Gains& k) {
  const Eigen::Matrix3d A = DissipationCore(k);
  T out = T(0.0);
  for (int axis = 0; axis < 2; ++axis) {
    const T y[3] = {c.e_x(axis), c.e_v(axis), c.x_tilde(axis)};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) out -= A(i, j) * y[i] * y[j];
  }
  return out;
}

/// [∂V/∂z, ∂V/∂t] (16 numbers) by forward automatic differentiation of (18).
inline Eigen::Matrix<double, StateLayout::kSize + 1, 1> LyapunovGradient(const ClosedLoop& loop, double t,
                                                                          const State<double>& z) {
  using Deriv = Eigen::Matrix<double, StateLayout::kSize + 1, 1>;
  using AD = Eigen::AutoDiffScalar<Deriv>;
  State<AD> za;
  for (int i = 0; i < StateLayout::kSize; ++i) za(i) = AD(z(i), StateLayout::kSize + 1, i);
  const AD ta(t, StateLayout::kSize + 1, StateLayout::kSize);
  return LyapunovValue(loop, ta, za).derivatives();
}

/// V' = ∂V/∂t + ∂V/∂z · f(t, z) from the full gradient, f evaluated in double. Independent of
/// (24): it is what (24) is tested against.
inline double LyapunovRateByAutoDiff(const ClosedLoop& loop, double t, const State<double>& z) {
  State<double> f;
  loop.CalcDerivatives(t, z, f);
  const Eigen::Matrix<double, StateLayout::kSize + 1, 1> g = LyapunovGradient(loop, t, z);
  return g.head<StateLayout::kSize>().dot(f) + g(StateLayout::kSize);
}

/// The same V' by one directional derivative of (18) along (f, 1): several times cheaper than
/// the gradient, for long trajectories.
inline double LyapunovRateAlong(const ClosedLoop& loop, double t, const State<double>& z, const State<double>& f) {
  using AD1 = Eigen::AutoDiffScalar<Eigen::Matrix<double, 1, 1>>;
  State<AD1> za;
  for (int i = 0; i < StateLayout::kSize; ++i) za(i) = AD1(z(i), Eigen::Matrix<double, 1, 1>(f(i)));
  return LyapunovValue(loop, AD1(t, Eigen::Matrix<double, 1, 1>(1.0)), za).derivatives()(0);
}

}  // namespace atc::lyapunov
