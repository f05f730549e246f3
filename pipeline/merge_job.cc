#include "pipeline/merge_job.h"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/file_util.h"
#include "core/image_io.h"
#include "core/json_util.h"
#include "mb/version.h"

namespace mb {
namespace {

namespace fs = std::filesystem;

std::string LowerExtension(const std::string& path) {
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext;
}

// The same file? (Outputs need not exist yet.)
// Symbolic links and other spellings of a path are resolved; hard links are
// caught later by the OutputTransaction (same device and inode).
fs::path Resolved(const std::string& path) {
  std::error_code ec;
  fs::path p = fs::weakly_canonical(fs::absolute(path), ec);
  if (ec || p.empty()) p = fs::absolute(path).lexically_normal();
  return p;
}

bool SamePath(const std::string& a, const std::string& b) { return Resolved(a) == Resolved(b); }

// The outputs asked for, with their flags.
std::vector<std::pair<std::string, std::string>> Outputs(const MergeJobOptions& o) {
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto& [flag, path] : {std::pair<const char*, const std::string*>{"--out", &o.out_path},
                                   {"--mask", &o.mask_path},
                                   {"--json", &o.json_path}}) {
    if (!path->empty()) out.emplace_back(flag, *path);
  }
  return out;
}

}  // namespace

std::string MergeJobOptions::ValidationError() const {
  if (photos.empty()) return "no photos given";
  if (out_path.empty()) return "--out: no output file given";
  const std::string ext = LowerExtension(out_path);
  if (ext != ".exr" && ext != ".hdr") {
    return "--out " + out_path + ": the merged radiance needs a float format (.exr or .hdr)";
  }
  if (const std::string e = ExrCompressionError("--compression", compression); !e.empty()) return e;
  if (!mask_path.empty() && LowerExtension(mask_path) != ".png") {
    return "--mask " + mask_path + ": the mask is written as a PNG (.png)";
  }
  if (!bracket.exposures_s.empty() && bracket.exposures_s.size() != photos.size()) {
    return "--exposures gives " + std::to_string(bracket.exposures_s.size()) +
           " exposure times for " + std::to_string(photos.size()) +
           " photos (give one per photo, in the same order)";
  }
  const std::vector<std::pair<std::string, std::string>> outputs = Outputs(*this);
  for (size_t i = 0; i < outputs.size(); ++i) {
    for (size_t k = i + 1; k < outputs.size(); ++k) {
      if (SamePath(outputs[i].second, outputs[k].second)) {
        return outputs[i].first + " and " + outputs[k].first + " are the same file (" +
               outputs[i].second + ")";
      }
    }
  }
  return bracket.ValidationError();
}

std::string MergeJobOptions::OverwriteError() const {
  for (const auto& [flag, path] : Outputs(*this)) {
    for (const std::string& photo : photos) {
      if (SamePath(path, photo)) {
        return path + ": refusing to overwrite an input (" + flag +
               " is one of the photos; choose another output name)";
      }
    }
  }
  return "";
}

MergedBracket RunMergeJob(const MergeJobOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  const std::string overwrite = options.OverwriteError();
  if (!overwrite.empty()) throw OutputError(overwrite);
  // The output folders before the (possibly long) merge: missing, not a
  // folder, not writable (the writers check again).
  for (const auto& output : Outputs(options)) CheckOutputPath(output.second);
  const MergedBracket merged = MergeBracket(options.photos, options.bracket);

  WriteOptions hdr;
  hdr.format = PixelFormat::kFloat;
  hdr.compression = options.compression;
  hdr.attributes["mirrorball:version"] = kVersion;
  hdr.attributes["mirrorball:response"] = merged.response_used;
  hdr.attributes["mirrorball:reference"] = merged.frames[merged.reference_index].path;
  hdr.attributes["mirrorball:radiance"] = "linear sensor value / exposure time (s)";
  // The camera's EXIF, from the reference frame: `unwrap` and `calibrate` on
  // the merge start from its focal length as they would on the photos.
  {
    int w = 0, h = 0, c = 0;
    const ImageMetadata m = ReadImageMetadata(options.photos[merged.reference_index], &w, &h, &c);
    if (m.focal_length_mm) hdr.float_attributes["Exif:FocalLength"] = float(*m.focal_length_mm);
    if (m.focal_length_35mm) {
      hdr.int_attributes["Exif:FocalLengthIn35mmFilm"] =
          static_cast<int>(std::lround(*m.focal_length_35mm));
    }
    // The picture size and pixel density (calibrate/calibration.h
    // CheckExifFocal): whether the focal length applies to this picture.
    if (m.exif_width && m.exif_height) {
      hdr.int_attributes["Exif:PixelXDimension"] = *m.exif_width;
      hdr.int_attributes["Exif:PixelYDimension"] = *m.exif_height;
    }
    if (m.focal_plane_px_per_mm) {
      hdr.float_attributes["Exif:FocalPlaneXResolution"] = float(*m.focal_plane_px_per_mm);
      hdr.int_attributes["Exif:FocalPlaneResolutionUnit"] = 4;  // mm (read back as such)
    }
    if (m.f_number) hdr.float_attributes["FNumber"] = float(*m.f_number);
    if (!m.camera_make.empty()) hdr.attributes["Make"] = m.camera_make;
    if (!m.camera_model.empty()) hdr.attributes["Model"] = m.camera_model;
    // When it was taken: OpenEXR's capDate and utcOffset (UTC minus local),
    // and Exif:DateTimeOriginal, which `unwrap` reads back (capDate alone
    // cannot be told from the time of writing OpenImageIO puts there).
    if (!m.capture_time.empty()) {
      hdr.attributes["DateTime"] = m.capture_time;
      hdr.attributes["Exif:DateTimeOriginal"] = m.capture_time;
      if (m.capture_utc_offset_s) {
        hdr.float_attributes["utcOffset"] = static_cast<float>(-*m.capture_utc_offset_s);
      }
    }
  }
  WriteImage(options.out_path, merged.radiance, hdr);

  if (!options.mask_path.empty()) {
    // Display-encoded values are written as they are (0, 0.5, 1 -> 0, 128, 255).
    Image mask(merged.radiance.width, merged.radiance.height, 1, Encoding::kSrgb);
    for (size_t i = 0; i < merged.mask.size(); ++i) {
      const int v = merged.mask[i] == kMaskClipped   ? kMaskPngClipped
                    : merged.mask[i] == kMaskInvalid ? kMaskPngInvalid
                                                     : kMaskPngOk;
      mask.pixels[i] = static_cast<float>(v / 255.0);
    }
    WriteOptions png;
    png.format = PixelFormat::kUint8;
    png.channel_names = {"Y"};
    WriteImage(options.mask_path, mask, png);
  }

  if (!options.json_path.empty()) {
    nlohmann::json j;
    j["generated_by"] = std::string("mirrorball ") + kVersion + " merge";
    j["photos"] = options.photos;
    j["out"] = options.out_path;
    j["mask"] = options.mask_path.empty() ? nlohmann::json() : nlohmann::json(options.mask_path);
    j["mask_values"] = {
        {"ok", kMaskPngOk}, {"clipped", kMaskPngClipped}, {"invalid", kMaskPngInvalid}};
    j["merge"] = merged.ToJson();
    WriteTextFileAtomic(options.json_path, FiniteJsonText(j, options.json_path));
  }
  return merged;
}

}  // namespace mb
