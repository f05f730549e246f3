#include "synth/sensor.h"

#include <gtest/gtest.h>

#include <cmath>

namespace mb::synth {
namespace {

TEST(SensorTest, ResponseCurves) {
  ResponseSpec r;
  r.kind = ResponseKind::kLinear;
  EXPECT_EQ(ApplyResponse(r, 0.25), 0.25);
  EXPECT_EQ(ApplyResponse(r, 7.0), 1.0);  // clipped
  EXPECT_EQ(ApplyResponse(r, -1.0), 0.0);
  r.kind = ResponseKind::kSrgb;
  EXPECT_NEAR(ApplyResponse(r, 0.18), LinearToSrgb(0.18f), 1e-7);
  r.kind = ResponseKind::kGamma;
  r.gamma = 2.2;
  EXPECT_NEAR(ApplyResponse(r, 0.5), std::pow(0.5, 1 / 2.2), 1e-15);
  r.kind = ResponseKind::kTable;
  r.table = {0.0, 0.5, 0.75, 1.0};
  EXPECT_NEAR(ApplyResponse(r, 1.0 / 6.0), 0.25, 1e-15);
  EXPECT_NEAR(ApplyResponse(r, 0.5), 0.625, 1e-15);
  EXPECT_EQ(ApplyResponse(r, 1.0), 1.0);
}

TEST(SensorTest, EncodeClipsAndQuantises) {
  Image frame(4, 1, 1);
  frame.pixels = {-0.5f, 0.2f, 0.999f, 3.0f};
  ResponseSpec linear;
  linear.kind = ResponseKind::kLinear;
  const Image e8 = EncodeFrame(frame, linear, 8);
  EXPECT_EQ(e8.encoding, Encoding::kSrgb);
  EXPECT_EQ(e8.pixels[0], 0.0f);
  EXPECT_EQ(e8.pixels[1], static_cast<float>(51.0 / 255.0));
  EXPECT_EQ(e8.pixels[2], 1.0f);  // 254.7 rounds to 255
  EXPECT_EQ(e8.pixels[3], 1.0f);
  const Image e16 = EncodeFrame(frame, linear, 16);
  EXPECT_EQ(e16.pixels[1], static_cast<float>(13107.0 / 65535.0));
  const Image f = EncodeFrame(frame, linear, 32);
  EXPECT_EQ(f.pixels, frame.pixels);  // float: linear, unclipped
}

TEST(SensorTest, FresnelLimits) {
  // Normal incidence: ((n-1)^2 + k^2) / ((n+1)^2 + k^2); grazing: 1.
  EXPECT_NEAR(ConductorFresnel(1.0, 3.17, 3.3),
              (2.17 * 2.17 + 3.3 * 3.3) / (4.17 * 4.17 + 3.3 * 3.3), 1e-12);
  EXPECT_NEAR(ConductorFresnel(0.0, 3.17, 3.3), 1.0, 1e-12);
  // A dielectric (k = 0) at normal incidence: ((n-1)/(n+1))^2 = 0.04 for 1.5.
  EXPECT_NEAR(ConductorFresnel(1.0, 1.5, 0.0), 0.04, 1e-12);
  ReflectanceSpec constant;
  constant.value = 0.6;
  EXPECT_EQ(BallReflectance(constant, 0.3), 0.6);
}

TEST(SensorTest, NoiseStatistics) {
  // Shot noise: mean and variance equal to the photon count; read noise:
  // the given sigma. 65536 samples: standard errors 0.4 % (mean at 100) and
  // 0.6 % (variance); tolerances are 5 standard errors.
  constexpr int kN = 65536;
  for (double mean : {3.5, 100.0, 10000.0}) {
    double sum = 0, sum2 = 0;
    for (int i = 0; i < kN; ++i) {
      const double v = NoisePoisson(mean, 1, 0, i);
      EXPECT_EQ(v, std::floor(v));
      sum += v;
      sum2 += v * v;
    }
    const double m = sum / kN, var = sum2 / kN - m * m;
    EXPECT_NEAR(m, mean, 5 * std::sqrt(mean / kN)) << mean;
    EXPECT_NEAR(var / mean, 1.0, 5 * std::sqrt(2.0 / kN) + 0.01) << mean;
  }
  double sum = 0, sum2 = 0;
  for (int i = 0; i < kN; ++i) {
    const double z = NoiseNormal(9, 2, i, 1);
    sum += z;
    sum2 += z * z;
  }
  EXPECT_NEAR(sum / kN, 0.0, 5 / std::sqrt(kN));
  EXPECT_NEAR(sum2 / kN, 1.0, 5 * std::sqrt(2.0 / kN));
}

TEST(SensorTest, NoiseIsAPureFunctionOfItsCounters) {
  EXPECT_EQ(NoiseUniform(1, 2, 3, 4), NoiseUniform(1, 2, 3, 4));
  EXPECT_NE(NoiseUniform(1, 2, 3, 4), NoiseUniform(2, 2, 3, 4));  // seed
  EXPECT_NE(NoiseUniform(1, 2, 3, 4), NoiseUniform(1, 3, 3, 4));  // frame
  EXPECT_NE(NoiseUniform(1, 2, 3, 4), NoiseUniform(1, 2, 4, 4));  // sample
  SensorSpec sensor;
  sensor.exposure_times_s = {0.5, 1.0};
  sensor.noise.photons_at_full_scale = 400;
  sensor.noise.read_sigma = 0.01;
  Image radiance(16, 16, 3);
  for (float& v : radiance.pixels) v = 0.5f;
  const Image a = ExposeFrame(radiance, sensor, 0);
  const Image b = ExposeFrame(radiance, sensor, 0);
  const Image c = ExposeFrame(radiance, sensor, 1);
  EXPECT_EQ(a.pixels, b.pixels);
  EXPECT_NE(a.pixels, c.pixels);
  double mean = 0;
  for (float v : a.pixels) mean += v;
  mean /= a.pixels.size();
  EXPECT_NEAR(mean, 0.25, 0.01);  // 0.5 radiance * 0.5 s; 768 samples of sigma 0.027
}

}  // namespace
}  // namespace mb::synth
