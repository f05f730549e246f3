#include "calibrate/cone_fit.h"

#include "calibrate/camera_fit.h"
#include "core/error.h"

namespace mb {

ConeFitResult FitOutlineCone(const Camera& camera, const std::vector<Eigen::Vector2d>& edge_px,
                             const ConeFitOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  const CameraFitResult fit = FitCameraAndBalls(camera, FreeIntrinsics{}, {edge_px}, {}, options);
  ConeFitResult result = ConeFitOf(fit, 0);
  result.num_points = static_cast<int>(edge_px.size());
  return result;
}

ConeFitResult ConeFitOf(const CameraFitResult& fit, size_t index) {
  ConeFitResult result;
  result.converged = fit.converged;
  result.message = fit.message;
  if (index >= fit.balls.size()) return result;
  const BallFit& ball = fit.balls[index];
  result.axis_in_cam = ball.cone.axis_in_cam;
  result.eps = ball.cone.eps;
  result.num_points = ball.num_points;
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
