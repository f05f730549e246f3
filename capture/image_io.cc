#include "capture/image_io.h"

#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <memory>

#include <OpenImageIO/imageio.h>

#include "core/error.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using OIIO::ImageInput;
using OIIO::ImageOutput;
using OIIO::ImageSpec;
using OIIO::TypeDesc;

std::optional<double> FloatAttribute(const ImageSpec& spec, const char* name) {
  const OIIO::ParamValue* p = spec.find_attribute(name);
  if (!p) return std::nullopt;
  const double value = spec.get_float_attribute(name, NAN);
  if (!std::isfinite(value)) return std::nullopt;
  return value;
}

std::unique_ptr<ImageInput> OpenInput(const std::string& path, ImageSpec* spec) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw InputError(path + ": no such file");
  if (fs::is_directory(path, ec)) throw InputError(path + ": is a folder, not an image");
  if (fs::file_size(path, ec) == 0) throw InputError(path + ": the file is empty");
  auto in = ImageInput::open(path);
  if (!in) {
    std::string why = OIIO::geterror();
    if (why.empty()) why = "not an image format OpenImageIO can read";
    throw InputError(path + ": cannot read image: " + why);
  }
  *spec = in->spec();
  return in;
}

ImageMetadata MetadataFromSpec(const ImageInput& in, const ImageSpec& spec) {
  ImageMetadata m;
  m.exposure_time_s = FloatAttribute(spec, "ExposureTime");
  m.f_number = FloatAttribute(spec, "FNumber");
  m.iso = FloatAttribute(spec, "Exif:PhotographicSensitivity");
  if (!m.iso) m.iso = FloatAttribute(spec, "Exif:ISOSpeedRatings");
  m.focal_length_mm = FloatAttribute(spec, "Exif:FocalLength");
  m.focal_length_35mm = FloatAttribute(spec, "Exif:FocalLengthIn35mmFilm");
  m.camera_make = spec.get_string_attribute("Make");
  m.camera_model = spec.get_string_attribute("Model");
  m.file_format = in.format_name();
  m.bits_per_sample = static_cast<int>(spec.format.size() * 8);
  m.is_float_file = spec.format.is_floating_point();
  m.color_space = spec.get_string_attribute("oiio:ColorSpace");
  return m;
}

bool IsSrgbEncoded(const ImageMetadata& m) {
  if (m.is_float_file) return false;
  const std::string& cs = m.color_space;
  // Integer files are display-referred unless they say they are linear.
  return !(cs == "Linear" || cs == "linear" || cs == "scene_linear" || cs == "lin_srgb");
}

void CheckSize(const std::string& path, const ImageSpec& spec, const ReadOptions& options) {
  if (spec.width <= 0 || spec.height <= 0 || spec.nchannels <= 0) {
    throw InputError(path + ": the image has no pixels");
  }
  const double megapixels = static_cast<double>(spec.width) * spec.height / 1e6;
  if (megapixels > options.max_megapixels) {
    throw InputError(path + ": the image is " + std::to_string(spec.width) + " x " +
                     std::to_string(spec.height) + " (" + std::to_string(megapixels) +
                     " megapixels), above the limit of " + std::to_string(options.max_megapixels) +
                     " megapixels (raise it with --max-megapixels)");
  }
}

// The best rational approximation num / den of x > 0 (continued fractions,
// both below 2^32), for EXIF RATIONAL values.
void BestRational(double x, std::uint32_t* num, std::uint32_t* den) {
  constexpr double kMax = 4294967295.0;
  double p0 = 0, q0 = 1, p1 = 1, q1 = 0;  // convergents
  double rest = x;
  for (int i = 0; i < 64; ++i) {
    const double a = std::floor(rest);
    const double p2 = a * p1 + p0, q2 = a * q1 + q0;
    if (p2 > kMax || q2 > kMax) break;
    p0 = p1;
    q0 = q1;
    p1 = p2;
    q1 = q2;
    if (std::abs(p1 / q1 - x) <= 1e-12 * x || rest - a < 1e-12) break;
    rest = 1.0 / (rest - a);
  }
  if (q1 == 0) {  // x beyond the range of the first convergent
    p1 = std::min(std::round(x), kMax);
    q1 = 1;
  }
  *num = static_cast<std::uint32_t>(p1);
  *den = static_cast<std::uint32_t>(q1);
}

