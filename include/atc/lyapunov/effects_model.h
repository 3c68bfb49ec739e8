#pragma once
/// @file
/// Layer 5 (Lyapunov): closed_loop::Model for the loop of a law with effects
/// (closed_loop/effects.h): the held inputs as discrete blocks after the integrated ones, the
/// effect channels after the law's, the torque limits' switching functions as kinks, and the
/// robustness figures after the law's figures. What LoopModel (loop_model.h) is for the ideal
/// loop; the registry makes this one when any effect is on (experiment::UsesEffectsLoop).

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include <Eigen/Core>

#include "atc/closed_loop/effects.h"
#include "atc/closed_loop/model.h"
#include "atc/lyapunov/loop_model.h"
#include "atc/lyapunov/lyapunov.h"

namespace atc::lyapunov {

/// The robustness figures every loop with effects adds after its law's (see CalcFigures).
inline constexpr std::array<const char*, 7> kRobustnessFigures{{
    "V_rate_positive_fraction",  ///< fraction of the samples with V' > 0 (beyond the rounding of the rate check)
    "V_rise_max_rel",            ///< max_k (V_k - min_j<=k V_j) / V_0: the largest rise of V
    "ultimate_bound_px",         ///< max |x - x_d| over the last second of the run (px)
    "peak_tau_applied",          ///< max_k |tau_applied|_inf (N m)
    "saturation_fraction",       ///< fraction of the samples with a joint at its torque limit
    // issue 27: chatter of a held torque (CalcChatter), NaN without a hold or resolved ticks
    "tau_held_change_median",    ///< median over the last second's ticks of |Delta tau_held|_inf (N m)
    "tau_held_flip_fraction",    ///< fraction of those ticks whose Delta tau_held reverses sign on a joint
}};

template <class Law> class EffectsLoopModel final : public LawModel<Law, closed_loop::EffectsLoop<Law>> {
  using Base = LawModel<Law, closed_loop::EffectsLoop<Law>>;
  using Base::loop_;
  using Base::setup_;
  using Base::det0_;
  using Base::Rate;

 public:
  using Loop = closed_loop::EffectsLoop<Law>;
  using State = typename Loop::template State<double>;
  using Terms = typename Loop::template Terms<double>;
  static constexpr int kSize = Loop::kSize;
  static constexpr int kIntegrated = Loop::kIntegrated;
  static constexpr int kLawChannels = control::TotalSize(Law::kChannels);
  static constexpr int kEffectChannelsAt = closed_loop::channel::kLoopSize + kLawChannels;
  static_assert(!Law::kTesting, "the loop with effects is built for the production laws only");

  EffectsLoopModel(const Loop& loop, const LoopSetup& setup)
      : Base(loop, setup, closed_loop::kHeldBlocks, closed_loop::kEffectChannels, kRobustnessFigures) {
    const closed_loop::EffectSettings& s = loop_.settings();
    this->certificate_.dissipation = std::string(Law::kDissipation) + " + v^T (tau_applied - tau - tau_f)";
    this->kink_count_ = s.torque_limited() && !s.torque_held ? 4 : 0;
    this->outside_theory_ = s.outside_theory();
    this->held_ = closed_loop::HeldLayoutAt(Loop::kHeldAt);
  }

  void InitialState(double* z0) const override {
    Eigen::Map<State> z(z0);
    z = loop_.InitialState(setup_.q0, setup_.qd0, setup_.estimates);
    // The held inputs at t = 0 without noise (experiment::Events::Start adds it): frame 0 as if
    // delivered at t = 0, the torque the law commands then.
    const int h = Loop::kHeldAt;
    double cap[4];
    CalcCapture(0.0, z0, cap);
    z.template segment<2>(h + closed_loop::held::kX) << cap[0], cap[1];
    z.template segment<2>(h + closed_loop::held::kXHat) << cap[2], cap[3];
    CalcCommandedTorque(0.0, z0, z0 + h + closed_loop::held::kTau);
  }
  /// tau_max_i - tau_i and tau_max_i + tau_i of the law's tau (1 for a joint without a limit).
  ATC_FLATTEN void CalcKinks(double t, const double* z, double* g) const override {
    if (this->kink_count_ == 0) return;
    const Terms c = loop_.CalcControl(t, Eigen::Map<const State>(z));
    const Eigen::Vector2d& m = loop_.settings().tau_max;
    for (int i = 0; i < 2; ++i) {
      g[2 * i] = std::isfinite(m(i)) ? m(i) - c.tau(i) : 1.0;
      g[2 * i + 1] = std::isfinite(m(i)) ? m(i) + c.tau(i) : 1.0;
    }
  }
  void CalcCapture(double, const double* z, double* out) const override {
    Eigen::Map<const State> zm(z);
    const Eigen::Vector2d x = loop_.camera().template Position<double>(Eigen::Vector2d(zm.template segment<2>(closed_loop::kQ)));
    out[0] = x(0);
    out[1] = x(1);
    if constexpr (Base::kObserverAt >= 0) {
      out[2] = z[Base::kObserverAt];
      out[3] = z[Base::kObserverAt + 1];
    } else {
      out[2] = out[3] = 0.0;
    }
  }
  void CalcCommandedTorque(double t, const double* z, double* tau) const override {
    const Terms c = loop_.CalcControl(t, Eigen::Map<const State>(z));
    tau[0] = c.tau(0);
    tau[1] = c.tau(1);
  }
  void CalcChannels(double t, const double* z, double* out) const override {
    Eigen::Map<const State> zm(z);
    const Terms c = loop_.CalcControl(t, zm);
    WriteChannels(t, c, zm, out);
  }
  void CalcFigures(const control::SampleLogView& log, double* out) const override {
    namespace ch = closed_loop::channel;
    const int last = log.last();
    const model::ThetaD& td = loop_.TrueThetaD(log.template state<kSize>(last, 0));
    const control::FigureContext ctx{td, loop_.camera().theta_k(), det0_, closed_loop::kPlantStates,
                                     ch::kLoopSize, ch::kXd, ch::kXdDot, ch::kX};
    loop_.law().Figures(log, ctx, out);
    double* r = out + Law::kFigures.size();
    // V' at every sample by forward AD along f, against the rate check's rounding allowance.
    double max_abs_claimed = 0.0;
    for (int k = 0; k <= last; ++k) max_abs_claimed = std::max(max_abs_claimed, std::fabs(log.channels[k * log.channel_size + ch::kVRateClaimed]));
    const double floor = 1e-12 * max_abs_claimed;
    int positive = 0, saturated = 0;
    double rise = 0.0, vmin = std::numeric_limits<double>::infinity(), bound = 0.0, peak = 0.0;
    const double V0 = log.channels[ch::kV];
    const double t_last = log.time[last];
    State f;
    for (int k = 0; k <= last; ++k) {
      const double* zk = log.states + static_cast<size_t>(k) * log.state_size;
      const double* ck = log.channels + static_cast<size_t>(k) * log.channel_size;
      Eigen::Map<const State> zm(zk);
      loop_.CalcDerivatives(log.time[k], zm, f);
      const double rate = f.allFinite() ? LyapunovRateAlong(loop_, log.time[k], State(zm), f) : 0.0;
      if (rate > 1e-9 * (std::fabs(ck[ch::kVRateClaimed]) + floor)) ++positive;
      vmin = std::min(vmin, ck[ch::kV]);
      rise = std::max(rise, ck[ch::kV] - vmin);
      if (log.time[k] >= t_last - 1.0)
        bound = std::max(bound, std::hypot(ck[ch::kX] - ck[ch::kXd], ck[ch::kX + 1] - ck[ch::kXd + 1]));
      peak = std::max({peak, std::fabs(ck[ch::kTau]), std::fabs(ck[ch::kTau + 1])});
      if (ck[kEffectChannelsAt + closed_loop::effect_channel::kSaturated] > 0.0) ++saturated;
    }
    const double samples = static_cast<double>(last + 1);
    r[0] = positive / samples;
    r[1] = V0 > 0.0 ? rise / V0 : 0.0;
    r[2] = bound;
    r[3] = peak;
    r[4] = saturated / samples;
    CalcChatter(log, r + 5);
  }
  closed_loop::CertificateSample Certify(double t, const double* z, double* f) const override {
    Eigen::Map<const State> zm(z);
    Eigen::Map<State> fm(f);
    const Terms c = loop_.CalcDerivatives(t, zm, fm);
    closed_loop::CertificateSample s = CertifyTerms(t, c, zm);
    s.rate = Rate(t, zm, fm);
    return s;
  }
  closed_loop::CertificateSample CalcChannelsCertified(double t, const double* z, double* out, double* f) const override {
    Eigen::Map<const State> zm(z);
    Eigen::Map<State> fm(f);
    const Terms c = loop_.CalcDerivatives(t, zm, fm);
    WriteChannels(t, c, zm, out);
    closed_loop::CertificateSample s = CertifyTerms(t, c, zm);
    s.rate = std::numeric_limits<double>::quiet_NaN();
    return s;
  }

 private:
  /// The ideal terms at (t, z): the law's own when the sensors are ideal (no second evaluation).
  template <class Z> Terms IdealTerms(double t, const Terms& c, const Z& zm) const {
    return loop_.settings().sensor_ideal() ? c : loop_.CalcIdealControl(t, zm);
  }
  template <class Z> void WriteChannels(double t, const Terms& c, const Z& zm, double* out) const {
    namespace ch = closed_loop::channel;
    const Terms ci = IdealTerms(t, c, zm);
    const closed_loop::Drive<double> d = loop_.Actuate(c.tau, zm);
    const Eigen::Vector2d qd = zm.template segment<2>(closed_loop::kQdot);
    const Eigen::Vector2d xdot = camera::ImageJacobian(ci.trig, loop_.camera().theta_k()) * qd;
    for (int i = 0; i < 2; ++i) {
      out[ch::kX + i] = ci.x(i);
      out[ch::kXd + i] = c.desired.x(i);
      out[ch::kXdot + i] = xdot(i);
      out[ch::kXdDot + i] = c.desired.xdot(i);
      out[ch::kTau + i] = d.tau_applied(i);
    }
    out[ch::kV] = loop_.LyapunovValue(ci, zm);
    out[ch::kVRateClaimed] = loop_.law().Dissipation(ci) + loop_.Defect(ci, d, zm);
    loop_.law().Channels(c, out + ch::kLoopSize);
    namespace ec = closed_loop::effect_channel;
    double* e = out + kEffectChannelsAt;
    for (int i = 0; i < 2; ++i) {
      e[ec::kXMeasured + i] = c.x(i);
      e[ec::kTauCommanded + i] = c.tau(i);
      e[ec::kTauFriction + i] = d.tau_f(i);
    }
    e[ec::kSaturated] = d.saturated;
  }
  template <class Z> closed_loop::CertificateSample CertifyTerms(double t, const Terms& c, const Z& zm) const {
    const Terms ci = IdealTerms(t, c, zm);
    closed_loop::CertificateSample s;
    s.V = loop_.LyapunovValue(ci, zm);
    s.dissipation = loop_.law().Dissipation(ci);
    s.defect = loop_.Defect(ci, loop_.Actuate(c.tau, zm), zm);  // the torque that really reaches the joints
    s.margin_norm2 = loop_.law().MarginNorm2(ci);
    return s;
  }

  /// Chatter of the zero-order hold (issue 27, docs/hybrid-methods.md): a period-2 oscillation
  /// of the loop's fast mode makes the held torque alternate from tick to tick. The ticks the
  /// samples resolve are the pairs of consecutive samples one event apart (`segment` + 1) whose
  /// tau_held differs (a tick; a frame delivery leaves it alone); over those within the last
  /// second, out[0] = the median of |Delta tau_held|_inf and out[1] = the fraction of them whose
  /// Delta reverses sign on a joint against the tick just before (when that one is resolved
  /// too: no event between them). A converged hold changes sign only at the torque's extrema; a chattering one at every
  /// tick. Both NaN without a hold or when the output grid resolves fewer than 10 ticks of the
  /// last second (output.rate_hz below actuator.rate_hz).
  void CalcChatter(const control::SampleLogView& log, double* out) const {
    out[0] = out[1] = std::numeric_limits<double>::quiet_NaN();
    if (!loop_.settings().torque_held) return;
    const int last = log.last();
    const int tau = Loop::kHeldAt + closed_loop::held::kTau, seg = Loop::kHeldAt + closed_loop::held::kSegment;
    auto at = [&](int k, int i) { return log.states[static_cast<size_t>(k) * log.state_size + i]; };
    std::vector<double> change;
    int flips = 0, followed = 0;
    double prev_segment = -1.0;  // the segment after the last resolved tick
    double prev[2] = {0.0, 0.0};
    for (int k = 1; k <= last; ++k) {
      if (log.time[k] < log.time[last] - 1.0) continue;
      const double d[2] = {at(k, tau) - at(k - 1, tau), at(k, tau + 1) - at(k - 1, tau + 1)};
      if (at(k, seg) - at(k - 1, seg) != 1.0 || (d[0] == 0.0 && d[1] == 0.0)) continue;
      change.push_back(std::max(std::fabs(d[0]), std::fabs(d[1])));
      if (prev_segment == at(k - 1, seg)) {  // the tick before this one is resolved too
        ++followed;
        if (d[0] * prev[0] < 0.0 || d[1] * prev[1] < 0.0) ++flips;
      }
      prev_segment = at(k, seg);
      prev[0] = d[0];
      prev[1] = d[1];
    }
    if (change.size() < 10) return;  // too few resolved ticks to speak of the last second
    const size_t mid = change.size() / 2;
    std::nth_element(change.begin(), change.begin() + mid, change.end());
    double median = change[mid];
    if (change.size() % 2 == 0) median = 0.5 * (median + *std::max_element(change.begin(), change.begin() + mid));
    out[0] = median;
    if (followed > 0) out[1] = static_cast<double>(flips) / followed;
  }

};

}  // namespace atc::lyapunov
