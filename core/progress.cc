#include "core/progress.h"

#include <unistd.h>

#include <algorithm>
#include <cstdio>

namespace mb {

bool StderrIsTerminal() { return isatty(STDERR_FILENO) == 1; }

void DrawStatusLine(const std::string& text) {
  std::fprintf(stderr, "\r\033[K%s", text.c_str());
  std::fflush(stderr);
}

void EndStatusLine() {
  std::fprintf(stderr, "\n");
  std::fflush(stderr);
}

Progress::Progress(std::string label, int total, bool enabled)
    : label_(std::move(label)), total_(std::max(total, 1)), enabled_(enabled) {}

Progress::~Progress() { Finish(); }

void Progress::Step(int done, const std::string& what) {
  if (!enabled_) return;
  constexpr int kWidth = 24;
  const int d = std::clamp(done, 0, total_);
  const int filled = d * kWidth / total_;
  std::string bar(static_cast<size_t>(filled), '#');
  bar.resize(kWidth, ' ');
  // \r and the erase-line code redraw the same line; the text is short enough
  // not to wrap on a normal terminal.
  std::fprintf(stderr, "\r\033[K%s [%s] %d/%d %s", label_.c_str(), bar.c_str(), d, total_,
               what.c_str());
  std::fflush(stderr);
  drawn_ = true;
}

void Progress::Finish() {
  if (!drawn_) return;
  std::fprintf(stderr, "\r\033[K");
  std::fflush(stderr);
  drawn_ = false;
}

}  // namespace mb
