#pragma once
/// @file
/// Layer 7 (experiment): the events of a run with effects (closed_loop/effects.h), which change
/// its held inputs (the discrete blocks of the state) while the integrator stands still:
///
///   camera     frame k is captured at t_k = k / fps (k = 0, 1, ...): x(q(t_k)) plus noise,
///              rounded with camera.quantize, and x^(t_k); it is delivered at t_k + L
///              (L = camera.latency + camera.latency_frames / fps) and held until the next
///              delivery. Before the first delivery the law holds frame 0, as if delivered at
///              t = 0. On delivery of frame k >= 1, xdot_held = (x_k - x_k-1) fps.
///   noise      N(0, sigma^2) per axis per frame from Philox4x64-10, counter {draw, k, axis, 0},
///              key {sweep seed, camera.noise_seed}: the draw is the run's (Config::noise_stream),
///              so replay, any thread count and any rank count give the same bits, and every
///              grid point of a draw sees the same noise (paired).
///   torque     tick j at j / actuator.rate_hz: tau_held = the law's tau at (t_j, z(t_j)), from
///              what the camera delivered at t_j (a delivery at the same time comes first).
///   payload    at robot.payload_time, payload_mass = robot.payload_mass.
///   kinks      a torque reaching its limit (a root of Model::CalcKinks): nothing changes but
///              the integrator restarts on the kink.
/// Every event adds 1 to the `segment` block. Captures do not change f: they are read from the
/// solver's interpolant (no stop). Deliveries, ticks and the payload do, and the simulator
/// stops the integrator exactly on them (CVodeSetStopTime) and restarts it (CVodeReInit).
/// Times closer than 1e-12 (1 + t) are one instant. A stored sample at an event time shows the
/// state after the update.
///
/// Cost: O(1) per event. The next tick after an update is found by floor((t + tol) rate_hz)
/// corrected by the exact test (FirstTickAfter), never by counting skipped ticks; every frame is
/// captured and delivered once. Validate bounds the events of a run by solver.max_steps (each
/// delivery and each tick stops the integrator, so costs at least one step) and keeps frames and
/// ticks at least 1e-9 (1 + solver.t_final) apart, 1000 times the tolerance
/// (docs/input-ranges.md).

#include <limits>
#include <vector>

#include "atc/closed_loop/model.h"
#include "atc/experiment/config.h"

namespace atc::experiment {

/// Frames and torque ticks are at least this times (1 + solver.t_final) apart (Validate): 1000
/// times the tolerance within which two times are one instant.
inline constexpr double kMinEventSpacing = 1e-9;
/// The most frames in flight (floor(L fps) + 3) that Validate accepts: the ring holds them, 40 B
/// each, per run and thread (0.4 GB at this limit; RunBytes counts it against the budget).
inline constexpr double kMaxFramesInFlight = 1e7;

class Events {
 public:
  /// For a validated cfg whose model is the loop with effects (UsesEffectsLoop).
  Events(const Config& cfg, const closed_loop::Model& model);

  /// At t = 0, z the initial state (its held blocks are set): frame 0 captured and held, the
  /// first torque held, a payload at t = 0 put on.
  void Start(double* z);
  /// The time of the next capture (inf: none before t_final).
  double next_capture() const { return next_capture_; }
  /// Captures the frame due at next_capture() from the state z there.
  void Capture(const double* z);
  /// The time of the next update of the held inputs (inf: none before t_final).
  double next_update() const { return next_update_; }
  /// Applies every update due at t (= next_update()) to z's held blocks.
  void Update(double t, double* z);
  /// A kink at t: z's segment advances.
  void Kink(double* z) const;
  /// Events applied so far (updates and kinks).
  long count() const { return count_; }
  /// For the sensitivity driver (experiment/sensitivity.h), which follows the held inputs'
  /// sensitivities: frames captured so far (frame 0 at Start), the next frame to deliver (frame
  /// 0 counts as delivered at Start without latency), and torque ticks so far (the first at Start).
  long frames_captured() const { return next_frame_; }
  long next_delivery() const { return next_delivery_; }
  long ticks() const { return next_tick_; }

  /// Frames in flight that the ring holds for cfg: floor(L fps) + 3 (0 without frames).
  static double RingFrames(const Config& cfg);
  /// Bytes of that ring (allocated by the constructor, per run and thread; experiment::RunBytes).
  static double RingBytes(const Config& cfg);
  /// Bytes per frame of the ring.
  static const double kFrameBytes;

 private:
  struct Frame {
    long k = 0;
    double x[2] = {0, 0}, x_hat[2] = {0, 0};
  };
  void Schedule();
  double Noise(long frame, int axis) const;
  double CaptureTime(long k) const { return static_cast<double>(k) / fps_; }
  double Deliver(long k) const { return CaptureTime(k) + latency_; }
  double TickTime(long j) const { return static_cast<double>(j) / rate_; }
  /// The first tick not due at t (next_tick_ is due), in O(1); -1: none within any run.
  long FirstTickAfter(double t) const;

  const closed_loop::Model& model_;
  double t_final_;
  double fps_ = 0.0, latency_ = 0.0, sigma_ = 0.0, rate_ = 0.0, payload_time_ = 0.0, payload_mass_ = 0.0;
  bool quantize_ = false, payload_pending_ = false;
  unsigned long long key0_ = 0, key1_ = 0;
  long draw_ = 0;
  int at_x_ = -1, at_x_hat_ = -1, at_xdot_ = -1, at_tau_ = -1, at_payload_ = -1, at_segment_ = -1;
  // Frames captured and not yet delivered: a ring of fixed size (no allocation after Start).
  std::vector<Frame> ring_;
  size_t head_ = 0, queued_ = 0;
  Frame last_delivered_;
  long next_frame_ = 1;      // the next frame to capture
  long next_delivery_ = 0;   // the next frame to deliver
  long next_tick_ = 1;       // the next torque tick (-1: none)
  double next_capture_ = std::numeric_limits<double>::infinity();
  double next_update_ = std::numeric_limits<double>::infinity();
  mutable long count_ = 0;
};

}  // namespace atc::experiment
