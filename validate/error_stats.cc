#include "validate/error_stats.h"

#include <algorithm>

namespace mb {

size_t RankIndex(double q, size_t n) {
  const double k = std::ceil(q * static_cast<double>(n)) - 1.0;
  return static_cast<size_t>(std::clamp(k, 0.0, static_cast<double>(n - 1)));
}

double WeightedQuantile(const std::vector<std::pair<double, double>>& sorted, double total,
                        double q) {
  const double target = q * total;
  double cumulative = 0.0;
  for (const auto& [value, weight] : sorted) {
    cumulative += weight;
    if (cumulative >= target) return value;
  }
  return sorted.back().first;
}

ErrorStats ComputeStats(std::vector<std::pair<double, double>>* values) {
  ErrorStats s;
  s.pixels = static_cast<std::int64_t>(values->size());
  if (values->empty()) return s;
  std::sort(values->begin(), values->end());
  const auto& v = *values;
  s.median = v[RankIndex(0.5, v.size())].first;
  s.p95 = v[RankIndex(0.95, v.size())].first;
  s.max = v.back().first;
  double total = 0.0, sum = 0.0;
  for (const auto& [value, weight] : v) {
    total += weight;
    sum += weight * value;
  }
  if (total > 0.0) {
    s.weighted_median = WeightedQuantile(v, total, 0.5);
    s.weighted_p95 = WeightedQuantile(v, total, 0.95);
    s.weighted_mean = sum / total;
  }
  return s;
}

}  // namespace mb
