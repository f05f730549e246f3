#include "core/diagnostics.h"

#include <cstdio>

namespace mb {

std::string FormatDiagnostic(const Diagnostic& message) {
  return message.severity == Severity::kWarning ? "mirrorball: warning: " + message.text
                                                : message.text;
}

void StderrDiagnostics::Report(const Diagnostic& message) {
  // One fwrite per line: lines of jobs running on several threads do not
  // interleave.
  const std::string line = FormatDiagnostic(message) + "\n";
  std::fwrite(line.data(), 1, line.size(), stderr);
  std::fflush(stderr);
}

void RecordingDiagnostics::Report(const Diagnostic& message) {
  std::lock_guard<std::mutex> lock(mutex_);
  messages_.push_back(message);
}

std::vector<Diagnostic> RecordingDiagnostics::messages() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return messages_;
}

int RecordingDiagnostics::CountWarnings(const std::string& part) const {
  std::lock_guard<std::mutex> lock(mutex_);
  int n = 0;
  for (const Diagnostic& m : messages_) {
    n += m.severity == Severity::kWarning && m.text.find(part) != std::string::npos ? 1 : 0;
  }
  return n;
}

Diagnostics& DefaultDiagnostics() {
  static StderrDiagnostics sink;
  return sink;
}

}  // namespace mb
