#include "held_inputs.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <string>

#include "atc/experiment/event_schedule.h"
#include "atc/experiment/simulation.h"

namespace atc::analysis::detail {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
/// The schedule's updates the walk follows at most per stored sample (and at least in all): a
/// /config whose schedule is longer than this is not judged (no pass), rather than walked for hours.
constexpr double kMaxUpdatesPerSample = 1e4;
constexpr double kMinUpdateBudget = 1e8;
constexpr int kMaxKinksPerInterval = 1000;  // a re-integration that finds more gives up (not a pass)
constexpr double kHeldTolerance = 1e-6;     // HeldJudge::Tolerance

/// The offsets of the held blocks (closed_loop/effects.h kHeldBlocks), -1 for a missing one.
struct Offsets {
  explicit Offsets(const closed_loop::Model& m) {
    auto at = [&](const char* name) {
      const closed_loop::Slice* b = m.block(name);
      return b != nullptr && b->discrete ? b->offset : -1;
    };
    x = at("x_held"), x_hat = at("x_hat_at_capture"), xdot = at("xdot_held"), tau = at("tau_held");
    payload = at("payload_mass"), segment = at("segment");
  }
  bool complete() const { return x >= 0 && x_hat >= 0 && xdot >= 0 && tau >= 0 && payload >= 0 && segment >= 0; }
  int x, x_hat, xdot, tau, payload, segment;
};

/// What the schedule puts in the sample interval (t_k-1, t_k] (experiment::SampleShowsUpdate).
struct Interval {
  long updates = 0;
  long deliveries = 0;        ///< frames delivered
  long last_frame = -1;       ///< the last frame delivered (-1: none)
  long ticks = 0;             ///< updates with a torque sample
  double last_tick = kNaN;    ///< the instant of the last one
  bool payload = false;
};

/// The schedule walked along the samples: intervals[k] for k = 1 .. n - 1; false if it is longer
/// than the walk's budget.
bool WalkSchedule(const StoredRun& run, std::vector<Interval>* intervals) {
  experiment::EventSchedule schedule(run.cfg);
  intervals->assign(run.n, Interval{});
  const double budget = std::max(kMinUpdateBudget, kMaxUpdatesPerSample * run.n);
  double walked = 0;
  experiment::ScheduledUpdate u;
  bool have = schedule.Next(&u);
  for (int k = 1; k < run.n; ++k) {
    Interval& in = (*intervals)[k];
    while (have && experiment::SampleShowsUpdate(run.time[k], u.t)) {
      if (++walked > budget) return false;
      ++in.updates;
      if (u.last_frame >= 0) {
        in.deliveries += u.last_frame - u.first_frame + 1;
        in.last_frame = u.last_frame;
      }
      if (u.tick) ++in.ticks, in.last_tick = u.t;
      in.payload = in.payload || u.payload;
      have = schedule.Next(&u);
    }
  }
  return true;
}

/// Counts the kinks (roots of Model::CalcKinks) the loop crosses from (t0, z0) to t1,
/// integrated at 100x tighter tolerances with z0's held inputs: -1 if the solver fails or a stop
/// condition of the law is met first.
class KinkCounter {
 public:
  KinkCounter(const closed_loop::Model& model, const solver::SolverOptions& so) : model_(model), options_(so) {
    options_.rtol /= 100.0;
    for (double& a : options_.atol) a /= 100.0;
  }
  int Count(double t0, const double* z0, double t1) {
    if (!cvode_) {
      system_.Set(model_);
      cvode_ = std::make_unique<solver::CvodeIntegrator>(system_, options_);
    }
    z_.assign(z0, z0 + model_.size());
    system_.SetHeld(z0);
    cvode_->Reset(t0, z_.data(), options_);
    const int stops = static_cast<int>(model_.stops().size());
    for (int kinks = 0; kinks <= kMaxKinksPerInterval;) {
      const solver::AdvanceResult r = cvode_->AdvanceTo(t1, z_.data());
      if (r.kind == solver::AdvanceResult::Kind::kReached) return kinks;
      if (r.kind == solver::AdvanceResult::Kind::kFailure) return -1;
      for (int i = 0; i < stops; ++i)
        if (r.roots[i] != 0) return -1;
      ++kinks;
      cvode_->Restart(r.t, z_.data());
    }
    return -1;
  }

