#include "pipeline/validate_job.h"

#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <filesystem>
#include <iomanip>
#include <sstream>

#include "calibrate/calibration.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/frames.h"
#include "core/json_util.h"
#include "core/map_io.h"
#include "core/math_util.h"
#include "mb/version.h"
#include "synth/scene_json.h"
#include "validate/fit_validation.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using namespace synth;  // NOLINT: the truth's types (Scene, BallTruth, EnvSpec, ...)

// A map's output_from_world must be a rotation to this tolerance (written
// with 17 digits by the pipeline; 7 typed digits pass too).
constexpr double kRotationTolerance = 1e-6;

std::string Num(double v, int precision = 6) {
  std::ostringstream os;
  os.precision(precision);
  os << v;
  return os.str();
}

std::string Size(int w, int h) { return std::to_string(w) + " x " + std::to_string(h); }

// ---------------------------------------------------------------------------
// Files.

// Insertion-ordered, so that reports read in the order they are built.
using json = nlohmann::ordered_json;

std::vector<double> ParseNumbers(const std::string& text, const std::string& what) {
  const std::string bad = what + " '" + text + "': not a list of finite numbers";
  std::vector<double> values;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    errno = 0;
    char* end = nullptr;
    const double v = std::strtod(item.c_str(), &end);
    if (item.empty() || *end != '\0' || errno == ERANGE || !std::isfinite(v)) {
      throw InputError(bad);
    }
    values.push_back(v);
  }
  return values;
}

Eigen::Matrix3d ParseOutputFromWorld(const std::string& text, const std::string& path) {
  const std::string what = path + ": mirrorball:output_from_world";
  const std::vector<double> v = ParseNumbers(text, what);
  if (v.size() != 9) throw InputError(what + " must be 9 comma-separated numbers (row-major)");
  Eigen::Matrix3d m;
  for (int i = 0; i < 9; ++i) m(i / 3, i % 3) = v[i];
  if (!IsRotation(m, kRotationTolerance)) {
    throw InputError(what + " is not a rotation matrix (orthonormal, determinant +1)");
  }
  return m;
}

// balls[0].ellipse of a `mirrorball detect` JSON (capture/detect.h).
Ellipse ReadDetection(const std::string& path, const Scene& truth) {
  const std::string text = ReadTextFile(path);
  const nlohmann::json root = ParseJson(text, path);  // unordered: the helpers read it in place
  if (!root.is_object()) throw InputError(path + ": not a JSON object");
  if (root.contains("image") && root.at("image").is_object()) {
    const nlohmann::json& image = root.at("image");
    if (image.contains("width") && image.contains("height")) {
      const double w = JsonNumber(image, "width", path + " image");
      const double h = JsonNumber(image, "height", path + " image");
      if (w != truth.image.width_px || h != truth.image.height_px) {
        throw InputError(path + ": the detection is for a " + Num(w) + " x " + Num(h) +
                         " photo, but the truth photo is " +
                         Size(truth.image.width_px, truth.image.height_px));
      }
    }
  }
  const nlohmann::json& balls = JsonField(root, "balls", path);
  if (!balls.is_array() || balls.empty()) {
    throw InputError(path + ": 'balls' must be a non-empty array (no ball was detected)");
  }
  const std::string where = path + " balls[0].ellipse";
  const nlohmann::json& e = JsonField(balls[0], "ellipse", path + " balls[0]");
  Ellipse out;
  out.center_px = JsonVector2(e, "center", where);
  const Eigen::Vector2d axes = JsonVector2(e, "axes", where);
  out.semi_major_px = axes[0];
  out.semi_minor_px = axes[1];
  out.angle_deg = JsonNumber(e, "angle_deg", where);
  if (!(out.semi_minor_px > 0.0) || out.semi_major_px < out.semi_minor_px) {
    throw InputError(where +
                     ": axes must be [semi_major, semi_minor] with semi_major >= "
                     "semi_minor > 0");
  }
  return out;
}

