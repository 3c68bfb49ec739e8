#include "atc/analysis/verification.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "atc/lyapunov/lyapunov.h"

namespace atc::analysis {
namespace {

using closed_loop::State;
using closed_loop::StateLayout;
constexpr double kNoiseFactor = 100.0;    // C of the header
constexpr double kBalanceSafety = 20.0;   // K_b of the header
constexpr double kDerivativeSafety = 100.0;  // K_d of the header
constexpr double kUnresolved = 0.5;          // the resolution guard of the header

/// Updates a check with one sample's outcome; `value` is what is reported as the worst.
void Record(CheckResult& c, bool ok, double value, double t) {
  if (!ok) {
    ++c.violations;
    c.pass = false;
  }
  if (value > c.worst) {
    c.worst = value;
    c.t_worst = t;
  }
}

double Max(double a, double b) { return std::max(a, b); }
State<double> Max(const State<double>& a, const State<double>& b) { return a.cwiseMax(b); }

}  // namespace

const std::vector<std::string>& CheckNames() {
  static const std::vector<std::string> names = {"identity", "rate", "margin", "monotone", "balance", "derivative",
                                                 "logged"};
  return names;
}

bool RunVerification::pass() const {
  for (const CheckResult& c : checks)
    if (!c.pass) return false;
  return true;
}

const CheckResult& RunVerification::check(const std::string& name) const {
  for (const CheckResult& c : checks)
    if (c.name == name) return c;
  throw std::out_of_range("no check named " + name);
}

int FiniteSamples(const experiment::Trajectory& traj, size_t n) {
  for (size_t k = 0; k < n; ++k)
    if (!StateAt(traj, static_cast<int>(k)).allFinite()) return static_cast<int>(k);
  return static_cast<int>(n);
}

RunVerification VerifyRun(const experiment::Config& cfg, const std::vector<double>& time,
                          const experiment::Trajectory& traj) {
  const closed_loop::ClosedLoop loop = experiment::MakeClosedLoop(cfg);
  const control::Gains& gains = cfg.controller;
  const double lambda_min = lyapunov::MinEigenvalue(gains);
  const solver::SolverOptions so = experiment::MakeSolverOptions(cfg.solver);
  State<double> atol;
  for (int i = 0; i < StateLayout::kSize; ++i) atol(i) = so.atol.size() == 1 ? so.atol[0] : so.atol[i];

  RunVerification out;
  int n = FiniteSamples(traj, time.size());
  for (const std::string& name : CheckNames()) {
    CheckResult c;
    c.name = name;
    out.checks.push_back(c);
  }
  CheckResult &identity = out.checks[0], &rate = out.checks[1], &margin = out.checks[2], &monotone = out.checks[3],
              &balance = out.checks[4], &derivative = out.checks[5], &logged = out.checks[6];
  identity.worst_what = "|V' - (-y^T A y)| / |y^T A y|";
  rate.worst_what = "max V' (1/s units of V)";
  margin.worst_what = "max V' + lambda_min(A) |y|^2";
  monotone.worst_what = "max (V_k+1 - V_k) / V_0";
  balance.worst_what = "max |dV - Simpson| / tolerance";
  derivative.worst_what = "max |finite difference - f| / tolerance";
  logged.worst_what = "max relative difference of logged V, Vdot";
  rate.worst = margin.worst = -std::numeric_limits<double>::infinity();
  if (n == 0) return out;

  std::vector<State<double>> z(n), f(n);
  std::vector<double> V(n), Vd(n), D(n);
  for (int k = 0; k < n; ++k) {
    z[k] = experiment::StateAt(traj, k);
    const control::ControlTerms<double> c = loop.CalcDerivatives(time[k], z[k], f[k]);
    V[k] = lyapunov::LyapunovValueFromTerms(loop, c, z[k]);
    if (!std::isfinite(V[k]) || !f[k].allFinite()) {  // the state is finite, but not usable
      n = k;
      break;
    }
    Vd[k] = lyapunov::LyapunovRateAlong(loop, time[k], z[k], f[k]);
    D[k] = lyapunov::DissipationRate(c, gains);
    const double y2 = c.e_x.squaredNorm() + c.e_v.squaredNorm() + c.x_tilde.squaredNorm();
    const double res = std::fabs(Vd[k] - D[k]) / (std::fabs(D[k]) + 1e-300);
    Record(identity, res <= 1e-8, res, time[k]);
    const double round = 1e-9 * std::fabs(D[k]);
    Record(rate, Vd[k] <= round, Vd[k], time[k]);
    Record(margin, Vd[k] <= -lambda_min * y2 + round, Vd[k] + lambda_min * y2, time[k]);
    const double lv = std::fabs(traj.V[k] - V[k]) / (std::fabs(V[k]) + 1e-300);
    const double ld = std::fabs(traj.Vdot[k] - D[k]) / (std::fabs(D[k]) + 1e-300);
    Record(logged, lv <= 1e-9 && ld <= 1e-9, std::max(lv, ld), time[k]);
  }
  out.samples = n;
  z.resize(n);
  f.resize(n);
  if (n == 0) return out;
  out.worst_identity_rel = identity.worst;

  // nu_i, the bound on the integration noise of state i (see the header): relative to the
  // largest magnitude of its block over the run, as the global error was measured.
  State<double> nu;
  for (int b = 0; b < StateLayout::kBlocks; ++b) {
    double m = 0.0;
    for (int k = 0; k < n; ++k)
      for (int i = 0; i < StateLayout::kBlockSize[b]; ++i) m = std::max(m, std::fabs(z[k](StateLayout::kBlockStart[b] + i)));
    for (int i = 0; i < StateLayout::kBlockSize[b]; ++i) {
      const int j = StateLayout::kBlockStart[b] + i;
      nu(j) = kNoiseFactor * (cfg.solver.rtol * m + atol(j));
    }
  }

  // eps_k, the effect of the integration noise on V; the gradient is computed only where needed.
  std::vector<double> eps(n, -1.0);
  auto noise = [&](int k) {
    if (eps[k] < 0.0) {
      const auto g = lyapunov::LyapunovGradient(loop, time[k], z[k]);
      double e = 0.0;
      for (int i = 0; i < StateLayout::kSize; ++i) e += std::fabs(g(i)) * nu(i);
      eps[k] = e;
    }
    return eps[k];
  };

  monotone.worst = 0.0;
  for (int k = 0; k + 1 < n; ++k) {
    const double rise = V[k + 1] - V[k];
    out.max_V_increase_rel = std::max(out.max_V_increase_rel, rise / V[0]);
    const bool ok = rise <= 0.0 || rise <= noise(k) + noise(k + 1);
    Record(monotone, ok, rise / V[0], time[k]);
  }

  // Quadrature-error estimates |S - T| vanish where the integrand has an inflection point; the
  // largest estimate over the window and its two neighbours is used instead.
  std::vector<double> vdiff(n, 0.0);  // |S - T| of V' on [t_k-1, t_k+1], at k
  std::vector<State<double>> fdiff(n, State<double>::Zero());
  for (int k = 1; k + 1 < n; ++k) {
    const double h = 0.5 * (time[k + 1] - time[k - 1]);
    vdiff[k] = h / 6.0 * std::fabs(Vd[k - 1] - 2.0 * Vd[k] + Vd[k + 1]);  // |S - T|
    fdiff[k] = (h / 6.0) * (f[k - 1] - 2.0 * f[k] + f[k + 1]).cwiseAbs();
  }
  auto local_max = [&](int k, auto get) {
    auto m = get(k);
    if (k - 1 >= 1) m = Max(m, get(k - 1));
    if (k + 2 < n) m = Max(m, get(k + 1));
    return m;
  };

  // Resolution guard (see the header): the stored q' bends by as much as it moves across
  // [t_k-1, t_k+1]. It looks at the stored states, not at f, so that a single inconsistent
  // sample (whose f jumps while the stored q' stays smooth) is still judged.
  // A window is judged only if it and its two neighbours are resolved: the quadrature-error
  // estimate borrows from the neighbours (local_max above).
  std::vector<char> smooth(n, 1);
  for (int k = 1; k + 1 < n; ++k)
    for (int i = StateLayout::kQdot; i < StateLayout::kQdot + 2; ++i) {
      const double bend = std::fabs(z[k + 1](i) - 2.0 * z[k](i) + z[k - 1](i));
      const double move = std::fabs(z[k + 1](i) - z[k](i)) + std::fabs(z[k](i) - z[k - 1](i));
      if (bend > kUnresolved * move && bend > 2.0 * nu(i)) smooth[k] = 0;
    }
  // In a run that stopped early (a blow-up), the last window has no forward neighbour to
  // show that it is resolved: it is skipped.
  const bool stopped_early = n < static_cast<int>(time.size());
  auto resolved = [&](int k) {
    if (k + 2 > n - 1 && stopped_early) return false;
    return smooth[k] && (k - 1 < 1 || smooth[k - 1]) && (k + 2 > n - 1 || smooth[k + 1]);
  };

  for (int k = 1; k + 1 < n; ++k) {  // the window [t_k-1, t_k+1]
    if (!resolved(k)) {
      ++balance.unresolved;
      continue;
    }
    const double h = 0.5 * (time[k + 1] - time[k - 1]);
    const double S = h / 3.0 * (Vd[k - 1] + 4.0 * Vd[k] + Vd[k + 1]);
    const double err = std::fabs(V[k + 1] - V[k - 1] - S);
    double tol = kBalanceSafety * local_max(k, [&](int j) { return vdiff[j]; });
    if (err > tol) tol += noise(k - 1) + noise(k + 1);
    Record(balance, err <= tol, err / (tol + 1e-300), time[k]);
  }

  for (int k = 1; k + 1 < n; ++k) {
    const double h = 0.5 * (time[k + 1] - time[k - 1]);
    const State<double> est = local_max(k, [&](int j) { return State<double>(fdiff[j]); });
    double worst = 0.0;
    bool ok = true;
    if (!resolved(k)) {
      ++derivative.unresolved;
      continue;
    }
    for (int i = 0; i < StateLayout::kSize; ++i) {
      // (z_k+1 - z_k-1) / 2h against the Simpson mean of f over [t_k-1, t_k+1].
      const double S = h / 3.0 * (f[k - 1](i) + 4.0 * f[k](i) + f[k + 1](i));
      const double e = std::fabs(z[k + 1](i) - z[k - 1](i) - S);
      const double tol = kDerivativeSafety * est(i) + 2.0 * nu(i) + 1e-12 * std::fabs(S);
      ok = ok && e <= tol;
      worst = std::max(worst, e / (tol + 1e-300));
    }
    Record(derivative, ok, worst, time[k]);
  }

  experiment::CalcFiguresOfMerit(cfg, time, traj, n, &out.stats);
  return out;
}

int ImpliedSamples(const std::vector<double>& time, bool ok, double t_end) {
  if (ok) return static_cast<int>(time.size());
  int n = 0;
  while (n < static_cast<int>(time.size()) && time[n] < t_end) ++n;  // a stop at t_end reaches no sample at t_end
  return n;
}

void JudgeCompleteness(int implied, RunVerification* v) {
  CheckResult c;
  c.name = "complete";
  c.worst_what = "samples missing or not usable, of those the run's status and t_end imply";
  c.worst = std::max(0, implied - v->samples);
  if (v->samples == 0 || v->samples < implied) {  // nothing analysable is no pass either
    c.pass = false;
    c.violations = std::max(1, implied - v->samples);
    c.t_worst = v->samples;
  }
  v->checks.push_back(c);
}

void VerifyInto(const experiment::Config& cfg, experiment::RunResult* r) {
  const RunVerification v = VerifyRun(cfg, r->time, r->traj);
  if (v.samples == 0) {  // nothing to verify (e.g. the run stopped at t = 0)
    r->summary.verified = -1;
    return;
  }
  r->summary.verified = v.pass() ? 1 : 0;
  r->summary.failed_checks.clear();
  for (const CheckResult& c : v.checks)
    if (!c.pass) r->summary.failed_checks += (r->summary.failed_checks.empty() ? "" : ",") + c.name;
  r->summary.identity_residual = v.worst_identity_rel;
}

}  // namespace atc::analysis