// OIIO 2.4 turns a float ExposureTime into an EXIF rational badly: 1 / 2^k s
// becomes 1/0 (read back as infinity) and others are truncated to six
// decimals (1e-4 s becomes 99/1000000). After OIIO has written a JPEG, this
// rewrites the rational in its EXIF block (APP1: TIFF header, IFD0, the
// Exif IFD, tag 0x829A) with the best one. False when the file has no such
// tag (nothing is changed then).
bool PatchJpegExposureTime(const fs::path& path, double exposure_s) {
  std::vector<unsigned char> b;
  {
    std::ifstream in(path, std::ios::binary);
    b.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  const size_t n = b.size();
  if (n < 4 || b[0] != 0xFF || b[1] != 0xD8) return false;
  size_t pos = 2;
  while (pos + 4 <= n && b[pos] == 0xFF) {
    const int marker = b[pos + 1];
    if (marker == 0xDA || marker == 0xD9) break;  // image data: no more headers
    const size_t len = (static_cast<size_t>(b[pos + 2]) << 8) | b[pos + 3];
    const size_t seg = pos + 4;
    if (marker == 0xE1 && len >= 16 && seg + 6 <= n && std::memcmp(&b[seg], "Exif\0\0", 6) == 0) {
      const size_t tiff = seg + 6, end = std::min(n, pos + 2 + len);
      if (tiff + 8 > end) return false;
      const bool little = b[tiff] == 'I';
      auto u16 = [&](size_t at) -> std::uint32_t {
        if (at + 2 > end) return 0;
        return little ? b[at] | (b[at + 1] << 8) : (b[at] << 8) | b[at + 1];
      };
      auto u32 = [&](size_t at) -> std::uint32_t {
        if (at + 4 > end) return 0;
        return little ? u16(at) | (u16(at + 2) << 16) : (u16(at) << 16) | u16(at + 2);
      };
      auto put32 = [&](size_t at, std::uint32_t v) {
        for (int k = 0; k < 4; ++k) {
          b[at + (little ? k : 3 - k)] = static_cast<unsigned char>((v >> (8 * k)) & 0xFF);
        }
      };
      // The entry of `tag` in the IFD at `ifd` (offsets from the TIFF header).
      auto find = [&](std::uint32_t ifd, std::uint32_t tag) -> size_t {
        const size_t count = u16(tiff + ifd);
        for (size_t i = 0; i < count; ++i) {
          const size_t e = tiff + ifd + 2 + 12 * i;
          if (e + 12 > end) return 0;
          if (u16(e) == tag) return e;
        }
        return 0;
      };
      const std::uint32_t ifd0 = u32(tiff + 4);
      size_t entry = find(ifd0, 0x829A);
      if (entry == 0) {
        const size_t exif = find(ifd0, 0x8769);
        if (exif != 0) entry = find(u32(exif + 8), 0x829A);
      }
      if (entry == 0 || u16(entry + 2) != 5 || u32(entry + 4) != 1) return false;
      const size_t value = tiff + u32(entry + 8);
      if (value + 8 > end) return false;
      std::uint32_t num = 0, den = 1;
      BestRational(exposure_s, &num, &den);
      put32(value, num);
      put32(value + 4, den);
      std::ofstream out(path, std::ios::binary | std::ios::trunc);
      out.write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(n));
      return static_cast<bool>(out);
    }
    pos += 2 + len;
  }
  return false;
}

}  // namespace

ImageMetadata ReadImageMetadata(const std::string& path, int* width, int* height, int* channels) {
  ImageSpec spec;
  auto in = OpenInput(path, &spec);
  *width = spec.width;
  *height = spec.height;
  *channels = spec.nchannels;
  ImageMetadata m = MetadataFromSpec(*in, spec);
  in->close();
  return m;
}

LoadedImage ReadImage(const std::string& path, const ReadOptions& options) {
  if (!(options.max_megapixels > 0)) throw InputError("--max-megapixels must be positive");
  ImageSpec spec;
  auto in = OpenInput(path, &spec);
  CheckSize(path, spec, options);
  LoadedImage out;
  out.metadata = MetadataFromSpec(*in, spec);
  Image& image = out.image;
  image = Image(spec.width, spec.height, spec.nchannels);
  if (!in->read_image(0, 0, 0, spec.nchannels, TypeDesc::FLOAT, image.pixels.data())) {
    std::string why = in->geterror();
    if (why.empty()) why = "read failed";
    throw InputError(path + ": the image data is damaged or truncated: " + why);
  }
  in->close();
  const bool srgb = IsSrgbEncoded(out.metadata);
  image.encoding = srgb ? Encoding::kSrgb : Encoding::kLinear;
  if (srgb && options.to_linear) {
    const int alpha = spec.alpha_channel;
    for (size_t i = 0; i < image.pixels.size(); ++i) {
      if (static_cast<int>(i % spec.nchannels) == alpha) continue;
      image.pixels[i] = SrgbToLinear(image.pixels[i]);
    }
    image.encoding = Encoding::kLinear;
  }
  return out;
}

