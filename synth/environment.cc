#include "synth/environment.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "core/check.h"
#include "core/error.h"
#include "core/image_io.h"
#include "core/math_util.h"

namespace mb::synth {
namespace {

constexpr double kTwoPi = 2.0 * M_PI;
// Lat-long files must be roughly 2:1; a cube strip (1:6) or a photo passed by
// mistake is refused instead of being wrapped onto the sphere.
constexpr double kMinLatLongAspect = 1.5;
constexpr double kMaxLatLongAspect = 2.5;
// The sun's filter (SunWeight): sigma per footprint width.
constexpr double kSunSigmaPerFootprint = 0.6;

// The band of latitudes [bottom, top] a lat-long row stands for: half a
// spacing either side, clipped at the poles (edge-sampled rows).
struct Band {
  double bottom, top;
};
Band RowBand(int row, int height) {
  const double spacing = M_PI / (height - 1);
  const double lat = M_PI_2 - row * spacing;
  return {std::max(-M_PI_2, lat - 0.5 * spacing), std::min(M_PI_2, lat + 0.5 * spacing)};
}

// Solid angle per radian of longitude shared by two bands.
double BandOverlap(const Band& a, const Band& b) {
  const double bottom = std::max(a.bottom, b.bottom), top = std::min(a.top, b.top);
  return top > bottom ? std::sin(top) - std::sin(bottom) : 0.0;
}

// RGB copy of an image (grey for 1 or 2 channels), times `scale`.
Image ToRgb(const Image& in, double scale) {
  Image out(in.width, in.height, 3);
  const float s = static_cast<float>(scale);
  for (int y = 0; y < in.height; ++y) {
    for (int x = 0; x < in.width; ++x) {
      for (int c = 0; c < 3; ++c) {
        const float v = in.at(x, y, in.channels >= 3 ? c : 0);
        // Radiance is not negative; lossy HDR encoders leave tiny negatives.
        out.at(x, y, c) = std::max(v, 0.0f) * s;
      }
    }
  }
  return out;
}

// The next mip level: about half the size, edge-sampled like the first.
// Each target texel is the solid-angle weighted mean of the source texels
// under its cell (cells: half a spacing either side of the texel, longitude
// wrapping, latitude clipped at the poles). The cells of either level tile
// the sphere, so the mean radiance over the sphere is kept exactly.
Image Downsample(const Image& src) {
  const int ws = src.width, hs = src.height;
  const int wt = std::max(2, (ws - 1) / 2 + 1);
  const int ht = std::max(2, (hs - 1) / 2 + 1);
  const double sx = static_cast<double>(ws - 1) / (wt - 1);  // source columns per target
  const int period = ws - 1;  // columns 0 and W - 1 are the same meridian
  Image dst(wt, ht, 3);
  for (int j = 0; j < ht; ++j) {
    const Band target = RowBand(j, ht);
    std::vector<std::pair<int, double>> rows;
    for (int y = 0; y < hs; ++y) {
      const double w = BandOverlap(target, RowBand(y, hs));
      if (w > 0.0) rows.emplace_back(y, w);
    }
    for (int i = 0; i < wt - 1; ++i) {
      const double lo = i * sx - 0.5 * sx, hi = i * sx + 0.5 * sx;
      double sum[3] = {0.0, 0.0, 0.0};
      double wsum = 0.0;
      for (int x = static_cast<int>(std::floor(lo + 0.5));
           x <= static_cast<int>(std::ceil(hi - 0.5)); ++x) {
        const double wx = std::min(hi, x + 0.5) - std::max(lo, x - 0.5);
        if (wx <= 0.0) continue;
        const int xw = ((x % period) + period) % period;
        for (const auto& [y, wy] : rows) {
          const double w = wx * wy;
          for (int c = 0; c < 3; ++c) sum[c] += w * src.at(xw, y, c);
          wsum += w;
        }
      }
      for (int c = 0; c < 3; ++c) dst.at(i, j, c) = static_cast<float>(sum[c] / wsum);
    }
    for (int c = 0; c < 3; ++c) dst.at(wt - 1, j, c) = dst.at(0, j, c);
  }
  return dst;
}

std::vector<Image> BuildPyramid(Image level0) {
  std::vector<Image> levels;
  levels.push_back(std::move(level0));
  while (levels.back().height > 2) {
    levels.push_back(Downsample(levels.back()));
  }
  return levels;
}

// Integral of the checker square wave s(u) = +1 on [2k, 2k+1), -1 on
// [2k+1, 2k+2): a triangle wave of period 2.
double SquareWaveIntegral(double u) {
  const double f = u - 2.0 * std::floor(0.5 * u);
  return f < 1.0 ? f : 2.0 - f;
}

// s(u) box-filtered over a width h (in cells).
double FilteredSquareWave(double u, double h) {
  if (h < 1e-9) return (static_cast<long long>(std::floor(u)) % 2 == 0) ? 1.0 : -1.0;
  return (SquareWaveIntegral(u + 0.5 * h) - SquareWaveIntegral(u - 0.5 * h)) / h;
}

// Integral of the line pulse train q(u) = 1 within w/2 of an integer.
double LineIntegral(double u, double w) {
  const double g = u + 0.5 * w;
  const double k = std::floor(g);
  return k * w + std::min(g - k, w);
}

double FilteredLines(double u, double w, double h) {
  if (w <= 0.0) return 0.0;
  if (h < 1e-9) {
    const double g = u + 0.5 * w;
    return (g - std::floor(g)) < w ? 1.0 : 0.0;
  }
  return (LineIntegral(u + 0.5 * h, w) - LineIntegral(u - 0.5 * h, w)) / h;
}

// Fraction of a footprint's filter that falls on the sun's disc (radius
// sun_rad) seen at `angle_rad` from the sun's centre. The filter is a
// normalised Gaussian in the tangent plane with sigma = kSunSigmaPerFootprint
// * footprint: wide enough that the filters of samples spaced by their
// footprint sum to 1 within 0.3 % (so the sun's energy is kept whatever the
// sampling), narrow enough to keep the sun small. The disc convolved with it
// is approximated by closed forms that both integrate to exactly the disc's
// area: for sigma >= r / 2 a Gaussian of variance sigma^2 + r^2 / 4 (the
// disc's own variance per axis), below that a straight edge blurred by the
// Gaussian at the radius sqrt(r^2 - sigma^2).
double SunWeight(double angle_rad, double sun_rad, double footprint_rad) {
  if (footprint_rad <= 0.0) return angle_rad < sun_rad ? 1.0 : 0.0;
  const double sigma = kSunSigmaPerFootprint * footprint_rad;
  if (angle_rad > sun_rad + 6.0 * sigma) return 0.0;
  if (sigma >= 0.5 * sun_rad) {
    const double var = sigma * sigma + 0.25 * sun_rad * sun_rad;
    return sun_rad * sun_rad / (2.0 * var) * std::exp(-angle_rad * angle_rad / (2.0 * var));
  }
  const double edge = std::sqrt((sun_rad - sigma) * (sun_rad + sigma));
  return 0.5 * std::erfc((angle_rad - edge) / (sigma * M_SQRT2));
}

Eigen::Vector3f ToFloat(const Eigen::Vector3d& v) { return v.cast<float>(); }

}  // namespace

Eigen::Vector2d LatLongPixelFromDir(const Eigen::Vector3d& dir, int width_px, int height_px) {
  const double lon = std::atan2(dir.x(), dir.z());
  const double lat = std::atan2(dir.y(), std::hypot(dir.x(), dir.z()));
  return Eigen::Vector2d((width_px - 1) * (0.5 - lon / kTwoPi),
                         (height_px - 1) * (0.5 - lat / M_PI));
}

Eigen::Vector3d DirFromLatLongPixel(const Eigen::Vector2d& pixel, int width_px, int height_px) {
  const double lon = -kTwoPi * (pixel.x() / (width_px - 1) - 0.5);
  const double lat = -M_PI * (pixel.y() / (height_px - 1) - 0.5);
  return Eigen::Vector3d(std::sin(lon) * std::cos(lat), std::sin(lat),
                         std::cos(lon) * std::cos(lat));
}

Environment Environment::Create(const EnvSpec& spec) {
  Environment env;
  env.spec_ = spec;
  if (spec.source == EnvSource::kSky) env.sun_dir_ = spec.sky.sun_dir_in_env.normalized();
  if (spec.source != EnvSource::kFile) return env;
  LoadedImage loaded;
  try {
    loaded = ReadImage(spec.file);
  } catch (const InputError& e) {
    throw InputError(std::string("env.file: ") + e.what());
  }
  const Image& img = loaded.image;
  const double aspect = static_cast<double>(img.width) / img.height;
  if (img.width < 3 || img.height < 2 || aspect < kMinLatLongAspect || aspect > kMaxLatLongAspect) {
    throw InputError("env.file: " + spec.file + ": is " + std::to_string(img.width) + " x " +
                     std::to_string(img.height) +
                     ", not a lat-long environment (expected about 2:1)");
  }
  size_t bad = 0;
  for (float v : img.pixels) bad += !std::isfinite(v);
  if (bad > 0) {
    throw InputError("env.file: " + spec.file + ": has " + std::to_string(bad) +
                     " non-finite (NaN or infinite) values");
  }
  Environment out = FromLatLongImage(img, spec.scale);
  out.spec_ = spec;
  return out;
}

Environment Environment::FromLatLongImage(const Image& image, double scale) {
  MB_CHECK_GE(image.width, 3);
  MB_CHECK_GE(image.height, 2);
  Environment env;
  env.spec_.source = EnvSource::kFile;
  env.spec_.scale = scale;
  env.levels_ = std::make_shared<const std::vector<Image>>(BuildPyramid(ToRgb(image, scale)));
  return env;
}

bool Environment::linear_in_direction() const {
  return spec_.source == EnvSource::kConstant || spec_.source == EnvSource::kDirection;
}

Eigen::Vector3f Environment::Lookup(const Eigen::Vector3d& dir, double footprint_rad) const {
  switch (spec_.source) {
    case EnvSource::kFile:
      return LookupFile(dir, footprint_rad);
    case EnvSource::kConstant:
      return ToFloat(spec_.constant_rgb * spec_.scale);
    case EnvSource::kDirection:
      return ToFloat(0.5 * (dir.normalized() + Eigen::Vector3d::Ones()) * spec_.scale);
    case EnvSource::kChecker:
      return LookupChecker(dir, footprint_rad);
    case EnvSource::kSky:
      return LookupSky(dir, footprint_rad);
  }
  return Eigen::Vector3f::Zero();
}

Eigen::Vector3d Environment::LookupFootprint(const Eigen::Vector3d& dir, Eigen::Vector3d dx,
                                             Eigen::Vector3d dy) const {
  if (linear_in_direction()) return Lookup(dir, 0.0).cast<double>();
  // Tangent-plane parts: symmetric taps then average to a vector along dir.
  dx -= dx.dot(dir) * dir;
  dy -= dy.dot(dir) * dir;
  const double lx = dx.norm(), ly = dy.norm();
  const Eigen::Vector3d& major_vec = lx >= ly ? dx : dy;
  const double major = std::max(lx, ly);
  const double minor = std::min(lx, ly);
  if (!(major > 0.0)) return Lookup(dir, 0.0).cast<double>();
  // Rounded, so that a nearly isotropic footprint takes a single tap.
  const int taps = minor > 0.0
                       ? std::clamp(static_cast<int>(std::lround(major / minor)), 1, kMaxAnisotropy)
                       : kMaxAnisotropy;
  if (taps <= 1) return Lookup(dir, major).cast<double>();
  const double width = std::max(minor, major / taps);
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (int k = 0; k < taps; ++k) {
    const double offset = (k + 0.5) / taps - 0.5;
    sum += Lookup((dir + offset * major_vec).normalized(), width).cast<double>();
  }
  return sum / taps;
}

Eigen::Vector3f Environment::LookupLevel(int level, double lon, double lat, double cos_lat,
                                         double footprint_rad) const {
  const Image& img = (*levels_)[level];
  const int w = img.width, h = img.height;
  const double lon_spacing = kTwoPi / (w - 1);
  // Longitude extent of the footprint: wider towards the poles.
  const double lon_extent = std::min(footprint_rad / std::max(cos_lat, 1e-9), kTwoPi);
  const int taps =
      std::clamp(static_cast<int>(std::ceil(lon_extent / lon_spacing)), 1, kMaxLongitudeTaps);
  const double py = std::clamp((h - 1) * (0.5 - lat / M_PI), 0.0, h - 1.0);
  const int y0 = std::min(static_cast<int>(py), h - 2);
  const double fy = py - y0;
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (int t = 0; t < taps; ++t) {
    const double lon_t = taps == 1 ? lon : lon + ((t + 0.5) / taps - 0.5) * lon_extent;
    double px = (w - 1) * (0.5 - lon_t / kTwoPi);
    px -= (w - 1) * std::floor(px / (w - 1));  // wrap into [0, w - 1)
    const int x0 = std::clamp(static_cast<int>(px), 0, w - 2);
    const double fx = px - x0;
    for (int c = 0; c < 3; ++c) {
      const double top = (1.0 - fx) * img.at(x0, y0, c) + fx * img.at(x0 + 1, y0, c);
      const double bottom = (1.0 - fx) * img.at(x0, y0 + 1, c) + fx * img.at(x0 + 1, y0 + 1, c);
      sum[c] += (1.0 - fy) * top + fy * bottom;
    }
  }
  return ToFloat(sum / taps);
}

Eigen::Vector3f Environment::LookupFile(const Eigen::Vector3d& dir, double footprint_rad) const {
  const double lon = std::atan2(dir.x(), dir.z());
  const double horizontal = std::hypot(dir.x(), dir.z());
  const double lat = std::atan2(dir.y(), horizontal);
  const double cos_lat = horizontal / dir.norm();
  const int n = num_levels();
  const double spacing0 = M_PI / ((*levels_)[0].height - 1);
  // Level whose latitude spacing matches the footprint (levels halve it).
  const double level = footprint_rad > spacing0 ? std::log2(footprint_rad / spacing0) : 0.0;
  if (n == 1 || level <= 0.0) return LookupLevel(0, lon, lat, cos_lat, footprint_rad);
  if (level >= n - 1) return LookupLevel(n - 1, lon, lat, cos_lat, footprint_rad);
  const int l0 = static_cast<int>(level);
  const float f = static_cast<float>(level - l0);
  return (1.0f - f) * LookupLevel(l0, lon, lat, cos_lat, footprint_rad) +
         f * LookupLevel(l0 + 1, lon, lat, cos_lat, footprint_rad);
}

Eigen::Vector3f Environment::LookupChecker(const Eigen::Vector3d& dir, double footprint_rad) const {
  const CheckerParams& p = spec_.checker;
  const double lon_deg = std::atan2(dir.x(), dir.z()) / kDegToRad;
  const double horizontal = std::hypot(dir.x(), dir.z());
  const double lat = std::atan2(dir.y(), horizontal);
  const double cos_lat = horizontal / dir.norm();
  const double u = lon_deg / p.cell_deg;
  const double v = lat / kDegToRad / p.cell_deg;
  const double width_cells = footprint_rad / kDegToRad / p.cell_deg;
  // Beyond a few periods the filtered value is the mean; cap to stay finite.
  const double hu = std::min(width_cells / std::max(cos_lat, 1e-9), 720.0 / p.cell_deg);
  const double hv = width_cells;
  const double parity = FilteredSquareWave(u, hu) * FilteredSquareWave(v, hv);
  const Eigen::Vector3d base = 0.5 * (1.0 + parity) * p.rgb_a + 0.5 * (1.0 - parity) * p.rgb_b;
  const double line_w = p.line_deg / p.cell_deg;
  const double line =
      1.0 - (1.0 - FilteredLines(u, line_w, hu)) * (1.0 - FilteredLines(v, line_w, hv));
  return ToFloat(((1.0 - line) * base + line * p.line_rgb) * spec_.scale);
}

Eigen::Vector3f Environment::LookupSky(const Eigen::Vector3d& dir, double footprint_rad) const {
  const SkyParams& p = spec_.sky;
  const Eigen::Vector3d d = dir.normalized();
  Eigen::Vector3d sky;
  if (d.y() >= 0.0) {
    sky = p.horizon_rgb + (p.zenith_rgb - p.horizon_rgb) * d.y();
  } else {
    sky = p.ground_rgb + (p.horizon_rgb - p.ground_rgb) * std::pow(1.0 + d.y(), 8);
  }
  const double sun_radius = 0.5 * p.sun_diameter_deg * kDegToRad;
  const double angle = std::atan2(d.cross(sun_dir_).norm(), d.dot(sun_dir_));
  const double covered = SunWeight(angle, sun_radius, footprint_rad);
  return ToFloat(((1.0 - covered) * sky + covered * p.sun_rgb) * spec_.scale);
}

Image Environment::BakeLatLong(int width_px, int height_px) const {
  MB_CHECK_GE(width_px, 3);
  MB_CHECK_GE(height_px, 2);
  if (levels_ && (*levels_)[0].width == width_px && (*levels_)[0].height == height_px) {
    return (*levels_)[0];
  }
  Image out(width_px, height_px, 3);
  const double spacing = M_PI / (height_px - 1);
  for (int y = 0; y < height_px; ++y) {
    for (int x = 0; x < width_px; ++x) {
      const Eigen::Vector3f v =
          Lookup(DirFromLatLongPixel(Eigen::Vector2d(x, y), width_px, height_px), spacing);
      for (int c = 0; c < 3; ++c) out.at(x, y, c) = v[c];
    }
  }
  return out;
}

}  // namespace mb::synth
