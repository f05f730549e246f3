#include "core/image_io.h"

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>

#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imagebuf.h>
#include <OpenImageIO/imagebufalgo.h>
#include <OpenImageIO/imageio.h>

#include "core/error.h"
#include "core/file_util.h"
#include "core/xmp.h"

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
  // OIIO 2.4's get_float_attribute converts 16-bit integers (EXIF SHORTs from
  // a JPEG) but not 32-bit ones (the same tag from a TIFF or an EXR).
  const TypeDesc t = p->type();
  const bool int32 = t.aggregate == TypeDesc::SCALAR && t.arraylen == 0 &&
                     (t.basetype == TypeDesc::INT32 || t.basetype == TypeDesc::UINT32);
  const double value = int32 ? static_cast<double>(spec.get_int_attribute(name, 0))
                             : spec.get_float_attribute(name, NAN);
  if (!std::isfinite(value)) return std::nullopt;
  return value;
}

// Whether the file starts with the PNG signature (whatever its name says).
bool IsPng(const std::string& path) {
  static const unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  std::ifstream f(path, std::ios::binary);
  unsigned char head[8];
  return f.read(reinterpret_cast<char*>(head), 8) && std::memcmp(head, kSignature, 8) == 0;
}

// Why a PNG file's chunks do not fit in it (empty when they do): each chunk
// is a 4-byte big-endian length, a 4-byte type, its data and a 4-byte CRC,
// and the last is IEND. Checked before OpenImageIO opens the file: a
// truncated PNG is refused either way, but OpenImageIO 2.4's PNG reader
// leaks its error message on one (it longjmps out of its read callback past
// a std::string), which a long batch of damaged files would accumulate.
std::string PngChunkError(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::error_code ec;
  const std::uint64_t size = fs::file_size(path, ec);
  if (!f || ec) return "cannot be read";
  std::uint64_t pos = 8;  // after the signature (IsPng)
  while (true) {
    unsigned char head[8];
    if (pos + 8 > size || !f.seekg(static_cast<std::streamoff>(pos)) ||
        !f.read(reinterpret_cast<char*>(head), 8)) {
      return "the file ends before its IEND chunk";
    }
    const std::uint64_t length = (std::uint64_t{head[0]} << 24) | (std::uint64_t{head[1]} << 16) |
                                 (std::uint64_t{head[2]} << 8) | head[3];
    const std::uint64_t next = pos + 12 + length;
    if (length > 0x7fffffffu || next > size) {
      return "a chunk runs past the end of the file";
    }
    if (std::memcmp(head + 4, "IEND", 4) == 0) return "";
    pos = next;
  }
}

std::unique_ptr<ImageInput> OpenInput(const std::string& path, ImageSpec* spec) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw InputError(path + ": no such file");
  if (fs::is_directory(path, ec)) throw InputError(path + ": is a folder, not an image");
  // A device (/dev/zero, /dev/urandom), a FIFO or a socket would be read
  // forever, or block: refused before any byte is read.
  if (!fs::is_regular_file(path, ec)) {
    throw InputError(path +
                     ": is not a regular file (a device, a pipe or a socket): give an image "
                     "file");
  }
  if (fs::file_size(path, ec) == 0) throw InputError(path + ": the file is empty");
  if (access(path.c_str(), R_OK) != 0 && errno == EACCES) {
    throw InputError(path + ": cannot read the file: permission denied");
  }
  if (IsPng(path)) {  // before OpenImageIO opens it: its header reads leak too
    const std::string why = PngChunkError(path);
    if (!why.empty()) throw InputError(path + ": the image data is damaged or truncated: " + why);
  }
  auto in = ImageInput::open(path);
  if (!in) {
    std::string why = OIIO::geterror();
    if (why.empty()) why = "not an image format OpenImageIO can read";
    throw InputError(path + ": cannot read image: " + why);
  }
  *spec = in->spec();
  if (spec->deep) throw InputError(path + ": deep images are not supported");
  if (spec->depth > 1) throw InputError(path + ": volume images are not supported");
  // OIIO converts CMYK JPEGs to RGB, but hands TIFF's colour separations over
  // as ink values; converting them needs the file's ICC profile.
  if (spec->get_string_attribute("oiio:ColorSpace") == "color separated" ||
      spec->get_int_attribute("tiff:PhotometricInterpretation", 2) == 5) {
    throw InputError(path +
                     ": is a CMYK (colour-separated) image, not supported: convert it to RGB "
                     "first");
  }
  NoteInputFile(path);
  return in;
}

// EXIF's record of the camera's picture size and the sensor's pixel density
// (ImageMetadata::exif_width, focal_plane_px_per_mm).
void ReadSensorGeometry(const ImageSpec& spec, ImageMetadata* m) {
  const int w = spec.get_int_attribute("Exif:PixelXDimension", 0);
  const int h = spec.get_int_attribute("Exif:PixelYDimension", 0);
  if (w > 0 && h > 0) {
    m->exif_width = w;
    m->exif_height = h;
  }
  const std::optional<double> resolution = FloatAttribute(spec, "Exif:FocalPlaneXResolution");
  if (!resolution || !(*resolution > 0.0) || !std::isfinite(*resolution)) return;
  // EXIF ResolutionUnit: 2 inch (the default), 3 cm; 4 (mm) and 5 (um) are
  // written by some cameras although EXIF does not define them.
  const int unit = spec.get_int_attribute("Exif:FocalPlaneResolutionUnit", 2);
  const double mm_per_unit = unit == 3 ? 10.0 : unit == 4 ? 1.0 : unit == 5 ? 1e-3 : 25.4;
  m->focal_plane_px_per_mm = *resolution / mm_per_unit;
}

// OpenEXR's display window; OIIO gives other formats one equal to the data
// window (a reader that leaves it empty: the data window).
PixelWindow DisplayWindow(const ImageSpec& spec) {
  if (spec.full_width <= 0 || spec.full_height <= 0) {
    return {spec.x, spec.y, spec.width, spec.height};
  }
  return {spec.full_x, spec.full_y, spec.full_width, spec.full_height};
}

