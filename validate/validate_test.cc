#include "pipeline/validate_job.h"
#include "validate/fit_validation.h"
#include "validate/map_validation.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "calibrate/calibration.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/frames.h"
#include "core/image_io.h"
#include "core/map_io.h"
#include "core/mirror_ball.h"
#include "synth/environment.h"
#include "synth/sensor.h"
#include "tests/scratch_dir.h"

namespace mb::synth {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr double kDeg = M_PI / 180.0;

// --- Tolerances -------------------------------------------------------------
// Maps hold float32 values: a relative rounding of 2^-24 per value, a few
// times that after the luminance average and division.
constexpr double kFloatRelTol = 1e-6;  // relative error, fraction
// Directions decoded from float32 RGB: rounding of 6e-8 per component gives
// directions good to ~1e-7 rad = 6e-6 deg.
constexpr double kFloatDirTolDeg = 1e-4;  // degrees
// The lat-long pixel weights are exact cell integrals; the sum is 4 pi to
// rounding over ~1e5 terms.
constexpr double kSolidAngleSumTol = 1e-10;  // relative
// A cap of directions drawn on a map is made of whole pixels: its boundary
// is off by up to half a pixel (0.35 deg on a 512 x 256 lat-long), which
// averages out along the boundary to well below this (as a fraction of the
// sphere; a 20 deg cap is 0.030 of it, the 8.7 deg blind cone + rim 0.0058).
constexpr double kCapFractionTol = 3e-4;  // fraction of the sphere
// The same on the angular map's disc (128 px: 2.8 deg per pixel at the rim).
constexpr double kDiscCapFractionTol = 1.5e-3;  // fraction of the sphere
// Outline residuals against the exact ellipse: the polyline's sagitta
// (< 2e-3 px, validate.cc) and the ellipse formula's rounding.
constexpr double kOutlineExactTolPx = 5e-3;  // px
// A yaw of 2 deg: the error depends on the latitude only, so every quantile
// is the value of one lat-long row; rows of a 512 x 256 map are 0.71 deg
// apart, where the error changes by up to 2 deg * sin(lat) * 0.71 deg * pi /
// 180 = 0.018 deg (at lat 45 deg). The excluded 0.6 % of the sphere near the
// equator (blind cone and rim band, where the error is largest) shifts the
// analytic values by another ~0.004 deg.
constexpr double kRotationStatTolDeg = 0.025;  // degrees
// The max is on the row closest to the equator, 0.35 deg away: 2 cos(0.35 deg).
constexpr double kRotationMaxTolDeg = 1e-3;  // degrees
// Energy integrals of float32 maps against their double truth: relative
// rounding of 2^-24 per value averages out over the sum; the ratio of a map
// to itself is good to a few float ulps.
constexpr double kEnergyRatioTol = 1e-6;  // relative
// Sums of double truth radiance times the pixel weights over ~1e5 pixels.
constexpr double kEnergySumTol = 1e-10;  // relative
// The sky's sun disc keeps its energy to 0.3 % when sampled at its footprint
// (synth/environment.h); the validator's truth samples it per texel.
constexpr double kSunEnergyTol = 5e-3;  // relative to the sun's energy

// An on-axis ball at 10 radii (eps 0.1, blind cone 5.74 deg), 50 px in
// radius on a 256 x 256 photo: fully inside the frame.
Scene OnAxisScene() {
  Scene s;
  s.image.width_px = 256;
  s.image.height_px = 256;
  s.camera.fx_px = s.camera.fy_px = 500.0;
  s.camera.cx_px = s.camera.cy_px = 127.5;
  s.ball.center_in_cam = Eigen::Vector3d(0.0, 0.0, 10.0);
  s.ball.radius = 1.0;
  s.env.source = EnvSource::kDirection;
  return s;
}

// An off-axis ball (8.2 deg from the optical axis): an elongated outline.
Scene OffAxisScene() {
  Scene s = OnAxisScene();
  s.ball.center_in_cam = Eigen::Vector3d(1.2, -0.8, 10.0);
  return s;
}

std::string TestDir() { return ::mb::testing::FreshTempDir("validate"); }

void WriteText(const std::string& path, const std::string& text) { std::ofstream(path) << text; }

double CapFraction(double radius_rad) { return 0.5 * (1.0 - std::cos(radius_rad)); }

// A direction-coded map computed here, independently of the validator: for
// each pixel the direction in the env frame, optionally turned by
// `env_error` (an error injected in the env frame), coded as
// 0.5 (d + 1) times `gain(d_cam)`. Alpha 1 everywhere.
template <typename GainFn>
Image DirectionCodedMap(const MapProjection& proj, const Scene& s,
                        const Eigen::Matrix3d& output_from_world, const Eigen::Matrix3d& env_error,
                        const GainFn& gain) {
  Image map(proj.width(), proj.height(), 4);
  const Eigen::Matrix3d env_from_world = s.env.rotation.EnvFromWorld();
  for (int y = 0; y < proj.height(); ++y) {
    for (int x = 0; x < proj.width(); ++x) {
      Eigen::Vector3d d_out;
      if (!proj.DirFromPixel(Eigen::Vector2d(x, y), &d_out)) continue;
      const Eigen::Vector3d d_world = output_from_world.transpose() * d_out;
      const Eigen::Vector3d d_env = env_error * env_from_world * d_world;
      const Eigen::Vector3d rgb =
          gain(WorldFromCam() * d_world) * 0.5 * (d_env + Eigen::Vector3d::Ones());
      for (int c = 0; c < 3; ++c) map.at(x, y, c) = static_cast<float>(rgb[c]);
      map.at(x, y, 3) = 1.0f;
    }
  }
  return map;
}

double Unit(const Eigen::Vector3d&) { return 1.0; }

MapValidationOptions WithAlpha() {
  MapValidationOptions o;
  o.alpha_channel = 3;
  return o;
}

// ---------------------------------------------------------------------------
// Pixel solid angles.

TEST(MapPixelSolidAnglesTest, SumToTheSphere) {
  for (const MapType type : {MapType::kLatLong, MapType::kCube, MapType::kCubeHorizontalCross,
                             MapType::kCubeVerticalCross, MapType::kAngular, MapType::kSphere}) {
    const auto proj = MakeProjection(type, 24);
    double sum = 0.0;
    for (double w : MapPixelSolidAngles(*proj)) sum += w;
    EXPECT_NEAR(sum, 4.0 * M_PI, 4.0 * M_PI * kSolidAngleSumTol) << MapTypeName(type);
  }
}

TEST(MapPixelSolidAnglesTest, CapsHaveTheirSolidAngle) {
  // Pixels within 60 deg of a direction carry the cap's solid angle,
  // 2 pi (1 - cos 60 deg), on every projection (the disc maps' weights are
  // not exact cell integrals: this checks their Jacobians).
  const Eigen::Vector3d centre = Eigen::Vector3d(0.3, 0.4, 0.8).normalized();
  for (const MapType type :
       {MapType::kLatLong, MapType::kCube, MapType::kAngular, MapType::kSphere}) {
    const auto proj = MakeProjection(type, 128);
    const std::vector<double> w = MapPixelSolidAngles(*proj);
    double cap = 0.0;
    for (int y = 0; y < proj->height(); ++y) {
      for (int x = 0; x < proj->width(); ++x) {
        Eigen::Vector3d d;
        if (proj->DirFromPixel(Eigen::Vector2d(x, y), &d) && d.dot(centre) > std::cos(60 * kDeg)) {
          cap += w[static_cast<size_t>(y) * proj->width() + x];
        }
      }
    }
    EXPECT_NEAR(cap / (4.0 * M_PI), CapFraction(60 * kDeg), kDiscCapFractionTol)
        << MapTypeName(type);
  }
}

// ---------------------------------------------------------------------------
// Maps.

// The exact truth, computed here per pixel (direction code, Fresnel
// reflectance from the incidence angle of core's 1-D relation, rotated env
// and output frames): zero error, full coverage, and the truth's blind cone
// and rim band removed from the comparison with their solid angles.
TEST(ValidateMapTest, ExactTruthMapHasNoErrorAndFullCoverage) {
  Scene s = OnAxisScene();
  s.reflectance.model = ReflectanceModel::kFresnel;
  s.env.rotation.yaw_deg = 10.0;
  s.env.rotation.pitch_deg = 5.0;
  const Eigen::Matrix3d output_from_world = RotationFromYawPitchRoll(30.0, 0.0, 0.0);
  const double eps = 0.1;
  auto fresnel = [&](const Eigen::Vector3d& d_cam) {
    const double alpha = std::atan2(d_cam.cross(Eigen::Vector3d::UnitZ()).norm(), d_cam.z());
    double theta = M_PI_2;  // grazing in the blind cone
    IncidenceFromReflectionAngle(alpha, eps, &theta);
    return ConductorFresnel(std::cos(theta), s.reflectance.n, s.reflectance.k);
  };
  const LatLongProjection proj(512, 256);
  const Image map =
      DirectionCodedMap(proj, s, output_from_world, Eigen::Matrix3d::Identity(), fresnel);
  const MapValidationResult r =
      ValidateMap(map, MapType::kLatLong, output_from_world, s, WithAlpha());

  EXPECT_NEAR(r.total_solid_angle_sr, 4.0 * M_PI, 4.0 * M_PI * kSolidAngleSumTol);
  EXPECT_DOUBLE_EQ(r.coverage_fraction, 1.0);
  EXPECT_DOUBLE_EQ(r.shown_coverage_fraction, 1.0);
  const double blind = std::asin(eps), rim = blind + 3.0 * kDeg;
  EXPECT_NEAR(r.blind_cone_half_angle_deg, blind / kDeg, 1e-12);
  EXPECT_NEAR(r.blind_cone.sphere_fraction, CapFraction(blind), kCapFractionTol);
  EXPECT_NEAR(r.rim_band.sphere_fraction, CapFraction(rim) - CapFraction(blind), kCapFractionTol);
  EXPECT_EQ(r.outside_photo.pixels, 0);
  EXPECT_EQ(r.map_invalid.pixels, 0);
  EXPECT_EQ(r.no_direction.pixels, 0);
  EXPECT_NEAR(r.compared.sphere_fraction, 1.0 - CapFraction(rim), kCapFractionTol);
  EXPECT_NEAR(r.claimed_unseen_fraction, r.blind_cone.sphere_fraction, 1e-15);
  EXPECT_LT(r.relative_error.max, kFloatRelTol);
  EXPECT_LT(r.relative_error.weighted_mean, kFloatRelTol);
  EXPECT_NEAR(r.luminance_ratio_median, 1.0, kFloatRelTol);
  EXPECT_GT(r.log_psnr_db, 120.0);  // RMSE below 1.6e-5 stops
  ASSERT_TRUE(r.geometric_available);
  EXPECT_LT(r.geometric_error_deg.max, kFloatDirTolDeg);
  EXPECT_EQ(r.undecodable_pixels, 0);
  std::cout << "exact: compared " << r.compared.sphere_fraction << " (expected "
            << 1.0 - CapFraction(rim) << "), blind " << r.blind_cone.sphere_fraction << " ("
            << CapFraction(blind) << "), max rel " << r.relative_error.max << ", max geo "
            << r.geometric_error_deg.max << " deg\n";
}

// A smooth sky evaluated here by point sampling: the validator's footprint
// filter changes a smooth environment only to second order.
TEST(ValidateMapTest, SmoothSkyMatchesPointSampledTruth) {
  Scene s = OnAxisScene();
  s.env.source = EnvSource::kSky;
  // No sun: a black sun 0.001 deg wide (filtered, the sun keeps its energy,
  // which a point sample misses; its filtered weight here is ~1e-7).
  s.env.sky.sun_rgb = Eigen::Vector3d::Zero();
  s.env.sky.sun_diameter_deg = 1e-3;
  s.reflectance.value = 0.6;
  const Environment env = Environment::Create(s.env);
  const LatLongProjection proj(256, 128);
  Image map(256, 128, 3);
  for (int y = 0; y < 128; ++y) {
    for (int x = 0; x < 256; ++x) {
      Eigen::Vector3d d;
      proj.DirFromPixel(Eigen::Vector2d(x, y), &d);
      const Eigen::Vector3f v = 0.6f * env.Lookup(d, 0.0);
      for (int c = 0; c < 3; ++c) map.at(x, y, c) = v[c];
    }
  }
  const MapValidationResult r =
      ValidateMap(map, MapType::kLatLong, Eigen::Matrix3d::Identity(), s, {});
  // The sky is evaluated at the footprint's centre except where the
  // validator spreads taps along an anisotropic footprint (near the poles of
  // the lat-long), where the sky is linear in y: only the taps'
  // normalisation, second order in the 1.4 deg footprint, remains.
  constexpr double kSmoothFilterTol = 1e-4;  // relative error, fraction
  EXPECT_LT(r.relative_error.max, kSmoothFilterTol);
  EXPECT_FALSE(r.geometric_available);
  EXPECT_DOUBLE_EQ(r.coverage_fraction, 1.0);  // no alpha: everything valid
  std::cout << "sky: max rel " << r.relative_error.max << ", median " << r.relative_error.median
            << "\n";
}

// The ball's image cut by the frame's right edge through the image of its
// centre: the vertical line x = W - 1/2 is the image of the plane through
// the axis and e2, which halves the directions the ball shows.
TEST(ValidateMapTest, DirectionsOutsideThePhotoAreExcluded) {
  Scene s = OnAxisScene();
  const double x_norm = (s.image.width_px - 0.5 - s.camera.cx_px) / s.camera.fx_px;
  s.ball.center_in_cam = Eigen::Vector3d(x_norm, 0.0, 1.0).normalized() * 10.0;
  const LatLongProjection proj(512, 256);
  const Image map = TruthMap(s, MapType::kLatLong, 512, 256, Eigen::Matrix3d::Identity(), {});
  const MapValidationResult r =
      ValidateMap(map, MapType::kLatLong, Eigen::Matrix3d::Identity(), s, WithAlpha());
  const double shown = r.outside_photo.sphere_fraction + r.compared.sphere_fraction;
  constexpr double kHalfTol = 2e-3;  // fraction of the shown directions: pixelisation
  EXPECT_NEAR(r.outside_photo.sphere_fraction / shown, 0.5, kHalfTol);
  EXPECT_LT(r.relative_error.max, kFloatRelTol);
  // The truth map's alpha is 0 outside the shown directions.
  EXPECT_NEAR(r.coverage_fraction, r.compared.sphere_fraction, 1e-15);
  std::cout << "outside photo: " << r.outside_photo.sphere_fraction / shown
            << " of the shown directions\n";
}

// A map rotated by 2 deg of yaw (about the env's +Y): the error at latitude
// lat is 2 asin(sin(1 deg) cos(lat)). Over the sphere sin(lat) is uniform,
// so the weighted median is at cos(lat) = cos(30 deg), the weighted mean is
// 2 deg * E[cos lat] = 2 deg * pi / 4, the max 2 deg at the equator; per
// lat-long pixel (lat uniform) the median is at cos(45 deg).
TEST(ValidateMapTest, RotatedMapReportsTheRotation) {
  const Scene s = OnAxisScene();
  const LatLongProjection proj(512, 256);
  const Eigen::Matrix3d yaw = RotationFromYawPitchRoll(2.0, 0.0, 0.0);
  const Image map = DirectionCodedMap(proj, s, Eigen::Matrix3d::Identity(), yaw, Unit);
  const MapValidationResult r =
      ValidateMap(map, MapType::kLatLong, Eigen::Matrix3d::Identity(), s, WithAlpha());
  ASSERT_TRUE(r.geometric_available);
  auto error_at = [](double cos_lat) {
    return 2.0 * std::asin(std::sin(1.0 * kDeg) * cos_lat) / kDeg;
  };
  const ErrorStats& g = r.geometric_error_deg;
  EXPECT_NEAR(g.weighted_median, error_at(std::cos(30 * kDeg)), kRotationStatTolDeg);
  EXPECT_NEAR(g.weighted_mean, 2.0 * M_PI / 4.0, kRotationStatTolDeg);
  EXPECT_NEAR(g.median, error_at(std::cos(45 * kDeg)), kRotationStatTolDeg);
  EXPECT_NEAR(g.max, 2.0, kRotationMaxTolDeg + 2.0 * (1.0 - std::cos(0.36 * kDeg)));
  std::cout << "rotated 2 deg: weighted median " << g.weighted_median << " (analytic "
            << error_at(std::cos(30 * kDeg)) << "), weighted mean " << g.weighted_mean
            << ", per-pixel median " << g.median << ", p95 " << g.p95 << ", max " << g.max << "\n";
}

// The output frame of the map's metadata is undone: a map in a rotated
// output frame is exact with its matrix and 30-odd degrees off without it.
TEST(ValidateMapTest, OutputFromWorldIsApplied) {
  const Scene s = OnAxisScene();
  const Eigen::Matrix3d m = RotationFromYawPitchRoll(30.0, 10.0, 0.0);
  const CubeProjection proj(48);
  const Image map = DirectionCodedMap(proj, s, m, Eigen::Matrix3d::Identity(), Unit);
  const MapValidationResult with = ValidateMap(map, MapType::kCube, m, s, WithAlpha());
  EXPECT_LT(with.geometric_error_deg.max, kFloatDirTolDeg);
  const MapValidationResult without =
      ValidateMap(map, MapType::kCube, Eigen::Matrix3d::Identity(), s, WithAlpha());
  EXPECT_GT(without.geometric_error_deg.weighted_median, 20.0);
}

// Blurring a checker map: the radiometric error grows with the blur.
TEST(ValidateMapTest, BlurredMapErrorGrowsWithBlur) {
  Scene s = OnAxisScene();
  s.env.source = EnvSource::kChecker;
  s.env.checker.cell_deg = 10.0;
  const int w = 256, h = 128;
  const Image truth = TruthMap(s, MapType::kLatLong, w, h, Eigen::Matrix3d::Identity(), {});
  double last_mean = -1.0, last_p95 = -1.0, last_psnr = INFINITY;
  for (const int radius : {0, 1, 2, 4}) {
    // Box blur of (2 radius + 1)^2 px, wrapping across the seam.
    Image blurred = truth;
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        for (int c = 0; c < 3; ++c) {
          double sum = 0.0;
          for (int dy = -radius; dy <= radius; ++dy) {
            for (int dx = -radius; dx <= radius; ++dx) {
              const int yy = std::clamp(y + dy, 0, h - 1);
              const int xx = ((x + dx) % (w - 1) + (w - 1)) % (w - 1);
              sum += truth.at(xx, yy, c);
            }
          }
          blurred.at(x, y, c) = static_cast<float>(sum / ((2 * radius + 1) * (2 * radius + 1)));
        }
      }
    }
    const MapValidationResult r =
        ValidateMap(blurred, MapType::kLatLong, Eigen::Matrix3d::Identity(), s, WithAlpha());
    const ErrorStats& e = r.relative_error;
    std::cout << "blur radius " << radius << " px: weighted median " << e.weighted_median
              << ", p95 " << e.weighted_p95 << ", mean " << e.weighted_mean << ", PSNR "
              << r.log_psnr_db << " dB\n";
    if (radius == 0) {
      EXPECT_LT(e.max, kFloatRelTol);
    } else {
      EXPECT_GT(e.weighted_mean, last_mean);
      EXPECT_GT(e.weighted_p95, last_p95);
      EXPECT_LT(r.log_psnr_db, last_psnr);
    }
    last_mean = e.weighted_mean;
    last_p95 = e.weighted_p95;
    last_psnr = r.log_psnr_db;
  }
  EXPECT_GT(last_mean, 0.05);  // a 9 px box on 7 px cells: a large error
}

