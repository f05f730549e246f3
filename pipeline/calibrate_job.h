#pragma once
// From photos to a calibration (`mirrorball calibrate`, and the first step of
// `unwrap` when no calibration is given): detect the ball in each photo
// (capture/detect.h), take the starting intrinsics (calibrate/calibration.h:
// command line, camera file, EXIF, or a stated assumption), then fit the
// balls' cones and as much of the camera as the data determine
// (calibrate/model_selection.h): one focal length, the principal point,
// radial distortion, chosen by identifiability, an information criterion and
// held-out arcs, or as forced by ModelChoice.
//
// Several photos of one camera (the ball at different places in the frame)
// share the intrinsics; each photo contributes its best ball, with its own
// axis and eps. The photos must have the same size and agree on the EXIF
// focal length.

#include <optional>
#include <string>
#include <vector>

#include "calibrate/calibration.h"
#include "calibrate/cone_fit.h"
#include "calibrate/model_selection.h"
#include "capture/detect.h"
#include "core/diagnostics.h"
#include "core/image.h"
#include "core/image_io.h"

namespace mb {

struct PhotoCalibration {
  Calibration calibration;  // camera + the fitted ball (balls[0])
  DetectedBall detection;   // the ball that was fitted (the best one)
  ConeFitResult fit;        // that ball's cone fit (with the chosen camera)
  // What EXIF said that was not used (ResolvedIntrinsics::warnings).
  std::vector<std::string> warnings;
};

struct CalibrateOptions {
  IntrinsicsOptions intrinsics;
  DetectOptions detect;
  ConeFitOptions fit;  // loss, outlier threshold, iterations, rim band
  // Which intrinsics to fit: auto (the data decide) or a forced model.
  // Default auto.
  ModelChoice model = ModelChoice::kAuto;
  std::optional<double> ball_radius_mm;  // turns eps into a distance; > 0
  std::string ValidationError() const;
};

// One photo of a multi-photo calibration.
struct CalibrationPhoto {
  std::string name;              // path as given (for messages and the ball's "photo")
  const Image* image = nullptr;  // linear; not owned
  ExifFocal exif;
};

struct MultiPhotoCalibration {
  Calibration calibration;               // balls[i] belongs to photos[i]
  std::vector<DetectedBall> detections;  // per photo
  ModelSelectionResult selection;
  // What EXIF said that was not used, and why (ResolvedIntrinsics::warnings);
  // for the caller's Diagnostics.
  std::vector<std::string> warnings;
};

// Throws InputError naming the photo: kExitNoBall when a photo has no ball,
// kExitUsage for photos of different sizes or EXIF focal lengths and bad
// intrinsics, kExitFailure when the fit does not converge (never a silently
// wrong calibration).
MultiPhotoCalibration CalibratePhotos(const std::vector<CalibrationPhoto>& photos,
                                      const CalibrateOptions& options);

// One photo (CalibratePhotos with one photo).
PhotoCalibration CalibratePhoto(const Image& photo_linear, const std::string& photo_name,
                                const ExifFocal& exif, const CalibrateOptions& options);

// The warning (one line, for Diagnostics::Warn) for a calibration
// whose focal length is not known (no --focal-px or --focal-mm, none in EXIF)
// and that the outlines could not tell, so the default lens was assumed; ""
// when the focal length is known. `what` names the photo(s).
std::string AssumedFocalWarning(const std::string& what, const Calibration& calib,
                                const CalibrateOptions& options);

struct CalibrateJobOptions {
  std::vector<std::string> photos;
  CalibrateOptions calibrate;
  std::string json_path;  // where to write the calibration; empty = stdout only
  // Optional PNG of the detection: for several photos, one per photo with
  // "_<i>" before the extension (fit.png -> fit_0.png, fit_1.png, ...).
  std::string overlay_path;
  ReadOptions read;    // pixel limit of the photos
  bool quiet = false;  // kept for callers; warnings print regardless (they are about the result)
  // Where warnings go (core/diagnostics.h); nullptr: stderr.
  Diagnostics* diagnostics = nullptr;
  std::string ValidationError() const;
};

// Reads and calibrates the photos and writes the calibration JSON (and
// overlays); returns the JSON text. Everything is checked before anything is
// written.
std::string RunCalibrateJob(const CalibrateJobOptions& options);

}  // namespace mb
