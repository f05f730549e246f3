#include "pipeline/unwrap_job.h"

#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "capture/image_io.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/outline.h"
#include "mapgen/cube_layout.h"
#include "mb/version.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

constexpr int kMaxMapSize = 16384;  // px, per side

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

std::string SizeError(const char* option, int value) {
  if (value == 0 || (value >= 2 && value <= kMaxMapSize)) return "";
  return std::string(option) + " must be between 2 and " + std::to_string(kMaxMapSize) +
         " px (got " + std::to_string(value) + ")";
}

json StatsJson(const UnwrapStats& s) {
  return {{"valid_fraction", s.valid_fraction},
          {"rim_band_fraction", s.rim_band_fraction},
          {"blind_cone_fraction", s.blind_cone_fraction},
          {"outside_photo_fraction", s.outside_photo_fraction},
          {"rim_band_px", s.rim_band_px},
          {"max_supersample_used", s.max_supersample_used}};
}

}  // namespace

std::string UnwrapJobOptions::ValidationError() const {
  if (photos.empty()) return "no photo given";
  if (photos.size() > 1) {
    return "several photos (an exposure bracket) are not supported yet: give one photo";
  }
  if (calib_path.empty()) {
    const std::string e = calibrate.ValidationError();
    if (!e.empty()) return e;
  }
  if (out_dir.empty()) return "no output folder given (--out)";
  for (const std::string& e :
       {SizeError("--latlong", latlong_width), SizeError("--cube", cube_size),
        SizeError("--angular", angular_size), SizeError("--spheremap", sphere_size)}) {
    if (!e.empty()) return e;
  }
  if (latlong_width % 2 != 0) return "--latlong width must be even (the height is width / 2)";
  if (cube_layout != "strip" && cube_layout != "hcross" && cube_layout != "vcross" &&
      cube_layout != "faces") {
    return "--cube-layout must be strip, hcross, vcross or faces (got '" + cube_layout + "')";
  }
  if (!latlong && !cube && angular_size == 0 && sphere_size == 0) return "no map requested";
  return unwrap.ValidationError();
}

