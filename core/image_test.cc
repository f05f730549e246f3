#include "core/image.h"

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

#include <gtest/gtest.h>

namespace mb {
namespace {

float FromBits(std::uint32_t u) {
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}

std::uint32_t Bits(float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  return u;
}

// Every float this close to a code's step up is checked one by one.
constexpr std::uint32_t kUlpsAroundSteps = 512;
// Elsewhere in [0, 1], every k-th float (a prime, so that no mantissa
// pattern is favoured).
constexpr std::uint32_t kStride = 4099;

TEST(Srgb8EncoderTest, AgreesWithTheFormulaAroundEveryStepAndAcrossTheRange) {
  const Srgb8Encoder& encode = Srgb8Encoder::Get();
  std::int64_t checked = 0;
  for (int code = 1; code <= 255; ++code) {
    const std::uint32_t step = Bits(encode.StepUp(code));
    for (std::uint32_t u = step - kUlpsAroundSteps; u <= step + kUlpsAroundSteps; ++u) {
      const float v = FromBits(u);
      ASSERT_EQ(encode(v), LinearToSrgb8Direct(v)) << "at " << v << " (code " << code << ")";
      ++checked;
    }
  }
  for (std::uint32_t u = 0; u <= Bits(2.0f); u += kStride) {
    const float v = FromBits(u);
    ASSERT_EQ(encode(v), LinearToSrgb8Direct(v)) << "at " << v;
    ++checked;
  }
  EXPECT_GT(checked, 500000);
}

TEST(Srgb8EncoderTest, StepsAreWhereTheCodeChanges) {
  const Srgb8Encoder& encode = Srgb8Encoder::Get();
  for (int code = 1; code <= 255; ++code) {
    const float step = encode.StepUp(code);
    EXPECT_EQ(encode(step), code);
    EXPECT_EQ(encode(std::nextafter(step, 0.0f)), code - 1);
    // The code is the rounded sRGB value: its step is half a code below.
    EXPECT_NEAR(LinearToSrgb(step) * 255.0f, code - 0.5f, 1e-3f);
  }
}

TEST(Srgb8EncoderTest, SpecialValues) {
  const Srgb8Encoder& encode = Srgb8Encoder::Get();
  const float inf = std::numeric_limits<float>::infinity();
  EXPECT_EQ(encode(std::numeric_limits<float>::quiet_NaN()), 0);
  EXPECT_EQ(encode(-std::numeric_limits<float>::quiet_NaN()), 0);
  EXPECT_EQ(encode(0.0f), 0);
  EXPECT_EQ(encode(-0.0f), 0);
  EXPECT_EQ(encode(-1.0f), 0);
  EXPECT_EQ(encode(-inf), 0);
  EXPECT_EQ(encode(std::numeric_limits<float>::denorm_min()), 0);
  EXPECT_EQ(encode(1.0f), 255);
  EXPECT_EQ(encode(1e30f), 255);
  // A highlight beyond every finite value is white, not black.
  EXPECT_EQ(encode(inf), 255);
  EXPECT_EQ(LinearToSrgb8Direct(inf), 255);
  EXPECT_EQ(encode(0.18f), 118);  // middle grey
}

}  // namespace
}  // namespace mb
