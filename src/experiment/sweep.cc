#include "atc/experiment/sweep.h"

#include "atc/experiment/parallel.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/run_plan.h"
#include "atc/experiment/simulation.h"

#include <Random123/philox.h>

#include <cmath>
#include <cstdio>
#include <exception>
#include <limits>
#include <memory>
#include <mutex>
#include <sstream>
#include <stdexcept>

namespace atc::experiment {
namespace {

constexpr unsigned long long kStreamKey = 0x6174632d73776570ULL;  // "atc-swep"

/// Two 53-bit uniforms in (0, 1) from draw d of run K.
void Uniforms(unsigned long long seed, long run, long d, double* u0, double* u1) {
  r123::Philox4x64 gen;
  const r123::Philox4x64::ctr_type ctr = {{static_cast<uint64_t>(run), static_cast<uint64_t>(d), 0, 0}};
  const r123::Philox4x64::key_type key = {{seed, kStreamKey}};
  const r123::Philox4x64::ctr_type r = gen(ctr, key);
  *u0 = (static_cast<double>(r.v[0] >> 11) + 0.5) * 0x1.0p-53;
  *u1 = (static_cast<double>(r.v[1] >> 11) + 0.5) * 0x1.0p-53;
}

double Draw(const SweptKey& s, unsigned long long seed, long run, long d) {
  double u0 = 0, u1 = 0;
  Uniforms(seed, run, d, &u0, &u1);
  switch (s.distribution) {
    case SweptKey::Distribution::kUniform: return s.a + (s.b - s.a) * u0;
    case SweptKey::Distribution::kLogUniform: return std::exp(std::log(s.a) + (std::log(s.b) - std::log(s.a)) * u0);
    case SweptKey::Distribution::kNormal: {
      const double n = std::sqrt(-2.0 * std::log(u0)) * std::cos(2.0 * M_PI * u1);
      return std::min(s.hi, std::max(s.lo, s.a + s.b * n));
    }
    case SweptKey::Distribution::kGrid: break;  // not drawn (DrawRun)
  }
  return 0.0;
}

const KeySpec& Key(const std::string& name) {
  for (const KeySpec& k : ConfigKeys())
    if (k.name == name) return k;
  throw ConfigError("unknown key '" + name + "'");
}

std::vector<double> Numbers(const std::string& text) {
  std::vector<double> v;
  std::istringstream in(text);
  for (double x; in >> x;) v.push_back(x);
  return v;
}

std::string Join(const std::vector<double>& v) {
  std::string out;
  char buf[40];
  for (size_t i = 0; i < v.size(); ++i) {
    std::snprintf(buf, sizeof(buf), "%.17g", v[i]);
    out += (i ? " " : "") + std::string(buf);
  }
  return out;
}

/// Reference values for `factor`: the true parameters for the two estimates, the configured
/// value otherwise.
std::vector<double> Reference(const Config& base, const std::string& key) {
  const KeySpec& k = Key(key);
  return k.reference ? k.reference(base) : Numbers(k.get(base));
}

bool IsGrid(const SweptKey& s) { return s.distribution == SweptKey::Distribution::kGrid; }
bool IsWordGrid(const SweptKey& s) { return IsGrid(s) && !s.words.empty(); }

/// The elements of a swept key: one for a word key.
size_t Elements(const Config& base, const SweptKey& s) { return IsWordGrid(s) ? 1 : Reference(base, s.key).size(); }

/// The index into its values of every grid axis (grid keys in order, element by element) at grid
/// point g: mixed radix, the last axis fastest.
std::vector<size_t> GridIndices(const Config& base, long g) {
  std::vector<size_t> sizes;
  for (const SweptKey& s : base.sweep.keys)
    if (IsGrid(s)) sizes.insert(sizes.end(), Elements(base, s), s.grid.size());
  std::vector<size_t> index(sizes.size());
  for (size_t a = sizes.size(); a-- > 0;) {
    index[a] = static_cast<size_t>(g % static_cast<long>(sizes[a]));
    g /= static_cast<long>(sizes[a]);
  }
  return index;
}

std::string ElementName(const std::string& key, size_t n, size_t i) {
  return n == 1 ? key : key + "[" + std::to_string(i) + "]";
}

}  // namespace

double GridPoints(const Config& base) {
  double points = 1.0;
  for (const SweptKey& s : base.sweep.keys)
    if (IsGrid(s)) points *= std::pow(static_cast<double>(s.grid.size()), static_cast<double>(Elements(base, s)));
  return points;
}

long SweepRuns(const Config& base) { return static_cast<long>(GridPoints(base)) * base.sweep.runs; }

std::vector<std::string> DrawNames(const Config& base) {
  std::vector<std::string> names;
  for (const SweptKey& s : base.sweep.keys) {
    const size_t n = Elements(base, s);
    for (size_t i = 0; i < n; ++i) names.push_back(ElementName(s.key, n, i));
  }
  return names;
}

Config DrawRun(const Config& base, long run, Draws* draws) {
  Config c = base;
  // Run K is draw K / G at grid point K % G: the random values depend on the draw alone, and
  // only random elements count in the Philox counter, so every grid point gets the same ones
  // (and a sweep without grids is numbered as it always was).
  const long points = static_cast<long>(GridPoints(base));
  const long draw = run / points;
  const std::vector<size_t> index = GridIndices(base, run % points);
  c.noise_stream = NoiseStream{base.sweep.seed, draw};
  // One layout for every run: the effects' loop if the base sweeps an effect, also at its off value.
  c.effects_loop = UsesEffectsLoop(base);
  size_t a = 0;
  long d = 0;
  if (draws) *draws = Draws{};
  for (const SweptKey& s : base.sweep.keys) {
    if (IsWordGrid(s)) {
      const size_t w = index[a++];
      if (draws) {
        draws->names.push_back(s.key);
        draws->values.push_back(s.grid[w]);
      }
      Key(s.key).set(c, s.key, s.words[w]);
      continue;
    }
    std::vector<double> v = Reference(base, s.key);
    for (size_t i = 0; i < v.size(); ++i) {
      const double x = IsGrid(s) ? s.grid[index[a++]] : Draw(s, base.sweep.seed, draw, d++);
      v[i] = s.factor ? v[i] * x : x;
      if (Key(s.key).integer) v[i] = std::nearbyint(v[i]);
      if (draws) {
        draws->names.push_back(ElementName(s.key, v.size(), i));
        draws->values.push_back(v[i]);
      }
    }
    Key(s.key).set(c, s.key, Join(v));
  }
  return c;
}

Config ApplyDraws(const Config& base, const std::vector<std::string>& names, const std::vector<double>& values) {
  if (names != DrawNames(base) || values.size() != names.size())
    throw ConfigError("the stored draws do not match the stored [sweep] section");
  Config c = base;
  size_t d = 0;
  for (const SweptKey& s : base.sweep.keys) {
    if (IsWordGrid(s)) {
      // A word is stored as its index into the grid's words of the stored [sweep] section.
      const double w = values[d++];
      if (!(w >= 0 && w < static_cast<double>(s.words.size()) && w == std::floor(w)))
        throw ConfigError("the stored draw " + Join({w}) + " of " + s.key + " is not an index into its grid (" + s.spec + ")");
      Key(s.key).set(c, s.key, s.words[static_cast<size_t>(w)]);
      continue;
    }
    std::vector<double> v = Reference(base, s.key);
    for (size_t i = 0; i < v.size(); ++i) v[i] = values[d++];
    Key(s.key).set(c, s.key, Join(v));
  }
  return c;
}

Config StoredRunConfig(const Config& base, const std::vector<std::string>& names, const std::vector<double>& values,
                       long run) {
  Config c = names.empty() && values.empty() ? base : ApplyDraws(base, names, values);
  if (base.sweep.runs > 0) c.noise_stream = NoiseStream{base.sweep.seed, run / static_cast<long>(GridPoints(base))};
  c.effects_loop = UsesEffectsLoop(base);  // decided by the base's [sweep], cleared below
  c.sweep = SweepConfig{};
  for (const SweptKey& s : base.sweep.keys)  // a grid of trajectory.type gave the base its other types' keys
    if (s.key == "trajectory.type") ForgetOtherTrajectoryKeys(c);
  return c;
}

std::string ConfigHash(const Config& base) {
  Config c = base;
  c.sweep.runs = 0;  // the same sweep may be run with more or fewer runs (shards, --runs)
  const std::string text = IdentityIni(c);  // every trajectory key, as ToIni wrote before: hashes stay
  unsigned long long h = 1469598103934665603ULL;
  for (unsigned char ch : text) {
    h ^= ch;
    h *= 1099511628211ULL;
  }
  char buf[20];
  std::snprintf(buf, sizeof(buf), "%016llx", h);
  return buf;
}

namespace {

/// The record of a run that has no result (refused, or failed inside): its status and message,
/// the model's figures as NaN, and no samples (an empty log of the model's sizes: the file's
/// samples of it stay NaN). Nothing here grows with the run's samples, so a run that failed for
/// want of memory (std::bad_alloc) is recorded too.
void RecordFailure(const Config& base, const closed_loop::Model& shape, const char* status, const std::string& message,
                   SweepRecord* rec) {
  rec->result = RunResult{};
  rec->result.log.Resize(0, shape.size(), shape.channel_size());
  rec->result.summary.figures.assign(shape.figures().size(), std::numeric_limits<double>::quiet_NaN());
  rec->result.summary.status = status;
  rec->result.summary.message = message;
  rec->verdict = RunVerdict{};
  if (rec->draws.names.empty()) rec->draws.names = DrawNames(base);
  if (rec->config.sweep.keys.empty()) rec->config = base;
}

/// Draws, plans, simulates and processes run rec->run. Whatever goes wrong inside is the run's
/// result. Returns false if the run was cancelled (it is not a result).
bool RunOne(const Config& base, const closed_loop::Model& shape, const SweepOptions& options, Simulator& sim,
            SweepRecord* rec) {
  try {
    rec->config = DrawRun(base, rec->run, &rec->draws);
    const RunPlan plan = MakeRunPlan(rec->config);  // validates: a refused draw is recorded below
    sim.Run(plan, rec->result);
    if (rec->result.summary.status == status::kCancelled) return false;
    if (options.process) options.process(plan, *rec);
  } catch (const ConfigError& e) {
    // The drawn configuration is refused (e.g. J^ singular at t = 0): record it, go on.
    RecordFailure(base, shape, status::kInvalidConfig, e.what(), rec);
  } catch (const std::exception& e) {
    RecordFailure(base, shape, status::kInternalError, e.what(), rec);
  } catch (...) {
    RecordFailure(base, shape, status::kInternalError, "an exception that is not a std::exception", rec);
  }
  return true;
}

}  // namespace

long RunSweep(const Config& base, const std::vector<long>& runs, const SweepOptions& options,
              const std::function<void(SweepRecord&)>& sink) {
  auto stopped = [&] { return options.stop && options.stop->load(); };
  // The loop's declarations (sizes, figures), for the records of runs without a result:
  // controller.type cannot be swept and Validate refuses a grid value that changes them, so
  // every run has these.
  const std::unique_ptr<closed_loop::Model> shape = MakeModel(base);
  const int threads = std::max(1, options.threads);
  std::vector<std::unique_ptr<Simulator>> sims(static_cast<size_t>(threads));
  std::mutex sink_lock;
  long done = 0;
  ParallelFor(runs.size(), threads, [&](size_t i, int worker) {
    if (stopped()) return false;
    std::unique_ptr<Simulator>& sim = sims[static_cast<size_t>(worker)];
    if (!sim) {
      sim = std::make_unique<Simulator>();
      sim->SetCancelFlag(options.stop);
    }
    SweepRecord rec;
    rec.run = runs[i];
    if (!RunOne(base, *shape, options, *sim, &rec)) return false;  // cancelled: redone on --resume
    std::lock_guard<std::mutex> lock(sink_lock);
    sink(rec);  // an exception stops the sweep (ParallelFor)
    ++done;
    return true;
  });
  return done;
}

}  // namespace atc::experiment