ImageMetadata MetadataFromSpec(const std::string& path, const ImageInput& in,
                               const ImageSpec& spec) {
  ImageMetadata m;
  m.exposure_time_s = FloatAttribute(spec, "ExposureTime");
  if (m.exposure_time_s && !(*m.exposure_time_s > 0.0)) m.exposure_time_s.reset();
  if (!m.exposure_time_s && spec.find_attribute("ExposureTime") != nullptr) {
    const double raw = spec.get_float_attribute("ExposureTime", NAN);
    if (std::isinf(raw)) {
      m.invalid_exposure_time = "infinite (a rational n/0)";
    } else if (std::isnan(raw)) {
      m.invalid_exposure_time = "not a number";
    } else {
      std::ostringstream os;
      os << raw << " s";
      m.invalid_exposure_time = os.str();
    }
  }
  m.f_number = FloatAttribute(spec, "FNumber");
  m.iso = FloatAttribute(spec, "Exif:PhotographicSensitivity");
  if (!m.iso) m.iso = FloatAttribute(spec, "Exif:ISOSpeedRatings");
  m.focal_length_mm = FloatAttribute(spec, "Exif:FocalLength");
  m.focal_length_35mm = FloatAttribute(spec, "Exif:FocalLengthIn35mmFilm");
  ReadSensorGeometry(spec, &m);
  m.camera_make = spec.get_string_attribute("Make");
  m.camera_model = spec.get_string_attribute("Model");
  m.file_format = in.format_name();
  m.bits_per_sample = static_cast<int>(spec.format.size() * 8);
  m.is_float_file = spec.format.is_floating_point();
  m.color_space = spec.get_string_attribute("oiio:ColorSpace");
  m.channels = spec.nchannels;
  m.channel_names = spec.channelnames;
  m.alpha_channel = spec.alpha_channel;
  m.data_window = {spec.x, spec.y, spec.width, spec.height};
  m.display_window = DisplayWindow(spec);
  if (const OIIO::ParamValue* icc = spec.find_attribute("ICCProfile")) {
    m.icc_profile = IccProfileDescription(static_cast<const std::uint8_t*>(icc->data()),
                                          static_cast<std::size_t>(icc->type().size()));
  }
  const int orientation = spec.get_int_attribute("Orientation", 1);
  m.orientation = orientation >= 1 && orientation <= 8 ? orientation : 1;
  // The crop from the XMP, by Exiv2 (core/xmp.h; not OIIO's attributes,
  // which depend on how the XMP is written), for the formats Lightroom and
  // Camera Raw export. Only for pictures stored upright: whether a turned
  // one's crop is in the stored or the shown frame is not documented.
  const std::string& format = m.file_format;
  if (m.orientation == 1 &&
      (format == "jpeg" || format == "tiff" || format == "png" || format == "webp")) {
    const std::optional<FrameCrop> crop = ReadXmpCrop(path);
    if (crop && crop->IsValid() && !crop->IsWholeFrame()) m.crop = crop;
  }
  // EXIF's DateTime is when the file was last changed (a raw converter's
  // export), not taken. An EXR's capDate is no better: OpenImageIO writes
  // the time of writing there when it is not given, so an EXR's capture time
  // is its Exif:DateTimeOriginal string (`merge` writes it).
  for (const char* name : {"Exif:DateTimeOriginal", "Exif:DateTimeDigitized"}) {
    if (ParseCaptureTime(spec.get_string_attribute(name), &m.capture_time,
                         &m.capture_utc_offset_s)) {
      break;
    }
  }
  // OpenEXR's utcOffset is UTC minus local time, in seconds.
  if (m.file_format == "openexr" && !m.capture_time.empty() && !m.capture_utc_offset_s) {
    if (const auto utc = FloatAttribute(spec, "utcOffset")) m.capture_utc_offset_s = -*utc;
  }
  return m;
}

// Orientations 5 to 8 turn the picture a quarter turn: width and height swap.
bool SwapsSides(int orientation) { return orientation >= 5; }

// The interleaved pixels `values` (type `type`, `width` x `height` stored)
// turned as the file's EXIF Orientation says the picture is shown, by OIIO's
// flips and rotations; width and height become the shown picture's. Not
// ImageBufAlgo::reorient: OIIO 2.4 swaps orientations 5 and 7 there (OIIO
// issue 4661, fixed in 2026), and a test checks each case against EXIF's
// definition.
template <typename Values>
void ShowAsOriented(int orientation, TypeDesc type, int channels, int* width, int* height,
                    Values* values) {
  if (orientation == 1) return;
  const ImageSpec stored(*width, *height, channels, type);
  const int shown_width = SwapsSides(orientation) ? *height : *width;
  const int shown_height = SwapsSides(orientation) ? *width : *height;
  Values turned(values->size());
  const OIIO::ImageBuf src(stored, values->data());
  OIIO::ImageBuf dst(ImageSpec(shown_width, shown_height, channels, type), turned.data());
  namespace iba = OIIO::ImageBufAlgo;
  bool ok = false;
  switch (orientation) {
    case 2:
      ok = iba::flop(dst, src);
      break;  // mirrored left-right
    case 3:
      ok = iba::rotate180(dst, src);
      break;  // upside down
    case 4:
      ok = iba::flip(dst, src);
      break;  // mirrored top-bottom
    case 5:
      ok = iba::transpose(dst, src);
      break;  // row 0 is the left side, column 0 the top
    case 6:
      ok = iba::rotate90(dst, src);
      break;   // row 0 is the right side (turned clockwise)
    case 7: {  // row 0 is the right side, column 0 the bottom
      OIIO::ImageBuf transposed;
      ok = iba::transpose(transposed, src) && iba::rotate180(dst, transposed);
      break;
    }
    case 8:
      ok = iba::rotate270(dst, src);
      break;  // row 0 is the left side
    default:
      return;
  }
  MB_CHECK(ok);
  *values = std::move(turned);
  *width = shown_width;
  *height = shown_height;
}

// A 1-channel mask turned as ShowAsOriented turns the picture (an empty one
// stays empty).
void ShowMaskAsOriented(int orientation, Image* mask) {
  if (mask->empty()) return;
  ShowAsOriented(orientation, TypeDesc::FLOAT, 1, &mask->width, &mask->height, &mask->pixels);
}

