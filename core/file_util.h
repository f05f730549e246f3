#pragma once
// Writing small text outputs (JSON reports) atomically: to a temporary file in
// the destination folder, then renamed over the destination, so a failure or
// an interrupt never leaves a truncated file.

#include <string>

namespace mb {

// Throws InputError(kExitOutputError) naming the file when it cannot write.
void WriteTextFileAtomic(const std::string& path, const std::string& contents);

// The whole file; throws InputError naming the file when it cannot be read.
std::string ReadTextFile(const std::string& path);

}  // namespace mb
