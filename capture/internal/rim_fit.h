#pragma once
// The outline fitted to the pixels (capture/detect.h, the last stage);
// internal.
//
// Every pixel within a few blurs of the outline is predicted by a model of
// the rim's image, and the outline, the blur and the model's per-sector
// coefficients are fitted to the pixels together (Ceres), rather than an
// ellipse to edge points an edge detector located one profile at a time.
//
// Model. A pixel at signed distance d from the outline (positive outside;
// the exact distance for a circle, a close first-order one for an ellipse)
// sees, along the outline's normal, the scene
//   outside (t > 0):  B0 + B1 t                   (the background, locally linear)
//   inside  (t < 0):  A0 + A1 t + K sqrt(-t)      (the reflection: a step and, where
//                                                  the ball reflects grazing rays,
//                                                  the square-root cusp of
//                                                  sin(theta) = rho)
// blurred by a Gaussian of standard deviation s (the lens and the pixel's own
// area: s^2 = psf^2 + 1/12, the variance of a unit pixel projected on any
// direction). The five coefficients belong to a sector of the outline
// (about kSectorPx of arc); they are linear and are projected out of the
// fit (variable projection, Kaufman's Jacobian), so the solver sees only
// the ellipse's five parameters and log s. Each sector is one residual
// block with a Cauchy loss: a stand, a highlight or a reflection edge
// inside the window spoils its sector, not the outline.
//
// Sectors with little step (where the rim reflects what lies just behind
// the ball) carry little information and weigh little; that is what the
// fit's covariance reports. Its uncertainty is the larger of that
// covariance and the delete-one-arc jackknife (8 and 16 arcs), which sees
// errors that persist along the outline.

#include <vector>

#include <Eigen/Core>

#include "capture/detect_edges.h"
#include "core/image.h"
#include "core/outline.h"

namespace mb::detect_internal {

struct RimFitOptions {
  double blur_px = 0.7;      // initial PSF sigma (without the pixel's area)
  bool circle_only = false;  // fit (cx, cy, R)
  // Pixels used: from `inner_px` inside to `outer_px` outside the initial
  // outline, plus kWindowBlurs blurs; both > 0.
  double inner_px = 2.0;
  double outer_px = 3.0;
  float clip_value = 0.0f;  // pixels at or above it are not used (0: none)
  int max_iterations = 25;
};

struct RimFitResult {
  bool ok = false;
  Ellipse ellipse;
  double blur_px = 0.0;  // fitted PSF sigma (without the pixel's area)
  // 1-sigma uncertainties (px): centre (RMS of the two axes), equivalent
  // radius, semi-major and semi-minor axes; angle (deg).
  double center_sigma_px = 0.0;
  double radius_sigma_px = 0.0;
  double major_sigma_px = 0.0;
  double minor_sigma_px = 0.0;
  double angle_sigma_deg = 0.0;
  int pixels = 0;
  int sectors = 0;
  double rms = 0.0;  // RMS pixel residual (luminance units)
  // The fitted compression of the reflection inside the rim: px of the
  // outside per sqrt(px) of depth (2 f sqrt(2 / r) for an environment at
  // infinity).
  double compression = 0.0;
  // Per sector with a clear step: the outline's position fitted on the
  // sector alone (with the global blur), for fits that take points.
  std::vector<Eigen::Vector2d> sector_points_px;
  std::vector<Eigen::Vector2d> weak_points_px;  // sectors without a clear step, or spoilt
};

RimFitResult FitRimToPixels(const LumaSampler& luma, const Image& photo, const Ellipse& initial,
                            double noise_sigma, const RimFitOptions& options);

}  // namespace mb::detect_internal
