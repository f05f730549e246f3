#pragma once
// Statistics of per-pixel errors over the sphere of directions, for the
// validators (validate/map_validation.h, validate/fit_validation.h).
// "Weighted" statistics weigh each value (a pixel's solid angle); "per pixel"
// ones count values. Quantiles are nearest-rank: the smallest value whose
// cumulative weight (or count) reaches q of the total.

#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

namespace mb {

// Pixels of one class and the fraction of the sphere they stand for.
struct DirectionCount {
  std::int64_t pixels = 0;
  double sphere_fraction = 0.0;  // solid angle / 4 pi
};

// Statistics of a per-pixel error over the compared pixels (NaN when none).
struct ErrorStats {
  std::int64_t pixels = 0;
  double median = NAN;  // per pixel
  double p95 = NAN;
  double max = NAN;
  double weighted_median = NAN;  // by solid angle
  double weighted_p95 = NAN;
  double weighted_mean = NAN;
};

// Nearest-rank quantile index of n sorted values.
std::size_t RankIndex(double q, std::size_t n);
// The smallest value of (value, weight) pairs sorted by value whose
// cumulative weight reaches q of `total`.
double WeightedQuantile(const std::vector<std::pair<double, double>>& sorted, double total,
                        double q);
// Of (value, weight) pairs; sorts them in place.
ErrorStats ComputeStats(std::vector<std::pair<double, double>>* values);

}  // namespace mb