 private:
  const closed_loop::Model& model_;
  solver::SolverOptions options_;
  experiment::ModelSystem system_;
  std::unique_ptr<solver::CvodeIntegrator> cvode_;
  std::vector<double> z_;
};

/// The judge of one run's held inputs: the rules of the header, sample by sample.
class HeldJudge {
 public:
  HeldJudge(const StoredRun& run, CheckResult* segments, CheckResult* held)
      : run_(run), at_(run.model), schedule_(run.cfg), seg_(*segments), held_(*held),
        N_(run.model.size()), nc_(run.model.integrated_size()) {
    for (const char* name : {"x_held", "x_hat_at_capture", "xdot_held", "tau_held"}) {
      const closed_loop::Slice* b = run.model.block(name);
      scale_.push_back(b != nullptr ? b->scale : 1.0);
    }
  }

  void Judge() {
    if (!at_.complete()) {  // not the loop with effects' blocks: nothing this check knows how to judge
      return;
    }
    std::vector<Interval> intervals;
    if (!WalkSchedule(run_, &intervals)) return;  // judged nothing: never a pass
    JudgeFirstSample();
    for (int k = 1; k < run_.n; ++k) {
      JudgeSegment(k, intervals[k]);
      JudgeHeld(k, intervals[k]);
    }
  }

 private:
  const double* z(int k) const { return run_.z + static_cast<size_t>(k) * N_; }
  double t(int k) const { return run_.time[k]; }

  /// Records one held value against what it should be: |value - expected| <= tol (tol = 0: bit
  /// for bit). Returns whether it holds.
  bool Expect(double value, double expected, double tol, int k) {
    const double diff = std::fabs(value - expected);
    const bool ok = diff <= tol;
    const double ratio = ok && diff == 0.0 ? 0.0 : diff / (tol + 1e-300);
    if (!ok) sample_ok_ = false;
    if (ratio > held_.worst) held_.worst = ratio, held_.t_worst = t(k);
    return ok;
  }
  void EndSample() {
    ++held_.judged;
    if (!sample_ok_) ++held_.violations, held_.pass = false;
    sample_ok_ = true;
  }

  /// The tolerance of a held value recomputed from a sample: the stored sample at an event and
  /// the state the event used can differ by the interpolant of one step at its end and of the next
  /// at its start (rounding-level: measured at most 1.2e-9 N m and 8.5e-11 px over the held runs of
  /// tests/verdicts/make_corpus.sh). kHeldTolerance of the block's magnitude (|value| + its
  /// scale: 1000 px, 100 N m), about 10^5 times those.
  double Tolerance(double expected, int block) const { return kHeldTolerance * (std::fabs(expected) + scale_[block]); }
  void Capture(int k, double* out) const { run_.model.CalcCapture(t(k), z(k), out); }

  /// Frame j as Events captures it, from the stored sample at its capture time: false if that
  /// time is no sample time. x, x_hat and their tolerances (2 each).
  bool Frame(long j, double* x, double* x_hat, double* tol_x, double* tol_x_hat) {
    const double c = schedule_.CaptureTime(j);
    const double m_real = std::round(c * run_.cfg.output.rate_hz);
    if (!(m_real >= 0.0 && m_real < run_.n)) return false;
    const int m = static_cast<int>(m_real);
    if (t(m) != c) return false;
    double cap[4];
    Capture(m, cap);
    for (int a = 0; a < 2; ++a) {
      x[a] = cap[a] + schedule_.PixelNoise(j, a);
      x_hat[a] = cap[2 + a];
      tol_x[a] = Tolerance(x[a], kX);
      tol_x_hat[a] = Tolerance(x_hat[a], kXHat);
    }
    return true;
  }
  /// A frame's x against its held value: rounded to whole pixels with camera.quantize.
  bool ExpectFrameX(double held, double x, double tol, int k) {
    if (!schedule_.quantize()) return Expect(held, x, tol, k);
    // Whole pixels: the rounding of a value within tol of x (either side of a half pixel).
    const bool whole = held == std::round(held);
    if (held == std::round(x)) return Expect(held, held, 0.0, k);
    return Expect(held, x, whole ? 0.5 + tol : tol, k);
  }