TEST(ValidateMapTest, FileTruthIsTheMeanOverTheTexelFootprint) {
  // On a coarse lat-long (5.6 deg texels, 16 file texels each) the truth of a
  // texel is the mean radiance over its cell: brute force here with 32 x 32
  // point lookups per cell weighted by cos(latitude). The single mip lookup at
  // the footprint's size the validator used before is about three times
  // wider in variance, and off by more.
  Scene s = OnAxisScene();
  s.env.source = EnvSource::kFile;
  s.env.file = std::string(MB_TEST_DATA_DIR) + "/hdri/studio.exr";
  const Environment env = Environment::Create(s.env);
  const int w = 64, h = 32;
  const LatLongProjection proj(w, h);
  const Image truth = TruthMap(s, MapType::kLatLong, w, h, Eigen::Matrix3d::Identity(), {});
  std::vector<double> box_error, mip_error;
  for (int y = 2; y < h - 2; ++y) {
    for (int x = 1; x < w - 1; x += 3) {
      double sum = 0.0, weight = 0.0;
      for (int j = 0; j < 32; ++j) {
        for (int i = 0; i < 32; ++i) {
          Eigen::Vector3d d;
          ASSERT_TRUE(proj.DirFromPixel({x - 0.5 + (i + 0.5) / 32, y - 0.5 + (j + 0.5) / 32}, &d));
          const double cos_lat = std::hypot(d.x(), d.z());
          sum += cos_lat * env.Lookup(d, 0.0).cast<double>().mean();
          weight += cos_lat;
        }
      }
      const double mean = sum / weight;
      Eigen::Vector3d d, plus, minus;
      proj.DirFromPixel({double(x), double(y)}, &d);
      proj.DirFromPixel({x + 0.5, double(y)}, &plus);
      proj.DirFromPixel({x - 0.5, double(y)}, &minus);
      const double mip = env.Lookup(d, (plus - minus).norm()).cast<double>().mean();
      const double box = (truth.at(x, y, 0) + truth.at(x, y, 1) + truth.at(x, y, 2)) / 3.0;
      box_error.push_back(std::abs(box / mean - 1.0));
      mip_error.push_back(std::abs(mip / mean - 1.0));
    }
  }
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  std::cout << "texel mean vs truth: median relative difference " << median(box_error)
            << " (single mip lookup: " << median(mip_error) << ")\n";
  // The truth's parallelogram (tangent plane, central differences) is not
  // exactly the lat-long cell, and 16 taps a side sample 16 file texels.
  constexpr double kCellMeanTol = 0.005;
  EXPECT_LT(median(box_error), kCellMeanTol);
  EXPECT_LT(median(box_error), 0.5 * median(mip_error));
}

