// The tabulated forward map against the exact one (core's Newton solve,
// MirrorBall::ViewDirection, then Camera::PixelFromRay): the error bound the
// resampler relies on.

#include "mapgen/forward_map.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <random>

namespace mb {
namespace {

// Largest image radius of a ball the bound is stated for, px.
constexpr double kImageRadiusPx = 5000.0;
// Exact rim / blind cone cut-off: the table and the Newton solve may disagree
// about directions within this angle of the blind cone's edge (round-off).
constexpr double kRimRoundOffRad = 1e-12;

struct Stats {
  double max_px = 0.0;
  int compared = 0;
};

// Directions: uniform on the sphere, plus clusters at the rim (alpha just
// above asin(eps)) and at the centre (alpha just below pi), where the 1-D
// relation is at its least regular.
Stats Compare(const Camera& camera, const MirrorBall& ball, std::uint32_t seed) {
  const ForwardMapTable table(camera, ball);
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const Eigen::Vector3d a = ball.axis_in_cam(), e1 = ball.e1(), e2 = ball.e2();
  Stats stats;
  for (int k = 0; k < 30000; ++k) {
    Eigen::Vector3d d;
    if (k % 3 == 0) {
      d = Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
    } else {
      // alpha = asin(eps) + 10^-u or pi - 10^-u, u in [1, 9].
      const double offset = std::pow(10.0, -1.0 - 8.0 * unit(rng));
      const double alpha = k % 3 == 1 ? ball.angular_radius_rad() + offset : M_PI - offset;
      const double phi = 2.0 * M_PI * unit(rng);
      d = std::cos(alpha) * a + std::sin(alpha) * (std::cos(phi) * e1 + std::sin(phi) * e2);
    }
    const MirrorBall::DirView view = ball.ViewDirection(d);
    Eigen::Vector2d exact_px, fast_px;
    double alpha;
    const bool fast_ok = table.PhotoPixel(d, &fast_px, &alpha);
    const bool exact_ok =
        view.visibility == Visibility::kVisible && camera.PixelFromRay(view.ray_in_cam, &exact_px);
    if (std::abs(alpha - ball.angular_radius_rad()) < kRimRoundOffRad) continue;
    EXPECT_EQ(fast_ok, exact_ok) << "eps " << ball.eps() << " alpha " << alpha;
    if (!fast_ok || !exact_ok) continue;
    stats.max_px = std::max(stats.max_px, (fast_px - exact_px).norm());
    ++stats.compared;
  }
  return stats;
}

TEST(ForwardMapTableTest, MatchesTheExactForwardMapForEveryEps) {
  for (double eps : {1e-5, 1e-3, 0.02, 0.1, 0.3, 0.6, 0.9, 0.99, MirrorBall::kMaxEps}) {
    // A camera that images the ball with the stated radius, on axis and off.
    const double gamma = std::asin(eps);
    const double f = kImageRadiusPx / std::tan(gamma);
    for (double off_deg : {0.0, 20.0}) {
      const double off = off_deg * M_PI / 180.0;
      if (gamma + off >= 0.49 * M_PI) continue;  // the ball must be in front of the camera
      const Camera camera(12000, 12000, f, f, 5999.5, 5999.5);
      const MirrorBall ball(Eigen::Vector3d(std::sin(off), 0.0, std::cos(off)), eps);
      const Stats s = Compare(camera, ball, 7);
      std::cout << "eps " << eps << " off " << off_deg << ": max " << s.max_px << " px over "
                << s.compared << "\n";
      EXPECT_GT(s.compared, 15000);
      EXPECT_LE(s.max_px, ForwardMapTable::kMaxErrorPx) << "eps " << eps << " off " << off_deg;
    }
  }
}

TEST(ForwardMapTableTest, MatchesTheExactForwardMapWithDistortion) {
  const double eps = 0.1;
  const Camera camera(4000, 3000, 3000, 3010, 2010.3, 1490.8, {-0.12, 0.03, 1e-3, -5e-4, 0.0});
  const MirrorBall ball(Eigen::Vector3d(0.2, -0.1, 1.0), eps);
  const Stats s = Compare(camera, ball, 11);
  std::cout << "with distortion: max " << s.max_px << " px over " << s.compared << "\n";
  EXPECT_GT(s.compared, 15000);
  EXPECT_LE(s.max_px, ForwardMapTable::kMaxErrorPx);
}

TEST(ForwardMapTableTest, SinViewAngleHitsTheEndsExactly) {
  const Camera camera(1000, 1000, 1000, 1000, 499.5, 499.5);
  const MirrorBall ball(Eigen::Vector3d::UnitZ(), 0.25);
  const ForwardMapTable table(camera, ball);
  // The rim reflects grazing rays: beta = asin(eps); the centre: beta = 0.
  EXPECT_NEAR(table.SinViewAngle(ball.angular_radius_rad()), 0.25, 1e-15);
  EXPECT_EQ(table.SinViewAngle(M_PI), 0.0);
}

}  // namespace
}  // namespace mb
