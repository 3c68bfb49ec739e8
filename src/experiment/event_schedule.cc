#include "atc/experiment/event_schedule.h"

#include <Random123/philox.h>

#include <algorithm>
#include <cmath>

namespace atc::experiment {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr uint64_t kNoiseKey = 0x6e6f6973652d6174ULL;  // events.cc's: separates the noise from the sweep's draws

}  // namespace

bool Due(double a, double t) { return a <= t + 1e-12 * (1.0 + std::fabs(t)); }

bool SampleShowsUpdate(double t_sample, double u) { return !(t_sample < u - 1e-12 * (1.0 + std::fabs(u))); }

EventSchedule::EventSchedule(const Config& cfg) : t_final_(cfg.solver.t_final) {
  const EffectsConfig& e = cfg.effects;
  fps_ = e.fps;
  latency_ = e.total_latency();
  sigma_ = e.pixel_noise;
  quantize_ = e.quantize;
  rate_ = e.rate_hz;
  payload_mass_ = e.payload_mass;
  payload_time_ = e.payload_time;
  key0_ = cfg.noise_stream.sweep_seed;
  key1_ = e.noise_seed ^ kNoiseKey;
  draw_ = cfg.noise_stream.draw;
  payload_pending_ = payload_mass_ > 0.0 && payload_time_ > 0.0;
  next_delivery_ = latency_ > 0.0 ? 0 : 1;  // frame 0 is held from t = 0, and delivered again at L > 0
}

bool EventSchedule::Next(ScheduledUpdate* out) {
  // The earliest pending time (Events::Schedule).
  double t = kInf;
  if (fps_ > 0.0) {
    const double d = Deliver(next_delivery_);
    if (d < t_final_ && !Due(t_final_, d)) t = std::min(t, d);
  }
  if (rate_ > 0.0) {
    const double tick = static_cast<double>(next_tick_) / rate_;
    if (tick < t_final_ && !Due(t_final_, tick)) t = std::min(t, tick);
  }
  if (payload_pending_ && payload_time_ < t_final_ && !Due(t_final_, payload_time_)) t = std::min(t, payload_time_);
  if (t == kInf) return false;
  // Everything due at t (Events::Update).
  ScheduledUpdate u;
  u.t = t;
  if (payload_pending_ && Due(payload_time_, t)) {
    u.payload = true;
    payload_pending_ = false;
  }
  while (fps_ > 0.0 && Due(Deliver(next_delivery_), t)) {  // one frame, unless frames are within 1e-12 of each other
    if (u.first_frame < 0) u.first_frame = next_delivery_;
    u.last_frame = next_delivery_;
    ++next_delivery_;
  }
  if (rate_ > 0.0 && Due(static_cast<double>(next_tick_) / rate_, t)) {
    u.tick = true;
    // The first tick not due at t: j = floor(rate (t + tol)) + 1 up to the rounding of j / rate,
    // settled by Due itself (O(1): at most a step or two either way).
    const double bound = (t + 1e-12 * (1.0 + std::fabs(t))) * rate_;
    long j = std::max(next_tick_ + 1, static_cast<long>(std::floor(bound)) + 1);
    while (j > next_tick_ + 1 && !Due(static_cast<double>(j - 1) / rate_, t)) --j;
    while (Due(static_cast<double>(j) / rate_, t)) ++j;
    next_tick_ = j;
  }
  *out = u;
  return true;
}

double EventSchedule::PixelNoise(long frame, int axis) const {
  if (!(sigma_ > 0.0)) return 0.0;
  // Box-Muller on two 53-bit uniforms in (0, 1) of one Philox block: Events::Noise, times sigma.
  r123::Philox4x64 gen;
  const r123::Philox4x64::ctr_type ctr = {{static_cast<uint64_t>(draw_), static_cast<uint64_t>(frame),
                                           static_cast<uint64_t>(axis), 0}};
  const r123::Philox4x64::key_type key = {{key0_, key1_}};
  const r123::Philox4x64::ctr_type r = gen(ctr, key);
  const double u1 = (static_cast<double>(r[0] >> 11) + 0.5) * 0x1p-53;
  const double u2 = (static_cast<double>(r[1] >> 11) + 0.5) * 0x1p-53;
  return sigma_ * (std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2));
}

}  // namespace atc::experiment
