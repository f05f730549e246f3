#include "capture/internal/emitter.h"

#include <algorithm>
#include <cmath>
#include <vector>

namespace mb::detect_internal {
namespace {

constexpr double kDiscFraction = 0.9;   // of the radius: the rim's blur stays out
constexpr double kRingInner = 1.2;      // radii: past the rim's blur and halo
constexpr double kRingOuter = 1.6;      // radii
constexpr size_t kMinRingPixels = 16;

// Linear luminance (Rec. 709) of pixel (x, y).
double Luminance(const Image& photo, int x, int y) {
  const float* p = &photo.pixels[(static_cast<size_t>(y) * photo.width + x) * photo.channels];
  auto lin = [&](int c) {
    const float v = p[std::min(c, photo.channels - 1)];
    return photo.encoding == Encoding::kSrgb ? SrgbToLinear(v) : v;
  };
  return 0.2126 * lin(0) + 0.7152 * lin(1) + 0.0722 * lin(2);
}

double Percentile(std::vector<double>* values, double q) {
  const size_t k = static_cast<size_t>(q * static_cast<double>(values->size() - 1));
  std::nth_element(values->begin(), values->begin() + static_cast<std::ptrdiff_t>(k),
                   values->end());
  return (*values)[k];
}

}  // namespace

double EmitterContrast(const Image& photo, const Ellipse& outline) {
  const double a = outline.semi_major_px, b = outline.semi_minor_px;
  if (!(a > 0 && b > 0)) return 0.0;
  const double angle = outline.angle_deg * M_PI / 180.0;
  const double c = std::cos(angle), s = std::sin(angle);
  const double reach = kRingOuter * a;
  const int x0 = std::max(0, static_cast<int>(std::floor(outline.center_px.x() - reach)));
  const int x1 = std::min(photo.width - 1, static_cast<int>(std::ceil(outline.center_px.x() + reach)));
  const int y0 = std::max(0, static_cast<int>(std::floor(outline.center_px.y() - reach)));
  const int y1 =
      std::min(photo.height - 1, static_cast<int>(std::ceil(outline.center_px.y() + reach)));
  std::vector<double> disc, ring;
  for (int y = y0; y <= y1; ++y) {
    for (int x = x0; x <= x1; ++x) {
      const double dx = x - outline.center_px.x(), dy = y - outline.center_px.y();
      const double u = (c * dx + s * dy) / a, v = (-s * dx + c * dy) / b;
      const double r = std::sqrt(u * u + v * v);  // 1 on the outline
      if (r <= kDiscFraction) {
        disc.push_back(Luminance(photo, x, y));
      } else if (r >= kRingInner && r <= kRingOuter) {
        ring.push_back(Luminance(photo, x, y));
      }
    }
  }
  if (disc.empty() || ring.size() < kMinRingPixels) return 0.0;
  const double ring_p90 = Percentile(&ring, 0.9);
  if (!(ring_p90 > 0)) return 0.0;
  return Percentile(&disc, 0.1) / ring_p90;
}

bool LooksLikeALight(const Image& photo, const Ellipse& outline) {
  return EmitterContrast(photo, outline) > kEmitterContrast;
}

}  // namespace mb::detect_internal
