#pragma once
/// @file
/// Layer 7 (experiment): the events of a run with effects as a pure function of its configuration
/// (experiment/events.h states the rules; experiment::Events applies them while simulating). Given
/// only the /config of a stored run, EventSchedule lists, in order, every update of the held inputs
/// the simulator makes: the instant, the frames delivered then (and so their capture times), whether
/// the torque is sampled then, whether the payload goes on then; and PixelNoise gives each frame's
/// noise. atc analyze (analysis/verification.h, the checks `segments` and `held`) judges a file's
/// held blocks against it, so that a file cannot excuse its own run by relabelling its segments.
///
/// The arithmetic is that of Events, operation for operation (the same doubles):
///   deliveries  frame k at k / fps + L (L = camera.latency + camera.latency_frames / fps), from
///               k = 0 if L > 0 (frame 0 is held from t = 0 and delivered again at L), else k = 1;
///   ticks       j / actuator.rate_hz, j = 1, 2, ...;
///   payload     robot.payload_time, if robot.payload_mass > 0 and payload_time > 0 (at or before
///               t = 0 it is on from the start, no event);
/// an event at a time a with a < t_final and t_final not within 1e-12 (1 + a) of it; everything
/// due within 1e-12 (1 + t) of the earliest pending time t is one update at t (Due below). Kinks
/// (a torque reaching its limit, Model::CalcKinks) are events too, but where they fall depends on
/// the trajectory: they are not in this list.
///
/// Cost: O(1) per update, whatever the rates (no loop over ticks that are not due).

#include <limits>

#include "atc/experiment/config.h"

namespace atc::experiment {

/// Whether a (<= t) is due at t: times closer than 1e-12 (1 + |t|) are one instant (events.h).
bool Due(double a, double t);
/// Whether a stored sample at t_sample shows the state after an update at u (a sample within
/// rounding of an event is at the event, and shows the state after it: simulation.cc), for
/// t_sample > 0 (the sample at t = 0 is the initial state).
bool SampleShowsUpdate(double t_sample, double u);

/// One update of the held inputs: everything that is due at one instant.
struct ScheduledUpdate {
  double t = std::numeric_limits<double>::infinity();  ///< the instant
  long first_frame = -1;  ///< the frames delivered at t are [first_frame, last_frame] (-1: none)
  long last_frame = -1;
  bool tick = false;      ///< the torque is sampled at t (actuator.rate_hz > 0)
  bool payload = false;   ///< the payload goes on at t
};

class EventSchedule {
 public:
  /// For a validated cfg (any: a configuration without effects has no updates).
  explicit EventSchedule(const Config& cfg);
  /// The next update (the first one on the first call); false when there is none before t_final.
  bool Next(ScheduledUpdate* u);

  bool camera_sampled() const { return fps_ > 0.0; }
  bool torque_held() const { return rate_ > 0.0; }
  double fps() const { return fps_; }
  /// Frame k's capture time k / fps.
  double CaptureTime(long k) const { return static_cast<double>(k) / fps_; }
  /// Whether the payload is on from t = 0 (payload_time <= 0).
  bool payload_at_start() const { return payload_mass_ > 0.0 && payload_time_ <= 0.0; }
  double payload_mass() const { return payload_mass_; }
  /// Frame k's pixel noise on axis a (0 or 1), sigma N(0, 1) as Events draws it (0 without noise).
  double PixelNoise(long k, int axis) const;
  /// camera.quantize: frames are rounded to whole pixels.
  bool quantize() const { return quantize_; }

 private:
  double Deliver(long k) const { return static_cast<double>(k) / fps_ + latency_; }
  double t_final_;
  double fps_ = 0.0, latency_ = 0.0, sigma_ = 0.0, rate_ = 0.0, payload_time_ = 0.0, payload_mass_ = 0.0;
  bool quantize_ = false, payload_pending_ = false;
  unsigned long long key0_ = 0, key1_ = 0;
  long draw_ = 0;
  long next_delivery_ = 0, next_tick_ = 1;
};

}  // namespace atc::experiment
