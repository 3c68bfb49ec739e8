#include "atc/analysis/verification.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>

#include "held_inputs.h"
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

/// The checks of the stored samples, in report order ("complete" is added by JudgeCompleteness).
constexpr Check kSampleChecks[] = {Check::kIdentity, Check::kRate,       Check::kMargin, Check::kMonotone,
                                   Check::kBalance,  Check::kDerivative, Check::kLogged};

/// A check before it has judged anything: its name, what its worst value measures, whether it is
/// one of the theorem's (identity, rate, margin, monotone: the others hold for any loop, since V is
/// the integral of V', the stored states solve the stored loop and the log is what the model gives).
CheckResult MakeCheck(Check id) {
  CheckResult c;
  c.id = id;
  c.name = CheckName(id);
  switch (id) {
    case Check::kIdentity:
      c.worst_what = "|V' - (dissipation + defect)| / |dissipation + defect| (tolerance 1e-8)";
      c.theorem = true;
      break;
    case Check::kRate:
      c.worst_what = "max V' (1/s units of V; must be <= 1e-9 (|D| + rho), rounding)";
      c.theorem = true;
      c.worst = -std::numeric_limits<double>::infinity();
      break;
    case Check::kMargin:
      c.worst_what = "max V' + margin_coefficient |y|^2 (must be <= 1e-8 (|D| + rho), rounding)";
      c.theorem = true;
      c.worst = -std::numeric_limits<double>::infinity();
      break;
    case Check::kMonotone:
      c.worst_what = "max (V_k+1 - V_k) / V_0 (must be <= the noise bound (eps_k + eps_k+1) / V_0)";
      c.theorem = true;
      break;
    case Check::kBalance:
      c.worst_what = "max |dV - Simpson| / tolerance (1 = at the tolerance)";
      break;
    case Check::kDerivative:
      c.worst_what = "max |finite difference - f| / tolerance (1 = at the tolerance)";
      break;
    case Check::kLogged:
      c.worst_what = "max relative difference of logged V, claimed V' (tolerance 1e-9)";
      break;
    case Check::kSegments:
      c.worst_what = "max |segment change - the updates the /config schedules| over the intervals that disagree";
      break;
    case Check::kHeld:
      c.worst_what = "max |held value - what the law gives at its event| / tolerance";
      break;
    case Check::kComplete:
      c.worst_what = "samples missing or not usable, of those the run's status and t_end imply";
      break;
  }
  return c;
}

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

/// The samples a run's checks share, built once: the stored states z_k read in place, f_k, V_k,
/// V'_k, D_k and |y_k|^2 (recomputed, or the recorder's for VerifyResult), the rounding floor rho,
/// the noise bounds nu_i, and the guards that decide which windows are judged (events and the
/// resolution guard). Everything here is what the header's notation names.
class RunSamples {
 public:
  /// pre: what the recorder computed with the channels (VerifyResult), or nullptr.
  RunSamples(const experiment::Config& cfg, const closed_loop::Model& model, const std::vector<double>& time,
             const experiment::SampleLog& log, const experiment::CertifiedSamples* pre)
      : model(model), time(time), log(log), N(model.size()), n(FiniteSamples(log, time.size())),
        so(experiment::MakeSolverOptions(cfg, model)), recorded_(Recorded(pre, log, n)),
        f_buffer_(recorded_ ? 0 : static_cast<size_t>(N) * n),
        z(log.states.data(), N, n),
        f(recorded_ ? pre->f.data() : f_buffer_.data(), N, n) {
    if (n == 0) return;
    Evaluate(pre);
    if (n == 0) return;
    // Rounding: V' is a sum of terms that cancel down to D (for a law with V' = -kd |q'|^2, D is
    // exactly 0 at rest while the terms are not), so its rounding error scales with the run's
    // rates, not with |D_k| alone: the floor is 1e-12 of the largest |D| of the run.
    double D_max = 0.0;
    for (int k = 0; k < n; ++k) D_max = std::max(D_max, std::fabs(D[k]));
    floor = 1e-12 * D_max + 1e-300;
    NoiseBounds(cfg);
    Guards();
  }
  RunSamples(const RunSamples&) = delete;
  RunSamples& operator=(const RunSamples&) = delete;

