#pragma once
/// @file
/// Layer 3 (control): what a control law declares about itself, so that everything above the
/// closed loop (simulation, recording, verification, files, sweeps, Python) reads these
/// declarations instead of naming one law's quantities (Drake's LeafSystem idea: a part declares
/// its state and outputs, the diagram computes the layout).
///
/// A law `L` is a class with
///   static constexpr const char* kType;                 the `controller.type` it is registered as
///   static constexpr int kStates;                       its own states (after the plant's q, q')
///   static constexpr std::array<BlockSpec, B> kBlocks;  their blocks, in order, sizes summing to kStates
///   static constexpr std::array<ChannelSpec, C> kChannels;  its logged quantities beyond the loop's own
///   static constexpr std::array<StopSpec, S> kStops;    its stop conditions (root functions)
///   static constexpr std::array<const char*, F> kFigures;   its per-run figures of merit
///   static constexpr bool kNeedsImageVelocity;          whether the sensor must supply x'
///   template <T> using Terms = ...;  everything the law computes at one instant, with at least
///       trig, x, desired, tau (2) and rates (kStates): the law's state derivative
///   Calc(Measurement<T>, own state, DesiredSample<T>) -> Terms<T>
/// and the Lyapunov certificate (checked by lyapunov/lyapunov.h and the verifier):
///   V(Terms, own state, Truth) ; Dissipation(Terms) ; Defect(Terms) ; MarginNorm2(Terms) ;
///   MarginCoefficient() ; SatisfiesGainCondition() ; kGainCondition (its text) ;
///   PowerVelocity(Terms): the velocity v with 1/2 v^T M v in V (s, or q'), so that a torque
///       tau_applied != tau and a friction torque tau_f add exactly v^T (tau_applied - tau - tau_f)
///       to V' (closed_loop/effects.h)
/// such that, at every state,  ∂V/∂t + ∂V/∂z · f(t, z) = Dissipation + Defect.
/// What it declares to be registered (its mutations, gain keys, observer, summary) is in
/// control/registration.h. Offsets into its blocks and channels are computed from the declared
/// arrays (OffsetOf below), never written by hand.

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include <Eigen/Core>

#include "atc/camera/fixed_camera.h"
#include "atc/control/trajectory.h"
#include "atc/model/two_link_arm.h"