void CheckOutputPath(const std::string& path, const std::string& flag,
                     const std::vector<std::string>& inputs) {
  const fs::path p(path);
  const fs::path dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    throw OutputError(flag + " " + path + ": folder " + dir.string() +
                      (fs::exists(dir, ec) ? " is not a folder" : " does not exist"));
  }
  if (fs::is_directory(p, ec)) {
    throw OutputError(flag + " " + path + ": is a folder");
  }
  const fs::path canonical = fs::weakly_canonical(p, ec);
  const std::string overwrite = flag + " " + path + ": refusing to overwrite an input";
  for (const std::string& input : inputs) {
    if (input.empty()) continue;
    if (fs::weakly_canonical(input, ec) == canonical) throw OutputError(overwrite);
  }
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

json Vec3Json(const Eigen::Vector3d& v) { return json::array({v[0], v[1], v[2]}); }

json StatsJson(const ErrorStats& s) {
  return {{"pixels", s.pixels},
          {"median", s.median},
          {"p95", s.p95},
          {"max", s.max},
          {"weighted_median", s.weighted_median},
          {"weighted_p95", s.weighted_p95},
          {"weighted_mean", s.weighted_mean}};
}

json EnergyJson(const EnergyStats& e) {
  return {{"ratio", e.ratio},
          {"ratio_rgb", Vec3Json(e.ratio_rgb)},
          {"pixels", e.pixels},
          {"solid_angle_sr", e.solid_angle_sr},
          {"truth_energy_fraction", e.truth_energy_fraction},
          {"truth_luminance", e.truth_luminance},
          {"map_luminance", e.map_luminance},
          {"truth_rgb", Vec3Json(e.truth_rgb)},
          {"map_rgb", Vec3Json(e.map_rgb)}};
}

json CountJson(const DirectionCount& c) {
  return {{"pixels", c.pixels}, {"sphere_fraction", c.sphere_fraction}};
}

json EllipseJson(const Ellipse& e) {
  return {{"center_px", {e.center_px.x(), e.center_px.y()}},
          {"semi_major_px", e.semi_major_px},
          {"semi_minor_px", e.semi_minor_px},
          {"angle_deg", e.angle_deg}};
}

std::string EnvDescription(const EnvSpec& env) {
  switch (env.source) {
    case EnvSource::kFile:
      return "file " + env.file;
    case EnvSource::kConstant:
      return "constant";
    case EnvSource::kDirection:
      return "direction";
    case EnvSource::kChecker:
      return "checker";
    case EnvSource::kSky:
      return "sky";
  }
  return "";
}

std::string ReflectanceDescription(const ReflectanceSpec& r) {
  if (r.model == ReflectanceModel::kConstant) return "constant " + Num(r.value);
  return "fresnel n " + Num(r.n) + ", k " + Num(r.k);
}

// The map to validate and what its header says (projection, frame,
// alpha channel); the map options with its alpha channel and the heat map.
struct MapInput {
  Image map;
  MapType type = MapType::kLatLong;
  std::string projection_source;
  Eigen::Matrix3d output_from_world = Eigen::Matrix3d::Identity();
  std::string alpha_name;
  MapHeader header;
  MapValidationOptions options;
};

