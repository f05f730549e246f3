#include "pipeline/merge_job.h"

#include <algorithm>
#include <cctype>
#include <filesystem>

#include <nlohmann/json.hpp>

#include "capture/image_io.h"
#include "core/error.h"
#include "core/file_util.h"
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
bool SamePath(const std::string& a, const std::string& b) {
  std::error_code ec;
  const fs::path pa = fs::weakly_canonical(fs::absolute(a), ec);
  const fs::path pb = fs::weakly_canonical(fs::absolute(b), ec);
  return pa == pb;
}

std::string FolderProblem(const std::string& path) {
  const fs::path p(path);
  const fs::path dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
  std::error_code ec;
  if (!fs::is_directory(dir, ec))
    return path + ": cannot write: folder " + dir.string() + " does not exist";
  if (fs::is_directory(p, ec)) return path + ": cannot write: is a folder";
  return "";
}

}  // namespace

std::string MergeJobOptions::ValidationError() const {
  if (photos.empty()) return "no photos given";
  if (out_path.empty()) return "--out: no output file given";
  const std::string ext = LowerExtension(out_path);
  if (ext != ".exr" && ext != ".hdr") {
    return "--out " + out_path + ": the merged radiance needs a float format (.exr or .hdr)";
  }
  if (!mask_path.empty() && LowerExtension(mask_path) != ".png") {
    return "--mask " + mask_path + ": the mask is written as a PNG (.png)";
  }
  const std::vector<std::pair<std::string, std::string>> outputs = {
      {"--out", out_path}, {"--mask", mask_path}, {"--json", json_path}};
  for (size_t i = 0; i < outputs.size(); ++i) {
    const std::string& path = outputs[i].second;
    if (path.empty()) continue;
    for (const std::string& photo : photos) {
      if (SamePath(path, photo)) {
        return outputs[i].first + " " + path +
               ": is one of the photos; choose another output name (an input is never "
               "overwritten)";
      }
    }
    for (size_t k = i + 1; k < outputs.size(); ++k) {
      if (!outputs[k].second.empty() && SamePath(path, outputs[k].second)) {
        return outputs[i].first + " and " + outputs[k].first + " are the same file (" + path + ")";
      }
    }
  }
  return bracket.ValidationError();
}

MergedBracket RunMergeJob(const MergeJobOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  // Output folders before the (possibly long) merge.
  for (const std::string& path : {options.out_path, options.mask_path, options.json_path}) {
    if (path.empty()) continue;
    const std::string problem = FolderProblem(path);
    if (!problem.empty()) throw InputError(problem, kExitOutputError);
  }
  const MergedBracket merged = MergeBracket(options.photos, options.bracket);

  WriteOptions hdr;
  hdr.format = PixelFormat::kFloat;
  hdr.attributes["mirrorball:version"] = kVersion;
  hdr.attributes["mirrorball:response"] = merged.response_used;
  hdr.attributes["mirrorball:reference"] = merged.frames[merged.reference_index].path;
  hdr.attributes["mirrorball:radiance"] = "linear sensor value / exposure time (s)";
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
    WriteTextFileAtomic(options.json_path, j.dump(2) + "\n");
  }
  return merged;
}

}  // namespace mb
