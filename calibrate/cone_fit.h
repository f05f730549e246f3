#pragma once
// Fitting a ball's outline cone to edge points (docs/algorithms.md, fitting).
//
// A ray u is on the outline iff angle(u, a) = asin(eps). With the camera's
// intrinsics known, the edge pixels become rays and the fit has three
// parameters: the axis a on the unit sphere (Ceres SphereManifold) and the
// cone's half-angle gamma = asin(eps). gamma (not eps, nor a distance and a
// radius) is the parameter because the residual is linear in it, which keeps
// the problem equally conditioned from eps = 1e-5 (a telephoto far away) to
// eps = 0.7 (very close).
//
// Residual per edge point, in pixel-equivalent units so that the robust
// loss's scale reads in pixels: f * (angle(u_i, a) - gamma), f the mean focal
// length. Loss: Cauchy with the given scale.
//
// Uncertainties come from the Gauss-Newton covariance at the solution, scaled
// by the residuals' variance (the loss's inliers), each sigma raised to the
// cluster-robust one over arcs of the outline where that is larger (edge
// errors correlated along the rim; calibrate/camera_fit.cc), and are turned
// into the predicted direction error of the map: the largest one-sigma
// change of the direction a photo pixel of the disc shows (outside the rim
// band).
//
// This is the one-ball, fixed-intrinsics case of calibrate/camera_fit.h
// (FitCameraAndBalls), which also fits the camera and several balls.

#include <string>
#include <vector>

#include <Eigen/Core>

#include "calibrate/camera_fit.h"
#include "calibrate/fit_options.h"
#include "core/camera.h"
#include "core/mirror_ball.h"

namespace mb {

// The fit options (calibrate/fit_options.h), shared with FitCameraAndBalls.
using ConeFitOptions = OutlineFitOptions;

struct ConeFitResult {
  bool converged = false;
  std::string message;  // Ceres' summary line, or why the fit failed
  Eigen::Vector3d axis_in_cam = Eigen::Vector3d::UnitZ();
  double eps = 0.0;
  int num_points = 0;
  int num_inliers = 0;
  double rms_px = 0.0;  // RMS residual of the inliers, pixel-equivalent
  // One-sigma uncertainties; valid when covariance_ok.
  bool covariance_ok = false;
  double axis_sigma_deg = 0.0;  // largest axis standard deviation
  double eps_sigma_rel = 0.0;   // sigma(eps) / eps
  double predicted_direction_error_deg = 0.0;
  std::vector<bool> inlier;  // per input point

  MirrorBall ball() const { return MirrorBall(axis_in_cam, eps); }
};

// Needs at least 5 points; fewer (or points the camera cannot unproject) give
// converged = false with a message. Throws InputError for bad options.
ConeFitResult FitOutlineCone(const Camera& camera, const std::vector<Eigen::Vector2d>& edge_px,
                             const ConeFitOptions& options = {});

// Ball `index` of a camera fit as a cone fit (converged and message of the
// whole fit; only those when there is no such ball).
ConeFitResult ConeFitOf(const CameraFitResult& fit, size_t index);

}  // namespace mb