// A hole (alpha 0, colour 0) of a 20 deg cap: the coverage drops by the
// cap's solid angle, on every projection, and the hole is not compared.
TEST(ValidateMapTest, HoleReducesCoverageByItsSolidAngle) {
  Scene s = OnAxisScene();
  s.env.source = EnvSource::kChecker;
  const Eigen::Vector3d centre = Eigen::Vector3d(0.2, 0.6, 0.77).normalized();
  const double hole = CapFraction(20 * kDeg);
  for (const auto& [type, size, tol] : {std::tuple{MapType::kLatLong, 256, kCapFractionTol},
                                        std::tuple{MapType::kCube, 96, kCapFractionTol},
                                        std::tuple{MapType::kAngular, 256, kDiscCapFractionTol}}) {
    const auto proj = MakeProjection(type, size);
    Image map = TruthMap(s, type, proj->width(), proj->height(), Eigen::Matrix3d::Identity(), {});
    for (int y = 0; y < map.height; ++y) {
      for (int x = 0; x < map.width; ++x) {
        Eigen::Vector3d d;
        if (!proj->DirFromPixel(Eigen::Vector2d(x, y), &d)) continue;
        const bool in_hole = d.dot(centre) > std::cos(20 * kDeg);
        for (int c = 0; c < 3; ++c) {
          if (in_hole) map.at(x, y, c) = 0.0f;
        }
        map.at(x, y, 3) = in_hole ? 0.0f : 1.0f;
      }
    }
    const MapValidationResult r =
        ValidateMap(map, type, Eigen::Matrix3d::Identity(), s, WithAlpha());
    EXPECT_NEAR(r.coverage_fraction, 1.0 - hole, tol) << MapTypeName(type);
    EXPECT_NEAR(r.map_invalid.sphere_fraction, hole, tol) << MapTypeName(type);
    EXPECT_LT(r.relative_error.max, kFloatRelTol) << MapTypeName(type);
    std::cout << MapTypeName(type) << ": coverage " << r.coverage_fraction << " (expected "
              << 1.0 - hole << ")\n";
  }
}

