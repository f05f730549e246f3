// The reflectance correction against renders with known truth: a ball of a
// known reflectance in a constant environment, unwrapped and divided by the
// same reflectance model, gives back the constant.

#include <algorithm>
#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "core/reflectance.h"
#include "mapgen/projection.h"
#include "mapgen/reflectance_correction.h"
#include "mapgen/unwrap.h"
#include "synth/render.h"
#include "synth/scene.h"

namespace mb {
namespace {

// The render's box filter and the unwrap's filter both average reflectance
// over a pixel. The outermost photo pixels mix the ball with the black
// background, so a rim band is excluded: near the outline a photo distance d
// spans about 2 sqrt(2 d / R) rad of directions, i.e. 25 deg for the last
// 2 px of this ball of radius R = 88 px.
constexpr double kRelTol = 0.005;
constexpr double kRimBandDeg = 25.0;

struct Stats {
  double median = 0, p99 = 0;
  int count = 0;
};

Stats RelativeError(const synth::ReflectanceSpec& spec, const Reflectance& correction) {
  synth::Scene scene;
  scene.image.width_px = scene.image.height_px = 200;
  scene.camera.fx_px = scene.camera.fy_px = 700.0;
  scene.camera.cx_px = scene.camera.cy_px = 99.5;
  scene.ball.center_in_cam = Eigen::Vector3d(0.0, 0.0, 8.0);
  scene.env.source = synth::EnvSource::kConstant;
  scene.env.constant_rgb = Eigen::Vector3d(1.0, 0.5, 0.25);
  scene.background.kind = synth::BackgroundKind::kConstant;
  scene.reflectance = spec;
  scene.sensor.bits = 32;
  scene.render.supersample = 2;
  const synth::RenderResult render = synth::Render(scene);
  const Camera camera = synth::MakeCamera(scene);
  const MirrorBall ball = MirrorBall::FromCenter(scene.ball.center_in_cam, 1.0);
  const LatLongProjection latlong(128, 64);
  UnwrapOptions options;
  options.rim_band_deg = kRimBandDeg;
  options.filter = SampleFilter::kBilinear;
  Image map = UnwrapBall(render.radiance, camera, ball, latlong, options);
  CorrectReflectance(latlong, options.rotation, ball, correction, &map);
  std::vector<double> errors;
  for (int y = 0; y < map.height; ++y) {
    for (int x = 0; x < map.width; ++x) {
      if (map.at(x, y, 3) != 1.0f) continue;
      for (int c = 0; c < 3; ++c) {
        errors.push_back(std::abs(map.at(x, y, c) / scene.env.constant_rgb[c] - 1.0));
      }
    }
  }
  Stats s;
  s.count = static_cast<int>(errors.size());
  if (errors.empty()) return s;
  std::sort(errors.begin(), errors.end());
  s.median = errors[errors.size() / 2];
  s.p99 = errors[errors.size() * 99 / 100];
  return s;
}

TEST(ReflectanceCorrection, FresnelBallInAConstantWorldComesBackConstant) {
  synth::ReflectanceSpec spec;
  spec.model = synth::ReflectanceModel::kFresnel;
  Reflectance correction;
  ASSERT_TRUE(Reflectance::Parse("fresnel:3.17,3.3", &correction, nullptr));
  const Stats s = RelativeError(spec, correction);
  ASSERT_GT(s.count, 3000);
  EXPECT_LE(s.median, kRelTol);
  EXPECT_LE(s.p99, 4 * kRelTol);
}

TEST(ReflectanceCorrection, ConstantReflectance) {
  synth::ReflectanceSpec spec;
  spec.model = synth::ReflectanceModel::kConstant;
  spec.value = 0.6;
  Reflectance correction;
  ASSERT_TRUE(Reflectance::Parse("constant:0.6", &correction, nullptr));
  const Stats s = RelativeError(spec, correction);
  ASSERT_GT(s.count, 3000);
  EXPECT_LE(s.p99, 1e-5);
}

TEST(ReflectanceCorrection, WithoutCorrectionTheMapIsDarker) {
  // The same Fresnel ball, uncorrected: the map shows about 0.55-0.6 of the
  // environment, i.e. the correction above does real work.
  synth::ReflectanceSpec spec;
  spec.model = synth::ReflectanceModel::kFresnel;
  const Stats s = RelativeError(spec, Reflectance{});
  EXPECT_GT(s.median, 0.3);
}

}  // namespace
}  // namespace mb
