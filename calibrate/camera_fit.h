#pragma once
// Joint fit of the camera's intrinsics and the outline cones of one or more
// balls (docs/algorithms.md, fitting): several photos of one camera share the
// intrinsics, each ball has its own axis and eps.
//
// Parameters: one focal length f (fx = f, fy = f * the starting camera's
// fy / fx, which is 1 unless a camera file says otherwise), the principal
// point (cx, cy), the radial distortion k1, k2 (OpenCV's; p1, p2, k3 are held
// at the starting camera's values), and per ball the axis a and the cone's
// half-angle gamma = asin(eps). Which intrinsics are fitted is a
// FreeIntrinsics; the rest are held constant. With the intrinsics fixed the
// axis is a unit vector (Ceres SphereManifold); with any intrinsic free it is
// parametrised by its image, the pixel where the ray along it lands: changing
// the intrinsics then leaves each ball where the data put it in the image
// instead of rotating every axis with the focal length, which straightens the
// long focal length / distortion valley (cone_residual.h).
//
// Residual per edge pixel p_i of ball b: the angle between the undistorted
// ray u_i(p_i; intrinsics) and the cone, converted to pixels by the local
// image scale across the outline:
//   r_i = (angle(u_i, a_b) - gamma_b) / |d angle(u_i, a_b) / d p_i|,
// the first-order pixel distance from the edge point to the image of the
// cone (cone_residual.h), with the scale evaluated at the current parameters.
// The scale must move with the parameters: with a fixed per-point weight the
// pixel noise carries a weight that changes along the flat focal length /
// distortion valley, and the fit slides along it (a 4 % bias of f at 0.1 px
// of noise on three balls, measured). gamma (not eps, nor a distance and a
// radius) keeps the problem equally conditioned from eps = 1e-5 to 0.7,
// because the residual is linear in it.
//
// Rays from pixels inside Ceres: the distortion has no closed-form inverse.
// Each residual undistorts in double precision (Newton's method on the 2 x 2
// distortion map, stopped at 1e-14 in normalised units), then takes one more
// Newton step in the Jet type from the converged point x0:
//   x = x0 - J(x0)^-1 (D(x0; k) - x_d(p; f, c)),
// whose value is x0 (the bracket vanishes) and whose derivative is exactly
// the implicit-function derivative -J^-1 (dD/dk - dx_d/d(f, c)). Points past
// the distortion's fold-over radius make the evaluation fail, so Ceres
// rejects steps that would fold the lens model over the data.
//
// Loss: Cauchy, with scale max(loss_scale_px, 3 robust standard deviations
// of the residuals), re-estimated after each solve until it settles: with
// the fixed 1 px scale alone, a model that does not fit (residuals of a few
// px everywhere) has most points in the loss's non-convex tail and the solver
// crawls (100 iterations measured). Outliers of the stand or a highlight lie
// far beyond 3 sigma of a good fit either way. Inliers: residuals within
// outlier_sigmas robust standard deviations (1.4826 MAD per ball, at least
// 1 px). Uncertainties: the Gauss-Newton covariance of the inliers,
// sigma^2 (J^T J)^-1 with sigma^2 the inliers' residual variance, computed with
// Jacobi column scaling and a tiny ridge, so that a parameter the data do not
// determine gets a huge (not a pseudo-inverse's small) standard deviation.
// The predicted direction error of a ball is the largest one-sigma change,
// over photo pixels of its disc outside the rim band, of the direction that
// pixel shows, propagated from the covariance of its cone and the fitted
// intrinsics.

#include <array>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "calibrate/fit_options.h"
#include "core/camera.h"
#include "core/mirror_ball.h"

namespace mb {

// Which intrinsics a fit adjusts; the others keep the starting camera's value.
struct FreeIntrinsics {
  bool focal = false;      // one focal length (fx = f, fy = f * aspect)
  bool principal = false;  // cx, cy
  bool k1 = false;         // first radial coefficient
  bool k2 = false;         // second radial coefficient
  int NumParams() const { return (focal ? 1 : 0) + (principal ? 2 : 0) + k1 + k2; }
  // "fixed", or the fitted groups joined by '+' in this order:
  // "focal", "focal+principal", "focal+principal+k1", "focal+principal+k1+k2".
  std::string Name() const;
  bool operator==(const FreeIntrinsics& o) const {
    return focal == o.focal && principal == o.principal && k1 == o.k1 && k2 == o.k2;
  }
};

// Index of each intrinsic in the 5-vectors below.
enum IntrinsicIndex : int { kFocal = 0, kCx = 1, kCy = 2, kK1 = 3, kK2 = 4 };
inline constexpr int kNumFitIntrinsics = 5;

// The fit options (calibrate/fit_options.h), shared with FitOutlineCone.
using CameraFitOptions = OutlineFitOptions;

// A ball's cone: axis (unit, camera frame) and eps = sin(half-angle).
struct OutlineCone {
  Eigen::Vector3d axis_in_cam = Eigen::Vector3d::UnitZ();
  double eps = 0.0;
};

struct BallFit {
  OutlineCone cone;
  int num_points = 0;
  int num_inliers = 0;
  double rms_px = 0.0;               // RMS residual of the inliers, pixel-equivalent
  double robust_scale_px = 0.0;      // 1.4826 MAD of the residuals
  std::vector<double> residuals_px;  // per edge point (signed; outward positive)
  std::vector<bool> inlier;          // per edge point
  // One-sigma uncertainties (valid when CameraFitResult::covariance_ok).
  double axis_sigma_deg = 0.0;  // largest standard deviation of the axis
  double eps_sigma_rel = 0.0;   // sigma(eps) / eps
  // Largest one-sigma direction error of the map over the disc (outside the
  // rim band), from this cone's and the fitted intrinsics' covariance.
  double predicted_direction_error_deg = 0.0;

