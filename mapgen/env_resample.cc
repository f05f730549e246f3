#include "mapgen/env_resample.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "core/check.h"
#include "core/error.h"
#include "core/parallel.h"

namespace mb {
namespace {

double AngleBetween(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

// Angular size of the output pixel at px: the larger of the angles to the
// right and lower neighbours (directions may be missing near a disc's rim or a
// cross cell's border; then the other neighbour, then the left/upper one).
double PixelAngle(const MapProjection& map, const Eigen::Vector2d& px, const Eigen::Vector3d& dir) {
  double angle = 0.0;
  for (const Eigen::Vector2d& offset : {Eigen::Vector2d(1, 0), Eigen::Vector2d(0, 1),
                                        Eigen::Vector2d(-1, 0), Eigen::Vector2d(0, -1)}) {
    Eigen::Vector3d neighbour;
    if (map.DirFromPixel(px + 0.5 * offset, &neighbour)) {
      angle = std::max(angle, 2.0 * AngleBetween(dir, neighbour));
    }
  }
  return angle;
}

}  // namespace

void SampleLatLongBilinear(const Image& latlong, const Eigen::Vector3d& dir_in_map, float* out) {
  const int w = latlong.width, h = latlong.height;
  // OpenEXR lat-long, inverse of mapgen/projection.h; written out here so this
  // hot loop needs no virtual call.
  const double lon = std::atan2(dir_in_map.x(), dir_in_map.z());
  const double lat = std::atan2(dir_in_map.y(), std::hypot(dir_in_map.x(), dir_in_map.z()));
  double x = (0.5 - lon / (2.0 * M_PI)) * (w - 1);
  const double y = std::clamp((0.5 - lat / M_PI) * (h - 1), 0.0, h - 1.0);
  // Columns 0 and w - 1 are the same longitude: the period is w - 1 texels.
  const double period = w - 1;
  x = std::fmod(x, period);
  if (x < 0) x += period;
  const int x0 = std::min(static_cast<int>(x), w - 2);
  const int y0 = std::min(static_cast<int>(y), h - 2);
  const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
  const int channels = std::min(latlong.channels, 4);
  const float* p00 = &latlong.pixels[latlong.index(x0, y0)];
  const float* p10 = &latlong.pixels[latlong.index(x0 + 1, y0)];
  const float* p01 = &latlong.pixels[latlong.index(x0, y0 + 1)];
  const float* p11 = &latlong.pixels[latlong.index(x0 + 1, y0 + 1)];
  for (int c = 0; c < channels; ++c) {
    const float top = p00[c] + fx * (p10[c] - p00[c]);
    const float bottom = p01[c] + fx * (p11[c] - p01[c]);
    out[c] = top + fy * (bottom - top);
  }
}

Image ResampleLatLong(const Image& latlong, const MapProjection& target,
                      const EnvResampleOptions& options) {
  if (latlong.width < 2 || latlong.height < 2) {
    throw InputError("environment is " + std::to_string(latlong.width) + " x " +
                     std::to_string(latlong.height) + ", too small for a lat-long map");
  }
  MB_CHECK_GE(options.max_supersample, 1);
  MB_CHECK_LE(options.max_supersample, 16);
  const int colour = latlong.channels >= 3 ? 3 : 1;
  Image out(target.width(), target.height(), colour + 1, Encoding::kLinear);
  const double source_texel_rad = M_PI / (latlong.height - 1);
  const Eigen::Matrix3d source_from_output = options.rotation.transpose();

  auto do_rows = [&](size_t row_begin, size_t row_end) {
    std::vector<float> sample(4), sum(4);
    for (int y = static_cast<int>(row_begin); y < static_cast<int>(row_end); ++y) {
      for (int x = 0; x < out.width; ++x) {
        const Eigen::Vector2d px(x, y);
        Eigen::Vector3d centre_dir;
        int k = 2;  // sub-samples per axis where the centre has no direction
        if (target.DirFromPixel(px, &centre_dir)) {
          const double ratio = PixelAngle(target, px, centre_dir) / source_texel_rad;
          k = std::clamp(static_cast<int>(std::ceil(ratio)), 1, options.max_supersample);
        }
        std::fill(sum.begin(), sum.end(), 0.0f);
        int hits = 0;
        for (int j = 0; j < k; ++j) {
          for (int i = 0; i < k; ++i) {
            const Eigen::Vector2d sub(x - 0.5 + (i + 0.5) / k, y - 0.5 + (j + 0.5) / k);
            Eigen::Vector3d dir_in_output;
            if (!target.DirFromPixel(sub, &dir_in_output)) continue;
            SampleLatLongBilinear(latlong, source_from_output * dir_in_output, sample.data());
            for (int c = 0; c < colour; ++c) sum[c] += sample[colour == 1 ? 0 : c];
            ++hits;
          }
        }
        float* o = &out.pixels[out.index(x, y)];
        for (int c = 0; c < colour; ++c) o[c] = hits ? sum[c] / hits : 0.0f;
        o[colour] = static_cast<float>(hits) / (k * k);
      }
    }
  };
  // Pixels are independent: the map is the same at any thread count.
  ParallelFor(out.height, std::min(ResolveThreads(options.threads), 64), do_rows);
  return out;
}

}  // namespace mb