  /// |D_k| + rho: the scale of the rounding tolerances at sample k.
  double scale(int k) const { return std::fabs(D[k]) + floor; }
  /// Samples in different segments have an event between them (experiment/events.h), where f
  /// (and, with a payload, V) jumps.
  bool straddles(int a, int b) const { return seg >= 0 && z(seg, a) != z(seg, b); }
  /// Whether the window [t_k-1, t_k+1] is judged by balance and derivative: it and its two
  /// neighbours are resolved and free of events (the quadrature-error estimates borrow from the
  /// neighbours), and it is not the last window of a run that stopped early (a blow-up), which has
  /// no forward neighbour to show that it is resolved.
  bool resolved(int k) const {
    if (k + 2 > n - 1 && stopped_early) return false;
    return smooth[k] && (k - 1 < 1 || smooth[k - 1]) && (k + 2 > n - 1 || smooth[k + 1]);
  }
  /// The largest of get(j) over the window k and its two neighbours: quadrature-error estimates
  /// |S - T| vanish where the integrand has an inflection point.
  template <typename Get>
  auto local_max(int k, Get get) const {
    auto m = get(k);
    if (k - 1 >= 1) m = Max(m, get(k - 1));
    if (k + 2 < n) m = Max(m, get(k + 1));
    return m;
  }

  /// eps_k, the effect of the integration noise on V, from the full gradient: computed only where
  /// a check needs it.
  double noise(int k) {
    if (eps_[k] < 0.0) {
      model.CalcLyapunovGradient(time[k], z.col(k).data(), grad_.data());
      double e = 0.0;
      for (int i = 0; i < N; ++i) e += std::fabs(grad_(i)) * nu(i);
      eps_[k] = e;
      for (int i = 0; i < N; ++i) dir_(i) = grad_(i) < 0.0 ? -nu(i) : nu(i);
      have_dir_ = true;
    }
    return eps_[k];
  }
  /// The lower bound of the header, (1 - kLowerRounding) |∂V/∂z · (s ∘ nu)| <= eps_k, with s the
  /// signs of the last gradient computed (one directional derivative), or eps_k if known: what
  /// passes with it passes with eps_k.
  double noise_lower(int k) {
    if (eps_[k] >= 0.0) return eps_[k];
    if (!have_dir_) return noise(k);
    if (lower_[k] < 0.0)
      lower_[k] = (1.0 - kLowerRounding) * std::fabs(model.CalcLyapunovDirectional(time[k], z.col(k).data(), dir_.data()));
    return lower_[k];
  }

  const closed_loop::Model& model;
  const std::vector<double>& time;
  const experiment::SampleLog& log;
  const int N;                  ///< the state's width
  int n = 0;                    ///< samples judged: finite, with a finite V and f
  const solver::SolverOptions so;

 private:
  const bool recorded_;            // f, V, D, |y|^2 are the recorder's (VerifyResult)
  std::vector<double> f_buffer_;   // f_k, unless recorded

 public:
  // The stored states are read in place (column k is z_k); f_k goes into one N x n matrix
  // (std::vector<Vec> per sample was 2 allocations per sample), unless the recorder computed it
  // (and V, D, |y|^2) with the channels: the same evaluations of the law at the same states, bit
  // for bit (closed_loop::Model::CalcChannelsCertified).
  const Eigen::Map<const Eigen::MatrixXd> z;  ///< column k is z_k
  const Eigen::Map<const Eigen::MatrixXd> f;  ///< column k is f(t_k, z_k)
  bool stopped_early = false;   ///< fewer usable samples than the grid (the run stopped, or a bad sample)
  std::vector<double> V, Vd, D, Y2;     ///< V_k, V'_k by AD, D_k (claimed), |y_k|^2
  double floor = 0.0;                   ///< rho
  Vec nu;                               ///< the noise bound of each state
  int seg = -1;                         ///< the offset of the `segment` block, or -1
  std::vector<char> smooth;             ///< window k is resolved (and not across an event)
  std::vector<char> across;             ///< window k straddles an event
  std::vector<double> vdiff, h6;        ///< |S - T| of V' on [t_k-1, t_k+1], at k; h / 6

