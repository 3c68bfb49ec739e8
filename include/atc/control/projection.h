#pragma once
/// @file
/// Layer 3 (control): a smooth, Gamma-weighted projection of the kinematic update onto a convex
/// set of theta_k^ that keeps J^ = J(q, theta_k^) invertible (docs/projection.md;
/// after Lavretsky, Gibson & Annaswamy, arXiv:1112.4232, and Pomet & Praly, IEEE TAC 37(6), 1992);
/// `controller.projection = box | ratio_wedge`.
///
/// The set P is a polyhedron {theta : a_i^T theta <= b_i, i = 1..n} with unit normals a_i, and
///   g_i(theta) = (a_i^T theta - b_i) / eps          (eps: the boundary-layer width, px/rad)
///   f(theta)   = (1/beta) ln sum_i exp(beta g_i) - (ln n) / beta      (convex, C-infinity)
/// so that max_i g_i - (ln n)/beta <= f <= max_i g_i. Hence
///   P ⊂ Omega0 = {f <= 0}  and  Omega1 = {f <= 1} ⊂ P_r = {a_i^T theta - b_i <= r},  r = eps (1 + ln n / beta).
/// With tau = Gamma y the unprojected update and grad f = sum_i w_i a_i / eps (w = softmax(beta g)):
///   Proj(theta^, tau) = tau - Gamma grad f grad f^T tau f / (grad f^T Gamma grad f)   if f > 0 and grad f^T tau > 0
///                     = tau                                                         otherwise
/// continuous and locally Lipschitz (the correction vanishes on both switching surfaces). For
/// theta in Omega0 and theta^ in Omega1 (convexity: grad f^T (theta^ - theta) >= f(theta^) - f(theta) > 0)
///   defect = theta~^T Gamma^-1 (Proj - tau) = -(theta~^T grad f) (grad f^T tau) f / (grad f^T Gamma grad f) <= 0,
/// and Omega1 is forward invariant (on f = 1, grad f^T Proj = (1 - f) grad f^T tau = 0).
///
/// The guarantee: det J(q, k) = k1 k3 (rho_x s12 c1 - rho_y s1 c12), rho_x = k2/k1, rho_y = k4/k3, and
///   s12 c1 = (sin(2 q1 + q2) + s2) / 2,  s1 c12 = (sin(2 q1 + q2) - s2) / 2, so on the band
///   W_sigma = {q : |sin q2| >= sigma} (any q1)
///   min_q |det J| = 1/2 [ (k2 k3 + k1 k4) sigma - |k2 k3 - k1 k4| ]   (when positive),
/// bilinear in disjoint pairs of k: its minimum over a box is at a vertex. GuaranteedDetBound()
/// evaluates it over Omega1 (through P_r, which contains it): the box's 16 vertices, or the
/// wedge's ratio intervals widened by r (the corner criterion of 2b).

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include <Eigen/Core>

#include "atc/camera/fixed_camera.h"
#include "atc/control/declarations.h"

namespace atc::control {

enum class ProjectionKind { kNone, kBox, kRatioWedge };

/// The set of theta_k^ and its smoothed boundary. Constants only; evaluation is const.
struct ProjectionSet {
  static constexpr int kMaxFaces = 8;
  /// beta of the log-sum-exp: Omega1 reaches r = eps (1 + ln n / beta) beyond P's faces.
  static constexpr double kSharpness = 10.0;
  /// Faces with beta (g_i - max g) below this weigh less than exp(-37) = 9e-17 (under a double's
  /// rounding beside the largest, whose weight is 1): skipped, for speed.
  static constexpr double kNegligible = -37.0;

  ProjectionKind kind = ProjectionKind::kNone;
  int faces = 0;
  Eigen::Matrix<double, kMaxFaces, 4> A = Eigen::Matrix<double, kMaxFaces, 4>::Zero();  ///< rows a_i / eps
  Eigen::Matrix<double, kMaxFaces, 1> b = Eigen::Matrix<double, kMaxFaces, 1>::Zero();  ///< b_i / eps
  double width = 0.0;  ///< eps, px/rad
  camera::ThetaK lo = camera::ThetaK::Zero(), hi = camera::ThetaK::Zero();  ///< box
  double rho_lo = 0.0, rho_hi = 0.0, m1 = 0.0, m3 = 0.0;                    ///< wedge

