#include "core/image.h"

#include <cmath>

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
