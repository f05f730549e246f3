#pragma once
// Progress of long work on a terminal, and the time each stage took.
//
// Progress draws a one-line bar on stderr ("unwrap [######    ] 3/5 cube map")
// only when stderr is a terminal and the user did not ask for quiet; it is
// silent otherwise, so logs and pipes stay clean. StageTimes collects the
// wall time of named stages for the report and the summary line.

#include <chrono>
#include <string>
#include <utility>
#include <vector>

namespace mb {

// Whether stderr is a terminal (isatty).
bool StderrIsTerminal();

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

class StageTimes {
 public:
  using Clock = std::chrono::steady_clock;
  // Adds the time since `since` to stage `name` (stages keep first-use order).
  void Add(const std::string& name, Clock::time_point since);
  void AddSeconds(const std::string& name, double seconds);
  double Seconds(const std::string& name) const;  // 0 when absent
  const std::vector<std::pair<std::string, double>>& stages() const { return stages_; }
  // "read 0.21 s, detect+fit 0.35 s, resample 0.80 s" (3 significant digits).
  std::string Summary() const;

 private:
  std::vector<std::pair<std::string, double>> stages_;
};

}  // namespace mb