  /// {lo <= theta <= hi} (8 faces).
  static ProjectionSet Box(const camera::ThetaK& lo, const camera::ThetaK& hi, double width) {
    ProjectionSet s;
    s.kind = ProjectionKind::kBox;
    s.lo = lo;
    s.hi = hi;
    s.width = width;
    for (int i = 0; i < 4; ++i) {
      s.AddFace(Eigen::Vector4d::Unit(i), hi(i));
      s.AddFace(-Eigen::Vector4d::Unit(i), -lo(i));
    }
    return s;
  }
  /// {k1 >= m1, k3 >= m3, rho_lo k1 <= k2 <= rho_hi k1, rho_lo k3 <= k4 <= rho_hi k3} (6 faces).
  static ProjectionSet RatioWedge(double rho_lo, double rho_hi, double m1, double m3, double width) {
    ProjectionSet s;
    s.kind = ProjectionKind::kRatioWedge;
    s.rho_lo = rho_lo;
    s.rho_hi = rho_hi;
    s.m1 = m1;
    s.m3 = m3;
    s.width = width;
    for (int row = 0; row < 2; ++row) {
      const int i = 2 * row;  // (k1, k2) or (k3, k4)
      Eigen::Vector4d a = Eigen::Vector4d::Zero();
      a(i) = -1.0;
      s.AddFace(a, -(row == 0 ? m1 : m3));  // k_i >= m
      a.setZero();
      a(i) = -rho_hi;
      a(i + 1) = 1.0;
      s.AddFace(a, 0.0);  // k_i+1 - rho_hi k_i <= 0
      a.setZero();
      a(i) = rho_lo;
      a(i + 1) = -1.0;
      s.AddFace(a, 0.0);  // rho_lo k_i - k_i+1 <= 0
    }
    return s;
  }

  /// r = eps (1 + ln n / beta): Omega1 lies within distance r of every face of P.
  double Reach() const { return width * (1.0 + std::log(static_cast<double>(faces)) / kSharpness); }

  /// Whether theta is in P (to a relative tolerance of the face offsets).
  bool Contains(const camera::ThetaK& theta) const {
    for (int i = 0; i < faces; ++i)
      if (A.row(i).dot(theta) - b(i) > 1e-12 * (1.0 + std::fabs(b(i)))) return false;
    return true;
  }

  /// f(theta) (see the file comment).
  template <typename T> T F(const camera::Vec4<T>& theta) const {
    using std::exp;
    using std::log;
    T g[kMaxFaces];
    T m = T(-std::numeric_limits<double>::infinity());
    for (int i = 0; i < faces; ++i) {
      g[i] = A(i, 0) * theta(0) + A(i, 1) * theta(1) + A(i, 2) * theta(2) + A(i, 3) * theta(3) - b(i);
      if (g[i] > m) m = g[i];
    }
    T sum = T(0.0);
    for (int i = 0; i < faces; ++i)
      if (kSharpness * (g[i] - m) > kNegligible) sum += exp(kSharpness * (g[i] - m));
    return m + log(sum) / kSharpness - std::log(static_cast<double>(faces)) / kSharpness;
  }

  /// The projection of theta onto P in the Gamma^-1 metric (Gamma diagonal, its diagonal given):
  /// the closest point of P to theta in |.|_{Gamma^-1}. Since the truth is in P, this does not
  /// increase |theta~|_{Gamma^-1}.
  camera::ThetaK ProjectOnto(const camera::ThetaK& theta, const camera::ThetaK& gamma) const {
    camera::ThetaK out = theta;
    if (kind == ProjectionKind::kBox) {
      out = theta.cwiseMax(lo).cwiseMin(hi);  // separable in a diagonal metric
    } else if (kind == ProjectionKind::kRatioWedge) {
      for (int row = 0; row < 2; ++row) {
        const int i = 2 * row;
        const double m = row == 0 ? m1 : m3, w1 = 1.0 / gamma(i), w2 = 1.0 / gamma(i + 1);
        const double a = theta(i), c = theta(i + 1);
        auto feasible = [&](double k, double l) {
          return k >= m * (1 - 1e-15) && l >= rho_lo * k * (1 - 1e-15) && l <= rho_hi * k * (1 + 1e-15);
        };
        auto cost = [&](double k, double l) { return w1 * (k - a) * (k - a) + w2 * (l - c) * (l - c); };
        double best_k = a, best_l = c;
        if (!feasible(a, c)) {
          double best = std::numeric_limits<double>::infinity();
          // the face k = m, with its two vertices
          const double l0 = std::clamp(c, rho_lo * m, rho_hi * m);
          if (cost(m, l0) < best) best = cost(m, l0), best_k = m, best_l = l0;
          // the faces l = rho k, for k >= m
          for (const double rho : {rho_lo, rho_hi}) {
            const double k = (w1 * a + w2 * rho * c) / (w1 + w2 * rho * rho);
            if (k >= m && cost(k, rho * k) < best) best = cost(k, rho * k), best_k = k, best_l = rho * k;
          }
        }
        out(i) = best_k;
        out(i + 1) = best_l;
      }
    }
    return out;
  }

