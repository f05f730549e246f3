#include "capture/internal/verify.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "capture/detect_ellipse_fit.h"

namespace mb::detect_internal {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
// Normals about this far apart along the outline (level px).
constexpr double kArcStepPx = 1.0;
constexpr int kMinNormals = 64;
constexpr int kMaxNormals = 2048;
// The pixels that straddle the outline (and its blur on the level) belong
// to neither side: bands start this far from it (level px).
constexpr int kBandGapPx = 2;
// Bands just inside and outside the outline, as fractions of the radius.
constexpr double kNearBand = 0.1;
constexpr double kFarBand = 0.25;
// A floor of gradient energy (encoded units per px, squared): below it
// a band counts as flat.
constexpr double kFlatGradient = 0.003;

struct Energy {
  double radial = 0.0;
  double tangential = 0.0;
  int n = 0;
};

// Mean squared radial and tangential differences over the offsets [t0, t1],
// less what the noise contributes.
Energy BandEnergy(const PolarSamples& p, int t0, int t1) {
  Energy e;
  double sr = 0.0, st = 0.0;
  const int k0 = std::max(0, p.column(t0)), k1 = std::min(p.num_offsets - 2, p.column(t1));
  for (int j = 0; j < p.num_normals; ++j) {
    const int jn = (j + 1) % p.num_normals;
    for (int k = k0; k <= k1; ++k) {
      const float v = p.at(j, k), vr = p.at(j, k + 1), vt = p.at(jn, k);
      if (!std::isfinite(v) || !std::isfinite(vr) || !std::isfinite(vt)) continue;
      const double t = p.first_offset + k;
      const double spacing = p.arc_step_px * std::max(0.2, 1.0 + t / p.radius_px);
      const double dr = vr - v, dt = (vt - v) / spacing;
      sr += dr * dr;
      st += dt * dt;
      ++e.n;
    }
  }
  if (e.n == 0) return e;
  const double n2 = 2.0 * p.noise * p.noise;
  e.radial = std::max(0.0, sr / e.n - n2);
  e.tangential = std::max(0.0, st / e.n - n2);
  return e;
}

// Per normal, the mean of the finite samples over [t0, t1] (NaN if none).
std::vector<double> BandMean(const PolarSamples& p, int t0, int t1) {
  std::vector<double> m(p.num_normals, std::numeric_limits<double>::quiet_NaN());
  const int k0 = std::max(0, p.column(t0)), k1 = std::min(p.num_offsets - 1, p.column(t1));
  for (int j = 0; j < p.num_normals; ++j) {
    double s = 0.0;
    int n = 0;
    for (int k = k0; k <= k1; ++k) {
      const float v = p.at(j, k);
      if (std::isfinite(v)) {
        s += v;
        ++n;
      }
    }
    if (n > 0) m[j] = s / n;
  }
  return m;
}

// x less its circular moving average over `window` normals (finite samples only).
std::vector<double> HighPass(const std::vector<double>& x, int window) {
  const int n = static_cast<int>(x.size());
  std::vector<double> out(n, std::numeric_limits<double>::quiet_NaN());
  const int h = window / 2;
  for (int j = 0; j < n; ++j) {
    if (!std::isfinite(x[j])) continue;
    double s = 0.0;
    int c = 0;
    for (int d = -h; d <= h; ++d) {
      const double v = x[((j + d) % n + n) % n];
      if (std::isfinite(v)) {
        s += v;
        ++c;
      }
    }
    out[j] = x[j] - s / c;
  }
  return out;
}

double Correlation(const std::vector<double>& a, const std::vector<double>& b) {
  double sa = 0, sb = 0, saa = 0, sbb = 0, sab = 0;
  int n = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    if (!std::isfinite(a[i]) || !std::isfinite(b[i])) continue;
    sa += a[i];
    sb += b[i];
    saa += a[i] * a[i];
    sbb += b[i] * b[i];
    sab += a[i] * b[i];
    ++n;
  }
  if (n < 8) return 0.0;
  const double va = saa - sa * sa / n, vb = sbb - sb * sb / n, cov = sab - sa * sb / n;
  if (va <= 0.0 || vb <= 0.0) return 0.0;
  return cov / std::sqrt(va * vb);
}

