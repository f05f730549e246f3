#include "core/camera.h"

#include <random>

#include <gtest/gtest.h>
#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

namespace mb {
namespace {

// Round trips are limited by the undistortion tolerance (1e-13 normalised)
// times the focal length (~1e3 px), plus double round-off.
constexpr double kRoundTripTolPx = 1e-8;
// OpenCV's own projectPoints works in double; its result should agree to
// round-off on pixel coordinates of magnitude ~1e3.
constexpr double kOpenCvAgreementTolPx = 1e-9;
// Ray round trips: the undistortion tolerance (1e-13 normalised) divided by
// the smallest slope of the distortion map near its fold-over, with margin.
constexpr double kRayRoundTripTolRad = 1e-9;

Camera TestCamera(const std::array<double, 5>& dist) {
  return Camera(1920, 1080, 1500.0, 1490.0, 955.3, 541.7, dist);
}

TEST(CameraTest, PixelRayRoundTripWithoutDistortion) {
  const Camera cam = TestCamera({0, 0, 0, 0, 0});
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> ux(-0.5, 1919.5), uy(-0.5, 1079.5);
  for (int i = 0; i < 2000; ++i) {
    const Eigen::Vector2d px(ux(rng), uy(rng));
    Eigen::Vector3d ray;
    ASSERT_TRUE(cam.RayFromPixel(px, &ray));
    EXPECT_NEAR(ray.norm(), 1.0, 1e-15);
    Eigen::Vector2d back;
    ASSERT_TRUE(cam.PixelFromRay(ray, &back));
    EXPECT_NEAR((back - px).norm(), 0.0, kRoundTripTolPx);
  }
}

class CameraDistortionTest : public ::testing::TestWithParam<std::array<double, 5>> {};

TEST_P(CameraDistortionTest, PixelRayRoundTrip) {
  const Camera cam = TestCamera(GetParam());
  std::mt19937 rng(2);
  std::uniform_real_distribution<double> ux(-0.5, 1919.5), uy(-0.5, 1079.5);
  int checked = 0;
  for (int i = 0; i < 2000; ++i) {
    const Eigen::Vector2d px(ux(rng), uy(rng));
    Eigen::Vector3d ray;
    if (!cam.RayFromPixel(px, &ray)) continue;  // beyond the fold-over radius
    ++checked;
    Eigen::Vector2d back;
    ASSERT_TRUE(cam.PixelFromRay(ray, &back));
    EXPECT_NEAR((back - px).norm(), 0.0, kRoundTripTolPx) << px.transpose();
  }
  // The whole frame of a realistic lens is inside the fold-over radius.
  EXPECT_EQ(checked, 2000);
}

TEST_P(CameraDistortionTest, ProjectionAgreesWithOpenCv) {
  const Camera cam = TestCamera(GetParam());
  const auto d = GetParam();
  cv::Mat k = (cv::Mat_<double>(3, 3) << cam.fx(), 0, cam.cx(), 0, cam.fy(), cam.cy(), 0, 0, 1);
  cv::Mat dist = (cv::Mat_<double>(1, 5) << d[0], d[1], d[2], d[3], d[4]);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> uxy(-0.6, 0.6);
  std::vector<cv::Point3d> points;
  for (int i = 0; i < 500; ++i) points.emplace_back(uxy(rng), uxy(rng) * 0.6, 1.0);
  std::vector<cv::Point2d> projected;
  cv::projectPoints(points, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), k, dist, projected);
  for (size_t i = 0; i < points.size(); ++i) {
    Eigen::Vector2d px;
    ASSERT_TRUE(cam.PixelFromRay({points[i].x, points[i].y, points[i].z}, &px));
    EXPECT_NEAR(px.x(), projected[i].x, kOpenCvAgreementTolPx);
    EXPECT_NEAR(px.y(), projected[i].y, kOpenCvAgreementTolPx);
  }
}

INSTANTIATE_TEST_SUITE_P(Lenses, CameraDistortionTest,
                         ::testing::Values(std::array<double, 5>{-0.1, 0.0, 0.0, 0.0, 0.0},
                                           std::array<double, 5>{0.08, -0.02, 0.0, 0.0, 0.0},
                                           std::array<double, 5>{-0.28, 0.09, 0.001, -0.0015,
                                                                 -0.01},
                                           std::array<double, 5>{0.0, 0.0, 0.002, 0.001, 0.0}));

TEST(CameraTest, FoldOverRadiusRejectsRaysBeyondIt) {
  // r (1 + k1 r^2) with k1 = -0.25 peaks at r = 1/sqrt(3 * 0.25) = 1.1547.
  const Camera cam(1000, 1000, 500, 500, 500, 500, {-0.25, 0, 0, 0, 0});
  EXPECT_NEAR(cam.max_normalized_radius(), 1.0 / std::sqrt(0.75), 1e-9);
  Eigen::Vector2d px;
  EXPECT_TRUE(cam.PixelFromRay({1.1, 0.0, 1.0}, &px));
  EXPECT_FALSE(cam.PixelFromRay({1.2, 0.0, 1.0}, &px));
}

// Tangential terms make some directions fold over before the radial part
// does; two rays then share a pixel and undistortion can return the wrong one
// (found by fuzz/fuzz_targets.cc: 0.037 rad off). Inside the reported radius
// every ray must come back as itself.
TEST(CameraTest, TangentialTermsFoldSoonerAndRoundTripsHoldInside) {
  const std::array<double, 5> dist{-0.45, 0.05, 0.01, -0.008, 0.0};
  const Camera cam(2000, 2000, 800, 800, 1000, 1000, dist);
  const Camera radial_only(2000, 2000, 800, 800, 1000, 1000, {dist[0], dist[1], 0, 0, dist[4]});
  EXPECT_LT(cam.max_normalized_radius(), radial_only.max_normalized_radius());
  // Polar grid out to just inside the reported radius.
  double worst_rad = 0.0;
  for (int i = 1; i <= 200; ++i) {
    const double r = cam.max_normalized_radius() * (1.0 - 1e-3) * i / 200.0;
    for (int k = 0; k < 360; ++k) {
      const double phi = 2.0 * M_PI * k / 360.0;
      const Eigen::Vector3d ray(r * std::cos(phi), r * std::sin(phi), 1.0);
      Eigen::Vector2d px;
      ASSERT_TRUE(cam.PixelFromRay(ray, &px));
      Eigen::Vector3d back;
      ASSERT_TRUE(cam.RayFromPixel(px, &back)) << "r " << r << " phi " << phi;
      const Eigen::Vector3d u = ray.normalized();
      worst_rad = std::max(worst_rad, std::atan2(u.cross(back).norm(), u.dot(back)));
    }
  }
  EXPECT_LT(worst_rad, kRayRoundTripTolRad);
}

TEST(CameraTest, RaysBehindTheCameraAreNotImaged) {
  const Camera cam = TestCamera({0, 0, 0, 0, 0});
  Eigen::Vector2d px;
  EXPECT_FALSE(cam.PixelFromRay({0.0, 0.0, -1.0}, &px));
  EXPECT_FALSE(cam.PixelFromRay({1.0, 0.0, 0.0}, &px));
}

TEST(CameraTest, PrincipalPointIsTheOpticalAxis) {
  const Camera cam = TestCamera({-0.2, 0.05, 0.001, 0.001, 0.0});
  Eigen::Vector3d ray;
  ASSERT_TRUE(cam.RayFromPixel({cam.cx(), cam.cy()}, &ray));
  EXPECT_NEAR((ray - Eigen::Vector3d::UnitZ()).norm(), 0.0, 1e-15);
}

TEST(CameraTest, FieldOfViewConstructor) {
  const Camera cam = Camera::FromHorizontalFov(2000, 1000, 90.0);
  EXPECT_NEAR(cam.fx(), 1000.0, 1e-9);
  Eigen::Vector2d px;
  ASSERT_TRUE(cam.PixelFromRay({1.0, 0.0, 1.0}, &px));  // 45 degrees right
  EXPECT_NEAR(px.x(), cam.cx() + 1000.0, 1e-9);
}

TEST(CameraTest, ValidationNamesTheProblem) {
  EXPECT_NE(Camera::ValidationError(0, 10, 1, 1, 0, 0, {}).find("size"), std::string::npos);
  EXPECT_NE(Camera::ValidationError(10, 10, -1, 1, 0, 0, {}).find("focal"), std::string::npos);
  EXPECT_NE(Camera::ValidationError(10, 10, 1, 1, NAN, 0, {}).find("principal"), std::string::npos);
  EXPECT_TRUE(Camera::ValidationError(10, 10, 1, 1, 0, 0, {}).empty());
}

TEST(CameraTest, LargeImageCoordinatesKeepPrecision) {
  // 100-megapixel frame, f = 1e4 px: double keeps the round trip far below
  // a pixel (float32 would not: its spacing at 1e4 is 1e-3 px).
  const Camera cam(12000, 8000, 1e4, 1e4, 5999.5, 3999.5, {-0.05, 0.01, 0, 0, 0});
  const Eigen::Vector2d px(11999.25, 7999.75);
  Eigen::Vector3d ray;
  ASSERT_TRUE(cam.RayFromPixel(px, &ray));
  Eigen::Vector2d back;
  ASSERT_TRUE(cam.PixelFromRay(ray, &back));
  EXPECT_NEAR((back - px).norm(), 0.0, kRoundTripTolPx * 10);
}

}  // namespace
}  // namespace mb
