#pragma once
// The image of a ball's outline under a distortion-free pinhole camera.
//
// The outline is the cone of rays u with angle(u, a) = asin(eps) (docs/algorithms.md, fitting). In
// normalised coordinates m = (x, y, 1) that is the quadric m^T (a a^T - (1 - eps^2) I) m = 0 with
// m.a > 0; in pixels p = K m it is an ellipse whose major axis points at the principal point (a
// circle when the ball is on the optical axis). It is computed in closed form from the axis's angle
// to the optical axis and eps (outline.cc), accurate to round-off from eps = 1e-9 to kMaxEps.
//
// Ellipse convention used everywhere in the project: centre in OpenCV pixel
// coordinates, semi-axes (major >= minor) in pixels, angle of the major axis in
// degrees in [0, 180), measured from +x towards +y (clockwise on screen, as
// cv::RotatedRect). Note that the ellipse centre is not the image of the ball
// centre.

#include <optional>

#include <Eigen/Core>

#include "core/camera.h"
#include "core/mirror_ball.h"

namespace mb {

struct Ellipse {
  Eigen::Vector2d center_px = Eigen::Vector2d::Zero();
  double semi_major_px = 0.0;
  double semi_minor_px = 0.0;
  double angle_deg = 0.0;
  // The radius of the circle with the same area, sqrt(semi_major * semi_minor).
  double EquivalentRadius() const;
};

// The outline ellipse; nullopt when the outline is not a bounded ellipse in the
// image plane (the cone reaches 90 degrees from the optical axis). Ignores
// lens distortion (with distortion the outline is not an ellipse).
std::optional<Ellipse> OutlineEllipse(const Camera& camera, const MirrorBall& ball);

// Signed distance-like value of a pixel to the ellipse conic (zero on it);
// negative inside. For tests and detectors.
double EllipseAlgebraicDistance(const Ellipse& ellipse, const Eigen::Vector2d& pixel);

}  // namespace mb
