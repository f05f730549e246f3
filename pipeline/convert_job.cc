#include "pipeline/convert_job.h"

#include <cmath>
#include <filesystem>
#include <iostream>
#include <sstream>

#include <Eigen/LU>

#include "core/diagnostics.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/image_io.h"
#include "mapgen/cube_layout.h"
#include "mapgen/env_resample.h"

namespace mb {
namespace {

namespace fs = std::filesystem;

// The aspect ratios taken for a lat-long map: 2:1, give or take a cropped or
// padded map. The same as the renderer's (synth/environment.cc), which is
// kept independent of mapgen.
constexpr double kMinLatLongAspect = 1.5;
constexpr double kMaxLatLongAspect = 2.5;

constexpr int kMaxMapSize = 32768;  // px; beyond this a map is surely a typo

// 0 = not asked for; the smallest map a projection can have is 2 px (a
// lat-long of width 4: its height is width / 2).
std::string CheckSize(const char* option, int value, int min_px) {
  if (value == 0) return "";
  if (value < min_px || value > kMaxMapSize) {
    std::ostringstream os;
    os << option << " must be between " << min_px << " and " << kMaxMapSize << " (got " << value
       << ")";
    return os.str();
  }
  return "";
}

}  // namespace

std::string ConvertOptions::ValidationError() const {
  if (input_path.empty()) return "no input environment given";
  if (out_dir.empty()) return "no output folder given (--out)";
  for (const std::string& e :
       {CheckSize("--latlong", latlong_width, 4), CheckSize("--cube", cube_size, 2),
        CheckSize("--angular", angular_size, 2), CheckSize("--spheremap", sphere_size, 2)}) {
    if (!e.empty()) return e;
  }
  if (latlong_width % 2 != 0) return "--latlong width must be even (the height is width / 2)";
  if (cube_layout != "strip" && cube_layout != "hcross" && cube_layout != "vcross" &&
      cube_layout != "faces") {
    return "--cube-layout must be strip, hcross, vcross or faces (got '" + cube_layout + "')";
  }
  if (latlong_width == 0 && cube_size == 0 && angular_size == 0 && sphere_size == 0) {
    return "no output map requested (give --latlong, --cube, --angular or --spheremap)";
  }
  if (threads < 0) return "--threads must be >= 0";
  if (!rotation.allFinite() || !(std::abs(rotation.determinant() - 1.0) < 1e-6) ||
      !((rotation * rotation.transpose() - Eigen::Matrix3d::Identity()).norm() < 1e-6)) {
    return "--rotate must be finite angles in degrees (the rotation is not a rotation matrix)";
  }
  if (!std::isfinite(preview_exposure)) return "--preview-exposure must be a number of stops";
  return ExrCompressionError("--compression", compression);
}

ConvertResult RunConvert(const ConvertOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  std::error_code ec;
  if (fs::exists(options.out_dir, ec) && !fs::is_directory(options.out_dir, ec)) {
    throw OutputError(options.out_dir + ": cannot write: it is not a folder");
  }
  const LoadedImage env = ReadPhoto(options.input_path, options.read);
  const std::string repaired = env.repair.Summary(options.input_path);
  if (!repaired.empty()) DiagnosticsOrDefault(options.diagnostics).Warn(repaired);
  if (env.image.width < 2 || env.image.height < 2) {
    throw InputError(options.input_path + ": too small for a lat-long environment");
  }
  const double aspect = static_cast<double>(env.image.width) / env.image.height;
  if (aspect < kMinLatLongAspect || aspect > kMaxLatLongAspect) {
    throw InputError(options.input_path + ": is " + std::to_string(env.image.width) + " x " +
                     std::to_string(env.image.height) +
                     ", not a lat-long environment (expected about 2:1; convert reads lat-long "
                     "maps, unwrap reads photos of the ball)");
  }

  EnvResampleOptions resample;
  resample.rotation = options.rotation;
  resample.threads = options.threads;
  MapWriteOptions write;
  write.format = options.format;
  write.compression = options.compression;
  write.attributes["mirrorball:source"] = fs::path(options.input_path).filename().string();
  const std::string ext = MapFileExtension(options.format);
  const fs::path input_abs = fs::weakly_canonical(options.input_path, ec);

  MakeOutputFolder(options.out_dir);  // removed again if the run fails (core/file_util.h)
  ConvertResult result;
  // Masked input pixels: the mask is resampled like the colours, and map
  // pixels it reaches get alpha 0.
  auto resample_map = [&](const MapProjection& proj) {
    Image map = ResampleLatLong(env.image, proj, resample);
    if (!env.repair.invalid_mask.empty()) {
      ClearWhereMasked(ResampleLatLong(env.repair.invalid_mask, proj, resample), &map);
    }
    return map;
  };
  auto emit = [&](const std::string& stem, const Image& map, MapType type) {
    const fs::path path = fs::path(options.out_dir) / (stem + ext);
    if (fs::weakly_canonical(path, ec) == input_abs) {
      throw OutputError(path.string() + ": refusing to overwrite the input");
    }
    WriteMap(path.string(), map, type, write);
    result.written.push_back(path.string());
    if (options.preview) {
      const fs::path preview = fs::path(options.out_dir) / (stem + "_preview.png");
      WritePreview(preview.string(), map, options.preview_exposure);
      result.written.push_back(preview.string());
    }
  };

  if (options.latlong_width > 0) {
    const LatLongProjection proj(options.latlong_width, options.latlong_width / 2);
    emit("latlong", resample_map(proj), MapType::kLatLong);
  }
  if (options.cube_size > 0) {
    const std::string& layout = options.cube_layout;
    if (layout == "hcross") {
      const CubeProjection proj(options.cube_size, CubeLayout::kHorizontalCross);
      emit("cube_hcross", resample_map(proj), proj.type());
    } else if (layout == "vcross") {
      const CubeProjection proj(options.cube_size, CubeLayout::kVerticalCross);
      emit("cube_vcross", resample_map(proj), proj.type());
    } else {
      const CubeProjection proj(options.cube_size, CubeLayout::kStrip);
      const Image strip = resample_map(proj);
      if (layout == "strip") {
        emit("cube", strip, MapType::kCube);
      } else {
        const auto faces = GlCubeFacesFromStrip(strip);
        // Separate faces are not an OpenEXR cube; they are labelled with
        // their GL face (mapgen/cube_layout.h).
        for (int f = 0; f < kNumGlCubeFaces; ++f) {
          write.attributes["mirrorball:cube_face"] = kGlCubeFaceNames[f];
          emit(std::string("cube_") + kGlCubeFaceNames[f], faces[f], MapType::kCube);
        }
        write.attributes.erase("mirrorball:cube_face");
      }
    }
  }
  if (options.angular_size > 0) {
    const AngularProjection proj(options.angular_size);
    emit("angular", resample_map(proj), MapType::kAngular);
  }
  if (options.sphere_size > 0) {
    const SphereProjection proj(options.sphere_size);
    emit("sphere", resample_map(proj), MapType::kSphere);
  }
  return result;
}

}  // namespace mb
