#include "mapgen/env_resample.h"

#include <cmath>

#include <gtest/gtest.h>

#include "core/frames.h"

namespace mb {
namespace {

// Averages of equal values: float round-off only.
constexpr float kConstantTol = 1e-6f;

// A lat-long whose texels code their own direction as 0.5 (d + 1).
Image DirectionCodedLatLong(int w, int h) {
  const LatLongProjection proj(w, h);
  Image img(w, h, 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      Eigen::Vector3d d;
      EXPECT_TRUE(proj.DirFromPixel({double(x), double(y)}, &d));
      for (int c = 0; c < 3; ++c) img.at(x, y, c) = static_cast<float>(0.5 * (d[c] + 1.0));
    }
  return img;
}

double DecodedAngleDeg(const Image& map, int x, int y, const Eigen::Vector3d& expected) {
  const Eigen::Vector3d coded(2.0 * map.at(x, y, 0) - 1.0, 2.0 * map.at(x, y, 1) - 1.0,
                              2.0 * map.at(x, y, 2) - 1.0);
  return std::atan2(coded.normalized().cross(expected).norm(), coded.normalized().dot(expected)) *
         180.0 / M_PI;
}

TEST(EnvResampleTest, ConstantEnvironmentStaysConstantInEveryMap) {
  Image env(64, 32, 3);
  std::fill(env.pixels.begin(), env.pixels.end(), 2.5f);
  for (MapType type : {MapType::kLatLong, MapType::kCube, MapType::kCubeHorizontalCross,
                       MapType::kCubeVerticalCross, MapType::kAngular, MapType::kSphere}) {
    const auto proj = MakeProjection(type, 24);
    const Image map = ResampleLatLong(env, *proj);
    int full = 0;
    for (int y = 0; y < map.height; ++y)
      for (int x = 0; x < map.width; ++x) {
        const float a = map.at(x, y, 3);
        if (a == 0.0f) continue;
        if (a == 1.0f) ++full;
        for (int c = 0; c < 3; ++c) ASSERT_NEAR(map.at(x, y, c), 2.5f, kConstantTol);
      }
    EXPECT_GT(full, 0) << proj->name();
  }
}

TEST(EnvResampleTest, EveryMapShowsTheRightDirections) {
  const Image env = DirectionCodedLatLong(512, 256);
  for (MapType type : {MapType::kCube, MapType::kCubeVerticalCross, MapType::kAngular,
                       MapType::kSphere, MapType::kLatLong}) {
    const auto proj = MakeProjection(type, 64);
    const Image map = ResampleLatLong(env, *proj);
    double worst = 0;
    for (int y = 0; y < map.height; ++y)
      for (int x = 0; x < map.width; ++x) {
        if (map.at(x, y, 3) != 1.0f) continue;
        Eigen::Vector3d d;
        ASSERT_TRUE(proj->DirFromPixel({double(x), double(y)}, &d));
        // Skip the few texels whose footprint straddles -Z in the disc maps,
        // where averaging opposite directions is meaningless.
        if (d.z() < -0.98) continue;
        worst = std::max(worst, DecodedAngleDeg(map, x, y, d));
      }
    // Averaging over an output texel moves the mean direction by a fraction
    // of the texel (about 2.8 deg at N = 64 near the sphere map's rim).
    constexpr double kFootprintTolDeg = 3.0;
    EXPECT_LT(worst, kFootprintTolDeg) << proj->name();
  }
}

TEST(EnvResampleTest, RotationIsActiveOnTheEnvironment) {
  // Yaw +90 degrees takes what was at +Z to +X (core/frames.h).
  const Image env = DirectionCodedLatLong(256, 128);
  EnvResampleOptions opt;
  opt.rotation = RotationFromYawPitchRoll(90, 0, 0);
  const LatLongProjection out(256, 128);
  const Image map = ResampleLatLong(env, out, opt);
  const Eigen::Vector2d px = out.PixelFromDir(Eigen::Vector3d::UnitX());
  EXPECT_LT(DecodedAngleDeg(map, int(std::lround(px.x())), int(std::lround(px.y())),
                            Eigen::Vector3d::UnitZ()),
            1.5);
}

TEST(EnvResampleTest, SeamIsContinuous) {
  // Bilinear lookups on either side of the seam (-Z) blend the first and last
  // columns, which hold the same longitude.
  Image env(9, 5, 1);
  for (int y = 0; y < 5; ++y)
    for (int x = 0; x < 9; ++x) env.at(x, y) = (x == 0 || x == 8) ? 1.0f : 0.0f;
  float a = 0, b = 0;
  SampleLatLongBilinear(env, Eigen::Vector3d(1e-9, 0, -1), &a);
  SampleLatLongBilinear(env, Eigen::Vector3d(-1e-9, 0, -1), &b);
  EXPECT_NEAR(a, 1.0f, 1e-6f);
  EXPECT_NEAR(b, 1.0f, 1e-6f);
}

}  // namespace
}  // namespace mb
