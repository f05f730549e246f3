#pragma once
// Image files in and out, through OpenImageIO (JPEG, PNG, TIFF, EXR, HDR and
// whatever else the installed OIIO reads), keeping the EXIF a light probe
// needs.
//
// Reading: every file becomes an mb::Image of float pixels. 8- and 16-bit
// files are sRGB-encoded unless their metadata says linear; with
// `to_linear` they are decoded to linear values (in [0, 1]) and the image
// says kLinear. Float files (EXR, HDR, float TIFF) are linear radiance.
//
// Writing: to a temporary file in the destination folder, renamed over the
// destination only when complete, so a failed or interrupted write never
// leaves a truncated file. EXR outputs can carry the OpenEXR `envmap`
// attribute (through OIIO's "textureformat") and string attributes.

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "core/image.h"

namespace mb {

struct ImageMetadata {
  std::optional<double> exposure_time_s;
  std::optional<double> f_number;
  std::optional<double> iso;
  std::optional<double> focal_length_mm;
  std::optional<double> focal_length_35mm;
  std::string camera_make;
  std::string camera_model;
  std::string file_format;     // OIIO's format name, e.g. "jpeg", "openexr"
  int bits_per_sample = 0;     // of the file, before conversion to float
  bool is_float_file = false;  // true for half/float pixel data
  std::string color_space;     // as the file declared it, may be empty
};

struct ReadOptions {
  // Decode sRGB-encoded integer files to linear values. Default true.
  bool to_linear = true;
  // Refuse images above this many megapixels (decompression bombs, mistakes).
  // Default 400 (a 20000 x 20000 pano); must be > 0.
  double max_megapixels = 400.0;
};

struct LoadedImage {
  Image image;
  ImageMetadata metadata;
};

// Throws InputError naming the file and the problem (missing, unreadable,
// truncated, too large, no pixels).
LoadedImage ReadImage(const std::string& path, const ReadOptions& options = {});

// The pixels of an 8- or 16-bit file as stored, without the conversion to
// float (a quarter of the memory of ReadImage for 8-bit files, and faster):
// interleaved, rows top to bottom, in `bytes` (8-bit) or `words` (16-bit;
// files of 9 to 16 bits are widened to 16 by OIIO). Throws InputError like
// ReadImage, and for float files.
struct IntegerPixels {
  int width = 0;
  int height = 0;
  int channels = 0;
  int bits = 8;                       // 8 or 16
  bool srgb_encoded = true;           // false when the file says it is linear
  std::vector<std::uint8_t> bytes;    // bits == 8
  std::vector<std::uint16_t> words;   // bits == 16
  ImageMetadata metadata;
};
IntegerPixels ReadIntegerPixels(const std::string& path, const ReadOptions& options = {});

// Only the header: size, channels, metadata. Throws InputError like ReadImage.
ImageMetadata ReadImageMetadata(const std::string& path, int* width, int* height, int* channels);

enum class EnvmapKind { kNone, kLatLong, kCube };
enum class PixelFormat { kHalf, kFloat, kUint8, kUint16 };

struct WriteOptions {
  // Storage format; integer formats are written sRGB-encoded from linear data
  // (a preview), after multiplying by 2^exposure_stops. Default half.
  PixelFormat format = PixelFormat::kHalf;
  double exposure_stops = 0.0;
  EnvmapKind envmap = EnvmapKind::kNone;
  // Channel names; default R, G, B, A by count.
  std::vector<std::string> channel_names;
  // Extra string attributes for the header (EXR: string attributes).
  std::map<std::string, std::string> attributes;
  std::optional<double> exposure_time_s;  // written as ExposureTime
};

// Throws InputError(kExitOutputError) naming the file when it cannot be
// written; never leaves a partial file.
void WriteImage(const std::string& path, const Image& image, const WriteOptions& options = {});

}  // namespace mb