std::uint32_t BigEndian32(const std::uint8_t* p) {
  return (std::uint32_t(p[0]) << 24) | (std::uint32_t(p[1]) << 16) | (std::uint32_t(p[2]) << 8) |
         std::uint32_t(p[3]);
}

}  // namespace

std::string IccProfileDescription(const std::uint8_t* bytes, std::size_t size) {
  // Header (128 bytes, 'acsp' at 36), tag count, 12-byte tag entries.
  if (bytes == nullptr || size < 132 || std::memcmp(bytes + 36, "acsp", 4) != 0) return "";
  const std::uint32_t tags = BigEndian32(bytes + 128);
  for (std::uint32_t i = 0; i < tags && 132 + 12 * (i + 1) <= size; ++i) {
    const std::uint8_t* entry = bytes + 132 + 12 * i;
    if (std::memcmp(entry, "desc", 4) != 0) continue;
    const std::size_t offset = BigEndian32(entry + 4), length = BigEndian32(entry + 8);
    if (offset > size || length > size - offset || length < 12) return "";
    const std::uint8_t* tag = bytes + offset;
    std::string text;
    if (std::memcmp(tag, "desc", 4) == 0) {  // v2: ASCII count, then the string
      const std::size_t count = BigEndian32(tag + 8);
      for (std::size_t k = 0; k < count && 12 + k < length && tag[12 + k] != 0; ++k) {
        text += static_cast<char>(tag[12 + k]);
      }
    } else if (std::memcmp(tag, "mluc", 4) == 0 && length >= 28) {  // v4: the first record
      const std::size_t record_length = BigEndian32(tag + 20),
                        record_offset = BigEndian32(tag + 24);
      if (record_offset > length || record_length > length - record_offset) return "";
      for (std::size_t k = 0; k + 1 < record_length; k += 2) {  // UTF-16BE; ASCII kept
        const std::uint8_t hi = tag[record_offset + k], lo = tag[record_offset + k + 1];
        text += hi == 0 && lo >= 32 && lo < 127 ? static_cast<char>(lo) : '?';
      }
    }
    return text;
  }
  return "";
}

bool ParseCaptureTime(const std::string& text, std::string* local,
                      std::optional<double>* utc_offset_s) {
  std::string t = text;
  while (!t.empty() && (t.back() == ' ' || t.back() == '\0')) t.pop_back();
  if (t.size() < 19) return false;
  const auto digits = [&](std::size_t at, std::size_t n, int* value) {
    *value = 0;
    for (std::size_t k = at; k < at + n; ++k) {
      if (k >= t.size() || !std::isdigit(static_cast<unsigned char>(t[k]))) return false;
      *value = 10 * *value + (t[k] - '0');
    }
    return true;
  };
  int year, month, day, hour, minute, second;
  const bool date_sep = (t[4] == ':' && t[7] == ':') || (t[4] == '-' && t[7] == '-');
  if (!date_sep || (t[10] != ' ' && t[10] != 'T') || t[13] != ':' || t[16] != ':' ||
      !digits(0, 4, &year) || !digits(5, 2, &month) || !digits(8, 2, &day) ||
      !digits(11, 2, &hour) || !digits(14, 2, &minute) || !digits(17, 2, &second)) {
    return false;
  }
  if (year < 1 || month < 1 || month > 12 || day < 1 || day > 31 || hour > 23 || minute > 59 ||
      second > 60) {
    return false;
  }
  std::size_t at = 19;
  if (at < t.size() && t[at] == '.') {
    ++at;
    const std::size_t first = at;
    while (at < t.size() && std::isdigit(static_cast<unsigned char>(t[at]))) ++at;
    if (at == first) return false;
  }
  std::optional<double> offset;
  if (at < t.size() && t[at] == 'Z') {
    offset = 0.0;
    ++at;
  } else if (at < t.size() && (t[at] == '+' || t[at] == '-')) {
    const double sign = t[at] == '-' ? -1.0 : 1.0;
    int oh, om;
    const std::size_t minutes_at = at + 3 + (at + 3 < t.size() && t[at + 3] == ':' ? 1 : 0);
    if (!digits(at + 1, 2, &oh) || !digits(minutes_at, 2, &om) || oh > 14 || om > 59) {
      return false;
    }
    offset = sign * (3600.0 * oh + 60.0 * om);
    at = minutes_at + 2;
  }
  if (at != t.size()) return false;
  char buffer[24];
  std::snprintf(buffer, sizeof buffer, "%04d:%02d:%02d %02d:%02d:%02d", year, month, day, hour,
                minute, second);
  *local = buffer;
  *utc_offset_s = offset;
  return true;
}

std::string IccProfileNote(const std::string& path, const ImageMetadata& m) {
  if (m.icc_profile.empty()) return "";
  std::string lower = m.icc_profile;
  for (char& ch : lower) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  if (lower.find("srgb") != std::string::npos || lower.find("61966") != std::string::npos) {
    return "";
  }
  return path + ": its ICC profile is '" + m.icc_profile +
         "', not sRGB: its colours are read with sRGB's primaries (hues and saturation in the "
         "maps are off by the difference; convert it to sRGB first for exact colour)";
}