TEST(ValidateMapTest, RadianceScaleAndFit) {
  const Scene s = OnAxisScene();
  const LatLongProjection proj(128, 64);
  const Image map =
      DirectionCodedMap(proj, s, Eigen::Matrix3d::Identity(), Eigen::Matrix3d::Identity(),
                        [](const Eigen::Vector3d&) { return 0.25; });
  MapValidationOptions o = WithAlpha();
  const MapValidationResult raw =
      ValidateMap(map, MapType::kLatLong, Eigen::Matrix3d::Identity(), s, o);
  EXPECT_NEAR(raw.luminance_ratio_median, 0.25, kFloatRelTol);
  EXPECT_NEAR(raw.relative_error.weighted_median, 0.75, kFloatRelTol);
  o.fit_scale = true;
  const MapValidationResult fitted =
      ValidateMap(map, MapType::kLatLong, Eigen::Matrix3d::Identity(), s, o);
  EXPECT_NEAR(fitted.radiance_scale, 0.25, kFloatRelTol);
  EXPECT_LT(fitted.relative_error.max, kFloatRelTol);
  EXPECT_LT(fitted.geometric_error_deg.max, kFloatDirTolDeg);
}

TEST(ValidateMapTest, HeatMapMarksTheClasses) {
  const Scene s = OnAxisScene();
  const LatLongProjection proj(64, 32);
  const Image map = DirectionCodedMap(proj, s, Eigen::Matrix3d::Identity(),
                                      RotationFromYawPitchRoll(2.0, 0.0, 0.0), Unit);
  MapValidationOptions o = WithAlpha();
  o.make_heatmap = true;
  const MapValidationResult r =
      ValidateMap(map, MapType::kLatLong, Eigen::Matrix3d::Identity(), s, o);
  ASSERT_EQ(r.heatmap.width, 64);
  ASSERT_EQ(r.heatmap.height, 32);
  ASSERT_EQ(r.heatmap.channels, 3);
  // The centre of the seam column is -Z in the world: the blind cone, grey.
  const float grey = SrgbToLinear(0.5f);
  EXPECT_FLOAT_EQ(r.heatmap.at(0, 15, 0), grey);
  EXPECT_FLOAT_EQ(r.heatmap.at(0, 15, 2), grey);
}

// ---------------------------------------------------------------------------
// Integrated energy.

// A sky whose sun (default: 50000 over a 0.53 deg disc, about a third of the
// energy the ball shows) is in the compared directions.
Scene SunnySkyScene() {
  Scene s = OnAxisScene();
  s.env.source = EnvSource::kSky;
  s.reflectance.value = 0.8;
  return s;
}

