#include "capture/internal/concentric.h"

#include <algorithm>
#include <cmath>

namespace mb::detect_internal {
namespace {

// |cos| of the angle between a pixel's gradient and the line to a centre
// above which it counts as radial for that centre (about 20 degrees).
constexpr double kRadialCos = 0.94;
// Centres are searched this many radii (of the largest searched) beyond the
// frame: a ball with its centre 0.6 radii outside still shows 30 % of its
// outline.
constexpr double kMaxCentreOutside = 0.6;
// Votes are splatted at steps of this many px along each gradient line.
constexpr double kVoteStepPx = 0.75;
// The accumulator is smoothed by a Gaussian of this sigma (px) before peaks
// are sought: the gradient directions' error spreads the votes of a circle
// of radius r over about r * 0.05 px.
constexpr double kAccumulatorSigma = 1.2;
// Peaks closer than this (px, and this fraction of the minimum radius) to a
// stronger one are the same centre.
constexpr double kPeakSeparation = 3.0;
// Radial zone: fraction of the gradient weight at a radius that is radial,
// above which the radius belongs to the concentric zone, and the fraction a
// random orientation gives (2 acos(kRadialCos) / pi).
constexpr double kZoneRadialFraction = 0.55;

struct Voter {
  float x, y, ux, uy, w;
};

std::vector<float> Smooth3(const std::vector<float>& v, int w, int h) {
  std::vector<float> s(v.size());
  for (int y = 0; y < h; ++y) {
    const int ym = std::max(y - 1, 0), yp = std::min(y + 1, h - 1);
    for (int x = 0; x < w; ++x) {
      const int xm = std::max(x - 1, 0), xp = std::min(x + 1, w - 1);
      auto at = [&](int xx, int yy) { return v[static_cast<size_t>(yy) * w + xx]; };
      s[static_cast<size_t>(y) * w + x] =
          (at(xm, ym) + 2 * at(x, ym) + at(xp, ym) + 2 * at(xm, y) + 4 * at(x, y) + 2 * at(xp, y) +
           at(xm, yp) + 2 * at(x, yp) + at(xp, yp)) /
          16.0f;
    }
  }
  return s;
}

// Pixels whose gradient (central differences of the 3x3-smoothed level) is
// at least min_gradient, each weighted by mag / (mag + median mag): strong
// edges count more, but a sun does not outvote everything else.
std::vector<Voter> Voters(const LumaPlane& plane, double min_gradient) {
  const int w = plane.w, h = plane.h;
  const std::vector<float> s = Smooth3(plane.values, w, h);
  std::vector<Voter> out;
  std::vector<float> mags;
  for (int y = 1; y < h - 1; ++y) {
    for (int x = 1; x < w - 1; ++x) {
      const size_t i = static_cast<size_t>(y) * w + x;
      const float gx = 0.5f * (s[i + 1] - s[i - 1]);
      const float gy = 0.5f * (s[i + w] - s[i - w]);
      const float m = std::sqrt(gx * gx + gy * gy);
      if (m < min_gradient) continue;
      out.push_back({static_cast<float>(x), static_cast<float>(y), gx / m, gy / m, m});
      mags.push_back(m);
    }
  }
  if (mags.empty()) return out;
  std::nth_element(mags.begin(), mags.begin() + mags.size() / 2, mags.end());
  const float ref = mags[mags.size() / 2];
  for (Voter& v : out) v.w = v.w / (v.w + ref);
  return out;
}

struct Accumulator {
  int w = 0, h = 0, margin = 0;
  std::vector<float> a;
  void Splat(double x, double y, float v) {
    const double gx = x + margin, gy = y + margin;
    const int x0 = static_cast<int>(std::floor(gx)), y0 = static_cast<int>(std::floor(gy));
    if (x0 < 0 || y0 < 0 || x0 + 1 >= w || y0 + 1 >= h) return;
    const float fx = static_cast<float>(gx - x0), fy = static_cast<float>(gy - y0);
    float* r0 = a.data() + static_cast<size_t>(y0) * w + x0;
    float* r1 = r0 + w;
    r0[0] += v * (1 - fx) * (1 - fy);
    r0[1] += v * fx * (1 - fy);
    r1[0] += v * (1 - fx) * fy;
    r1[1] += v * fx * fy;
  }
};

void GaussianBlur(std::vector<float>* a, int w, int h, double sigma) {
  const int rad = static_cast<int>(std::ceil(3 * sigma));
  std::vector<float> k(2 * rad + 1);
  float sum = 0;
  for (int i = -rad; i <= rad; ++i) sum += k[i + rad] = std::exp(-0.5f * i * i / (sigma * sigma));
  for (float& v : k) v /= sum;
  std::vector<float> t(a->size(), 0.0f);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      float acc = 0;
      for (int i = -rad; i <= rad; ++i) {
        const int xx = std::clamp(x + i, 0, w - 1);
        acc += k[i + rad] * (*a)[static_cast<size_t>(y) * w + xx];
      }
      t[static_cast<size_t>(y) * w + x] = acc;
    }
  }
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      float acc = 0;
      for (int i = -rad; i <= rad; ++i) {
        const int yy = std::clamp(y + i, 0, h - 1);
        acc += k[i + rad] * t[static_cast<size_t>(yy) * w + x];
      }
      (*a)[static_cast<size_t>(y) * w + x] = acc;
    }
  }
}

