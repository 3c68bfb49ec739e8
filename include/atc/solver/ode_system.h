#pragma once
/// @file
/// Layer 6 (solver): the interface between an ODE and the integrator. It knows nothing of
/// robots; the experiment layer adapts a closed loop to it. One virtual call per evaluation.

namespace atc::solver {

/// z' = f(t, z) of fixed size, with optional root functions g(t, z) whose sign changes stop
/// the integration. Implementations must not throw: return codes follow CVODE's convention.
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
};

}  // namespace atc::solver
