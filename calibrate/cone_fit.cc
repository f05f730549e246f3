#include "calibrate/cone_fit.h"

#include "calibrate/camera_fit.h"
#include "core/error.h"

namespace mb {

std::string ConeFitOptions::ValidationError() const {
  if (!(loss_scale_px > 0)) return "the loss scale must be positive";
  if (!(outlier_sigmas > 0)) return "the outlier threshold must be positive";
  if (max_iterations < 1) return "max_iterations must be >= 1";
  if (!(rim_band_deg >= 0)) return "the rim band must be >= 0 degrees";
  return "";
}

ConeFitResult FitOutlineCone(const Camera& camera, const std::vector<Eigen::Vector2d>& edge_px,
                             const ConeFitOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  CameraFitOptions fit_options;
  fit_options.loss_scale_px = options.loss_scale_px;
  fit_options.outlier_sigmas = options.outlier_sigmas;
  fit_options.max_iterations = options.max_iterations;
  fit_options.rim_band_deg = options.rim_band_deg;
  const CameraFitResult fit =
      FitCameraAndBalls(camera, FreeIntrinsics{}, {edge_px}, {}, fit_options);
  ConeFitResult result;
  result.converged = fit.converged;
  result.message = fit.message;
  result.num_points = static_cast<int>(edge_px.size());
  if (fit.balls.empty()) return result;
  const BallFit& ball = fit.balls[0];
  result.axis_in_cam = ball.cone.axis_in_cam;
  result.eps = ball.cone.eps;
  result.num_inliers = ball.num_inliers;
  result.rms_px = ball.rms_px;
  result.covariance_ok = fit.covariance_ok;
  result.axis_sigma_deg = ball.axis_sigma_deg;
  result.eps_sigma_rel = ball.eps_sigma_rel;
  result.predicted_direction_error_deg = ball.predicted_direction_error_deg;
  result.inlier = ball.inlier;
  return result;
}

}  // namespace mb
