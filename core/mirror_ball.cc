#include "core/mirror_ball.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Geometry>

#include "core/check.h"

namespace mb {

double ViewAngleFromIncidence(double theta_rad, double eps) {
  return std::asin(eps * std::sin(theta_rad));
}

double ReflectionAngleFromIncidence(double theta_rad, double eps) {
  return M_PI - 2.0 * theta_rad + ViewAngleFromIncidence(theta_rad, eps);
}

bool IncidenceFromReflectionAngle(double alpha_rad, double eps, double* theta_rad,
                                  int* iterations) {
  // g(theta) = 2 theta - asin(eps sin theta) is strictly increasing on
  // [0, pi/2] with slope in [2 - eps, 2], so Newton converges quadratically
  // from a fixed-point start; the bracket only guards against round-off.
  const double target = M_PI - alpha_rad;
  const double g_rim = M_PI - std::asin(eps);
  if (iterations) *iterations = 0;
  if (target > g_rim) {
    // Within round-off of the rim the direction is still the rim itself.
    if (target - g_rim > MirrorBall::kRimRoundOffRad) return false;
    *theta_rad = M_PI_2;
    return true;
  }
  if (target <= 0.0) {
    *theta_rad = 0.0;
    return true;
  }
  double lo = 0.0, hi = M_PI_2;
  double theta = 0.5 * (target + std::asin(eps * std::sin(0.5 * target)));
  theta = std::clamp(theta, lo, hi);
  for (int iter = 1; iter <= 60; ++iter) {
    if (iterations) *iterations = iter;
    const double es = eps * std::sin(theta);
    const double f = 2.0 * theta - std::asin(es) - target;
    if (f == 0.0) break;
    (f > 0.0 ? hi : lo) = theta;
    const double slope = 2.0 - eps * std::cos(theta) / std::sqrt((1.0 - es) * (1.0 + es));
    const double step = f / slope;
    if (std::abs(step) <= MirrorBall::kIncidenceTolerance) {
      theta = std::clamp(theta - step, 0.0, M_PI_2);
      break;
    }
    // Round-off can push a Newton step just past a bracket end (next to the
    // rim the root is within ulps of pi/2): clamp rather than bisect, which
    // would crawl towards a root sitting at the end of the bracket.
    theta = std::clamp(theta - step, lo, hi);
  }
  *theta_rad = theta;
  return true;
}

MirrorBall::MirrorBall(const Eigen::Vector3d& axis_in_cam, double eps)
    : axis_(axis_in_cam.normalized()), eps_(eps), angular_radius_(std::asin(eps)) {
  MB_CHECK_GT(axis_in_cam.norm(), 0.0);
  MB_CHECK_GE(eps, 0.0);
  MB_CHECK_LE(eps, kMaxEps);
  // Smallest rotation taking z = (0, 0, 1) to a (Rodrigues); defined for every
  // axis except -z, which no forward-looking camera can see.
  const double ax = axis_.x(), ay = axis_.y(), az = axis_.z();
  MB_CHECK_GT(az, -0.999);
  const double k = 1.0 / (1.0 + az);
  e1_ = Eigen::Vector3d(1.0 - ax * ax * k, -ax * ay * k, -ax);
  e2_ = Eigen::Vector3d(-ax * ay * k, 1.0 - ay * ay * k, -ay);
}

MirrorBall MirrorBall::FromCenter(const Eigen::Vector3d& center_in_cam, double radius) {
  const double distance = center_in_cam.norm();
  MB_CHECK_GT(radius, 0.0);
  MB_CHECK_GT(distance, radius);
  return MirrorBall(center_in_cam / distance, radius / distance);
}

Eigen::Vector3d MirrorBall::PerpendicularUnit(const Eigen::Vector3d& v, double* sin_angle) const {
  // |v x a| is accurate for small angles, where 1 - (v.a)^2 is not. And
  // a x (v x a), v's component perpendicular to a, is perpendicular to a to
  // rounding even when v is nearly parallel to a; v - (v.a) a cancels there
  // and was 1e-7 off perpendicular at 1e-9 rad (found by fuzz/fuzz_targets.cc).
  const Eigen::Vector3d v_cross_a = v.cross(axis_);
  *sin_angle = v_cross_a.norm();
  const Eigen::Vector3d perp = axis_.cross(v_cross_a);
  const double norm = perp.norm();
  if (!(norm > 0.0)) return e1_;
  return perp / norm;
}

MirrorBall::RayHit MirrorBall::ReflectRay(const Eigen::Vector3d& ray_in_cam) const {
  RayHit hit;
  const Eigen::Vector3d u = ray_in_cam.normalized();
  const double cos_beta = u.dot(axis_);
  double sin_beta;
  const Eigen::Vector3d e = PerpendicularUnit(u, &sin_beta);
  if (!(cos_beta > 0.0) || sin_beta > eps_) return hit;
  // theta = asin(sin_beta / eps) written with atan2 so that it stays accurate
  // at the rim, where sin(theta) -> 1.
  const double cos_theta_eps = std::sqrt((eps_ - sin_beta) * (eps_ + sin_beta));
  const double theta = std::atan2(sin_beta, cos_theta_eps);
  const double beta = std::atan2(sin_beta, cos_beta);
  const double alpha = M_PI - 2.0 * theta + beta;
  hit.hits_ball = true;
  hit.theta_rad = theta;
  hit.dir_in_cam = std::cos(alpha) * axis_ + std::sin(alpha) * e;
  const double sin_theta = std::sin(theta);
  hit.disc = sin_theta * Eigen::Vector2d(e.dot(e1_), e.dot(e2_));
  return hit;
}

MirrorBall::DirView MirrorBall::ViewDirection(const Eigen::Vector3d& dir_in_cam) const {
  DirView view;
  const Eigen::Vector3d d = dir_in_cam.normalized();
  double sin_alpha;
  const Eigen::Vector3d e = PerpendicularUnit(d, &sin_alpha);
  const double alpha = std::atan2(sin_alpha, d.dot(axis_));
  double theta;
  if (!IncidenceFromReflectionAngle(alpha, eps_, &theta)) return view;
  const double sin_theta = std::sin(theta);
  const double beta = std::asin(eps_ * sin_theta);
  view.visibility = Visibility::kVisible;
  view.theta_rad = theta;
  view.ray_in_cam = std::cos(beta) * axis_ + std::sin(beta) * e;
  view.disc = sin_theta * Eigen::Vector2d(e.dot(e1_), e.dot(e2_));
  return view;
}

Eigen::Vector3d MirrorBall::DirFromDisc(const Eigen::Vector2d& disc) const {
  const double rho = std::min(disc.norm(), 1.0);
  const Eigen::Vector3d e =
      rho > 0.0 ? Eigen::Vector3d((disc.x() * e1_ + disc.y() * e2_) / disc.norm()) : e1_;
  const double theta = std::asin(rho);
  const double alpha = M_PI - 2.0 * theta + std::asin(eps_ * rho);
  return std::cos(alpha) * axis_ + std::sin(alpha) * e;
}

Eigen::Vector3d MirrorBall::RayFromDisc(const Eigen::Vector2d& disc) const {
  const double rho = std::min(disc.norm(), 1.0);
  const Eigen::Vector3d e =
      rho > 0.0 ? Eigen::Vector3d((disc.x() * e1_ + disc.y() * e2_) / disc.norm()) : e1_;
  const double beta = std::asin(eps_ * rho);
  return std::cos(beta) * axis_ + std::sin(beta) * e;
}

}  // namespace mb