// The truth against itself: energy ratio 1 on every projection, the truth's
// energy the constant radiance times the compared solid angle, and the
// compared solid angle the sphere minus the blind cone and rim band (4 pi
// in all on the full-coverage lat-long and cube maps).
TEST(ValidateEnergyTest, ConstantMapAgainstItselfHasRatioOne) {
  Scene s = OnAxisScene();
  s.env.source = EnvSource::kConstant;
  s.env.constant_rgb = Eigen::Vector3d(1.0, 2.0, 0.5);
  s.reflectance.value = 0.8;
  const double rim = std::asin(0.1) + 3.0 * kDeg;
  for (const auto& [type, size, cap_tol] :
       {std::tuple{MapType::kLatLong, 256, kCapFractionTol},
        std::tuple{MapType::kCube, 96, kCapFractionTol},
        std::tuple{MapType::kCubeHorizontalCross, 64, kCapFractionTol},
        std::tuple{MapType::kAngular, 256, kDiscCapFractionTol},
        std::tuple{MapType::kSphere, 256, kDiscCapFractionTol}}) {
    const auto proj = MakeProjection(type, size);
    Image map = TruthMap(s, type, proj->width(), proj->height(), Eigen::Matrix3d::Identity(), {});
    // The map claims every direction it holds (the truth's alpha is 0 in the
    // blind cone and rim band, which the truth excludes anyway).
    for (int y = 0; y < map.height; ++y) {
      for (int x = 0; x < map.width; ++x) {
        Eigen::Vector3d d;
        map.at(x, y, 3) = proj->DirFromPixel(Eigen::Vector2d(x, y), &d) ? 1.0f : 0.0f;
      }
    }
    const MapValidationResult r =
        ValidateMap(map, type, Eigen::Matrix3d::Identity(), s, WithAlpha());
    const std::string name = MapTypeName(type);
    const EnergyStats& e = r.energy;
    EXPECT_NEAR(e.ratio, 1.0, kEnergyRatioTol) << name;
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(e.ratio_rgb[c], 1.0, kEnergyRatioTol) << name;
    EXPECT_NEAR(e.solid_angle_sr, 4.0 * M_PI * r.compared.sphere_fraction,
                4.0 * M_PI * kEnergySumTol)
        << name;
    const Eigen::Vector3d expected = 0.8 * s.env.constant_rgb * e.solid_angle_sr;
    for (int c = 0; c < 3; ++c) {
      EXPECT_NEAR(e.truth_rgb[c], expected[c], expected[c] * kEnergySumTol) << name;
    }
    EXPECT_NEAR(e.truth_energy_fraction, 1.0, kEnergySumTol) << name;
    // Not on the sphere map: the excluded cap (8.7 deg about -Z) is its
    // outermost 0.4 px, which its pixels cannot resolve.
    if (type != MapType::kSphere) {
      EXPECT_NEAR(e.solid_angle_sr / (4.0 * M_PI), 1.0 - CapFraction(rim), cap_tol) << name;
    }
    // A constant truth ties everywhere: every compared pixel is bright.
    EXPECT_EQ(r.bright_energy.pixels, e.pixels) << name;
    EXPECT_NEAR(r.bright_energy.ratio, 1.0, kEnergyRatioTol) << name;
    if (type == MapType::kLatLong || type == MapType::kCube) {
      EXPECT_NEAR(r.total_solid_angle_sr, 4.0 * M_PI, 4.0 * M_PI * kSolidAngleSumTol) << name;
      EXPECT_DOUBLE_EQ(r.coverage_fraction, 1.0) << name;
      const double excluded_sr =
          4.0 * M_PI * (r.blind_cone.sphere_fraction + r.rim_band.sphere_fraction);
      EXPECT_NEAR(e.solid_angle_sr + excluded_sr, 4.0 * M_PI, 4.0 * M_PI * kSolidAngleSumTol)
          << name;
    }
    std::cout << name << ": energy ratio " << e.ratio << ", compared " << e.solid_angle_sr
              << " sr (expected " << 4.0 * M_PI * (1.0 - CapFraction(rim)) << ")\n";
  }
}

// Scaling the map scales every energy ratio; one channel scaled moves its own
// ratio and the luminance ratio by its share; the radiance scale undoes it.
TEST(ValidateEnergyTest, ScaledMapHasTheScaleAsRatio) {
  const Scene s = SunnySkyScene();
  const Image truth = TruthMap(s, MapType::kLatLong, 512, 256, Eigen::Matrix3d::Identity(), {});
  Image half = truth, red_half = truth;
  for (int y = 0; y < truth.height; ++y) {
    for (int x = 0; x < truth.width; ++x) {
      for (int c = 0; c < 3; ++c) half.at(x, y, c) *= 0.5f;
      red_half.at(x, y, 0) *= 0.5f;
    }
  }
  MapValidationOptions o = WithAlpha();
  const MapValidationResult r =
      ValidateMap(half, MapType::kLatLong, Eigen::Matrix3d::Identity(), s, o);
  EXPECT_NEAR(r.energy.ratio, 0.5, 0.5 * kEnergyRatioTol);
  EXPECT_NEAR(r.bright_energy.ratio, 0.5, 0.5 * kEnergyRatioTol);
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(r.energy.ratio_rgb[c], 0.5, 0.5 * kEnergyRatioTol);

  const MapValidationResult red =
      ValidateMap(red_half, MapType::kLatLong, Eigen::Matrix3d::Identity(), s, o);
  const Eigen::Vector3d& t = red.energy.truth_rgb;
  EXPECT_NEAR(red.energy.ratio_rgb[0], 0.5, 0.5 * kEnergyRatioTol);
  EXPECT_NEAR(red.energy.ratio_rgb[1], 1.0, kEnergyRatioTol);
  EXPECT_NEAR(red.energy.ratio_rgb[2], 1.0, kEnergyRatioTol);
  EXPECT_NEAR(red.energy.ratio, (0.5 * t[0] + t[1] + t[2]) / t.sum(), kEnergyRatioTol);

  o.radiance_scale = 0.5;  // what the map is expected to hold: energy ratio after s
  const MapValidationResult scaled =
      ValidateMap(half, MapType::kLatLong, Eigen::Matrix3d::Identity(), s, o);
  EXPECT_NEAR(scaled.energy.ratio, 1.0, kEnergyRatioTol);
  EXPECT_NEAR(scaled.bright_energy.ratio, 1.0, kEnergyRatioTol);
}

// The sun lost (the map holds the sky alone around it): the energy lost is
// the sun's, 2 pi (1 - cos(d / 2)) times its radiance and the reflectance;
// the bright directions hold the sun and lose nearly all their energy; the
// median ratio does not notice.
TEST(ValidateEnergyTest, LostSunShowsInTheBrightRatio) {
  const Scene s = SunnySkyScene();
  Scene no_sun = s;
  no_sun.env.sky.sun_rgb = Eigen::Vector3d::Zero();
  const int w = 512, h = 256;
  const LatLongProjection proj(w, h);
  Image map = TruthMap(s, MapType::kLatLong, w, h, Eigen::Matrix3d::Identity(), {});
  const Image sky = TruthMap(no_sun, MapType::kLatLong, w, h, Eigen::Matrix3d::Identity(), {});
  // 3 deg: the sun's radius and its filter (sigma 0.6 texels of 0.7 deg) many times over.
  const Eigen::Vector3d sun_dir = s.env.sky.sun_dir_in_env.normalized();
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      Eigen::Vector3d d;
      proj.DirFromPixel(Eigen::Vector2d(x, y), &d);
      if (d.dot(sun_dir) < std::cos(3.0 * kDeg)) continue;
      for (int c = 0; c < 3; ++c) map.at(x, y, c) = sky.at(x, y, c);
    }
  }
  const MapValidationResult r =
      ValidateMap(map, MapType::kLatLong, Eigen::Matrix3d::Identity(), s, WithAlpha());
  const double sun_sr = 2.0 * M_PI * (1.0 - std::cos(0.5 * s.env.sky.sun_diameter_deg * kDeg));
  const double sun_energy = s.reflectance.value * s.env.sky.sun_rgb.mean() * sun_sr;
  const double lost = r.energy.truth_luminance - r.energy.map_luminance;
  EXPECT_NEAR(lost, sun_energy, sun_energy * kSunEnergyTol);
  EXPECT_NEAR(r.energy.ratio, 1.0 - sun_energy / r.energy.truth_luminance,
              sun_energy * kSunEnergyTol / r.energy.truth_luminance);
  // The brightest 1 % of the energy is in the sun's texels, where the sky
  // is four orders of magnitude fainter.
  EXPECT_GE(r.bright_energy.truth_energy_fraction, 0.01);
  EXPECT_LT(r.bright_energy.solid_angle_sr, sun_sr * 10.0);
  constexpr double kSkyUnderTheSun = 1e-3;  // bright ratio left: sky / sun texel
  EXPECT_LT(r.bright_energy.ratio, kSkyUnderTheSun);
  EXPECT_NEAR(r.luminance_ratio_median, 1.0, kFloatRelTol);
  std::cout << "lost sun: energy lost " << lost << " (sun " << sun_energy << "), ratio "
            << r.energy.ratio << ", bright ratio " << r.bright_energy.ratio << " over "
            << r.bright_energy.pixels << " texels, " << r.bright_energy.solid_angle_sr << " sr, "
            << r.bright_energy.truth_energy_fraction << " of the energy\n";
}

