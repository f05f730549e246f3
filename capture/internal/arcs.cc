#include "capture/internal/arcs.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

namespace mb::detect_internal {
namespace {

// Chains shorter than this (px) are dropped; arcs must be at least this
// long and span at least kMinArcAngle radians of their circle.
constexpr int kMinChain = 8;
constexpr int kMinArc = 10;
constexpr double kMinArcAngle = 0.35;
// A circle fits an arc when no point is farther than this from it (px,
// plus a fraction of the radius: pixel chains of a large circle wander).
constexpr double kArcTolPx = 0.8;
constexpr double kArcTolRel = 0.01;
// Arcs join a group whose circle is this close (px, or fraction of its
// radius), in centre and in radius.
constexpr double kGroupTolPx = 2.0;
constexpr double kGroupTolRel = 0.06;
// The coverage of a circle is counted in bins of this many degrees.
constexpr int kCoverageBins = 72;
// Canny's Sobel filter (aperture 3) answers a step of height h between
// neighbouring pixels with about this many times h.
constexpr double kSobelStepGain = 4.0;
// The level is smoothed by a Gaussian of this sigma (px) before Canny.
constexpr double kPreSmoothSigma = 0.8;

struct Circle {
  Eigen::Vector2d c = Eigen::Vector2d::Zero();
  double r = 0.0;
  bool ok = false;
};

// Algebraic (Kasa) circle fit: least squares of x^2 + y^2 + D x + E y + F.
Circle FitCircle(const std::vector<cv::Point>& pts, size_t a, size_t b) {
  Circle out;
  const size_t n = b - a;
  if (n < 3) return out;
  double mx = 0, my = 0;
  for (size_t i = a; i < b; ++i) {
    mx += pts[i].x;
    my += pts[i].y;
  }
  mx /= n;
  my /= n;
  Eigen::Matrix3d ata = Eigen::Matrix3d::Zero();
  Eigen::Vector3d atb = Eigen::Vector3d::Zero();
  for (size_t i = a; i < b; ++i) {
    const double x = pts[i].x - mx, y = pts[i].y - my;
    const Eigen::Vector3d row(x, y, 1.0);
    ata += row * row.transpose();
    atb -= row * (x * x + y * y);
  }
  const Eigen::Vector3d s = ata.ldlt().solve(atb);
  if (!s.allFinite()) return out;
  const double cx = -0.5 * s(0), cy = -0.5 * s(1);
  const double r2 = cx * cx + cy * cy - s(2);
  if (!(r2 > 0.0)) return out;
  out.c = Eigen::Vector2d(cx + mx, cy + my);
  out.r = std::sqrt(r2);
  out.ok = true;
  return out;
}

std::vector<std::vector<cv::Point>> LinkEdges(const cv::Mat& edges) {
  const int w = edges.cols, h = edges.rows;
  cv::Mat visited = cv::Mat::zeros(h, w, CV_8U);
  static const int kDx[8] = {1, 0, -1, 0, 1, -1, -1, 1};
  static const int kDy[8] = {0, 1, 0, -1, 1, 1, -1, -1};
  auto is_edge = [&](int x, int y) {
    return x >= 0 && y >= 0 && x < w && y < h && edges.at<uchar>(y, x) != 0;
  };
  auto neighbours = [&](int x, int y) {
    int n = 0;
    for (int k = 0; k < 8; ++k) n += is_edge(x + kDx[k], y + kDy[k]);
    return n;
  };
  std::vector<std::vector<cv::Point>> chains;
  auto trace = [&](int x, int y) {
    std::vector<cv::Point> chain{{x, y}};
    visited.at<uchar>(y, x) = 1;
    for (;;) {
      bool moved = false;
      for (int k = 0; k < 8; ++k) {
        const int nx = x + kDx[k], ny = y + kDy[k];
        if (is_edge(nx, ny) && !visited.at<uchar>(ny, nx)) {
          visited.at<uchar>(ny, nx) = 1;
          chain.emplace_back(nx, ny);
          x = nx;
          y = ny;
          moved = true;
          break;
        }
      }
      if (!moved) break;
    }
    if (static_cast<int>(chain.size()) >= kMinChain) chains.push_back(std::move(chain));
  };
  for (int pass = 0; pass < 2; ++pass) {
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        if (!is_edge(x, y) || visited.at<uchar>(y, x)) continue;
        if (pass == 0 && neighbours(x, y) != 1) continue;  // endpoints first
        trace(x, y);
      }
    }
  }
  return chains;
}

struct Arc {
  Circle circle;
  std::vector<cv::Point> points;
};

void SplitIntoArcs(const std::vector<cv::Point>& pts, size_t a, size_t b, const ArcSearch& s,
                   std::vector<Arc>* out, int depth = 0) {
  if (b - a < static_cast<size_t>(kMinArc) || depth > 12) return;
  const Circle c = FitCircle(pts, a, b);
  double worst = 0.0;
  size_t worst_i = (a + b) / 2;
  if (c.ok) {
    for (size_t i = a; i < b; ++i) {
      const double d = std::abs(std::hypot(pts[i].x - c.c.x(), pts[i].y - c.c.y()) - c.r);
      if (d > worst) {
        worst = d;
        worst_i = i;
      }
    }
  }
  const double tol = kArcTolPx + kArcTolRel * (c.ok ? c.r : 0.0);
  if (c.ok && worst <= tol) {
    const double angle = static_cast<double>(b - a) / c.r;
    if (c.r >= 0.8 * s.min_radius_px && c.r <= 1.25 * s.max_radius_px && angle >= kMinArcAngle) {
      out->push_back({c, std::vector<cv::Point>(pts.begin() + a, pts.begin() + b)});
    }
    return;
  }
  // Split where the fit is worst (or in the middle if that is at an end).
  if (worst_i < a + kMinArc / 2 || worst_i + kMinArc / 2 > b) worst_i = (a + b) / 2;
  SplitIntoArcs(pts, a, worst_i, s, out, depth + 1);
  SplitIntoArcs(pts, worst_i, b, s, out, depth + 1);
}