// Throws InputError naming the file: unreadable, no known projection, a
// size that does not fit it, a single cube face, no colour channel.
MapInput ReadMapInput(const ValidateOptions& options) {
  MapInput in;
  in.options = options.map;
  if (options.map_path.empty()) return in;
  Image& map = in.map;
  MapType& type = in.type;
  std::string& projection_source = in.projection_source;
  Eigen::Matrix3d& output_from_world = in.output_from_world;
  std::string& alpha_name = in.alpha_name;
  MapHeader& header = in.header;
  MapValidationOptions& map_options = in.options;
  const std::string& path = options.map_path;
  ReadOptions read;
  read.max_megapixels = options.max_megapixels;
  map = ReadImage(path, read).image;  // missing, unreadable, damaged: InputError
  header = ReadMapHeader(path);
  if (!options.projection.empty()) {
    MapTypeFromName(options.projection, &type);
    projection_source = "--projection";
    if (!header.projection.empty() && header.projection != options.projection) {
      projection_source += " (the file says " + header.projection + ")";
    }
  } else if (!header.projection.empty()) {
    if (!MapTypeFromName(header.projection, &type)) {
      throw InputError(path + ": unknown mirrorball:projection '" + header.projection +
                       "'; give --projection");
    }
    projection_source = "mirrorball:projection";
  } else if (header.textureformat == "LatLong Environment") {
    type = MapType::kLatLong;
    projection_source = "envmap (latlong)";
  } else if (header.textureformat == "CubeFace Environment") {
    type = MapType::kCube;
    projection_source = "envmap (cube)";
  } else {
    throw InputError(path +
                     ": no known projection (the file has no mirrorball:projection or OpenEXR "
                     "envmap attribute); give --projection latlong, cube, cube_hcross, "
                     "cube_vcross, angular or sphere");
  }
  if (type == MapType::kCube && !header.cube_face.empty() && map.width == map.height) {
    throw InputError(path + ": a single cube face (mirrorball:cube_face " + header.cube_face +
                     ") cannot be validated on its own; validate the strip or a cross");
  }
  try {
    ProjectionForMap(type, map.width, map.height);  // the size check, naming the file
  } catch (const InputError& e) {
    throw InputError(path + ": " + e.what());
  }
  if (!header.output_from_world.empty()) {
    output_from_world = ParseOutputFromWorld(header.output_from_world, path);
  }
  map_options.alpha_channel = -1;
  for (int c = static_cast<int>(header.channel_names.size()) - 1; c >= 0; --c) {
    if (header.channel_names[c] == "A" && c < map.channels) {
      map_options.alpha_channel = c;
      alpha_name = "A";
      break;
    }
  }
  if (map_options.alpha_channel == 0) {
    throw InputError(path + ": the map has no colour channel before its alpha channel A");
  }
  map_options.make_heatmap = !options.heatmap_path.empty();
  return in;
}

// The detection and/or the calibration to validate (a calibration of
// several photos: the ball of the truth's photo, by file name, as unwrap
// picks it). A calibration of a resized copy of the photo is scaled to it
// (`scaled` says from what); other sizes are refused (InputError).
FitEstimate ReadFitEstimate(const ValidateOptions& options, const Scene& truth,
                            std::optional<SizeScaling>* scaled) {
  FitEstimate estimate;
  if (!options.detection_path.empty()) {
    estimate.outline = ReadDetection(options.detection_path, truth);
  }
  if (!options.calib_path.empty()) {
    // A calibration of a resized copy of the truth's photo is scaled to it,
    // as unwrap does; any other size is refused.
    const Calibration calib =
        CalibrationForPhotoSize(ReadCalibrationFile(options.calib_path), truth.image.width_px,
                                truth.image.height_px, options.calib_path, options.truth_path);
    *scaled = calib.scaled;
    estimate.camera = calib.camera;
    // In a calibration of several photos, the ball of the truth's photo (its
    // first output, by file name, as unwrap picks it).
    std::string photo = options.truth_path;
    const json truth_json = json::parse(ReadTextFile(options.truth_path), nullptr, false);
    if (truth_json.is_object() && truth_json.contains("outputs") &&
        truth_json["outputs"].is_array() && !truth_json["outputs"].empty() &&
        truth_json["outputs"][0].is_object() && truth_json["outputs"][0].contains("file") &&
        truth_json["outputs"][0]["file"].is_string()) {
      photo = truth_json["outputs"][0]["file"].get<std::string>();
    }
    estimate.ball = BallForPhoto(calib, photo, options.calib_path).ball();
  }

  return estimate;
}

json TruthJson(const ValidateOptions& options, const Scene& truth) {
  const BallTruth bt = ComputeBallTruth(truth, 0);
  return {{"file", options.truth_path},
          {"eps", bt.eps},
          {"distance_over_radius", bt.distance_over_radius},
          {"blind_cone_half_angle_deg", bt.angular_radius_deg},
          {"env", EnvDescription(truth.env)},
          {"reflectance", ReflectanceDescription(truth.reflectance)}};
}

