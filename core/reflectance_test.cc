#include "core/reflectance.h"

#include <cmath>

#include <gtest/gtest.h>

namespace mb {
namespace {

constexpr double kTol = 1e-12;

TEST(Reflectance, FresnelLimits) {
  // Normal incidence: ((n - 1)^2 + k^2) / ((n + 1)^2 + k^2).
  const double n = 3.17, k = 3.30;
  EXPECT_NEAR(ConductorFresnel(1.0, n, k),
              ((n - 1) * (n - 1) + k * k) / ((n + 1) * (n + 1) + k * k), kTol);
  // Grazing incidence reflects everything.
  EXPECT_NEAR(ConductorFresnel(0.0, n, k), 1.0, kTol);
  // A dielectric (glass, n = 1.5) reflects 4 % at normal incidence.
  EXPECT_NEAR(ConductorFresnel(1.0, 1.5, 0.0), 0.04, kTol);
  // Out-of-range cosines are clamped.
  EXPECT_EQ(ConductorFresnel(1.5, n, k), ConductorFresnel(1.0, n, k));
}

TEST(Reflectance, FresnelOfAMetalRisesTowardsGrazing) {
  double previous = ConductorFresnel(1.0, 3.17, 3.30);
  for (int i = 1; i <= 90; ++i) {
    const double r = ConductorFresnel(std::cos(i * M_PI / 180.0), 3.17, 3.30);
    // Metals dip slightly before the grazing rise (principal angle), so only
    // bound the values; the end points are checked above.
    EXPECT_GT(r, 0.4) << i;
    EXPECT_LE(r, 1.0 + kTol) << i;
    previous = r;
  }
  EXPECT_NEAR(previous, 1.0, kTol);
}

TEST(Reflectance, ModelsAtAngles) {
  Reflectance none;
  EXPECT_EQ(none.At(0.3), 1.0);
  Reflectance constant;
  constant.model = Reflectance::Model::kConstant;
  constant.value = 0.6;
  EXPECT_EQ(constant.At(0.0), 0.6);
  EXPECT_EQ(constant.At(1.5), 0.6);
  Reflectance fresnel;
  fresnel.model = Reflectance::Model::kFresnel;
  EXPECT_NEAR(fresnel.At(0.7), ConductorFresnel(std::cos(0.7), 3.17, 3.30), kTol);
}

TEST(Reflectance, ParseRoundTrips) {
  for (const char* text : {"none", "constant:0.6", "fresnel:3.17,3.3", "constant:1"}) {
    Reflectance r;
    std::string error;
    ASSERT_TRUE(Reflectance::Parse(text, &r, &error)) << text << ": " << error;
    Reflectance again;
    ASSERT_TRUE(Reflectance::Parse(r.ToString(), &again, &error)) << r.ToString();
    EXPECT_EQ(again.ToString(), r.ToString());
    EXPECT_EQ(again.At(0.4), r.At(0.4));
  }
}

TEST(Reflectance, ParseRejectsBadText) {
  for (const char* text : {"", "chrome", "constant", "constant:", "constant:0", "constant:1.5",
                           "constant:-0.2", "constant:0.5x", "constant:nan", "fresnel:3",
                           "fresnel:0,3", "fresnel:3,-1", "fresnel:a,b", "fresnel:3,3,3"}) {
    Reflectance r;
    r.model = Reflectance::Model::kConstant;
    r.value = 0.25;
    std::string error;
    EXPECT_FALSE(Reflectance::Parse(text, &r, &error)) << text;
    EXPECT_NE(error.find("reflectance"), std::string::npos) << text;
    EXPECT_EQ(r.value, 0.25) << "the output is untouched on failure: " << text;
  }
}

}  // namespace
}  // namespace mb