  /// A lower bound of |det J(q, theta)| over theta in Omega1 and q in W_sigma; <= 0 when the set
  /// does not guarantee J^ invertible there.
  double GuaranteedDetBound(double sigma) const {
    const double r = Reach();
    auto band_min = [sigma](double k1, double k2, double k3, double k4) {
      return 0.5 * ((k2 * k3 + k1 * k4) * sigma - std::fabs(k2 * k3 - k1 * k4));
    };
    if (kind == ProjectionKind::kBox) {
      const camera::ThetaK l = lo.array() - r, h = hi.array() + r;
      double best = std::numeric_limits<double>::infinity();
      for (int v = 0; v < 16; ++v) {
        double k[4];
        for (int i = 0; i < 4; ++i) k[i] = (v >> i) & 1 ? h(i) : l(i);
        best = std::min(best, band_min(k[0], k[1], k[2], k[3]));
      }
      return best;
    }
    if (kind == ProjectionKind::kRatioWedge) {
      const double f1 = m1 - r, f3 = m3 - r;  // floors of Omega1
      if (!(f1 > 0.0 && f3 > 0.0)) return -1.0;
      const double up = r * std::sqrt(1.0 + rho_hi * rho_hi), down = r * std::sqrt(1.0 + rho_lo * rho_lo);
      const double x_lo = rho_lo - down / f1, x_hi = rho_hi + up / f1, y_lo = rho_lo - down / f3, y_hi = rho_hi + up / f3;
      double best = std::numeric_limits<double>::infinity();
      for (const double rx : {x_lo, x_hi})
        for (const double ry : {y_lo, y_hi}) best = std::min(best, (rx + ry) * sigma - std::fabs(rx - ry));
      return 0.5 * f1 * f3 * best;
    }
    return -1.0;
  }

