#pragma once
/// @file
/// Layer 3 (control): desired task-space trajectories x_d(t) with their first two derivatives.
///
/// Every trajectory is a constant plus a finite sum of sinusoids per image axis,
///   x_d,i(t) = c_i + sum_j a_ij sin(w_ij t + phi_ij),
/// which covers the paper's circle (Section 5.3) and set-point (Section 5.4) and lets users
/// write others in the configuration. Fixed capacity: no allocation when evaluated.

#include <array>
#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Core>

#include "atc/model/two_link_arm.h"

namespace atc::control {

using model::Vec2;

/// One sinusoidal term a sin(w t + phi).
struct SineTerm {
  double amplitude = 0.0;  ///< px
  double omega = 0.0;      ///< rad/s
  double phase = 0.0;      ///< rad
};

/// x_d(t), x_d'(t), x_d''(t) at one time.
template <typename T> struct DesiredSample {
  Vec2<T> x;
  Vec2<T> xdot;
  Vec2<T> xddot;
};

class DesiredTrajectory {
 public:
  static constexpr int kMaxTerms = 8;
  static constexpr double kHalfPi = 1.57079632679489661923;

  DesiredTrajectory() : offset_(Eigen::Vector2d::Zero()) {}

  /// The constant point p: x_d(t) = p (Section 5.4 uses p = [540, 200] px).
  static DesiredTrajectory SetPoint(const Eigen::Vector2d& p) {
    DesiredTrajectory d;
    d.offset_ = p;
    return d;
  }

  /// The ellipse x_d = [c1 + r1 cos(w t), c2 + r2 sin(w t)]
  /// (Section 5.3 uses c = [420, 200] px, r = [120, 150] px, w = 4 rad/s).
  static DesiredTrajectory Circle(const Eigen::Vector2d& center, const Eigen::Vector2d& radius,
                                  double omega) {
    DesiredTrajectory d;
    d.offset_ = center;
    d.AddTerm(0, {radius(0), omega, kHalfPi});  // cos(w t) = sin(w t + pi/2)
    d.AddTerm(1, {radius(1), omega, 0.0});
    return d;
  }

  /// Appends a term to axis 0 (u) or 1 (v). Throws std::invalid_argument past kMaxTerms.
  void AddTerm(int axis, const SineTerm& term) {
    if (axis < 0 || axis > 1) throw std::invalid_argument("trajectory axis must be 0 or 1");
    if (count_[axis] >= kMaxTerms)
      throw std::invalid_argument("at most " + std::to_string(kMaxTerms) +
                                  " sinusoidal terms per axis");
    terms_[axis][count_[axis]++] = term;
  }
  void set_offset(const Eigen::Vector2d& c) { offset_ = c; }

  const Eigen::Vector2d& offset() const { return offset_; }
  int term_count(int axis) const { return count_[axis]; }
  const SineTerm& term(int axis, int j) const { return terms_[axis][j]; }

  /// Evaluates x_d, x_d', x_d'' at time t (any scalar type, so t can be differentiated).
  template <typename T> DesiredSample<T> Evaluate(const T& t) const {
    using std::cos;
    using std::sin;
    DesiredSample<T> out;
    for (int i = 0; i < 2; ++i) {
      T x = T(offset_(i)), v = T(0.0), a = T(0.0);
      for (int j = 0; j < count_[i]; ++j) {
        const SineTerm& k = terms_[i][j];
        const T arg = k.omega * t + k.phase;
        const T sn = sin(arg), cs = cos(arg);
        x += k.amplitude * sn;
        v += k.amplitude * k.omega * cs;
        a -= k.amplitude * k.omega * k.omega * sn;
      }
      out.x(i) = x;
      out.xdot(i) = v;
      out.xddot(i) = a;
    }
    return out;
  }

 private:
  Eigen::Vector2d offset_;
  std::array<int, 2> count_{0, 0};
  std::array<std::array<SineTerm, kMaxTerms>, 2> terms_{};
};

}  // namespace atc::control