TEST(ValidateMapTest, BadInputsAreInputErrors) {
  const Scene s = OnAxisScene();
  const Image latlong(64, 32, 3);
  const Eigen::Matrix3d id = Eigen::Matrix3d::Identity();
  MapValidationOptions o;
  EXPECT_THROW(ValidateMap(latlong, MapType::kCube, id, s, o), InputError);     // not N x 6N
  EXPECT_THROW(ValidateMap(latlong, MapType::kAngular, id, s, o), InputError);  // not square
  EXPECT_THROW(ValidateMap(latlong, MapType::kLatLong, 2.0 * id, s, o), InputError);
  o.rim_band_deg = -1.0;
  EXPECT_THROW(ValidateMap(latlong, MapType::kLatLong, id, s, o), InputError);
  o = {};
  o.bright_energy_fraction = 0.0;
  EXPECT_THROW(ValidateMap(latlong, MapType::kLatLong, id, s, o), InputError);
  o = {};
  o.alpha_channel = 3;  // only 3 channels
  EXPECT_THROW(ValidateMap(latlong, MapType::kLatLong, id, s, o), InputError);
  Scene bad = s;
  bad.ball.radius = -1.0;
  EXPECT_THROW(ValidateMap(latlong, MapType::kLatLong, id, bad, {}), InputError);
  bad = s;
  bad.env.source = EnvSource::kFile;
  bad.env.file = "/nonexistent/env.exr";
  EXPECT_THROW(ValidateMap(latlong, MapType::kLatLong, id, bad, {}), InputError);
}

// ---------------------------------------------------------------------------
// Fits.

TEST(ValidateFitTest, DetectionErrorsAreReported) {
  const Scene s = OffAxisScene();
  const Ellipse truth = *ComputeBallTruth(s).outline_ellipse;
  ASSERT_GT((truth.semi_major_px - truth.semi_minor_px) / truth.semi_major_px,
            kMinEllipticityForAngle);

  FitEstimate exact;
  exact.outline = truth;
  const FitValidationResult e = ValidateFit(s, exact);
  EXPECT_NEAR(e.center_error_px, 0.0, 1e-12);
  EXPECT_NEAR(e.angle_error_deg, 0.0, 1e-12);
  EXPECT_LT(e.outline_max_px, kOutlineExactTolPx);

  FitEstimate off;
  Ellipse d = truth;
  d.center_px += Eigen::Vector2d(1.5, -0.5);
  d.semi_major_px += 0.3;
  d.semi_minor_px += 0.2;
  d.angle_deg = std::fmod(d.angle_deg + 179.0, 180.0);  // -1 deg, across the wrap
  off.outline = d;
  const FitValidationResult r = ValidateFit(s, off);
  EXPECT_NEAR(r.center_error_px, std::hypot(1.5, 0.5), 1e-9);
  EXPECT_NEAR(r.center_offset_px.x(), 1.5, 1e-9);
  EXPECT_NEAR(r.semi_major_error_px, 0.3, 1e-9);
  EXPECT_NEAR(r.semi_minor_error_px, 0.2, 1e-9);
  EXPECT_NEAR(r.angle_error_deg, -1.0, 1e-9);
  // A shift s of a near-circle moves it by |s . n|: RMS |s| / sqrt(2) plus
  // the mean axis change (0.25 px) in quadrature; max about |s| + 0.3 px.
  EXPECT_NEAR(r.outline_rms_px, std::hypot(std::hypot(1.5, 0.5) / std::sqrt(2.0), 0.25), 0.1);
  EXPECT_LT(r.outline_max_px, std::hypot(1.5, 0.5) + 0.3 + 0.05);
  std::cout << "detection: outline rms " << r.outline_rms_px << " px, max " << r.outline_max_px
            << " px\n";
  // With lens distortion the outline is no ellipse: only the residual to the
  // (distorted) truth outline points is reported.
  Scene distorted = s;
  distorted.camera.distortion = {-0.05, 0.0, 0.0, 0.0, 0.0};
  const FitValidationResult dr = ValidateFit(distorted, exact);
  EXPECT_FALSE(dr.truth_ellipse_available);
  EXPECT_TRUE(std::isnan(dr.center_error_px));
  EXPECT_GT(dr.outline_rms_px, 0.0);
  EXPECT_LT(dr.outline_rms_px, 2.0);  // k1 = -0.05 moves the outline by ~0.1 px here
  std::cout << "detection with distortion: outline rms " << dr.outline_rms_px << " px\n";
}