struct Peak {
  double x, y, value;
};

std::vector<Peak> FindPeaks(const Accumulator& acc, int max_peaks, double separation) {
  std::vector<Peak> peaks;
  for (int y = 2; y < acc.h - 2; ++y) {
    for (int x = 2; x < acc.w - 2; ++x) {
      const float v = acc.a[static_cast<size_t>(y) * acc.w + x];
      if (v <= 0.0f) continue;
      bool is_max = true;
      for (int dy = -2; dy <= 2 && is_max; ++dy) {
        for (int dx = -2; dx <= 2; ++dx) {
          if ((dx || dy) && acc.a[static_cast<size_t>(y + dy) * acc.w + x + dx] > v) {
            is_max = false;
            break;
          }
        }
      }
      if (is_max) peaks.push_back({x - acc.margin + 0.0, y - acc.margin + 0.0, v});
    }
  }
  std::sort(peaks.begin(), peaks.end(),
            [](const Peak& a, const Peak& b) { return a.value > b.value; });
  std::vector<Peak> kept;
  for (const Peak& p : peaks) {
    bool near = false;
    for (const Peak& k : kept) near = near || std::hypot(p.x - k.x, p.y - k.y) < separation;
    if (!near) kept.push_back(p);
    if (static_cast<int>(kept.size()) >= max_peaks) break;
  }
  return kept;
}

// Fraction of the circle (c, r) inside the level's frame.
double CircleInFrame(double cx, double cy, double r, int w, int h) {
  if (cx - r >= 0 && cy - r >= 0 && cx + r <= w - 1 && cy + r <= h - 1) return 1.0;
  constexpr int kN = 72;
  int in = 0;
  for (int i = 0; i < kN; ++i) {
    const double t = 2 * M_PI * (i + 0.5) / kN;
    const double x = cx + r * std::cos(t), y = cy + r * std::sin(t);
    in += x >= 0 && y >= 0 && x <= w - 1 && y <= h - 1;
  }
  return static_cast<double>(in) / kN;
}