 private:
  /// f, V, V', D and |y|^2 at the samples; n shrinks to the first sample whose V or f is not finite.
  static bool Recorded(const experiment::CertifiedSamples* pre, const experiment::SampleLog& log, int n) {
    return pre != nullptr && pre->samples >= n && pre->f.size() == log.states.size() &&
           pre->V.size() >= static_cast<size_t>(n) && pre->claimed.size() >= static_cast<size_t>(n) &&
           pre->margin_norm2.size() >= static_cast<size_t>(n);
  }
  void Evaluate(const experiment::CertifiedSamples* pre) {
    V.assign(n, 0.0), Vd.assign(n, 0.0), D.assign(n, 0.0), Y2.assign(n, 0.0);
    for (int k = 0; k < n; ++k) {
      if (recorded_) {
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
          model.Certify(time[k], z.col(k).data(), f_buffer_.data() + static_cast<size_t>(k) * N);
      V[k] = c.V;
      if (!std::isfinite(V[k]) || !f.col(k).allFinite()) {  // the state is finite, but not usable
        n = k;
        break;
      }
      Vd[k] = c.rate;
      D[k] = c.claimed();
      Y2[k] = c.margin_norm2;
    }
  }

  /// nu_i, the bound on the integration noise of state i (see the header): relative to the
  /// largest magnitude of its block over the run, as the global error was measured.
  void NoiseBounds(const experiment::Config& cfg) {
    Vec atol(N);
    for (int i = 0; i < N; ++i)  // the held inputs (after the integrated states) are not integrated: no atol
      atol(i) = so.atol.size() == 1 ? so.atol[0] : i < static_cast<int>(so.atol.size()) ? so.atol[i] : 0.0;
    Vec zmax = Vec::Zero(N);  // max_k |z_i(k)|, in one pass over the states
    nu.resize(N);
    for (int k = 0; k < n; ++k)
      for (int i = 0; i < N; ++i) zmax(i) = std::max(zmax(i), std::fabs(z(i, k)));
    for (const closed_loop::Slice& b : model.blocks()) {
      double m = 0.0;
      for (int i = 0; i < b.size; ++i) m = std::max(m, zmax(b.offset + i));
      for (int i = 0; i < b.size; ++i) nu(b.offset + i) = kNoiseFactor * (cfg.solver.rtol * m + atol(b.offset + i));
    }
    eps_.assign(n, -1.0);
    lower_.assign(n, -1.0);
    grad_.resize(N + 1);
    dir_.resize(N);
  }

  /// The events and the resolution guard of the header, and the quadrature-error estimates of V'.
  void Guards() {
    seg = model.segment_offset();
    vdiff.assign(n, 0.0), h6.assign(n, 0.0);
    for (int k = 1; k + 1 < n; ++k) {
      const double h = 0.5 * (time[k + 1] - time[k - 1]);
      h6[k] = h / 6.0;
      vdiff[k] = h6[k] * std::fabs(Vd[k - 1] - 2.0 * Vd[k] + Vd[k + 1]);  // |S - T|
    }
    // Resolution guard: the stored q' bends by as much as it moves across [t_k-1, t_k+1]. It looks
    // at the stored states, not at f, so that a single inconsistent sample (whose f jumps while the
    // stored q' stays smooth) is still judged.
    smooth.assign(n, 1);
    for (int k = 1; k + 1 < n; ++k)
      for (int i = closed_loop::kQdot; i < closed_loop::kQdot + 2; ++i) {
        const double bend = std::fabs(z(i, k + 1) - 2.0 * z(i, k) + z(i, k - 1));
        const double move = std::fabs(z(i, k + 1) - z(i, k)) + std::fabs(z(i, k) - z(i, k - 1));
        if (bend > kUnresolved * move && bend > 2.0 * nu(i)) smooth[k] = 0;
      }
    // A window across an event is not judged, nor are its neighbours (their error estimates
    // would borrow its jump).
    across.assign(n, 0);
    for (int k = 1; k + 1 < n; ++k)
      if (straddles(k - 1, k + 1)) across[k] = 1, smooth[k] = 0;
    stopped_early = n < static_cast<int>(time.size());
  }

  std::vector<double> eps_, lower_;  // eps_k and its lower bound, -1 until computed
  Vec grad_, dir_;
  bool have_dir_ = false;
};

/// The re-integration of the windows that fail balance or derivative (see the header), shared by
/// the two checks: the last window integrated is kept, so a window both checks ask about is
/// integrated once.
class WindowReintegration {
 public:
  explicit WindowReintegration(const RunSamples& s) : s_(s), again_(s.model, s.so) {}
  /// The solution from the stored z_k-1 reaches the stored z_k+1 within K_r 2 nu.
  bool Reaches(int k) {
    if (shot_ != k && !again_.Run(s_.time[k - 1], s_.z.col(k - 1).data(), s_.time[k + 1])) return false;
    shot_ = k;
    return ((again_.z[kReintegrationPoints] - s_.z.col(k + 1)).cwiseAbs().array() <=
            kReintegrationSafety * 2.0 * s_.nu.array())
        .all();
  }
  /// Reaches(k), and V's change along the solution equals the composite Simpson rule of V' on its
  /// M sub-intervals within K_b times that rule's own error estimate.
  bool Balances(int k) {
    if (!Reaches(k)) return false;
    const int M = kReintegrationPoints;
    const double h = (s_.time[k + 1] - s_.time[k - 1]) / M;
    double S = 0.0, T = 0.0;  // composite Simpson on M sub-intervals, trapezoid on M/2 of twice the width
    for (int j = 0; j + 2 <= M; j += 2) {
      S += h / 3.0 * (again_.Vd[j] + 4.0 * again_.Vd[j + 1] + again_.Vd[j + 2]);
      T += h * (again_.Vd[j] + again_.Vd[j + 2]);
    }
    const double err = std::fabs(again_.V[M] - again_.V[0] - S);
    return err <= kBalanceSafety * std::fabs(S - T) + 1e-12 * (std::fabs(again_.V[0]) + std::fabs(again_.V[M]));
  }

