#include "mapgen/forward_map.h"

#include <algorithm>
#include <cmath>

#include "core/check.h"

namespace mb {

ForwardMapTable::ForwardMapTable(const Camera& camera, const MirrorBall& ball)
    : camera_(camera),
      axis_(ball.axis_in_cam()),
      eps_(ball.eps()),
      alpha0_(ball.angular_radius_rad()),
      step_((M_PI - alpha0_) / kTableIntervals),
      inv_step_(1.0 / step_),
      distortion_(camera.has_distortion()),
      poly_(4 * kTableIntervals) {
  std::vector<double> value(kTableIntervals + 1), slope(kTableIntervals + 1);
  for (int i = 0; i <= kTableIntervals; ++i) {
    const double alpha = i == kTableIntervals ? M_PI : alpha0_ + i * step_;
    double theta;
    // At the rim node round-off could put alpha a hair inside the blind cone.
    if (!IncidenceFromReflectionAngle(std::max(alpha, alpha0_), eps_, &theta)) theta = M_PI_2;
    const double sin_beta = eps_ * std::sin(theta);
    const double cos_beta = std::sqrt((1.0 - sin_beta) * (1.0 + sin_beta));
    const double g_slope = 2.0 - eps_ * std::cos(theta) / cos_beta;
    value[i] = sin_beta;
    slope[i] = -eps_ * std::cos(theta) / g_slope * step_;
  }
  // The cubic Hermite segment through (value, slope) at both ends, as a
  // polynomial in t in [0, 1] (Horner's form: three multiply-adds).
  for (int i = 0; i < kTableIntervals; ++i) {
    const double v0 = value[i], v1 = value[i + 1], m0 = slope[i], m1 = slope[i + 1];
    poly_[4 * i + 0] = v0;
    poly_[4 * i + 1] = m0;
    poly_[4 * i + 2] = 3.0 * (v1 - v0) - 2.0 * m0 - m1;
    poly_[4 * i + 3] = 2.0 * (v0 - v1) + m0 + m1;
  }
}

double ForwardMapTable::SinViewAngle(double alpha_rad) const {
  const double u = std::clamp((alpha_rad - alpha0_) * inv_step_, 0.0, double(kTableIntervals));
  const int i = std::min(static_cast<int>(u), kTableIntervals - 1);
  const double t = u - i;
  const double* c = &poly_[4 * i];
  return c[0] + t * (c[1] + t * (c[2] + t * c[3]));
}

bool ForwardMapTable::PhotoPixel(const Eigen::Vector3d& dir_in_cam, Eigen::Vector2d* px,
                                 double* alpha_rad) const {
  const double c = dir_in_cam.dot(axis_);
  const Eigen::Vector3d w = dir_in_cam - c * axis_;
  const double sin_alpha = w.norm();
  const double alpha = std::atan2(sin_alpha, c);
  *alpha_rad = alpha;
  // Within round-off of the rim the direction is the rim (as in the exact map).
  if (alpha < alpha0_ - MirrorBall::kRimRoundOffRad) return false;
  const double sin_beta = SinViewAngle(alpha);
  const double cos_beta = std::sqrt((1.0 - sin_beta) * (1.0 + sin_beta));
  Eigen::Vector3d ray = cos_beta * axis_;
  if (sin_alpha > 0.0) ray += (sin_beta / sin_alpha) * w;
  if (distortion_) return camera_.PixelFromRay(ray, px);
  if (!(ray.z() > 0.0)) return false;
  const double inv_z = 1.0 / ray.z();
  *px = Eigen::Vector2d(camera_.fx() * ray.x() * inv_z + camera_.cx(),
                        camera_.fy() * ray.y() * inv_z + camera_.cy());
  return true;
}

}  // namespace mb
