#include "atc/experiment/memory.h"

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>

#include "atc/closed_loop/model.h"
#include "atc/experiment/events.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"

namespace atc::experiment {
namespace {

std::string Gb(double bytes) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.3g GB", bytes / 1e9);
  return buf;
}

/// The largest value `key` (a scalar) takes in cfg's runs: its own, or the top of its grid or
/// random range in [sweep] (times the value for `factor`); +inf for an unclipped normal draw.
double Largest(const Config& cfg, const std::string& key, double value) {
  for (const SweptKey& s : cfg.sweep.keys) {
    if (s.key != key) continue;
    double top = value;
    if (s.distribution == SweptKey::Distribution::kGrid)
      for (const double g : s.grid) top = std::max(top, g);
    else if (s.distribution == SweptKey::Distribution::kNormal)
      top = s.hi;
    else
      top = s.b;
    return s.factor ? std::max(top * value, value) : top;
  }
  return value;
}

/// The ring of frames of the camera (experiment/events.h) in the largest of cfg's runs, at most
/// what Validate accepts for one run.
double RingBytes(const Config& cfg) {
  Config top = cfg;
  EffectsConfig& e = top.effects;
  e.fps = Largest(cfg, "camera.fps", e.fps);
  e.latency = Largest(cfg, "camera.latency", e.latency);
  e.latency_frames = Largest(cfg, "camera.latency_frames", e.latency_frames);
  if (!(e.fps > 0.0)) return 0.0;
  const double frames = Events::RingFrames(top);  // NaN or inf for an unbounded draw: the limit
  return (frames <= kMaxFramesInFlight ? frames : kMaxFramesInFlight) * Events::kFrameBytes;
}

}  // namespace

double RunBytes(const Config& cfg, bool verify, bool audit) { return RunBytes(cfg, *MakeModel(cfg), verify, audit); }

double RunBytes(const Config& cfg, const closed_loop::Model& model, bool verify, bool audit) {
  int values = 1;  // time
  for (const auto& b : model.blocks()) values += b.size;
  for (const auto& c : model.channels()) values += c.size;
  const double factor = (verify ? kVerifyFactor : kWriteFactor) + (audit ? kAuditFactor : 0.0);
  // The samples, and the camera's ring of frames in flight (allocated when the run starts).
  return static_cast<double>(SampleCount(cfg)) * values * 8.0 * factor + RingBytes(cfg);
}

double MemoryBudget() {
  if (const char* env = std::getenv("ATC_MEMORY_BUDGET_MB")) {
    char* end = nullptr;
    errno = 0;
    const double mb = std::strtod(env, &end);
    if (end == env || *end != '\0' || errno != 0 || !std::isfinite(mb) || mb <= 0 || mb > 1e12)
      throw ConfigError("ATC_MEMORY_BUDGET_MB = '" + std::string(env).substr(0, 40) +
                        "': must be a positive number of MiB (at most 1e12)");
    return mb * 1024 * 1024;
  }
  double limit = static_cast<double>(sysconf(_SC_PHYS_PAGES)) * static_cast<double>(sysconf(_SC_PAGESIZE));
  struct rlimit rl {};
  if (getrlimit(RLIMIT_AS, &rl) == 0 && rl.rlim_cur != RLIM_INFINITY)
    limit = std::min(limit, static_cast<double>(rl.rlim_cur));
  return 0.8 * limit;
}

void RequireWithinBudget(double bytes, const std::string& what, const std::string& detail) {
  const double budget = MemoryBudget();
  if (bytes <= budget) return;
  const std::string source = std::getenv("ATC_MEMORY_BUDGET_MB") ? "ATC_MEMORY_BUDGET_MB"
                                                                  : "80 % of this machine's memory or of ulimit -v; "
                                                                    "ATC_MEMORY_BUDGET_MB=MiB sets it";
  throw ConfigError(what + " needs about " + Gb(bytes) + " of memory (" + detail + "); the memory budget is " +
                    Gb(budget) + " (" + source + ")");
}

}  // namespace atc::experiment