namespace atc::control {

/// One block of a law's state: name (the dataset name in files), size, unit, and the magnitude
/// that scales its absolute tolerance (solver.atol per block) and the verifier's noise bound.
struct BlockSpec {
  const char* name;
  int size;
  const char* unit;
  double scale;
};

/// One logged quantity per sample: name, components (1: a scalar), unit.
struct ChannelSpec {
  const char* name;
  int size;
  const char* unit;
};

/// One stop condition: the status a run that meets it ends with, and the message. Its root
/// function decreases through zero when the condition is met.
struct StopSpec {
  const char* status;
  const char* message;
};

/// The signals a sensor delivers to a law at one instant. x' is filled only for laws that
/// declare kNeedsImageVelocity; q and q' come from the joint encoders.
template <typename T> struct Measurement {
  model::JointTrig<T> trig;  ///< sin/cos of the measured joint angles
  model::Vec2<T> qd;         ///< q'
  model::Vec2<T> x;          ///< image position (px)
  model::Vec2<T> xdot;       ///< image velocity (px/s), for laws that need it
  /// camera.innovation = delay_matched (closed_loop/effects.h): x^ at the capture time of the
  /// held frame, which an observer's innovation uses in place of x^(t). Unset in the ideal loop.
  bool has_x_hat_at_capture = false;
  model::Vec2<T> x_hat_at_capture;
};

/// The true parameters, for the analyst's Lyapunov function (never for the law): M(q) with the
/// true theta_d at the current q, theta_d and theta_k.
template <typename T> struct Truth {
  model::Mat2<T> M;
  const model::ThetaD& theta_d;
  const Eigen::Matrix<double, 4, 1>& theta_k;
};

/// The initial estimates every law is started from (a law that does not estimate one ignores
/// it): so that two sweeps with the same seed draw the same estimates for every law.
/// S: double, or an AD scalar (the initial estimates are parameters of a sensitivity analysis,
/// sensitivity/loop_sensitivity.h: they set z(0), so s(0) = dz(0)/dp is not zero for them).
template <typename S = double> struct InitialEstimatesT {
  Eigen::Matrix<S, 2, 1> x_tilde = Eigen::Matrix<S, 2, 1>::Zero();  ///< x~(0) = x(0) - x^(0), for laws with an observer
  model::Vec5<S> theta_d_hat = model::Vec5<S>::Zero();
  camera::Vec4<S> theta_k_hat = camera::Vec4<S>::Zero();
};
using InitialEstimates = InitialEstimatesT<>;

/// Inverse of a 2x2 matrix in closed form (AutoDiff friendly, no pivoting needed at this size).
template <typename T> model::Mat2<T> Inverse2(const model::Mat2<T>& A, const T& det) {
  model::Mat2<T> inv;
  inv(0, 0) = A(1, 1) / det;
  inv(0, 1) = -A(0, 1) / det;
  inv(1, 0) = -A(1, 0) / det;
  inv(1, 1) = A(0, 0) / det;
  return inv;
}

/// Sum of the sizes of an array of specs.
template <typename Spec, size_t N> constexpr int TotalSize(const std::array<Spec, N>& specs) {
  int n = 0;
  for (const Spec& s : specs) n += s.size;
  return n;
}

/// Whether two names are equal (constexpr, for the layouts computed at compile time).
constexpr bool SameName(const char* a, const char* b) {
  if (a == nullptr || b == nullptr) return a == b;
  for (; *a != '\0' && *a == *b; ++a, ++b) {
  }
  return *a == *b;
}
/// The offset of the spec named `name` in an array of specs (the sum of the sizes before it), -1
/// if there is none: a layout derived from its declaration (static_assert what is used).
template <typename Spec, size_t N> constexpr int OffsetOf(const std::array<Spec, N>& specs, const char* name) {
  int at = 0;
  for (const Spec& s : specs) {
    if (SameName(s.name, name)) return at;
    at += s.size;
  }
  return -1;
}
/// The size of the spec named `name`, -1 if there is none.
template <typename Spec, size_t N> constexpr int SizeOf(const std::array<Spec, N>& specs, const char* name) {
  for (const Spec& s : specs)
    if (SameName(s.name, name)) return s.size;
  return -1;
}

}  // namespace atc::control

namespace atc::control {

/// A read-only view of a run's stored samples: states (N x state_size) and channels
/// (N x channel_size), row-major, of which the first `reached` are the run's.
struct SampleLogView {
  const double* time = nullptr;
  const double* states = nullptr;
  int state_size = 0;
  const double* channels = nullptr;
  int channel_size = 0;
  int reached = 0;

  /// The last sample reached (0 when none was).
  int last() const { return reached > 0 ? reached - 1 : 0; }
  /// Components [offset, offset + n) of the state at sample k.
  template <int n> Eigen::Map<const Eigen::Matrix<double, n, 1>> state(int k, int offset) const {
    return Eigen::Map<const Eigen::Matrix<double, n, 1>>(states + static_cast<size_t>(k) * state_size + offset);
  }
  /// min_k |channel at offset| / scale over the samples reached (a one-component channel).
  double MinAbsRatio(int offset, double scale) const {
    double m = std::numeric_limits<double>::infinity();
    for (int k = 0; k <= last(); ++k) m = std::min(m, std::fabs(channels[static_cast<size_t>(k) * channel_size + offset]) / scale);
    return m;
  }
  /// Components [offset, offset + n) of the channels at sample k.
  template <int n> Eigen::Map<const Eigen::Matrix<double, n, 1>> channel(int k, int offset) const {
    return Eigen::Map<const Eigen::Matrix<double, n, 1>>(channels + static_cast<size_t>(k) * channel_size + offset);
  }
};

/// |estimate - truth| / |truth|: a relative parameter error.
template <typename A, typename B> double RelativeError(const A& estimate, const B& truth) {
  return (estimate - truth).norm() / truth.norm();
}

/// The constants a law's figures of merit are measured against.
struct FigureContext {
  const model::ThetaD& theta_d;  ///< true
  const camera::ThetaK& theta_k;              ///< true
  double det0;                                 ///< |det J(q(0), theta_k)|
  int own_state_offset;                        ///< where the law's states start in z
  int own_channel_offset;                      ///< where the law's channels start
  int x_d_channel, x_d_dot_channel, x_channel; ///< offsets of the loop's channels
};

}  // namespace atc::control
