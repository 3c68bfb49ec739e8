#pragma once
/// @file
/// Layer 5 (Lyapunov): the derivative of any closed loop's Lyapunov function, computed
/// independently of what its certificate claims, so that the identity
///   ∀z, V'(t, z) = ∂V/∂t + ∂V/∂z · f(t, z) = dissipation(t, z) + defect(t, z)
/// can be tested and verified (for yih_wu_2020: (24), V' = -y^T A y). V is the law's (its
/// certificate, control/declarations.h) with the TRUE parameters: the analyst's tool, not the
/// controller's.

#include <Eigen/Core>
#include <unsupported/Eigen/AutoDiff>

namespace atc::lyapunov {

/// [∂V/∂z, ∂V/∂t] (Loop::kSize + 1 numbers) by forward automatic differentiation of V.
template <class Loop>
Eigen::Matrix<double, Loop::kSize + 1, 1> LyapunovGradient(const Loop& loop, double t,
                                                          const typename Loop::template State<double>& z) {
  constexpr int n = Loop::kSize;
  using AD = Eigen::AutoDiffScalar<Eigen::Matrix<double, n + 1, 1>>;
  typename Loop::template State<AD> za;
  for (int i = 0; i < n; ++i) za(i) = AD(z(i), n + 1, i);
  const AD ta(t, n + 1, n);
  return loop.LyapunovValue(ta, za).derivatives();
}

/// V' = ∂V/∂t + ∂V/∂z · f(t, z) from the full gradient, f evaluated in double. Independent of
/// the certificate's claim: it is what the claim is tested against.
template <class Loop>
double LyapunovRateByAutoDiff(const Loop& loop, double t, const typename Loop::template State<double>& z) {
  typename Loop::template State<double> f;
  loop.CalcDerivatives(t, z, f);
  const Eigen::Matrix<double, Loop::kSize + 1, 1> g = LyapunovGradient(loop, t, z);
  return g.template head<Loop::kSize>().dot(f) + g(Loop::kSize);
}

/// The same V' by one directional derivative of V along (f, 1): several times cheaper than the
/// gradient, for long trajectories.
template <class Loop>
double LyapunovRateAlong(const Loop& loop, double t, const typename Loop::template State<double>& z,
                         const typename Loop::template State<double>& f) {
  using AD1 = Eigen::AutoDiffScalar<Eigen::Matrix<double, 1, 1>>;
  typename Loop::template State<AD1> za;
  for (int i = 0; i < Loop::kSize; ++i) za(i) = AD1(z(i), Eigen::Matrix<double, 1, 1>(f(i)));
  return loop.LyapunovValue(AD1(t, Eigen::Matrix<double, 1, 1>(1.0)), za).derivatives()(0);
}

/// ∂V/∂z · dz at fixed t, by one directional derivative of V along (dz, 0).
template <class Loop>
double LyapunovDirectional(const Loop& loop, double t, const typename Loop::template State<double>& z,
                           const typename Loop::template State<double>& dz) {
  using AD1 = Eigen::AutoDiffScalar<Eigen::Matrix<double, 1, 1>>;
  typename Loop::template State<AD1> za;
  for (int i = 0; i < Loop::kSize; ++i) za(i) = AD1(z(i), Eigen::Matrix<double, 1, 1>(dz(i)));
  return loop.LyapunovValue(AD1(t, Eigen::Matrix<double, 1, 1>(0.0)), za).derivatives()(0);
}

}  // namespace atc::lyapunov