  void JudgeFirstSample() {
    // Sample 0 (experiment::Events::Start): frame 0 held (with its noise, rounded), x^ at t = 0,
    // no difference yet, the law's torque at z_0, the payload if it is on from the start.
    double cap[4];
    Capture(0, cap);
    const double* z0 = z(0);
    for (int a = 0; a < 2; ++a) {
      double x = cap[a];
      if (schedule_.camera_sampled()) {
        x += schedule_.PixelNoise(0, a);
        if (schedule_.quantize()) x = std::round(x);
      }
      Expect(z0[at_.x + a], x, 0.0, 0);
      Expect(z0[at_.x_hat + a], cap[2 + a], 0.0, 0);
      Expect(z0[at_.xdot + a], 0.0, 0.0, 0);
    }
    double tau[2];
    run_.model.CalcCommandedTorque(t(0), z0, tau);
    for (int a = 0; a < 2; ++a) Expect(z0[at_.tau + a], tau[a], 0.0, 0);
    Expect(z0[at_.payload], schedule_.payload_at_start() ? schedule_.payload_mass() : 0.0, 0.0, 0);
    EndSample();
    const double s0 = z0[at_.segment];
    ++seg_.judged;
    if (s0 != 0.0) RecordSegment(false, std::fabs(s0), 0);
  }

  void RecordSegment(bool ok, double unexplained, int k) {
    if (!ok) ++seg_.violations, seg_.pass = false;
    if (unexplained > seg_.worst) seg_.worst = unexplained, seg_.t_worst = t(k);
  }

  /// The segment count across (t_k-1, t_k] against the updates the schedule puts there, and the
  /// kinks the switching functions allow.
  void JudgeSegment(int k, const Interval& in) {
    ++seg_.judged;
    const double s0 = z(k - 1)[at_.segment], s1 = z(k)[at_.segment];
    if (s1 != std::floor(s1) || s1 < 0.0) return RecordSegment(false, std::fabs(s1 - std::floor(s1)) + (s1 < 0 ? -s1 : 0), k);
    const double extra = s1 - s0 - static_cast<double>(in.updates);  // increments the schedule does not explain
    if (extra == 0.0) return;
    if (extra < 0.0 || run_.model.kink_count() == 0) return RecordSegment(false, std::fabs(extra), k);
    // Kinks: an interval with a scheduled update straddles an event anyway (its windows are not
    // judged, whatever its count); one without needs as many kinks as it counts.
    if (in.updates > 0) return;
    if (extra <= SwitchingChanges(k, false)) return;
    if (extra <= SwitchingChanges(k, true)) return;
    if (!counter_) counter_ = std::make_unique<KinkCounter>(run_.model, run_.so);
    const int kinks = counter_->Count(t(k - 1), z(k - 1), t(k));
    if (kinks == extra) {
      ++seg_.reintegrated;
      return;
    }
    RecordSegment(false, std::fabs(extra - std::max(kinks, 0)), k);
  }

  /// The switching functions (Model::CalcKinks) that change sign across (t_k-1, t_k], or, with
  /// near, that also lie within the integration noise of zero at either end.
  int SwitchingChanges(int k, bool near) {
    const int K = run_.model.kink_count();
    g0_.resize(K), g1_.resize(K);
    run_.model.CalcKinks(t(k - 1), z(k - 1), g0_.data());
    run_.model.CalcKinks(t(k), z(k), g1_.data());
    std::vector<double> s0(K, 0.0), s1(K, 0.0);
    if (near) {
      SensitivityOfKinks(k - 1, s0.data());
      SensitivityOfKinks(k, s1.data());
    }
    int changes = 0;
    for (int i = 0; i < K; ++i)
      if ((g0_[i] > 0.0) != (g1_[i] > 0.0) || std::fabs(g0_[i]) <= s0[i] || std::fabs(g1_[i]) <= s1[i]) ++changes;
    return changes;
  }
  void SensitivityOfKinks(int k, double* out) {
    const int K = run_.model.kink_count();
    std::vector<double> base(K), moved(K);
    run_.model.CalcKinks(t(k), z(k), base.data());
    std::fill(out, out + K, 0.0);
    work_.assign(z(k), z(k) + N_);
    for (int i = 0; i < nc_; ++i) {
      const double keep = work_[i];
      work_[i] = keep + run_.nu(i);
      run_.model.CalcKinks(t(k), work_.data(), moved.data());
      work_[i] = keep;
      for (int a = 0; a < K; ++a) out[a] += std::fabs(moved[a] - base[a]);
    }
  }

