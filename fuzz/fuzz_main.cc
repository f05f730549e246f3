// The libFuzzer entry point of one harness; MB_FUZZ_TARGET names the target
// function in fuzz_targets.h (set by fuzz/CMakeLists.txt).

#include "fuzz/fuzz_targets.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return mb::fuzz::MB_FUZZ_TARGET(data, size);
}
