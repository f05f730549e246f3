#include "capture/internal/verify.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "core/image.h"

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
// Sectors of the outline compared for the rim agreement.
constexpr int kRimSectors = 24;
// A radial edge steps by at least this (encoded units between neighbouring
// samples) and this many times the level's noise.
constexpr double kMinEdgeStep = 0.01;
constexpr double kEdgeNoiseFactor = 5.0;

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

// The tangential energy of BandEnergy over [t0, t1] per sector of the
// outline (sectors with no finite samples left out), ascending.
std::vector<double> SectorTangentialEnergy(const PolarSamples& p, int sectors, int t0, int t1) {
  std::vector<double> sum(sectors, 0.0);
  std::vector<int> n(sectors, 0);
  const int k0 = std::max(0, p.column(t0)), k1 = std::min(p.num_offsets - 2, p.column(t1));
  for (int j = 0; j < p.num_normals; ++j) {
    const int s = j * sectors / p.num_normals;
    const int jn = (j + 1) % p.num_normals;
    for (int k = k0; k <= k1; ++k) {
      const float v = p.at(j, k), vt = p.at(jn, k);
      if (!std::isfinite(v) || !std::isfinite(vt)) continue;
      const double t = p.first_offset + k;
      const double dt = (vt - v) / (p.arc_step_px * std::max(0.2, 1.0 + t / p.radius_px));
      sum[s] += dt * dt;
      ++n[s];
    }
  }
  std::vector<double> e;
  for (int s = 0; s < sectors; ++s) {
    if (n[s] > 0) e.push_back(std::max(0.0, sum[s] / n[s] - 2.0 * p.noise * p.noise));
  }
  std::sort(e.begin(), e.end());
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

// Per offset column, the fraction of the normals (with samples there) that
// have a radial edge at it: |difference| a local maximum along the normal
// and at least min_step. Column k is the edge between samples k and k+1
// (offset first_offset + k + 0.5).
std::vector<double> EdgePresence(const PolarSamples& p, double min_step) {
  std::vector<double> frac(p.num_offsets, 0.0);
  std::vector<int> count(p.num_offsets, 0);
  for (int j = 0; j < p.num_normals; ++j) {
    for (int k = 1; k + 2 < p.num_offsets; ++k) {
      const float a = p.at(j, k - 1), b = p.at(j, k), c = p.at(j, k + 1), d = p.at(j, k + 2);
      if (!std::isfinite(a) || !std::isfinite(b) || !std::isfinite(c) || !std::isfinite(d)) {
        continue;
      }
      ++count[k];
      const double here = std::abs(c - b);
      if (here >= min_step && here >= std::abs(b - a) && here >= std::abs(d - c)) frac[k] += 1.0;
    }
  }
  for (int k = 0; k < p.num_offsets; ++k) frac[k] = count[k] > 0 ? frac[k] / count[k] : 0.0;
  return frac;
}

// The largest sum of presence over 3 neighbouring columns with centres in
// [t0, t1] (offsets), at most 1.
double MaxPresence(const std::vector<double>& presence, const PolarSamples& p, double t0,
                   double t1) {
  double best = 0.0;
  for (int k = 1; k + 1 < static_cast<int>(presence.size()); ++k) {
    const double t = p.first_offset + k + 0.5;
    if (t < t0 || t > t1) continue;
    best = std::max(best, std::min(1.0, presence[k - 1] + presence[k] + presence[k + 1]));
  }
  return best;
}

// Per sector, the mean of the finite samples over offsets [t0, t1] (NaN if
// fewer than a quarter of the sector's samples there are finite).
std::vector<double> SectorMeans(const PolarSamples& p, int sectors, int t0, int t1,
                                const std::vector<float>* decode) {
  std::vector<double> sum(sectors, 0.0);
  std::vector<int> n(sectors, 0), total(sectors, 0);
  const int k0 = std::max(0, p.column(t0)), k1 = std::min(p.num_offsets - 1, p.column(t1));
  for (int j = 0; j < p.num_normals; ++j) {
    const int s = j * sectors / p.num_normals;
    for (int k = k0; k <= k1; ++k) {
      ++total[s];
      const float v = p.at(j, k);
      if (!std::isfinite(v)) continue;
      sum[s] += decode ? (*decode)[std::clamp(static_cast<int>(v * 4095.0f + 0.5f), 0, 4095)] : v;
      ++n[s];
    }
  }
  std::vector<double> m(sectors, std::numeric_limits<double>::quiet_NaN());
  for (int s = 0; s < sectors; ++s) {
    if (n[s] > 0 && 4 * n[s] >= total[s]) m[s] = sum[s] / n[s];
  }
  return m;
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

const std::vector<float>& DecodeTable() {
  static const std::vector<float> decode = [] {
    std::vector<float> t(4096);
    for (int i = 0; i < 4096; ++i) t[i] = SrgbToLinear(i / 4095.0f);
    return t;
  }();
  return decode;
}

// OutlineEvidence::surround_spread over the offsets [t0, t1].
double SectorSpread(const PolarSamples& p, int t0, int t1) {
  constexpr double kTiny = 1e-4;  // linear luminance floor (white = 1)
  std::vector<double> logs;
  for (double m : SectorMeans(p, kRimSectors, t0, t1, &DecodeTable())) {
    if (std::isfinite(m)) logs.push_back(std::log(m + kTiny));
  }
  if (logs.size() < kRimSectors / 4) return 0.0;
  const double mid = Median(logs);
  for (double& v : logs) v = std::abs(v - mid);
  return Median(logs);
}

// Rim agreement (OutlineEvidence::rim_mismatch, rim_spread, rim_gain).
void RimAgreement(const PolarSamples& p, OutlineEvidence* ev) {
  const std::vector<float>& decode = DecodeTable();
  constexpr double kTiny = 1e-4;  // linear luminance floor (white = 1)
  const double r = p.radius_px;
  const std::vector<double> in = SectorMeans(p, kRimSectors, -kBandGapPx, -1, &decode);
  ev->rim_mismatch = 9.0;
  for (const auto& [f0, f1] : {std::pair{0.0, 0.12}, {0.12, 0.3}}) {
    const int t0 = std::max(kBandGapPx, static_cast<int>(std::lround(f0 * r)));
    const int t1 = std::max(t0 + 2, static_cast<int>(std::lround(f1 * r)));
    const std::vector<double> out = SectorMeans(p, kRimSectors, t0, t1, &decode);
    std::vector<double> ratios, louts;
    for (int s = 0; s < kRimSectors; ++s) {
      if (!std::isfinite(in[s]) || !std::isfinite(out[s])) continue;
      ratios.push_back(std::log((in[s] + kTiny) / (out[s] + kTiny)));
      louts.push_back(std::log(out[s] + kTiny));
    }
    if (ratios.size() < kRimSectors / 4) continue;
    const double gain = Median(ratios);
    std::vector<double> misfit, dev;
    const double mid = Median(louts);
    for (size_t i = 0; i < ratios.size(); ++i) {
      misfit.push_back(std::abs(ratios[i] - gain));
      dev.push_back(std::abs(louts[i] - mid));
    }
    const double mm = Median(misfit);
    if (mm < ev->rim_mismatch) {
      ev->rim_mismatch = mm;
      ev->rim_spread = Median(dev);
      ev->rim_gain = gain;
    }
  }
}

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
  const PolarSamples p = SamplePolar(plane, pyr.noise[li], e, kVerifyReach, kVerifyReach);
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
  ev.texture_change = LogRatio(in.tangential, out.tangential, floor);
  const Energy deep = BandEnergy(p, -far, -near);
  const Energy away = BandEnergy(p, near, far);
  ev.detail_ratio = LogRatio(deep.radial + deep.tangential, away.radial + away.tangential, floor);
  const std::vector<double> around = SectorTangentialEnergy(p, kRimSectors, kBandGapPx, far);
  if (!around.empty()) {
    ev.surround_texture = std::log1p(around[around.size() * 3 / 4] / floor);
  }
  ev.surround_spread = SectorSpread(p, kBandGapPx, far);

  const std::vector<double> m_in = BandMean(p, -near, -kBandGapPx);
  const std::vector<double> m_out = BandMean(p, kBandGapPx, far);
  const int window = std::max(8, p.num_normals / 8);
  ev.agreement = Correlation(HighPass(m_in, window), HighPass(m_out, window));

  RimAgreement(p, &ev);
  const std::vector<double> presence =
      EdgePresence(p, std::max(kMinEdgeStep, kEdgeNoiseFactor * pyr.noise[li]));
  ev.support = MaxPresence(presence, p, -1.0, 1.0);
  ev.outer_support = MaxPresence(presence, p, 3.0, kVerifyReach * r);
  ev.inner_support = MaxPresence(presence, p, -kVerifyReach * r, -3.0);
  {
    std::vector<double> sorted(presence.begin() + 1, presence.end() - 2);
    std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
    ev.chance_support = std::min(1.0, 3.0 * sorted[sorted.size() / 2]);
  }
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

namespace mb::detect_internal {
namespace {

// Samples of the colour evidence: about this many inside, and outside.
constexpr int kColourSamples = 900;
constexpr double kRingInner = 1.1;
constexpr double kRingOuter = 1.6;

struct ColourStats {
  double saturation = 0.0;
  double range = 0.0;
  double chroma_spread = 0.0;
};

ColourStats Stats(const Image& photo, const Ellipse& e, double s0, double s1) {
  const double a = e.semi_major_px, b = e.semi_minor_px;
  const double th = e.angle_deg * M_PI / 180.0, ct = std::cos(th), st = std::sin(th);
  const int n = static_cast<int>(std::sqrt(static_cast<double>(kColourSamples)));
  std::vector<double> lum;
  double sat = 0.0, cr = 0.0, cg = 0.0, crr = 0.0, cgg = 0.0;
  int count = 0, chroma_count = 0;
  // A polar grid in the ellipse's frame, even in area between s0 and s1.
  for (int i = 0; i < n; ++i) {
    const double u = std::sqrt(s0 * s0 + (s1 * s1 - s0 * s0) * (i + 0.5) / n);
    for (int j = 0; j < n; ++j) {
      const double t = 2.0 * M_PI * (j + 0.5 * (i % 2)) / n;
      const double lx = u * a * std::cos(t), ly = u * b * std::sin(t);
      const int x = static_cast<int>(std::lround(e.center_px.x() + lx * ct - ly * st));
      const int y = static_cast<int>(std::lround(e.center_px.y() + lx * st + ly * ct));
      if (x < 0 || y < 0 || x >= photo.width || y >= photo.height) continue;
      const float* p = photo.pixels.data() + photo.index(x, y);
      const double r = p[0], g = photo.channels >= 3 ? p[1] : p[0],
                   bl = photo.channels >= 3 ? p[2] : p[0];
      const double mx = std::max({r, g, bl}), mn = std::min({r, g, bl});
      sat += mx > 1e-6 ? (mx - mn) / mx : 0.0;
      const double sum = r + g + bl;
      if (sum > 1e-4) {
        const double u = r / sum, v = g / sum;
        cr += u;
        cg += v;
        crr += u * u;
        cgg += v * v;
        ++chroma_count;
      }
      lum.push_back(0.2126 * r + 0.7152 * g + 0.0722 * bl);
      ++count;
    }
  }
  ColourStats out;
  if (count < 16) return out;
  out.saturation = sat / count;
  if (chroma_count > 8) {
    const double mr = cr / chroma_count, mg = cg / chroma_count;
    out.chroma_spread =
        std::sqrt(std::max(0.0, crr / chroma_count - mr * mr + cgg / chroma_count - mg * mg));
  }
  std::sort(lum.begin(), lum.end());
  const double lo = lum[lum.size() * 5 / 100], hi = lum[lum.size() * 95 / 100];
  const double floor = 1e-4 * std::max(hi, 1e-6);
  out.range = std::log10((hi + floor) / (lo + floor));
  return out;
}

}  // namespace

ColourEvidence MeasureColour(const Image& photo, const Ellipse& e) {
  ColourEvidence c;
  const ColourStats in = Stats(photo, e, 0.0, 0.9);
  const ColourStats out = Stats(photo, e, kRingInner, kRingOuter);
  c.saturation_in = in.saturation;
  c.saturation_out = out.saturation;
  c.range_in = in.range;
  c.range_out = out.range;
  c.chroma_spread_in = in.chroma_spread;
  c.chroma_spread_out = out.chroma_spread;
  return c;
}

}  // namespace mb::detect_internal
