#pragma once
/// @file
/// Layer 4 (closed loop): the plant, the sensor, a control law and the desired trajectory as ONE
/// ODE
///   z' = f(t, z),   z = [q (2), q' (2), the law's own states (Law::kStates)]
/// with
///   q''  = M(q)^-1 (tau - C(q, q') q' - G(q))       (1), tau from the law
///   own' = the law's rates
/// The layout is computed at compile time from the law's declared blocks (control/declarations.h):
/// nothing outside the law indexes into its states by hand. The camera's x = x(q) is a function
/// of the state, so the sensor has no state of its own. Fixed-size types throughout: evaluating f
/// never allocates.

#include <array>

#include <Eigen/Core>
#include <unsupported/Eigen/AutoDiff>

#include "atc/camera/fixed_camera.h"
#include "atc/control/declarations.h"
#include "atc/control/trajectory.h"
#include "atc/model/two_link_arm.h"

namespace atc::closed_loop {

using model::Vec2;

/// The plant's blocks, which come first in every loop's state.
inline constexpr std::array<control::BlockSpec, 2> kPlantBlocks{{
    {"q", 2, "rad", 1.0},
    {"qdot", 2, "rad/s", 10.0},
}};
inline constexpr int kPlantStates = control::TotalSize(kPlantBlocks);
inline constexpr int kQ = control::OffsetOf(kPlantBlocks, "q");        ///< offset of q in every loop's state
inline constexpr int kQdot = control::OffsetOf(kPlantBlocks, "qdot");  ///< offset of q' in every loop's state
static_assert(kPlantStates == 4 && control::SizeOf(kPlantBlocks, "q") == 2 && control::SizeOf(kPlantBlocks, "qdot") == 2,
              "the plant's state is q (2), q' (2)");

/// The channels every loop logs, first and in this order; a law's own channels follow.
inline constexpr std::array<control::ChannelSpec, 7> kLoopChannels{{
    {"x", 2, "px"},            ///< the camera's image position x(q)
    {"x_d", 2, "px"},          ///< desired image position
    {"xdot", 2, "px/s"},       ///< the true image velocity J(q, theta_k) q'
    {"x_d_dot", 2, "px/s"},    ///< desired image velocity
    {"tau", 2, "N m"},         ///< the applied torque
    {"V", 1, ""},              ///< the law's Lyapunov function, with the true parameters
    {"V_rate_claimed", 1, ""}, ///< the certificate's claimed V' = dissipation + defect (not V' itself)
}};
/// Offsets of the loop's channels in a sample's channel vector, from kLoopChannels.
namespace channel {
inline constexpr int kX = control::OffsetOf(kLoopChannels, "x"), kXd = control::OffsetOf(kLoopChannels, "x_d"),
                     kXdot = control::OffsetOf(kLoopChannels, "xdot"), kXdDot = control::OffsetOf(kLoopChannels, "x_d_dot"),
                     kTau = control::OffsetOf(kLoopChannels, "tau"), kV = control::OffsetOf(kLoopChannels, "V"),
                     kVRateClaimed = control::OffsetOf(kLoopChannels, "V_rate_claimed");
inline constexpr int kLoopSize = control::TotalSize(kLoopChannels);
static_assert(control::SizeOf(kLoopChannels, "x") == 2 && control::SizeOf(kLoopChannels, "x_d") == 2 &&
                  control::SizeOf(kLoopChannels, "xdot") == 2 && control::SizeOf(kLoopChannels, "x_d_dot") == 2 &&
                  control::SizeOf(kLoopChannels, "tau") == 2 && control::SizeOf(kLoopChannels, "V") == 1 &&
                  control::SizeOf(kLoopChannels, "V_rate_claimed") == 1,
              "the loop's channels have the sizes their writers assume");
}  // namespace channel

/// The whole closed loop of `Law` (control/declarations.h) with the two-link arm and the ideal
/// fixed camera (continuous, exact x; x' = J(q, theta_k) q' for laws that need it). Holds only
/// constants; evaluation is const and reentrant.
template <class Law, class Plant = model::TwoLinkArm, class Sensor = camera::FixedCamera> class ClosedLoop {
 public:
  static constexpr int kOwn = Law::kStates;
  static constexpr int kSize = kPlantStates + kOwn;
  /// Every state is integrated (EffectsLoop adds held inputs after them).
  static constexpr int kIntegrated = kSize;
  static constexpr int kChannels = channel::kLoopSize + control::TotalSize(Law::kChannels);
  static_assert(control::TotalSize(Law::kBlocks) == Law::kStates, "a law's blocks must cover its states");
  template <typename T> using State = Eigen::Matrix<T, kSize, 1>;
  template <typename T> using Terms = typename Law::template Terms<T>;

  ClosedLoop(const Plant& arm, const Sensor& cam, const Law& law, const control::DesiredTrajectory& traj)
      : arm_(arm), camera_(cam), law_(law), trajectory_(traj) {}

  const Plant& arm() const { return arm_; }
  const Sensor& camera() const { return camera_; }
  const Law& law() const { return law_; }
  const control::DesiredTrajectory& trajectory() const { return trajectory_; }

  /// What the sensor delivers at state z (the joint encoders and the ideal camera).
  template <typename T, typename Derived>
  control::Measurement<T> Measure(const Eigen::MatrixBase<Derived>& z) const {
    control::Measurement<T> m;
    const Vec2<T> q = z.template segment<2>(kQ);
    m.trig = model::JointTrig<T>::From(q);  // once for everything below
    m.qd = z.template segment<2>(kQdot);
    m.x = camera_.Position(m.trig);
    if constexpr (Law::kNeedsImageVelocity) m.xdot = camera::ImageJacobian(m.trig, camera_.theta_k()) * m.qd;
    return m;
  }

  /// The law's terms at (t, z).
  template <typename T, typename Derived> Terms<T> CalcControl(const T& t, const Eigen::MatrixBase<Derived>& z) const {
    return law_.Calc(Measure<T>(z), z.template segment<kOwn>(kPlantStates), trajectory_.template Evaluate<T>(t));
  }

  /// z' = f(t, z), writing into zdot. Returns the terms it used.
  template <typename T, typename Derived, typename DerivedOut>
  Terms<T> CalcDerivatives(const T& t, const Eigen::MatrixBase<Derived>& z, Eigen::MatrixBase<DerivedOut>& zdot) const {
    const Terms<T> c = CalcControl(t, z);
    const Vec2<T> qd = z.template segment<2>(kQdot);
    zdot.template segment<2>(kQ) = qd;
    zdot.template segment<2>(kQdot) = arm_.Acceleration(c.trig, qd, c.tau);  // (1)
    zdot.template segment<kOwn>(kPlantStates) = c.rates;
    return c;
  }

  /// ∂f/∂z at (t, z), kSize x kSize, by forward automatic differentiation with fixed-size
  /// derivative vectors (no heap allocation).
  Eigen::Matrix<double, kSize, kSize> Jacobian(double t, const State<double>& z) const {
    using AD = Eigen::AutoDiffScalar<Eigen::Matrix<double, kSize, 1>>;
    State<AD> za, fa;
    for (int i = 0; i < kSize; ++i) za(i) = AD(z(i), kSize, i);
    CalcDerivatives(AD(t), za, fa);
    Eigen::Matrix<double, kSize, kSize> J;
    for (int i = 0; i < kSize; ++i) J.row(i) = fa(i).derivatives().transpose();
    return J;
  }

  /// The initial state: q(0), q'(0), and the law's own initial states from the estimates.
  State<double> InitialState(const Eigen::Vector2d& q0, const Eigen::Vector2d& qd0,
                             const control::InitialEstimates& estimates) const {
    State<double> z;
    z.template segment<2>(kQ) = q0;
    z.template segment<2>(kQdot) = qd0;
    z.template segment<kOwn>(kPlantStates) = law_.InitialState(camera_.template Position<double>(q0), estimates);
    return z;
  }

  // ---- The certificate (the analyst's: true parameters) ------------------------------------

  /// V at (t, z) from the terms c there, so that a caller that has them does not compute them twice.
  template <typename T, typename Derived> T LyapunovValue(const Terms<T>& c, const Eigen::MatrixBase<Derived>& z) const {
    const control::Truth<T> truth{model::InertiaMatrix(c.trig, arm_.theta_d()), arm_.theta_d(), camera_.theta_k()};
    return law_.V(c, z.template segment<kOwn>(kPlantStates), truth);
  }
  /// V(t, z); any scalar type (AutoDiff gives its gradient).
  template <typename T, typename Derived> T LyapunovValue(const T& t, const Eigen::MatrixBase<Derived>& z) const {
    return LyapunovValue(CalcControl(t, z), z);
  }
  /// The certificate's defect term at (t, z) from the terms there (it may need the truth).
  template <typename T, typename Derived> T Defect(const Terms<T>& c, const Eigen::MatrixBase<Derived>& z) const {
    const control::Truth<T> truth{model::InertiaMatrix(c.trig, arm_.theta_d()), arm_.theta_d(), camera_.theta_k()};
    return law_.Defect(c, z.template segment<kOwn>(kPlantStates), truth);
  }
  /// The certificate's claimed V' = dissipation + defect.
  template <typename T, typename Derived> T ClaimedRate(const Terms<T>& c, const Eigen::MatrixBase<Derived>& z) const {
    return law_.Dissipation(c) + Defect(c, z);
  }

 private:
  Plant arm_;
  Sensor camera_;
  Law law_;
  control::DesiredTrajectory trajectory_;
};

}  // namespace atc::closed_loop
