#pragma once
/// @file
/// Layer 7 (experiment): the one worker pool of the project (atc sweep's runs, atc analyze's
/// verifications). Drake's MonteCarloSimulation and Python's concurrent.futures do the same:
/// indices handed out one at a time, the first error kept and re-raised on the caller's thread.

#include <cstddef>
#include <functional>
#include <stdexcept>

namespace atc::experiment {

/// A worker thread could not be started (a process or memory limit). The message names the
/// thread and says to pass fewer --threads; the callers turn it into one line and exit 1.
struct ThreadStartError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

/// Calls body(i, worker) for i in [0, n) on min(threads, n) worker threads, worker in [0,
/// threads) naming the thread (for per-thread state the caller keeps, such as one Simulator
/// each). Each thread takes the next index when it is done with one (dynamic scheduling), so
/// indices start in order but finish in any order.
///
/// - body returns false: no index starts after the ones in flight (a stop request); ParallelFor
///   returns normally once they are done.
/// - body throws: the first exception is kept, no new index starts, the threads finish the
///   indices in flight, and it is rethrown on the calling thread once every thread has stopped.
///   (An exception never leaves a worker thread: that would be std::terminate.)
/// - a thread cannot be started: the threads that did start finish their indices in flight and
///   stop, and ParallelFor throws ThreadStartError (rather than a body's exception, if both).
void ParallelFor(size_t n, int threads, const std::function<bool(size_t i, int worker)>& body);

}  // namespace atc::experiment