 private:
  void AddFace(const Eigen::Vector4d& a, double offset) {
    const double n = a.norm();
    A.row(faces) = a.transpose() / (n * width);
    b(faces) = offset / (n * width);
    ++faces;
  }
};

/// Proj(theta^, tau) and its correction Proj - tau. `sign` is -1 for the operator above; +1 is
/// the testing mutation with the correction's sign flipped.
template <typename T> struct ProjectedUpdate {
  camera::Vec4<T> rate;        ///< Proj(theta^, tau)
  camera::Vec4<T> correction;  ///< Proj - tau
  bool active = false;         ///< f > 0 and grad f^T tau > 0
};

/// gamma: Gamma's diagonal, of scalar double or T (an AD gain of a sensitivity analysis).
template <typename T, typename G>
ProjectedUpdate<T> Project(const ProjectionSet& set, const camera::Vec4<T>& theta, const camera::Vec4<T>& tau,
                           const Eigen::MatrixBase<G>& gamma, double sign = -1.0) {
  using std::exp;
  using std::log;
  constexpr double beta = ProjectionSet::kSharpness;
  ProjectedUpdate<T> p;
  p.rate = tau;
  p.correction.setZero();
  T g[ProjectionSet::kMaxFaces];
  T m = T(-std::numeric_limits<double>::infinity());
  const auto& A = set.A;
  for (int i = 0; i < set.faces; ++i) {
    g[i] = A(i, 0) * theta(0) + A(i, 1) * theta(1) + A(i, 2) * theta(2) + A(i, 3) * theta(3) - set.b(i);
    if (g[i] > m) m = g[i];
  }
  if (!(m > 0.0)) return p;  // inside P: f <= max g <= 0
  T w[ProjectionSet::kMaxFaces];
  bool used[ProjectionSet::kMaxFaces];
  T sum = T(0.0);
  for (int i = 0; i < set.faces; ++i) {
    used[i] = beta * (g[i] - m) > ProjectionSet::kNegligible;
    if (!used[i]) continue;
    w[i] = exp(beta * (g[i] - m));
    sum += w[i];
  }
  const T f = m + log(sum) / beta - std::log(static_cast<double>(set.faces)) / beta;
  if (!(f > 0.0)) return p;
  camera::Vec4<T> grad = camera::Vec4<T>::Zero();
  for (int i = 0; i < set.faces; ++i) {
    if (!used[i]) continue;
    const T wi = w[i] / sum;
    for (int j = 0; j < 4; ++j)
      if (A(i, j) != 0.0) grad(j) += wi * A(i, j);
  }
  const T along = grad.dot(tau);
  if (!(along > 0.0)) return p;
  camera::Vec4<T> gamma_grad;
  for (int j = 0; j < 4; ++j) gamma_grad(j) = gamma(j) * grad(j);
  const T scale = sign * along * f / grad.dot(gamma_grad);
  for (int j = 0; j < 4; ++j) p.correction(j) = scale * gamma_grad(j);
  p.rate = tau + p.correction;
  p.active = true;
  return p;
}

/// theta~^T Gamma^-1 c, the defect of a correction c = Proj - tau.
template <typename T, typename D>
T ProjectionDefect(const camera::Vec4<T>& correction, const Eigen::MatrixBase<D>& theta_hat, const camera::ThetaK& truth,
                   const camera::ThetaK& gamma) {
  T d = T(0.0);
  for (int i = 0; i < 4; ++i) d += (theta_hat(i) - truth(i)) * correction(i) / gamma(i);
  return d;
}

/// How far past f = 1 a stored theta_k^ may be before it counts as having left Omega1: the
/// integration's tolerance, 1e-3 eps beyond the boundary. Measured at rtol = atol = 1e-8: the
/// paper's run overshoots by 4e-6, the 1000 wedge runs of experiments/singularity/ by at most
/// 1.1e-4 (CVODE keeps each block's local error near rtol |theta_k^| ~ 5e-6 px/rad).
inline constexpr double kOmega1Tolerance = 1e-3;

/// The channels and figures a projected law adds to its own.
inline constexpr std::array<ChannelSpec, 2> kProjectionChannels{{
    {"set_f", 1, ""},             ///< f(theta_k^): <= 0 in Omega0, <= 1 in Omega1
    {"projection_active", 1, ""}, ///< 1 where the correction is on
}};
inline constexpr std::array<const char*, 7> kProjectionFigures{{
    "det_bound",                    ///< the guaranteed lower bound of |det J^| on the band (px^2)
    "min_det_over_bound",           ///< min_k |det J^| / det_bound
    "projection_active_time",       ///< s with the correction on (sample-and-hold over the samples)
    "max_set_f",                    ///< max_k f(theta_k^)
    "left_omega1",                  ///< 1 if f(theta_k^) > 1 + kOmega1Tolerance at any sample, else 0
    "initial_projection_distance",  ///< |theta_k^(0) given - projected| (px/rad); 0 if it was in the set
    "time_outside_band",            ///< s with |sin q2| < sigma, where the guarantee does not hold
}};

/// Arrays a and b joined.
template <typename T, size_t N, size_t M>
constexpr std::array<T, N + M> Concat(const std::array<T, N>& a, const std::array<T, M>& b) {
  std::array<T, N + M> out{};
  for (size_t i = 0; i < N; ++i) out[i] = a[i];
  for (size_t i = 0; i < M; ++i) out[N + i] = b[i];
  return out;
}
/// a, with b appended when P.
template <bool P, typename T, size_t N, size_t M> constexpr auto AppendIf(const std::array<T, N>& a, const std::array<T, M>& b) {
  if constexpr (P)
    return Concat(a, b);
  else
    return a;
}

/// What a projected law needs besides its gains: the set, the band, and the initial projection.
struct ProjectionSetup {
  ProjectionSet set;
  double sigma = 0.409;                ///< the band |sin q2| >= sigma of the guarantee
  double det_bound = 0.0;              ///< set.GuaranteedDetBound(sigma)
  double initial_distance = 0.0;       ///< how far the initial estimate was moved onto the set
};

/// kProjectionFigures from the samples: theta_k^ at `theta_at` in the states, det J^ and the two
/// projection channels at `det_channel`, `set_channel` (set_f, then projection_active).
inline void ProjectionFigures(const SampleLogView& log, const ProjectionSetup& p, int theta_at, int det_channel,
                              int set_channel, double* out) {
  const int last = log.last();
  double max_f = -std::numeric_limits<double>::infinity(), active = 0.0, outside = 0.0;
  for (int k = 0; k <= last; ++k) {
    max_f = std::max(max_f, p.set.F<double>(log.state<4>(k, theta_at)));
    if (k < last) {
      const double dt = log.time[k + 1] - log.time[k];
      if (log.channel<1>(k, set_channel + 1)(0) > 0.5) active += dt;
      if (std::fabs(std::sin(log.state<2>(k, 0)(1))) < p.sigma) outside += dt;
    }
  }
  out[0] = p.det_bound;
  out[1] = log.MinAbsRatio(det_channel, p.det_bound);
  out[2] = active;
  out[3] = max_f;
  out[4] = max_f > 1.0 + kOmega1Tolerance ? 1.0 : 0.0;
  out[5] = p.initial_distance;
  out[6] = outside;
}

}  // namespace atc::control
