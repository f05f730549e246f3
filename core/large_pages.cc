#include "core/large_pages.h"

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace mb {
namespace {

constexpr std::size_t kHugePage = std::size_t{2} << 20;
// Below this the rounding to whole huge pages would waste too much.
constexpr std::size_t kLargeBlock = std::size_t{4} << 20;

}  // namespace

void* AllocateLargePages(std::size_t bytes) {
  if (bytes < kLargeBlock) {
    void* p = std::malloc(bytes == 0 ? 1 : bytes);
    if (!p) throw std::bad_alloc();
    return p;
  }
  if (bytes > static_cast<std::size_t>(-1) - kHugePage) throw std::bad_alloc();
  const std::size_t rounded = (bytes + kHugePage - 1) / kHugePage * kHugePage;
  void* p = std::aligned_alloc(kHugePage, rounded);
  if (!p) throw std::bad_alloc();
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  madvise(p, rounded, MADV_HUGEPAGE);  // a hint: failure only costs speed
#endif
  return p;
}

}  // namespace mb
