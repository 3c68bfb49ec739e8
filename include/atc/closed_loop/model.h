#pragma once
/// @file
/// Layer 4 (closed loop): one closed loop as the layers above see it, whatever its law. A
/// model is made once per run by the registry (experiment/registry.h) from `controller.type`;
/// simulation, recording, verification, the HDF5 writer and reader, sweeps and summaries
/// iterate over its declarations (blocks, channels, stops, figures, true parameters,
/// certificate) instead of naming one law's quantities or state offsets.
///
/// Evaluation is const, reentrant, allocation-free and exception-free (one virtual call per
/// evaluation, never per scalar).

#include <memory>
#include <string>
#include <vector>

#include "atc/control/declarations.h"

/// On a model's hot evaluations (f, its Jacobian, the root functions): every call inside them is
/// inlined. A law's translation unit instantiates several loops (its testing mutations, the
/// projected law, the loop with effects), so the compiler's own heuristics kept the plant's,
/// camera's and trajectory's functions out of line there (each has many callers), which they are
/// not in a loop instantiated alone. Measured (bench/compare_builds.sh against 77a47b2,
/// docs/performance.md): the bare solve went from 1.05x to 0.93x of the code
/// before the registry, the AD Jacobian as the solver calls it to 0.53x. No arithmetic changes.
#if defined(__GNUC__)
#define ATC_FLATTEN __attribute__((flatten))
#else
#define ATC_FLATTEN
#endif

namespace atc::closed_loop {

/// A named slice of the state or of a sample's channels.
struct Slice {
  std::string name;
  int offset = 0;
  int size = 0;
  std::string unit;
  double scale = 1.0;  ///< blocks only: the magnitude that scales atol and the noise bound
  /// blocks only: a held input (closed_loop/effects.h), constant between events and changed only
  /// by them; not integrated (it follows the integrated blocks in the state).
  bool discrete = false;
};

/// Where a loop with effects (closed_loop/effects.h kHeldBlocks) keeps its held inputs in the
/// state; every offset is -1 in a loop without them.
struct HeldLayout {
  int x = -1;        ///< x_held (2): the frame the law holds
  int x_hat = -1;    ///< x_hat_at_capture (2)
  int xdot = -1;     ///< xdot_held (2)
  int tau = -1;      ///< tau_held (2)
  int payload = -1;  ///< payload_mass (1)
  int segment = -1;  ///< segment (1): events so far
  constexpr bool present() const { return segment >= 0; }
};

/// A stop condition: status, message; its root function (Model::CalcStops) decreases through 0.
struct Stop {
  std::string status;
  std::string message;
};

/// A named vector of true parameters (e.g. theta_d, theta_k).
struct Parameter {
  std::string name;
  std::vector<double> value;
};

/// The certificate at one state.
struct CertificateSample {
  double V = 0.0;            ///< V(t, z) with the true parameters
  double rate = 0.0;         ///< V' = ∂V/∂t + ∂V/∂z · f by forward AD along (f, 1): measured, not claimed
  double dissipation = 0.0;  ///< the claimed rate's dissipation term (<= 0 where the gain condition holds)
  double defect = 0.0;       ///< the claimed rate's defect term (0 for the ideal loop)
  double margin_norm2 = 0.0; ///< |y|^2 of the margin V' <= -margin_coefficient |y|^2
  double claimed() const { return dissipation + defect; }
};

/// Description of a closed loop's certificate.
struct CertificateInfo {
  std::string dissipation;    ///< the formula of the dissipation term
  std::string gain_condition; ///< the formula of the condition under which it is <= 0
  bool gain_condition_holds = true;
  double margin_coefficient = 0.0;  ///< e.g. lambda_min(A)
};

class Model {
 public:
  virtual ~Model() = default;

