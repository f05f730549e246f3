#pragma once
// The failures a user is told about (docs/conventions.md, "Errors"). A bug is
// an MB_CHECK (core/check.h) and aborts; everything else that stops a command
// is one of the exceptions below, carrying a message that names the file or
// option and the problem, and the exit status of the `mirrorball` binary. The
// CLI prints the message on stderr and exits with the status; nothing is
// written (core/file_util.h OutputTransaction).
//
//   InputError    bad command line, bad options, an unreadable or invalid
//                 input                                   kExitUsage (2)
//   OutputError   an output cannot be written (a missing or read-only
//                 folder, a full disk, an input in the way) kExitOutputError (4)
//   OutcomeError  the inputs are fine but the job cannot give a trustworthy
//                 result: no ball was found (kExitNoBall, 3), the fit did
//                 not converge (kExitFailure, 1)
//
// Code that only needs the status catches mb::Error.

#include <stdexcept>
#include <string>

namespace mb {

// Exit statuses of the `mirrorball` binary (docs/commands.md).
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

// The base of the three: a message for the user and an exit status.
class Error : public std::runtime_error {
 public:
  Error(const std::string& message, int exit_status)
      : std::runtime_error(message), exit_status_(exit_status) {}
  int exit_status() const { return exit_status_; }

 private:
  int exit_status_;
};

class InputError : public Error {
 public:
  // `exit_status` other than kExitUsage is kept for the callers written
  // before OutputError and OutcomeError existed (detection's); new code
  // throws those instead.
  explicit InputError(const std::string& message, int exit_status = kExitUsage)
      : Error(message, exit_status) {}
};

class OutputError : public Error {
 public:
  explicit OutputError(const std::string& message) : Error(message, kExitOutputError) {}
};

class OutcomeError : public Error {
 public:
  // kExitNoBall or kExitFailure.
  explicit OutcomeError(const std::string& message, int exit_status = kExitFailure)
      : Error(message, exit_status) {}
};

}  // namespace mb
