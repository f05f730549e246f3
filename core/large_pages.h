#pragma once
// An allocator for the large pixel buffers (core/image.h): blocks of 4 MB and
// more are aligned to 2 MB and marked for transparent huge pages
// (madvise(MADV_HUGEPAGE), honoured by Linux's default THP mode "madvise").
//
// Why: the first write to each 4 kB page of a fresh allocation is a page
// fault, and on virtual machines a fault costs several microseconds; zeroing
// a 2048 x 1024 RGBA float map (32 MB, 8192 pages) took 80 ms on the 2-core
// VM this was measured on, against 3 ms with 2 MB pages (bench_unwrap's
// BM_AllocateMap). Elsewhere the hint is ignored and this is plain
// aligned_alloc.

#include <cstddef>
#include <cstdlib>
#include <new>

namespace mb {

void* AllocateLargePages(std::size_t bytes);  // never null; throws std::bad_alloc
inline void FreeLargePages(void* p) { std::free(p); }

template <typename T>
struct LargePageAllocator {
  using value_type = T;
  LargePageAllocator() = default;
  template <typename U>
  LargePageAllocator(const LargePageAllocator<U>&) {}  // NOLINT: rebinding is implicit
  T* allocate(std::size_t n) {
    if (n > static_cast<std::size_t>(-1) / sizeof(T)) throw std::bad_alloc();
    return static_cast<T*>(AllocateLargePages(n * sizeof(T)));
  }
  void deallocate(T* p, std::size_t) { FreeLargePages(p); }
  template <typename U>
  bool operator==(const LargePageAllocator<U>&) const {
    return true;
  }
  template <typename U>
  bool operator!=(const LargePageAllocator<U>&) const {
    return false;
  }
};

}  // namespace mb
