// Radiometric accuracy on real environments: a mirror ball rendered in a real
// HDRI (synth/, its own ray tracer, float linear output) is unwrapped with the
// true calibration and compared with the truth environment by the validator
// (validate/map_validation.h ValidateMap: relative luminance error, weighted by solid
// angle, truth filtered over each map texel's footprint).
//
// Compared directions: those the map holds validly (A = 1: not the blind
// cone, not outside the photo, not in the rim band of mapgen's rule) and
// that are not under-sampled, i.e. whose texel's footprint covers at least
// one photo pixel (density channel D times the texel's solid angle >= 1).
// Elsewhere the map interpolates between photo pixels and cannot hold the
// texel-filtered truth (the photo is softer than the map there).
//
// The orthographic mapping (what other tools assume) is measured on the same
// input and the same directions, to show the gain.

#include <cmath>
#include <iostream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "core/mirror_ball.h"
#include "mapgen/projection.h"
#include "mapgen/unwrap.h"
#include "synth/render.h"
#include "synth/scene.h"
#include "validate/map_validation.h"

namespace mb {
namespace {

// Issue target (mapgen): median relative radiance error <= 2 % where the map
// is not under-sampled.
constexpr double kMedianTarget = 0.02;
// Texels whose footprint holds fewer photo pixels are under-sampled.
constexpr double kMinPhotoPixelsPerTexel = 1.0;

struct Case {
  std::string env;  // file in tests/data/hdri
  double image_radius_px;
  double distance_over_radius;
  double off_axis_deg;
  int supersample = 3;  // of the render
};

void PrintTo(const Case& c, std::ostream* os) {
  *os << c.env << ", ball radius " << c.image_radius_px << " px, D/r " << c.distance_over_radius
      << ", " << c.off_axis_deg << " deg off axis";
}

struct Measured {
  double exact_median = NAN, exact_p95 = NAN;
  double ortho_median = NAN, ortho_p95 = NAN;
  double compared_fraction = 0.0;  // of the sphere
  double rim_band_deg = 0.0;
};

// The ball of a case in its HDRI, as a real photo shows it (float, linear).
synth::Scene SceneFor(const Case& c) {
  const double eps = 1.0 / c.distance_over_radius;
  const double gamma = std::asin(eps);
  const double f = c.image_radius_px / std::tan(gamma);
  const double off = c.off_axis_deg * M_PI / 180.0;
  const int margin = static_cast<int>(0.1 * c.image_radius_px) + 4;
  synth::Scene scene;
  scene.image.width_px =
      (static_cast<int>(2.0 * c.image_radius_px + 2.0 * f * std::tan(off)) + 2 * margin) / 2 * 2;
  scene.image.height_px = static_cast<int>(2.0 * c.image_radius_px) + 2 * margin;
  scene.camera.fx_px = scene.camera.fy_px = f;
  scene.camera.cx_px =
      c.off_axis_deg > 0 ? c.image_radius_px + margin : 0.5 * (scene.image.width_px - 1);
  scene.camera.cy_px = 0.5 * (scene.image.height_px - 1);
  scene.ball.center_in_cam =
      c.distance_over_radius * Eigen::Vector3d(std::sin(off), 0.0, std::cos(off));
  scene.ball.radius = 1.0;
  scene.env.source = synth::EnvSource::kFile;
  scene.env.file = std::string(MB_TEST_DATA_DIR) + "/hdri/" + c.env;
  scene.background.kind = synth::BackgroundKind::kEnv;  // what a real photo shows
  scene.sensor.exposure_times_s = {1.0};
  scene.sensor.bits = 32;  // float, linear
  scene.render.supersample = c.supersample;
  return scene;
}

// The default lat-long size of `unwrap`: 2.5 x the ball's image radius.
LatLongProjection LatLongFor(const Case& c) {
  const int width = 2 * static_cast<int>(std::lround(1.25 * c.image_radius_px));
  return LatLongProjection(width, width / 2);
}

Measured Measure(const Case& c) {
  const synth::Scene scene = SceneFor(c);
  const synth::RenderResult render = synth::Render(scene);

  const Camera camera = synth::MakeCamera(scene);
  const MirrorBall ball = MirrorBall::FromCenter(scene.ball.center_in_cam, 1.0);
  const LatLongProjection latlong = LatLongFor(c);
  const int width = latlong.width();
  // The rim band `unwrap` uses for a calibration without uncertainty.
  const RimBandChoice rim = RimBandFromFit(camera, ball, 0.0, 0.0);
  UnwrapOptions options;
  options.rim_band_deg = rim.band_deg;
  options.density_channel = true;
  Image exact = UnwrapBall(render.radiance, camera, ball, latlong, options);
  options.mapping = BallMapping::kOrthographic;
  Image ortho = UnwrapBall(render.radiance, camera, ball, latlong, options);

  // Under-sampled texels of the exact map get A = 0 in both maps.
  const std::vector<double> texel_sr = MapPixelSolidAngles(latlong);
  for (int y = 0; y < exact.height; ++y) {
    for (int x = 0; x < exact.width; ++x) {
      const double photo_px = exact.at(x, y, 4) * texel_sr[static_cast<size_t>(y) * width + x];
      const bool keep = exact.at(x, y, 3) == 1.0f && photo_px >= kMinPhotoPixelsPerTexel;
      exact.at(x, y, 3) = keep ? 1.0f : 0.0f;
      ortho.at(x, y, 3) = keep ? 1.0f : 0.0f;
    }
  }
  MapValidationOptions v;
  v.alpha_channel = 3;
  v.rim_band_deg = rim.band_deg;
  const MapValidationResult e =
      ValidateMap(exact, MapType::kLatLong, Eigen::Matrix3d::Identity(), scene, v);
  const MapValidationResult o =
      ValidateMap(ortho, MapType::kLatLong, Eigen::Matrix3d::Identity(), scene, v);
  Measured m;
  m.exact_median = e.relative_error.weighted_median;
  m.exact_p95 = e.relative_error.weighted_p95;
  m.ortho_median = o.relative_error.weighted_median;
  m.ortho_p95 = o.relative_error.weighted_p95;
  m.compared_fraction = e.compared.sphere_fraction;
  m.rim_band_deg = rim.band_deg;
  std::cout << c.env << ", ball radius " << c.image_radius_px << " px, D/r "
            << c.distance_over_radius << ", " << c.off_axis_deg << " deg off axis, lat-long "
            << width << " x " << width / 2 << ", rim band " << rim.band_deg << " deg: compared "
            << 100.0 * m.compared_fraction << " % of the sphere (" << e.compared.pixels
            << " texels); relative error exact median " << 100.0 * m.exact_median << " % (p95 "
            << 100.0 * m.exact_p95 << " %), orthographic median " << 100.0 * m.ortho_median
            << " % (p95 " << 100.0 * m.ortho_p95 << " %); render " << render.stats.seconds
            << " s\n";
  return m;
}

class RadiometricTest : public ::testing::TestWithParam<Case> {};

std::string CaseName(const ::testing::TestParamInfo<Case>& info) {
  const Case& c = info.param;
  return c.env.substr(0, c.env.find('.')) + "_r" + std::to_string(int(c.image_radius_px)) + "_d" +
         std::to_string(int(c.distance_over_radius)) + "_off" + std::to_string(int(c.off_axis_deg));
}

TEST_P(RadiometricTest, RealEnvironmentUnwrapsToTheTrueRadiance) {
  const Measured m = Measure(GetParam());
  // Enough of the sphere to mean something: the ball's front half, roughly.
  EXPECT_GT(m.compared_fraction, 0.1);
  EXPECT_LE(m.exact_median, kMedianTarget);
  // The orthographic mapping misplaces directions by degrees (docs/conventions.md, why a finite
  // distance): on textured environments that is far more radiance error.
  EXPECT_GT(m.ortho_median, 2.0 * m.exact_median);
}

// Small balls keep the test fast (the render dominates); the setting
// (ball radius >= 300 px) is the disabled case below, run once for the report
// with --gtest_also_run_disabled_tests.
INSTANTIATE_TEST_SUITE_P(Hdri, RadiometricTest,
                         ::testing::Values(Case{"studio.exr", 300, 10, 0, 2},
                                           Case{"courtyard.exr", 200, 10, 20, 2}),
                         CaseName);
INSTANTIATE_TEST_SUITE_P(DISABLED_FullSetting, RadiometricTest,
                         ::testing::Values(Case{"studio.exr", 300, 10, 0},
                                           Case{"courtyard.exr", 300, 10, 0},
                                           Case{"studio.exr", 300, 10, 20},
                                           Case{"courtyard.exr", 300, 10, 20},
                                           Case{"courtyard.exr", 300, 3, 0}),
                         CaseName);

// Energy: the solid-angle integral of the map's radiance over every direction
// it holds (A = 1, under-sampled texels included: interpolating between photo
// pixels moves energy between neighbouring texels but keeps it), against the
// truth's over the same directions (validate/map_validation.h).
struct EnergyCase {
  Case c;
  double ratio_tol;  // |energy ratio - 1|, per channel and for the luminance
};

void PrintTo(const EnergyCase& e, std::ostream* os) { PrintTo(e.c, os); }

std::string EnergyCaseName(const ::testing::TestParamInfo<EnergyCase>& info) {
  return CaseName({info.param.c, info.index});
}

class EnergyTest : public ::testing::TestWithParam<EnergyCase> {};

TEST_P(EnergyTest, UnwrappedMapKeepsTheEnergy) {
  const Case& c = GetParam().c;
  const synth::Scene scene = SceneFor(c);
  const synth::RenderResult render = synth::Render(scene);
  const Camera camera = synth::MakeCamera(scene);
  const MirrorBall ball = MirrorBall::FromCenter(scene.ball.center_in_cam, 1.0);
  const LatLongProjection latlong = LatLongFor(c);
  const RimBandChoice rim = RimBandFromFit(camera, ball, 0.0, 0.0);
  UnwrapOptions options;
  options.rim_band_deg = rim.band_deg;
  const Image map = UnwrapBall(render.radiance, camera, ball, latlong, options);
  MapValidationOptions v;
  v.alpha_channel = 3;
  v.rim_band_deg = rim.band_deg;
  const MapValidationResult r =
      ValidateMap(map, MapType::kLatLong, Eigen::Matrix3d::Identity(), scene, v);
  const EnergyStats& e = r.energy;
  std::cout << c.env << ": energy ratio " << e.ratio << " (R " << e.ratio_rgb[0] << ", G "
            << e.ratio_rgb[1] << ", B " << e.ratio_rgb[2] << ") over "
            << 100.0 * e.solid_angle_sr / (4.0 * M_PI) << " % of the sphere; bright ratio "
            << r.bright_energy.ratio << " over " << r.bright_energy.pixels << " texels ("
            << 100.0 * r.bright_energy.truth_energy_fraction
            << " % of the energy); median luminance ratio " << r.luminance_ratio_median << "\n";
  EXPECT_GT(e.solid_angle_sr, 0.1 * 4.0 * M_PI);
  EXPECT_NEAR(e.solid_angle_sr, 4.0 * M_PI * r.compared.sphere_fraction, 1e-9);
  EXPECT_NEAR(e.ratio, 1.0, GetParam().ratio_tol);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(e.ratio_rgb[k], 1.0, GetParam().ratio_tol);
}

// Tolerances from measurements (ball radius 200 px, lat-long 500 x 250, where
// the truth's texels hold the file's energy to 0.05 %):
//  - studio, no point-like source: ratio 1.0014 (R 1.0006, G 1.0022, B 1.0015);
//  - sunrise: the sun is one texel of the 512 x 256 file holding a fifth of
//    the compared energy, about 2 px on the photo. The map spreads it (bright
//    ratio 0.82) and loses 1.7 % of the total: 0.9827 (R 0.9792, G 0.9798,
//    B 0.9903). The render is converged at 4 x 4 samples (8 x 8: 0.9835;
//    2 x 2: 0.972), so that is unwrap's resampling of a 2 px peak. A map
//    clipped at 1000 gives 0.61 (bright ratio 0.09; the median ratio stays
//    1.0001).
constexpr double kDiffuseEnergyTol = 0.005;
constexpr double kPointSunEnergyTol = 0.025;
INSTANTIATE_TEST_SUITE_P(
    Hdri, EnergyTest,
    ::testing::Values(EnergyCase{Case{"sunrise.exr", 200, 10, 0, 4}, kPointSunEnergyTol},
                      EnergyCase{Case{"studio.exr", 200, 10, 0, 2}, kDiffuseEnergyTol}),
    EnergyCaseName);

}  // namespace
}  // namespace mb
