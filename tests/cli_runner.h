#pragma once
// Runs the built `mirrorball` binary in a subprocess and captures what it
// prints, for the integration tests.

#include <string>
#include <vector>

namespace mb::testing {

struct RunResult {
  int exit_status = -1;
  std::string out;  // stdout
  std::string err;  // stderr
};

// Path of the binary under test (MB_BINARY_DIR/mirrorball).
std::string MirrorballPath();

// Runs the binary with the given arguments (no shell, no quoting issues).
RunResult RunMirrorball(const std::vector<std::string>& args);

// A fresh, empty folder for one test, removed by the caller or left in
// TempDir for inspection on failure.
std::string FreshTempDir(const std::string& name);

}  // namespace mb::testing