 private:
  const RunSamples& s_;
  Reintegration again_;
  int shot_ = -1;  // the window again_ holds
};

// ---- The checks, one function each (the header states what each judges and its tolerance).

/// identity: |V'_k - D_k| <= 1e-8 (|D_k| + rho).
CheckResult CheckIdentity(const RunSamples& s) {
  CheckResult c = MakeCheck(Check::kIdentity);
  for (int k = 0; k < s.n; ++k) {
    const double res = std::fabs(s.Vd[k] - s.D[k]) / s.scale(k);
    Record(c, res <= 1e-8, res, s.time[k]);
  }
  c.judged = s.n;
  c.ratio = c.worst / 1e-8;
  return c;
}

/// rate: V'_k <= 1e-9 (|D_k| + rho).
CheckResult CheckRate(const RunSamples& s) {
  CheckResult c = MakeCheck(Check::kRate);
  for (int k = 0; k < s.n; ++k) Record(c, s.Vd[k] <= 1e-9 * s.scale(k), s.Vd[k], s.time[k]);
  c.judged = s.n;
  return c;
}

/// margin: V'_k <= -lambda_min(A) |y_k|^2 + 1e-8 (|D_k| + rho). The margin can be the identity
/// itself (transpose_jacobian_adaptive: D = -kd |q'|^2 exactly): the identity's rounding tolerance.
CheckResult CheckMargin(const RunSamples& s) {
  CheckResult c = MakeCheck(Check::kMargin);
  const double mc = s.model.certificate().margin_coefficient;
  for (int k = 0; k < s.n; ++k)
    Record(c, s.Vd[k] <= -mc * s.Y2[k] + 1e-8 * s.scale(k), s.Vd[k] + mc * s.Y2[k], s.time[k]);
  c.judged = s.n;
  return c;
}

/// logged: the logged V and claimed rate equal V_k and D_k to 1e-9 relative.
CheckResult CheckLogged(const RunSamples& s) {
  namespace ch = closed_loop::channel;
  CheckResult c = MakeCheck(Check::kLogged);
  for (int k = 0; k < s.n; ++k) {
    const double lv = std::fabs(s.log.channel(k)[ch::kV] - s.V[k]) / (std::fabs(s.V[k]) + 1e-300);
    const double ld = std::fabs(s.log.channel(k)[ch::kVRateClaimed] - s.D[k]) / s.scale(k);
    Record(c, lv <= 1e-9 && ld <= 1e-9, std::max(lv, ld), s.time[k]);
  }
  c.judged = s.n;
  c.ratio = c.worst / 1e-9;
  return c;
}

/// monotone: V_k+1 - V_k <= eps_k + eps_k+1, on the sample pairs that no event separates. Also
/// returns max_k (V_k+1 - V_k) / V_0 over those pairs.
CheckResult CheckMonotone(RunSamples& s, double* max_increase_rel) {
  CheckResult c = MakeCheck(Check::kMonotone);
  for (int k = 0; k + 1 < s.n; ++k) {
    if (s.straddles(k, k + 1)) {
      ++c.across_events;
      continue;
    }
    ++c.judged;
    const double rise = s.V[k + 1] - s.V[k];
    *max_increase_rel = std::max(*max_increase_rel, rise / s.V[0]);
    const bool ok = rise <= 0.0 || rise <= s.noise_lower(k) + s.noise_lower(k + 1) || rise <= s.noise(k) + s.noise(k + 1);
    Record(c, ok, rise / s.V[0], s.time[k]);
  }
  return c;
}

/// balance over [t_k-1, t_k+1]: |V_k+1 - V_k-1 - S| <= K_b |S - T| + eps_k-1 + eps_k+1, or the
/// window re-integrated. The reported ratio is err over that whole tolerance in every window (it
/// was over K_b |S - T| alone where that sufficed, so that the worst of some 10^4 windows of a
/// clean 1 kHz run sat just below 1: 0.999 for the paper run); eps is computed only for a window
/// whose ratio could exceed the worst so far.
CheckResult CheckBalance(RunSamples& s, WindowReintegration& again) {
  CheckResult c = MakeCheck(Check::kBalance);
  for (int k = 1; k + 1 < s.n; ++k) {  // the window [t_k-1, t_k+1]
    if (!s.resolved(k)) {
      ++(s.across[k] ? c.across_events : c.unresolved);
      continue;
    }
    ++c.judged;
    const double h = 0.5 * (s.time[k + 1] - s.time[k - 1]);
    const double S = h / 3.0 * (s.Vd[k - 1] + 4.0 * s.Vd[k] + s.Vd[k + 1]);
    const double err = std::fabs(s.V[k + 1] - s.V[k - 1] - S);
    double tol = kBalanceSafety * s.local_max(k, [&](int j) { return s.vdiff[j]; });
    if (err <= tol) {  // passes; err / tol bounds its ratio, err / (tol + lower bounds) more tightly
      if (err / (tol + 1e-300) > c.worst &&
          err / (tol + s.noise_lower(k - 1) + s.noise_lower(k + 1) + 1e-300) > c.worst)
        Record(c, true, err / (tol + s.noise(k - 1) + s.noise(k + 1) + 1e-300), s.time[k]);
      continue;
    }
    {
      // With the lower bounds the tolerance is no larger and the reported ratio no smaller than
      // with eps: when the window passes with them and that ratio is not above the worst so far,
      // eps changes neither the verdict nor the worst.
      const double low = tol + (s.noise_lower(k - 1) + s.noise_lower(k + 1));
      if (err <= low && err / (low + 1e-300) <= c.worst) {
        Record(c, true, 0.0, s.time[k]);
        continue;
      }
      tol += s.noise(k - 1) + s.noise(k + 1);
    }
    if (err > tol && again.Balances(k)) {
      ++c.reintegrated;
      continue;
    }
    Record(c, err <= tol, err / (tol + 1e-300), s.time[k]);
  }
  c.ratio = c.worst;
  return c;
}

/// derivative per state i over [t_k-1, t_k+1]: |z_k+1 - z_k-1 - S_i| <= K_d |S_i - T_i| + 2 nu_i,
/// or the window re-integrated.
CheckResult CheckDerivative(const RunSamples& s, WindowReintegration& again) {
  CheckResult c = MakeCheck(Check::kDerivative);
  const int N = s.N, n = s.n;
  // |S - T| of f, column k (1 <= k < n - 1), for the windows k - 1, k, k + 1 at hand.
  Eigen::Matrix<double, Eigen::Dynamic, 3> fdiff_cache(N, 3);
  int fdiff_at[3] = {-1, -1, -1};
  auto fdiff = [&](int k) {
    if (fdiff_at[k % 3] != k) {
      for (int i = 0; i < N; ++i)
        fdiff_cache(i, k % 3) = s.h6[k] * std::fabs(s.f(i, k - 1) - 2.0 * s.f(i, k) + s.f(i, k + 1));
      fdiff_at[k % 3] = k;
    }
    return fdiff_cache.col(k % 3).data();
  };
  for (int k = 1; k + 1 < n; ++k) {
    if (!s.resolved(k)) {
      ++(s.across[k] ? c.across_events : c.unresolved);
      continue;
    }
    ++c.judged;
    const double h = 0.5 * (s.time[k + 1] - s.time[k - 1]);
    // A state whose e / tol is surely below the worst so far cannot change the reported worst:
    // its division is skipped (e < w tol (1 - 1e-12) implies e / tol <= w after rounding).
    const double w = c.worst * (1.0 - 1e-12);
    const double* d0 = fdiff(k);
    const double* dm = k - 1 >= 1 ? fdiff(k - 1) : d0;  // d0 again: max(a, a) = a
    const double* dp = k + 2 < n ? fdiff(k + 1) : d0;
    double worst = 0.0;
    bool ok = true;
    for (int i = 0; i < N; ++i) {
      const double est = std::max(std::max(d0[i], dm[i]), dp[i]);
      // (z_k+1 - z_k-1) / 2h against the Simpson mean of f over [t_k-1, t_k+1].
      const double S = h / 3.0 * (s.f(i, k - 1) + 4.0 * s.f(i, k) + s.f(i, k + 1));
      const double e = std::fabs(s.z(i, k + 1) - s.z(i, k - 1) - S);
      const double tol = kDerivativeSafety * est + 2.0 * s.nu(i) + 1e-12 * std::fabs(S);
      ok = ok && e <= tol;
      const double t = tol + 1e-300;
      if (!(e < w * t)) worst = std::max(worst, e / t);
    }
    if (!ok && again.Reaches(k)) {
      ++c.reintegrated;
      continue;
    }
    Record(c, ok, worst, s.time[k]);
  }
  c.ratio = c.worst;
  return c;
}

/// pre: what the recorder computed with the channels (VerifyResult), or nullptr.
RunVerification Verify(const experiment::Config& cfg, const closed_loop::Model& model, const std::vector<double>& time,
                       const experiment::SampleLog& log, bool figures, const experiment::CertifiedSamples* pre) {
  if (log.state_size != model.size()) throw std::invalid_argument("VerifyRun: the log's states are not those of the model");
  RunVerification out;
  out.outside_theory = model.outside_theory();
  for (Check id : kSampleChecks) out.checks.push_back(MakeCheck(id));
  RunSamples s(cfg, model, time, log, pre);
  if (s.n == 0) return out;
  out.check(Check::kIdentity) = CheckIdentity(s);
  out.check(Check::kRate) = CheckRate(s);
  out.check(Check::kMargin) = CheckMargin(s);
  out.check(Check::kLogged) = CheckLogged(s);
  out.samples = s.n;
  out.worst_identity_rel = out.check(Check::kIdentity).worst;
  out.max_V_rate = out.check(Check::kRate).worst;
  // In this order: which lower bounds the noise bound's directional derivative gives depends on
  // the gradients computed before (never the verdicts or the worst values: see the header).
  out.check(Check::kMonotone) = CheckMonotone(s, &out.max_V_increase_rel);
  WindowReintegration again(s);
  out.check(Check::kBalance) = CheckBalance(s, again);
  out.check(Check::kDerivative) = CheckDerivative(s, again);
  if (detail::HasHeldInputs(model)) {  // the held inputs against the event schedule of the /config
    CheckResult segments = MakeCheck(Check::kSegments), held = MakeCheck(Check::kHeld);
    detail::CheckHeldInputs({cfg, model, time, log.states.data(), s.n, s.nu, s.so}, &segments, &held);
    held.ratio = held.worst;
    out.checks.push_back(segments);
    out.checks.push_back(held);
  }
  if (figures) experiment::CalcFiguresOfMerit(cfg, model, time, log, s.n, &out.stats);
  return out;
}

}  // namespace

