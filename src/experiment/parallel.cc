// ParallelFor: dynamic scheduling over worker threads, the first error rethrown, a thread that
// cannot start an error (include/atc/experiment/parallel.h).
#include "atc/experiment/parallel.h"

#include <algorithm>
#include <atomic>
#include <exception>
#include <mutex>
#include <string>
#include <system_error>
#include <thread>
#include <vector>

namespace atc::experiment {

void ParallelFor(size_t n, int threads, const std::function<bool(size_t i, int worker)>& body) {
  const int count = static_cast<int>(std::min<size_t>(static_cast<size_t>(std::max(1, threads)), n));
  std::atomic<size_t> next{0};
  std::mutex m;
  std::exception_ptr error;
  auto worker = [&](int w) {
    for (size_t i; (i = next.fetch_add(1)) < n;) {
      bool go_on = false;
      try {
        go_on = body(i, w);
      } catch (...) {
        std::lock_guard<std::mutex> lock(m);
        if (!error) error = std::current_exception();
      }
      if (!go_on) {
        next.store(n);  // no new index; those in flight finish
        return;
      }
    }
  };
  std::vector<std::thread> pool;
  std::string start_error;
  try {
    for (int w = 0; w < count; ++w) pool.emplace_back(worker, w);
  } catch (const std::system_error& e) {
    next.store(n);
    start_error = "could not start worker thread " + std::to_string(pool.size() + 1) + " of " +
                  std::to_string(count) + " (" + e.what() + "); pass fewer --threads";
  }
  for (std::thread& t : pool) t.join();
  if (!start_error.empty()) throw ThreadStartError(start_error);  // first: it is what to fix
  if (error) std::rethrow_exception(error);
}

}  // namespace atc::experiment
