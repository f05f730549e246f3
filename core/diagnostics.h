#pragma once
// What library code tells the user that is neither an error nor a result:
// warnings (a photo was repaired, the focal length was assumed, values were
// clamped to the half-float range) and notes (a file was written, a job's
// summary line).
//
// Library code never writes to std::cerr itself; it hands each message to a
// Diagnostics sink chosen by the caller. The CLI's sink prints them on
// stderr; a batch or a test can keep them instead. A job's options carry a
// `Diagnostics*`; nullptr means DefaultDiagnostics() (stderr), so that a
// library user who does nothing sees what the CLI user sees.

#include <mutex>
#include <string>
#include <vector>

namespace mb {

enum class Severity {
  kNote,     // printed as it is
  kWarning,  // printed as "mirrorball: warning: <text>"
};

struct Diagnostic {
  Severity severity = Severity::kNote;
  std::string text;  // one line, without the trailing newline
};

class Diagnostics {
 public:
  virtual ~Diagnostics() = default;
  // Called from any thread.
  virtual void Report(const Diagnostic& message) = 0;

  void Warn(const std::string& text) { Report({Severity::kWarning, text}); }
  void Note(const std::string& text) { Report({Severity::kNote, text}); }
};

// The text as the CLI prints it, without the newline.
std::string FormatDiagnostic(const Diagnostic& message);

// Prints each message on stderr as one whole line (FormatDiagnostic),
// whatever thread reports it.
class StderrDiagnostics final : public Diagnostics {
 public:
  void Report(const Diagnostic& message) override;
};

// Keeps the messages, in the order they were reported.
class RecordingDiagnostics final : public Diagnostics {
 public:
  void Report(const Diagnostic& message) override;
  std::vector<Diagnostic> messages() const;
  // How many warnings whose text contains `part`.
  int CountWarnings(const std::string& part) const;

 private:
  mutable std::mutex mutex_;
  std::vector<Diagnostic> messages_;
};

// Drops every message (quiet runs).
class NullDiagnostics final : public Diagnostics {
 public:
  void Report(const Diagnostic&) override {}
};

// The process-wide StderrDiagnostics.
Diagnostics& DefaultDiagnostics();
// `sink`, or DefaultDiagnostics() when it is null.
inline Diagnostics& DiagnosticsOrDefault(Diagnostics* sink) {
  return sink != nullptr ? *sink : DefaultDiagnostics();
}

}  // namespace mb
