#include "core/outline.h"

#include <cmath>

#include <gtest/gtest.h>

namespace mb {
namespace {

// Conic coefficients of pixel magnitude ~1e3 evaluated in double.
constexpr double kAlgebraicTol = 1e-9;

TEST(OutlineTest, OnAxisBallIsACircleOfRadiusFTanGamma) {
  const Camera cam(1000, 1000, 800, 800, 499.5, 499.5);
  const MirrorBall ball(Eigen::Vector3d::UnitZ(), 0.2);
  const auto e = OutlineEllipse(cam, ball);
  ASSERT_TRUE(e.has_value());
  const double expected = 800 * std::tan(std::asin(0.2));
  EXPECT_NEAR(e->semi_major_px, expected, 1e-9);
  EXPECT_NEAR(e->semi_minor_px, expected, 1e-9);
  EXPECT_NEAR((e->center_px - Eigen::Vector2d(499.5, 499.5)).norm(), 0.0, 1e-9);
}

TEST(OutlineTest, OffAxisOutlineRaysLieOnTheEllipseAndMajorAxisPointsAtPrincipalPoint) {
  const Camera cam(1600, 1200, 700, 700, 801.0, 598.0);
  const MirrorBall ball(Eigen::Vector3d(0.5, 0.3, 1.0), 0.15);
  const auto e = OutlineEllipse(cam, ball);
  ASSERT_TRUE(e.has_value());
  EXPECT_GT(e->semi_major_px, e->semi_minor_px * 1.02);
  // Every ray on the cone projects onto the ellipse.
  const double gamma = std::asin(ball.eps());
  for (int i = 0; i < 360; ++i) {
    const double phi = i * M_PI / 180.0;
    const Eigen::Vector3d ray =
        std::cos(gamma) * ball.axis_in_cam() +
        std::sin(gamma) * (std::cos(phi) * ball.e1() + std::sin(phi) * ball.e2());
    Eigen::Vector2d px;
    ASSERT_TRUE(cam.PixelFromRay(ray, &px));
    EXPECT_NEAR(EllipseAlgebraicDistance(*e, px), 0.0, kAlgebraicTol);
  }
  // The major axis is radial from the principal point.
  const Eigen::Vector2d radial = (e->center_px - Eigen::Vector2d(cam.cx(), cam.cy())).normalized();
  const double t = e->angle_deg * M_PI / 180.0;
  EXPECT_NEAR(std::abs(radial.dot(Eigen::Vector2d(std::cos(t), std::sin(t)))), 1.0, 1e-12);
}

TEST(OutlineTest, ConeReachingTheImagePlaneIsNotAnEllipse) {
  const Camera cam(1000, 1000, 500, 500, 500, 500);
  const MirrorBall ball(Eigen::Vector3d(1.0, 0.0, 0.3), 0.5);
  EXPECT_FALSE(OutlineEllipse(cam, ball).has_value());
}

}  // namespace
}  // namespace mb