namespace {

bool IsTaggedSrgb(const ImageMetadata& m) {
  if (m.is_float_file) return false;
  const std::string& cs = m.color_space;
  // Integer files are display-referred unless they say they are linear.
  return !(cs == "Linear" || cs == "linear" || cs == "scene_linear" || cs == "lin_srgb");
}

// Refuses a picture of `width` x `height` pixels (`what`: "" or "'s display
// window") above the options' pixel limit.
void CheckPixelCount(const std::string& path, const char* what, std::int64_t width,
                     std::int64_t height, int channels, const ReadOptions& options) {
  const double megapixels = static_cast<double>(width) * height / 1e6;
  std::ostringstream os;
  os << path << ": the image" << what << " is " << width << " x " << height << " (" << megapixels
     << " megapixels)";
  if (megapixels > options.max_megapixels) {
    os << ", above the limit of " << options.max_megapixels
       << " megapixels (raise it with --max-megapixels)";
    throw InputError(os.str());
  }
  // The limit is stated for up to 4 channels; files with more use as much
  // memory per pixel as more pixels would.
  if (megapixels * channels > 4.0 * options.max_megapixels) {
    os << " with " << channels << " channels, as much data as " << megapixels * channels / 4.0
       << " megapixels of RGBA, above the limit of " << options.max_megapixels
       << " (raise it with --max-megapixels)";
    throw InputError(os.str());
  }
}

// Both windows are read into memory (the data window, then the display
// window it is placed in): each is held to the limit.
void CheckSize(const std::string& path, const ImageSpec& spec, const ReadOptions& options) {
  const PixelWindow display = DisplayWindow(spec);
  if (spec.width <= 0 || spec.height <= 0 || spec.nchannels <= 0 || display.width <= 0 ||
      display.height <= 0) {
    throw InputError(path + ": the image has no pixels");
  }
  CheckPixelCount(path, "", spec.width, spec.height, spec.nchannels, options);
  if (!(display == PixelWindow{spec.x, spec.y, spec.width, spec.height})) {
    CheckPixelCount(path, "'s display window", display.width, display.height, spec.nchannels,
                    options);
  }
}

// The data window's pixels (`*values`, interleaved, spec.width x spec.height
// of spec.nchannels) placed in the display window (OpenEXR's pixel
// coordinates): 0 where the file stores no pixel (1 there in *outside, which
// stays empty when there is none), stored pixels beyond it dropped.
template <typename Values>
void PlaceInDisplayWindow(const ImageSpec& spec, int* width, int* height, Values* values,
                          Image* outside) {
  const PixelWindow d = DisplayWindow(spec);
  if (d == PixelWindow{spec.x, spec.y, spec.width, spec.height}) return;
  const std::int64_t channels = spec.nchannels;
  // The overlap, in 64 bits: a damaged header's windows may be anywhere.
  const std::int64_t x0 = std::max<std::int64_t>(spec.x, d.x);
  const std::int64_t x1 =
      std::min<std::int64_t>(std::int64_t{spec.x} + spec.width, std::int64_t{d.x} + d.width);
  const std::int64_t y0 = std::max<std::int64_t>(spec.y, d.y);
  const std::int64_t y1 =
      std::min<std::int64_t>(std::int64_t{spec.y} + spec.height, std::int64_t{d.y} + d.height);
  Values placed(static_cast<size_t>(d.width) * d.height * channels, 0);
  Image mask(d.width, d.height, 1);
  std::fill(mask.pixels.begin(), mask.pixels.end(), 1.0f);
  for (std::int64_t y = y0; y < y1 && x0 < x1; ++y) {
    const auto* from = values->data() + ((y - spec.y) * spec.width + (x0 - spec.x)) * channels;
    const std::int64_t to = (y - d.y) * d.width + (x0 - d.x);
    std::copy(from, from + (x1 - x0) * channels, placed.data() + to * channels);
    std::fill(mask.pixels.begin() + to, mask.pixels.begin() + to + (x1 - x0), 0.0f);
  }
  const bool covered = x1 - x0 == d.width && y1 - y0 == d.height;
  *outside = covered ? Image() : std::move(mask);
  *values = std::move(placed);
  *width = d.width;
  *height = d.height;
}

// Rows read per call: a truncated file fails after at most this many rows
// past its end have been allocated.
constexpr int kReadBandRows = 64;

// Largest finite half-float value.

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
// Exif IFD, tag 0x829A) with the best one, in the encoded bytes. False when
// they have no such tag (nothing is changed then).
bool PatchJpegExposureTime(std::vector<unsigned char>* bytes, double exposure_s) {
  std::vector<unsigned char>& b = *bytes;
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
      return true;
    }
    pos += 2 + len;
  }
  return false;
}

}  // namespace

std::string PhotoRepair::Summary(const std::string& path) const {
  std::ostringstream os;
  if (masked_pixels() > 0) {
    os << path << ": ";
    if (nonfinite_pixels > 0) os << nonfinite_pixels << " pixels are NaN or infinite";
    if (nonfinite_pixels > 0 && transparent_pixels > 0) os << " and ";
    if (transparent_pixels > 0) os << transparent_pixels << " pixels are transparent";
    if (nonfinite_pixels + transparent_pixels > 0 && outside_data_window_pixels > 0) os << " and ";
    if (outside_data_window_pixels > 0) {
      os << outside_data_window_pixels
         << " pixels of the display window are outside the data window (not stored)";
    }
    os << ": masked (no map uses them)";
  }
  if (negative_values > 0) {
    os << (os.tellp() > 0 ? "; " : path + ": ") << negative_values
       << " negative values clamped to 0";
  }
  if (!channels_note.empty()) os << (os.tellp() > 0 ? "; " : path + ": ") << channels_note;
  if (!window_note.empty()) os << (os.tellp() > 0 ? "; " : path + ": ") << window_note;
  return os.str();
}

namespace {

// RepairPhotoPixels, and the pixels where `outside` (empty, or 1 channel of
// the image's size) is 1 masked as outside the data window.
PhotoRepair RepairPixels(Image* image, int alpha_channel, const Image& outside) {
  MB_CHECK(image != nullptr);
  PhotoRepair r;
  const int channels = image->channels;
  const size_t count = static_cast<size_t>(image->width) * image->height;
  if (!outside.empty()) {
    MB_CHECK_EQ(outside.pixels.size(), count);
    r.invalid_mask = outside;
  }
  for (size_t i = 0; i < count; ++i) {
    float* px = image->pixels.data() + i * channels;
    if (!outside.empty() && outside.pixels[i] > 0.0f) {
      ++r.outside_data_window_pixels;  // 0 already, alpha too
      continue;
    }
    bool nonfinite = false;
    for (int c = 0; c < channels; ++c) {
      if (c == alpha_channel) continue;
      if (!std::isfinite(px[c])) {
        nonfinite = true;
      } else if (px[c] < 0.0f) {
        px[c] = 0.0f;
        ++r.negative_values;
      }
    }
    const bool transparent = alpha_channel >= 0 && !(px[alpha_channel] > 0.0f);
    if (!nonfinite && !transparent) continue;
    if (nonfinite) {
      ++r.nonfinite_pixels;
    } else {
      ++r.transparent_pixels;
    }
    for (int c = 0; c < channels; ++c) px[c] = c == alpha_channel ? px[c] : 0.0f;
    if (r.invalid_mask.empty()) r.invalid_mask = Image(image->width, image->height, 1);
    r.invalid_mask.pixels[i] = 1.0f;
  }
  return r;
}

// What ReadPhoto says about stored pixels dropped beyond the display window.
std::string WindowNote(const ImageMetadata& m) {
  const PixelWindow& d = m.data_window;
  const PixelWindow& s = m.display_window;
  if (d.x >= s.x && d.y >= s.y && std::int64_t{d.x} + d.width <= std::int64_t{s.x} + s.width &&
      std::int64_t{d.y} + d.height <= std::int64_t{s.y} + s.height) {
    return "";
  }
  std::ostringstream os;
  os << "its data window (" << d.width << " x " << d.height << " at " << d.x << ", " << d.y
     << ") reaches beyond its display window (" << s.width << " x " << s.height << " at " << s.x
     << ", " << s.y << "): the pixels outside the display window are not used";
  return os.str();
}

}  // namespace