UnwrapJobResult RunUnwrapJob(const UnwrapJobOptions& options) {
  const Clock::time_point start = Clock::now();
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  const std::string& photo_path = options.photos[0];

  // Everything that can be wrong with the inputs is checked before anything
  // is written.
  Clock::time_point t = Clock::now();
  const LoadedImage photo = ReadPhoto(photo_path, options.read);
  const std::string repaired = photo.repair.Summary(photo_path);
  if (!repaired.empty()) std::cerr << "mirrorball: warning: " << repaired << "\n";
  const double read_s = Seconds(t);
  Calibration calib;
  std::optional<PhotoCalibration> fitted;
  double calibrate_s = 0.0;
  if (!options.calib_path.empty()) {
    calib = ReadCalibrationFile(options.calib_path);
  } else {
    t = Clock::now();
    ExifFocal exif;
    exif.focal_mm = photo.metadata.focal_length_mm;
    exif.focal_35mm = photo.metadata.focal_length_35mm;
    fitted = CalibratePhoto(photo.image, photo_path, exif, options.calibrate);
    calib = fitted->calibration;
    calibrate_s = Seconds(t);
  }
  if (calib.camera.width() != photo.image.width || calib.camera.height() != photo.image.height) {
    throw InputError((options.calib_path.empty() ? photo_path : options.calib_path) +
                     ": the calibration is for " + std::to_string(calib.camera.width()) + " x " +
                     std::to_string(calib.camera.height()) + " photos, but " + photo_path + " is " +
                     std::to_string(photo.image.width) + " x " +
                     std::to_string(photo.image.height));
  }
  const BallCalibration& ball_calib = calib.balls[0];
  const MirrorBall ball = ball_calib.ball();
  const auto ellipse = OutlineEllipse(calib.camera, ball);
  const double radius_px = ellipse ? ellipse->EquivalentRadius() : 0.5 * photo.image.width;
  if (options.unwrap.mapping == BallMapping::kOrthographic && !ellipse) {
    throw InputError("the orthographic mapping needs a ball whose outline is an ellipse");
  }

  int latlong_width = options.latlong_width;
  if (latlong_width == 0) {
    latlong_width = 2 * static_cast<int>(std::lround(1.25 * radius_px));
    latlong_width = std::clamp(latlong_width, 64, kMaxMapSize);
  }
  const int cube_size = options.cube_size ? options.cube_size : std::max(16, latlong_width / 4);

  std::error_code ec;
  if (!fs::is_directory(options.out_dir, ec)) {
    const fs::path parent = fs::absolute(options.out_dir, ec).parent_path();
    if (!fs::is_directory(parent, ec)) {
      throw InputError(options.out_dir + ": cannot create the output folder: " + parent.string() +
                           (fs::exists(parent, ec) ? " is not a folder" : " does not exist"),
                       kExitOutputError);
    }
    if (!fs::create_directory(options.out_dir, ec)) {
      throw InputError(options.out_dir + ": cannot create the output folder: " + ec.message(),
                       kExitOutputError);
    }
  }
  const fs::path photo_abs = fs::weakly_canonical(photo_path, ec);

  MapWriteOptions write;
  write.format = options.format;
  {
    std::ostringstream os;
    os.precision(17);
    const auto& a = ball_calib.axis_in_cam;
    os << a.x() << "," << a.y() << "," << a.z();
    write.attributes["mirrorball:ball_axis_in_cam"] = os.str();
    os.str("");
    os << ball_calib.eps;
    write.attributes["mirrorball:ball_eps"] = os.str();
    os.str("");
    const auto d = calib.camera.distortion();
    os << calib.camera.fx() << "," << calib.camera.fy() << "," << calib.camera.cx() << ","
       << calib.camera.cy() << "," << d[0] << "," << d[1] << "," << d[2] << "," << d[3] << ","
       << d[4];
    write.attributes["mirrorball:camera_fx_fy_cx_cy_k1_k2_p1_p2_k3"] = os.str();
    os.str("");
    // The output frame: dir_in_output = output_from_world * dir_in_world.
    const Eigen::Matrix3d& r = options.unwrap.rotation;
    for (int i = 0; i < 9; ++i) os << (i ? "," : "") << r(i / 3, i % 3);
    write.attributes["mirrorball:output_from_world"] = os.str();
    os.str("");
    os << options.unwrap.rim_band_deg;
    write.attributes["mirrorball:rim_band_deg"] = os.str();
  }
  write.attributes["mirrorball:model"] = calib.model_chosen;
  write.attributes["mirrorball:filter"] = SampleFilterName(options.unwrap.filter);
  write.attributes["mirrorball:mapping"] =
      options.unwrap.mapping == BallMapping::kFiniteDistance ? "finite-distance" : "orthographic";
  write.attributes["mirrorball:source_photo"] = fs::path(photo_path).filename().string();
  const std::string ext = MapFileExtension(options.format);

  UnwrapJobResult result;
  json maps = json::array();
  json timings;
  timings["read_s"] = read_s;
  timings["detect_and_fit_s"] = calibrate_s;
  double resample_s = 0.0, write_s = 0.0;
  std::int64_t masked_map_pixels = 0;
  auto emit = [&](const std::string& stem, const Image& map, MapType type,
                  const UnwrapStats& stats) {
    t = Clock::now();
    const fs::path path = fs::path(options.out_dir) / (stem + ext);
    if (fs::weakly_canonical(path, ec) == photo_abs) {
      throw InputError(path.string() + ": refusing to overwrite the input", kExitOutputError);
    }
    WriteMap(path.string(), map, type, write);
    result.written.push_back(path.string());
    if (options.preview) {
      const fs::path preview = fs::path(options.out_dir) / (stem + "_preview.png");
      WritePreview(preview.string(), map, options.preview_exposure);
      result.written.push_back(preview.string());
    }
    write_s += Seconds(t);
    maps.push_back({{"file", path.filename().string()},
                    {"projection", MapTypeName(type)},
                    {"width", map.width},
                    {"height", map.height},
                    {"coverage", StatsJson(stats)}});
    if (!options.quiet) std::cerr << "wrote " << path.string() << "\n";
  };
  auto unwrap_to = [&](const MapProjection& proj, UnwrapStats* stats) {
    t = Clock::now();
    Image map = UnwrapBall(photo.image, calib.camera, ball, proj, options.unwrap, stats);
    if (!photo.repair.invalid_mask.empty()) {  // resampled like the photo: alpha 0 where it reaches
      masked_map_pixels += ClearWhereMasked(
          UnwrapBall(photo.repair.invalid_mask, calib.camera, ball, proj, options.unwrap), &map);
    }
    resample_s += Seconds(t);
    return map;
  };

  UnwrapStats latlong_stats;
  if (options.latlong) {
    const LatLongProjection proj(latlong_width, latlong_width / 2);
    const Image map = unwrap_to(proj, &latlong_stats);
    emit("latlong", map, MapType::kLatLong, latlong_stats);
  }
  if (options.cube) {
    UnwrapStats stats;
    const CubeProjection strip_proj(cube_size, CubeLayout::kStrip);
    const Image strip = unwrap_to(strip_proj, &stats);
    if (options.cube_layout == "strip") {
      emit("cube", strip, MapType::kCube, stats);
    } else if (options.cube_layout == "hcross") {
      emit("cube_hcross",
           ConvertCubeLayout(strip, CubeLayout::kStrip, CubeLayout::kHorizontalCross),
           MapType::kCubeHorizontalCross, stats);
    } else if (options.cube_layout == "vcross") {
      emit("cube_vcross", ConvertCubeLayout(strip, CubeLayout::kStrip, CubeLayout::kVerticalCross),
           MapType::kCubeVerticalCross, stats);
    } else {
      static const char* kFaceNames[6] = {"px", "nx", "py", "ny", "pz", "nz"};
      const auto faces = CubeFacesFromStrip(strip);
      for (int f = 0; f < 6; ++f) {
        write.attributes["mirrorball:cube_face"] = kFaceNames[f];
        emit(std::string("cube_") + kFaceNames[f], faces[f], MapType::kCube, stats);
      }
      write.attributes.erase("mirrorball:cube_face");
    }
  }
  if (options.angular_size > 0) {
    UnwrapStats stats;
    const AngularProjection proj(options.angular_size);
    emit("angular", unwrap_to(proj, &stats), MapType::kAngular, stats);
  }
  if (options.sphere_size > 0) {
    UnwrapStats stats;
    const SphereProjection proj(options.sphere_size);
    emit("sphere", unwrap_to(proj, &stats), MapType::kSphere, stats);
  }
  timings["resample_s"] = resample_s;
  timings["write_s"] = write_s;
  timings["total_s"] = Seconds(start);

  json report;
  report["tool"] = std::string("mirrorball ") + kVersion;
  report["photo"] = {{"file", photo_path},
                     {"width", photo.image.width},
                     {"height", photo.image.height},
                     {"format", photo.metadata.file_format},
                     {"bits_per_sample", photo.metadata.bits_per_sample},
                     {"decoded_from_srgb", !photo.metadata.is_float_file},
                     {"repair",
                      {{"nonfinite_pixels_masked", photo.repair.nonfinite_pixels},
                       {"transparent_pixels_masked", photo.repair.transparent_pixels},
                       {"negative_values_clamped", photo.repair.negative_values},
                       {"map_pixels_masked", masked_map_pixels},
                       {"channels", photo.repair.channels_note}}}};
  report["calibration"] = json::parse(CalibrationToJson(calib));
  report["calibration"]["file"] =
      options.calib_path.empty() ? "fitted from the photo" : options.calib_path;
  if (fitted) {
    const DetectedBall& d = fitted->detection;
    report["detection"] = {{"ellipse",
                            {{"center", {d.ellipse.center_px.x(), d.ellipse.center_px.y()}},
                             {"axes", {d.ellipse.semi_major_px, d.ellipse.semi_minor_px}},
                             {"angle_deg", d.ellipse.angle_deg}}},
                           {"rms_px", d.rms_px},
                           {"visible_fraction", d.visible_fraction},
                           {"confidence", d.confidence},
                           {"edge_points_used", d.edge_points_px.size()},
                           {"edge_points_rejected", d.rejected_points_px.size()}};
    const fs::path overlay = fs::path(options.out_dir) / "overlay.png";
    DetectResult one;
    one.image_width = photo.image.width;
    one.image_height = photo.image.height;
    one.balls.push_back(d);
    WritePreview(overlay.string(), DrawDetectOverlay(photo.image, one), 0.0);
    result.written.push_back(overlay.string());
  }
  report["ball_image"] = {{"equivalent_radius_px", radius_px}};
  if (ellipse) {
    report["ball_image"]["ellipse"] = {{"center", {ellipse->center_px.x(), ellipse->center_px.y()}},
                                       {"axes", {ellipse->semi_major_px, ellipse->semi_minor_px}},
                                       {"angle_deg", ellipse->angle_deg}};
  }
  report["resampling"] = {
      {"filter", SampleFilterName(options.unwrap.filter)},
      {"mapping",
       options.unwrap.mapping == BallMapping::kFiniteDistance ? "finite-distance" : "orthographic"},
      {"rim_band_deg", options.unwrap.rim_band_deg},
      {"rim_band_px", RimBandWidthPx(calib.camera, ball, options.unwrap.rim_band_deg)},
      {"blind_cone_half_angle_deg", ball.angular_radius_rad() * 180.0 / M_PI}};
  report["maps"] = maps;
  report["timings"] = timings;
  result.report_path = (fs::path(options.out_dir) / "report.json").string();
  WriteTextFileAtomic(result.report_path, report.dump(2) + "\n");
  result.written.push_back(result.report_path);
  if (!options.quiet) {
    std::cerr << "mirrorball: " << result.written.size() << " files in " << options.out_dir
              << " (read " << read_s << " s, resample " << resample_s << " s, write " << write_s
              << " s, total " << Seconds(start) << " s)\n";
  }
  return result;
}

}  // namespace mb
