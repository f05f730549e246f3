#include "core/parallel.h"

#include <algorithm>
#include <atomic>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

#include "core/check.h"

namespace mb {

int ResolveThreads(int threads) {
  if (threads > 0) return threads;
  return std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
}

std::size_t NumBlocks(std::size_t n, std::size_t grain) {
  MB_CHECK_GE(grain, std::size_t{1});
  return (n + grain - 1) / grain;
}

void ParallelFor(std::size_t n, int threads,
                 const std::function<void(std::size_t begin, std::size_t end)>& fn,
                 std::size_t grain) {
  const std::size_t blocks = NumBlocks(n, grain);
  if (blocks == 0) return;
  const std::size_t workers = std::min<std::size_t>(ResolveThreads(threads), blocks);
  if (workers <= 1) {
    for (std::size_t b = 0; b < blocks; ++b) fn(b * grain, std::min(n, (b + 1) * grain));
    return;
  }
  std::atomic<std::size_t> next{0};
  std::atomic<bool> failed{false};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto work = [&]() {
    for (std::size_t b = next++; b < blocks && !failed; b = next++) {
      try {
        fn(b * grain, std::min(n, (b + 1) * grain));
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        failed = true;
      }
    }
  };
  std::vector<std::thread> pool;
  pool.reserve(workers - 1);
  for (std::size_t t = 1; t < workers; ++t) pool.emplace_back(work);
  work();
  for (std::thread& t : pool) t.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace mb