  /// `controller.type`, e.g. "yih_wu_2020".
  const std::string& type() const { return type_; }
  /// The state's width: every block, the discrete (held) ones included.
  int size() const { return size_; }
  /// The integrated states, the first ones of the state (size() without the discrete blocks).
  int integrated_size() const { return integrated_size_; }
  /// Root functions after the stops (CalcKinks): switching surfaces of f (a torque reaching its
  /// limit) on which the integrator restarts, the run going on.
  int kink_count() const { return kink_count_; }
  /// Whether the loop is outside the theory (sampling, latency, noise, a held torque): its
  /// certificate's checks are reported, not failed.
  bool outside_theory() const { return outside_theory_; }
  /// The state's blocks, in order (the plant's q, qdot first).
  const std::vector<Slice>& blocks() const { return blocks_; }
  /// The logged channels per sample, in order (closed_loop.h kLoopChannels first).
  const std::vector<Slice>& channels() const { return channels_; }
  int channel_size() const { return channel_size_; }
  /// The stop conditions, in the order of CalcStops.
  const std::vector<Stop>& stops() const { return stops_; }
  /// Names of the per-run figures of merit that CalcFigures computes.
  const std::vector<std::string>& figures() const { return figures_; }
  const std::vector<Parameter>& true_parameters() const { return parameters_; }
  const CertificateInfo& certificate() const { return certificate_; }
  /// The held inputs' offsets in the state (all -1 without them: the ideal loop).
  const HeldLayout& held_layout() const { return held_; }
  /// The offset of the `segment` block (events so far; closed_loop/effects.h), -1 without events.
  int segment_offset() const { return held_.segment; }
  /// The offset in the state of the law's task-space observer x^ (2 components; the law's
  /// declared kObserverBlock), -1 for a law without one.
  int observer_offset() const { return observer_; }
  /// The block of that name, or nullptr (for tools and tests; the layers above use the typed
  /// offsets above).
  const Slice* block(const std::string& name) const;

  virtual void InitialState(double* z0) const = 0;
  /// z' = f(t, z). Returns whether the integrated states' f is finite (checked at the loop's
  /// compile-time size, so that the solver's caller need not loop over it again).
  virtual bool CalcRhs(double t, const double* z, double* zdot) const = 0;
  /// ∂f/∂z of the integrated states, integrated_size() squared, column-major, by automatic
  /// differentiation (the discrete blocks held). Returns whether it is finite.
  virtual bool CalcJacobian(double t, const double* z, double* J) const = 0;
  /// One root function per stop(); each decreases through zero when its condition is met.
  virtual void CalcStops(double t, const double* z, double* g) const = 0;
  /// The kink_count() switching functions at (t, z); none by default.
  virtual void CalcKinks(double /*t*/, const double* /*z*/, double* /*g*/) const {}
  /// Events (experiment/events.h): the true image position x(q) (2) and the law's x^ (2, zero
  /// for a law without an observer) at (t, z), what a camera frame captures.
  virtual void CalcCapture(double /*t*/, const double* /*z*/, double* /*out*/) const {}
  /// Events: the law's commanded torque at (t, z) (2), what a zero-order hold takes.
  virtual void CalcCommandedTorque(double /*t*/, const double* /*z*/, double* /*tau*/) const {}
  /// The channels at (t, z).
  virtual void CalcChannels(double t, const double* z, double* out) const = 0;
  /// The figures of merit of a stored run.
  virtual void CalcFigures(const control::SampleLogView& log, double* out) const = 0;
  /// The certificate at (t, z), and f(t, z) into f.
  virtual CertificateSample Certify(double t, const double* z, double* f) const = 0;
  /// CalcChannels and Certify from one evaluation of the law (what the recorder does for a run
  /// that will be verified): the channels into out, f(t, z) into f, and the certificate with
  /// its rate left NaN (CalcLyapunovRate gives it). Bit for bit what CalcChannels and Certify
  /// give: the same evaluations in the same order.
  virtual CertificateSample CalcChannelsCertified(double t, const double* z, double* out, double* f) const = 0;
  /// Certify's rate at (t, z) with f = f(t, z) given: V' by forward AD along (f, 1), NaN if f is
  /// not finite.
  virtual double CalcLyapunovRate(double t, const double* z, const double* f) const = 0;
  /// [∂V/∂z, ∂V/∂t] (size + 1 numbers) by automatic differentiation.
  virtual void CalcLyapunovGradient(double t, const double* z, double* g) const = 0;
  /// ∂V/∂z · dz (t held fixed, dz of size() numbers) by one forward directional derivative:
  /// about a sixth of the cost of the gradient.
  virtual double CalcLyapunovDirectional(double t, const double* z, const double* dz) const = 0;

 protected:
  std::string type_;
  int size_ = 0;
  int integrated_size_ = 0;
  int kink_count_ = 0;
  bool outside_theory_ = false;
  std::vector<Slice> blocks_, channels_;
  int channel_size_ = 0;
  std::vector<Stop> stops_;
  std::vector<std::string> figures_;
  std::vector<Parameter> parameters_;
  CertificateInfo certificate_;
  HeldLayout held_;
  int observer_ = -1;
};

inline const Slice* Model::block(const std::string& name) const {
  for (const Slice& b : blocks_)
    if (b.name == name) return &b;
  return nullptr;
}

}  // namespace atc::closed_loop