json MapReportJson(const ValidateOptions& options, const MapInput& in,
                   const MapValidationResult& mr) {
  const Image& map = in.map;
  const MapValidationOptions& map_options = in.options;
  const MapHeader& header = in.header;
  const Eigen::Matrix3d& output_from_world = in.output_from_world;
  const MapType type = in.type;
  const std::string& projection_source = in.projection_source;
  const std::string& alpha_name = in.alpha_name;
  json m;
  m["file"] = options.map_path;
  m["projection"] = MapTypeName(type);
  m["projection_source"] = projection_source;
  m["width"] = map.width;
  m["height"] = map.height;
  m["channels"] = map.channels;
  m["alpha_channel"] = alpha_name.empty() ? json(nullptr) : json(alpha_name);
  json mat = json::array();
  for (int i = 0; i < 9; ++i) mat.push_back(output_from_world(i / 3, i % 3));
  m["output_from_world"] = mat;
  m["output_from_world_source"] =
      header.output_from_world.empty() ? "identity (no attribute)" : "mirrorball:output_from_world";
  m["rim_band_deg"] = mr.rim_band_deg;
  // The rim band the map itself masked (its alpha), as written by unwrap.
  char* end = nullptr;
  const double map_rim = std::strtod(header.rim_band_deg.c_str(), &end);
  m["map_rim_band_deg"] = !header.rim_band_deg.empty() && *end == '\0' && std::isfinite(map_rim)
                              ? json(map_rim)
                              : json(nullptr);
  m["total_solid_angle_sr"] = mr.total_solid_angle_sr;
  m["coverage"] = {{"valid_fraction", mr.coverage_fraction},
                   {"shown_valid_fraction", mr.shown_coverage_fraction},
                   {"claimed_unseen_fraction", mr.claimed_unseen_fraction}};
  m["directions"] = {
      {"no_direction", CountJson(mr.no_direction)}, {"blind_cone", CountJson(mr.blind_cone)},
      {"rim_band", CountJson(mr.rim_band)},         {"outside_photo", CountJson(mr.outside_photo)},
      {"map_invalid", CountJson(mr.map_invalid)},   {"map_nonfinite", CountJson(mr.map_nonfinite)},
      {"compared", CountJson(mr.compared)}};
  m["radiometric"] = {{"radiance_scale", mr.radiance_scale},
                      {"scale_fitted", map_options.fit_scale},
                      {"truth_includes_reflectance", map_options.truth_includes_reflectance},
                      {"luminance_ratio_median", mr.luminance_ratio_median},
                      {"relative_error_floor", mr.relative_error_floor},
                      {"relative_error", StatsJson(mr.relative_error)},
                      {"log_rmse_stops", mr.log_rmse_stops},
                      {"log_psnr_db", mr.log_psnr_db},
                      {"psnr_range_stops", mr.psnr_range_stops},
                      {"energy", EnergyJson(mr.energy)}};
  json bright = EnergyJson(mr.bright_energy);
  bright["min_energy_fraction"] = mr.bright_energy_fraction;
  bright["threshold_luminance"] = mr.bright_threshold_luminance;
  m["radiometric"]["bright_energy"] = bright;
  json g = {{"available", mr.geometric_available}};
  if (mr.geometric_available) {
    g["error_deg"] = StatsJson(mr.geometric_error_deg);
    g["undecodable_pixels"] = mr.undecodable_pixels;
  } else {
    g["note"] = mr.geometric_note;
  }
  m["geometric"] = g;
  if (!options.heatmap_path.empty()) {
    m["heatmap"] = {{"file", options.heatmap_path},
                    {"quantity", mr.geometric_available ? "geometric_error_deg" : "relative_error"},
                    {"scale", mr.geometric_available ? "0 to " + Num(map_options.heatmap_max_deg) +
                                                           " deg, dark blue to red"
                                                     : "log10 from 0.001 to 1, dark blue to red"},
                    {"legend",
                     "grey: blind cone, rim band or outside the photo; dark magenta: map "
                     "invalid or non-finite; black: no direction"}};
  }
  return m;
}