  MirrorBall ball() const { return MirrorBall(cone.axis_in_cam, cone.eps); }
};

struct CameraFitResult {
  bool converged = false;
  std::string message;  // Ceres' summary line, or why the fit failed
  FreeIntrinsics free;
  Camera camera;  // the fitted camera (the starting values where not fitted)
  std::vector<BallFit> balls;
  int num_points = 0;   // over all balls
  int num_inliers = 0;  // over all balls
  // Parameters fitted: free intrinsics + 3 per ball.
  int num_params = 0;
  bool covariance_ok = false;
  // The residuals' standard deviation that scales the covariance (px; the
  // inliers' RMS corrected for the parameters fitted).
  double residual_sigma_px = 0.0;
  // How much more (at most, over the fitted parameters) the arcs' correlated
  // edge errors make a standard deviation than independent errors would (1:
  // the residuals look independent along the outline). Applied to the balls'
  // sigmas and predicted direction errors, not to `sigma` below.
  double arc_correlation_inflation = 1.0;
  // One-sigma uncertainty of each intrinsic (kFocal in px of fx, kCx, kCy in
  // px, kK1, kK2 unitless); 0 for an intrinsic that was not fitted. Huge
  // (not infinite) when the data do not determine it.
  std::array<double, kNumFitIntrinsics> sigma{};
  // Correlation between fitted intrinsics (kNumFitIntrinsics^2, 0 elsewhere,
  // 1 on the diagonal) and the largest |correlation| of each fitted intrinsic
  // with any other fitted intrinsic or cone parameter.
  Eigen::Matrix<double, kNumFitIntrinsics, kNumFitIntrinsics> correlation =
      Eigen::Matrix<double, kNumFitIntrinsics, kNumFitIntrinsics>::Identity();
  std::array<double, kNumFitIntrinsics> max_abs_correlation{};
};

// Fits the free intrinsics of `start` and one cone per entry of
// `edge_px_per_ball` (photo pixels of the outline's sub-pixel edge points;
// each ball needs at least 5). `start_cones`: one per ball, or empty to start
// from each outline's mean ray. A failed fit (too few points, points the lens
// model cannot unproject, no convergence) is converged = false with a
// message. Throws InputError for bad options, CHECKs on mismatched sizes.
CameraFitResult FitCameraAndBalls(const Camera& start, const FreeIntrinsics& free,
                                  const std::vector<std::vector<Eigen::Vector2d>>& edge_px_per_ball,
                                  const std::vector<OutlineCone>& start_cones,
                                  const CameraFitOptions& options = {});

// The same evaluation at the given camera and cones, without solving:
// residuals, inliers, and the linearised covariance and sensitivities as if
// `free` were fitted from there. Tells whether the data determine a
// parameter before fitting it (a parameter they do not determine leaves the
// solver wandering along a flat valley). `cones`: one per ball.
CameraFitResult AssessCameraAndBalls(
    const Camera& camera, const FreeIntrinsics& free,
    const std::vector<std::vector<Eigen::Vector2d>>& edge_px_per_ball,
    const std::vector<OutlineCone>& cones, const CameraFitOptions& options = {});

// The residuals (px, as in the fit) of edge points against a cone
// under a camera. NaN for a point the camera cannot unproject.
std::vector<double> ConeResidualsPx(const Camera& camera, const OutlineCone& cone,
                                    const std::vector<Eigen::Vector2d>& edge_px);

// Largest angle (deg) between the directions that the same photo pixel shows
// under two calibrations of a ball (camera + cone), over pixels of the first
// ball's disc outside the rim band (rings of equal steps in the disc radius);
// `median_deg`, if given, receives the median over those pixels.
double MaxDirectionChangeDeg(const Camera& camera_a, const OutlineCone& cone_a,
                             const Camera& camera_b, const OutlineCone& cone_b, double rim_band_deg,
                             double* median_deg = nullptr);

}  // namespace mb
