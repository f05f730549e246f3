#pragma once
// Runs the built `mirrorball` binary in a subprocess and captures what it
// prints, for the integration tests.

#include <sys/types.h>

#include <string>
#include <vector>

#include "tests/scratch_dir.h"  // FreshTempDir, for the callers of these tests

namespace mb::testing {

struct RunResult {
  int exit_status = -1;  // the exit status, or 128 + the signal that killed it
  int term_signal = 0;   // the signal that killed it; 0 if it exited
  std::string out;       // stdout
  std::string err;       // stderr
};

// How the child runs, beyond its arguments.
struct RunOptions {
  // Extra environment variables, "NAME=VALUE".
  std::vector<std::string> env;
  // The child's RLIMIT_FSIZE in bytes (no file can grow beyond it: a disk
  // that fills up); -1: unchanged.
  long long file_size_limit_bytes = -1;
  // Run as the user "nobody" (uid and gid 65534) when the tests run as root,
  // who may read any file: for tests of files the user may not read.
  bool as_nobody_if_root = false;
};

// Path of the binary under test (MB_BINARY_DIR/mirrorball).
std::string MirrorballPath();

// Runs the binary with the given arguments (no shell, no quoting issues).
RunResult RunMirrorball(const std::vector<std::string>& args, const RunOptions& options = {});

// A run in the background, for tests that signal it.
class RunningMirrorball {
 public:
  RunningMirrorball(const std::vector<std::string>& args, const RunOptions& options = {});
  ~RunningMirrorball();  // kills and reaps the child if Wait() was not called
  RunningMirrorball(const RunningMirrorball&) = delete;
  RunningMirrorball& operator=(const RunningMirrorball&) = delete;

  pid_t pid() const { return pid_; }
  // Whether the child has ended (it is reaped then; Wait() returns at once).
  bool Finished();
  RunResult Wait();

 private:
  pid_t pid_ = -1;
  bool reaped_ = false;
  int status_ = 0;
  std::string dir_;
};

}  // namespace mb::testing