double LogRatio(double a, double b, double floor) { return std::log((a + floor) / (b + floor)); }

}  // namespace

PolarSamples SamplePolar(const LumaPlane& plane, double noise, const Ellipse& e, double inner_frac,
                         double outer_frac) {
  PolarSamples p;
  p.radius_px = e.EquivalentRadius();
  const double perimeter = EllipsePerimeter(e);
  p.num_normals =
      std::clamp(static_cast<int>(std::lround(perimeter / kArcStepPx)), kMinNormals, kMaxNormals);
  p.arc_step_px = perimeter / p.num_normals;
  const int k_in = std::max(3, static_cast<int>(std::ceil(inner_frac * p.radius_px)));
  const int k_out = std::max(3, static_cast<int>(std::ceil(outer_frac * p.radius_px)));
  p.first_offset = -k_in;
  p.num_offsets = k_in + k_out + 1;
  p.noise = noise;
  p.values.assign(static_cast<size_t>(p.num_normals) * p.num_offsets, kNaN);
  const std::vector<double> ts = EllipseEvenArcParameters(e, p.num_normals);
  for (int j = 0; j < p.num_normals; ++j) {
    Eigen::Vector2d pt, nrm;
    EllipsePointAndNormal(e, ts[j], &pt, &nrm);
    for (int k = 0; k < p.num_offsets; ++k) {
      const Eigen::Vector2d q = pt + static_cast<double>(p.first_offset + k) * nrm;
      if (plane.Inside(q.x(), q.y())) {
        p.values[static_cast<size_t>(j) * p.num_offsets + k] =
            static_cast<float>(plane.Sample(q.x(), q.y()));
      }
    }
  }
  return p;
}

OutlineEvidence MeasureOutline(const Pyramid& pyr, const Ellipse& photo_ellipse) {
  OutlineEvidence ev;
  int li = 0;
  const LumaPlane& plane =
      LevelForRadius(pyr, photo_ellipse.EquivalentRadius(), kVerifyLevelRadius, &li);
  const Ellipse e = ToLevel(photo_ellipse, &plane);
  const PolarSamples p = SamplePolar(plane, pyr.noise[li], e, kFarBand, kFarBand);
  ev.num_normals = p.num_normals;
  const double r = p.radius_px;
  int in_frame = 0;
  for (int j = 0; j < p.num_normals; ++j) in_frame += std::isfinite(p.at(j, p.column(0)));
  ev.in_frame = static_cast<double>(in_frame) / p.num_normals;

  const int near = std::max(kBandGapPx + 2, static_cast<int>(std::lround(kNearBand * r)));
  const int far = std::max(near + 2, static_cast<int>(std::lround(kFarBand * r)));
  const double floor = kFlatGradient * kFlatGradient;
  const Energy in = BandEnergy(p, -near, -kBandGapPx - 1);
  const Energy out = BandEnergy(p, kBandGapPx, near);
  ev.concentric_in = LogRatio(in.radial, in.tangential, floor);
  ev.concentric_out = LogRatio(out.radial, out.tangential, floor);
  const Energy deep = BandEnergy(p, -far, -near);
  const Energy away = BandEnergy(p, near, far);
  ev.detail_ratio = LogRatio(deep.radial + deep.tangential, away.radial + away.tangential, floor);

  const std::vector<double> m_in = BandMean(p, -near, -kBandGapPx);
  const std::vector<double> m_out = BandMean(p, kBandGapPx, far);
  const int window = std::max(8, p.num_normals / 8);
  ev.agreement = Correlation(HighPass(m_in, window), HighPass(m_out, window));

  std::vector<double> steps;
  for (int j = 0; j < p.num_normals; ++j) {
    const float a = p.at(j, p.column(kBandGapPx)), b = p.at(j, p.column(-kBandGapPx));
    if (std::isfinite(a) && std::isfinite(b)) steps.push_back(std::abs(a - b));
  }
  if (!steps.empty()) {
    std::nth_element(steps.begin(), steps.begin() + steps.size() / 2, steps.end());
    const double typical = std::sqrt(0.5 * (out.radial + out.tangential) + floor);
    ev.step = steps[steps.size() / 2] / (2.0 * kBandGapPx * typical);
  }
  return ev;
}

}  // namespace mb::detect_internal
