#include "capture/internal/pyramid.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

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

// The texture channel and structure tensor (StructureAndTexture): squared gradients smoothed by
// this sigma (level px), with this floor (a gradient of 0.3 % per px: flat), on a log scale of this
// range (e^12 above the floor is 1), and its edge pixels at least this steep.
constexpr double kTextureSigma = 1.5;
constexpr double kTextureFloor = 1e-5;
constexpr double kTextureLogRange = 12.0;
// The texture channel of a level is the local gradient energy (the trace of
// the structure tensor), as (log(energy + floor) - log(floor)) /
// kTextureLogRange. A mirror ball is
// bounded by a change of texture whether or not its rim has a brightness
// step: inside, the whole environment in one disc, sharp; outside, what the
// photo shows beside it, often out of focus, or fine texture the rim
// averages away.
// The structure tensor of a level (squared gradients, smoothed by
// kTextureSigma) and its texture channel from the tensor's trace.
void StructureAndTexture(const LumaPlane& plane, double noise, StructureTensor* st,
                         LumaPlane* texture) {
  const int w = plane.w, h = plane.h;
  cv::Mat v(h, w, CV_32F, const_cast<float*>(plane.values.data()));
  cv::Mat gx, gy;
  cv::Sobel(v, gx, CV_32F, 1, 0, 3, 1.0 / 8.0, 0.0, cv::BORDER_REPLICATE);
  cv::Sobel(v, gy, CV_32F, 0, 1, 3, 1.0 / 8.0, 0.0, cv::BORDER_REPLICATE);
  cv::Mat jxx = gx.mul(gx), jxy = gx.mul(gy), jyy = gy.mul(gy);
  for (cv::Mat* m : {&jxx, &jxy, &jyy}) {
    cv::GaussianBlur(*m, *m, cv::Size(0, 0), kTextureSigma, 0.0, cv::BORDER_REPLICATE);
  }
  st->w = w;
  st->h = h;
  st->xx.assign(jxx.begin<float>(), jxx.end<float>());
  st->xy.assign(jxy.begin<float>(), jxy.end<float>());
  st->yy.assign(jyy.begin<float>(), jyy.end<float>());
  const double floor = std::max(kTextureFloor, 4.0 * noise * noise);
  texture->w = w;
  texture->h = h;
  texture->factor = plane.factor;
  texture->values.resize(static_cast<size_t>(w) * h);
  const double log_floor = std::log(floor);
  for (size_t i = 0; i < texture->values.size(); ++i) {
    texture->values[i] = static_cast<float>((std::log(st->xx[i] + st->yy[i] + floor) - log_floor) /
                                            kTextureLogRange);
  }
}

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
  pyr.texture.resize(pyr.levels.size());
  pyr.structure.resize(pyr.levels.size());
  for (size_t li = 0; li < pyr.levels.size(); ++li) {
    StructureAndTexture(pyr.levels[li], pyr.noise[li], &pyr.structure[li], &pyr.texture[li]);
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

void StructureTensor::Energies(double x, double y, double ux, double uy, double* along,
                               double* across) const {
  const int x0 = std::clamp(static_cast<int>(std::floor(x)), 0, w - 2);
  const int y0 = std::clamp(static_cast<int>(std::floor(y)), 0, h - 2);
  const double fx = x - x0, fy = y - y0;
  auto bil = [&](const std::vector<float>& p) {
    const size_t i = static_cast<size_t>(y0) * w + x0;
    return (1 - fy) * ((1 - fx) * p[i] + fx * p[i + 1]) +
           fy * ((1 - fx) * p[i + w] + fx * p[i + w + 1]);
  };
  const double a = bil(xx), b = bil(xy), c = bil(yy);
  *along = a * ux * ux + 2 * b * ux * uy + c * uy * uy;
  *across = a * uy * uy - 2 * b * ux * uy + c * ux * ux;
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