PhotoRepair RepairPhotoPixels(Image* image, int alpha_channel) {
  return RepairPixels(image, alpha_channel, Image());
}

std::string PhotoChannelsError(const std::string& path, const ImageMetadata& m) {
  std::string names;
  int colour = 0;
  for (int c = 0; c < m.channels; ++c) {
    if (c == m.alpha_channel) continue;
    ++colour;
    const bool named = c < static_cast<int>(m.channel_names.size());
    names += (names.empty() ? "" : ", ") + (named ? m.channel_names[c] : std::to_string(c));
  }
  if (colour != 2) return "";
  return path + ": has 2 colour channels (" + names + (m.alpha_channel >= 0 ? ", and alpha" : "") +
         "), neither grey (1) nor RGB (3): a photo needs Y or R, G, B (with or without alpha); "
         "convert it first";
}

bool IsSrgbEncoded(const ImageMetadata& m, const ReadOptions& options) {
  if (m.is_float_file) return false;
  switch (options.integer_encoding) {
    case IntegerEncoding::kLinear:
      return false;
    case IntegerEncoding::kSrgb:
      return true;
    case IntegerEncoding::kAsTagged:
      break;
  }
  return IsTaggedSrgb(m);
}

ImageMetadata ReadImageMetadata(const std::string& path, int* width, int* height, int* channels) {
  ImageSpec spec;
  auto in = OpenInput(path, &spec);
  ImageMetadata m = MetadataFromSpec(path, *in, spec);
  const PixelWindow shown = m.display_window;
  *width = SwapsSides(m.orientation) ? shown.height : shown.width;
  *height = SwapsSides(m.orientation) ? shown.width : shown.height;
  *channels = spec.nchannels;
  in->close();
  return m;
}

// 8- and 16-bit files: the scanlines read as integers and mapped through a
// table of every code value (OIIO's own conversion to float, then the sRGB
// decoding of the colour channels when `decode`): the same values as reading
// floats and decoding each, at a fraction of the cost.
bool ReadScanlinesByTable(ImageInput* in, const ImageSpec& spec, bool decode, PixelBuffer* pixels) {
  const bool integer8 = spec.format == TypeDesc::UINT8;
  const TypeDesc type = integer8 ? TypeDesc::UINT8 : TypeDesc::UINT16;
  const size_t codes = integer8 ? 256 : 65536;
  std::vector<std::uint16_t> all_codes(codes);
  for (size_t v = 0; v < codes; ++v) all_codes[v] = static_cast<std::uint16_t>(v);
  const std::vector<std::uint8_t> all_bytes(all_codes.begin(), all_codes.end());
  std::vector<float> as_float(codes), decoded(codes);
  OIIO::convert_pixel_values(
      type, integer8 ? static_cast<const void*>(all_bytes.data()) : all_codes.data(),
      TypeDesc::FLOAT, as_float.data(), static_cast<int>(codes));
  for (size_t v = 0; v < codes; ++v) decoded[v] = decode ? SrgbToLinear(as_float[v]) : as_float[v];
  const size_t row_values = static_cast<size_t>(spec.width) * spec.nchannels;
  pixels->reserve(row_values * spec.height);
  std::vector<std::uint8_t> band8;
  std::vector<std::uint16_t> band16;
  const int alpha = spec.alpha_channel;
  for (int y0 = 0; y0 < spec.height; y0 += kReadBandRows) {
    const int y1 = std::min(spec.height, y0 + kReadBandRows);
    const size_t n = static_cast<size_t>(y1 - y0) * row_values;
    if (integer8) {
      band8.resize(n);
    } else {
      band16.resize(n);
    }
    void* band = integer8 ? static_cast<void*>(band8.data()) : static_cast<void*>(band16.data());
    if (!in->read_scanlines(0, 0, spec.y + y0, spec.y + y1, 0, 0, spec.nchannels, type, band)) {
      return false;
    }
    pixels->resize(static_cast<size_t>(y1) * row_values);
    float* dst = pixels->data() + y0 * row_values;
    if (integer8) {
      for (size_t i = 0; i < n; ++i) dst[i] = decoded[band8[i]];
    } else {
      for (size_t i = 0; i < n; ++i) dst[i] = decoded[band16[i]];
    }
    if (alpha < 0) continue;
    for (size_t i = alpha; i < n; i += spec.nchannels) {
      dst[i] = as_float[integer8 ? band8[i] : band16[i]];
    }
  }
  return true;
}