// The detection's and the calibration's errors, into `report`.
void AddFitReports(const ValidateOptions& options, const Scene& truth, const FitEstimate& estimate,
                   const MapValidationOptions& map_options, json* report_out) {
  json& report = *report_out;
  if (estimate.outline || estimate.camera) {
    const FitValidationResult fr = ValidateFit(truth, estimate, map_options.rim_band_deg);
    if (fr.has_detection) {
      json d;
      d["file"] = options.detection_path;
      d["truth_ellipse"] =
          fr.truth_ellipse_available ? EllipseJson(fr.truth_ellipse) : json(nullptr);
      d["detected_ellipse"] = EllipseJson(fr.detected_ellipse);
      d["center_error_px"] = fr.center_error_px;
      d["center_offset_px"] = {fr.center_offset_px.x(), fr.center_offset_px.y()};
      d["semi_major_error_px"] = fr.semi_major_error_px;
      d["semi_minor_error_px"] = fr.semi_minor_error_px;
      d["angle_error_deg"] = FiniteOrNull(fr.angle_error_deg);  // null: the truth is a circle
      d["outline_rms_px"] = fr.outline_rms_px;
      d["outline_max_px"] = fr.outline_max_px;
      if (!fr.truth_ellipse_available) {
        d["note"] =
            "the truth camera has lens distortion: its outline is not an ellipse; only "
            "the outline residual is compared";
      }
      report["detection"] = d;
    }
    if (fr.has_calibration) {
      report["calibration"] = {{"file", options.calib_path},
                               {"axis_error_deg", fr.axis_error_deg},
                               {"eps_rel_error", fr.eps_rel_error},
                               {"focal_rel_error", fr.focal_rel_error},
                               {"fy_rel_error", fr.fy_rel_error},
                               {"principal_point_error_px", fr.principal_point_error_px},
                               {"outline_rms_px", fr.calib_outline_rms_px},
                               {"outline_max_px", fr.calib_outline_max_px},
                               {"direction_error_deg", StatsJson(fr.direction_error_deg)},
                               {"direction_misses", fr.direction_misses}};
    }
  }
}

json DefinitionsJson(const MapValidationOptions& map_options) {
  return {
      {"relative_error",
       "|L_map / s - L_truth| / max(L_truth, floor), L = mean of R, G, B; floor = " +
           Num(map_options.relative_floor_fraction) +
           " x the median truth luminance; weighted = by solid angle"},
      {"log_psnr_db", "20 log10(range / RMSE of log2 luminance), range " +
                          Num(map_options.psnr_range_stops) + " stops"},
      {"geometric_error_deg",
       "angle between the direction decoded from the map's RGB "
       "(normalize(2 rgb - 1) in the env frame) and the pixel's own"},
      {"energy",
       "solid-angle integral of radiance (per channel and L) over the compared directions, map / "
       "s over truth; bright_energy: the same over the compared directions whose truth L is at "
       "least threshold_luminance, the brightest ones holding min_energy_fraction of the truth's "
       "energy"},
      {"coverage", "solid-angle fraction of the sphere with alpha > 0.5"},
      {"directions", "each map pixel in the first class that applies, in the order listed"}};
}

}  // namespace

// ---------------------------------------------------------------------------

std::string ValidateOptions::ValidationError() const {
  if (truth_path.empty())
    return "no truth given (--truth TRUTH.json, written by 'mirrorball render')";
  if (map_path.empty() && detection_path.empty() && calib_path.empty()) {
    return "nothing to validate: give --map, --detection and/or --calib";
  }
  if (!heatmap_path.empty() && map_path.empty()) return "--heatmap needs --map";
  if (!heatmap_path.empty() && heatmap_path == json_path) {
    return "--heatmap and --json must be different files";
  }
  if (!projection.empty()) {
    MapType type;
    if (!MapTypeFromName(projection, &type)) {
      return "--projection must be latlong, cube, cube_hcross, cube_vcross, angular or sphere "
             "(got '" +
             projection + "')";
    }
  }
  if (!heatmap_path.empty()) {
    const std::string ext = Lower(fs::path(heatmap_path).extension().string());
    if (ext != ".png" && ext != ".jpg" && ext != ".jpeg" && ext != ".tif" && ext != ".tiff" &&
        ext != ".exr") {
      return "--heatmap " + heatmap_path + ": unknown image type (use .png, .jpg, .tif or .exr)";
    }
  }
  return map.ValidationError();
}

