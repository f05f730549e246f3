// End-to-end accuracy against renders with known truth: the renderer traces
// its own rays (synth/), the pipeline unwraps with the exact finite-distance
// geometry (mapgen/unwrap.h, core/mirror_ball.h), and a direction-coded
// environment gives the misregistration of every map texel in degrees.

#include <algorithm>
#include <cmath>
#include <iostream>
#include <vector>

#include <gtest/gtest.h>

#include "core/frames.h"
#include "mapgen/projection.h"
#include "mapgen/unwrap.h"
#include "synth/render.h"
#include "synth/scene.h"

namespace mb {
namespace {

struct Case {
  double distance_over_radius;
  double off_axis_deg;
  double image_radius_px;
};

struct Errors {
  double median_deg = 0, p95_deg = 0, max_deg = 0;
  int count = 0;
};

double Percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[static_cast<size_t>(q * (v.size() - 1))];
}

// Renders the case and unwraps it with the given mapping into a 1024 x 512
// lat-long; returns the misregistration outside the rim band.
Errors Measure(const Case& c, BallMapping mapping, double rim_band_deg) {
  const double eps = 1.0 / c.distance_over_radius;
  const double gamma = std::asin(eps);
  // Focal length that gives the ball the requested image radius.
  const double f = c.image_radius_px / std::tan(gamma);
  const double off = c.off_axis_deg * M_PI / 180.0;
  const int size = static_cast<int>(2.0 * c.image_radius_px * 1.2 + 2 * f * std::tan(off)) / 2 * 2;
  synth::Scene scene;
  scene.image.width_px = size;
  scene.image.height_px = static_cast<int>(2.5 * c.image_radius_px);
  scene.camera.fx_px = scene.camera.fy_px = f;
  // Principal point on the left so that an off-axis ball sits to the right.
  scene.camera.cx_px = c.off_axis_deg > 0 ? 1.2 * c.image_radius_px : 0.5 * (size - 1);
  scene.camera.cy_px = 0.5 * (scene.image.height_px - 1);
  const double distance = c.distance_over_radius;  // radius 1
  scene.ball.center_in_cam = distance * Eigen::Vector3d(std::sin(off), 0.0, std::cos(off));
  scene.ball.radius = 1.0;
  scene.env.source = synth::EnvSource::kDirection;
  scene.background.kind = synth::BackgroundKind::kConstant;
  scene.sensor.exposure_times_s = {1.0};
  scene.sensor.bits = 32;
  scene.render.supersample = 2;
  const synth::RenderResult render = synth::Render(scene);

  const Camera camera = synth::MakeCamera(scene);
  const MirrorBall ball = MirrorBall::FromCenter(scene.ball.center_in_cam, 1.0);
  const LatLongProjection latlong(1024, 512);
  UnwrapOptions options;
  options.mapping = mapping;
  options.rim_band_deg = rim_band_deg;
  const Image map = UnwrapBall(render.radiance, camera, ball, latlong, options);

  // Directions within the rim band of the truth are excluded for both
  // mappings, so that they are compared on the same set.
  const Eigen::Vector3d axis_in_world = WorldFromCam() * ball.axis_in_cam();
  const double min_angle = gamma + rim_band_deg * M_PI / 180.0;
  std::vector<double> errors;
  for (int y = 0; y < map.height; ++y) {
    for (int x = 0; x < map.width; ++x) {
      if (map.at(x, y, 3) != 1.0f) continue;
      Eigen::Vector3d dir;
      latlong.DirFromPixel({double(x), double(y)}, &dir);
      if (std::acos(std::clamp(dir.dot(axis_in_world), -1.0, 1.0)) < min_angle) continue;
      const Eigen::Vector3d coded(2.0 * map.at(x, y, 0) - 1.0, 2.0 * map.at(x, y, 1) - 1.0,
                                  2.0 * map.at(x, y, 2) - 1.0);
      errors.push_back(
          std::atan2(coded.normalized().cross(dir).norm(), coded.normalized().dot(dir)) * 180.0 /
          M_PI);
    }
  }
  Errors e;
  e.count = static_cast<int>(errors.size());
  if (errors.empty()) return e;
  e.median_deg = Percentile(errors, 0.5);
  e.p95_deg = Percentile(errors, 0.95);
  e.max_deg = Percentile(errors, 1.0);
  return e;
}

class AccuracyTest : public ::testing::TestWithParam<Case> {};

// Issue targets (mapgen): median <= 0.05 deg and 95th percentile <= 0.25 deg
// outside a 3-degree rim band, ball radius >= 300 px, lat-long width 1024.
constexpr double kMedianTargetDeg = 0.05;
constexpr double kP95TargetDeg = 0.25;
constexpr double kRimBandDeg = 3.0;

TEST_P(AccuracyTest, DirectionCodedRenderUnwrapsToTheTrueDirections) {
  const Case c = GetParam();
  const Errors exact = Measure(c, BallMapping::kFiniteDistance, kRimBandDeg);
  std::cout << "D/r " << c.distance_over_radius << ", " << c.off_axis_deg
            << " deg off axis: exact median " << exact.median_deg << " p95 " << exact.p95_deg
            << " max " << exact.max_deg << " deg over " << exact.count << " texels\n";
  ASSERT_GT(exact.count, 100000);
  EXPECT_LE(exact.median_deg, kMedianTargetDeg);
  EXPECT_LE(exact.p95_deg, kP95TargetDeg);
}

INSTANTIATE_TEST_SUITE_P(Distances, AccuracyTest,
                         ::testing::Values(Case{3, 0, 300}, Case{10, 0, 300}, Case{50, 0, 300},
                                           Case{200, 0, 300}, Case{3, 25, 300}, Case{10, 25, 300}));

class OrthographicTest : public ::testing::TestWithParam<Case> {};

TEST_P(OrthographicTest, TheOrthographicMappingIsFarWorseAtFiniteDistance) {
  // What other tools do, on the same render: docs/conventions.md, why a finite distance quotes a
  // mean of 3.6 deg at D/r = 10 on axis (over the ball's image; this median is over the sphere of
  // directions) and far worse off axis.
  const Case c = GetParam();
  const Errors ortho = Measure(c, BallMapping::kOrthographic, kRimBandDeg);
  std::cout << "D/r " << c.distance_over_radius << ", " << c.off_axis_deg
            << " deg off axis: orthographic median " << ortho.median_deg << " p95 " << ortho.p95_deg
            << " deg\n";
  constexpr double kAtLeastDeg = 2.0;  // 40 times the exact mapping's target
  EXPECT_GT(ortho.median_deg, kAtLeastDeg);
}

INSTANTIATE_TEST_SUITE_P(Distances, OrthographicTest,
                         ::testing::Values(Case{10, 0, 300}, Case{10, 25, 300}));

}  // namespace
}  // namespace mb