LoadedImage ReadImage(const std::string& path, const ReadOptions& options) {
  if (!(options.max_megapixels > 0)) throw InputError("--max-megapixels must be positive");
  ImageSpec spec;
  auto in = OpenInput(path, &spec);
  CheckSize(path, spec, options);
  LoadedImage out;
  out.metadata = MetadataFromSpec(path, *in, spec);
  Image& image = out.image;
  image.width = spec.width;
  image.height = spec.height;
  image.channels = spec.nchannels;
  const size_t row_values = static_cast<size_t>(spec.width) * spec.nchannels;
  const size_t total = row_values * spec.height;
  const bool srgb = IsSrgbEncoded(out.metadata, options);
  const bool decode = srgb && options.to_linear;
  const bool by_table = spec.tile_width == 0 && spec.channelformats.empty() &&
                        (spec.format == TypeDesc::UINT8 || spec.format == TypeDesc::UINT16);
  bool ok = true;
  if (by_table) {
    ok = ReadScanlinesByTable(in.get(), spec, decode, &image.pixels);
  } else if (spec.tile_width > 0) {
    image.pixels.assign(total, 0.0f);
    ok = in->read_image(0, 0, 0, spec.nchannels, TypeDesc::FLOAT, image.pixels.data());
  } else {
    // Capacity up front (untouched pages cost no memory), filled band by band.
    image.pixels.reserve(total);
    for (int y0 = 0; y0 < spec.height && ok; y0 += kReadBandRows) {
      const int y1 = std::min(spec.height, y0 + kReadBandRows);
      image.pixels.resize(static_cast<size_t>(y1) * row_values);
      ok = in->read_scanlines(0, 0, spec.y + y0, spec.y + y1, 0, 0, spec.nchannels, TypeDesc::FLOAT,
                              image.pixels.data() + y0 * row_values);
    }
  }
  // Some decoders (libjpeg on a truncated file) report the damage but still
  // return success, with the missing part filled in grey: refused too.
  if (!ok || in->has_error()) {
    std::string why = in->geterror();
    if (why.empty()) why = "read failed";
    throw InputError(path + ": the image data is damaged or truncated: " + why);
  }
  in->close();
  image.encoding = srgb ? Encoding::kSrgb : Encoding::kLinear;
  if (decode) {
    const int alpha = spec.alpha_channel;
    for (size_t i = 0; i < image.pixels.size() && !by_table; ++i) {
      if (static_cast<int>(i % spec.nchannels) == alpha) continue;
      image.pixels[i] = SrgbToLinear(image.pixels[i]);
    }
    image.encoding = Encoding::kLinear;
  }
  PlaceInDisplayWindow(spec, &image.width, &image.height, &image.pixels, &out.outside_data_window);
  ShowAsOriented(out.metadata.orientation, TypeDesc::FLOAT, image.channels, &image.width,
                 &image.height, &image.pixels);
  ShowMaskAsOriented(out.metadata.orientation, &out.outside_data_window);
  return out;
}

LoadedImage ReadPhoto(const std::string& path, const ReadOptions& options) {
  ReadOptions linear = options;
  linear.to_linear = true;
  LoadedImage loaded = ReadImage(path, linear);
  Image& image = loaded.image;
  const int alpha = loaded.metadata.alpha_channel;
  const int channels = image.channels;
  std::vector<int> colour;
  for (int c = 0; c < channels; ++c)
    if (c != alpha) colour.push_back(c);
  if (colour.empty()) throw InputError(path + ": the image has only an alpha channel, no colour");
  if (const std::string why = PhotoChannelsError(path, loaded.metadata); !why.empty()) {
    throw InputError(why);
  }
  // Integer files hold neither negative nor non-finite values: only their
  // alpha and their data window can mask pixels.
  if (loaded.metadata.is_float_file || alpha >= 0 || !loaded.outside_data_window.empty()) {
    loaded.repair = RepairPixels(&image, alpha, loaded.outside_data_window);
  }
  loaded.repair.window_note = WindowNote(loaded.metadata);
  if (channels == 3 && alpha < 0) return loaded;

  std::ostringstream note;
  const size_t count = static_cast<size_t>(image.width) * image.height;
  if (colour.size() >= 3) {
    // In place: the destination index never passes the source index.
    for (size_t i = 0; i < count; ++i) {
      for (int k = 0; k < 3; ++k) image.pixels[i * 3 + k] = image.pixels[i * channels + colour[k]];
    }
    image.pixels.resize(count * 3);  // the capacity is kept: no copy
    if (alpha >= 0) note << "alpha channel used as a mask and dropped";
    if (colour.size() > 3) {
      note << (alpha >= 0 ? ", " : "") << "the first 3 of " << colour.size()
           << " colour channels used";
    }
  } else {
    Image rgb(image.width, image.height, 3, image.encoding);
    for (size_t i = 0; i < count; ++i) {
      const float v = image.pixels[i * channels + colour[0]];
      for (int k = 0; k < 3; ++k) rgb.pixels[i * 3 + k] = v;
    }
    image = std::move(rgb);
    note << "grey-scale, used as RGB";
    if (alpha >= 0) note << "; alpha channel used as a mask and dropped";
  }
  image.channels = 3;
  loaded.repair.channels_note = note.str();
  return loaded;
}

IntegerPixels ReadIntegerPixels(const std::string& path, const ReadOptions& options) {
  if (!(options.max_megapixels > 0)) throw InputError("--max-megapixels must be positive");
  ImageSpec spec;
  auto in = OpenInput(path, &spec);
  CheckSize(path, spec, options);
  IntegerPixels out;
  out.metadata = MetadataFromSpec(path, *in, spec);
  if (out.metadata.is_float_file || spec.format.size() > 2) {
    throw InputError(path + ": has " + std::string(spec.format.c_str()) +
                     " pixels, not 8- or 16-bit integers");
  }
  out.width = spec.width;
  out.height = spec.height;
  out.channels = spec.nchannels;
  out.bits = spec.format.size() == 1 ? 8 : 16;
  out.srgb_encoded = IsSrgbEncoded(out.metadata, options);
  // As ReadImage: scanline files in bands, so that a truncated file fails
  // before memory for its whole declared size is used.
  const size_t row_values = static_cast<size_t>(spec.width) * spec.nchannels;
  const size_t total = row_values * spec.height;
  auto read = [&](auto& values, TypeDesc type) {
    if (spec.tile_width > 0) {
      values.assign(total, 0);
      return in->read_image(0, 0, 0, spec.nchannels, type, values.data());
    }
    values.reserve(total);
    bool ok = true;
    for (int y0 = 0; y0 < spec.height && ok; y0 += kReadBandRows) {
      const int y1 = std::min(spec.height, y0 + kReadBandRows);
      values.resize(static_cast<size_t>(y1) * row_values);
      ok = in->read_scanlines(0, 0, spec.y + y0, spec.y + y1, 0, 0, spec.nchannels, type,
                              values.data() + y0 * row_values);
    }
    return ok;
  };
  const bool ok =
      out.bits == 8 ? read(out.bytes, TypeDesc::UINT8) : read(out.words, TypeDesc::UINT16);
  // As in ReadImage: libjpeg reports a truncated file but may still return
  // success with the missing part filled in grey.
  if (!ok || in->has_error()) {
    std::string why = in->geterror();
    if (why.empty()) why = "read failed";
    throw InputError(path + ": the image data is damaged or truncated: " + why);
  }
  in->close();
  if (out.bits == 8) {
    PlaceInDisplayWindow(spec, &out.width, &out.height, &out.bytes, &out.outside_data_window);
    ShowAsOriented(out.metadata.orientation, TypeDesc::UINT8, out.channels, &out.width, &out.height,
                   &out.bytes);
  } else {
    PlaceInDisplayWindow(spec, &out.width, &out.height, &out.words, &out.outside_data_window);
    ShowAsOriented(out.metadata.orientation, TypeDesc::UINT16, out.channels, &out.width,
                   &out.height, &out.words);
  }
  ShowMaskAsOriented(out.metadata.orientation, &out.outside_data_window);
  return out;
}

