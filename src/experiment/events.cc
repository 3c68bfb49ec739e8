#include "atc/experiment/events.h"

#include <Random123/philox.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace atc::experiment {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr uint64_t kNoiseKey = 0x6e6f6973652d6174ULL;  // "nois" "e-at": separates the noise from the sweep's draws

/// Times closer than this are one instant (events.h).
double Tolerance(double t) { return 1e-12 * (1.0 + std::fabs(t)); }
/// Whether a (<= t) is due at t: times closer than 1e-12 (1 + |t|) are one instant.
bool Due(double a, double t) { return a <= t + Tolerance(t); }
/// Tick indices stay below 2^51, where j / rate_hz is exact to the index (Validate: at most
/// solver.max_steps ticks per run).
constexpr double kMaxTick = 0x1p51;

int Offset(const closed_loop::Model& model, const char* name) {
  const closed_loop::Slice* b = model.block(name);
  if (b == nullptr || !b->discrete) throw std::logic_error(std::string("Events: the model has no held block ") + name);
  return b->offset;
}

}  // namespace

Events::Events(const Config& cfg, const closed_loop::Model& model) : model_(model), t_final_(cfg.solver.t_final) {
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
  at_x_ = Offset(model, "x_held");
  at_x_hat_ = Offset(model, "x_hat_at_capture");
  at_xdot_ = Offset(model, "xdot_held");
  at_tau_ = Offset(model, "tau_held");
  at_payload_ = Offset(model, "payload_mass");
  at_segment_ = Offset(model, "segment");
  // Frames in flight: those captured in (t - L, t], at most floor(L fps) + 2.
  if (fps_ > 0.0) ring_.resize(static_cast<size_t>(RingFrames(cfg)));
}

double Events::RingFrames(const Config& cfg) {
  const EffectsConfig& e = cfg.effects;
  return e.fps > 0.0 ? std::floor(e.total_latency() * e.fps) + 3.0 : 0.0;
}

const double Events::kFrameBytes = static_cast<double>(sizeof(Events::Frame));

double Events::RingBytes(const Config& cfg) { return RingFrames(cfg) * kFrameBytes; }

