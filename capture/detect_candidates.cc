#include "capture/detect_candidates.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include <random>

#include <Eigen/Cholesky>

#include "capture/detect_ellipse_fit.h"
#include "core/check.h"

namespace mb::detect_internal {
namespace {

// A thinned edge has about 2 sqrt(2) / pi pixels per unit length (one per row
// or per column crossed, whichever is more), averaged over directions.
constexpr double kEdgePixelsPerLength = 0.9;
// |cos| of the angle between an edge pixel's gradient and the line to a
// centre above which the pixel counts for that centre (about 25 degrees).
constexpr double kMinAlignment = 0.9;
// Distance of an edge pixel to a circle (px) below which it supports it.
constexpr double kSupportBand = 1.5;
// Radius offset (px) at which the coverage of texture around a centre is
// sampled, to be subtracted from the coverage of the peak radius.
constexpr int kBackgroundOffset = 4;
// Consensus circles with at least this fraction of the best one's support
// compete by size (the outermost is the ball).
constexpr double kOuterSupportRatio = 0.7;
// Centres are searched this many radii (of the largest radius searched)
// beyond the frame: a ball with its centre 0.6 radii outside still shows
// 30 % of its outline.
constexpr double kMaxCentreOutside = 0.6;

struct Scratch {
  std::vector<float> smooth, gx, gy, mag;
  std::vector<uint32_t> acc, rows, sum;
};

struct EdgePixel {
  float x, y;    // level px
  float ux, uy;  // unit gradient direction
  float mag;
};

double InFrameFraction(const Eigen::Vector2d& c, double r, int w, int h) {
  constexpr int kSamples = 90;
  static const std::vector<Eigen::Vector2d> kDirs = [] {
    std::vector<Eigen::Vector2d> d(kSamples);
    for (int i = 0; i < kSamples; ++i) {
      const double t = 2.0 * M_PI * (i + 0.5) / kSamples;
      d[i] = Eigen::Vector2d(std::cos(t), std::sin(t));
    }
    return d;
  }();
  // Whole circle inside: the common case, without the samples.
  if (c.x() - r >= 0.0 && c.y() - r >= 0.0 && c.x() + r <= w - 1 && c.y() + r <= h - 1) return 1.0;
  int in = 0;
  for (const Eigen::Vector2d& d : kDirs) {
    const double x = c.x() + r * d.x(), y = c.y() + r * d.y();
    in += x >= 0.0 && y >= 0.0 && x <= w - 1 && y <= h - 1;
  }
  return static_cast<double>(in) / kSamples;
}

// Kasa's algebraic circle fit, x^2 + y^2 + D x + E y + F = 0, to the edge
// pixels within `band` of the circle (c, r) whose gradients point at c.
bool RefineCircle(const std::vector<EdgePixel>& edges, const std::vector<int>& near, double band,
                  Eigen::Vector2d* c, double* r, int* count) {
  Eigen::Matrix3d ata = Eigen::Matrix3d::Zero();
  Eigen::Vector3d atb = Eigen::Vector3d::Zero();
  int n = 0;
  for (int idx : near) {
    const EdgePixel& e = edges[idx];
    const double dx = e.x - c->x(), dy = e.y - c->y();
    // Plain sqrt: std::hypot's overflow guard costs several times more and
    // level coordinates cannot overflow.
    const double d = std::sqrt(dx * dx + dy * dy);
    if (d < 1e-9 || std::abs(d - *r) > band) continue;
    if (std::abs(e.ux * dx + e.uy * dy) < kMinAlignment * d) continue;
    // Centred coordinates keep the normal equations well conditioned.
    const Eigen::Vector3d a(dx, dy, 1.0);
    const double b = -(dx * dx + dy * dy);
    ata += a * a.transpose();
    atb += a * b;
    ++n;
  }
  *count = n;
  if (n < 8) return false;
  const Eigen::Vector3d sol = ata.ldlt().solve(atb);
  if (!sol.allFinite()) return false;
  const Eigen::Vector2d shift(-0.5 * sol(0), -0.5 * sol(1));
  const double r2 = shift.squaredNorm() - sol(2);
  if (!(r2 > 0.0)) return false;
  *c += shift;
  *r = std::sqrt(r2);
  return true;
}

}  // namespace

std::vector<CircleCandidate> FindCircleCandidates(const std::vector<float>& values, int w, int h,
                                                  const CandidateSearch& search) {
  MB_CHECK_EQ(values.size(), static_cast<size_t>(w) * h);
  std::vector<CircleCandidate> out;
  if (w < 8 || h < 8 || search.max_radius_px < search.min_radius_px) return out;

  // Binomial 3x3 smoothing, then central differences of it (a Sobel filter
  // divided by 8: value units per px).
  // Scratch planes kept per thread between calls: fresh multi-megabyte
  // allocations cost page faults that outweigh the filtering itself.
  static thread_local Scratch scratch;
  std::vector<float>& s = scratch.smooth;
  s.resize(values.size());
  for (int y = 0; y < h; ++y) {
    const int ym = std::max(y - 1, 0), yp = std::min(y + 1, h - 1);
    for (int x = 0; x < w; ++x) {
      const int xm = std::max(x - 1, 0), xp = std::min(x + 1, w - 1);
      auto v = [&](int xx, int yy) { return values[static_cast<size_t>(yy) * w + xx]; };
      s[static_cast<size_t>(y) * w + x] =
          (v(xm, ym) + 2 * v(x, ym) + v(xp, ym) + 2 * v(xm, y) + 4 * v(x, y) + 2 * v(xp, y) +
           v(xm, yp) + 2 * v(x, yp) + v(xp, yp)) /
          16.0f;
    }
  }
  std::vector<float>& gx = scratch.gx;
  std::vector<float>& gy = scratch.gy;
  std::vector<float>& mag = scratch.mag;
  gx.assign(values.size(), 0.0f);
  gy.assign(values.size(), 0.0f);
  mag.assign(values.size(), 0.0f);
  for (int y = 1; y < h - 1; ++y) {
    for (int x = 1; x < w - 1; ++x) {
      const size_t i = static_cast<size_t>(y) * w + x;
      gx[i] = 0.5f * (s[i + 1] - s[i - 1]);
      gy[i] = 0.5f * (s[i + w] - s[i - w]);
      mag[i] = std::sqrt(gx[i] * gx[i] + gy[i] * gy[i]);
    }
  }
  // Thinned edges: gradient maxima along the (quantised) gradient direction.
  std::vector<EdgePixel> edges;
  for (int y = 2; y < h - 2; ++y) {
    for (int x = 2; x < w - 2; ++x) {
      const size_t i = static_cast<size_t>(y) * w + x;
      const float m = mag[i];
      if (!(m > search.min_gradient) || m <= 0.0f) continue;
      const float ax = std::abs(gx[i]), ay = std::abs(gy[i]);
      int dx, dy;
      if (ax > 2.414f * ay) {
        dx = 1, dy = 0;
      } else if (ay > 2.414f * ax) {
        dx = 0, dy = 1;
      } else {
        dx = 1, dy = (gx[i] * gy[i] > 0.0f) ? 1 : -1;
      }
      const float m1 = mag[i + dx + static_cast<ptrdiff_t>(dy) * w];
      const float m2 = mag[i - dx - static_cast<ptrdiff_t>(dy) * w];
      if (!(m >= m1 && m > m2)) continue;
      edges.push_back({static_cast<float>(x), static_cast<float>(y), gx[i] / m, gy[i] / m, m});
    }
  }
  if (static_cast<int>(edges.size()) > search.max_edge_pixels) {
    // The strongest max_edge_pixels, kept in raster order (for determinism of
    // the sums below): selected on (magnitude, index) pairs, lighter to move
    // than the edges themselves.
    std::vector<std::pair<float, int>> by_mag(edges.size());
    for (size_t i = 0; i < edges.size(); ++i) by_mag[i] = {edges[i].mag, static_cast<int>(i)};
    std::nth_element(by_mag.begin(), by_mag.begin() + search.max_edge_pixels, by_mag.end(),
                     [](const auto& a, const auto& b) { return a.first > b.first; });
    std::vector<char> keep(edges.size(), 0);
    for (int k = 0; k < search.max_edge_pixels; ++k) keep[by_mag[k].second] = 1;
    size_t n = 0;
    for (size_t i = 0; i < edges.size(); ++i)
      if (keep[i]) edges[n++] = edges[i];
    edges.resize(n);
  }
  if (edges.size() < 8) return out;

  // Centre votes, both sides of each edge pixel, in cells of dp x dp px,
  // over the frame and a margin around it: a ball partly outside the frame
  // has its centre up to kMaxCentreOutside radii beyond the edge.
  const int dp = search.max_radius_px > 48.0 ? 2 : 1;
  const int pad = dp * static_cast<int>(std::ceil(kMaxCentreOutside * search.max_radius_px / dp));
  const int aw = (w + 2 * pad + dp - 1) / dp, ah = (h + 2 * pad + dp - 1) / dp;
  std::vector<uint32_t>& acc = scratch.acc;
  acc.assign(static_cast<size_t>(aw) * ah, 0);
  const double r0 = search.min_radius_px, r1 = search.max_radius_px;
  const double inv_dp = 1.0 / dp;  // exact: dp is 1 or 2
  for (const EdgePixel& e : edges) {
    for (int sign = -1; sign <= 1; sign += 2) {
      for (double r = r0; r <= r1; r += dp) {
        const double cx = e.x + sign * r * e.ux, cy = e.y + sign * r * e.uy;
        // Truncation is the floor for the non-negative cells kept (and no
        // libm call without SSE4.1).
        const double qx = (cx + pad + 0.5) * inv_dp, qy = (cy + pad + 0.5) * inv_dp;
        if (!(qx >= 0.0 && qy >= 0.0)) break;
        const int ix = static_cast<int>(qx), iy = static_cast<int>(qy);
        if (ix >= aw || iy >= ah) break;
        ++acc[static_cast<size_t>(iy) * aw + ix];
      }
    }
  }
  // 3x3 sums, and their local maxima over 5x5 cells.
  // Separably: sums of three along rows, then of three of those down columns.
  std::vector<uint32_t>& rows = scratch.rows;
  rows.assign(acc.size(), 0);
  for (int y = 0; y < ah; ++y) {
    const uint32_t* a = acc.data() + static_cast<size_t>(y) * aw;
    uint32_t* r = rows.data() + static_cast<size_t>(y) * aw;
    for (int x = 1; x < aw - 1; ++x) r[x] = a[x - 1] + a[x] + a[x + 1];
  }
  std::vector<uint32_t>& sum = scratch.sum;
  sum.assign(acc.size(), 0);
  for (int y = 1; y < ah - 1; ++y) {
    const uint32_t* up = rows.data() + static_cast<size_t>(y - 1) * aw;
    uint32_t* t = sum.data() + static_cast<size_t>(y) * aw;
    for (int x = 1; x < aw - 1; ++x) t[x] = up[x] + up[x + aw] + up[x + 2 * aw];
  }
  struct Peak {
    uint32_t votes;
    int x, y;
  };
  std::vector<Peak> peaks;
  for (int y = 2; y < ah - 2; ++y) {
    for (int x = 2; x < aw - 2; ++x) {
      const uint32_t* c = sum.data() + static_cast<size_t>(y) * aw + x;
      const uint32_t v = *c;
      if (v < 6) continue;
      // The four nearest first (most cells fail there), with the same rule.
      if (c[-1] >= v || c[1] > v || c[-aw] >= v || c[aw] > v) continue;
      bool is_max = true;
      for (int dy = -2; dy <= 2 && is_max; ++dy) {
        for (int dx = -2; dx <= 2; ++dx) {
          if (dx == 0 && dy == 0) continue;
          const uint32_t u = sum[static_cast<size_t>(y + dy) * aw + x + dx];
          // Ties go to the first in raster order.
          if (u > v || (u == v && (dy < 0 || (dy == 0 && dx < 0)))) {
            is_max = false;
            break;
          }
        }
      }
      if (is_max) peaks.push_back({v, x, y});
    }
  }
  std::stable_sort(peaks.begin(), peaks.end(),
                   [](const Peak& a, const Peak& b) { return a.votes > b.votes; });
  if (static_cast<int>(peaks.size()) > search.max_peaks) peaks.resize(search.max_peaks);

  // Buckets of edge pixels for the per-peak look-ups.
  const int cell = std::max(16, static_cast<int>(r1 / 2));
  const int bw = (w + cell - 1) / cell, bh = (h + cell - 1) / cell;
  std::vector<std::vector<int>> buckets(static_cast<size_t>(bw) * bh);
  for (size_t i = 0; i < edges.size(); ++i) {
    const int bx = std::clamp(static_cast<int>(edges[i].x) / cell, 0, bw - 1);
    const int by = std::clamp(static_cast<int>(edges[i].y) / cell, 0, bh - 1);
    buckets[static_cast<size_t>(by) * bw + bx].push_back(static_cast<int>(i));
  }
  const int nbins = static_cast<int>(std::ceil(r1)) + 3;
  std::vector<double> hist(nbins);
  std::vector<int> near;
  for (const Peak& pk : peaks) {
    // Sub-cell centre: the vote-weighted centroid of the 3x3 cells.
    double sx = 0.0, sy = 0.0, sw = 0.0;
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        const double v = acc[static_cast<size_t>(pk.y + dy) * aw + pk.x + dx];
        sx += v * (pk.x + dx);
        sy += v * (pk.y + dy);
        sw += v;
      }
    }
    const Eigen::Vector2d c0(sx / sw * dp - pad, sy / sw * dp - pad);
    near.clear();
    const int bx0 = std::max(0, static_cast<int>((c0.x() - r1 - 2) / cell));
    const int bx1 = std::min(bw - 1, static_cast<int>((c0.x() + r1 + 2) / cell));
    const int by0 = std::max(0, static_cast<int>((c0.y() - r1 - 2) / cell));
    const int by1 = std::min(bh - 1, static_cast<int>((c0.y() + r1 + 2) / cell));
    for (int by = by0; by <= by1; ++by)
      for (int bx = bx0; bx <= bx1; ++bx)
        for (int idx : buckets[static_cast<size_t>(by) * bw + bx]) near.push_back(idx);
    std::fill(hist.begin(), hist.end(), 0.0);
    for (int idx : near) {
      const EdgePixel& e = edges[idx];
      const double dx = e.x - c0.x(), dy = e.y - c0.y();
      const double d = std::sqrt(dx * dx + dy * dy);
      if (d < r0 - 2.0 || d > r1 + 1.0) continue;
      if (std::abs(e.ux * dx + e.uy * dy) < kMinAlignment * d) continue;
      hist[std::min(nbins - 1, static_cast<int>(d + 0.5))] += 1.0;
    }
    // Coverage of each radius (+-1 bin), and its two best local maxima.
    std::vector<std::pair<double, int>> radii;
    std::vector<double> cov(nbins, 0.0);
    const int rb0 = std::max(1, static_cast<int>(std::floor(r0)));
    const int rb1 = std::min(nbins - 2, static_cast<int>(std::ceil(r1)));
    for (int r = rb0; r <= rb1; ++r) {
      const double cnt = hist[r - 1] + hist[r] + hist[r + 1];
      const double expected =
          kEdgePixelsPerLength * 2.0 * M_PI * r * std::max(InFrameFraction(c0, r, w, h), 0.05);
      cov[r] = cnt >= 8 ? std::min(1.0, cnt / expected) : 0.0;
    }
    for (int r = rb0; r <= rb1; ++r) {
      const double left = r > rb0 ? cov[r - 1] : 0.0, right = r < rb1 ? cov[r + 1] : 0.0;
      if (cov[r] >= search.min_coverage && cov[r] >= left && cov[r] > right) {
        radii.push_back({cov[r], r});
      }
    }
    std::stable_sort(radii.begin(), radii.end(),
                     [](const auto& a, const auto& b) { return a.first > b.first; });
    for (size_t k = 0; k < std::min<size_t>(2, radii.size()); ++k) {
      Eigen::Vector2d c = c0;
      double r = radii[k].second;
      // The coverage that texture gives around this centre: at radii a few
      // pixels off the peak (the smaller of the two sides, so a ball next to
      // a concentric ring is not penalised twice).
      const int rr = radii[k].second;
      const double below = rr - kBackgroundOffset >= rb0 ? cov[rr - kBackgroundOffset] : 1.0;
      const double above = rr + kBackgroundOffset <= rb1 ? cov[rr + kBackgroundOffset] : 1.0;
      double background = std::min(below, above);
      if (background >= 1.0) background = 0.0;
      int count = 0;
      bool ok = RefineCircle(edges, near, 2.0, &c, &r, &count);
      if (ok) ok = RefineCircle(edges, near, kSupportBand, &c, &r, &count);
      if (!ok || r < r0 - 1.0 || r > r1 + 1.0) continue;
      CircleCandidate cand;
      cand.center_px = c;
      cand.radius_px = r;
      cand.in_frame = InFrameFraction(c, r, w, h);
      const double expected = kEdgePixelsPerLength * 2.0 * M_PI * r * std::max(cand.in_frame, 0.05);
      cand.coverage = std::min(1.0, count / expected);
      cand.score = std::max(0.0, cand.coverage - background) * std::sqrt(cand.in_frame);
      if (cand.coverage >= search.min_coverage) out.push_back(cand);
    }
  }
  std::stable_sort(out.begin(), out.end(), [](const CircleCandidate& a, const CircleCandidate& b) {
    return a.score > b.score;
  });
  std::vector<CircleCandidate> kept;
  for (const CircleCandidate& c : out) {
    bool dup = false;
    for (const CircleCandidate& k : kept) {
      if ((c.center_px - k.center_px).norm() < 0.25 * std::min(c.radius_px, k.radius_px) &&
          std::abs(c.radius_px - k.radius_px) < 0.15 * std::max(c.radius_px, k.radius_px)) {
        dup = true;
        break;
      }
    }
    if (!dup) kept.push_back(c);
    if (static_cast<int>(kept.size()) >= search.max_candidates) break;
  }
  return kept;
}

