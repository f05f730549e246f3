#pragma once
// Robust geometric fit of an ellipse (or a circle) to edge points; internal to
// the detector (capture/detect.h), exposed for its tests.
//
// The residual is the Sampson distance of a point p to the conic
//     F(p) = (p - c)^T A (p - c) - 1,  A symmetric positive definite,
//     d(p) = F(p) / |grad F(p)| = F(p) / (2 |A (p - c)|),
// the first-order geometric (orthogonal) distance: exact for a circle up to a
// relative error d / (2R), i.e. below 1e-3 px for the sub-pixel residuals
// met here. Circles use the exact distance |p - c| - R.
//
// The solver is iteratively reweighted Gauss-Newton (Levenberg-Marquardt
// damped): weights from Huber's function for the first iterations (a convex
// start that tolerates a rough initial outline), then Tukey's biweight (which
// gives zero weight to gross outliers: the stand, occluders, highlights), both
// with the robust scale 1.4826 * median(|d|) recomputed every iteration.
// Coordinates are shifted and scaled by the initial ellipse so that the
// normal equations are well conditioned at any image size.

#include <vector>

#include <Eigen/Core>

#include "core/outline.h"

namespace mb::detect_internal {

struct EllipseFitOptions {
  bool circle_only = false;  // fit (cx, cy, R) instead of five parameters
  int max_iterations = 40;
  int huber_iterations = 4;  // iterations with Huber weights before Tukey's
  double huber_k = 1.345;    // in units of the robust scale
  double tukey_c = 4.685;    // in units of the robust scale
  // Floor of the robust scale (px): keeps clean renders (scale ~0.01 px) from
  // down-weighting points for residuals nobody would call outliers.
  double min_scale_px = 0.1;
  // Per point (empty: none): a bound, not a measurement. The outline must
  // enclose it, within one_sided_margin robust scales; inside the outline
  // it counts for nothing. Edges against clipped pixels are such bounds: the
  // clipping ends at the rim or, where the rim's reflection clips too,
  // inside it.
  std::vector<bool> one_sided;
  double one_sided_margin = 2.0;
};

struct EllipseFitResult {
  bool ok = false;  // false: too few points, or the conic stopped being an ellipse
  Ellipse ellipse;
  std::vector<double> residuals_px;  // signed (positive outside), per point
  std::vector<double> weights;       // final robust weights in [0, 1]
  double scale_px = 0.0;             // final robust scale (before the floor)
  double threshold_px = 0.0;         // |residual| above this is an outlier
  int iterations = 0;
  // Covariance of (cx, cy, equivalent radius) in px^2 from the weighted
  // normal equations and the inliers' residual variance, times
  // correlation_inflation.
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  // Edge errors along an outline are correlated (texture, reflections, a
  // rim that fades), and the fit's errors come from their slowest
  // variations around it, which white noise of the same variance would make
  // this many times weaker: the inliers' residual power in modes 3 to 6 of
  // the angle around the ellipse (the lowest the fit leaves) over that of
  // white noise. At least 1; about 1 for white noise (it is an estimate from
  // 8 numbers: its own spread is about 50 %).
  double correlation_inflation = 1.0;
};

EllipseFitResult FitEllipseRobust(const std::vector<Eigen::Vector2d>& points_px,
                                  const Ellipse& initial, const EllipseFitOptions& options);

// Squared distances (px^2) of points to the outline fitted without the arc
// they lie on, summed over all arcs: the points are split into `num_arcs`
// arcs of equal angle about the ellipse's centre, and for each arc the
// outline fitted to the other points is predicted by one Gauss-Newton step of
// unweighted least squares from the fit to all (the points' own, a nearly
// converged start). The ellipse's five parameters and the circle's three
// (from `circle`, its own fit) are each checked this way: an ellipse that the
// data determines predicts the arcs it was not fitted to at least as well as
// the circle does. O(points) in all.
struct HeldOutArcErrors {
  double ellipse_sse_px2 = 0.0;
  double circle_sse_px2 = 0.0;
};
HeldOutArcErrors PredictHeldOutArcs(const std::vector<Eigen::Vector2d>& points_px,
                                    const Ellipse& ellipse, const Ellipse& circle, int num_arcs);

// The delete-one-arc jackknife of the outline: the points are split into
// `num_arcs` arcs of equal angle about the fit's centre, the outline is
// refitted without each arc that has points (one Gauss-Newton step from
// `fit`, as in PredictHeldOutArcs; the circle's three parameters if
// `circle`, else the ellipse's five), and the covariance of (cx, cy,
// equivalent radius) in px^2 is (g - 1) / g times the sum of the
// replicates' outer products about their mean (g arcs with points). Edge
// errors that persist along an arc (a side of the rim that fades, texture,
// a clipped stretch) move the replicates apart, however densely the arc is
// sampled; the fit's own covariance sees them only through the residuals'
// lowest modes. Not ok if fewer than two arcs have points or the rest
// without some arc does not determine the model.
struct ArcJackknife {
  bool ok = false;
  int arcs = 0;  // arcs with points
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
};
ArcJackknife ArcJackknifeCovariance(const std::vector<Eigen::Vector2d>& points_px,
                                    const Ellipse& fit, bool circle, int num_arcs);

// The Sampson distance (px) of a point to an ellipse, signed, positive outside.
double EllipseSampsonDistance(const Ellipse& ellipse, const Eigen::Vector2d& point_px);

// Point and outward unit normal of the ellipse at eccentric anomaly t (rad).
void EllipsePointAndNormal(const Ellipse& ellipse, double t, Eigen::Vector2d* point_px,
                           Eigen::Vector2d* normal);

// n eccentric anomalies spaced evenly in arc length, starting at t = 0.
std::vector<double> EllipseEvenArcParameters(const Ellipse& ellipse, int n);

// Perimeter (px), by Ramanujan's second approximation (relative error below
// 1e-9 for axis ratios up to 2, 1e-5 at 10).
double EllipsePerimeter(const Ellipse& ellipse);

}  // namespace mb::detect_internal
