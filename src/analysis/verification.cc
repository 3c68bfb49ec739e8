#include "atc/analysis/verification.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>

#include "atc/closed_loop/closed_loop.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"
#include "atc/solver/cvode_integrator.h"
#include "atc/solver/integrator.h"

namespace atc::analysis {
namespace {

using Vec = Eigen::VectorXd;  // sized once per run, outside the per-sample loops
constexpr double kNoiseFactor = 100.0;    // C of the header
constexpr double kBalanceSafety = 20.0;   // K_b of the header
constexpr double kDerivativeSafety = 100.0;  // K_d of the header
constexpr double kUnresolved = 0.5;          // the resolution guard of the header
constexpr double kLowerRounding = 1e-6;      // the lower bound's rounding allowance (header)
constexpr double kReintegrationSafety = 10.0;  // K_r of the header
constexpr int kReintegrationPoints = 16;       // M of the header: sub-intervals of a re-integrated window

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

/// The re-integration of a window (see the header): f integrated from the stored z_k-1 over
/// [t_k-1, t_k+1] at 100x tighter tolerances, sampled at M + 1 points. Made on first use only.
class Reintegration {
 public:
  Reintegration(const closed_loop::Model& model, const solver::SolverOptions& so) : model_(model), options_(so) {
    options_.rtol /= 100.0;
    for (double& a : options_.atol) a /= 100.0;
  }
  /// Integrates from (t0, z0) to t1; false if the solver stops before t1 (a failure or a stop
  /// condition of the law). Then z(j), V(j), Vd(j) are the state, V and V' at t0 + j (t1 - t0) / M.
  bool Run(double t0, const double* z0, double t1) {
    if (!cvode_) {
      system_.Set(model_);
      cvode_ = solver::MakeIntegrator(system_, options_);  // the run's own method
      const int N = model_.size();
      z.assign(kReintegrationPoints + 1, Eigen::VectorXd(N));
      f_.resize(N);
    }
    system_.SetHeld(z0);  // the held inputs of the window (it lies between two events)
    cvode_->Reset(t0, z0, options_);
    z[0] = Eigen::Map<const Eigen::VectorXd>(z0, model_.size());
    const int nc = model_.integrated_size();
    for (int j = 0; j <= kReintegrationPoints; ++j) {
      const double t = j == kReintegrationPoints ? t1 : t0 + (t1 - t0) * j / kReintegrationPoints;
      if (j > 0 && cvode_->AdvanceTo(t, z[j].data()).kind != solver::AdvanceResult::Kind::kReached) return false;
      if (j > 0) z[j].tail(model_.size() - nc) = z[0].tail(model_.size() - nc);
      const closed_loop::CertificateSample c = model_.Certify(t, z[j].data(), f_.data());
      V[j] = c.V;
      Vd[j] = c.rate;
      if (!std::isfinite(c.V) || !std::isfinite(c.rate)) return false;
    }
    return true;
  }
  std::vector<Eigen::VectorXd> z;
  double V[kReintegrationPoints + 1] = {};
  double Vd[kReintegrationPoints + 1] = {};

