#pragma once
/// @file
/// Layer 4 (closed loop): the plant, camera, controller and desired trajectory as ONE ODE
///   z' = f(t, z),   z = [q (2), q' (2), x^ (2), theta_d^ (5), theta_k^ (4)]  (15 states)
/// with
///   q''        = M(q)^-1 (tau - C(q, q') q' - G(q))                      (1), tau from (11)
///   x^'        = J^ q' + lambda x~                                       (14)
///   theta_d^'  = -Gamma_d Y_r^T s                                        (12)
///   theta_k^'  =  Gamma_k Y_k^T x~                                       (13)
/// The camera's x = x(q) is a function of the state, so x~ needs no state of its own.
/// Fixed-size types throughout: evaluating f never allocates.

#include <Eigen/Core>
#include <unsupported/Eigen/AutoDiff>

#include "atc/camera/fixed_camera.h"
#include "atc/control/adaptive_controller.h"
#include "atc/control/trajectory.h"
#include "atc/model/two_link_arm.h"

namespace atc::closed_loop {

using model::Vec2;

/// Offsets of each block in z. Blocks are contiguous and in this order.
struct StateLayout {
  static constexpr int kQ = 0;
  static constexpr int kQdot = 2;
  static constexpr int kXHat = 4;
  static constexpr int kThetaDHat = 6;
  static constexpr int kThetaKHat = 11;
  static constexpr int kSize = 15;
  static constexpr int kBlocks = 5;
  /// Start and length of block b (0 = q, 1 = q', 2 = x^, 3 = theta_d^, 4 = theta_k^).
  static constexpr int kBlockStart[kBlocks] = {kQ, kQdot, kXHat, kThetaDHat, kThetaKHat};
  static constexpr int kBlockSize[kBlocks] = {2, 2, 2, 5, 4};
};

template <typename T> using State = Eigen::Matrix<T, StateLayout::kSize, 1>;

/// Named views of a state vector (copies; cheap at these sizes).
template <typename T> struct StateParts {
  Vec2<T> q, qd, x_hat;
  model::Vec5<T> theta_d_hat;
  camera::Vec4<T> theta_k_hat;

  template <typename Derived> static StateParts From(const Eigen::MatrixBase<Derived>& z) {
    StateParts p;
    p.q = z.template segment<2>(StateLayout::kQ);
    p.qd = z.template segment<2>(StateLayout::kQdot);
    p.x_hat = z.template segment<2>(StateLayout::kXHat);
    p.theta_d_hat = z.template segment<5>(StateLayout::kThetaDHat);
    p.theta_k_hat = z.template segment<4>(StateLayout::kThetaKHat);
    return p;
  }
};

/// The whole closed loop of the paper. Holds only constants; evaluation is const and reentrant.
class ClosedLoop {
 public:
  ClosedLoop(const model::TwoLinkArm& arm, const camera::FixedCamera& cam,
             const control::AdaptiveController& ctrl, const control::DesiredTrajectory& traj)
      : arm_(arm), camera_(cam), controller_(ctrl), trajectory_(traj) {}

  const model::TwoLinkArm& arm() const { return arm_; }
  const camera::FixedCamera& camera() const { return camera_; }
  const control::AdaptiveController& controller() const { return controller_; }
  const control::DesiredTrajectory& trajectory() const { return trajectory_; }

  /// The control law's terms at (t, z).
  template <typename T, typename Derived>
  control::ControlTerms<T> CalcControl(const T& t, const Eigen::MatrixBase<Derived>& z) const {
    const StateParts<T> p = StateParts<T>::From(z);
    const model::JointTrig<T> tr = model::JointTrig<T>::From(p.q);  // once for everything below
    return controller_.Calc(tr, p.qd, camera_.Position(tr), p.x_hat, p.theta_d_hat, p.theta_k_hat,
                            trajectory_.template Evaluate<T>(t));
  }

  /// z' = f(t, z), writing into zdot. Returns the control terms it used.
  template <typename T, typename Derived, typename DerivedOut>
  control::ControlTerms<T> CalcDerivatives(const T& t, const Eigen::MatrixBase<Derived>& z,
                                           Eigen::MatrixBase<DerivedOut>& zdot) const {
    const control::ControlTerms<T> c = CalcControl(t, z);
    const Vec2<T> qd = z.template segment<2>(StateLayout::kQdot);
    zdot.template segment<2>(StateLayout::kQ) = qd;
    zdot.template segment<2>(StateLayout::kQdot) = arm_.Acceleration(c.trig, qd, c.tau);  // (1)
    zdot.template segment<2>(StateLayout::kXHat) = c.x_hat_dot;                      // (14)
    zdot.template segment<5>(StateLayout::kThetaDHat) = c.theta_d_hat_dot;           // (12)
    zdot.template segment<4>(StateLayout::kThetaKHat) = c.theta_k_hat_dot;           // (13)
    return c;
  }

  /// ∂f/∂z at (t, z), 15x15, by forward automatic differentiation with fixed-size derivative
  /// vectors (no heap allocation).
  Eigen::Matrix<double, StateLayout::kSize, StateLayout::kSize> Jacobian(double t, const State<double>& z) const {
    using AD = Eigen::AutoDiffScalar<Eigen::Matrix<double, StateLayout::kSize, 1>>;
    State<AD> za, fa;
    for (int i = 0; i < StateLayout::kSize; ++i) za(i) = AD(z(i), StateLayout::kSize, i);
    CalcDerivatives(AD(t), za, fa);
    Eigen::Matrix<double, StateLayout::kSize, StateLayout::kSize> J;
    for (int i = 0; i < StateLayout::kSize; ++i) J.row(i) = fa(i).derivatives().transpose();
    return J;
  }

  /// Convenience: f(t, z) as a value.
  template <typename T> State<T> Derivatives(const T& t, const State<T>& z) const {
    State<T> zdot;
    CalcDerivatives(t, z, zdot);
    return zdot;
  }

  /// The paper's initial state: q(0), q'(0), x^(0) = x(q(0)) - x~(0), and the estimates.
  State<double> InitialState(const Eigen::Vector2d& q0, const Eigen::Vector2d& qd0,
                             const Eigen::Vector2d& x_tilde0,
                             const Eigen::Matrix<double, 5, 1>& theta_d_hat0,
                             const Eigen::Vector4d& theta_k_hat0) const {
    State<double> z;
    z.segment<2>(StateLayout::kQ) = q0;
    z.segment<2>(StateLayout::kQdot) = qd0;
    z.segment<2>(StateLayout::kXHat) = camera_.Position<double>(q0) - x_tilde0;
    z.segment<5>(StateLayout::kThetaDHat) = theta_d_hat0;
    z.segment<4>(StateLayout::kThetaKHat) = theta_k_hat0;
    return z;
  }

 private:
  model::TwoLinkArm arm_;
  camera::FixedCamera camera_;
  control::AdaptiveController controller_;
  control::DesiredTrajectory trajectory_;
};

}  // namespace atc::closed_loop
