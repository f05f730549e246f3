#include "calibrate/calibration.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <limits>
#include <sstream>

#include <nlohmann/json.hpp>

#include "calibrate/camera_file.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/json_util.h"
#include "mb/version.h"

namespace mb {
namespace {

using nlohmann::json;

// The diagonal of a 36 x 24 mm frame, which defines 35 mm-equivalent focal
// lengths.
constexpr double kFullFrameDiagonalMm = 43.2666;

std::string Size(int width, int height) {
  return std::to_string(width) + " x " + std::to_string(height);
}

// Why a width x height photo cannot use a calibration made for
// from_width x from_height (not IsResizedCopy), after ", but the photo is WxH".
std::string NotResizedReason(int from_width, int from_height, int width, int height) {
  if (IsResizedCopy(from_width, from_height, height, width)) {
    return ", turned by 90 degrees against it (turn the photo back; a calibration is not turned)";
  }
  return ": another aspect ratio (a crop?), which no scaling fixes; calibrate at this size";
}

SizeScaling ScalingOf(const std::string& file, int from_width, int from_height, int width,
                      int height) {
  SizeScaling s;
  s.file = file;
  s.from_width = from_width;
  s.from_height = from_height;
  s.to_width = width;
  s.to_height = height;
  s.scale_x = double(width) / from_width;
  s.scale_y = double(height) / from_height;
  return s;
}

// The camera of a calibration; an impossible one (CheckPlausibility) is
// refused, an unusual one added to `warnings`.
Camera CameraFromJson(const json& root, const std::string& where,
                      std::vector<std::string>* warnings) {
  if (!root.contains("image") || !root.contains("camera")) {
    throw InputError(where + ": not a calibration (needs 'image' and 'camera')");
  }
  const json& image = root.at("image");
  const json& cam = root.at("camera");
  const double w = JsonNumber(image, "width", where + " image"),
               h = JsonNumber(image, "height", where);
  std::array<double, 5> dist{0, 0, 0, 0, 0};
  if (cam.contains("distortion")) {
    const json& d = cam.at("distortion");
    if (!d.is_array() || d.size() > 5) {
      throw InputError(where + ": camera.distortion must be [k1, k2, p1, p2, k3]");
    }
    for (size_t i = 0; i < d.size(); ++i) {
      if (!d[i].is_number()) throw InputError(where + ": camera.distortion must be numbers");
      dist[i] = d[i].get<double>();
    }
  }
  const double fx = JsonNumber(cam, "fx", where + " camera"), fy = JsonNumber(cam, "fy", where);
  const double cx = JsonNumber(cam, "cx", where), cy = JsonNumber(cam, "cy", where);
  // Before any conversion to int (out of range it is undefined behaviour).
  if (!(w >= 1 && h >= 1 && w <= 1e6 && h <= 1e6) || w != std::floor(w) || h != std::floor(h)) {
    throw InputError(where + ": image size must be whole numbers of pixels, 1 to 1000000");
  }
  const std::string error =
      Camera::ValidationError(static_cast<int>(w), static_cast<int>(h), fx, fy, cx, cy, dist);
  if (!error.empty()) throw InputError(where + ": " + error);
  if (std::abs(cx - 0.5 * w) > 2.0 * w || std::abs(cy - 0.5 * h) > 2.0 * h) {
    throw InputError(where + ": principal point (" + std::to_string(cx) + ", " +
                     std::to_string(cy) + ") is far outside the image");
  }
  const Camera camera(static_cast<int>(w), static_cast<int>(h), fx, fy, cx, cy, dist);
  const CameraPlausibility plausible = CheckPlausibility(camera);
  if (!plausible.error.empty()) throw InputError(where + ": camera: " + plausible.error);
  if (warnings) {
    for (const std::string& w2 : plausible.warnings) warnings->push_back(where + ": " + w2);
  }
  return camera;
}

void CheckBall(const BallCalibration& b, const std::string& where) {
  if (!(b.eps >= MirrorBall::kMinInputEps && b.eps <= MirrorBall::kMaxEps)) {
    std::ostringstream os;
    os << where << ": eps must be in [" << MirrorBall::kMinInputEps << ", " << MirrorBall::kMaxEps
       << "] (got " << b.eps
       << (b.eps < MirrorBall::kMinInputEps ? ": the ball is absurdly far)" : ")");
    throw InputError(os.str());
  }
  if (!(b.axis_in_cam.allFinite() && b.axis_in_cam.norm() > 0.0)) {
    throw InputError(where + ": the ball axis must be a finite, non-zero vector");
  }
  if (!(b.axis_in_cam.z() > 0.0)) {
    throw InputError(where + ": the ball axis must point in front of the camera (z > 0)");
  }
}

}  // namespace

nlohmann::json ToJson(const BallCalibration& b) {
  json jb = {{"axis_in_cam", {b.axis_in_cam.x(), b.axis_in_cam.y(), b.axis_in_cam.z()}},
             {"eps", b.eps},
             {"distance_over_radius", 1.0 / b.eps},
             {"off_axis_deg", b.off_axis_deg},
             {"rms_px", b.rms_px},
             {"num_edge_points", b.num_edge_points},
             {"num_inliers", b.num_inliers},
             {"uncertainty",
              {{"axis_deg", b.axis_sigma_deg},
               {"eps_rel", b.eps_sigma_rel},
               {"predicted_direction_error_deg", b.predicted_direction_error_deg}}}};
  if (!b.photo.empty()) jb["photo"] = b.photo;
  if (b.radius_mm) {
    const Eigen::Vector3d centre = b.axis_in_cam * (*b.radius_mm / b.eps);
    jb["radius_mm"] = *b.radius_mm;
    jb["center_in_cam"] = {centre.x(), centre.y(), centre.z()};
  }
  return jb;
}

BallCalibration BallFromJson(const json& ball_json, const std::string& w) {
  BallCalibration b;
  const Eigen::Vector3d axis = JsonVector3(ball_json, "axis_in_cam", w);
  if (std::abs(axis.norm() - 1.0) > 1e-6)
    throw InputError(w + ": axis_in_cam is not a unit vector");
  // Normalised only when it is not already a unit vector to rounding:
  // normalizing a unit vector can change its last bits, and a written
  // calibration must read back as itself.
  b.axis_in_cam = std::abs(axis.squaredNorm() - 1.0) <= 8 * std::numeric_limits<double>::epsilon()
                      ? axis
                      : axis.normalized();
  b.eps = JsonNumber(ball_json, "eps", w);
  if (ball_json.contains("radius_mm")) b.radius_mm = JsonNumber(ball_json, "radius_mm", w);
  if (ball_json.contains("photo")) {
    if (!ball_json.at("photo").is_string()) throw InputError(w + ": 'photo' must be a string");
    b.photo = ball_json.at("photo").get<std::string>();
  }
  // The fit's quality and uncertainty, as calibrate wrote them: unwrap's
  // rim band widens where the uncertainty predicts errors (without them
  // it would be only the --rim-band-deg floor).
  const json& jb = ball_json;
  if (jb.contains("off_axis_deg")) b.off_axis_deg = JsonNumber(jb, "off_axis_deg", w);
  if (jb.contains("rms_px")) b.rms_px = JsonNumber(jb, "rms_px", w);
  if (jb.contains("num_edge_points")) {
    b.num_edge_points = static_cast<int>(JsonNumber(jb, "num_edge_points", w));
  }
  if (jb.contains("num_inliers"))
    b.num_inliers = static_cast<int>(JsonNumber(jb, "num_inliers", w));
  if (jb.contains("uncertainty") && jb.at("uncertainty").is_object()) {
    const json& u = jb.at("uncertainty");
    const std::string wu = w + ".uncertainty";
    if (u.contains("axis_deg")) b.axis_sigma_deg = JsonNumber(u, "axis_deg", wu);
    if (u.contains("eps_rel")) b.eps_sigma_rel = JsonNumber(u, "eps_rel", wu);
    if (u.contains("predicted_direction_error_deg")) {
      b.predicted_direction_error_deg = JsonNumber(u, "predicted_direction_error_deg", wu);
    }
    if (b.axis_sigma_deg < 0.0 || b.eps_sigma_rel < 0.0 || b.predicted_direction_error_deg < 0.0) {
      throw InputError(wu + ": uncertainties cannot be negative");
    }
  }
  CheckBall(b, w);
  return b;
}

nlohmann::json ToJson(const Calibration& c) {
  json root;
  root["tool"] = std::string("mirrorball ") + kVersion;
  root["image"] = {{"width", c.camera.width()}, {"height", c.camera.height()}};
  const auto d = c.camera.distortion();
  root["camera"] = {{"fx", c.camera.fx()},
                    {"fy", c.camera.fy()},
                    {"cx", c.camera.cx()},
                    {"cy", c.camera.cy()},
                    {"distortion", {d[0], d[1], d[2], d[3], d[4]}},
                    {"source", c.intrinsics_source},
                    {"focal_known", c.focal_known},
                    {"fitted", c.fitted_intrinsics}};
  json sigma = json::object();
  if (c.fx_sigma_px > 0) {
    sigma["fx_px"] = c.fx_sigma_px;
    sigma["fy_px"] = c.fx_sigma_px * c.camera.fy() / c.camera.fx();
  }
  if (c.cx_sigma_px > 0) sigma["cx_px"] = c.cx_sigma_px;
  if (c.cy_sigma_px > 0) sigma["cy_px"] = c.cy_sigma_px;
  if (c.k1_sigma > 0) sigma["k1"] = c.k1_sigma;
  if (c.k2_sigma > 0) sigma["k2"] = c.k2_sigma;
  root["camera"]["uncertainty"] = sigma;
  json steps = json::array();
  for (const ModelStep& step : c.model_steps) {
    steps.push_back({{"model", step.model},
                     {"adds", step.adds},
                     {"accepted", step.accepted},
                     {"verdict", step.verdict}});
  }
  root["model"] = {{"chosen", c.model_chosen},
                   {"reason", c.model_reason},
                   {"forced", c.model_forced},
                   {"kept_intrinsics_direction_error_deg",
                    {{"median", c.kept_intrinsics_direction_error_median_deg},
                     {"max", c.kept_intrinsics_direction_error_deg}}},
                   {"steps", steps}};
  json balls = json::array();
  for (const BallCalibration& b : c.balls) {
    balls.push_back(ToJson(b));
  }
  root["balls"] = balls;
  return root;
}

std::string CalibrationToJson(const Calibration& c) { return ToJson(c).dump(2) + "\n"; }

Calibration CalibrationFromJson(const std::string& text, const std::string& where) {
  const json root = ParseJson(text, where);
  if (!root.is_object()) throw InputError(where + ": not a JSON object");
  Calibration c;
  c.camera = CameraFromJson(root, where, &c.warnings);
  if (root.at("camera").contains("source") && root.at("camera").at("source").is_string()) {
    c.intrinsics_source = root.at("camera").at("source").get<std::string>();
  }
  if (root.contains("balls")) {
    const json& balls = root.at("balls");
    if (!balls.is_array()) throw InputError(where + ": 'balls' must be an array");
    for (size_t i = 0; i < balls.size(); ++i) {
      c.balls.push_back(BallFromJson(balls[i], where + " balls[" + std::to_string(i) + "]"));
    }
  } else if (root.contains("ball")) {  // a render's truth JSON
    const json& ball = root.at("ball");
    const Eigen::Vector3d centre = JsonVector3(ball, "center_in_cam", where + " ball");
    const double radius = JsonNumber(ball, "radius", where + " ball");
    // |centre / radius| overflows later than |centre| (1e308 components).
    const double distance_over_radius = (centre / radius).norm();
    if (!(radius > 0.0) || !(distance_over_radius > 1.0)) {
      throw InputError(where + ": the ball must have a positive radius and not contain the camera");
    }
    BallCalibration b;
    b.axis_in_cam = (centre / radius).normalized();
    b.eps = std::isfinite(distance_over_radius) ? 1.0 / distance_over_radius : 0.0;
    CheckBall(b, where + " ball");
    c.balls.push_back(b);
    c.intrinsics_source = "render truth";
    c.model_chosen = "truth";
  }
  if (c.balls.empty()) throw InputError(where + ": no ball in the calibration");
  if (root.contains("model") && root.at("model").is_object()) {
    const json& m = root.at("model");
    if (m.contains("chosen") && m.at("chosen").is_string()) c.model_chosen = m.at("chosen");
    if (m.contains("reason") && m.at("reason").is_string()) c.model_reason = m.at("reason");
    if (m.contains("forced") && m.at("forced").is_boolean()) c.model_forced = m.at("forced");
    if (m.contains("kept_intrinsics_direction_error_deg") &&
        m.at("kept_intrinsics_direction_error_deg").is_object()) {
      const json& k = m.at("kept_intrinsics_direction_error_deg");
      const std::string wk = where + " model.kept_intrinsics_direction_error_deg";
      if (k.contains("median"))
        c.kept_intrinsics_direction_error_median_deg = JsonNumber(k, "median", wk);
      if (k.contains("max")) c.kept_intrinsics_direction_error_deg = JsonNumber(k, "max", wk);
    }
  }
  const json& cam = root.at("camera");
  if (cam.contains("fitted") && cam.at("fitted").is_array()) {
    for (const json& f : cam.at("fitted")) {
      if (f.is_string()) c.fitted_intrinsics.push_back(f.get<std::string>());
    }
  }
  if (cam.contains("uncertainty") && cam.at("uncertainty").is_object()) {
    const json& u = cam.at("uncertainty");
    const std::string w = where + " camera.uncertainty";
    if (u.contains("fx_px")) c.fx_sigma_px = JsonNumber(u, "fx_px", w);
    if (u.contains("cx_px")) c.cx_sigma_px = JsonNumber(u, "cx_px", w);
    if (u.contains("cy_px")) c.cy_sigma_px = JsonNumber(u, "cy_px", w);
    if (u.contains("k1")) c.k1_sigma = JsonNumber(u, "k1", w);
    if (u.contains("k2")) c.k2_sigma = JsonNumber(u, "k2", w);
  }
  return c;
}

const BallCalibration& BallForPhoto(const Calibration& calibration, const std::string& photo_path,
                                    const std::string& calibration_name) {
  namespace fs = std::filesystem;
  if (calibration.balls.size() == 1) return calibration.balls[0];
  const std::string name = fs::path(photo_path).filename().string();
  const BallCalibration* found = nullptr;
  std::string names;
  for (const BallCalibration& b : calibration.balls) {
    const std::string ball_name = fs::path(b.photo).filename().string();
    names +=
        (names.empty() ? "" : ", ") + (ball_name.empty() ? std::string("(unnamed)") : ball_name);
    if (ball_name != name) continue;
    if (found) {
      throw InputError(calibration_name + ": several balls belong to photos named '" + name +
                       "'; calibrate photos with distinct file names");
    }
    found = &b;
  }
  if (!found) {
    throw InputError(calibration_name + ": holds balls for the photos " + names + ", not for '" +
                     name + "' (balls are matched to photos by file name)");
  }
  return *found;
}

Calibration ReadCalibrationFile(const std::string& path) {
  return CalibrationFromJson(ReadTextFile(path), path);
}

std::string SizeScaling::Note() const {
  std::ostringstream os;
  os << file << ": made for " << Size(from_width, from_height) << " photos; scaled to this "
     << Size(to_width, to_height) << " one (a resized copy of the same picture) by " << scale_x;
  if (scale_y != scale_x) os << " x " << scale_y;
  os << " (focal lengths and principal point; the distortion is unchanged)";
  return os.str();
}

bool IsResizedCopy(int from_width, int from_height, int width, int height) {
  if (!(from_width > 0 && from_height > 0 && width > 0 && height > 0)) return false;
  const double sx = double(width) / from_width, sy = double(height) / from_height;
  // Rounding each side to whole pixels moves its scale by up to 1 / side.
  const double tolerance = 1.0 / std::min(width, height) + 1.0 / std::min(from_width, from_height);
  return std::abs(sx / sy - 1.0) <= tolerance;
}

Camera ScaleCamera(const Camera& camera, int width, int height) {
  const double sx = double(width) / camera.width(), sy = double(height) / camera.height();
  return Camera(width, height, camera.fx() * sx, camera.fy() * sy, (camera.cx() + 0.5) * sx - 0.5,
                (camera.cy() + 0.5) * sy - 0.5, camera.distortion());
}

Calibration CalibrationForPhotoSize(const Calibration& calibration, int width, int height,
                                    const std::string& calibration_name,
                                    const std::string& photo_name) {
  const Camera& camera = calibration.camera;
  if (camera.width() == width && camera.height() == height) return calibration;
  if (!IsResizedCopy(camera.width(), camera.height(), width, height)) {
    throw InputError(calibration_name + ": the calibration is for " +
                     Size(camera.width(), camera.height()) + " photos, but " + photo_name + " is " +
                     Size(width, height) +
                     NotResizedReason(camera.width(), camera.height(), width, height));
  }
  Calibration c = calibration;
  c.scaled = ScalingOf(calibration_name, camera.width(), camera.height(), width, height);
  const double sx = c.scaled->scale_x, sy = c.scaled->scale_y;
  c.camera = ScaleCamera(camera, width, height);
  // Pixel quantities; the balls (axes, eps) are in the camera frame, unchanged.
  c.fx_sigma_px *= sx;
  c.cx_sigma_px *= sx;
  c.cy_sigma_px *= sy;
  for (BallCalibration& b : c.balls) b.rms_px *= 0.5 * (sx + sy);
  return c;
}

std::string IntrinsicsOptions::ValidationError() const {
  auto positive = [](const std::optional<double>& v) {
    return !v || (*v > 0 && std::isfinite(*v));
  };
  if (!positive(focal_px)) return "--focal-px must be positive";
  if (!positive(focal_mm)) return "--focal-mm must be positive";
  if (!positive(sensor_width_mm)) return "--sensor-mm must be positive";
  if (focal_mm && !sensor_width_mm) return "--focal-mm needs --sensor-mm (the sensor width)";
  if (fov_deg && !(*fov_deg > 0 && *fov_deg < 179)) return "--fov-deg must be in (0, 179)";
  if (!(assumed_focal_35mm > 0)) return "the assumed focal length must be positive";
  if (distortion) {
    for (double d : *distortion)
      if (!std::isfinite(d)) return "--distortion values must be finite";
  }
  return "";
}

namespace {

// The camera's whole frame in this photo's pixels: the photo itself, or the
// frame it was cropped from (an axis-aligned crop, whose frame's centre is
// the principal point; a rotated one is taken as it is, with a note).
struct FrameOfPhoto {
  double width = 0, height = 0;
  double cx = 0, cy = 0;
  bool principal_at_frame_centre = false;
  std::string note;  // for the source, "; the photo is a crop ..."
};

FrameOfPhoto FrameOf(int width, int height, const ExifFocal& exif) {
  FrameOfPhoto f;
  f.width = width;
  f.height = height;
  f.cx = 0.5 * (width - 1);
  f.cy = 0.5 * (height - 1);
  if (!exif.crop || !exif.crop->IsValid() || exif.crop->IsWholeFrame()) return f;
  double& frame_width = f.width;
  double& frame_height = f.height;
  double& cx = f.cx;
  double& cy = f.cy;
  const FrameCrop& c = *exif.crop;
  std::ostringstream os;
  if (c.angle_deg == 0.0) {
    frame_width = width / (c.right - c.left);
    frame_height = height / (c.bottom - c.top);
    // The frame's centre, where pixel centres are integers and the frame
    // starts half a pixel before its first one.
    cx = -0.5 + (0.5 - c.left) * frame_width;
    cy = -0.5 + (0.5 - c.top) * frame_height;
    f.principal_at_frame_centre = true;
    os << "; the photo is a crop (x " << c.left << " to " << c.right << ", y " << c.top << " to "
       << c.bottom << ") of a " << std::lround(frame_width) << " x " << std::lround(frame_height)
       << " px frame, whose centre (" << std::lround(cx) << ", " << std::lround(cy)
       << ") is taken as the principal point";
  } else {
    os << "; the photo is a crop rotated by " << c.angle_deg
       << " deg: the focal length and the principal point (the photo's centre) are approximate";
  }
  f.note = os.str();
  return f;
}

// A crop narrower or shorter than this fraction of the camera's frame is not
// one a person made: CropLeft 0.5, CropRight 0.5000001 on a 860 px photo
// would be an 8.6e9 px frame (and fx = 2.9e10 px). Lightroom's smallest
// crop of a 6000 px frame is far larger than 1 % of it, and a ball in 1 %
// of the frame's width is too small to unwrap.
constexpr double kMinCropFraction = 0.01;

// `exif` without its XMP crop when that is not a real crop, with a warning
// that says why and what is done instead.
void DropDegenerateCrop(ExifFocal* exif, int width, int height,
                        std::vector<std::string>* warnings) {
  if (!exif->crop || !exif->crop->IsValid() || exif->crop->IsWholeFrame()) return;
  const FrameCrop& c = *exif->crop;
  const double w = c.right - c.left, h = c.bottom - c.top;
  if (w >= kMinCropFraction && h >= kMinCropFraction) return;
  std::ostringstream os;
  os << std::setprecision(10) << "the photo's XMP crop (crs:CropLeft " << c.left << ", CropRight "
     << c.right << ", CropTop " << c.top << ", CropBottom " << c.bottom << ") is "
     << std::setprecision(3) << 100 * w << " % x " << 100 * h
     << " % of the camera's frame, which would make the frame " << width / w << " x " << height / h
     << " px: not a real crop (under " << 100 * kMinCropFraction
     << " % of the frame's width or height), ignored: the photo is taken as the whole frame";
  warnings->push_back(os.str());
  exif->crop.reset();
}

std::string Mm(double v) {
  std::ostringstream os;
  os << v << " mm";
  return os.str();
}

// Drops focal lengths and pixel pitches that no camera has.
void DropImplausibleExif(ExifFocal* exif, std::vector<std::string>* warnings) {
  // 0 is EXIF's "unknown".
  if (exif->focal_35mm && *exif->focal_35mm == 0.0) exif->focal_35mm.reset();
  if (exif->focal_35mm &&
      !(*exif->focal_35mm >= kMinFocal35mm && *exif->focal_35mm <= kMaxFocal35mm)) {
    std::ostringstream os;
    os << "EXIF FocalLengthIn35mmFilm is " << *exif->focal_35mm << " mm, which no lens has (a "
       << "camera that does not know it writes 1 or 65535): ignored";
    warnings->push_back(os.str());
    exif->focal_35mm.reset();
  }
  if (exif->focal_mm && !(*exif->focal_mm > 0.0 && *exif->focal_mm <= 2000.0)) {
    if (*exif->focal_mm != 0.0) {
      warnings->push_back("EXIF FocalLength is " + Mm(*exif->focal_mm) +
                          ", which no lens has: ignored");
    }
    exif->focal_mm.reset();
  }
  if (exif->focal_plane_px_per_mm) {
    const double pitch_um = 1000.0 / *exif->focal_plane_px_per_mm;
    if (!(pitch_um >= 0.5 && pitch_um <= 20.0)) {
      std::ostringstream os;
      os << "EXIF FocalPlaneXResolution gives pixels of " << pitch_um
         << " um, which no sensor has: ignored";
      warnings->push_back(os.str());
      exif->focal_plane_px_per_mm.reset();
    }
  }
}

// The photo's size against the picture size EXIF records: a uniform resize
// (either orientation; within a pixel of rounding) or not.
bool IsUniformResize(int width, int height, int recorded_w, int recorded_h, double* scale) {
  for (const auto& [w0, h0] :
       {std::pair{recorded_w, recorded_h}, std::pair{recorded_h, recorded_w}}) {
    if (IsResizedCopy(w0, h0, width, height)) {
      *scale = double(width) / w0;
      return true;
    }
  }
  return false;
}

}  // namespace

ExifFocal ExifFocalOf(const ImageMetadata& m) {
  ExifFocal exif;
  exif.focal_mm = m.focal_length_mm;
  exif.focal_35mm = m.focal_length_35mm;
  exif.crop = m.crop;
  exif.recorded_width = m.exif_width;
  exif.recorded_height = m.exif_height;
  exif.focal_plane_px_per_mm = m.focal_plane_px_per_mm;
  return exif;
}

CheckedExifFocal CheckExifFocal(const ExifFocal& given, int width, int height) {
  CheckedExifFocal out;
  out.exif = given;
  ExifFocal& exif = out.exif;
  DropImplausibleExif(&exif, &out.warnings);
  const bool xmp_crop = exif.crop && exif.crop->IsValid() && !exif.crop->IsWholeFrame();
  if (xmp_crop || (!exif.focal_35mm && !exif.focal_plane_px_per_mm)) return out;
  std::ostringstream os;
  os << "the photo (" << width << " x " << height << " px) ";
  if (exif.recorded_width && exif.recorded_height) {
    double scale = 1.0;
    if (IsUniformResize(width, height, *exif.recorded_width, *exif.recorded_height, &scale)) {
      if (exif.focal_plane_px_per_mm) *exif.focal_plane_px_per_mm *= scale;
      return out;
    }
    if (!exif.focal_35mm) return out;  // a pixel density holds in a crop
    os << "is not the " << *exif.recorded_width << " x " << *exif.recorded_height
       << " px picture its EXIF records, nor a resized copy: a crop without XMP crop tags, to "
          "which the EXIF 35 mm-equivalent focal length ("
       << Mm(*exif.focal_35mm) << ") does not apply";
    exif.focal_35mm.reset();
    os << (exif.focal_mm && exif.focal_plane_px_per_mm
               ? "; the focal length comes from EXIF FocalLength and FocalPlaneXResolution instead"
               : "; the focal length is treated as unknown (give --focal-px, or --focal-mm with "
                 "--sensor-mm)");
    out.warnings.push_back(os.str());
    return out;
  }
  if (!exif.focal_35mm || !exif.focal_mm) return out;
  // The 35 mm-equivalent and the real focal length give the sensor's
  // diagonal; over the photo's diagonal, the size of a pixel.
  const double sensor_diagonal_mm = kFullFrameDiagonalMm * *exif.focal_mm / *exif.focal_35mm;
  const double pitch_mm = sensor_diagonal_mm / std::hypot(width, height);
  if (pitch_mm <= kMaxPixelPitchMm) return out;
  os << "would have pixels of " << std::lround(1000.0 * pitch_mm)
     << " um on the sensor its EXIF focal lengths imply (" << Mm(*exif.focal_mm) << ", "
     << Mm(*exif.focal_35mm)
     << " 35 mm-equivalent): it is a crop or a downscaled copy of the "
        "camera's picture, and its EXIF focal length is treated as unknown (give --focal-px, or "
        "--focal-mm with --sensor-mm)";
  exif.focal_35mm.reset();
  exif.focal_plane_px_per_mm.reset();
  out.warnings.push_back(os.str());
  return out;
}

namespace {

// The camera file's intrinsics into *fx ... *dist and *r: scaled when the file
// was made for another size of the same picture. Throws InputError naming
// the file.
void ApplyCameraFile(const std::string& path, int width, int height, double* fx, double* fy,
                     double* cx, double* cy, std::array<double, 5>* dist, ResolvedIntrinsics* r) {
  const CameraFile file = ReadCameraFile(path);
  *fx = file.fx;
  *fy = file.fy;
  *cx = file.cx;
  *cy = file.cy;
  *dist = file.distortion;
  r->source =
      "camera file " + path + (file.format == "OpenCV" ? std::string() : " (" + file.format + ")");
  const bool other_size = file.width && (*file.width != width || *file.height != height);
  if (other_size) {
    const std::string at_file_size =
        Camera::ValidationError(*file.width, *file.height, *fx, *fy, *cx, *cy, *dist);
    if (!at_file_size.empty()) throw InputError(path + ": " + at_file_size);
    if (!IsResizedCopy(*file.width, *file.height, width, height)) {
      throw InputError(path + ": calibrated for " + Size(*file.width, *file.height) +
                       " images, but the photo is " + Size(width, height) +
                       NotResizedReason(*file.width, *file.height, width, height));
    }
    const Camera scaled =
        ScaleCamera(Camera(*file.width, *file.height, *fx, *fy, *cx, *cy, *dist), width, height);
    *fx = scaled.fx();
    *fy = scaled.fy();
    *cx = scaled.cx();
    *cy = scaled.cy();
    r->scaled = ScalingOf(path, *file.width, *file.height, width, height);
    r->warnings.push_back(r->scaled->Note());
    r->source += ", scaled from " + Size(*file.width, *file.height);
  }
  r->focal_known = true;
  r->focal_source = FocalSource::kCameraFile;
  r->principal_given = r->distortion_given = true;
  const std::string file_error = Camera::ValidationError(width, height, *fx, *fy, *cx, *cy, *dist);
  if (!file_error.empty()) throw InputError(path + ": " + file_error);
  if (std::abs(*cx - 0.5 * width) > 2.0 * width || std::abs(*cy - 0.5 * height) > 2.0 * height) {
    throw InputError(path + ": the principal point (" + std::to_string(*cx) + ", " +
                     std::to_string(*cy) + ") is far outside the " + Size(width, height) +
                     " image");
  }
}

// The focal length, in order of preference: the command line, the camera
// file (already in *fx), the EXIF 35 mm-equivalent, an assumption; and
// where it came from, into *r.
void ChooseFocal(const IntrinsicsOptions& options, int width, double frame_width,
                 double diagonal_px, const ExifFocal& exif, double* fx_io, double* fy_io,
                 ResolvedIntrinsics* r_io) {
  double& fx = *fx_io;
  double& fy = *fy_io;
  ResolvedIntrinsics& r = *r_io;
  if (options.focal_px) {
    fx = fy = *options.focal_px;
    r.source = "command line (--focal-px)";
    r.focal_known = true;
    r.focal_source = FocalSource::kCommandLine;
  } else if (options.focal_mm) {
    fx = fy = *options.focal_mm / *options.sensor_width_mm * frame_width;
    r.source = "command line (--focal-mm, --sensor-mm)";
    r.focal_known = true;
    r.focal_source = FocalSource::kCommandLine;
  } else if (options.fov_deg) {
    fx = fy = 0.5 * width / std::tan(0.5 * *options.fov_deg * M_PI / 180.0);
    r.source = "command line (--fov-deg)";
    r.focal_known = true;
    r.focal_source = FocalSource::kCommandLine;
  } else if (fx == 0 && exif.focal_35mm && *exif.focal_35mm > 0) {
    fx = fy = *exif.focal_35mm / kFullFrameDiagonalMm * diagonal_px;
    std::ostringstream os;
    os << "EXIF (35 mm-equivalent focal length " << *exif.focal_35mm << " mm)";
    r.source = os.str();
    r.focal_known = true;
    r.focal_source = FocalSource::kExif;
    r.focal_35mm = *exif.focal_35mm;
  } else if (fx == 0 && exif.focal_mm && exif.focal_plane_px_per_mm) {
    // Canon compacts write no 35 mm-equivalent: the focal length over the
    // pixel pitch (a crop keeps the pitch).
    fx = fy = *exif.focal_mm * *exif.focal_plane_px_per_mm;
    std::ostringstream os;
    os << "EXIF (focal length " << *exif.focal_mm << " mm, focal plane resolution "
       << *exif.focal_plane_px_per_mm << " px/mm)";
    r.source = os.str();
    r.focal_known = true;
    r.focal_source = FocalSource::kExif;
  } else if (fx == 0) {
    fx = fy = options.assumed_focal_35mm / kFullFrameDiagonalMm * diagonal_px;
    std::ostringstream os;
    os << "assumed (" << options.assumed_focal_35mm
       << " mm 35 mm-equivalent: no focal length on the command line, in a camera file or in "
          "EXIF"
       << (exif.focal_mm ? "; EXIF has the real focal length but no sensor size" : "") << ")";
    r.source = os.str();
    r.focal_known = false;
    r.focal_source = FocalSource::kAssumed;
    r.focal_35mm = options.assumed_focal_35mm;
  }
}

// The plausibility (CheckPlausibility) of what the user gave: the focal
// length of the command line or of the camera file, a distortion. A focal
// length from EXIF or assumed is not judged here.
void CheckGivenIntrinsics(const IntrinsicsOptions& options, ResolvedIntrinsics* r) {
  const bool focal_given =
      r->focal_source == FocalSource::kCommandLine || r->focal_source == FocalSource::kCameraFile;
  if (!focal_given && !r->distortion_given) return;
  const CameraPlausibility p = CheckPlausibility(r->camera);
  const bool distortion_problem = p.error.rfind("distortion", 0) == 0;
  const std::string what = r->focal_source == FocalSource::kCameraFile ? options.camera_file
                           : options.focal_px                          ? "--focal-px"
                           : options.focal_mm                          ? "--focal-mm, --sensor-mm"
                           : options.fov_deg                           ? "--fov-deg"
                                                                       : "intrinsics";
  if (!p.error.empty() && (focal_given || distortion_problem)) {
    throw InputError(
        (distortion_problem && options.distortion ? std::string("--distortion") : what) + ": " +
        p.error);
  }
  if (focal_given) {
    for (const std::string& w : p.warnings) r->warnings.push_back(what + ": " + w);
  }
}

}  // namespace

ResolvedIntrinsics ResolveIntrinsics(const IntrinsicsOptions& options, int width, int height,
                                     const ExifFocal& given_exif) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  ResolvedIntrinsics r;
  ExifFocal exif = given_exif;
  std::vector<std::string> crop_warnings;
  DropDegenerateCrop(&exif, width, height, &crop_warnings);
  const FrameOfPhoto frame = FrameOf(width, height, exif);
  r.principal_at_frame_centre = frame.principal_at_frame_centre;
  double fx = 0, fy = 0;
  double cx = frame.cx, cy = frame.cy;
  std::array<double, 5> dist{0, 0, 0, 0, 0};
  const double diagonal_px = std::hypot(frame.width, frame.height);
  if (!options.camera_file.empty()) {
    ApplyCameraFile(options.camera_file, width, height, &fx, &fy, &cx, &cy, &dist, &r);
  }
  // EXIF is checked only when it would give the focal length.
  const bool focal_from_exif =
      !options.focal_px && !options.focal_mm && !options.fov_deg && options.camera_file.empty();
  CheckedExifFocal checked;
  checked.exif = exif;
  if (focal_from_exif) checked = CheckExifFocal(exif, width, height);
  r.warnings.insert(r.warnings.begin(), crop_warnings.begin(), crop_warnings.end());
  r.warnings.insert(r.warnings.end(), checked.warnings.begin(), checked.warnings.end());
  ChooseFocal(options, width, frame.width, diagonal_px, checked.exif, &fx, &fy, &r);
  if (r.focal_source != FocalSource::kCameraFile) r.source += frame.note;
  if (options.principal_px) {
    cx = options.principal_px->x();
    cy = options.principal_px->y();
    r.principal_given = true;
  }
  if (r.principal_given) r.principal_at_frame_centre = false;
  if (options.distortion) {
    dist = *options.distortion;
    r.distortion_given = true;
  }
  const std::string cam_error = Camera::ValidationError(width, height, fx, fy, cx, cy, dist);
  if (!cam_error.empty()) throw InputError("intrinsics: " + cam_error);
  if (std::abs(cx - 0.5 * width) > 2.0 * width || std::abs(cy - 0.5 * height) > 2.0 * height) {
    std::ostringstream os;
    os << (options.principal_px ? "--principal" : "intrinsics") << ": the principal point (" << cx
       << ", " << cy << ") is far outside the " << width << " x " << height << " image";
    throw InputError(os.str());
  }
  r.camera = Camera(width, height, fx, fy, cx, cy, dist);
  CheckGivenIntrinsics(options, &r);
  return r;
}

}  // namespace mb