namespace {

struct RayPeak {
  Eigen::Vector2d p;  // level px
  float strength;
};

// Circle through three points; false if they are (nearly) collinear.
bool CircleThrough(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& c,
                   Eigen::Vector2d* center, double* radius) {
  const Eigen::Vector2d ab = b - a, ac = c - a;
  const double d = 2.0 * (ab.x() * ac.y() - ab.y() * ac.x());
  const double scale = ab.squaredNorm() * ac.squaredNorm();
  if (!(std::abs(d) * std::abs(d) > 1e-6 * scale)) return false;
  const double ux = (ac.y() * ab.squaredNorm() - ab.y() * ac.squaredNorm()) / d;
  const double uy = (ab.x() * ac.squaredNorm() - ac.x() * ab.squaredNorm()) / d;
  *center = a + Eigen::Vector2d(ux, uy);
  *radius = std::hypot(ux, uy);
  return true;
}

// Edges along rays from a centre: the strongest few local maxima of the
// derivative of the Gaussian-smoothed profile between inner and outer times
// the radius, on each of search.num_rays rays.
struct RayEdges {
  std::vector<std::vector<RayPeak>> peaks;  // per ray
  std::vector<int> rays_with_peaks;
};

RayEdges FindRayEdges(const LumaSampler& luma, const Eigen::Vector2d& center_px, double radius_px,
                      const ConsensusSearch& search) {
  const double h = search.step_px;
  const int k_radius = static_cast<int>(std::ceil(3.0 * search.sigma_px / h));
  std::vector<double> kernel(2 * k_radius + 1);
  double ramp = 0.0;
  for (int i = -k_radius; i <= k_radius; ++i) {
    const double u = i * h;
    kernel[i + k_radius] = u * std::exp(-0.5 * u * u / (search.sigma_px * search.sigma_px));
    ramp += kernel[i + k_radius] * u;
  }
  for (double& k : kernel) k /= ramp;
  const double s0 = search.inner * radius_px - k_radius * h;
  const double s1 = search.outer * radius_px + k_radius * h;
  const int len = static_cast<int>(std::ceil((s1 - s0) / h)) + 1;
  const int n = search.num_rays;
  RayEdges out;
  out.peaks.resize(n);
  std::vector<double> prof(len), deriv(len);
  std::vector<std::pair<float, int>> local;
  for (int i = 0; i < n; ++i) {
    const double t = 2.0 * M_PI * i / n;
    const Eigen::Vector2d dir(std::cos(t), std::sin(t));
    // The run of in-frame samples (a ray leaves the frame at most once
    // outwards; inwards the candidate's centre is in the frame or the run
    // starts later).
    int lo = -1, hi = -2;
    for (int j = 0; j < len; ++j) {
      const Eigen::Vector2d q = center_px + (s0 + j * h) * dir;
      if (!luma.Inside(q.x(), q.y())) {
        if (lo >= 0) break;
        continue;
      }
      if (lo < 0) lo = j;
      hi = j;
      prof[j] = luma.Sample(q.x(), q.y());
    }
    if (lo < 0 || hi - lo < 2 * k_radius + 3) continue;
    for (int j = lo + k_radius; j <= hi - k_radius; ++j) {
      double acc = 0.0;
      for (int k = -k_radius; k <= k_radius; ++k) acc += kernel[k + k_radius] * prof[j + k];
      deriv[j] = std::abs(acc);
    }
    local.clear();
    for (int j = lo + k_radius + 1; j < hi - k_radius; ++j) {
      const double a = deriv[j];
      if (a < search.min_strength || !(a >= deriv[j - 1] && a > deriv[j + 1])) continue;
      local.push_back({static_cast<float>(a), j});
    }
    std::sort(local.begin(), local.end(), [](const auto& a, const auto& b) {
      return a.first != b.first ? a.first > b.first : a.second < b.second;
    });
    if (static_cast<int>(local.size()) > search.peaks_per_ray) local.resize(search.peaks_per_ray);
    for (const auto& [a, j] : local) {
      // Sub-sample position: a parabola through the peak and its neighbours.
      const double den = deriv[j - 1] - 2.0 * deriv[j] + deriv[j + 1];
      const double delta =
          den < 0.0 ? std::clamp(0.5 * (deriv[j - 1] - deriv[j + 1]) / den, -0.5, 0.5) : 0.0;
      out.peaks[i].push_back({center_px + (s0 + (j + delta) * h) * dir, a});
    }
  }
  for (int i = 0; i < n; ++i)
    if (!out.peaks[i].empty()) out.rays_with_peaks.push_back(i);
  return out;
}

double SupportTolerance(const ConsensusSearch& search, double r) {
  return std::max(search.tolerance_px, search.tolerance_rel * r);
}

// The number of rays with an edge within the tolerance of the circle, and
// (if pts is not null) the nearest such edge of each.
int CircleSupport(const RayEdges& edges, const ConsensusSearch& search, const Eigen::Vector2d& c,
                  double r, std::vector<Eigen::Vector2d>* pts) {
  const double tol = SupportTolerance(search, r);
  // |dist - r| <= tol without square roots: dist^2 within [(r-tol)^2, (r+tol)^2].
  const double lo2 = std::max(0.0, r - tol) * std::max(0.0, r - tol);
  const double hi2 = (r + tol) * (r + tol);
  int count = 0;
  for (int i : edges.rays_with_peaks) {
    const RayPeak* hit = nullptr;
    double best = 0.0;
    for (const RayPeak& pk : edges.peaks[i]) {
      const double d2 = (pk.p - c).squaredNorm();
      if (d2 < lo2 || d2 > hi2) continue;
      if (pts == nullptr) {
        hit = &pk;
        break;
      }
      const double d = std::abs(std::sqrt(d2) - r);
      if (hit == nullptr || d < best) {
        best = d;
        hit = &pk;
      }
    }
    if (hit != nullptr) {
      ++count;
      if (pts != nullptr) pts->push_back(hit->p);
    }
  }
  return count;
}

// The chosen circle refined by least squares on its supporting edges, twice
// (the support set moves with the circle), with its in-frame fraction and
// support.
ConsensusCircle FinishCircle(const LumaSampler& luma, const RayEdges& edges,
                             const ConsensusSearch& search, Eigen::Vector2d c, double r) {
  ConsensusCircle out;
  EllipseFitOptions fo;
  fo.circle_only = true;
  fo.min_scale_px = 0.25;
  for (int pass = 0; pass < 2; ++pass) {
    std::vector<Eigen::Vector2d> pts;
    CircleSupport(edges, search, c, r, &pts);
    Ellipse init;
    init.center_px = c;
    init.semi_major_px = init.semi_minor_px = r;
    const EllipseFitResult fit = FitEllipseRobust(pts, init, fo);
    if (!fit.ok) break;
    c = fit.ellipse.center_px;
    r = fit.ellipse.semi_major_px;
  }
  const int n = search.num_rays;
  int in = 0;
  for (int i = 0; i < n; ++i) {
    const double t = 2.0 * M_PI * i / n;
    const Eigen::Vector2d q = c + r * Eigen::Vector2d(std::cos(t), std::sin(t));
    in += luma.Inside(q.x(), q.y());
  }
  out.ok = in > 0;
  out.center_px = c;
  out.radius_px = r;
  out.in_frame = static_cast<double>(in) / n;
  out.support =
      in > 0 ? std::min(1.0, static_cast<double>(CircleSupport(edges, search, c, r, nullptr)) / in)
             : 0.0;
  return out;
}

}  // namespace