const char* CheckName(Check id) {
  switch (id) {
    case Check::kIdentity: return "identity";
    case Check::kRate: return "rate";
    case Check::kMargin: return "margin";
    case Check::kMonotone: return "monotone";
    case Check::kBalance: return "balance";
    case Check::kDerivative: return "derivative";
    case Check::kLogged: return "logged";
    case Check::kSegments: return "segments";
    case Check::kHeld: return "held";
    case Check::kComplete: return "complete";
  }
  return "?";
}

const char* OutcomeName(Outcome o) {
  switch (o) {
    case Outcome::kPass: return "pass";
    case Outcome::kFail: return "fail";
    case Outcome::kNotJudged: return "not_judged";
  }
  return "?";
}

const std::vector<std::string>& CheckNames() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> v;
    for (Check id : kSampleChecks) v.push_back(CheckName(id));
    return v;
  }();
  return names;
}

bool RunVerification::failed() const {
  for (const CheckResult& c : checks)
    if (!c.pass && counts(c)) return true;
  return false;
}

Outcome RunVerification::outcome() const {
  if (failed()) return Outcome::kFail;
  if (outside_theory || checks.empty()) return Outcome::kNotJudged;
  for (const CheckResult& c : checks)
    if (c.judged_nothing()) return Outcome::kNotJudged;
  return Outcome::kPass;
}

