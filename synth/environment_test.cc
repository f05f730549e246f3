#include "synth/environment.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <random>

#include "core/error.h"
#include "core/image_io.h"

namespace mb::synth {
namespace {

constexpr double kDirTolerance = 1e-12;  // unit vectors, double round-off

TEST(LatLongTest, OpenExrAnchors) {
  const int w = 101, h = 51;
  auto dir = [&](double x, double y) { return DirFromLatLongPixel({x, y}, w, h); };
  EXPECT_LT((dir(50, 25) - Eigen::Vector3d::UnitZ()).norm(), kDirTolerance);   // centre: +Z
  EXPECT_LT((dir(25, 25) - Eigen::Vector3d::UnitX()).norm(), kDirTolerance);   // W/4: +X
  EXPECT_LT((dir(75, 25) + Eigen::Vector3d::UnitX()).norm(), kDirTolerance);   // 3W/4: -X
  EXPECT_LT((dir(0, 25) + Eigen::Vector3d::UnitZ()).norm(), kDirTolerance);    // seam: -Z
  EXPECT_LT((dir(100, 25) + Eigen::Vector3d::UnitZ()).norm(), kDirTolerance);  // seam again
  EXPECT_LT((dir(37, 0) - Eigen::Vector3d::UnitY()).norm(), kDirTolerance);    // top: +Y
  EXPECT_LT((dir(37, 50) + Eigen::Vector3d::UnitY()).norm(), kDirTolerance);   // bottom: -Y
}

TEST(LatLongTest, RoundTrip) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> ux(0.01, 1022.99), uy(0.01, 510.99);
  for (int i = 0; i < 1000; ++i) {
    const Eigen::Vector2d p(ux(rng), uy(rng));
    const Eigen::Vector2d back = LatLongPixelFromDir(DirFromLatLongPixel(p, 1024, 512), 1024, 512);
    EXPECT_LT((back - p).norm(), 1e-9);
  }
}

Image Gradient(int w, int h) {
  Image img(w, h, 3);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      img.at(x, y, 0) = static_cast<float>(x);
      img.at(x, y, 1) = static_cast<float>(y);
      img.at(x, y, 2) = static_cast<float>((x * 7 + y * 3) % 11);
    }
  }
  return img;
}

TEST(EnvironmentTest, PointLookupAtTexelCentresReturnsTexels) {
  const Image img = Gradient(64, 32);
  const Environment env = Environment::FromLatLongImage(img);
  for (int y = 1; y < 31; y += 3) {
    for (int x = 1; x < 63; x += 5) {
      const Eigen::Vector3f v = env.Lookup(DirFromLatLongPixel({x, y}, 64, 32), 0.0);
      for (int c = 0; c < 3; ++c) EXPECT_NEAR(v[c], img.at(x, y, c), 1e-4) << x << "," << y;
    }
  }
  // Between texels: bilinear.
  const Eigen::Vector3f mid = env.Lookup(DirFromLatLongPixel({10.25, 5.5}, 64, 32), 0.0);
  EXPECT_NEAR(mid[0], 10.25, 1e-4);
  EXPECT_NEAR(mid[1], 5.5, 1e-4);
}

// Mean radiance over the sphere of a lat-long level (solid-angle weighted).
Eigen::Vector3d SphereMean(const Image& img) {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  double wsum = 0.0;
  const double d = M_PI / (img.height - 1);
  for (int y = 0; y < img.height; ++y) {
    const double lat = M_PI_2 - y * d;
    const double wy =
        std::sin(std::min(M_PI_2, lat + d / 2)) - std::sin(std::max(-M_PI_2, lat - d / 2));
    for (int x = 0; x < img.width - 1; ++x) {  // the last column repeats the first
      for (int c = 0; c < 3; ++c) sum[c] += wy * img.at(x, y, c);
      wsum += wy;
    }
  }
  return sum / wsum;
}