std::string RunValidate(const ValidateOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);

  // Every input is read and checked before anything is written.
  Scene truth = ReadSceneFile(options.truth_path);
  try {
    ValidateScene(truth);
  } catch (const InputError& e) {
    throw InputError(options.truth_path + ": " + e.what());
  }
  const std::vector<std::string> inputs = {options.truth_path,     options.map_path,
                                           options.detection_path, options.calib_path,
                                           truth.env.file,         truth.background.file};
  if (!options.json_path.empty()) CheckOutputPath(options.json_path, "--json", inputs);
  if (!options.heatmap_path.empty()) CheckOutputPath(options.heatmap_path, "--heatmap", inputs);
  const MapInput map = ReadMapInput(options);
  std::optional<SizeScaling> scaled;
  const FitEstimate estimate = ReadFitEstimate(options, truth, &scaled);

  // Compute (the truth's environment file is read here: still before writing).
  json report;
  report["tool"] = std::string("mirrorball ") + kVersion + " validate";
  report["truth"] = TruthJson(options, truth);
  MapValidationResult mr;
  if (!options.map_path.empty()) {
    try {
      mr = ValidateMap(map.map, map.type, map.output_from_world, truth, map.options);
    } catch (const InputError& e) {
      throw InputError(options.map_path + ": " + e.what());
    }
    report["map"] = MapReportJson(options, map, mr);
  }
  AddFitReports(options, truth, estimate, map.options, &report);
  if (scaled && report.contains("calibration")) {
    report["calibration"]["scaled_from"] = {{"width", scaled->from_width},
                                            {"height", scaled->from_height},
                                            {"scale", {scaled->scale_x, scaled->scale_y}}};
  }
  report["definitions"] = DefinitionsJson(map.options);

  // Undefined statistics (no pixels compared, an exact match's infinite PSNR)
  // are written as null, as docs/commands/validate.md says.
  std::string text = report.dump(2) + "\n";
  if (!options.heatmap_path.empty()) {
    WriteOptions wo;
    const std::string ext = Lower(fs::path(options.heatmap_path).extension().string());
    wo.format = ext == ".exr" ? PixelFormat::kHalf : PixelFormat::kUint8;
    WriteImage(options.heatmap_path, mr.heatmap, wo);
  }
  if (!options.json_path.empty()) WriteTextFileAtomic(options.json_path, text);
  return text;
}

