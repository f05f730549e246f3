#pragma once
// Small numeric helpers that every module uses, defined once.

#include <algorithm>
#include <cmath>
#include <vector>

namespace mb {

inline constexpr double kDegToRad = M_PI / 180.0;
inline constexpr double kRadToDeg = 180.0 / M_PI;
// The standard deviation of a normal distribution is 1.4826 times its median
// absolute deviation.
inline constexpr double kMadToSigma = 1.4826;

// The value of rank n / 2 (for an even count the upper of the two middle
// values, not their mean, so that it is always one of the values); 0 for no
// values. Takes a copy: the order of the caller's values is kept.
inline double Median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + mid, values.end());
  return values[mid];
}

}  // namespace mb
