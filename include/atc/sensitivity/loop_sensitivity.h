#pragma once
/// @file
/// Layer 5 (sensitivity, beside lyapunov): forward sensitivities of a closed loop with respect
/// to parameters p = (p_1 .. p_np) of its law (gains), its initial estimates, and the true
/// plant and camera (model error). With z = [integrated states; held inputs h] and
/// f(t, z, p) the loop's right-hand side (closed_loop.h, effects.h), s_i = dz/dp_i obeys
///   s_i' = (df/dz) s_i + (df/dh) s_h,i + df/dp_i,    s_i(0) = dz(0)/dp_i             (S)
/// between events, s_h (the held inputs' sensitivities) constant there. One forward AD pass of
/// f gives every column at once: the state's AD scalars carry the z-seeds s_i and s_h,i, the
/// parameters' AD scalars (the law's gains Gains<Scalar>, the plant's ArmParametersT<Scalar>, the
/// camera's CameraParametersT<Scalar>, the initial estimates) the unit directions e_i. The loop
/// evaluated is the production template code itself (ClosedLoop / EffectsLoop instantiated with
/// AD parameters), so (S) differentiates exactly the f that atc integrates.
///
/// Costs (the pinned names; x = x(q) the true image position, tau the applied torque):
///   tracking_ise   int_{cost_from}^T |x - x_d|^2 dt                                (px^2 s)
///   final_error    |x(T) - x_d(T)|, gradient e^T (dx/dz s(T) + dx/dp) / |e|          (px)
///   effort         int_0^T |tau|^2 dt                                              (N^2 m^2 s)
///   torque_excess  int_0^T sum_j max(0, |tau_cmd,j| - tau_max,j)^2 dt                (N^2 m^2 s)
///                  (tau_cmd: the torque before the limit, the held one with a hold)
///   det_margin     int_0^T max(0, d0 - |det J^| / |det J(q(0))|)^2 dt                (s)
///                  (J^ = J(q, theta_k^) of the law's estimate; J(q, theta_k) for a law
///                  without one; J(q(0)) with the true theta_k)
/// The integrals are quadratures Q' = q(t, z, p), whose sensitivities obey
///   (dQ/dp_i)' = (dq/dz) s_i + (dq/dh) s_h,i + dq/dp_i                                 (QS)
/// from one AD pass of q.
///
/// Events (experiment/sensitivity.h drives them) use CaptureSensitivity (x(q) and x^ with their
/// sensitivities, for a frame: s_x_held = (dx/dz) s + dx/dp at the capture) and
/// CommandedTorqueSensitivity (the law's tau: dtau/dz s + dtau/dh s_h + dtau/dp, for a tick).
///
/// No heap allocation in any evaluation: the AD derivatives are Eigen vectors of dynamic size
/// with the fixed maximum kMaxParameters (stored inline).

#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include <Eigen/Core>
#include <unsupported/Eigen/AutoDiff>

#include "atc/camera/fixed_camera.h"
#include "atc/closed_loop/closed_loop.h"
#include "atc/closed_loop/effects.h"
#include "atc/control/declarations.h"
#include "atc/sensitivity/declarations.h"
#include "atc/model/two_link_arm.h"

