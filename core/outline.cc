#include "core/outline.h"

#include <algorithm>
#include <cmath>

#include <Eigen/SVD>

namespace mb {

double Ellipse::EquivalentRadius() const { return std::sqrt(semi_major_px * semi_minor_px); }

std::optional<Ellipse> OutlineEllipse(const Camera& camera, const MirrorBall& ball) {
  // In closed form (no conic K^-T Q K^-1: with Q = a a^T - (1 - eps^2) I its
  // O(eps^2) part cancels against O(1) terms, 2.6e-4 px of error at eps 1e-6).
  // In normalised coordinates, with the axis at angle beta from the optical
  // axis and azimuth phi, the cone's half-angle gamma = asin(eps) meets the
  // plane z = 1 in an ellipse whose major axis is radial (along phi), ending
  // at tan(beta - gamma) and tan(beta + gamma). With
  //     d = cos(beta + gamma) cos(beta - gamma) = cos^2 beta - eps^2,
  // its centre is at sin(beta) cos(beta) / d along phi, its semi-major axis
  // eps cos(gamma) / d and its semi-minor axis eps / sqrt(d): each a product
  // of well-conditioned factors for every eps.
  const Eigen::Vector3d& a = ball.axis_in_cam();
  const double eps = ball.eps();
  const double sin_beta = std::hypot(a.x(), a.y());
  const double cos_beta = a.z();
  const double d = (cos_beta - eps) * (cos_beta + eps);
  // The cone must stay in front of the camera: beta + gamma < 90 degrees.
  // A point (eps = 0) is no ellipse either.
  if (!(eps > 0.0) || !(cos_beta > 0.0) || !(d > 0.0)) return std::nullopt;
  const double cos_gamma = std::sqrt((1.0 - eps) * (1.0 + eps));
  const Eigen::Vector2d radial =
      sin_beta > 0.0 ? Eigen::Vector2d(a.x() / sin_beta, a.y() / sin_beta) : Eigen::Vector2d(1, 0);
  const Eigen::Vector2d tangential(-radial.y(), radial.x());
  const Eigen::Vector2d center = (sin_beta * cos_beta / d) * radial;
  const double major = eps * cos_gamma / d;
  const double minor = eps / std::sqrt(d);

  // To pixels: p = diag(fx, fy) m + (cx, cy). With fx = fy the axes scale;
  // otherwise the ellipse's axes are the singular vectors of diag(fx, fy) M,
  // M = [major * radial, minor * tangential].
  Ellipse e;
  e.center_px = Eigen::Vector2d(camera.fx() * center.x() + camera.cx(),
                                camera.fy() * center.y() + camera.cy());
  Eigen::Vector2d major_dir = radial;
  if (camera.fx() == camera.fy()) {
    e.semi_major_px = camera.fx() * major;
    // major / minor = cos(gamma) / sqrt(d) >= 1: equal on the optical axis,
    // where round-off could order them either way.
    e.semi_minor_px = std::min(camera.fx() * minor, e.semi_major_px);
  } else {
    Eigen::Matrix2d m;
    m.col(0) = major * radial;
    m.col(1) = minor * tangential;
    m.row(0) *= camera.fx();
    m.row(1) *= camera.fy();
    const Eigen::JacobiSVD<Eigen::Matrix2d> svd(m, Eigen::ComputeFullU);
    e.semi_major_px = svd.singularValues()(0);
    e.semi_minor_px = svd.singularValues()(1);
    major_dir = svd.matrixU().col(0);
  }
  double angle = std::atan2(major_dir.y(), major_dir.x()) * 180.0 / M_PI;
  if (angle < 0.0) angle += 180.0;
  if (angle >= 180.0) angle -= 180.0;
  e.angle_deg = angle;
  return e;
}

double EllipseAlgebraicDistance(const Ellipse& ellipse, const Eigen::Vector2d& pixel) {
  const double t = ellipse.angle_deg * M_PI / 180.0;
  const Eigen::Vector2d d = pixel - ellipse.center_px;
  const double u = d.x() * std::cos(t) + d.y() * std::sin(t);
  const double v = -d.x() * std::sin(t) + d.y() * std::cos(t);
  return u * u / (ellipse.semi_major_px * ellipse.semi_major_px) +
         v * v / (ellipse.semi_minor_px * ellipse.semi_minor_px) - 1.0;
}

}  // namespace mb
