#include "capture/internal/outline_search.h"

#include <algorithm>
#include <cmath>
#include <random>

#include <Eigen/Dense>

#include "capture/detect_ellipse_fit.h"

namespace mb::detect_internal {
namespace {

// Peaks of two channels closer than this (px) along a ray are one edge.
constexpr double kSameEdgePx = 1.0;
// Rays with an edge on an outline, at least.
constexpr int kMinRays = 8;
// Refinement rounds (support gathered within kGatherTols tolerances).
constexpr int kRefineRounds = 2;
constexpr double kGatherTols = 2.0;

struct Peak {
  Eigen::Vector2d p;
  float strength;
};

struct RayPeaks {
  std::vector<std::vector<Peak>> peaks;  // per ray
  std::vector<int> rays;                 // rays with peaks
};

std::vector<double> DerivativeKernel(double sigma, double h, int* half) {
  *half = static_cast<int>(std::ceil(3.0 * sigma / h));
  std::vector<double> k(2 * *half + 1);
  double ramp = 0.0;
  for (int i = -*half; i <= *half; ++i) {
    const double u = i * h;
    k[i + *half] = u * std::exp(-0.5 * u * u / (sigma * sigma));
    ramp += k[i + *half] * u;
  }
  for (double& v : k) v /= ramp;
  return k;
}

RayPeaks FindRayPeaks(const std::vector<EdgeChannel>& channels, const Eigen::Vector2d& c, double r,
                      const OutlineSearch& s) {
  int half = 0;
  const std::vector<double> kernel = DerivativeKernel(s.sigma_px, s.step_px, &half);
  const double h = s.step_px;
  const double s0 = s.inner * r - half * h, s1 = s.outer * r + half * h;
  const int len = static_cast<int>(std::ceil((s1 - s0) / h)) + 1;
  RayPeaks out;
  out.peaks.resize(s.num_rays);
  std::vector<double> prof(len), deriv(len);
  std::vector<std::pair<float, int>> local;
  for (int i = 0; i < s.num_rays; ++i) {
    const double t = 2.0 * M_PI * i / s.num_rays;
    const Eigen::Vector2d dir(std::cos(t), std::sin(t));
    std::vector<Peak>& ray = out.peaks[i];
    for (const EdgeChannel& ch : channels) {
      int lo = -1, hi = -2;
      for (int j = 0; j < len; ++j) {
        const Eigen::Vector2d q = c + (s0 + j * h) * dir;
        if (!ch.sampler->Inside(q.x(), q.y())) {
          if (lo >= 0) break;
          continue;
        }
        if (lo < 0) lo = j;
        hi = j;
        if (ch.structure) {
          double radial = 0.0, tangential = 0.0;
          ch.structure->Energies(q.x(), q.y(), dir.x(), dir.y(), &radial, &tangential);
          prof[j] =
              0.25 * std::log((tangential + ch.anisotropy_floor) / (radial + ch.anisotropy_floor));
        } else {
          prof[j] = ch.sampler->Sample(q.x(), q.y());
        }
      }
      if (lo < 0 || hi - lo < 2 * half + 3) continue;
      for (int j = lo + half; j <= hi - half; ++j) {
        double acc = 0.0;
        for (int k = -half; k <= half; ++k) acc += kernel[k + half] * prof[j + k];
        deriv[j] = std::abs(acc);
      }
      local.clear();
      for (int j = lo + half + 1; j < hi - half; ++j) {
        const double a = deriv[j];
        if (a < ch.min_strength || !(a >= deriv[j - 1] && a > deriv[j + 1])) continue;
        local.push_back({static_cast<float>(a / ch.min_strength), j});
      }
      std::sort(local.begin(), local.end(), [](const auto& a, const auto& b) {
        return a.first != b.first ? a.first > b.first : a.second < b.second;
      });
      if (static_cast<int>(local.size()) > s.peaks_per_ray) local.resize(s.peaks_per_ray);
      for (const auto& [a, j] : local) {
        const double den = deriv[j - 1] - 2.0 * deriv[j] + deriv[j + 1];
        const double delta =
            den < 0.0 ? std::clamp(0.5 * (deriv[j - 1] - deriv[j + 1]) / den, -0.5, 0.5) : 0.0;
        const Eigen::Vector2d p = c + (s0 + (j + delta) * h) * dir;
        bool dup = false;
        for (Peak& q : ray) {
          if ((q.p - p).norm() < kSameEdgePx) {
            dup = true;
            q.strength = std::max(q.strength, a);
          }
        }
        if (!dup) ray.push_back({p, a});
      }
    }
    if (!ray.empty()) out.rays.push_back(i);
  }
  return out;
}

// A conic a x^2 + b xy + c y^2 + d x + e y + f = 0 in coordinates relative
// to `origin` (for conditioning), with its Sampson distance.
struct Conic {
  Eigen::Matrix<double, 6, 1> k;
  Eigen::Vector2d origin;
  double Distance(const Eigen::Vector2d& q) const {
    const double x = q.x() - origin.x(), y = q.y() - origin.y();
    const double f = k(0) * x * x + k(1) * x * y + k(2) * y * y + k(3) * x + k(4) * y + k(5);
    const double gx = 2 * k(0) * x + k(1) * y + k(3), gy = k(1) * x + 2 * k(2) * y + k(4);
    const double g = std::sqrt(gx * gx + gy * gy);
    return g > 0 ? std::abs(f) / g : 1e300;
  }
};

Conic CircleConic(const Eigen::Vector2d& c, double r, const Eigen::Vector2d& origin) {
  const Eigen::Vector2d d = c - origin;
  Conic q;
  q.origin = origin;
  q.k << 1, 0, 1, -2 * d.x(), -2 * d.y(), d.squaredNorm() - r * r;
  return q;
}

bool ConicThrough(const Eigen::Vector2d* pts, const Eigen::Vector2d& origin, Conic* out) {
  Eigen::Matrix<double, 5, 6> m;
  for (int i = 0; i < 5; ++i) {
    const double x = pts[i].x() - origin.x(), y = pts[i].y() - origin.y();
    m.row(i) << x * x, x * y, y * y, x, y, 1.0;
  }
  Eigen::JacobiSVD<Eigen::Matrix<double, 5, 6>> svd(m, Eigen::ComputeFullV);
  out->k = svd.matrixV().col(5);
  out->origin = origin;
  return out->k.allFinite();
}

// The ellipse of a conic; false if it is not a real ellipse.
bool ConicToEllipse(const Conic& q, Ellipse* e) {
  Eigen::Matrix<double, 6, 1> k = q.k;
  if (k(0) + k(2) < 0) k = -k;
  const double a = k(0), b = k(1), c = k(2), d = k(3), f_ = k(4), g = k(5);
  const double den = 4 * a * c - b * b;
  if (!(den > 0)) return false;
  const double x0 = (b * f_ - 2 * c * d) / den, y0 = (b * d - 2 * a * f_) / den;
  const double f0 = a * x0 * x0 + b * x0 * y0 + c * y0 * y0 + d * x0 + f_ * y0 + g;
  if (!(f0 < 0)) return false;
  const double tr = a + c, det = a * c - b * b / 4;
  const double disc = std::sqrt(std::max(0.0, tr * tr / 4 - det));
  const double l_small = tr / 2 - disc, l_large = tr / 2 + disc;
  if (!(l_small > 0)) return false;
  e->center_px = q.origin + Eigen::Vector2d(x0, y0);
  e->semi_major_px = std::sqrt(-f0 / l_small);
  e->semi_minor_px = std::sqrt(-f0 / l_large);
  double angle =
      std::abs(b) < 1e-300 ? (a <= c ? 0.0 : 90.0) : std::atan2(l_small - a, b / 2) * 180.0 / M_PI;
  angle = std::fmod(angle + 360.0, 180.0);
  e->angle_deg = angle;
  return std::isfinite(e->semi_major_px) && std::isfinite(e->semi_minor_px);
}

Conic EllipseConic(const Ellipse& e, const Eigen::Vector2d& origin) {
  const double th = e.angle_deg * M_PI / 180.0;
  const double ct = std::cos(th), st = std::sin(th);
  const double ia = 1.0 / (e.semi_major_px * e.semi_major_px);
  const double ib = 1.0 / (e.semi_minor_px * e.semi_minor_px);
  // (R^T (p - c))^T diag(ia, ib) (R^T (p - c)) = 1
  const double a = ct * ct * ia + st * st * ib, c = st * st * ia + ct * ct * ib;
  const double b = 2 * ct * st * (ia - ib);
  const Eigen::Vector2d d = e.center_px - origin;
  Conic q;
  q.origin = origin;
  q.k << a, b, c, -2 * a * d.x() - b * d.y(), -2 * c * d.y() - b * d.x(),
      a * d.x() * d.x() + b * d.x() * d.y() + c * d.y() * d.y() - 1.0;
  return q;
}

int Support(const RayPeaks& rp, const Conic& q, double tol, std::vector<Eigen::Vector2d>* pts) {
  int count = 0;
  for (int i : rp.rays) {
    const Peak* hit = nullptr;
    double best = tol;
    for (const Peak& pk : rp.peaks[i]) {
      const double d = q.Distance(pk.p);
      if (d <= best) {
        best = d;
        hit = &pk;
        if (pts == nullptr) break;
      }
    }
    if (hit) {
      ++count;
      if (pts) pts->push_back(hit->p);
    }
  }
  return count;
}

bool Acceptable(const Ellipse& e, const Eigen::Vector2d& c, double r, const OutlineSearch& s) {
  const double er = e.EquivalentRadius();
  return e.semi_minor_px > 0 && e.semi_major_px <= s.max_axis_ratio * e.semi_minor_px &&
         er >= s.inner * r && er <= s.outer * r &&
         (e.center_px - c).norm() <= s.max_center_offset * r;
}

double InFrame(const Ellipse& e, const LumaSampler& frame, int n) {
  int in = 0;
  for (int i = 0; i < n; ++i) {
    Eigen::Vector2d p, nrm;
    EllipsePointAndNormal(e, 2.0 * M_PI * i / n, &p, &nrm);
    in += frame.Inside(p.x(), p.y());
  }
  return static_cast<double>(in) / n;
}

}  // namespace

std::vector<OutlineHypothesis> FindOutlines(const std::vector<EdgeChannel>& channels,
                                            const Eigen::Vector2d& center_px, double radius_px,
                                            const OutlineSearch& s) {
  std::vector<OutlineHypothesis> out;
  if (channels.empty() || radius_px <= 0) return out;
  const RayPeaks rp = FindRayPeaks(channels, center_px, radius_px, s);
  if (static_cast<int>(rp.rays.size()) < kMinRays) return out;
  const double tol = std::max(s.tolerance_px, s.tolerance_rel * radius_px);
  const int n = s.num_rays;
  std::mt19937 rng(s.seed);
  std::uniform_int_distribution<int> pick_ray(0, n - 1);
  auto random_peak = [&](int ray, Eigen::Vector2d* p) {
    const std::vector<Peak>& pk = rp.peaks[((ray % n) + n) % n];
    if (pk.empty()) return false;
    *p = pk[std::uniform_int_distribution<int>(0, static_cast<int>(pk.size()) - 1)(rng)].p;
    return true;
  };
  struct Hyp {
    int count;
    Ellipse e;
  };
  std::vector<Hyp> hyps;
  std::uniform_int_distribution<int> jitter3(-n / 12, n / 12), jitter5(-n / 20, n / 20);
  for (int it = 0; it < s.circle_hypotheses + s.ellipse_hypotheses; ++it) {
    const bool circle = it < s.circle_hypotheses;
    const int m = circle ? 3 : 5;
    Eigen::Vector2d p[5];
    const int i0 = pick_ray(rng);
    bool ok = true;
    for (int k = 0; k < m && ok; ++k) {
      const int ray = i0 + k * n / m + (k == 0 ? 0 : circle ? jitter3(rng) : jitter5(rng));
      ok = random_peak(ray, &p[k]);
    }
    if (!ok) continue;
    Conic q;
    Ellipse e;
    if (circle) {
      const Eigen::Vector2d ab = p[1] - p[0], ac = p[2] - p[0];
      const double d = 2.0 * (ab.x() * ac.y() - ab.y() * ac.x());
      if (std::abs(d) < 1e-9) continue;
      const double ux = (ac.y() * ab.squaredNorm() - ab.y() * ac.squaredNorm()) / d;
      const double uy = (ab.x() * ac.squaredNorm() - ac.x() * ab.squaredNorm()) / d;
      e.center_px = p[0] + Eigen::Vector2d(ux, uy);
      e.semi_major_px = e.semi_minor_px = std::hypot(ux, uy);
      q = CircleConic(e.center_px, e.semi_major_px, center_px);
    } else {
      if (!ConicThrough(p, center_px, &q) || !ConicToEllipse(q, &e)) continue;
    }
    if (!Acceptable(e, center_px, radius_px, s)) continue;
    hyps.push_back({Support(rp, q, tol, nullptr), e});
  }
  if (hyps.empty()) return out;
  std::stable_sort(hyps.begin(), hyps.end(),
                   [](const Hyp& a, const Hyp& b) { return a.count > b.count; });
  std::vector<Hyp> distinct;
  for (const Hyp& h : hyps) {
    if (h.count < kMinRays || h.count < s.min_support_ratio * hyps.front().count) break;
    bool dup = false;
    for (const Hyp& d : distinct) {
      dup = dup || (h.e.center_px - d.e.center_px).norm() +
                           std::abs(h.e.EquivalentRadius() - d.e.EquivalentRadius()) <
                       3.0 * tol;
    }
    if (!dup) distinct.push_back(h);
    if (static_cast<int>(distinct.size()) >= 2 * s.max_outlines) break;
  }
  EllipseFitOptions fo;
  fo.min_scale_px = 0.25;
  for (const Hyp& h : distinct) {
    Ellipse e = h.e;
    for (int round = 0; round < kRefineRounds; ++round) {
      std::vector<Eigen::Vector2d> pts;
      Support(rp, EllipseConic(e, center_px), kGatherTols * tol, &pts);
      if (static_cast<int>(pts.size()) < kMinRays) break;
      fo.circle_only = static_cast<int>(pts.size()) < 3 * kMinRays;
      const EllipseFitResult fit = FitEllipseRobust(pts, e, fo);
      if (!fit.ok || !Acceptable(fit.ellipse, center_px, radius_px, s)) break;
      e = fit.ellipse;
    }
    OutlineHypothesis o;
    o.ellipse = e;
    o.rays = Support(rp, EllipseConic(e, center_px), tol, nullptr);
    o.in_frame = InFrame(e, *channels.front().sampler, n);
    o.support = o.in_frame > 0 ? std::min(1.0, o.rays / (o.in_frame * n)) : 0.0;
    if (o.rays >= kMinRays) out.push_back(o);
  }
  std::stable_sort(
      out.begin(), out.end(),
      [](const OutlineHypothesis& a, const OutlineHypothesis& b) { return a.rays > b.rays; });
  // Refinement can bring two hypotheses together.
  std::vector<OutlineHypothesis> kept;
  for (const OutlineHypothesis& o : out) {
    bool dup = false;
    for (const OutlineHypothesis& k : kept) {
      dup = dup || (o.ellipse.center_px - k.ellipse.center_px).norm() +
                           std::abs(o.ellipse.EquivalentRadius() - k.ellipse.EquivalentRadius()) <
                       2.0 * tol;
    }
    if (!dup) kept.push_back(o);
    if (static_cast<int>(kept.size()) >= s.max_outlines) break;
  }
  return kept;
}

}  // namespace mb::detect_internal