IntegerPixels ReadIntegerPixels(const std::string& path, const ReadOptions& options) {
  if (!(options.max_megapixels > 0)) throw InputError("--max-megapixels must be positive");
  ImageSpec spec;
  auto in = OpenInput(path, &spec);
  CheckSize(path, spec, options);
  IntegerPixels out;
  out.metadata = MetadataFromSpec(*in, spec);
  if (out.metadata.is_float_file || spec.format.size() > 2) {
    throw InputError(path + ": has " + std::string(spec.format.c_str()) +
                     " pixels, not 8- or 16-bit integers");
  }
  out.width = spec.width;
  out.height = spec.height;
  out.channels = spec.nchannels;
  out.bits = spec.format.size() == 1 ? 8 : 16;
  out.srgb_encoded = IsSrgbEncoded(out.metadata);
  const size_t n = static_cast<size_t>(spec.width) * spec.height * spec.nchannels;
  bool ok = false;
  if (out.bits == 8) {
    out.bytes.resize(n);
    ok = in->read_image(0, 0, 0, spec.nchannels, TypeDesc::UINT8, out.bytes.data());
  } else {
    out.words.resize(n);
    ok = in->read_image(0, 0, 0, spec.nchannels, TypeDesc::UINT16, out.words.data());
  }
  if (!ok) {
    std::string why = in->geterror();
    if (why.empty()) why = "read failed";
    throw InputError(path + ": the image data is damaged or truncated: " + why);
  }
  in->close();
  return out;
}

void WriteImage(const std::string& path, const Image& image, const WriteOptions& options) {
  MB_CHECK(!image.empty());
  const fs::path dest(path);
  const fs::path dir = dest.has_parent_path() ? dest.parent_path() : fs::path(".");
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    throw InputError(path + ": cannot write: folder " + dir.string() + " does not exist",
                     kExitOutputError);
  }
  // Same folder (so rename is atomic), same extension (so OIIO picks the
  // format), hidden name.
  const fs::path tmp = dir / ("." + dest.stem().string() + ".tmp" + std::to_string(::getpid()) +
                              dest.extension().string());
  auto out = ImageOutput::create(tmp.string());
  if (!out) {
    throw InputError(
        path + ": cannot write: no image format for extension '" + dest.extension().string() + "'",
        kExitOutputError);
  }
  TypeDesc type = TypeDesc::HALF;
  switch (options.format) {
    case PixelFormat::kHalf:
      type = TypeDesc::HALF;
      break;
    case PixelFormat::kFloat:
      type = TypeDesc::FLOAT;
      break;
    case PixelFormat::kUint8:
      type = TypeDesc::UINT8;
      break;
    case PixelFormat::kUint16:
      type = TypeDesc::UINT16;
      break;
  }
  if (!out->supports("channelformats") && (type == TypeDesc::HALF || type == TypeDesc::FLOAT) &&
      (out->format_name() == std::string("png") || out->format_name() == std::string("jpeg"))) {
    type = TypeDesc::UINT8;
  }
  const bool integer = !type.is_floating_point();
  ImageSpec spec(image.width, image.height, image.channels, type);
  if (!options.channel_names.empty()) {
    MB_CHECK_EQ(static_cast<int>(options.channel_names.size()), image.channels);
    spec.channelnames = options.channel_names;
  }
  for (int c = 0; c < image.channels; ++c) {
    if (spec.channelnames[c] == "A" || spec.channelnames[c] == "alpha") spec.alpha_channel = c;
  }
  if (options.envmap == EnvmapKind::kLatLong)
    spec.attribute("textureformat", "LatLong Environment");
  if (options.envmap == EnvmapKind::kCube) spec.attribute("textureformat", "CubeFace Environment");
  if (options.exposure_time_s) spec.attribute("ExposureTime", float(*options.exposure_time_s));
  spec.attribute("oiio:ColorSpace", integer ? "sRGB" : "Linear");
  spec.attribute("Software", "mirrorball");
  // Last, so that callers can override the defaults (e.g. a linear 16-bit file).
  for (const auto& [key, value] : options.attributes) spec.attribute(key, value);

  std::vector<float> pixels;
  const float* data = image.pixels.data();
  if (integer && image.encoding == Encoding::kLinear) {
    const float gain = static_cast<float>(std::exp2(options.exposure_stops));
    pixels.resize(image.pixels.size());
    for (size_t i = 0; i < pixels.size(); ++i) {
      const bool is_alpha = static_cast<int>(i % image.channels) == spec.alpha_channel;
      const float v = is_alpha ? image.pixels[i] : LinearToSrgb(image.pixels[i] * gain);
      pixels[i] = std::isfinite(v) ? std::min(std::max(v, 0.0f), 1.0f) : 0.0f;
    }
    data = pixels.data();
  }
  bool ok =
      out->open(tmp.string(), spec) && out->write_image(TypeDesc::FLOAT, data) && out->close();
  std::string why = ok ? "" : out->geterror();
  const bool jpeg = out->format_name() == std::string("jpeg");
  out.reset();
  if (ok && jpeg && options.exposure_time_s &&
      !PatchJpegExposureTime(tmp, *options.exposure_time_s)) {
    ok = false;
    why = "could not record the exposure time in the EXIF block";
  }
  if (ok && std::rename(tmp.c_str(), dest.c_str()) != 0) {
    ok = false;
    why = std::strerror(errno);
  }
  if (!ok) {
    fs::remove(tmp, ec);
    throw InputError(path + ": cannot write: " + (why.empty() ? "write failed" : why),
                     kExitOutputError);
  }
}

}  // namespace mb
