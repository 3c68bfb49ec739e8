#pragma once
/// @file
/// Layer 5 (sensitivity, beside lyapunov): the vocabulary of a sensitivity analysis, without the
/// loop's code (which sensitivity/loop_sensitivity.h instantiates with AD parameters): the
/// parameters and their kinds, the pinned costs, and LoopSensitivity, the interface the solver's
/// callbacks and the event driver (experiment/sensitivity.h) call. This header includes no law or
/// effects header, so that the layers above (experiment/sensitivity.h, cli) can name these types.
/// The equations (S) and (QS) and the costs' definitions: sensitivity/loop_sensitivity.h.

#include <array>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "atc/control/declarations.h"

namespace atc::sensitivity {

/// The most parameters one analysis differentiates with respect to (the AD vectors' capacity).
inline constexpr int kMaxParameters = 40;

/// How a parameter enters the loop.
enum class ParameterKind {
  kGain,           ///< a scalar of the law's gains: field = its [controller] key, index its entry (-1: scalar)
  kInitialXTilde,  ///< initial.x_tilde[index]
  kInitialThetaD,  ///< initial.theta_d_hat[index]
  kInitialThetaK,  ///< initial.theta_k_hat[index] (as the loop starts from it: not moved by a projection)
  kArm,            ///< robot.FIELD: m1 m2 l1 l2 lc1 lc2 I1 I2 (the true plant)
  kCamera,         ///< camera.v1, camera.v2, camera.x0[index] (the true camera)
  kPayloadMass,    ///< robot.payload_mass (the true payload)
};

/// One parameter of an analysis.
struct Parameter {
  std::string name;  ///< e.g. "controller.gamma_k[2]", as /sweep/draw_names writes it
  ParameterKind kind = ParameterKind::kGain;
  std::string field;  ///< kGain: the [controller] key ("gamma_k"); kArm, kCamera: the key after the section
  int index = -1;     ///< the entry of a vector key, -1 for a scalar
  double value = 0.0; ///< its value in the configuration
};

/// The pinned cost names, in the order in which costs are stored and reported.
enum class Cost { kTrackingIse, kFinalError, kEffort, kTorqueExcess, kDetMargin };
inline constexpr std::array<const char*, 5> kCostNames{{"tracking_ise", "final_error", "effort", "torque_excess",
                                                        "det_margin"}};
inline constexpr std::array<const char*, 5> kCostUnits{{"px^2 s", "px", "N^2 m^2 s", "N^2 m^2 s", "s"}};
/// The magnitude that scales a quadrature's absolute tolerance (solver.atol times this, in its
/// unit): det_margin is of order 1e-3 s where it is not zero, the others are large (the
/// quadratures do not feed back into the state, so a small atol costs only their own steps).
inline constexpr std::array<double, 5> kCostScales{{1.0, 1.0, 1.0, 1.0, 1e-6}};
/// Whether a cost is an integral (a quadrature); final_error is a value at T.
inline constexpr bool IsQuadrature(Cost c) { return c != Cost::kFinalError; }

/// What the costs need besides the loop.
struct CostSettings {
  std::vector<Cost> costs;  ///< requested, in kCostNames order
  double cost_from = 0.0;   ///< s: tracking_ise integrates from here
  double det_d0 = 0.2;      ///< d0 of det_margin
  Eigen::Vector2d tau_max{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity()};
};

/// The sensitivity model of one loop: what the solver layer's callbacks and the event driver
/// call, one virtual call per evaluation (never per scalar). Matrices of sensitivities are
/// parameter-major: S[i * n + k] = dz_k/dp_i.
class LoopSensitivity {
 public:
  virtual ~LoopSensitivity() = default;
  int parameter_count() const { return np_; }
  int size() const { return n_; }                     ///< the full state: integrated and held
  int integrated_size() const { return nint_; }
  int held_size() const { return n_ - nint_; }
  /// The quadratures: the requested costs that are integrals, in kCostNames order.
  const std::vector<Cost>& quadratures() const { return quadratures_; }
  int quadrature_count() const { return static_cast<int>(quadratures_.size()); }
  const CostSettings& cost_settings() const { return costs_; }

  /// dz(0)/dp (full state, parameter-major) at the loop's initial state: nonzero for the initial
  /// estimates, and for the camera's and the arm's lengths through x^(0) = x(q(0)) - x~(0). The
  /// held blocks' are zero (the events start them).
  virtual void InitialSensitivities(double* s0) const = 0;
  /// (S): sdot[i] = (df/dz) s[i] + (df/dh) s_held[i] + df/dp_i, integrated states only; z is
  /// the full state, s[i] the integrated part of s_i, s_held parameter-major over the held
  /// blocks. Returns whether every value is finite.
  virtual bool CalcSensitivityRhs(double t, const double* z, const double* const* s, const double* s_held,
                                  double* const* sdot) const = 0;
  /// The quadratures' integrands q(t, z) (quadrature_count() numbers).
  virtual bool CalcCostRates(double t, const double* z, double* q) const = 0;
  /// (QS): qs[i] = (dq/dz) s[i] + (dq/dh) s_held[i] + dq/dp_i.
  virtual bool CalcCostRateSensitivities(double t, const double* z, const double* const* s, const double* s_held,
                                         double* const* qs) const = 0;
  /// final_error |x(q) - x_d(t)| at (t, z), and its gradient from S (full, parameter-major).
  virtual double CalcFinalError(double t, const double* z, const double* S, double* gradient) const = 0;
  /// What a frame captures at (t, z): cap = [x(q) (2), x^ (2, zero without an observer)] and
  /// s_cap (4 per parameter) = its sensitivities from S.
  virtual void CaptureSensitivity(double t, const double* z, const double* S, double* cap, double* s_cap) const = 0;
  /// The law's commanded torque at (t, z) (2) and its sensitivities (2 per parameter) from S.
  virtual void CommandedTorqueSensitivity(double t, const double* z, const double* S, double* tau,
                                          double* s_tau) const = 0;
  /// ∂f/∂p at (t, z) with every state seed zero (size() x np, parameter-major, integrated rows
  /// only): for tests of (S) against difference quotients.
  virtual void CalcParameterJacobian(double t, const double* z, double* dfdp) const = 0;

 protected:
  int np_ = 0, n_ = 0, nint_ = 0;
  std::vector<Cost> quadratures_;
  CostSettings costs_;
};

/// Everything but the loop that LoopSensitivityOf needs.
struct SensitivitySetup {
  std::vector<Parameter> parameters;
  CostSettings costs;
  Eigen::Vector2d q0{0.0, 0.0}, qd0{0.0, 0.0};
  control::InitialEstimates estimates;  ///< as the loop starts from them (projected)
  double payload_mass = 0.0;             ///< robot.payload_mass (the loop with effects)
  /// TESTING ONLY: the sign of df/dp in (S) flipped (the state seeds kept): a test must catch it.
  bool testing_flip_parameter_derivative = false;
};

}  // namespace atc::sensitivity
