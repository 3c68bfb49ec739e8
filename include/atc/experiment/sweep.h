#pragma once
/// @file
/// Layer 7 (experiment): Monte Carlo sweeps. Run K of a sweep is the base configuration with the
/// [sweep] keys drawn from a counter-based Philox4x64-10 stream keyed by (seed, K) alone, so a
/// run's values do not depend on threads, ranks, completion order or resumption.
///
/// Draw d of run K is philox4x64(counter = {K, d, 0, 0}, key = {seed, "atc-swep"}): its first
/// word gives a uniform in (0, 1) (53 bits), the first two give a normal by Box-Muller. Draws are
/// numbered over the random swept keys in ConfigKeys() order, element by element.
///
/// With grids (config.h, SweptKey) a sweep has G = the product of the grid axes' sizes points
/// and G x sweep.runs runs: run K is draw K / G at grid point K % G (mixed radix over the grid
/// axes in key order, element by element, the last fastest), and the Philox counter above takes
/// the draw K / G in place of K. So every grid point sees the same random values (paired), a run
/// does not depend on sweep.runs, and a sweep without grids (G = 1) is what it always was.
/// Each run's grid values are stored with its draws, in key order: numbers as themselves, a word
/// as its index into the grid's words (the [sweep] section stored in /config lists them).

#include <atomic>
#include <functional>
#include <string>
#include <vector>

#include "atc/experiment/config.h"
#include "atc/experiment/run_result.h"

namespace atc::experiment {

struct RunPlan;  // experiment/run_plan.h (not included: io holds SweepRecords without the solver)

/// The values drawn for run K, and its grid values.
struct Draws {
  std::vector<std::string> names;  ///< "initial.theta_k_hat[2]"
  std::vector<double> values;      ///< the value the key element was set to (a word: its index in the grid)
};

/// Names of every drawn or grid value of the sweep of `base`, in key order, element by element
/// ("initial.theta_k_hat[2]"; a scalar or a word key is its name alone).
std::vector<std::string> DrawNames(const Config& base);

/// G, the number of grid points of the sweep of `base` (1 without grids; a double, so that a
/// product too large for a long can be refused).
double GridPoints(const Config& base);
/// The runs of the whole sweep: G x sweep.runs (Validate keeps it within 1e9).
long SweepRuns(const Config& base);

/// The configuration of run `run` of the sweep of `base`, and the values drawn for it.
/// Throws ConfigError if a draw gives a value its key refuses. Sets Config::effects_loop to
/// UsesEffectsLoop(base).
Config DrawRun(const Config& base, long run, Draws* draws);

/// Applies stored draws (as written in a sweep file) to the base configuration: the replay of a
/// run does not depend on the generator code staying the same.
/// The configuration of one stored run: a file's base configuration with the run's stored draws
/// applied (none for a single run) and the [sweep] section cleared; what `atc run --from` replays
/// and `atc analyze` verifies against; `run` is its index in the sweep (it keys the camera noise,
/// Config::noise_stream); Config::effects_loop is UsesEffectsLoop(base), of the base's [sweep]
/// before it is cleared. Throws ConfigError.
Config StoredRunConfig(const Config& base, const std::vector<std::string>& names, const std::vector<double>& values,
                       long run = 0);
Config ApplyDraws(const Config& base, const std::vector<std::string>& names, const std::vector<double>& values);

/// 64-bit FNV-1a of IdentityIni(base) with sweep.runs = 0: identifies "the same sweep" (its seed, its
/// distributions and grids, which ToIni writes in [sweep]).
std::string ConfigHash(const Config& base);

/// A finished run of a sweep, handed to the sink.
struct SweepRecord {
  long run = 0;
  Draws draws;
  Config config;       ///< the run's own configuration
  RunResult result;    ///< a run refused or failed inside has no samples (an empty log: NaN in the file)
  RunVerdict verdict;  ///< set by SweepOptions::process (the analysis layer); default: not verified
};

struct SweepOptions {
  int threads = 1;
  /// Stop when this becomes true (SIGINT, SIGTERM, SIGHUP): no new run starts, and the runs in
  /// flight are cancelled (Simulator::SetCancelFlag) and not handed to the sink, so that a
  /// resumed sweep runs them again.
  const std::atomic<bool>* stop = nullptr;
  /// Called on the worker thread after each simulation that finished (e.g. to verify it, filling
  /// rec.verdict), with the run's plan, before the sink.
  std::function<void(const RunPlan& plan, SweepRecord& rec)> process;
};

/// Runs the given run indices of the sweep of `base` (validated) on `threads` worker threads
/// (ParallelFor: dynamic scheduling, one Simulator and so one CVODE instance per thread, reused
/// across its runs; each run has its own RunPlan, made once). Each finished run is passed to
/// `sink`, one at a time (under a lock, on the worker thread that ran it), in completion order.
/// Whatever goes wrong inside one run is that run's result and the sweep goes on: a drawn
/// configuration that is invalid is recorded with status "invalid_config", any other exception
/// (in the simulation or in `process`) with status "internal_error", each with its message.
/// An exception of the sink stops the sweep (no new runs) and is rethrown, as is a failure to
/// start the threads (ThreadStartError, after the runs of the threads that started are handed
/// on). Returns the number of runs handed to the sink.
long RunSweep(const Config& base, const std::vector<long>& runs, const SweepOptions& options,
              const std::function<void(SweepRecord&)>& sink);

}  // namespace atc::experiment
