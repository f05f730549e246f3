#include "core/parallel.h"

#include <atomic>
#include <cmath>
#include <stdexcept>
#include <vector>

#include <gtest/gtest.h>

namespace mb {
namespace {

// Every item visited exactly once, in blocks of `grain` that do not depend on
// the thread count.
TEST(ParallelForTest, VisitsEveryItemOnceInBlocksIndependentOfThreads) {
  for (const std::size_t n : {0, 1, 7, 64, 1000}) {
    for (const std::size_t grain : {1, 3, 16}) {
      std::vector<std::vector<std::pair<std::size_t, std::size_t>>> blocks_by_threads;
      for (const int threads : {1, 2, 3, 8}) {
        std::vector<std::atomic<int>> seen(n);
        std::vector<std::pair<std::size_t, std::size_t>> blocks(NumBlocks(n, grain));
        ParallelFor(
            n, threads,
            [&](std::size_t begin, std::size_t end) {
              ASSERT_LT(begin, end);
              ASSERT_EQ(begin % grain, 0u);
              blocks[begin / grain] = {begin, end};
              for (std::size_t i = begin; i < end; ++i) ++seen[i];
            },
            grain);
        for (std::size_t i = 0; i < n; ++i) EXPECT_EQ(seen[i], 1) << "n " << n << " item " << i;
        blocks_by_threads.push_back(blocks);
      }
      for (const auto& b : blocks_by_threads) EXPECT_EQ(b, blocks_by_threads[0]);
    }
  }
}

// Per-block partial sums combined in block order: bit-identical at any
// thread count (a sum in thread order would not be).
TEST(ParallelForTest, BlockOrderedReductionIsBitIdenticalAtAnyThreadCount) {
  const std::size_t n = 100000, grain = 256;
  std::vector<double> values(n);
  for (std::size_t i = 0; i < n; ++i) values[i] = std::sin(0.001 * i) * 1e-3 + 1.0 / (i + 1);
  std::vector<double> totals;
  for (const int threads : {1, 2, 5, 16}) {
    std::vector<double> partial(NumBlocks(n, grain), 0.0);
    ParallelFor(
        n, threads,
        [&](std::size_t begin, std::size_t end) {
          double s = 0.0;
          for (std::size_t i = begin; i < end; ++i) s += values[i];
          partial[begin / grain] = s;
        },
        grain);
    double total = 0.0;
    for (double p : partial) total += p;
    totals.push_back(total);
  }
  for (double t : totals) EXPECT_EQ(t, totals[0]);
}

TEST(ParallelForTest, RethrowsTheExceptionOfAWorker) {
  for (const int threads : {1, 4}) {
    EXPECT_THROW(ParallelFor(100, threads,
                             [](std::size_t begin, std::size_t) {
                               if (begin == 42) throw std::runtime_error("item 42");
                             }),
                 std::runtime_error);
  }
}

TEST(ParallelForTest, ResolveThreadsUsesTheHardwareForZero) {
  EXPECT_EQ(ResolveThreads(3), 3);
  EXPECT_GE(ResolveThreads(0), 1);
  EXPECT_GE(ResolveThreads(-1), 1);
}

}  // namespace
}  // namespace mb
