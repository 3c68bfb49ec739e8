#pragma once
// Layer 6 (solver), internal: the compile-time LU both integrators give SUNDIALS as the linear
// solver of their Newton iterations (CVODE's BDF/Adams, ARKODE's DIRK): included by
// cvode_integrator.cc and arkode_integrator.cc only.

#include <algorithm>
#include <cmath>
#include <utility>

#include <sundials/sundials_linearsolver.h>
#include <sunmatrix/sunmatrix_dense.h>

#include "atc/solver/cvode_integrator.h"

namespace atc::solver {
namespace {

/// A SUNLinearSolver for the N x N Newton matrix of CVODE or ARKODE with N fixed at compile time: LU with
/// partial pivoting (LAPACK's getrf/getrs algorithm, as SUNDIALS' dense solver), written as
/// plain loops over constexpr bounds so that the compiler unrolls and vectorizes them. SUNDIALS'
/// dense solver runs the same loops over runtime sizes and column pointers, and Eigen's
/// PartialPivLU solve goes through its generic blocked triangular kernels: in perf, their
/// solves were 14 % and 24 % of a whole run. Allocation-free. The matrix stays SUNDIALS' dense
/// one (column-major), so the integrator forms I - gamma J as usual.
template <int N> class FixedLuSolver {
 public:
  static SUNLinearSolver Create(SUNContext ctx) {
    SUNLinearSolver S = SUNLinSolNewEmpty(ctx);
    if (S == nullptr) return nullptr;
    try {
      S->content = new FixedLuSolver;
    } catch (...) {
      SUNLinSolFreeEmpty(S);
      throw;
    }
    S->ops->gettype = [](SUNLinearSolver) { return SUNLINEARSOLVER_DIRECT; };
    S->ops->getid = [](SUNLinearSolver) { return SUNLINEARSOLVER_CUSTOM; };
    S->ops->initialize = [](SUNLinearSolver) { return static_cast<int>(SUNLS_SUCCESS); };
    S->ops->setup = &Setup;
    S->ops->solve = &Solve;
    S->ops->lastflag = [](SUNLinearSolver s) { return static_cast<sunindextype>(Self(s).last_flag_); };
    S->ops->free = &Free;
    return S;
  }

  /// Factors the column-major N x N matrix a: P a = L U. Returns 0, or k + 1 if the pivot of
  /// column k is zero (as SUNDIALS' dense LU: a recoverable failure, CVODE retries smaller).
  int Factor(const double* a) {
    std::copy(a, a + N * N, lu_);
    for (int k = 0; k < N; ++k) {
      int p = k;
      for (int i = k + 1; i < N; ++i)
        if (std::fabs(lu_[k * N + i]) > std::fabs(lu_[k * N + p])) p = i;
      piv_[k] = p;
      if (lu_[k * N + p] == 0.0) return k + 1;
      if (p != k)
        for (int j = 0; j < N; ++j) std::swap(lu_[j * N + k], lu_[j * N + p]);
      const double inv = 1.0 / lu_[k * N + k];
      inv_diag_[k] = inv;
      for (int i = k + 1; i < N; ++i) lu_[k * N + i] *= inv;
      for (int j = k + 1; j < N; ++j) {
        const double akj = lu_[j * N + k];
        for (int i = k + 1; i < N; ++i) lu_[j * N + i] -= lu_[k * N + i] * akj;
      }
    }
    return 0;
  }

  /// x = (P^T L U)^-1 b in place.
  void SolveInPlace(double* x) const {
    for (int k = 0; k < N; ++k)
      if (piv_[k] != k) std::swap(x[k], x[piv_[k]]);
    for (int j = 0; j < N; ++j)  // L y = P b, L unit lower, by columns
      for (int i = j + 1; i < N; ++i) x[i] -= lu_[j * N + i] * x[j];
    for (int j = N - 1; j >= 0; --j) {  // U x = y, by columns
      x[j] *= inv_diag_[j];
      for (int i = 0; i < j; ++i) x[i] -= lu_[j * N + i] * x[j];
    }
  }

 private:
  static FixedLuSolver& Self(SUNLinearSolver S) { return *static_cast<FixedLuSolver*>(S->content); }

  static int Setup(SUNLinearSolver S, SUNMatrix A) {
    FixedLuSolver& self = Self(S);
    if (SUNDenseMatrix_Rows(A) != N || SUNDenseMatrix_Columns(A) != N) return self.last_flag_ = SUNLS_ILL_INPUT;
    return self.last_flag_ = self.Factor(SUNDenseMatrix_Data(A));
  }

  static int Solve(SUNLinearSolver S, SUNMatrix, N_Vector x, N_Vector b, sunrealtype) {
    FixedLuSolver& self = Self(S);
    double* xd = N_VGetArrayPointer(x);
    const double* bd = N_VGetArrayPointer(b);
    if (xd != bd) std::copy(bd, bd + N, xd);
    self.SolveInPlace(xd);
    return self.last_flag_ = SUNLS_SUCCESS;
  }

  static int Free(SUNLinearSolver S) {
    if (S == nullptr) return SUNLS_SUCCESS;
    delete static_cast<FixedLuSolver*>(S->content);
    S->content = nullptr;
    SUNLinSolFreeEmpty(S);
    return SUNLS_SUCCESS;
  }

  double lu_[N * N] = {};
  double inv_diag_[N] = {};
  int piv_[N] = {};
  int last_flag_ = SUNLS_SUCCESS;
};

/// A FixedLuSolver<n> for the n of the system, n in [1, kMaxFixedSize]: every loop size the
/// registry can build gets the compile-time LU (dispatch over sizes at run time, once per
/// integrator).
template <int... I>
SUNLinearSolver CreateFixedLu(int n, SUNContext ctx, std::integer_sequence<int, I...>) {
  SUNLinearSolver out = nullptr;
  (void)((n == I + 1 ? (out = FixedLuSolver<I + 1>::Create(ctx), true) : false) || ...);
  return out;
}

}  // namespace
}  // namespace atc::solver
