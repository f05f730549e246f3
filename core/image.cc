#include "core/image.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

namespace mb {

float SrgbToLinear(float encoded) {
  if (encoded <= 0.04045f) return encoded / 12.92f;
  return std::pow((encoded + 0.055f) / 1.055f, 2.4f);
}

float LinearToSrgb(float linear) {
  if (!(linear > 0.0f)) return 0.0f;  // Also maps NaN to 0 in previews.
  if (linear <= 0.0031308f) return 12.92f * linear;
  return 1.055f * std::pow(linear, 1.0f / 2.4f) - 0.055f;
}

std::uint8_t LinearToSrgb8Direct(float linear) {
  const float v = LinearToSrgb(linear);  // NaN gives 0, +infinity +infinity
  const float unit = std::min(std::max(v, 0.0f), 1.0f);
  return static_cast<std::uint8_t>(static_cast<std::uint32_t>(unit * 255.0f + 0.5f));
}

const Srgb8Encoder& Srgb8Encoder::Get() {
  static const Srgb8Encoder encoder;
  return encoder;
}

Srgb8Encoder::Srgb8Encoder() {
  // Positive floats are ordered like their bit patterns, so each step is
  // found by bisection on the bits in (0, 1]: the least float whose code is
  // at least `code` (the formula is non-decreasing in the value).
  auto bits = [](float f) {
    std::uint32_t u;
    std::memcpy(&u, &f, sizeof u);
    return u;
  };
  auto value = [](std::uint32_t u) {
    float f;
    std::memcpy(&f, &u, sizeof f);
    return f;
  };
  for (int code = 1; code <= 255; ++code) {
    std::uint32_t lo = 0;           // +0: code 0
    std::uint32_t hi = bits(1.0f);  // code 255
    while (hi - lo > 1) {
      const std::uint32_t mid = lo + (hi - lo) / 2;
      if (LinearToSrgb8Direct(value(mid)) >= code) {
        hi = mid;
      } else {
        lo = mid;
      }
    }
    step_up_[code - 1] = value(hi);
  }
  step_up_[255] = std::numeric_limits<float>::infinity();
  for (std::uint32_t i = 0; i < (kOneBits >> kDropBits); ++i) {
    const float first = value(i << kDropBits);
    const float last = value(((i + 1) << kDropBits) - 1);
    start_code_[i] = LinearToSrgb8Direct(first);
    // The one comparison is enough only if a range spans at most one step.
    MB_CHECK_LE(LinearToSrgb8Direct(last) - start_code_[i], 1);
  }
}

std::size_t ClearWhereMasked(const Image& mask, Image* image) {
  MB_CHECK(image != nullptr);
  MB_CHECK_EQ(mask.width, image->width);
  MB_CHECK_EQ(mask.height, image->height);
  std::size_t cleared = 0;
  const std::size_t count = static_cast<std::size_t>(mask.width) * mask.height;
  for (std::size_t i = 0; i < count; ++i) {
    if (!(mask.pixels[i * mask.channels] > 0.0f)) continue;
    float* px = image->pixels.data() + i * image->channels;
    for (int c = 0; c < image->channels; ++c) px[c] = 0.0f;
    ++cleared;
  }
  return cleared;
}

}  // namespace mb