const std::vector<std::string>& ExrCompressionNames() {
  static const std::vector<std::string> names = {"none",  "rle", "zips", "zip",  "piz",
                                                 "pxr24", "b44", "b44a", "dwaa", "dwab"};
  return names;
}

bool IsExrCompression(const std::string& name) {
  const auto& names = ExrCompressionNames();
  return std::find(names.begin(), names.end(), name) != names.end();
}

bool IsLossyExrCompression(const std::string& name) {
  return IsExrCompression(name) && name != "none" && name != "rle" && name != "zips" &&
         name != "zip" && name != "piz";
}

std::string ExrCompressionError(const std::string& option, const std::string& name) {
  if (IsExrCompression(name)) return "";
  return option +
         " must be piz, zip, zips, rle or none (lossless), or pxr24, b44, b44a, dwaa or dwab "
         "(lossy) (got '" +
         name + "')";
}

// The storage type of a write: the options' format, 8-bit for formats that
// hold no floats (PNG, JPEG).
TypeDesc StorageType(const ImageOutput& out, const WriteOptions& options) {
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
  if (!out.supports("channelformats") && (type == TypeDesc::HALF || type == TypeDesc::FLOAT) &&
      (out.format_name() == std::string("png") || out.format_name() == std::string("jpeg"))) {
    type = TypeDesc::UINT8;
  }
  return type;
}

// The header: size, the channels written (the first `channels` of each
// pixel) and their formats, the envmap and other attributes.
ImageSpec MakeSpec(const Image& image, const WriteOptions& options, const ImageOutput& out,
                   TypeDesc type) {
  const bool integer = !type.is_floating_point();
  // The channels written: the first `channels` of each pixel.
  const int channels = options.colour_only ? (image.channels >= 3 ? 3 : 1) : image.channels;
  ImageSpec spec(image.width, image.height, channels, type);
  if (!options.channel_names.empty()) {
    MB_CHECK_EQ(static_cast<int>(options.channel_names.size()), channels);
    spec.channelnames = options.channel_names;
  }
  if (type == TypeDesc::HALF && !options.float_channels.empty() && out.supports("channelformats")) {
    spec.channelformats.assign(channels, TypeDesc::HALF);
    for (int c = 0; c < channels; ++c) {
      const auto& f = options.float_channels;
      if (std::find(f.begin(), f.end(), spec.channelnames[c]) != f.end()) {
        spec.channelformats[c] = TypeDesc::FLOAT;
      }
    }
  }
  for (int c = 0; c < channels; ++c) {
    if (spec.channelnames[c] == "A" || spec.channelnames[c] == "alpha") spec.alpha_channel = c;
  }
  if (options.envmap == EnvmapKind::kLatLong)
    spec.attribute("textureformat", "LatLong Environment");
  if (options.envmap == EnvmapKind::kCube) spec.attribute("textureformat", "CubeFace Environment");
  if (options.exposure_time_s) spec.attribute("ExposureTime", float(*options.exposure_time_s));
  spec.attribute("oiio:ColorSpace", integer ? "sRGB" : "Linear");
  spec.attribute("Software", "mirrorball");
  // PNGs here are previews, overlays and test renders: zlib's fastest level
  // writes a 16-megapixel overlay in 40 % of the time of the default level
  // (6), for a file 17 % larger.
  spec.attribute("png:compressionLevel", 1);
  MB_CHECK(IsExrCompression(options.compression));
  if (out.format_name() == std::string("openexr"))
    spec.attribute("compression", options.compression);
  // Last, so that callers can override the defaults (e.g. a linear 16-bit file).
  for (const auto& [key, value] : options.attributes) spec.attribute(key, value);
  for (const auto& [key, value] : options.float_attributes) spec.attribute(key, value);
  for (const auto& [key, value] : options.int_attributes) spec.attribute(key, value);

  return spec;
}

// The pixels as they are written: a pointer to them (the image's own, or
// one of the buffers here) and their type.
struct WritePixels {
  std::vector<float> floats;
  std::vector<std::uint8_t> bytes8;
  std::vector<std::uint16_t> words16;
  const void* data = nullptr;
  TypeDesc type = TypeDesc::FLOAT;
};

