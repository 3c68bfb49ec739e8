#pragma once
/// @file
/// Layer 6 (solver): the interface between an ODE and the integrator. It knows nothing of
/// robots; the experiment layer adapts a closed loop to it. One virtual call per evaluation.

namespace atc::solver {

/// z' = f(t, z) of fixed size, with optional root functions g(t, z) whose sign changes stop
/// the integration. Implementations must not throw: return codes follow CVODE's convention.
///
/// Optionally (CVODES, CvodeIntegrator::StartSensitivities / StartQuadratures), for parameters
/// p_1 .. p_ns that f depends on, the forward sensitivities s_i = dz/dp_i, which obey
///   s_i' = (df/dz) s_i + df/dp_i                                          (S)
/// and quadratures Q(t) = int q(t, z) dt with their sensitivities
///   (dQ/dp_i)' = (dq/dz) s_i + dq/dp_i                                    (QS)
/// A system that supplies none keeps the defaults (nothing is asked of it).
class OdeSystem {
 public:
  virtual ~OdeSystem() = default;
  virtual int size() const = 0;
  /// Writes f(t, z) to zdot. Returns 0 on success, > 0 for a recoverable failure (the solver
  /// retries with a smaller step), < 0 for an unrecoverable one.
  virtual int CalcRhs(double t, const double* z, double* zdot) noexcept = 0;
  virtual int root_count() const { return 0; }
  /// Writes the root_count() values g_i(t, z). Same return convention as CalcRhs.
  virtual int CalcRoots(double /*t*/, const double* /*z*/, double* /*g*/) noexcept { return 0; }
  /// The direction each root must cross in: +1 increasing, -1 decreasing, 0 either.
  virtual int root_direction(int /*i*/) const { return 0; }
  /// Whether CalcJacobian is implemented (otherwise CVODE uses difference quotients).
  virtual bool has_jacobian() const { return false; }
  /// Writes J = ∂f/∂z at (t, z), column-major with leading dimension size(). fz = f(t, z).
  /// Same return convention as CalcRhs.
  virtual int CalcJacobian(double /*t*/, const double* /*z*/, const double* /*fz*/, double* /*J*/) noexcept { return -1; }

  // ---- Forward sensitivities and quadratures (optional) ----------------------------------------

  /// Writes sdot[i] = (df/dz) s[i] + df/dp_i of (S) for the ns parameters at once, each s[i] and
  /// sdot[i] size() numbers; fz = f(t, z). Same return convention as CalcRhs.
  virtual int CalcSensitivityRhs(double /*t*/, const double* /*z*/, const double* /*fz*/, int /*ns*/,
                                 const double* const* /*s*/, double* const* /*sdot*/) noexcept {
    return -1;
  }
  /// The number of quadrature integrands q (0: none).
  virtual int quadrature_count() const { return 0; }
  /// Writes the quadrature_count() integrands q(t, z). Same return convention as CalcRhs.
  virtual int CalcQuadratureRhs(double /*t*/, const double* /*z*/, double* /*qdot*/) noexcept { return -1; }
  /// Writes qsdot[i] = (dq/dz) s[i] + dq/dp_i of (QS), quadrature_count() numbers each; qdot =
  /// q(t, z). Same return convention as CalcRhs.
  virtual int CalcQuadratureSensitivityRhs(double /*t*/, const double* /*z*/, int /*ns*/, const double* const* /*s*/,
                                           const double* /*qdot*/, double* const* /*qsdot*/) noexcept {
    return -1;
  }
};

}  // namespace atc::solver