TEST(EnvironmentTest, MipLevelsKeepTheMeanAndConstants) {
  const Image studio = ReadImage(std::string(MB_TEST_DATA_DIR) + "/hdri/studio.exr").image;
  const Environment env = Environment::FromLatLongImage(studio);
  ASSERT_GE(env.num_levels(), 8);
  const Eigen::Vector3d mean0 = SphereMean(env.level(0));
  double max_mean_error = 0.0;
  for (int l = 1; l < env.num_levels(); ++l) {
    const Image& level = env.level(l);
    EXPECT_EQ(level.height, (env.level(l - 1).height - 1) / 2 + 1);
    // Seam columns stay equal.
    for (int y = 0; y < level.height; ++y)
      EXPECT_EQ(level.at(0, y, 0), level.at(level.width - 1, y, 0));
    const Eigen::Vector3d mean = SphereMean(level);
    max_mean_error =
        std::max(max_mean_error, (mean.array() / mean0.array() - 1.0).abs().maxCoeff());
    // Solid-angle weighted cells that tile the sphere: exact up to float
    // rounding of the texels.
    constexpr double kMeanRelTolerance = 1e-5;
    for (int c = 0; c < 3; ++c) {
      EXPECT_NEAR(mean[c] / mean0[c], 1.0, kMeanRelTolerance) << "level " << l;
    }
  }
  std::cout << "mip levels: " << env.num_levels() << ", max relative change of the mean "
            << max_mean_error << "\n";
  // A constant map is constant at every level and every footprint.
  Image flat(128, 64, 3);
  for (float& v : flat.pixels) v = 0.375f;
  const Environment flat_env = Environment::FromLatLongImage(flat);
  std::mt19937 rng(5);
  std::normal_distribution<double> n;
  for (int i = 0; i < 200; ++i) {
    const Eigen::Vector3d d(n(rng), n(rng), n(rng));
    const double footprint = std::pow(10.0, -3.0 + 3.5 * (i % 50) / 50.0);
    EXPECT_NEAR(flat_env.Lookup(d.normalized(), footprint)[1], 0.375f, 1e-6);
  }
}

TEST(EnvironmentTest, WideFootprintsAverage) {
  // A checker seen through a wide footprint tends to its mean; a point sample
  // is one of the two colours.
  EnvSpec spec;
  spec.source = EnvSource::kChecker;
  spec.checker.line_deg = 0.0;
  const Environment env = Environment::Create(spec);
  const Eigen::Vector3d d = Eigen::Vector3d(0.3, 0.2, 0.9).normalized();
  const float point = env.Lookup(d, 0.0)[0];
  EXPECT_TRUE(std::abs(point - 0.8f) < 1e-6 || std::abs(point - 0.2f) < 1e-6) << point;
  // Over 40 cells (400 degrees along longitude at this latitude), the mean.
  EXPECT_NEAR(env.Lookup(d, 40.0 * 10.0 * M_PI / 180.0)[0], 0.5, 0.02);
  // Over a width of exactly two cells in both directions (on the equator),
  // exactly the mean.
  const Eigen::Vector3d eq = Eigen::Vector3d(std::sin(0.1), 0, std::cos(0.1));
  EXPECT_NEAR(env.Lookup(eq, 20.0 * M_PI / 180.0)[0], 0.5, 1e-9);
}

// Sum of radiance times solid angle of a baked lat-long map (each texel's
// band of latitude times its longitude spacing).
Eigen::Vector3d Integrate(const Image& img) { return SphereMean(img) * 4.0 * M_PI; }

TEST(EnvironmentTest, SunEnergyIsKeptAtAnyResolution) {
  EnvSpec spec;
  spec.source = EnvSource::kSky;
  spec.sky.zenith_rgb = spec.sky.horizon_rgb = spec.sky.ground_rgb = Eigen::Vector3d::Zero();
  const Environment env = Environment::Create(spec);
  const double sun_radius = 0.5 * spec.sky.sun_diameter_deg * M_PI / 180.0;
  const double expected = spec.sky.sun_rgb[0] * 2.0 * M_PI * (1.0 - std::cos(sun_radius));
  // From texels 3x smaller than the sun to texels 5x larger.
  for (int w : {2048, 1000, 512, 300, 128, 70}) {
    const Image baked = env.BakeLatLong(w, w / 2);
    const double energy = Integrate(baked)[0];
    std::cout << "sun energy at " << w << " x " << w / 2 << ": " << energy / expected
              << " of the disc's\n";
    // The filters of texels spaced by the footprint sum to 1 within 0.3 %;
    // the planar approximation of the sphere near the sun adds ~1e-5.
    constexpr double kEnergyRelTolerance = 0.005;
    EXPECT_NEAR(energy / expected, 1.0, kEnergyRelTolerance) << w;
  }
  // At the sun's centre, a point sample is the sun's radiance.
  EXPECT_EQ(env.Lookup(spec.sky.sun_dir_in_env.normalized(), 0.0)[0], 50000.0f);
}

TEST(EnvironmentTest, FileErrorsNameTheField) {
  EnvSpec spec;
  spec.source = EnvSource::kFile;
  spec.file = "/no/such/env.exr";
  try {
    Environment::Create(spec);
    ADD_FAILURE();
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()), "env.file: /no/such/env.exr: no such file");
  }
}

}  // namespace
}  // namespace mb::synth
