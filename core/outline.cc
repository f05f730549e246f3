#include "core/outline.h"

#include <cmath>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

namespace mb {

double Ellipse::EquivalentRadius() const { return std::sqrt(semi_major_px * semi_minor_px); }

std::optional<Ellipse> OutlineEllipse(const Camera& camera, const MirrorBall& ball) {
  const Eigen::Vector3d& a = ball.axis_in_cam();
  const double eps = ball.eps();
  const Eigen::Matrix3d quadric =
      a * a.transpose() - (1.0 - eps * eps) * Eigen::Matrix3d::Identity();
  Eigen::Matrix3d k_inv = Eigen::Matrix3d::Identity();
  k_inv(0, 0) = 1.0 / camera.fx();
  k_inv(1, 1) = 1.0 / camera.fy();
  k_inv(0, 2) = -camera.cx() / camera.fx();
  k_inv(1, 2) = -camera.cy() / camera.fy();
  const Eigen::Matrix3d conic = k_inv.transpose() * quadric * k_inv;
  const Eigen::Matrix2d m = conic.topLeftCorner<2, 2>();
  const Eigen::Vector2d b = conic.topRightCorner<2, 1>();
  // Bounded ellipse iff the 2x2 part is definite (here: negative definite,
  // because the quadric is negative away from the cone).
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(m);
  const Eigen::Vector2d lambda = eig.eigenvalues();  // ascending
  if (!(lambda(1) < 0.0)) return std::nullopt;
  Ellipse e;
  e.center_px = -m.inverse() * b;
  const double value_at_center = conic(2, 2) + b.dot(e.center_px);
  if (!(value_at_center > 0.0)) return std::nullopt;
  // (p - c)^T M (p - c) = -value_at_center; M negative definite.
  const double axis0 = std::sqrt(value_at_center / -lambda(0));
  const double axis1 = std::sqrt(value_at_center / -lambda(1));
  // |lambda(1)| <= |lambda(0)|, so the eigenvector of lambda(1) is the major axis.
  e.semi_major_px = axis1;
  e.semi_minor_px = axis0;
  const Eigen::Vector2d major = eig.eigenvectors().col(1);
  double angle = std::atan2(major.y(), major.x()) * 180.0 / M_PI;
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