// Radii for one centre: the circles best covered by radial gradients, and
// the outer end of the radial zone.
void RadiiForCentre(const std::vector<Voter>& voters, const Peak& c, const LumaPlane& plane,
                    const ConcentricSearch& s, std::vector<CircleCandidate>* out) {
  const int n_bins = static_cast<int>(std::ceil(1.25 * s.max_radius_px)) + 2;
  std::vector<double> radial(n_bins, 0.0), total(n_bins, 0.0);
  for (const Voter& v : voters) {
    const double dx = v.x - c.x, dy = v.y - c.y;
    const double rho = std::hypot(dx, dy);
    const int b = static_cast<int>(std::lround(rho));
    if (b < 1 || b >= n_bins) continue;
    total[b] += v.w;
    if (std::abs(v.ux * dx + v.uy * dy) >= kRadialCos * rho) radial[b] += v.w;
  }
  // Coverage: radial weight per px of in-frame circumference, over +-1 bin.
  std::vector<double> cover(n_bins, 0.0), zone(n_bins, 0.0);
  for (int b = 2; b + 1 < n_bins; ++b) {
    const double in_frame = CircleInFrame(c.x, c.y, b, plane.w, plane.h);
    if (in_frame < 0.15) continue;
    const double circ = 2 * M_PI * b * in_frame;
    cover[b] = (radial[b - 1] + radial[b] + radial[b + 1]) / (3.0 * circ);
    const double tot = total[b - 1] + total[b] + total[b + 1];
    zone[b] = tot > 0 ? (radial[b - 1] + radial[b] + radial[b + 1]) / tot : 0.0;
  }
  const int lo = std::max(2, static_cast<int>(std::floor(s.min_radius_px)));
  const int hi = std::min(n_bins - 2, static_cast<int>(std::ceil(s.max_radius_px)));
  std::vector<std::pair<double, int>> maxima;
  for (int b = lo; b <= hi; ++b) {
    if (cover[b] > 0 && cover[b] >= cover[b - 1] && cover[b] >= cover[b + 1]) {
      maxima.emplace_back(cover[b], b);
    }
  }
  std::sort(maxima.rbegin(), maxima.rend());
  std::vector<int> radii;
  for (const auto& [v, b] : maxima) {
    if (static_cast<int>(radii.size()) >= s.radii_per_centre) break;
    radii.push_back(b);
  }
  // The outer end of the radial zone: the largest radius in range whose
  // zone fraction is high, with the next few low.
  for (int b = hi; b >= lo; --b) {
    if (zone[b] >= kZoneRadialFraction && cover[b] > 0.0) {
      if (std::none_of(radii.begin(), radii.end(), [&](int r) { return std::abs(r - b) <= 1; })) {
        radii.push_back(b);
      }
      break;
    }
  }
  for (int b : radii) {
    CircleCandidate cc;
    cc.center_px = Eigen::Vector2d(c.x, c.y);
    cc.radius_px = b;
    cc.in_frame = CircleInFrame(c.x, c.y, b, plane.w, plane.h);
    cc.coverage = std::min(1.0, cover[b]);
    cc.score = c.value * (0.5 + cc.coverage);
    out->push_back(cc);
  }
}

}  // namespace

std::vector<CircleCandidate> FindConcentricCandidates(const LumaPlane& plane,
                                                      const ConcentricSearch& s) {
  std::vector<CircleCandidate> out;
  if (plane.w < 8 || plane.h < 8 || s.max_radius_px <= s.min_radius_px) return out;
  const std::vector<Voter> voters = Voters(plane, s.min_gradient);
  if (voters.empty()) return out;
  Accumulator acc;
  acc.margin = static_cast<int>(std::ceil(kMaxCentreOutside * s.max_radius_px)) + 2;
  acc.w = plane.w + 2 * acc.margin;
  acc.h = plane.h + 2 * acc.margin;
  acc.a.assign(static_cast<size_t>(acc.w) * acc.h, 0.0f);
  for (const Voter& v : voters) {
    for (double d = s.min_radius_px; d <= s.max_radius_px; d += kVoteStepPx) {
      // A full circle of any radius adds about its thickness (px) at its centre.
      const float wv = static_cast<float>(v.w * kVoteStepPx / (2 * M_PI * d));
      acc.Splat(v.x + d * v.ux, v.y + d * v.uy, wv);
      acc.Splat(v.x - d * v.ux, v.y - d * v.uy, wv);
    }
  }
  GaussianBlur(&acc.a, acc.w, acc.h, kAccumulatorSigma);
  const std::vector<Peak> peaks =
      FindPeaks(acc, s.max_centres, std::max(kPeakSeparation, 0.5 * s.min_radius_px));
  for (const Peak& p : peaks) RadiiForCentre(voters, p, plane, s, &out);
  std::stable_sort(out.begin(), out.end(), [](const CircleCandidate& a, const CircleCandidate& b) {
    return a.score > b.score;
  });
  return out;
}

}  // namespace mb::detect_internal