namespace atc::sensitivity {

/// The AD scalar of a sensitivity analysis: value and up to kMaxParameters derivatives, inline.
using Derivatives = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxParameters, 1>;
using Scalar = Eigen::AutoDiffScalar<Derivatives>;

namespace internal {

inline double ValueOf(double x) { return x; }
template <class D> double ValueOf(const Eigen::AutoDiffScalar<D>& x) { return x.value(); }

/// x with value v and derivatives d (np numbers, stride apart), width wide (np <= width: the
/// directions past np are zero).
template <class S> void Seed(S& x, double v, int np, const double* d, int stride, int width) {
  x.value() = v;
  x.derivatives().resize(width);
  for (int i = 0; i < np; ++i) x.derivatives()(i) = d[static_cast<size_t>(i) * stride];
  for (int i = np; i < width; ++i) x.derivatives()(i) = 0.0;
}
/// v as a parameter of an analysis of np parameters: derivative zero, np wide. Every parameter
/// scalar is np wide (seeded or not): Eigen's AutoDiffScalar with dynamic-size derivatives
/// resizes an empty plain operand to the other's size, but not an expression of empty ones,
/// which would then lose or misread derivatives.
template <class S = Scalar> S Lift(double v, int np) {
  return S(v, S::DerType::Zero(np));
}
/// x with derivative e_i (width wide), its value kept.
template <class S> void SeedDirection(S& x, int width, int i) {
  x.derivatives() = S::DerType::Zero(width);
  x.derivatives()(i) = 1.0;
}
/// The derivatives of x, np of them (zero if x is a constant).
template <class S> double DerivativeOf(const S& x, int i) {
  return x.derivatives().size() > i ? x.derivatives()(i) : 0.0;
}
template <class S> bool FiniteDerivatives(const S& x) {
  if (!std::isfinite(x.value())) return false;
  for (int i = 0; i < x.derivatives().size(); ++i)
    if (!std::isfinite(x.derivatives()(i))) return false;
  return true;
}

}  // namespace internal

/// The sensitivity model of the compile-time loop of Law: the ideal loop (kEffects = false) or
/// the loop with effects. Law must declare Rebound<S>, Rebind(gains, theta_k) and a Gains type
/// with ForEachScalar (control/yih_wu_2020.h shows them). D: the AD derivatives' type, of a
/// fixed size W >= the number of parameters (the directions past them zero), or dynamic of at
/// most kMaxParameters. The per-law factories take W = 4 or 8 when it serves and the dynamic one
/// above: measured (bench/sensitivity_bench.cc), a pass of width 4 costs 3.3 f fixed and 15 f
/// dynamic, of 13 parameters 15 f fixed and 19 f dynamic.
template <class Law, bool kEffects, class D = Derivatives> class LoopSensitivityOf final : public LoopSensitivity {
 public:
  using Scalar = Eigen::AutoDiffScalar<D>;
  using LoopD = std::conditional_t<kEffects, closed_loop::EffectsLoop<Law>, closed_loop::ClosedLoop<Law>>;
  using LawS = typename Law::template Rebound<Scalar>;
  using ArmS = model::TwoLinkArmT<Scalar>;
  using CameraS = camera::FixedCameraT<Scalar>;
  using IdealS = closed_loop::ClosedLoop<LawS, ArmS, CameraS>;
  using LoopS = std::conditional_t<kEffects, closed_loop::EffectsLoop<LawS, ArmS, CameraS>, IdealS>;
  static constexpr int kSize = LoopD::kSize;
  static constexpr int kIntegrated = LoopD::kIntegrated;
  static constexpr int kHeld = kSize - kIntegrated;
  static constexpr int kOwn = Law::kStates;

  /// loop: the run's compile-time loop (experiment::MakeLoop, and the effects' settings).
  LoopSensitivityOf(const LoopD& loop, const SensitivitySetup& setup)
      : loop_d_(loop), loop_s_(MakeLoopS(loop, setup, &det0_, &estimates_s_, &x0_s_)), setup_(setup) {
    np_ = static_cast<int>(setup.parameters.size());
    if (D::SizeAtCompileTime != Eigen::Dynamic && D::SizeAtCompileTime < np_)
      throw std::invalid_argument("LoopSensitivityOf: fixed-size derivatives narrower than the parameters");
    width_ = Width(np_);
    n_ = kSize;
    nint_ = kIntegrated;
    costs_ = setup.costs;
    for (Cost c : setup.costs.costs)
      if (IsQuadrature(c)) quadratures_.push_back(c);
    for (Cost c : quadratures_) {
      if (c == Cost::kEffort || c == Cost::kTorqueExcess) needs_law_ = true;
    }
    // Where the law keeps x^ and theta_k^ (for captures and det J^), from its declared blocks.
    int at = closed_loop::kPlantStates;
    for (const control::BlockSpec& b : Law::kBlocks) {
      if (std::string(b.name) == "x_hat" && b.size == 2) x_hat_at_ = at;
      if (std::string(b.name) == "theta_k_hat" && b.size == camera::kKinematicParameters) theta_k_hat_at_ = at;
      at += b.size;
    }
  }

  void InitialSensitivities(double* s0) const override {
    std::fill(s0, s0 + static_cast<size_t>(np_) * kSize, 0.0);
    const Eigen::Matrix<Scalar, kOwn, 1> own = loop_s_.law().InitialState(x0_s_, estimates_s_);
    for (int i = 0; i < np_; ++i)
      for (int k = 0; k < kOwn; ++k) s0[static_cast<size_t>(i) * kSize + closed_loop::kPlantStates + k] = internal::DerivativeOf(own(k), i);
  }

  bool CalcSensitivityRhs(double t, const double* z, const double* const* s, const double* s_held,
                          double* const* sdot) const override {
    State za;
    SeedState(z, s, s_held, &za);
    State fa;
    loop_s_.CalcDerivatives(Scalar(t), za, fa);
    bool finite = true;
    for (int k = 0; k < kIntegrated; ++k) {
      finite = finite && internal::FiniteDerivatives(fa(k));
      for (int i = 0; i < np_; ++i) sdot[i][k] = internal::DerivativeOf(fa(k), i);
    }
    if (setup_.testing_flip_parameter_derivative) FlipParameterPart(t, z, sdot);
    return finite;
  }

  bool CalcCostRates(double t, const double* z, double* q) const override {
    Eigen::Map<const typename LoopD::template State<double>> zm(z);
    CostRates<double>(loop_d_, det0_.value(), t, zm, q);
    for (int j = 0; j < quadrature_count(); ++j)
      if (!std::isfinite(q[j])) return false;
    return true;
  }

  bool CalcCostRateSensitivities(double t, const double* z, const double* const* s, const double* s_held,
                                 double* const* qs) const override {
    State za;
    SeedState(z, s, s_held, &za);
    Scalar q[kCostNames.size()];
    CostRates<Scalar>(loop_s_, det0_, Scalar(t), za, q);
    bool finite = true;
    for (int j = 0; j < quadrature_count(); ++j) {
      finite = finite && internal::FiniteDerivatives(q[j]);
      for (int i = 0; i < np_; ++i) qs[i][j] = internal::DerivativeOf(q[j], i);
    }
    return finite;
  }

  double CalcFinalError(double t, const double* z, const double* S, double* gradient) const override {
    State za;
    SeedFull(z, S, &za);
    const model::JointTrig<Scalar> tr = model::JointTrig<Scalar>::From(model::Vec2<Scalar>(za.template segment<2>(closed_loop::kQ)));
    const model::Vec2<Scalar> e = loop_s_.camera().Position(tr) - loop_s_.trajectory().template Evaluate<Scalar>(Scalar(t)).x;
    using std::sqrt;
    const Scalar norm = sqrt(e.squaredNorm());
    for (int i = 0; i < np_; ++i) gradient[i] = internal::DerivativeOf(norm, i);
    return norm.value();
  }

  void CaptureSensitivity(double t, const double* z, const double* S, double* cap, double* s_cap) const override {
    (void)t;
    State za;
    SeedFull(z, S, &za);
    const model::Vec2<Scalar> x = loop_s_.camera().Position(
        model::JointTrig<Scalar>::From(model::Vec2<Scalar>(za.template segment<2>(closed_loop::kQ))));
    Scalar c[4] = {x(0), x(1), Scalar(0.0), Scalar(0.0)};
    if (x_hat_at_ >= 0) {
      c[2] = za(x_hat_at_);
      c[3] = za(x_hat_at_ + 1);
    }
    for (int k = 0; k < 4; ++k) {
      cap[k] = c[k].value();
      for (int i = 0; i < np_; ++i) s_cap[i * 4 + k] = internal::DerivativeOf(c[k], i);
    }
  }

  void CommandedTorqueSensitivity(double t, const double* z, const double* S, double* tau, double* s_tau) const override {
    State za;
    SeedFull(z, S, &za);
    const auto c = loop_s_.CalcControl(Scalar(t), za);
    for (int k = 0; k < 2; ++k) {
      tau[k] = c.tau(k).value();
      for (int i = 0; i < np_; ++i) s_tau[i * 2 + k] = internal::DerivativeOf(c.tau(k), i);
    }
  }

  void CalcParameterJacobian(double t, const double* z, double* dfdp) const override {
    State za;
    for (int k = 0; k < kSize; ++k) {
      za(k).value() = z[k];
      za(k).derivatives() = D::Zero(width_);
    }
    State fa;
    loop_s_.CalcDerivatives(Scalar(t), za, fa);
    for (int i = 0; i < np_; ++i)
      for (int k = 0; k < kSize; ++k) dfdp[static_cast<size_t>(i) * kSize + k] = k < kIntegrated ? internal::DerivativeOf(fa(k), i) : 0.0;
  }

  const LoopS& loop_s() const { return loop_s_; }

 private:
  using State = typename LoopS::template State<Scalar>;

  /// The AD loop: the double loop's law, plant, camera and trajectory with every parameter an AD
  /// scalar, the requested ones seeded at their directions.
  static LoopS MakeLoopS(const LoopD& loop, const SensitivitySetup& setup, Scalar* det0,
                         control::InitialEstimatesT<Scalar>* estimates, model::Vec2<Scalar>* x0) {
    const int np = static_cast<int>(setup.parameters.size()), width = Width(np);
    const closed_loop::ClosedLoop<Law>& ideal = Ideal(loop);
    // Gains.
    auto Lift = [width](double v, int) { return internal::Lift<Scalar>(v, width); };
    typename LawS::Gains gains;
    {
      typename Law::Gains g = ideal.law().gains();  // the double gains as the registry made them
      std::vector<double> values;
      g.ForEachScalar([&](const char*, int, double& v) { values.push_back(v); });
      size_t k = 0;
      gains.ForEachScalar([&](const char* key, int index, Scalar& v) {
        v = Lift(values[k++], np);
        for (int i = 0; i < np; ++i) {
          const Parameter& p = setup.parameters[i];
          if (p.kind == ParameterKind::kGain && p.field == key && p.index == index) internal::SeedDirection(v, width, i);
        }
      });
    }
    // The true plant and camera.
    model::ArmParametersT<Scalar> arm;
    const model::ArmParameters& a = ideal.arm().params();
    arm.m1 = Lift(a.m1, np);
    arm.m2 = Lift(a.m2, np);
    arm.l1 = Lift(a.l1, np);
    arm.l2 = Lift(a.l2, np);
    arm.lc1 = Lift(a.lc1, np);
    arm.lc2 = Lift(a.lc2, np);
    arm.I1 = Lift(a.I1, np);
    arm.I2 = Lift(a.I2, np);
    arm.g = a.g;
    camera::CameraParametersT<Scalar> cam;
    const camera::CameraParameters& c = ideal.camera().params();
    cam.v1 = Lift(c.v1, np);
    cam.v2 = Lift(c.v2, np);
    cam.x0 = model::Vec2<Scalar>(Lift(c.x0(0), np), Lift(c.x0(1), np));
    Scalar payload = Lift(setup.payload_mass, np);
    control::InitialEstimatesT<Scalar>& e = *estimates;
    for (int k = 0; k < 2; ++k) e.x_tilde(k) = Lift(setup.estimates.x_tilde(k), np);
    for (int k = 0; k < model::kDynamicParameters; ++k) e.theta_d_hat(k) = Lift(setup.estimates.theta_d_hat(k), np);
    for (int k = 0; k < camera::kKinematicParameters; ++k) e.theta_k_hat(k) = Lift(setup.estimates.theta_k_hat(k), np);
    for (int i = 0; i < np; ++i) {
      const Parameter& p = setup.parameters[i];
      Scalar* x = nullptr;
      switch (p.kind) {
        case ParameterKind::kGain: break;
        case ParameterKind::kInitialXTilde: x = &e.x_tilde(p.index); break;
        case ParameterKind::kInitialThetaD: x = &e.theta_d_hat(p.index); break;
        case ParameterKind::kInitialThetaK: x = &e.theta_k_hat(p.index); break;
        case ParameterKind::kPayloadMass: x = &payload; break;
        case ParameterKind::kCamera:
          x = p.field == "v1" ? &cam.v1 : p.field == "v2" ? &cam.v2 : p.field == "x0" ? &cam.x0(p.index) : nullptr;
          break;
        case ParameterKind::kArm:
          x = p.field == "m1"    ? &arm.m1
              : p.field == "m2"  ? &arm.m2
              : p.field == "l1"  ? &arm.l1
              : p.field == "l2"  ? &arm.l2
              : p.field == "lc1" ? &arm.lc1
              : p.field == "lc2" ? &arm.lc2
              : p.field == "I1"  ? &arm.I1
              : p.field == "I2"  ? &arm.I2
                                 : nullptr;
          break;
      }
      if (x != nullptr) internal::SeedDirection(*x, width, i);
    }
    const ArmS plant(arm);
    const CameraS camera_s(cam, arm.l1, arm.l2);
    const LawS law = ideal.law().Rebind(gains, camera_s.theta_k());
    const IdealS ideal_s(plant, camera_s, law, ideal.trajectory());
    const model::Vec2<Scalar> q0(Lift(setup.q0(0), np), Lift(setup.q0(1), np));
    *x0 = camera_s.Position(model::JointTrig<Scalar>::From(q0));
    using std::abs;
    *det0 = abs(camera::JacobianDeterminant(model::JointTrig<Scalar>::From(q0), camera_s.theta_k()));
    if constexpr (kEffects) {
      const ArmS payload_plant(arm, model::PayloadThetaD(arm, payload));
      return LoopS(ideal_s, loop.settings(), payload_plant);
    } else {
      return ideal_s;
    }
  }
  static const closed_loop::ClosedLoop<Law>& Ideal(const LoopD& loop) {
    if constexpr (kEffects) return loop.ideal();
    else return loop;
  }

  /// The full state as AD scalars: the integrated part seeded with s (pointers per parameter),
  /// the held part with s_held (parameter-major).
  void SeedState(const double* z, const double* const* s, const double* s_held, State* za) const {
    for (int k = 0; k < kIntegrated; ++k) {
      Scalar& x = (*za)(k);
      x.value() = z[k];
      x.derivatives().resize(width_);
      for (int i = 0; i < np_; ++i) x.derivatives()(i) = s[i][k];
      for (int i = np_; i < width_; ++i) x.derivatives()(i) = 0.0;
    }
    for (int k = kIntegrated; k < kSize; ++k) internal::Seed((*za)(k), z[k], np_, s_held + (k - kIntegrated), kHeld, width_);
  }
  /// The same from a full, parameter-major S.
  void SeedFull(const double* z, const double* S, State* za) const {
    for (int k = 0; k < kSize; ++k) internal::Seed((*za)(k), z[k], np_, S + k, kSize, width_);
  }
  /// The AD width for np parameters: D's fixed size, or np.
  static int Width(int np) { return D::SizeAtCompileTime == Eigen::Dynamic ? np : D::SizeAtCompileTime; }
  /// TESTING ONLY: sdot - 2 df/dp, which is (df/dz) s - df/dp.
  void FlipParameterPart(double t, const double* z, double* const* sdot) const {
    State za;
    for (int k = 0; k < kSize; ++k) {
      za(k).value() = z[k];
      za(k).derivatives() = D::Zero(width_);
    }
    State fa;
    loop_s_.CalcDerivatives(Scalar(t), za, fa);
    for (int k = 0; k < kIntegrated; ++k)
      for (int i = 0; i < np_; ++i) sdot[i][k] -= 2.0 * internal::DerivativeOf(fa(k), i);
  }

  /// det J^ = det J(q, theta_k^) of the law's estimate (the true theta_k for a law without one).
  template <typename T, class L, class Z> T DetJHat(const L& loop, const Z& z) const {
    const model::JointTrig<T> tr = model::JointTrig<T>::From(model::Vec2<T>(z.template segment<2>(closed_loop::kQ)));
    return theta_k_hat_at_ >= 0 ? camera::JacobianDeterminant(tr, camera::Vec4<T>(z.template segment<4>(theta_k_hat_at_)))
                                : camera::JacobianDeterminant(tr, loop.camera().theta_k());
  }

  /// The quadratures' integrands at (t, z) of `loop` (the double loop, or the AD one).
  template <typename T, class L, class Z> void CostRates(const L& loop, const T& det0, const T& t, const Z& z, T* q) const {
    using std::abs;
    const model::JointTrig<T> tr = model::JointTrig<T>::From(model::Vec2<T>(z.template segment<2>(closed_loop::kQ)));
    model::Vec2<T> tau_applied = model::Vec2<T>::Zero(), tau_cmd = model::Vec2<T>::Zero();
    if (needs_law_) {
      const auto c = loop.CalcControl(t, z);
      if constexpr (kEffects) {
        tau_applied = loop.Actuate(c.tau, z).tau_applied;
        tau_cmd = loop.settings().torque_held ? model::Vec2<T>(z.template segment<2>(LoopD::kHeldAt + closed_loop::held::kTau))
                                              : c.tau;
      } else {
        tau_applied = tau_cmd = c.tau;
      }
    }
    int j = 0;
    for (Cost cost : quadratures_) {
      T v = T(0.0);
      switch (cost) {
        case Cost::kTrackingIse:
          if (internal::ValueOf(t) >= costs_.cost_from)
            v = (loop.camera().Position(tr) - loop.trajectory().template Evaluate<T>(t).x).squaredNorm();
          break;
        case Cost::kEffort: v = tau_applied.squaredNorm(); break;
        case Cost::kTorqueExcess:
          for (int i = 0; i < 2; ++i) {
            const T over = abs(tau_cmd(i)) - costs_.tau_max(i);
            if (internal::ValueOf(over) > 0.0) v += over * over;
          }
          break;
        case Cost::kDetMargin: {
          const T short_of = costs_.det_d0 - abs(DetJHat<T>(loop, z)) / det0;
          if (internal::ValueOf(short_of) > 0.0) v = short_of * short_of;
          break;
        }
        case Cost::kFinalError: break;
      }
      q[j++] = v;
    }
  }

  LoopD loop_d_;
  Scalar det0_;
  control::InitialEstimatesT<Scalar> estimates_s_;
  model::Vec2<Scalar> x0_s_;
  LoopS loop_s_;
  SensitivitySetup setup_;
  bool needs_law_ = false;
  int width_ = 0;  // the AD width (>= np_)
  int x_hat_at_ = -1, theta_k_hat_at_ = -1;
};

}  // namespace atc::sensitivity