TEST(ValidateFitTest, CalibrationErrorsAreReported) {
  const Scene s = OffAxisScene();
  const BallTruth bt = ComputeBallTruth(s, 0);
  const Camera truth_camera = MakeCamera(s);

  FitEstimate exact;
  exact.camera = truth_camera;
  exact.ball = MirrorBall(bt.axis_in_cam, bt.eps);
  const FitValidationResult e = ValidateFit(s, exact);
  EXPECT_NEAR(e.axis_error_deg, 0.0, 1e-9);
  EXPECT_NEAR(e.eps_rel_error, 0.0, 1e-12);
  EXPECT_NEAR(e.focal_rel_error, 0.0, 1e-12);
  EXPECT_LT(e.calib_outline_max_px, kOutlineExactTolPx);
  EXPECT_GT(e.direction_error_deg.pixels, 1000);
  EXPECT_LT(e.direction_error_deg.max, 1e-6);
  EXPECT_EQ(e.direction_misses, 0);

  FitEstimate off;
  const Eigen::Vector3d perp = bt.axis_in_cam.cross(Eigen::Vector3d::UnitY()).normalized();
  const Eigen::Vector3d axis = Eigen::AngleAxisd(0.1 * kDeg, perp) * bt.axis_in_cam;
  off.camera = Camera(256, 256, 0.97 * 500.0, 0.97 * 500.0, 128.5, 127.5);
  off.ball = MirrorBall(axis, 1.02 * bt.eps);
  const FitValidationResult r = ValidateFit(s, off);
  EXPECT_NEAR(r.axis_error_deg, 0.1, 1e-9);
  EXPECT_NEAR(r.eps_rel_error, 0.02, 1e-12);
  EXPECT_NEAR(r.focal_rel_error, -0.03, 1e-12);
  EXPECT_NEAR(r.fy_rel_error, -0.03, 1e-12);
  EXPECT_NEAR(r.principal_point_error_px, 1.0, 1e-12);
  EXPECT_GT(r.calib_outline_rms_px, 0.1);
  EXPECT_GT(r.direction_error_deg.median, 0.01);
  std::cout << "calibration: outline rms " << r.calib_outline_rms_px << " px, direction median "
            << r.direction_error_deg.median << " deg, p95 " << r.direction_error_deg.p95
            << " deg, misses " << r.direction_misses << "\n";

  // An axis error alone is amplified: near the ball's centre the reflection
  // of a view ray turns by d alpha / d beta = -(2 / eps - 1) times the change
  // of its angle to the axis (docs/conventions.md, mirror geometry at theta = 0), give or take
  // the rotation itself (1x), and more towards the rim.
  FitEstimate axis_only;
  axis_only.camera = truth_camera;
  axis_only.ball = MirrorBall(axis, bt.eps);
  const FitValidationResult a = ValidateFit(s, axis_only);
  EXPECT_NEAR(a.axis_error_deg, 0.1, 1e-9);
  EXPECT_NEAR(a.eps_rel_error, 0.0, 1e-12);
  EXPECT_GT(a.direction_error_deg.median, (2.0 / bt.eps - 2.0) * 0.1);
  std::cout << "axis error 0.1 deg alone: direction median " << a.direction_error_deg.median
            << " deg, p95 " << a.direction_error_deg.p95 << " deg, max "
            << a.direction_error_deg.max << " deg\n";

  FitEstimate other_size;
  other_size.camera = Camera(512, 256, 500.0, 500.0, 255.5, 127.5);
  other_size.ball = MirrorBall(bt.axis_in_cam, bt.eps);
  EXPECT_THROW(ValidateFit(s, other_size), InputError);
}

// ---------------------------------------------------------------------------
// Files.

struct Files {
  std::string dir, truth, map, json, heatmap;
};

// A truth file, a direction-coded lat-long map (in a rotated output frame,
// with the metadata the pipeline writes) and the output paths.
Files WriteInputs(const Eigen::Matrix3d& m, bool metadata = true) {
  Files f;
  f.dir = TestDir();
  f.truth = f.dir + "/truth.json";
  f.map = f.dir + "/latlong.exr";
  f.json = f.dir + "/validate.json";
  f.heatmap = f.dir + "/heat.png";
  WriteText(f.truth, SceneToJsonText(OnAxisScene()));
  const LatLongProjection proj(128, 64);
  const Image map = DirectionCodedMap(proj, OnAxisScene(), m, Eigen::Matrix3d::Identity(), Unit);
  if (metadata) {
    MapWriteOptions wo;
    wo.format = MapFileFormat::kExrFloat;
    std::ostringstream os;
    os.precision(17);
    for (int i = 0; i < 9; ++i) os << (i ? "," : "") << m(i / 3, i % 3);
    wo.attributes["mirrorball:output_from_world"] = os.str();
    WriteMap(f.map, map, MapType::kLatLong, wo);
  } else {
    WriteOptions wo;
    wo.format = PixelFormat::kFloat;
    wo.channel_names = {"R", "G", "B", "A"};
    WriteImage(f.map, map, wo);
  }
  return f;
}

TEST(RunValidateTest, WritesReportAndHeatMap) {
  const Eigen::Matrix3d m = RotationFromYawPitchRoll(-40.0, 5.0, 2.0);
  const Files f = WriteInputs(m);
  const Scene s = OnAxisScene();
  const Ellipse truth = *ComputeBallTruth(s).outline_ellipse;
  WriteText(f.dir + "/det.json",
            json{{"image", {{"width", 256}, {"height", 256}}},
                 {"balls",
                  {{{"ellipse",
                     {{"center", {truth.center_px.x() + 0.5, truth.center_px.y()}},
                      {"axes", {truth.semi_major_px, truth.semi_minor_px}},
                      {"angle_deg", truth.angle_deg}}}}}}}
                .dump());
  ValidateOptions o;
  o.truth_path = f.truth;
  o.map_path = f.map;
  o.detection_path = f.dir + "/det.json";
  o.calib_path = f.truth;  // a truth file is a calibration too
  o.json_path = f.json;
  o.heatmap_path = f.heatmap;
  const std::string text = RunValidate(o);
  ASSERT_TRUE(fs::exists(f.json));
  ASSERT_TRUE(fs::exists(f.heatmap));
  const json r = json::parse(text);
  EXPECT_EQ(r, json::parse(ReadTextFile(f.json)));
  EXPECT_EQ(r["map"]["projection"], "latlong");
  EXPECT_EQ(r["map"]["projection_source"], "mirrorball:projection");
  EXPECT_EQ(r["map"]["alpha_channel"], "A");
  EXPECT_NEAR(r["map"]["output_from_world"][1].get<double>(), m(0, 1), 1e-15);
  EXPECT_TRUE(r["map"]["geometric"]["available"].get<bool>());
  EXPECT_LT(r["map"]["geometric"]["error_deg"]["max"].get<double>(), kFloatDirTolDeg);
  EXPECT_NEAR(r["map"]["coverage"]["valid_fraction"].get<double>(), 1.0, 1e-12);
  const json& energy = r["map"]["radiometric"]["energy"];
  EXPECT_NEAR(energy["ratio"].get<double>(), 1.0, kEnergyRatioTol);
  EXPECT_NEAR(energy["ratio_rgb"][2].get<double>(), 1.0, kEnergyRatioTol);
  EXPECT_NEAR(r["map"]["radiometric"]["bright_energy"]["ratio"].get<double>(), 1.0,
              kEnergyRatioTol);
  EXPECT_EQ(r["map"]["radiometric"]["bright_energy"]["min_energy_fraction"].get<double>(), 0.01);
  EXPECT_NEAR(r["detection"]["center_error_px"].get<double>(), 0.5, 1e-9);
  EXPECT_NEAR(r["calibration"]["axis_error_deg"].get<double>(), 0.0, 1e-9);
  int w = 0, h = 0, c = 0;
  ReadImageMetadata(f.heatmap, &w, &h, &c);
  EXPECT_EQ(w, 128);
  EXPECT_EQ(h, 64);
  const std::string table = ValidationTableFromJson(text);
  EXPECT_NE(table.find("geometric error"), std::string::npos);
  EXPECT_NE(table.find("centre error"), std::string::npos);
  EXPECT_NE(table.find("bright energy ratio"), std::string::npos);
  std::cout << table;
}