std::string RunVerification::not_judged_reason() const {
  if (outcome() != Outcome::kNotJudged) return "";
  std::string none;
  for (const CheckResult& c : checks)
    if (c.judged_nothing()) none += (none.empty() ? "" : ", ") + c.name;
  std::string why = outside_theory ? "outside the theory (a sampled camera or a held torque): the theorem's checks are reported, not judged" : "";
  if (!none.empty()) why += (why.empty() ? "" : "; ") + none + " judged nothing";
  return why.empty() ? "no checks" : why;
}

const CheckResult* RunVerification::find(Check id) const {
  for (const CheckResult& c : checks)
    if (c.id == id) return &c;
  return nullptr;
}

const CheckResult& RunVerification::check(const std::string& name) const {
  for (const CheckResult& c : checks)
    if (c.name == name) return c;
  throw std::out_of_range("no check named " + name);
}

const CheckResult& RunVerification::check(Check id) const {
  if (const CheckResult* c = find(id)) return *c;
  throw std::out_of_range(std::string("no check ") + CheckName(id));
}

CheckResult& RunVerification::check(Check id) {
  return const_cast<CheckResult&>(static_cast<const RunVerification&>(*this).check(id));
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
  CheckResult c = MakeCheck(Check::kComplete);
  c.judged = 1;  // the run
  c.worst = std::max(0, implied - v->samples);
  if (v->samples == 0 || v->samples < implied) {  // nothing analysable is no pass either
    c.pass = false;
    c.violations = std::max(1, implied - v->samples);
    c.t_worst = v->samples;
  }
  v->checks.push_back(c);
}