// Linear values to 8- or 16-bit codes: sRGB-encoded after the exposure
// (alpha linear), quantised here (rounding to nearest, as OIIO does) so that
// no float copy of a large image is needed.
void EncodeIntegers(const Image& image, const ImageSpec& spec, TypeDesc type, double exposure_stops,
                    WritePixels* px) {
  const int channels = spec.nchannels;
  std::vector<std::uint8_t>& bytes8 = px->bytes8;
  std::vector<std::uint16_t>& words16 = px->words16;
  const float gain = static_cast<float>(std::exp2(exposure_stops));
  const bool wide = type == TypeDesc::UINT16;
  const std::size_t count = static_cast<std::size_t>(image.width) * image.height;
  if (wide) {
    words16.resize(count * channels);
  } else {
    bytes8.resize(count * channels);
  }
  const Srgb8Encoder& srgb8 = Srgb8Encoder::Get();
  auto linear_code = [](float v, float top) {
    const float unit = std::isfinite(v) ? std::min(std::max(v, 0.0f), 1.0f) : 0.0f;
    return static_cast<std::uint32_t>(unit * top + 0.5f);
  };
  for (std::size_t p = 0; p < count; ++p) {
    const float* in = image.pixels.data() + p * image.channels;
    for (int c = 0; c < channels; ++c) {
      const std::size_t i = p * channels + c;
      if (c == spec.alpha_channel) {
        const std::uint32_t q = linear_code(in[c], wide ? 65535.0f : 255.0f);
        if (wide) {
          words16[i] = static_cast<std::uint16_t>(q);
        } else {
          bytes8[i] = static_cast<std::uint8_t>(q);
        }
      } else if (wide) {
        // +infinity is white, as in the 8-bit encoder; NaN black.
        words16[i] = static_cast<std::uint16_t>(
            linear_code(std::min(LinearToSrgb(in[c] * gain), 1.0f), 65535.0f));
      } else {
        bytes8[i] = srgb8(in[c] * gain);
      }
    }
  }
  px->data = wide ? static_cast<const void*>(words16.data()) : bytes8.data();
  px->type = wide ? TypeDesc::UINT16 : TypeDesc::UINT8;
}

// Float data: only the channels written, and in a half file values beyond
// the half range clamped to it (NaN to 0; the channels stored as float
// excepted), copied only when needed.
void PrepareFloats(const Image& image, const ImageSpec& spec, TypeDesc type, WritePixels* px) {
  const int channels = spec.nchannels;
  std::vector<float>& pixels = px->floats;
  const void*& data = px->data;
  data = image.pixels.data();
  if (channels != image.channels) {
    const std::size_t count = static_cast<std::size_t>(image.width) * image.height;
    pixels.resize(count * channels);
    for (std::size_t p = 0; p < count; ++p)
      for (int c = 0; c < channels; ++c)
        pixels[p * channels + c] = image.pixels[p * image.channels + c];
    data = pixels.data();
  }
  if (type == TypeDesc::HALF) {
    // Beyond the half range a value would be stored as infinity (the
    // channels stored as float excepted).
    std::vector<bool> half(channels, true);
    for (int c = 0; c < channels && !spec.channelformats.empty(); ++c) {
      half[c] = spec.channelformats[c] == TypeDesc::HALF;
    }
    auto outside = [](float v) { return !(std::abs(v) <= kHalfMax); };
    const float* values = pixels.empty() ? image.pixels.data() : pixels.data();
    const std::size_t n = static_cast<std::size_t>(image.width) * image.height * channels;
    bool any = false;
    for (std::size_t i = 0; i < n && !any; ++i) any = half[i % channels] && outside(values[i]);
    if (any && pixels.empty()) {
      pixels.assign(image.pixels.begin(), image.pixels.end());
      data = pixels.data();
    }
    for (std::size_t i = 0; i < pixels.size() && any; ++i) {
      if (!half[i % channels]) continue;
      float& v = pixels[i];
      if (std::isnan(v)) v = 0.0f;
      v = std::clamp(v, -kHalfMax, kHalfMax);
    }
  }
}

// Encodes (OpenEXR, PNG, JPEG, Radiance HDR in memory, then written by
// WriteFileAtomic; other formats by OIIO into the temporary file) and puts
// the file in place. Throws OutputError.
void EncodeAndWrite(std::unique_ptr<ImageOutput> out, const std::string& path,
                    const ImageSpec& spec, const WritePixels& px, const WriteOptions& options) {
  const void* data = px.data;
  const TypeDesc data_type = px.type;
  // OpenEXR, PNG, JPEG and Radiance HDR are encoded in memory, then written
  // by WriteFileAtomic, which checks every write: OIIO's PNG writer does not
  // notice a full disk, and libjpeg's default error handler calls exit() on a
  // failed write. Other formats (TIFF: OIIO 2.4 writes a broken directory to
  // memory) are written to the temporary file by OIIO itself.
  const std::string format = out->format_name();
  const bool in_memory =
      (format == "openexr" || format == "png" || format == "jpeg" || format == "hdr") &&
      out->supports("ioproxy");
  std::vector<unsigned char> encoded;
  OIIO::Filesystem::IOVecOutput proxy(encoded);
  std::string tmp;
  bool ok = true;
  if (in_memory) {
    ok = out->set_ioproxy(&proxy) && out->open(path, spec);
  } else {
    tmp = MakeTempPath(path);
    RegisterTempFile(tmp);
    ok = out->open(tmp, spec);
  }
  ok = ok && out->write_image(data_type, data) && out->close();
  std::string why = ok ? "" : out->geterror();
  const bool jpeg = format == "jpeg";
  out.reset();
  if (ok && jpeg && in_memory && options.exposure_time_s &&
      !PatchJpegExposureTime(&encoded, *options.exposure_time_s)) {
    ok = false;
    why = "could not record the exposure time in the EXIF block";
  }
  if (!ok) {
    if (!tmp.empty()) DiscardTempFile(tmp);
    throw OutputError(path + ": cannot write: " + (why.empty() ? "write failed" : why));
  }
  if (in_memory) {
    WriteFileAtomic(path, encoded.data(), encoded.size());
  } else {
    FinishTempFile(tmp, path);
  }
}

void WriteImage(const std::string& path, const Image& image, const WriteOptions& options) {
  MB_CHECK(!image.empty());
  const fs::path dest(path);
  // Same folder (so rename is atomic), same extension (so OIIO picks the
  // format), hidden name; checks the folder and that `path` is no input.
  // Checked before the (possibly long) encoding; WriteFileAtomic checks again.
  CheckOutputPath(path);
  auto out = ImageOutput::create(path);
  if (!out) {
    throw OutputError(path + ": cannot write: no image format for extension '" +
                      dest.extension().string() + "'");
  }
  const TypeDesc type = StorageType(*out, options);
  const ImageSpec spec = MakeSpec(image, options, *out, type);
  WritePixels px;
  if (!type.is_floating_point() && image.encoding == Encoding::kLinear) {
    EncodeIntegers(image, spec, type, options.exposure_stops, &px);
  } else {
    PrepareFloats(image, spec, type, &px);
  }
  EncodeAndWrite(std::move(out), path, spec, px, options);
}

}  // namespace mb