double InFrameBins(const Circle& c, int w, int h, std::vector<bool>* in_frame) {
  in_frame->assign(kCoverageBins, false);
  int n = 0;
  for (int k = 0; k < kCoverageBins; ++k) {
    const double t = 2 * M_PI * (k + 0.5) / kCoverageBins;
    const double x = c.c.x() + c.r * std::cos(t), y = c.c.y() + c.r * std::sin(t);
    (*in_frame)[k] = x >= 0 && y >= 0 && x <= w - 1 && y <= h - 1;
    n += (*in_frame)[k];
  }
  return static_cast<double>(n) / kCoverageBins;
}

}  // namespace

std::vector<CircleCandidate> FindArcCircles(const LumaPlane& plane, const ArcSearch& s) {
  std::vector<CircleCandidate> out;
  if (plane.w < 16 || plane.h < 16) return out;
  cv::Mat v(plane.h, plane.w, CV_32F, const_cast<float*>(plane.values.data()));
  cv::Mat smooth, u8, edges;
  cv::GaussianBlur(v, smooth, cv::Size(0, 0), kPreSmoothSigma, 0.0, cv::BORDER_REPLICATE);
  smooth.convertTo(u8, CV_8U, 255.0);
  cv::Canny(u8, edges, kSobelStepGain * 255.0 * s.low_step, kSobelStepGain * 255.0 * s.high_step, 3,
            true);
  std::vector<Arc> arcs;
  for (const std::vector<cv::Point>& chain : LinkEdges(edges)) {
    SplitIntoArcs(chain, 0, chain.size(), s, &arcs);
  }
  std::sort(arcs.begin(), arcs.end(),
            [](const Arc& a, const Arc& b) { return a.points.size() > b.points.size(); });
  // Greedy grouping, longest arcs first; each group's circle is refitted to
  // all its points.
  struct Group {
    Circle circle;
    std::vector<cv::Point> points;
  };
  std::vector<Group> groups;
  for (const Arc& a : arcs) {
    Group* g = nullptr;
    for (Group& k : groups) {
      const double tol = std::max(kGroupTolPx, kGroupTolRel * k.circle.r);
      if ((a.circle.c - k.circle.c).norm() <= tol && std::abs(a.circle.r - k.circle.r) <= tol) {
        g = &k;
        break;
      }
    }
    if (!g) {
      groups.push_back({a.circle, a.points});
      continue;
    }
    g->points.insert(g->points.end(), a.points.begin(), a.points.end());
    const Circle refit = FitCircle(g->points, 0, g->points.size());
    if (refit.ok) g->circle = refit;
  }
  // Coverage of each group's circle by the points of every arc on it.
  for (const Group& g : groups) {
    const Circle& c = g.circle;
    if (c.r < s.min_radius_px || c.r > s.max_radius_px) continue;
    std::vector<bool> frame_bin;
    const double in_frame = InFrameBins(c, plane.w, plane.h, &frame_bin);
    if (in_frame <= 0.0) continue;
    std::vector<bool> hit(kCoverageBins, false);
    const double tol = kArcTolPx + 1.0 + kArcTolRel * c.r;
    for (const Arc& a : arcs) {
      if (std::abs(a.circle.r - c.r) > 0.25 * c.r + 2.0) continue;
      for (const cv::Point& p : a.points) {
        const double dx = p.x - c.c.x(), dy = p.y - c.c.y();
        if (std::abs(std::hypot(dx, dy) - c.r) > tol) continue;
        double t = std::atan2(dy, dx);
        if (t < 0) t += 2 * M_PI;
        hit[std::min(kCoverageBins - 1, static_cast<int>(t / (2 * M_PI) * kCoverageBins))] = true;
      }
    }
    int covered = 0, frame = 0;
    for (int k = 0; k < kCoverageBins; ++k) {
      frame += frame_bin[k];
      covered += frame_bin[k] && hit[k];
    }
    const double coverage = frame > 0 ? static_cast<double>(covered) / frame : 0.0;
    if (coverage < s.min_coverage) continue;
    CircleCandidate cc;
    cc.center_px = c.c;
    cc.radius_px = c.r;
    cc.coverage = coverage;
    cc.in_frame = in_frame;
    cc.score = coverage * std::sqrt(std::min(1.0, in_frame / 0.5));
    out.push_back(cc);
  }
  std::sort(out.begin(), out.end(),
            [](const CircleCandidate& a, const CircleCandidate& b) { return a.score > b.score; });
  // The same circle from two groups: keep the better.
  std::vector<CircleCandidate> kept;
  for (const CircleCandidate& c : out) {
    bool dup = false;
    for (const CircleCandidate& k : kept) {
      const double tol = std::max(kGroupTolPx, kGroupTolRel * k.radius_px);
      dup = dup || ((c.center_px - k.center_px).norm() <= tol &&
                    std::abs(c.radius_px - k.radius_px) <= tol);
    }
    if (!dup) kept.push_back(c);
    if (static_cast<int>(kept.size()) >= s.max_candidates) break;
  }
  return kept;
}

}  // namespace mb::detect_internal