Verdict Judge(const RunVerification& v) {
  Verdict out;
  out.outside_theory = v.outside_theory;
  const Outcome o = v.outcome();
  out.state = o == Outcome::kPass ? Verdict::State::kPass : o == Outcome::kFail ? Verdict::State::kFail : Verdict::State::kNotJudged;
  for (const CheckResult& c : v.checks)  // outside the theory, the theorem's checks are reported, not failed
    if (!c.pass && v.counts(c)) out.failed_checks += (out.failed_checks.empty() ? "" : ",") + c.name;
  out.reason = v.not_judged_reason();
  out.identity_residual = v.worst_identity_rel;
  out.max_V_rate = v.max_V_rate;
  return out;
}

Verdict VerifyResult(const experiment::RunPlan& plan, const experiment::RunResult& r) {
  // The verdict only: the figures of merit (RunVerification::stats) are the run's own here; the
  // plan's model, not made again.
  const RunVerification v = Verify(plan.config, *plan.model, r.time, r.log, false, &r.certified);
  if (v.samples == 0) {  // nothing to verify (e.g. the run stopped at t = 0)
    Verdict none;
    none.state = Verdict::State::kNotJudged;
    none.outside_theory = v.outside_theory;
    none.reason = "no usable sample: nothing judged";
    return none;
  }
  return Judge(v);
}

RunVerification VerifyResultInFull(const experiment::RunPlan& plan, const experiment::RunResult& r) {
  RunVerification v = Verify(plan.config, *plan.model, r.time, r.log, false, &r.certified);
  v.stats = r.summary;
  JudgeCompleteness(ImpliedSamples(r.time, r.summary.ok(), r.summary.t_end), &v);
  return v;
}

const std::vector<std::pair<std::string, std::string>>& VerdictRobustnessFigures() {
  static const std::vector<std::pair<std::string, std::string>> figures = {
      {"V_rate_positive_fraction", "fraction of the samples with V' > 0"},
      {"V_rise_max_rel", "largest rise of V / V(0)"},
      {"ultimate_bound_px", "ultimate bound (max |x - x_d| over the last second, px)"}};
  return figures;
}

}  // namespace atc::analysis
