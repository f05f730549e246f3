#pragma once
// The one parallel loop of mirrorball, deterministic by construction.
//
// [0, n) is cut into blocks of `grain` consecutive items; the blocks depend
// only on n and grain, never on the number of threads. Threads (the calling
// one included) take the blocks in turn. When fn(begin, end) writes only
// what belongs to its items, or keeps a partial result per block that the
// caller combines in block order, the result is bit-identical for any thread
// count (docs/conventions.md, determinism).

#include <cstddef>
#include <functional>

namespace mb {

// The number of threads to use for a `--threads` value: the value itself
// when > 0, else the hardware's (std::thread::hardware_concurrency, at least
// 1).
int ResolveThreads(int threads);

// The number of blocks ParallelFor cuts [0, n) into: ceil(n / grain).
std::size_t NumBlocks(std::size_t n, std::size_t grain);

// Calls fn(begin, end) once per block of [0, n) (see above) on up to
// ResolveThreads(threads) threads, and returns when all have finished. An
// exception thrown by fn is rethrown here (the first one; the remaining
// blocks are skipped). grain >= 1.
void ParallelFor(std::size_t n, int threads,
                 const std::function<void(std::size_t begin, std::size_t end)>& fn,
                 std::size_t grain = 1);

}  // namespace mb
