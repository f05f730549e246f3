#pragma once
// Validating a fit against the truth of a synthetic render (synth/scene.h).
//
// The truth outline ellipse is BallTruth::outline_ellipse (core's
// OutlineEllipse at the truth camera and ball; none with lens distortion);
// the truth outline points are BallTruth::outline_points_px (360, with
// distortion). A detection is compared by
//   centre error (px, Euclidean and the offset detected - truth),
//   semi-axis errors (px, detected - truth), axis angle error (deg, detected -
//   truth folded into (-90, 90]; only when the truth is not a circle: (major -
//   minor) / major >= kMinEllipticityForAngle),
//   outline residual: RMS and max distance (px) from the truth outline points
//   to the detected ellipse.
// A calibration by
//   axis error (deg, angle between axes), eps relative error (eps / eps_true -
//   1), focal relative error (fx / fx_true - 1, fy likewise), principal point
//   error (px), outline residual of the fitted model (truth outline points to
//   the fitted cone projected with the fitted camera, px), and the direction
//   error of the fit: for photo positions on the truth ball (an area-uniform
//   grid of disc positions outside the rim band), the angle between the
//   direction the fitted geometry assigns (Camera::RayFromPixel then
//   MirrorBall::ReflectRay at the fitted values) and the truth direction.

#include <cmath>
#include <cstdint>
#include <optional>

#include <Eigen/Core>

#include "core/camera.h"
#include "core/mirror_ball.h"
#include "core/outline.h"
#include "synth/scene.h"
#include "validate/error_stats.h"

namespace mb {

// A truth ellipse with (major - minor) / major below this has no
// meaningful orientation (a circle): angle errors are not reported.
inline constexpr double kMinEllipticityForAngle = 1e-3;
// Taps per footprint side of the truth's box filter over environment files.
// of a calibration (a ball needs its camera).
struct FitEstimate {
  std::optional<Ellipse> outline;  // detection: balls[0].ellipse
  std::optional<Camera> camera;    // calibration: camera
  std::optional<MirrorBall> ball;  // calibration: balls[0]
};

struct FitValidationResult {
  // Detection (when FitEstimate::outline).
  bool has_detection = false;
  bool truth_ellipse_available = false;  // false with lens distortion
  Ellipse truth_ellipse;
  Ellipse detected_ellipse;
  Eigen::Vector2d center_offset_px = Eigen::Vector2d::Constant(NAN);  // detected - truth
  double center_error_px = NAN;
  double semi_major_error_px = NAN;  // detected - truth
  double semi_minor_error_px = NAN;
  double angle_error_deg = NAN;  // NaN when the truth is a circle
  double outline_rms_px = NAN;   // truth outline points to the detected ellipse
  double outline_max_px = NAN;

  // Calibration (when FitEstimate::camera and ball).
  bool has_calibration = false;
  double axis_error_deg = NAN;
  double eps_rel_error = NAN;    // eps / eps_true - 1
  double focal_rel_error = NAN;  // fx / fx_true - 1
  double fy_rel_error = NAN;
  double principal_point_error_px = NAN;
  double calib_outline_rms_px = NAN;  // truth outline points to the fitted cone's image
  double calib_outline_max_px = NAN;
  // Per disc sample; the weighted fields weigh samples equally (the grid is
  // area-uniform on the disc, which is equal-solid-angle for eps = 0).
  ErrorStats direction_error_deg;
  // Disc samples whose photo position the fitted ball does not cover.
  std::int64_t direction_misses = 0;
};

// Throws InputError for a truth that does not validate, an estimate for
// another image size, or a bad rim band.
FitValidationResult ValidateFit(const synth::Scene& truth, const FitEstimate& estimate,
                                double rim_band_deg = 3.0);

}  // namespace mb