namespace {

struct Hypothesis {
  int count;
  Eigen::Vector2d c;
  double r;
};

// Circles through edges on three rays far apart, best supported first, and
// of those with at least min_ratio of the best support the distinct ones
// (at most max_distinct).
std::vector<Hypothesis> DistinctConsensus(const RayEdges& edges, const Eigen::Vector2d& center_px,
                                          double radius_px, const ConsensusSearch& search,
                                          double min_ratio, size_t max_distinct) {
  const double max_offset = search.inner < 1.0 ? 1.0 - search.inner : search.max_center_offset;
  const int n = search.num_rays;
  std::mt19937 rng(search.seed);
  std::uniform_int_distribution<int> pick_ray(0, n - 1);
  std::uniform_int_distribution<int> jitter(-n / 12, n / 12);
  std::vector<Hypothesis> hyps;
  for (int it = 0; it < search.hypotheses; ++it) {
    const int i0 = pick_ray(rng);
    const int rays[3] = {i0, (i0 + n / 3 + jitter(rng) + n) % n,
                         (i0 + 2 * n / 3 + jitter(rng) + n) % n};
    Eigen::Vector2d p[3];
    bool ok = true;
    for (int k = 0; k < 3 && ok; ++k) {
      const std::vector<RayPeak>& pk = edges.peaks[rays[k]];
      if (pk.empty()) {
        ok = false;
        break;
      }
      p[k] = pk[std::uniform_int_distribution<int>(0, static_cast<int>(pk.size()) - 1)(rng)].p;
    }
    if (!ok) continue;
    Eigen::Vector2d c;
    double r;
    if (!CircleThrough(p[0], p[1], p[2], &c, &r)) continue;
    if (r < search.inner * radius_px || r > search.outer * radius_px) continue;
    if ((c - center_px).norm() > max_offset * radius_px) continue;
    hyps.push_back({CircleSupport(edges, search, c, r, nullptr), c, r});
  }
  std::vector<Hypothesis> distinct;
  if (hyps.empty()) return distinct;
  std::stable_sort(hyps.begin(), hyps.end(),
                   [](const Hypothesis& a, const Hypothesis& b) { return a.count > b.count; });
  for (const Hypothesis& hyp : hyps) {
    if (hyp.count < min_ratio * hyps.front().count) break;
    bool dup = false;
    for (const Hypothesis& d : distinct) {
      dup = dup ||
            ((hyp.c - d.c).norm() + std::abs(hyp.r - d.r) < 3.0 * SupportTolerance(search, d.r));
    }
    if (!dup) distinct.push_back(hyp);
    if (distinct.size() >= max_distinct) break;
  }
  return distinct;
}

}  // namespace

