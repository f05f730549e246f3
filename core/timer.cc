#include "core/timer.h"

#include <sstream>

namespace mb {

void StageTimes::Add(const std::string& name, Clock::time_point since) {
  AddSeconds(name, SecondsSince(since));
}

void StageTimes::AddSeconds(const std::string& name, double seconds) {
  for (auto& [n, s] : stages_) {
    if (n == name) {
      s += seconds;
      return;
    }
  }
  stages_.emplace_back(name, seconds);
}

double StageTimes::Seconds(const std::string& name) const {
  for (const auto& [n, s] : stages_) {
    if (n == name) return s;
  }
  return 0.0;
}

std::string StageTimes::Summary() const {
  std::ostringstream os;
  os.precision(3);
  for (size_t i = 0; i < stages_.size(); ++i) {
    os << (i ? ", " : "") << stages_[i].first << " " << stages_[i].second << " s";
  }
  return os.str();
}

}  // namespace mb