  /// The held values at sample k against the updates of (t_k-1, t_k].
  void JudgeHeld(int k, const Interval& in) {
    const double *a = z(k - 1), *b = z(k);
    if (in.deliveries == 0) {
      for (int i = 0; i < 2; ++i) {
        Expect(b[at_.x + i], a[at_.x + i], 0.0, k);
        Expect(b[at_.x_hat + i], a[at_.x_hat + i], 0.0, k);
        Expect(b[at_.xdot + i], a[at_.xdot + i], 0.0, k);
      }
    } else {
      JudgeDelivery(k, in);
    }
    if (in.ticks == 0) {
      for (int i = 0; i < 2; ++i) Expect(b[at_.tau + i], a[at_.tau + i], 0.0, k);
    } else if (in.last_tick == t(k)) {  // the torque sampled at this sample's time (after its deliveries)
      double tau[2];
      run_.model.CalcCommandedTorque(t(k), b, tau);
      for (int i = 0; i < 2; ++i) Expect(b[at_.tau + i], tau[i], Tolerance(tau[i], kTau), k);
    } else {
      ++held_.between_samples;
    }
    payload_on_ = payload_on_ || in.payload;
    const bool on = payload_on_ || schedule_.payload_at_start();
    Expect(b[at_.payload], on ? schedule_.payload_mass() : 0.0, 0.0, k);
    EndSample();
  }

  /// Frames delivered in (t_k-1, t_k]: the last one's x and x^ at capture, and the difference.
  void JudgeDelivery(int k, const Interval& in) {
    const double *a = z(k - 1), *b = z(k);
    const long j = in.last_frame;
    double x[2], xh[2], tx[2], txh[2];
    if (Frame(j, x, xh, tx, txh)) {
      for (int i = 0; i < 2; ++i) {
        ExpectFrameX(b[at_.x + i], x[i], tx[i], k);
        Expect(b[at_.x_hat + i], xh[i], txh[i], k);
      }
    } else {
      ++held_.between_samples;
    }
    if (j == 0) {  // frame 0 again (at the latency): no difference yet
      for (int i = 0; i < 2; ++i) Expect(b[at_.xdot + i], a[at_.xdot + i], 0.0, k);
      return;
    }
    const double fps = schedule_.fps();
    if (in.deliveries == 1) {  // the previous frame is the one sample k - 1 holds: bit for bit
      for (int i = 0; i < 2; ++i) Expect(b[at_.xdot + i], (b[at_.x + i] - a[at_.x + i]) * fps, 0.0, k);
      return;
    }
    double xp[2], xhp[2], txp[2], txhp[2];
    if (!Frame(j - 1, xp, xhp, txp, txhp)) {
      ++held_.between_samples;
      return;
    }
    for (int i = 0; i < 2; ++i) {
      const double tol = (txp[i] + (schedule_.quantize() ? 0.5 : 0.0)) * fps + Tolerance(b[at_.xdot + i], kXdot);
      Expect(b[at_.xdot + i], (b[at_.x + i] - xp[i]) * fps, tol, k);
    }
  }

  enum Block { kX, kXHat, kXdot, kTau };  // the entries of scale_
  const StoredRun& run_;
  const Offsets at_;
  std::vector<double> scale_;
  experiment::EventSchedule schedule_;
  CheckResult& seg_;
  CheckResult& held_;
  const int N_, nc_;
  bool sample_ok_ = true;
  bool payload_on_ = false;
  std::vector<double> work_, g0_, g1_;
  std::unique_ptr<KinkCounter> counter_;
};

}  // namespace

bool HasHeldInputs(const closed_loop::Model& model) {
  const closed_loop::Slice* b = model.block("segment");
  return b != nullptr && b->discrete;
}

void CheckHeldInputs(const StoredRun& run, CheckResult* segments, CheckResult* held) {
  HeldJudge(run, segments, held).Judge();
}

}  // namespace atc::analysis::detail
