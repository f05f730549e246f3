#include "core/xmp.h"

#include <cmath>
#include <cstdlib>
#include <exception>
#include <mutex>

// Exiv2 0.27's headers use std::auto_ptr.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"
#include <exiv2/exiv2.hpp>

namespace mb {
namespace {

// Exiv2's XMP toolkit is not thread-safe (its namespace registry is
// global): every use is serialised. Its log (warnings on stderr about a
// damaged packet) is muted: library code never prints, and the crop is
// optional.
std::mutex& Exiv2Mutex() {
  static std::mutex mutex;
  return mutex;
}

void InitialiseExiv2() {
  static std::once_flag once;
  std::call_once(once, [] {
    Exiv2::LogMsg::setLevel(Exiv2::LogMsg::mute);
    Exiv2::XmpParser::initialize();
  });
}

std::optional<std::string> Text(const Exiv2::XmpData& xmp, const char* key) {
  const auto it = xmp.findKey(Exiv2::XmpKey(key));
  if (it == xmp.end()) return std::nullopt;
  return it->toString();
}

// A number as XMP writes it ("0.171463"): the whole text, finite.
std::optional<double> Number(const Exiv2::XmpData& xmp, const char* key) {
  const std::optional<std::string> text = Text(xmp, key);
  if (!text || text->empty()) return std::nullopt;
  char* end = nullptr;
  const double value = std::strtod(text->c_str(), &end);
  if (end != text->c_str() + text->size() || !std::isfinite(value)) return std::nullopt;
  return value;
}

std::optional<FrameCrop> CropFromXmpData(const Exiv2::XmpData& xmp) {
  const std::optional<std::string> has_crop = Text(xmp, "Xmp.crs.HasCrop");
  if (!has_crop || (*has_crop != "True" && *has_crop != "true")) return std::nullopt;
  const auto left = Number(xmp, "Xmp.crs.CropLeft");
  const auto top = Number(xmp, "Xmp.crs.CropTop");
  const auto right = Number(xmp, "Xmp.crs.CropRight");
  const auto bottom = Number(xmp, "Xmp.crs.CropBottom");
  if (!left || !top || !right || !bottom) return std::nullopt;
  FrameCrop crop;
  crop.left = *left;
  crop.top = *top;
  crop.right = *right;
  crop.bottom = *bottom;
  crop.angle_deg = Number(xmp, "Xmp.crs.CropAngle").value_or(0.0);
  return crop;
}

}  // namespace

std::optional<FrameCrop> CropFromXmpPacket(const std::string& packet) {
  const std::lock_guard<std::mutex> lock(Exiv2Mutex());
  InitialiseExiv2();
  try {
    Exiv2::XmpData xmp;
    if (Exiv2::XmpParser::decode(xmp, packet) != 0) return std::nullopt;
    return CropFromXmpData(xmp);
  } catch (const std::exception&) {  // Exiv2::AnyError and std's
    return std::nullopt;
  }
}

std::optional<FrameCrop> ReadXmpCrop(const std::string& path) {
  const std::lock_guard<std::mutex> lock(Exiv2Mutex());
  InitialiseExiv2();
  try {
    Exiv2::Image::AutoPtr image = Exiv2::ImageFactory::open(path);
    if (image.get() == nullptr) return std::nullopt;
    image->readMetadata();
    return CropFromXmpData(image->xmpData());
  } catch (const std::exception&) {  // not a format Exiv2 reads, damaged metadata
    return std::nullopt;
  }
}

}  // namespace mb

#pragma GCC diagnostic pop
