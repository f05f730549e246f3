#include "capture/internal/pyramid.h"

#include <algorithm>
#include <cmath>

namespace mb::detect_internal {
namespace {

// The pyramid stops halving when the short side would drop below this (px).
constexpr int kMinLevelShortSide = 24;
// The least noise assumed of a pyramid level (encoded values, white = 1):
// the rounding noise q / sqrt(12) of a half float at white, q = 2^-11 (half
// is what most renderers write). The levels' edge thresholds are multiples
// of their noise; on a noise-free photo they would fall to nothing and every
// ripple of a smooth background count as an edge.
constexpr double kMinLevelNoise = 1.0 / (2048.0 * 3.4641016151377544);  // 2^-11 / sqrt(12)
// A photo is clipped at its largest channel value if at least this fraction
// of a sparse sample of its pixels reach it (8- and 16-bit photos decoded).
constexpr double kMinClippedFraction = 1e-3;

// sRGB encoding of v / white in [0, 1] through a table (linear
// interpolation: error below 1e-4, far below the 8-bit step).
class SrgbEncoder {
 public:
  static constexpr int kSize = 8192;
  explicit SrgbEncoder(double white) : scale_(kSize / white), table_(kSize + 2) {
    for (int i = 0; i <= kSize + 1; ++i) {
      table_[i] = LinearToSrgb(std::min(1.0f, static_cast<float>(i) / kSize));
    }
  }
  float operator()(float v) const {
    const float pos = std::clamp(static_cast<float>(v * scale_), 0.0f, static_cast<float>(kSize));
    const int i = static_cast<int>(pos);
    return table_[i] + (pos - i) * (table_[i + 1] - table_[i]);
  }

 private:
  double scale_;
  std::vector<float> table_;
};

}  // namespace

Pyramid BuildPyramid(const Image& photo, int coarse_size_px, int threads) {
  Pyramid pyr;
  const int long_side = std::max(photo.width, photo.height);
  const int factor = std::max(1, (long_side + kFineMaxSide - 1) / kFineMaxSide);
  pyr.levels.push_back(BlockAverageLuma(photo, factor, threads));
  while (std::max(pyr.levels.back().w, pyr.levels.back().h) > coarse_size_px &&
         std::min(pyr.levels.back().w, pyr.levels.back().h) >= 2 * kMinLevelShortSide) {
    pyr.levels.push_back(HalveLuma(pyr.levels.back()));
  }
  if (photo.encoding == Encoding::kLinear) {
    // White: the 99.5th percentile of the coarsest level, 1 for photos in
    // display range, so that HDR highlights do not crush the rest.
    std::vector<float> v = pyr.levels.back().values;
    const size_t k = std::min(v.size() - 1, static_cast<size_t>(0.995 * v.size()));
    std::nth_element(v.begin(), v.begin() + k, v.end());
    pyr.white = std::max(static_cast<double>(v[k]), 1e-12);
    if (pyr.white < 1.0 && v[k] > 0.05f) pyr.white = 1.0;
    const SrgbEncoder encode(pyr.white);
    for (LumaPlane& p : pyr.levels) {
      for (float& x : p.values) x = encode(x);
    }
  }
  for (const LumaPlane& p : pyr.levels) {
    pyr.noise.push_back(std::max(kMinLevelNoise, EstimateNoiseSigma(p)));
  }
  return pyr;
}

float ClipValue(const Image& photo) {
  const int step = std::max(
      1, static_cast<int>(std::sqrt(static_cast<double>(photo.width) * photo.height / 250000.0)));
  float max_v = 0.0f;
  size_t at_max = 0, total = 0;
  const int ch = std::min(photo.channels, 3);
  for (int y = 0; y < photo.height; y += step) {
    for (int x = 0; x < photo.width; x += step) {
      const float* px = photo.pixels.data() + photo.index(x, y);
      for (int c = 0; c < ch; ++c) {
        ++total;
        if (px[c] > max_v) {
          max_v = px[c];
          at_max = 1;
        } else if (px[c] == max_v) {
          ++at_max;
        }
      }
    }
  }
  if (max_v <= 0.0f || static_cast<double>(at_max) < kMinClippedFraction * total) return 0.0f;
  return max_v;
}

const LumaPlane& LevelForRadius(const Pyramid& pyr, double photo_radius, double radius,
                                int* index) {
  *index = 0;
  for (int li = 0; li < static_cast<int>(pyr.levels.size()); ++li) {
    if (photo_radius / pyr.levels[li].factor >= radius) *index = li;
  }
  return pyr.levels[*index];
}

Ellipse ToLevel(const Ellipse& e, const LumaPlane* plane) {
  if (plane == nullptr) return e;
  Ellipse out = e;
  out.center_px = plane->FromPhoto(e.center_px);
  out.semi_major_px /= plane->factor;
  out.semi_minor_px /= plane->factor;
  return out;
}

Ellipse ToPhoto(const Ellipse& e, const LumaPlane* plane) {
  if (plane == nullptr) return e;
  Ellipse out = e;
  out.center_px = plane->ToPhoto(e.center_px);
  out.semi_major_px *= plane->factor;
  out.semi_minor_px *= plane->factor;
  return out;
}

Ellipse CircleEllipse(const Eigen::Vector2d& center, double radius) {
  Ellipse e;
  e.center_px = center;
  e.semi_major_px = e.semi_minor_px = radius;
  return e;
}

}  // namespace mb::detect_internal