ConsensusCircle FindConsensusCircle(const LumaSampler& luma, const Eigen::Vector2d& center_px,
                                    double radius_px, const ConsensusSearch& search) {
  MB_CHECK_GT(radius_px, 0.0);
  MB_CHECK_GT(search.step_px, 0.0);
  const RayEdges edges = FindRayEdges(luma, center_px, radius_px, search);
  if (edges.rays_with_peaks.size() < 8) return {};
  // Distinct circles, best first; of those with nearly the best support the
  // outermost is the ball (the rings inside a mirror ball are concentric
  // with its outline and can have as much support).
  const std::vector<Hypothesis> distinct =
      DistinctConsensus(edges, center_px, radius_px, search, kOuterSupportRatio, 6);
  if (distinct.empty()) return {};
  const Hypothesis* chosen = &distinct.front();
  for (const Hypothesis& d : distinct) {
    if (d.r > chosen->r + 3.0 * SupportTolerance(search, chosen->r)) chosen = &d;
  }
  if (chosen->count < 8) return {};
  return FinishCircle(luma, edges, search, chosen->c, chosen->r);
}

std::vector<ConsensusCircle> FindConsensusCircles(const LumaSampler& luma,
                                                  const Eigen::Vector2d& center_px,
                                                  double radius_px, const ConsensusSearch& search,
                                                  double min_ratio, int max_circles) {
  MB_CHECK_GT(radius_px, 0.0);
  MB_CHECK_GT(search.step_px, 0.0);
  std::vector<ConsensusCircle> out;
  const RayEdges edges = FindRayEdges(luma, center_px, radius_px, search);
  if (edges.rays_with_peaks.size() < 8) return out;
  for (const Hypothesis& d :
       DistinctConsensus(edges, center_px, radius_px, search, min_ratio, max_circles)) {
    if (d.count < 8) continue;
    ConsensusCircle c = FinishCircle(luma, edges, search, d.c, d.r);
    if (c.ok) out.push_back(c);
  }
  return out;
}

