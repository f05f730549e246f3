#pragma once
// Bad input or bad options (the second error tier): an exception carrying a
// message that names the file or option and the problem. The CLI turns it into
// a message on stderr and a documented exit status; nothing is written.

#include <stdexcept>
#include <string>

namespace mb {

// Exit statuses of the `mirrorball` binary (documented in README.md).
enum ExitStatus : int {
  kExitOk = 0,
  kExitFailure = 1,      // a runtime outcome: e.g. the fit did not converge
  kExitUsage = 2,        // bad command line, bad options, unreadable or invalid input
  kExitNoBall = 3,       // no ball was found in the photo
  kExitOutputError = 4,  // an output could not be written
  // 128 + the signal number: interrupted (SIGINT 130, SIGTERM 143, SIGHUP
  // 129); temporary files are removed (core/file_util.h).
  kExitInterrupted = 130,
};

class InputError : public std::runtime_error {
 public:
  explicit InputError(const std::string& message, int exit_status = kExitUsage)
      : std::runtime_error(message), exit_status_(exit_status) {}
  int exit_status() const { return exit_status_; }

 private:
  int exit_status_;
};

}  // namespace mb
