// libFuzzer target: the event schedule of the loop with effects (experiment/events.h).
//
// The input is lines `section.key=value` (as overrides_fuzzer), applied by ApplyOverrides on
// top of a short run with a 60 Hz camera and a 500 Hz torque hold, so that the effect keys
// (camera.fps, latency, latency_frames, pixel_noise, actuator.rate_hz, tau_max,
// robot.payload_time, solver.t_final, output.rate_hz, solver.max_steps, grids of [sweep]...)
// start where events happen. Validate decides (a ConfigError is the expected rejection). For an
// accepted configuration, each of its first grid points (DrawRun, validated as a sweep's run is):
//   - the schedule is walked without the solver, as Simulator::Run drives it (captures due by the
//     next update first, then the update), from the initial state: every time must be finite and
//     later than the last, no update may come after t_final, and the updates may not exceed the
//     bound Validate keeps (ticks + deliveries + payload, each at most solver.max_steps); at most
//     kWalk events, so an accepted schedule of millions of events costs the same as a short one;
//   - when cheap (few samples and events, t_final <= 0.5 s), the run is simulated with its step
//     budget cut to kSteps: its status is a result (diverged, too much work...), and an
//     exception other than a ConfigError is a crash (an internal error of the event loop).
// A hang is libFuzzer's -timeout (scripts/fuzz.sh: 10 s).
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "atc/closed_loop/model.h"
#include "atc/experiment/config.h"
#include "atc/experiment/events.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"
#include "atc/experiment/sweep.h"

namespace {

using namespace atc::experiment;

constexpr long kWalk = 20000;     // events walked per configuration
constexpr long kSteps = 4000;     // the step budget of a simulated run
constexpr int kGridPoints = 4;    // grid points tried per input

[[noreturn]] void Die(const std::string& what, const Config& cfg) {
  std::fprintf(stderr, "\n==== events_fuzzer: %s\n---- configuration:\n%s\n====\n", what.c_str(), ToIni(cfg).c_str());
  std::fflush(stderr);
  std::abort();
}

bool Accepted(const Config& c) {
  try {
    Validate(c);
  } catch (const ConfigError&) {
    return false;
  }
  return true;
}

/// The updates a validated run can have: ticks, deliveries (and frame 0 delivered again at L),
/// the payload, with a margin of a few for the rounding at t_final.
double UpdateBound(const Config& c) {
  const EffectsConfig& e = c.effects;
  const double t = c.solver.t_final;
  return (e.rate_hz > 0 ? t * e.rate_hz : 0.0) + (e.fps > 0 ? t * e.fps : 0.0) + 8.0;
}

void Walk(const Config& c) {
  const std::unique_ptr<atc::closed_loop::Model> model = MakeModel(c);
  if (model->integrated_size() == model->size()) return;  // no held inputs: no events
  Events ev(c, *model);
  std::vector<double> z(model->size());
  model->InitialState(z.data());
  ev.Start(z.data());
  const double t_final = c.solver.t_final, bound = UpdateBound(c);
  double last_capture = 0.0, last_update = 0.0;
  long updates = 0;
  for (long i = 0; i < kWalk; ++i) {
    const double capture = ev.next_capture(), update = ev.next_update();
    if (std::isinf(capture) && std::isinf(update)) break;
    if (std::isnan(capture) || std::isnan(update)) Die("an event time is NaN", c);
    if (capture <= update) {
      if (!(capture > last_capture) || !(capture < t_final)) Die("capture times do not increase within (0, t_final)", c);
      last_capture = capture;
      ev.Capture(z.data());
    } else {
      if (!(update > last_update) || !(update < t_final)) Die("update times do not increase within (0, t_final)", c);
      last_update = update;
      ev.Update(update, z.data());
      if (++updates > bound) Die("more updates than the ticks, deliveries and payload of the run", c);
    }
  }
}

void Simulate(Config c) {
  if (SampleCount(c) > 501 || UpdateBound(c) > 300 || c.solver.t_final > 0.5) return;
  c.solver.max_steps = std::min(c.solver.max_steps, kSteps);
  c.output.verify = false;
  if (!Accepted(c)) return;  // the cut budget is below the events: Validate says so
  Simulator sim;
  RunResult r;
  sim.Run(c, r);  // any exception escapes: a crash
  if (r.summary.status.empty()) Die("a run without a status", c);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size > 4096) return 0;
  const std::string text(reinterpret_cast<const char*>(data), size);
  std::vector<std::pair<std::string, std::string>> kv;
  for (size_t start = 0; start <= text.size();) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    const std::string line = text.substr(start, end - start);
    if (!line.empty()) {
      const size_t eq = line.find('=');
      kv.emplace_back(line.substr(0, eq), eq == std::string::npos ? "" : line.substr(eq + 1));
    }
    start = end + 1;
  }
  Config cfg;
  cfg.solver.t_final = 0.2;
  cfg.output.rate_hz = 200;
  cfg.effects.fps = 60;
  cfg.effects.rate_hz = 500;
  cfg.controller.kp = 0.03, cfg.controller.kv = 0.01, cfg.controller.alpha = 1;  // the torque-limited gains
  cfg.controller.gamma_d.setConstant(0.1);
  try {
    ApplyOverrides(cfg, kv);
  } catch (const ConfigError&) {
    return 0;
  }
  if (!Accepted(cfg)) return 0;
  const double points = GridPoints(cfg);
  for (long run = 0; run < kGridPoints && run < points; ++run) {
    Config c = cfg;
    try {
      if (!cfg.sweep.keys.empty()) c = DrawRun(cfg, run, nullptr);
    } catch (const ConfigError&) {
      continue;  // a draw its key refuses: recorded per run in a sweep
    }
    if (!Accepted(c)) continue;  // a grid value refused for its run (recorded per run in a sweep)
    Walk(c);
    Simulate(c);
  }
  return 0;
}