std::string ValidationTableFromJson(const std::string& json_text) {
  const json r = json::parse(json_text);
  std::ostringstream os;
  auto num = [](const json& v, double factor, int precision, const char* unit) {
    if (!v.is_number()) return std::string("n/a");
    std::ostringstream s;
    s << std::fixed << std::setprecision(precision) << v.get<double>() * factor << unit;
    return s.str();
  };
  auto pct = [&](const json& v) { return num(v, 100.0, 2, " %"); };
  auto row = [&](const std::string& label, const std::string& value) {
    os << "  " << std::left << std::setw(26) << label << value << "\n";
  };
  const json& t = r.at("truth");
  os << "truth " << t.at("file").get<std::string>() << ": eps " << num(t.at("eps"), 1, 5, "")
     << ", blind cone " << num(t.at("blind_cone_half_angle_deg"), 1, 2, " deg") << ", env "
     << t.at("env").get<std::string>() << "\n";
  if (r.contains("map")) {
    const json& m = r.at("map");
    os << "map " << m.at("file").get<std::string>() << " (" << m.at("projection").get<std::string>()
       << " " << m.at("width") << " x " << m.at("height") << ", from "
       << m.at("projection_source").get<std::string>() << ")\n";
    const json& d = m.at("directions");
    row("coverage (alpha > 0.5)", pct(m.at("coverage").at("valid_fraction")) + " of the sphere");
    row("compared", pct(d.at("compared").at("sphere_fraction")) + " (blind cone " +
                        pct(d.at("blind_cone").at("sphere_fraction")) + ", rim band " +
                        pct(d.at("rim_band").at("sphere_fraction")) + ", outside photo " +
                        pct(d.at("outside_photo").at("sphere_fraction")) + ", map invalid " +
                        pct(d.at("map_invalid").at("sphere_fraction")) + ")");
    const json& rad = m.at("radiometric");
    const json& e = rad.at("relative_error");
    row("relative error", "median " + pct(e.at("weighted_median")) + ", p95 " +
                              pct(e.at("weighted_p95")) + ", mean " + pct(e.at("weighted_mean")));
    const bool identical =
        rad.at("log_rmse_stops").is_number() && rad.at("log_rmse_stops").get<double>() == 0.0;
    row("log PSNR", (identical ? std::string("inf") : num(rad.at("log_psnr_db"), 1, 1, " dB")) +
                        " (RMSE " + num(rad.at("log_rmse_stops"), 1, 4, " stops") + ", range " +
                        num(rad.at("psnr_range_stops"), 1, 0, " stops") + ")");
    row("luminance ratio",
        num(rad.at("luminance_ratio_median"), 1, 4, "") + " (map / truth, median)");
    const json& en = rad.at("energy");
    const json& rgb = en.at("ratio_rgb");
    const std::string channels = rgb.at(0).is_number() ? "R " + num(rgb.at(0), 1, 4, "") + ", G " +
                                                             num(rgb.at(1), 1, 4, "") + ", B " +
                                                             num(rgb.at(2), 1, 4, "") + "; "
                                                       : std::string();
    row("energy ratio", num(en.at("ratio"), 1, 4, "") + " (" + channels +
                            "map / s / truth, integrated over the compared)");
    const json& b = rad.at("bright_energy");
    row("bright energy ratio",
        num(b.at("ratio"), 1, 4, "") + " (the brightest " +
            num(b.at("solid_angle_sr").get<double>() / (4.0 * M_PI), 100.0, 4, " %") +
            " of the sphere, " + pct(b.at("truth_energy_fraction")) + " of the truth energy)");
    const json& g = m.at("geometric");
    if (g.at("available").get<bool>()) {
      const json& ge = g.at("error_deg");
      row("geometric error", "median " + num(ge.at("median"), 1, 3, " deg") + ", p95 " +
                                 num(ge.at("p95"), 1, 3, " deg") + ", max " +
                                 num(ge.at("max"), 1, 3, " deg") + " (weighted median " +
                                 num(ge.at("weighted_median"), 1, 3, " deg") + ")");
    } else {
      row("geometric error", "n/a: " + g.at("note").get<std::string>());
    }
  }
  if (r.contains("detection")) {
    const json& d = r.at("detection");
    os << "detection " << d.at("file").get<std::string>() << "\n";
    row("centre error", num(d.at("center_error_px"), 1, 3, " px"));
    row("semi-axes error", num(d.at("semi_major_error_px"), 1, 3, " px") + " / " +
                               num(d.at("semi_minor_error_px"), 1, 3, " px"));
    row("angle error", num(d.at("angle_error_deg"), 1, 3, " deg"));
    row("outline residual", "rms " + num(d.at("outline_rms_px"), 1, 3, " px") + ", max " +
                                num(d.at("outline_max_px"), 1, 3, " px"));
  }
  if (r.contains("calibration")) {
    const json& c = r.at("calibration");
    os << "calibration " << c.at("file").get<std::string>() << "\n";
    row("axis error", num(c.at("axis_error_deg"), 1, 4, " deg"));
    row("eps error", pct(c.at("eps_rel_error")));
    row("focal error", pct(c.at("focal_rel_error")));
    row("outline residual", "rms " + num(c.at("outline_rms_px"), 1, 3, " px"));
    const json& de = c.at("direction_error_deg");
    row("direction error", "median " + num(de.at("median"), 1, 4, " deg") + ", p95 " +
                               num(de.at("p95"), 1, 4, " deg") + ", max " +
                               num(de.at("max"), 1, 4, " deg"));
  }
  return os.str();
}

}  // namespace mb
