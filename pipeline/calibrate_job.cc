#include "pipeline/calibrate_job.h"

#include <cmath>
#include <iostream>
#include <sstream>

#include "capture/image_io.h"
#include "core/error.h"
#include "core/file_util.h"
#include "mapgen/map_writer.h"

namespace mb {

std::string CalibrateOptions::ValidationError() const {
  std::string e = intrinsics.ValidationError();
  if (e.empty()) e = detect.ValidationError();
  if (e.empty()) e = fit.ValidationError();
  if (e.empty() && ball_radius_mm && !(*ball_radius_mm > 0 && std::isfinite(*ball_radius_mm))) {
    e = "--ball-radius-mm must be positive";
  }
  return e;
}

std::string CalibrateJobOptions::ValidationError() const {
  if (photos.empty()) return "no photo given";
  if (photos.size() > 1) {
    return "several photos in one calibration (a shared rig calibration) are not supported yet: "
           "calibrate one photo";
  }
  return calibrate.ValidationError();
}

PhotoCalibration CalibratePhoto(const Image& photo, const std::string& photo_name,
                                const ExifFocal& exif, const CalibrateOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  const ResolvedIntrinsics intrinsics =
      ResolveIntrinsics(options.intrinsics, photo.width, photo.height, exif);
  DetectResult detected;
  try {
    detected = DetectBalls(photo, options.detect);
  } catch (const InputError& e) {  // e.g. a photo too small to search
    throw InputError(photo_name + ": " + e.what(), e.exit_status());
  }
  if (detected.balls.empty()) {
    throw InputError(photo_name +
                         ": no mirror ball found (try --hint X,Y,R with its approximate centre "
                         "and radius in pixels)",
                     kExitNoBall);
  }
  PhotoCalibration out;
  out.detection = detected.balls[0];
  out.fit = FitOutlineCone(intrinsics.camera, out.detection.edge_points_px, options.fit);
  if (!out.fit.converged) {
    throw InputError(photo_name + ": the ball's outline could not be fitted: " + out.fit.message,
                     kExitFailure);
  }
  Calibration& c = out.calibration;
  c.camera = intrinsics.camera;
  c.intrinsics_source = intrinsics.source;
  c.focal_known = intrinsics.focal_known;
  c.model_chosen = "fixed intrinsics, fitted ball (axis, eps)";
  std::ostringstream reason;
  reason << "The camera's intrinsics come from: " << intrinsics.source << ". The ball's outline ("
         << out.fit.num_inliers << " of " << out.fit.num_points << " edge points kept, RMS "
         << out.fit.rms_px
         << " px) fixes the ball's direction and its distance in radii (3 parameters).";
  if (!intrinsics.focal_known) {
    reason << " The focal length was assumed: for a ball near the image centre a 5 % error in "
              "it costs at most about 0.26 deg at 10 radii, but off-axis balls and close "
              "distances are more sensitive. Give --focal-px, --focal-mm with --sensor-mm, or "
              "--camera for an exact result.";
  }
  reason << " Focal length, principal point and distortion are not fitted from one outline: "
            "they are not separable from it without a prior.";
  c.model_reason = reason.str();
  BallCalibration b;
  b.axis_in_cam = out.fit.axis_in_cam;
  b.eps = out.fit.eps;
  b.radius_mm = options.ball_radius_mm;
  b.rms_px = out.fit.rms_px;
  b.num_edge_points = out.fit.num_points;
  b.num_inliers = out.fit.num_inliers;
  b.axis_sigma_deg = out.fit.axis_sigma_deg;
  b.eps_sigma_rel = out.fit.eps_sigma_rel;
  b.predicted_direction_error_deg = out.fit.predicted_direction_error_deg;
  c.balls.push_back(b);
  return out;
}

std::string RunCalibrateJob(const CalibrateJobOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  const LoadedImage photo = ReadPhoto(options.photos[0], options.read);
  const std::string repaired = photo.repair.Summary(options.photos[0]);
  if (!repaired.empty()) std::cerr << "mirrorball: warning: " << repaired << "\n";
  for (const std::string* out : {&options.json_path, &options.overlay_path}) {
    if (!out->empty()) CheckOutputPath(*out);
  }
  ExifFocal exif;
  exif.focal_mm = photo.metadata.focal_length_mm;
  exif.focal_35mm = photo.metadata.focal_length_35mm;
  const PhotoCalibration pc =
      CalibratePhoto(photo.image, options.photos[0], exif, options.calibrate);
  const std::string json = CalibrationToJson(pc.calibration);
  if (!options.json_path.empty()) WriteTextFileAtomic(options.json_path, json);
  if (!options.overlay_path.empty()) {
    DetectResult result;
    result.image_width = photo.image.width;
    result.image_height = photo.image.height;
    result.balls.push_back(pc.detection);
    WritePreview(options.overlay_path, DrawDetectOverlay(photo.image, result), 0.0);
  }
  return json;
}

}  // namespace mb
