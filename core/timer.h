#pragma once
// Wall-clock timing: a stopwatch, and the time each named stage of a job took
// (for report.json's "timings" and the summary line).

#include <chrono>
#include <string>
#include <utility>
#include <vector>

namespace mb {

using Clock = std::chrono::steady_clock;

// Seconds from `since` to now.
inline double SecondsSince(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// Started when made; Seconds() reads it, Restart() starts it again.
class Stopwatch {
 public:
  Stopwatch() : start_(Clock::now()) {}
  double Seconds() const { return SecondsSince(start_); }
  Clock::time_point start() const { return start_; }
  void Restart() { start_ = Clock::now(); }

 private:
  Clock::time_point start_;
};

class StageTimes {
 public:
  using Clock = mb::Clock;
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
