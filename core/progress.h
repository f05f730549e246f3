#pragma once
// Progress of long work on a terminal.
//
// Progress draws a one-line bar on stderr ("unwrap [######    ] 3/5 cube map")
// only when stderr is a terminal and the user did not ask for quiet; it is
// silent otherwise, so logs and pipes stay clean. (The time each stage took:
// core/timer.h.)

#include <string>

namespace mb {

// Whether stderr is a terminal (isatty).
bool StderrIsTerminal();

// A status line redrawn in place ("\r", erase line, `text`; no newline), and
// its end (a newline). For terminals only: callers check StderrIsTerminal().
void DrawStatusLine(const std::string& text);
void EndStatusLine();

class Progress {
 public:
  // `total` steps; enabled = draw at all (e.g. StderrIsTerminal() && !quiet).
  Progress(std::string label, int total, bool enabled);
  ~Progress();  // ends the line if one was drawn
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  // Marks the start of step `done + 1` named `what`, after `done` steps.
  void Step(int done, const std::string& what);
  // Ends the bar's line (idempotent).
  void Finish();
  bool enabled() const { return enabled_; }

 private:
  std::string label_;
  int total_;
  bool enabled_;
  bool drawn_ = false;
};

}  // namespace mb
