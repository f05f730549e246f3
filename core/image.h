#pragma once
// The one image type that crosses module boundaries.
//
// Pixels are float, interleaved (channel fastest), rows top to bottom, and the
// centre of pixel (x, y) is at coordinates (x, y) (OpenCV's convention,
// docs/conventions.md). `encoding` says what the numbers mean: linear
// scene-referred radiance, or sRGB-encoded display values in [0, 1].

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "core/check.h"
#include "core/large_pages.h"

namespace mb {

enum class Encoding { kLinear, kSrgb };

// Pixel storage: a std::vector on large pages (core/large_pages.h).
using PixelBuffer = std::vector<float, LargePageAllocator<float>>;

struct Image {
  int width = 0;
  int height = 0;
  int channels = 0;
  Encoding encoding = Encoding::kLinear;
  PixelBuffer pixels;  // width * height * channels values.

  Image() = default;
  Image(int width_px, int height_px, int num_channels, Encoding enc = Encoding::kLinear)
      : width(width_px), height(height_px), channels(num_channels), encoding(enc) {
    MB_CHECK_GE(width_px, 0);
    MB_CHECK_GE(height_px, 0);
    MB_CHECK_GT(num_channels, 0);
    pixels.assign(static_cast<size_t>(width_px) * height_px * num_channels, 0.0f);
  }

  bool empty() const { return pixels.empty(); }
  size_t index(int x, int y, int c = 0) const {
    return (static_cast<size_t>(y) * width + x) * channels + c;
  }
  float& at(int x, int y, int c = 0) { return pixels[index(x, y, c)]; }
  float at(int x, int y, int c = 0) const { return pixels[index(x, y, c)]; }
  float* row(int y) { return pixels.data() + static_cast<size_t>(y) * width * channels; }
  const float* row(int y) const {
    return pixels.data() + static_cast<size_t>(y) * width * channels;
  }
};

// Where channel 0 of `mask` (same size as *image) is > 0, sets every channel
// of *image to 0, so that its alpha channel says "no data" there. Used with a
// photo's invalid-pixel mask resampled exactly like the photo: any masked
// photo pixel that contributed to a map pixel leaves a value > 0 there.
// Returns the number of pixels cleared.
std::size_t ClearWhereMasked(const Image& mask, Image* image);

// sRGB transfer functions (IEC 61966-2-1), for 8-bit input and previews only.
float SrgbToLinear(float encoded);
float LinearToSrgb(float linear);

// LinearToSrgb rounded to 8 bits: exactly
//   uint8(clamp(LinearToSrgb(v), 0, 1) * 255 + 0.5)
// for every float, without a pow per value (previews and overlays encode
// tens of millions of values): the float's exponent and top 8 mantissa bits
// index a table of the code at the start of that range (0.4 % wide, less
// than one code step), and one comparison with the next code's step up
// finishes. NaN and values <= 0 give 0, values from the last step up,
// +infinity included, 255.
class Srgb8Encoder {
 public:
  static const Srgb8Encoder& Get();

  std::uint8_t operator()(float linear) const {
    std::uint32_t bits;
    std::memcpy(&bits, &linear, sizeof bits);
    // Negative values (sign bit) and NaN lie above +infinity's bits.
    if (bits >= kOneBits) return bits <= kInfinityBits ? 255 : 0;
    std::uint32_t code = start_code_[bits >> kDropBits];
    code += linear >= step_up_[code] ? 1 : 0;
    return static_cast<std::uint8_t>(code);
  }
  // The least linear value whose code is `code` (1..255).
  float StepUp(int code) const { return step_up_[code - 1]; }

 private:
  static constexpr std::uint32_t kOneBits = 0x3F800000u;       // 1.0f
  static constexpr std::uint32_t kInfinityBits = 0x7F800000u;  // +infinity
  static constexpr int kDropBits = 15;                         // 23 - 8 mantissa bits kept
  Srgb8Encoder();
  // step_up_[k - 1]: the least value of code k; step_up_[255] = +infinity.
  float step_up_[256];
  std::uint8_t start_code_[kOneBits >> kDropBits];
};

// The formula Srgb8Encoder reproduces, evaluated directly.
std::uint8_t LinearToSrgb8Direct(float linear);

}  // namespace mb