 private:
  const closed_loop::Model& model_;
  solver::SolverOptions options_;
  experiment::ModelSystem system_;
  std::unique_ptr<solver::Integrator> cvode_;
  Eigen::VectorXd f_;
};

double Max(double a, double b) { return std::max(a, b); }

}  // namespace

const std::vector<std::string>& CheckNames() {
  static const std::vector<std::string> names = {"identity", "rate", "margin", "monotone", "balance", "derivative",
                                                 "logged"};
  return names;
}

bool RunVerification::pass() const {
  for (const CheckResult& c : checks)
    if (!c.pass && !(outside_theory && c.theorem)) return false;
  return true;
}

const CheckResult& RunVerification::check(const std::string& name) const {
  for (const CheckResult& c : checks)
    if (c.name == name) return c;
  throw std::out_of_range("no check named " + name);
}

int FiniteSamples(const experiment::SampleLog& log, size_t n) {
  n = std::min(n, static_cast<size_t>(log.samples()));
  for (size_t k = 0; k < n; ++k)
    for (int i = 0; i < log.state_size; ++i)
      if (!std::isfinite(log.state(static_cast<int>(k))[i])) return static_cast<int>(k);
  return static_cast<int>(n);
}

RunVerification VerifyRun(const experiment::Config& cfg, const std::vector<double>& time,
                          const experiment::SampleLog& log) {
  const std::unique_ptr<closed_loop::Model> model = experiment::MakeModel(cfg);
  return VerifyRun(cfg, *model, time, log);
}

namespace {

/// pre: what the recorder computed with the channels (VerifyInto), or nullptr.
RunVerification Verify(const experiment::Config& cfg, const closed_loop::Model& model, const std::vector<double>& time,
                       const experiment::SampleLog& log, bool figures, const experiment::CertifiedSamples* pre) {
  namespace ch = closed_loop::channel;
  const int N = model.size();
  if (log.state_size != N) throw std::invalid_argument("VerifyRun: the log's states are not those of the model");
  const double margin_coefficient = model.certificate().margin_coefficient;
  const solver::SolverOptions so = experiment::MakeSolverOptions(cfg, model);
  Vec atol(N);
  for (int i = 0; i < N; ++i)  // the held inputs (after the integrated states) are not integrated: no atol
    atol(i) = so.atol.size() == 1 ? so.atol[0] : i < static_cast<int>(so.atol.size()) ? so.atol[i] : 0.0;

  RunVerification out;
  int n = FiniteSamples(log, time.size());
  for (const std::string& name : CheckNames()) {
    CheckResult c;
    c.name = name;
    out.checks.push_back(c);
  }
  CheckResult &identity = out.checks[0], &rate = out.checks[1], &margin = out.checks[2], &monotone = out.checks[3],
              &balance = out.checks[4], &derivative = out.checks[5], &logged = out.checks[6];
  identity.worst_what = "|V' - (dissipation + defect)| / |dissipation + defect|";
  // The checks the theorem makes (the others hold for any loop: V is the integral of V', the
  // stored states solve the stored loop, the log is what the model gives).
  identity.theorem = rate.theorem = margin.theorem = monotone.theorem = true;
  out.outside_theory = model.outside_theory();
  rate.worst_what = "max V' (1/s units of V)";
  margin.worst_what = "max V' + margin_coefficient |y|^2";
  monotone.worst_what = "max (V_k+1 - V_k) / V_0";
  balance.worst_what = "max |dV - Simpson| / tolerance";
  derivative.worst_what = "max |finite difference - f| / tolerance";
  logged.worst_what = "max relative difference of logged V, claimed V'";
  rate.worst = margin.worst = -std::numeric_limits<double>::infinity();
  if (n == 0) return out;

  // The stored states are read in place (column k is z_k); f_k goes into one N x n matrix
  // (std::vector<Vec> per sample was 2 allocations per sample), unless the recorder computed it
  // (and V, D, |y|^2) with the channels: the same evaluations of the law at the same states, bit
  // for bit (closed_loop::Model::CalcChannelsCertified).
  const Eigen::Map<const Eigen::MatrixXd> z(log.states.data(), N, n);
  const bool recorded = pre != nullptr && pre->samples >= n && pre->f.size() == log.states.size() &&
                        pre->V.size() >= static_cast<size_t>(n) && pre->claimed.size() >= static_cast<size_t>(n) &&
                        pre->margin_norm2.size() >= static_cast<size_t>(n);
  std::vector<double> f_buffer(recorded ? 0 : static_cast<size_t>(N) * n);
  const Eigen::Map<const Eigen::MatrixXd> f(recorded ? pre->f.data() : f_buffer.data(), N, n);
  std::vector<double> V(n), Vd(n), D(n);
  std::vector<double> Y2(n);
  for (int k = 0; k < n; ++k) {
    if (recorded) {
      V[k] = pre->V[k];
      if (!std::isfinite(V[k]) || !f.col(k).allFinite()) {
        n = k;
        break;
      }
      Vd[k] = model.CalcLyapunovRate(time[k], z.col(k).data(), f.col(k).data());  // Certify's rate
      D[k] = pre->claimed[k];
      Y2[k] = pre->margin_norm2[k];
      continue;
    }
    const closed_loop::CertificateSample c =
        model.Certify(time[k], z.col(k).data(), f_buffer.data() + static_cast<size_t>(k) * N);
    V[k] = c.V;
    if (!std::isfinite(V[k]) || !f.col(k).allFinite()) {  // the state is finite, but not usable
      n = k;
      break;
    }
    Vd[k] = c.rate;
    D[k] = c.claimed();
    Y2[k] = c.margin_norm2;
  }
  // Rounding: V' is a sum of terms that cancel down to D (for a law with V' = -kd |q'|^2, D is
  // exactly 0 at rest while the terms are not), so its rounding error scales with the run's
  // rates, not with |D_k| alone: the floor is 1e-12 of the largest |D| of the run.
  double D_max = 0.0;
  for (int k = 0; k < n; ++k) D_max = std::max(D_max, std::fabs(D[k]));
  const double floor = 1e-12 * D_max + 1e-300;
  for (int k = 0; k < n; ++k) {
    const double scale = std::fabs(D[k]) + floor;
    const double res = std::fabs(Vd[k] - D[k]) / scale;
    Record(identity, res <= 1e-8, res, time[k]);
    const double round = 1e-9 * scale;
    Record(rate, Vd[k] <= round, Vd[k], time[k]);
    // The margin can be the identity itself (transpose_jacobian_adaptive: D = -kd |q'|^2 exactly):
    // the identity's rounding tolerance.
    Record(margin, Vd[k] <= -margin_coefficient * Y2[k] + 1e-8 * scale, Vd[k] + margin_coefficient * Y2[k], time[k]);
    const double lv = std::fabs(log.channel(k)[ch::kV] - V[k]) / (std::fabs(V[k]) + 1e-300);
    const double ld = std::fabs(log.channel(k)[ch::kVRateClaimed] - D[k]) / scale;
    Record(logged, lv <= 1e-9 && ld <= 1e-9, std::max(lv, ld), time[k]);
  }
  out.samples = n;
  if (n == 0) return out;
  out.worst_identity_rel = identity.worst;
  out.max_V_rate = rate.worst;

  // nu_i, the bound on the integration noise of state i (see the header): relative to the
  // largest magnitude of its block over the run, as the global error was measured.
  Vec zmax = Vec::Zero(N), nu(N);  // max_k |z_i(k)|, in one pass over the states
  for (int k = 0; k < n; ++k)
    for (int i = 0; i < N; ++i) zmax(i) = std::max(zmax(i), std::fabs(z(i, k)));
  for (const closed_loop::Slice& b : model.blocks()) {
    double m = 0.0;
    for (int i = 0; i < b.size; ++i) m = std::max(m, zmax(b.offset + i));
    for (int i = 0; i < b.size; ++i) nu(b.offset + i) = kNoiseFactor * (cfg.solver.rtol * m + atol(b.offset + i));
  }

  // eps_k, the effect of the integration noise on V, from the full gradient: computed only where
  // a check needs it. Before that, a check tries the lower bound of the header,
  // |∂V/∂z · (s ∘ nu)| <= eps_k, with s the signs of the last gradient computed (one
  // directional derivative); what passes with it passes with eps_k.
  std::vector<double> eps(n, -1.0), lower(n, -1.0);
  Vec grad(N + 1), dir(N);
  bool have_dir = false;
  auto noise = [&](int k) {
    if (eps[k] < 0.0) {
      model.CalcLyapunovGradient(time[k], z.col(k).data(), grad.data());
      double e = 0.0;
      for (int i = 0; i < N; ++i) e += std::fabs(grad(i)) * nu(i);
      eps[k] = e;
      for (int i = 0; i < N; ++i) dir(i) = grad(i) < 0.0 ? -nu(i) : nu(i);
      have_dir = true;
    }
    return eps[k];
  };
  auto noise_lower = [&](int k) {  // (1 - kLowerRounding) |∂V/∂z · (s ∘ nu)|, or eps_k if known
    if (eps[k] >= 0.0) return eps[k];
    if (!have_dir) return noise(k);
    if (lower[k] < 0.0)
      lower[k] = (1.0 - kLowerRounding) * std::fabs(model.CalcLyapunovDirectional(time[k], z.col(k).data(), dir.data()));
    return lower[k];
  };

  // Events (experiment/events.h): samples in different segments have an event between them,
  // where f (and, with a payload, V) jumps: no window that straddles one is judged.
  const closed_loop::Slice* segment_block = model.block("segment");
  const int seg = segment_block != nullptr && segment_block->discrete ? segment_block->offset : -1;
  auto straddles = [&](int a, int b) { return seg >= 0 && z(seg, a) != z(seg, b); };

  monotone.worst = 0.0;
  for (int k = 0; k + 1 < n; ++k) {
    if (straddles(k, k + 1)) {
      ++monotone.across_events;
      continue;
    }
    const double rise = V[k + 1] - V[k];
    out.max_V_increase_rel = std::max(out.max_V_increase_rel, rise / V[0]);
    const bool ok = rise <= 0.0 || rise <= noise_lower(k) + noise_lower(k + 1) || rise <= noise(k) + noise(k + 1);
    Record(monotone, ok, rise / V[0], time[k]);
  }

  // Quadrature-error estimates |S - T| vanish where the integrand has an inflection point; the
  // largest estimate over the window and its two neighbours is used instead.
  std::vector<double> vdiff(n, 0.0), h6(n, 0.0);  // |S - T| of V' on [t_k-1, t_k+1], at k; h / 6
  for (int k = 1; k + 1 < n; ++k) {
    const double h = 0.5 * (time[k + 1] - time[k - 1]);
    h6[k] = h / 6.0;
    vdiff[k] = h6[k] * std::fabs(Vd[k - 1] - 2.0 * Vd[k] + Vd[k + 1]);  // |S - T|
  }
  // The same of f, column k (1 <= k < n - 1), for the windows k - 1, k, k + 1 at hand.
  Eigen::Matrix<double, Eigen::Dynamic, 3> fdiff_cache(N, 3);
  int fdiff_at[3] = {-1, -1, -1};
  auto fdiff = [&](int k) {
    if (fdiff_at[k % 3] != k) {
      for (int i = 0; i < N; ++i) fdiff_cache(i, k % 3) = h6[k] * std::fabs(f(i, k - 1) - 2.0 * f(i, k) + f(i, k + 1));
      fdiff_at[k % 3] = k;
    }
    return fdiff_cache.col(k % 3).data();
  };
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
    for (int i = closed_loop::kQdot; i < closed_loop::kQdot + 2; ++i) {
      const double bend = std::fabs(z(i, k + 1) - 2.0 * z(i, k) + z(i, k - 1));
      const double move = std::fabs(z(i, k + 1) - z(i, k)) + std::fabs(z(i, k) - z(i, k - 1));
      if (bend > kUnresolved * move && bend > 2.0 * nu(i)) smooth[k] = 0;
    }
  // A window across an event is not judged, nor are its neighbours (their error estimates
  // would borrow its jump).
  std::vector<char> across(n, 0);
  for (int k = 1; k + 1 < n; ++k)
    if (straddles(k - 1, k + 1)) across[k] = 1, smooth[k] = 0;
  // In a run that stopped early (a blow-up), the last window has no forward neighbour to
  // show that it is resolved: it is skipped.
  const bool stopped_early = n < static_cast<int>(time.size());
  auto resolved = [&](int k) {
    if (k + 2 > n - 1 && stopped_early) return false;
    return smooth[k] && (k - 1 < 1 || smooth[k - 1]) && (k + 2 > n - 1 || smooth[k + 1]);
  };

  // A window that fails balance or derivative is re-integrated (see the header): it is a
  // quadrature error, not a violation, if the solution from the stored z_k-1 reaches the stored
  // z_k+1 within K_r 2 nu and, for balance, V's change over it equals the composite Simpson rule
  // of V' on its M sub-intervals within K_b times that rule's own error estimate.
  Reintegration again(model, so);
  int shot = -1;  // the window `again` holds
  auto reaches = [&](int k) {
    if (shot != k && !again.Run(time[k - 1], z.col(k - 1).data(), time[k + 1])) return false;
    shot = k;
    return ((again.z[kReintegrationPoints] - z.col(k + 1)).cwiseAbs().array() <= kReintegrationSafety * 2.0 * nu.array()).all();
  };
  auto balances = [&](int k) {
    if (!reaches(k)) return false;
    const int M = kReintegrationPoints;
    const double h = (time[k + 1] - time[k - 1]) / M;
    double S = 0.0, T = 0.0;  // composite Simpson on M sub-intervals, trapezoid on M/2 of twice the width
    for (int j = 0; j + 2 <= M; j += 2) {
      S += h / 3.0 * (again.Vd[j] + 4.0 * again.Vd[j + 1] + again.Vd[j + 2]);
      T += h * (again.Vd[j] + again.Vd[j + 2]);
    }
    const double err = std::fabs(again.V[M] - again.V[0] - S);
    return err <= kBalanceSafety * std::fabs(S - T) + 1e-12 * (std::fabs(again.V[0]) + std::fabs(again.V[M]));
  };

  for (int k = 1; k + 1 < n; ++k) {  // the window [t_k-1, t_k+1]
    if (!resolved(k)) {
      ++(across[k] ? balance.across_events : balance.unresolved);
      continue;
    }
    const double h = 0.5 * (time[k + 1] - time[k - 1]);
    const double S = h / 3.0 * (Vd[k - 1] + 4.0 * Vd[k] + Vd[k + 1]);
    const double err = std::fabs(V[k + 1] - V[k - 1] - S);
    double tol = kBalanceSafety * local_max(k, [&](int j) { return vdiff[j]; });
    if (err > tol) {
      // With the lower bounds the tolerance is no larger and the reported ratio no smaller than
      // with eps: when the window passes with them and that ratio is not above the worst so far,
      // eps changes neither the verdict nor the worst.
      const double low = tol + (noise_lower(k - 1) + noise_lower(k + 1));
      if (err <= low && err / (low + 1e-300) <= balance.worst) {
        Record(balance, true, 0.0, time[k]);
        continue;
      }
      tol += noise(k - 1) + noise(k + 1);
    }
    if (err > tol && balances(k)) {
      ++balance.reintegrated;
      continue;
    }
    Record(balance, err <= tol, err / (tol + 1e-300), time[k]);
  }

  for (int k = 1; k + 1 < n; ++k) {
    if (!resolved(k)) {
      ++(across[k] ? derivative.across_events : derivative.unresolved);
      continue;
    }
    const double h = 0.5 * (time[k + 1] - time[k - 1]);
    // A state whose e / tol is surely below the worst so far cannot change the reported worst:
    // its division is skipped (e < w tol (1 - 1e-12) implies e / tol <= w after rounding).
    const double w = derivative.worst * (1.0 - 1e-12);
    const double* d0 = fdiff(k);
    const double* dm = k - 1 >= 1 ? fdiff(k - 1) : d0;  // d0 again: max(a, a) = a
    const double* dp = k + 2 < n ? fdiff(k + 1) : d0;
    double worst = 0.0;
    bool ok = true;
    for (int i = 0; i < N; ++i) {
      const double est = std::max(std::max(d0[i], dm[i]), dp[i]);
      // (z_k+1 - z_k-1) / 2h against the Simpson mean of f over [t_k-1, t_k+1].
      const double S = h / 3.0 * (f(i, k - 1) + 4.0 * f(i, k) + f(i, k + 1));
      const double e = std::fabs(z(i, k + 1) - z(i, k - 1) - S);
      const double tol = kDerivativeSafety * est + 2.0 * nu(i) + 1e-12 * std::fabs(S);
      ok = ok && e <= tol;
      const double t = tol + 1e-300;
      if (!(e < w * t)) worst = std::max(worst, e / t);
    }
    if (!ok && reaches(k)) {
      ++derivative.reintegrated;
      continue;
    }
    Record(derivative, ok, worst, time[k]);
  }

  if (figures) experiment::CalcFiguresOfMerit(cfg, model, time, log, n, &out.stats);
  return out;
}

}  // namespace

RunVerification VerifyRun(const experiment::Config& cfg, const closed_loop::Model& model,
                          const std::vector<double>& time, const experiment::SampleLog& log) {
  return Verify(cfg, model, time, log, true, nullptr);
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
  // The verdict only: the figures of merit (RunVerification::stats) are the run's own here.
  const std::unique_ptr<closed_loop::Model> model = experiment::MakeModel(cfg);
  const RunVerification v = Verify(cfg, *model, r->time, r->log, false, &r->certified);
  if (v.samples == 0) {  // nothing to verify (e.g. the run stopped at t = 0)
    r->summary.verified = -1;
    return;
  }
  r->summary.verified = v.pass() ? 1 : 0;
  r->summary.failed_checks.clear();
  for (const CheckResult& c : v.checks)  // outside the theory, the theorem's checks are reported, not failed
    if (!c.pass && !(v.outside_theory && c.theorem))
      r->summary.failed_checks += (r->summary.failed_checks.empty() ? "" : ",") + c.name;
  r->summary.identity_residual = v.worst_identity_rel;
  r->summary.max_V_rate = v.max_V_rate;
}

}  // namespace atc::analysis