double Events::Noise(long frame, int axis) const {
  // Box-Muller on two 53-bit uniforms in (0, 1) of one Philox block.
  r123::Philox4x64 gen;
  const r123::Philox4x64::ctr_type ctr = {{static_cast<uint64_t>(draw_), static_cast<uint64_t>(frame),
                                           static_cast<uint64_t>(axis), 0}};
  const r123::Philox4x64::key_type key = {{key0_, key1_}};
  const r123::Philox4x64::ctr_type r = gen(ctr, key);
  const double u1 = (static_cast<double>(r[0] >> 11) + 0.5) * 0x1p-53;
  const double u2 = (static_cast<double>(r[1] >> 11) + 0.5) * 0x1p-53;
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

void Events::Start(double* z) {
  count_ = 0;
  head_ = queued_ = 0;
  next_frame_ = 1;
  next_delivery_ = 0;
  next_tick_ = 1;
  z[at_segment_] = 0.0;
  z[at_payload_] = 0.0;
  payload_pending_ = payload_mass_ > 0.0;
  if (payload_pending_ && payload_time_ <= 0.0) {
    z[at_payload_] = payload_mass_;
    payload_pending_ = false;
  }
  if (fps_ > 0.0) {
    // Frame 0, held from t = 0 (as if delivered then); it is delivered again at L if L > 0.
    Frame f0;
    f0.k = 0;
    double cap[4];
    model_.CalcCapture(0.0, z, cap);
    for (int a = 0; a < 2; ++a) {
      double x = cap[a] + (sigma_ > 0.0 ? sigma_ * Noise(0, a) : 0.0);
      f0.x[a] = quantize_ ? std::round(x) : x;
      f0.x_hat[a] = cap[2 + a];
      z[at_x_ + a] = f0.x[a];
      z[at_x_hat_ + a] = f0.x_hat[a];
      z[at_xdot_ + a] = 0.0;
    }
    last_delivered_ = f0;
    if (latency_ > 0.0) {
      ring_[0] = f0;
      queued_ = 1;
    } else {
      next_delivery_ = 1;
    }
  }
  model_.CalcCommandedTorque(0.0, z, z + at_tau_);  // with the held frame
  Schedule();
}

void Events::Schedule() {
  next_capture_ = kInf;
  double u = kInf;
  if (fps_ > 0.0) {
    const double c = CaptureTime(next_frame_);
    if (c < t_final_) next_capture_ = c;
    const double d = Deliver(next_delivery_);
    if (d < t_final_ && !Due(t_final_, d)) u = std::min(u, d);
  }
  if (rate_ > 0.0 && next_tick_ >= 0) {
    const double tick = TickTime(next_tick_);
    if (tick < t_final_ && !Due(t_final_, tick)) u = std::min(u, tick);
  }
  if (payload_pending_ && payload_time_ < t_final_ && !Due(t_final_, payload_time_)) u = std::min(u, payload_time_);
  next_update_ = u;
}

void Events::Capture(const double* z) {
  const double t = CaptureTime(next_frame_);
  Frame& f = ring_[(head_ + queued_) % ring_.size()];
  if (queued_ == ring_.size()) throw std::logic_error("Events: more frames in flight than the latency allows");
  ++queued_;
  f.k = next_frame_;
  double cap[4];
  model_.CalcCapture(t, z, cap);
  for (int a = 0; a < 2; ++a) {
    const double x = cap[a] + (sigma_ > 0.0 ? sigma_ * Noise(f.k, a) : 0.0);
    f.x[a] = quantize_ ? std::round(x) : x;
    f.x_hat[a] = cap[2 + a];
  }
  ++next_frame_;
  Schedule();
}

void Events::Update(double t, double* z) {
  if (payload_pending_ && Due(payload_time_, t)) {
    z[at_payload_] = payload_mass_;
    payload_pending_ = false;
  }
  while (fps_ > 0.0 && Due(Deliver(next_delivery_), t)) {
    // A frame whose capture time is within the tolerance after t (a tick or the payload at t,
    // a delivery less than 1e-12 (1 + t) after its capture) is captured at t: one instant.
    if (queued_ == 0 && next_frame_ == next_delivery_ && Due(CaptureTime(next_frame_), t)) Capture(z);
    if (queued_ == 0) throw std::logic_error("Events: a frame is due for delivery before its capture");
    const Frame& f = ring_[head_];
    if (f.k != next_delivery_) throw std::logic_error("Events: frames out of order");
    for (int a = 0; a < 2; ++a) {
      z[at_x_ + a] = f.x[a];
      z[at_x_hat_ + a] = f.x_hat[a];
      if (f.k >= 1) z[at_xdot_ + a] = (f.x[a] - last_delivered_.x[a]) * fps_;  // backward difference
    }
    last_delivered_ = f;
    head_ = (head_ + 1) % ring_.size();
    --queued_;
    ++next_delivery_;
  }
  if (rate_ > 0.0 && next_tick_ >= 0 && Due(TickTime(next_tick_), t)) {
    model_.CalcCommandedTorque(t, z, z + at_tau_);
    next_tick_ = FirstTickAfter(t);
  }
  ++count_;
  z[at_segment_] = static_cast<double>(count_);
  Schedule();
}

long Events::FirstTickAfter(double t) const {
  // The first tick j >= next_tick_ that is not due at t: Due(j / rate, t) holds exactly for
  // j / rate <= t + tol (tol = 1e-12 (1 + |t|)), and j / rate rounds monotonically in j, so the
  // due ticks are an initial run of j. floor((t + tol) rate) is that run's last index up to the
  // rounding of two operations (a relative 2^-52 each: less than 1 for every index below 2^51),
  // and the exact predicate settles the last index or two. The old loop `while (Due(j / rate, t))
  // ++j` gave the same j, counting the skipped ticks one by one (hours, or forever once j wrapped,
  // for a rate whose ticks are closer than the tolerance).
  const double guess = std::floor((t + Tolerance(t)) * rate_);
  if (!(guess < kMaxTick)) return -1;  // beyond any run (Validate keeps t_final rate far below)
  long j = std::max(next_tick_, static_cast<long>(guess));
  while (j > next_tick_ && !Due(TickTime(j - 1), t)) --j;
  while (Due(TickTime(j), t)) ++j;
  return j;
}

void Events::Kink(double* z) const {
  ++count_;
  z[at_segment_] = static_cast<double>(count_);
}

}  // namespace atc::experiment