ConsensusCircle FindHintedCircle(const LumaSampler& luma, const Eigen::Vector2d& center_px,
                                 double radius_px, const ConsensusSearch& search) {
  MB_CHECK_GT(radius_px, 0.0);
  MB_CHECK_GT(search.step_px, 0.0);
  MB_CHECK_GT(search.outer, 1.0);
  const RayEdges edges = FindRayEdges(luma, center_px, radius_px, search);
  if (edges.rays_with_peaks.size() < 8) return {};
  // Every centre on a grid of one tolerance within max_center_offset of the
  // hint; for each, a histogram of the edges' distances in bins of one
  // tolerance counts the rays that support each radius (a ray once per bin).
  MB_CHECK_GT(search.hint_sigma, 0.0);
  const double tol = SupportTolerance(search, radius_px);
  const double r0 = search.inner * radius_px, r1 = search.outer * radius_px;
  const int bins = static_cast<int>(std::ceil((r1 - r0) / tol)) + 1;
  const int half = static_cast<int>(std::ceil(search.max_center_offset * radius_px / tol));
  std::vector<int> hist(bins), last_ray(bins);
  const double sigma = search.hint_sigma * radius_px;
  double best_score = 0.0;
  Eigen::Vector2d best_c = center_px;
  double best_r = radius_px;
  for (int gy = -half; gy <= half; ++gy) {
    for (int gx = -half; gx <= half; ++gx) {
      const Eigen::Vector2d c = center_px + tol * Eigen::Vector2d(gx, gy);
      if ((c - center_px).norm() > search.max_center_offset * radius_px + 1e-9) continue;
      std::fill(hist.begin(), hist.end(), 0);
      std::fill(last_ray.begin(), last_ray.end(), -1);
      for (int i : edges.rays_with_peaks) {
        for (const RayPeak& pk : edges.peaks[i]) {
          const int b = static_cast<int>(std::floor(((pk.p - c).norm() - r0) / tol));
          if (b < 0 || b >= bins || last_ray[b] == i) continue;
          last_ray[b] = i;
          ++hist[b];
        }
      }
      // A circle of radius r takes the edges within +-tol: two adjacent bins.
      // Its support is weighted by a Gaussian prior on the distance of its
      // centre and radius from the hint.
      const double dc2 = (c - center_px).squaredNorm();
      for (int b = 0; b + 1 < bins; ++b) {
        const double r = r0 + (b + 1) * tol;
        const double d2 = ((r - radius_px) * (r - radius_px) + dc2) / (sigma * sigma);
        const double score = (hist[b] + hist[b + 1]) * std::exp(-0.5 * d2);
        if (score > best_score) {
          best_score = score;
          best_c = c;
          best_r = r;
        }
      }
    }
  }
  // The pair of bins may count a ray twice; the exact count decides.
  if (CircleSupport(edges, search, best_c, best_r, nullptr) < 8) return {};
  return FinishCircle(luma, edges, search, best_c, best_r);
}

}  // namespace mb::detect_internal
