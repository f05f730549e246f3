#include "pipeline/calibrate_job.h"

#include <cmath>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <set>
#include <sstream>

#include "core/diagnostics.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/image_io.h"
#include "core/map_io.h"

namespace mb {
namespace {

namespace fs = std::filesystem;

// EXIF focal lengths of the photos of one calibration may differ by this
// (relative) before they count as different lenses or zoom settings.
constexpr double kExifFocalTolerance = 0.005;
// The largest --ball-radius-mm taken: beyond it the ball's centre (radius /
// eps, in mm) is no longer a distance anyone measures, and soon overflows.
constexpr double kMaxBallRadiusMm = 1e6;

std::string OverlayPath(const std::string& path, size_t index, size_t count) {
  if (count == 1) return path;
  const fs::path p(path);
  return (p.parent_path() /
          (p.stem().string() + "_" + std::to_string(index) + p.extension().string()))
      .string();
}

}  // namespace

std::string CalibrateOptions::ValidationError() const {
  std::string e = intrinsics.ValidationError();
  if (e.empty()) e = detect.ValidationError();
  if (e.empty()) e = fit.ValidationError();
  if (e.empty() && ball_radius_mm && !(*ball_radius_mm > 0 && std::isfinite(*ball_radius_mm))) {
    e = "--ball-radius-mm must be positive";
  }
  if (e.empty() && ball_radius_mm && *ball_radius_mm > kMaxBallRadiusMm) {
    std::ostringstream os;
    os << "--ball-radius-mm " << *ball_radius_mm
       << " is not a mirror ball's radius (at most 1 km = 1e6 mm)";
    e = os.str();
  }
  return e;
}

std::string CalibrateJobOptions::ValidationError() const {
  if (photos.empty()) return "no photo given";
  std::error_code ec;
  if (!json_path.empty() && !overlay_path.empty() &&
      fs::weakly_canonical(json_path, ec) == fs::weakly_canonical(overlay_path, ec)) {
    return "--json and --overlay are the same file (" + json_path + "): one would be lost";
  }
  std::set<std::string> names;
  for (const std::string& p : photos) {
    const std::string name = fs::path(p).filename().string();
    if (!names.insert(name).second) {
      return "two photos are named '" + name +
             "': the balls of a calibration are matched to photos by file name, so the names "
             "must differ";
    }
  }
  return calibrate.ValidationError();
}

namespace {

// The photos share a size, a crop and (where EXIF gives it) a focal
// length; the EXIF focal length of the calibration. Throws InputError naming
// the photo that differs.
ExifFocal CommonExif(const std::vector<CalibrationPhoto>& photos) {
  const Image& first = *photos[0].image;
  ExifFocal exif;
  // The crop (checked below to be every photo's) whatever EXIF says of the
  // focal length: it sets the principal point too.
  exif.crop = photos[0].exif.crop;
  std::string exif_photo;
  for (const CalibrationPhoto& p : photos) {
    if (p.image->width != first.width || p.image->height != first.height) {
      throw InputError(p.name + ": is " + std::to_string(p.image->width) + " x " +
                       std::to_string(p.image->height) + " but " + photos[0].name + " is " +
                       std::to_string(first.width) + " x " + std::to_string(first.height) +
                       ": the photos of one calibration must come from one camera at one size");
    }
    auto same_crop = [](const std::optional<FrameCrop>& a, const std::optional<FrameCrop>& b) {
      if (!a || !b) return !a && !b;
      return a->left == b->left && a->top == b->top && a->right == b->right &&
             a->bottom == b->bottom && a->angle_deg == b->angle_deg;
    };
    if (!same_crop(p.exif.crop, photos[0].exif.crop)) {
      throw InputError(p.name + " and " + photos[0].name +
                       " are different crops of the camera's frame (their XMP says so): the "
                       "photos of one calibration must share the principal point");
    }
    if (p.exif.focal_35mm) {
      if (exif.focal_35mm &&
          std::abs(*p.exif.focal_35mm / *exif.focal_35mm - 1.0) > kExifFocalTolerance) {
        std::ostringstream os;
        os << p.name << ": its EXIF focal length (" << *p.exif.focal_35mm
           << " mm 35 mm-equivalent) differs from " << exif_photo << "'s (" << *exif.focal_35mm
           << " mm): the photos of one calibration must share the lens and zoom setting";
        throw InputError(os.str());
      }
      if (!exif.focal_35mm) {
        exif = p.exif;
        exif_photo = p.name;
      }
    } else if (!exif.focal_mm && !exif.focal_35mm) {
      exif.focal_mm = p.exif.focal_mm;
      exif.focal_plane_px_per_mm = p.exif.focal_plane_px_per_mm;
      exif.recorded_width = p.exif.recorded_width;
      exif.recorded_height = p.exif.recorded_height;
    }
  }
  return exif;
}

// The calibration of a model selection: the fitted camera, where its
// intrinsics came from, the model and its steps, and one ball per photo.
Calibration CalibrationOf(const ModelSelectionResult& selection,
                          const ResolvedIntrinsics& intrinsics,
                          const std::vector<CalibrationPhoto>& photos,
                          const CalibrateOptions& options) {
  Calibration calibration;
  const CameraFitResult& fit = selection.fit;
  Calibration& c = calibration;
  c.camera = fit.camera;
  const FreeIntrinsics& free = fit.free;
  if (free.focal) c.fitted_intrinsics.push_back("focal");
  if (free.principal) c.fitted_intrinsics.push_back("principal");
  if (free.k1) c.fitted_intrinsics.push_back("k1");
  if (free.k2) c.fitted_intrinsics.push_back("k2");
  if (c.fitted_intrinsics.empty()) {
    c.intrinsics_source = intrinsics.source;
  } else {
    c.intrinsics_source = "fitted to the ball outline" + std::string(photos.size() > 1 ? "s" : "") +
                          " (" + free.Name() + "); starting values: " + intrinsics.source;
  }
  c.focal_known = intrinsics.focal_known || free.focal;
  c.warnings = intrinsics.warnings;
  c.scaled = intrinsics.scaled;
  c.fx_sigma_px = fit.sigma[kFocal];
  c.cx_sigma_px = fit.sigma[kCx];
  c.cy_sigma_px = fit.sigma[kCy];
  c.k1_sigma = fit.sigma[kK1];
  c.k2_sigma = fit.sigma[kK2];
  c.model_chosen = selection.chosen;
  c.model_reason = selection.reason;
  c.model_forced = selection.forced;
  c.kept_intrinsics_direction_error_deg = selection.kept_direction_error_deg;
  c.kept_intrinsics_direction_error_median_deg = selection.kept_direction_error_median_deg;
  for (const ModelCandidate& cand : selection.candidates) {
    c.model_steps.push_back({cand.name, cand.adds, cand.accepted, cand.verdict});
  }
  for (size_t i = 0; i < photos.size(); ++i) {
    const BallFit& ball = fit.balls[i];
    BallCalibration b;
    b.photo = photos[i].name;
    b.axis_in_cam = ball.cone.axis_in_cam;
    b.eps = ball.cone.eps;
    b.radius_mm = options.ball_radius_mm;
    b.rms_px = ball.rms_px;
    b.num_edge_points = ball.num_points;
    b.num_inliers = ball.num_inliers;
    b.axis_sigma_deg = ball.axis_sigma_deg;
    b.eps_sigma_rel = ball.eps_sigma_rel;
    b.predicted_direction_error_deg = ball.predicted_direction_error_deg;
    b.off_axis_deg = selection.off_axis_deg[i];
    c.balls.push_back(b);
  }
  return calibration;
}

}  // namespace

MultiPhotoCalibration CalibratePhotos(const std::vector<CalibrationPhoto>& photos,
                                      const CalibrateOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  if (photos.empty()) throw InputError("no photo given");
  const Image& first = *photos[0].image;
  const ExifFocal exif = CommonExif(photos);
  const ResolvedIntrinsics intrinsics =
      ResolveIntrinsics(options.intrinsics, first.width, first.height, exif);

  MultiPhotoCalibration out;
  std::vector<std::vector<Eigen::Vector2d>> edges;
  for (const CalibrationPhoto& p : photos) {
    DetectResult detected;
    try {
      detected = DetectBalls(*p.image, options.detect);
    } catch (const InputError& e) {  // e.g. a photo too small to search
      throw InputError(p.name + ": " + e.what(), e.exit_status());
    }
    if (detected.balls.empty()) {
      throw OutcomeError(
          p.name + ": no mirror ball found (" + NoBallAdvice(options.detect, detected) + ")",
          kExitNoBall);
    }
    out.detections.push_back(detected.balls[0]);
    edges.push_back(detected.balls[0].edge_points_px);
  }

  ModelSelectionOptions selection;
  selection.choice = options.model;
  selection.fit = options.fit;
  out.selection = SelectCameraModel(PriorFromResolved(intrinsics), edges, selection);
  if (!out.selection.ok) {
    std::string names;
    for (const CalibrationPhoto& p : photos) names += (names.empty() ? "" : ", ") + p.name;
    throw OutcomeError(names +
                       ": the ball's outline could not be fitted: " + out.selection.message);
  }

  out.calibration = CalibrationOf(out.selection, intrinsics, photos, options);
  out.warnings = intrinsics.warnings;
  return out;
}

PhotoCalibration CalibratePhoto(const Image& photo, const std::string& photo_name,
                                const ExifFocal& exif, const CalibrateOptions& options) {
  const MultiPhotoCalibration multi = CalibratePhotos({{photo_name, &photo, exif}}, options);
  PhotoCalibration out;
  out.calibration = multi.calibration;
  out.detection = multi.detections[0];
  out.fit = ConeFitOf(multi.selection.fit, 0);
  out.warnings = multi.warnings;
  return out;
}

std::string AssumedFocalWarning(const std::string& what, const Calibration& calib,
                                const CalibrateOptions& options) {
  if (calib.focal_known) return "";
  std::ostringstream os;
  os << what
     << ": the focal length is not known (no --focal-px or --focal-mm, none usable in EXIF) and "
        "the "
        "ball's outline cannot tell it: a "
     << options.intrinsics.assumed_focal_35mm << " mm-equivalent lens ("
     << std::lround(calib.camera.fx()) << " px) is assumed; directions may be off by about "
     << std::setprecision(2) << calib.kept_intrinsics_direction_error_median_deg
     << " deg (median; calibration.model.kept_intrinsics_direction_error_deg)";
  return os.str();
}

std::string RunCalibrateJob(const CalibrateJobOptions& options) {
  Diagnostics& diag = DiagnosticsOrDefault(options.diagnostics);
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  // Everything that can be wrong with the inputs and outputs is checked
  // before anything is written.
  for (const std::string* out : {&options.json_path, &options.overlay_path}) {
    if (!out->empty()) CheckOutputPath(*out);
  }
  std::vector<LoadedImage> loaded;
  loaded.reserve(options.photos.size());
  for (const std::string& path : options.photos) {
    loaded.push_back(ReadPhoto(path, options.read));
    const std::string repaired = loaded.back().repair.Summary(path);
    if (!repaired.empty()) diag.Warn(repaired);
  }
  std::vector<CalibrationPhoto> photos;
  for (size_t i = 0; i < loaded.size(); ++i) {
    CalibrationPhoto p;
    p.name = options.photos[i];
    p.image = &loaded[i].image;
    p.exif = ExifFocalOf(loaded[i].metadata);
    photos.push_back(p);
  }
  const MultiPhotoCalibration result = CalibratePhotos(photos, options.calibrate);
  const std::string what = options.photos.size() == 1
                               ? options.photos[0]
                               : std::to_string(options.photos.size()) + " photos";
  for (const std::string& w : result.warnings) {
    if (!options.quiet) diag.Warn(what + ": " + w);
  }
  const std::string assumed = AssumedFocalWarning(
      options.photos.size() == 1 ? options.photos[0]
                                 : std::to_string(options.photos.size()) + " photos",
      result.calibration, options.calibrate);
  if (!assumed.empty()) diag.Warn(assumed);
  for (const std::string& w : result.calibration.warnings) diag.Warn(w);
  const std::string json = CalibrationToJson(result.calibration);
  if (!options.overlay_path.empty()) {
    for (size_t i = 0; i < photos.size(); ++i) {
      DetectResult one;
      one.image_width = photos[i].image->width;
      one.image_height = photos[i].image->height;
      one.balls.push_back(result.detections[i]);
      WritePreview(OverlayPath(options.overlay_path, i, photos.size()),
                   DrawDetectOverlay(*photos[i].image, one), 0.0);
    }
  }
  if (!options.json_path.empty()) WriteTextFileAtomic(options.json_path, json);
  return json;
}

}  // namespace mb