TEST(RunValidateTest, ACalibrationOfSeveralPhotosIsCheckedOnTheTruthsPhoto) {
  const Files f = WriteInputs(Eigen::Matrix3d::Identity());
  // The truth as a render writes it: its photo is photo.png.
  json truth = json::parse(ReadTextFile(f.truth));
  truth["outputs"] = json::array({{{"file", "photo.png"}}});
  WriteText(f.truth, truth.dump());
  // A calibration of two photos; the other one's ball is 10 degrees off.
  Calibration calib = ReadCalibrationFile(f.truth);
  ASSERT_EQ(calib.balls.size(), 1u);
  BallCalibration other = calib.balls[0];
  other.photo = "shoot/other.png";
  other.axis_in_cam =
      Eigen::AngleAxisd(10.0 * M_PI / 180.0, Eigen::Vector3d::UnitX()) * other.axis_in_cam;
  calib.balls[0].photo = "shoot/photo.png";
  calib.balls.insert(calib.balls.begin(), other);
  const std::string calib_path = f.dir + "/calib.json";
  WriteText(calib_path, CalibrationToJson(calib));
  ValidateOptions o;
  o.truth_path = f.truth;
  o.calib_path = calib_path;
  const json r = json::parse(RunValidate(o));
  EXPECT_NEAR(r["calibration"]["axis_error_deg"].get<double>(), 0.0, 1e-9);
  // A truth naming no photo of the calibration is refused, naming them.
  truth["outputs"][0]["file"] = "third.png";
  WriteText(f.truth, truth.dump());
  try {
    RunValidate(o);
    ADD_FAILURE() << "accepted a calibration without the truth's photo";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(calib_path), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("other.png"), std::string::npos) << e.what();
  }
}

// A calibration made for a resized copy of the truth's photo (twice its
// size) is scaled to it, as unwrap does, and checked there; a calibration of
// another aspect ratio is refused, naming the file and both sizes.
TEST(RunValidateTest, ACalibrationOfAnotherSizeOfThePhotoIsScaledToIt) {
  const Files f = WriteInputs(Eigen::Matrix3d::Identity());
  Calibration calib = ReadCalibrationFile(f.truth);
  const int w = calib.camera.width(), h = calib.camera.height();
  calib.camera = ScaleCamera(calib.camera, 2 * w, 2 * h);
  const std::string calib_path = f.dir + "/calib2x.json";
  WriteText(calib_path, CalibrationToJson(calib));
  ValidateOptions o;
  o.truth_path = f.truth;
  o.calib_path = calib_path;
  const json r = json::parse(RunValidate(o));
  EXPECT_NEAR(r["calibration"]["axis_error_deg"].get<double>(), 0.0, 1e-9);
  EXPECT_LT(r["calibration"]["principal_point_error_px"].get<double>(), 1e-9);
  EXPECT_NEAR(r["calibration"]["focal_rel_error"].get<double>(), 0.0, 1e-12);
  ASSERT_TRUE(r["calibration"].contains("scaled_from")) << r["calibration"].dump();
  EXPECT_EQ(r["calibration"]["scaled_from"]["width"], 2 * w);
  EXPECT_NEAR(r["calibration"]["scaled_from"]["scale"][0].get<double>(), 0.5, 1e-15);

  calib.camera = ScaleCamera(ReadCalibrationFile(f.truth).camera, 2 * w, h);
  WriteText(calib_path, CalibrationToJson(calib));
  try {
    RunValidate(o);
    ADD_FAILURE() << "accepted a calibration of another aspect ratio";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(calib_path), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(std::to_string(2 * w)), std::string::npos) << e.what();
  }
}

TEST(RunValidateTest, ProjectionFromTheCommandLine) {
  const Files f = WriteInputs(Eigen::Matrix3d::Identity(), /*metadata=*/false);
  ValidateOptions o;
  o.truth_path = f.truth;
  o.map_path = f.map;
  o.json_path = f.json;
  try {
    RunValidate(o);
    ADD_FAILURE() << "a map without a projection was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.exit_status(), kExitUsage);
    EXPECT_NE(std::string(e.what()).find("--projection"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(f.json));
  o.projection = "latlong";
  const json r = json::parse(RunValidate(o));
  EXPECT_EQ(r["map"]["projection_source"], "--projection");
  EXPECT_LT(r["map"]["geometric"]["error_deg"]["max"].get<double>(), kFloatDirTolDeg);
  o.projection = "cube";  // a 2:1 image is no cube strip
  EXPECT_THROW(RunValidate(o), InputError);

  // OpenEXR's envmap attribute alone (another tool's lat-long) is enough.
  LoadedImage loaded = ReadImage(f.map);
  WriteOptions wo;
  wo.format = PixelFormat::kFloat;
  wo.channel_names = {"R", "G", "B", "A"};
  wo.envmap = EnvmapKind::kLatLong;
  WriteImage(f.dir + "/envmap.exr", loaded.image, wo);
  o.map_path = f.dir + "/envmap.exr";
  o.projection.clear();
  const json e = json::parse(RunValidate(o));
  EXPECT_EQ(e["map"]["projection_source"], "envmap (latlong)");
  EXPECT_LT(e["map"]["geometric"]["error_deg"]["max"].get<double>(), kFloatDirTolDeg);
}

TEST(RunValidateTest, BadInputsWriteNothing) {
  const Files f = WriteInputs(Eigen::Matrix3d::Identity());
  auto expect_input_error = [&](ValidateOptions o, const std::string& what) {
    o.json_path = f.json;
    try {
      RunValidate(o);
      ADD_FAILURE() << what << ": accepted";
    } catch (const InputError& e) {
      EXPECT_EQ(e.exit_status(), kExitUsage) << what << ": " << e.what();
    }
    EXPECT_FALSE(fs::exists(f.json)) << what;
  };
  ValidateOptions base;
  base.truth_path = f.truth;
  base.map_path = f.map;

  ValidateOptions o = base;
  o.truth_path = f.dir + "/missing.json";
  expect_input_error(o, "missing truth");
  WriteText(f.dir + "/broken.json", "{\"image\": ");
  o.truth_path = f.dir + "/broken.json";
  expect_input_error(o, "truth that does not parse");
  WriteText(f.dir + "/bad_ball.json", R"({"ball": {"radius": -1}})");
  o.truth_path = f.dir + "/bad_ball.json";
  expect_input_error(o, "truth with a bad field");
  o = base;
  o.map_path = f.dir + "/missing.exr";
  expect_input_error(o, "missing map");
  WriteText(f.dir + "/not_an_image.exr", "hello");
  o.map_path = f.dir + "/not_an_image.exr";
  expect_input_error(o, "unreadable map");
  o = base;
  o.projection = "mercator";
  expect_input_error(o, "unknown projection");
  o = base;
  o.map_path.clear();
  expect_input_error(o, "nothing to validate");
  o.detection_path = f.dir + "/missing_det.json";
  expect_input_error(o, "missing detection");
  WriteText(f.dir + "/det.json", R"({"balls": []})");
  o.detection_path = f.dir + "/det.json";
  expect_input_error(o, "detection without balls");
  WriteText(f.dir + "/det.json", R"({"balls": [{"ellipse": {"center": [1, 2]}}]})");
  expect_input_error(o, "detection without axes");
  o = base;
  o.calib_path = f.dir + "/det.json";
  expect_input_error(o, "calibration that is not one");
  o = base;
  o.heatmap_path = f.dir + "/heat.xyz";
  expect_input_error(o, "unknown heat map type");
  o = base;
  o.map.rim_band_deg = 90.0;
  expect_input_error(o, "rim band");
  o = base;
  o.truth_path.clear();
  expect_input_error(o, "no truth");
}

}  // namespace
}  // namespace mb::synth
