#pragma once
// From photos to a calibration (`mirrorball calibrate`, and the first step of
// `unwrap` when no calibration is given): detect the ball (capture/detect.h),
// take the intrinsics (calibrate/calibration.h: command line, camera file,
// EXIF, or a stated assumption) and fit the outline cone (calibrate/
// cone_fit.h).
//
// Model: the intrinsics are fixed to their source and the ball's axis and eps
// are fitted (3 parameters). The report says where the intrinsics came from
// and what an assumed focal length costs. Fitting the focal length, principal
// point and distortion from the data (with model selection) is planned work
// (see the calibration issue); until then they are never fitted to noise.

#include <optional>
#include <string>
#include <vector>

#include "calibrate/calibration.h"
#include "calibrate/cone_fit.h"
#include "capture/detect.h"
#include "capture/image_io.h"
#include "core/image.h"

namespace mb {

struct PhotoCalibration {
  Calibration calibration;  // camera + the fitted ball (balls[0])
  DetectedBall detection;   // the ball that was fitted (the best one)
  ConeFitResult fit;
};

struct CalibrateOptions {
  IntrinsicsOptions intrinsics;
  DetectOptions detect;
  ConeFitOptions fit;
  std::optional<double> ball_radius_mm;  // turns eps into a distance; > 0
  std::string ValidationError() const;
};

// Throws InputError(kExitNoBall) naming the photo when no ball is found, and
// InputError(kExitFailure) when the fit does not converge (never a silently
// wrong calibration).
PhotoCalibration CalibratePhoto(const Image& photo_linear, const std::string& photo_name,
                                const ExifFocal& exif, const CalibrateOptions& options);

struct CalibrateJobOptions {
  std::vector<std::string> photos;
  CalibrateOptions calibrate;
  std::string json_path;     // where to write the calibration; empty = stdout only
  std::string overlay_path;  // optional PNG of the detection
  ReadOptions read;          // pixel limit of the photo
  std::string ValidationError() const;
};

// Calibrates the first photo (one photo per calibration for now) and writes
// the calibration JSON; returns its text.
std::string RunCalibrateJob(const CalibrateJobOptions& options);

}  // namespace mb
