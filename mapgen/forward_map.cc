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
      value_(kTableIntervals + 1),
      slope_(kTableIntervals + 1) {
  for (int i = 0; i <= kTableIntervals; ++i) {
    const double alpha = i == kTableIntervals ? M_PI : alpha0_ + i * step_;
    double theta;
    // At the rim node round-off could put alpha a hair inside the blind cone.
    if (!IncidenceFromReflectionAngle(std::max(alpha, alpha0_), eps_, &theta)) theta = M_PI_2;
    const double sin_beta = eps_ * std::sin(theta);
    const double cos_beta = std::sqrt((1.0 - sin_beta) * (1.0 + sin_beta));
    const double g_slope = 2.0 - eps_ * std::cos(theta) / cos_beta;
    value_[i] = sin_beta;
    slope_[i] = -eps_ * std::cos(theta) / g_slope * step_;
  }
}

double ForwardMapTable::SinViewAngle(double alpha_rad) const {
  const double u = std::clamp((alpha_rad - alpha0_) * inv_step_, 0.0, double(kTableIntervals));
  const int i = std::min(static_cast<int>(u), kTableIntervals - 1);
  const double t = u - i;
  const double s = 1.0 - t;
  // Cubic Hermite basis.
  const double h00 = (1.0 + 2.0 * t) * s * s;
  const double h10 = t * s * s;
  const double h01 = t * t * (3.0 - 2.0 * t);
  const double h11 = -t * t * s;
  return h00 * value_[i] + h10 * slope_[i] + h01 * value_[i + 1] + h11 * slope_[i + 1];
}

bool ForwardMapTable::PhotoPixel(const Eigen::Vector3d& dir_in_cam, Eigen::Vector2d* px,
                                 double* alpha_rad) const {
  const double c = dir_in_cam.dot(axis_);
  const Eigen::Vector3d w = dir_in_cam - c * axis_;
  const double sin_alpha = w.norm();
  const double alpha = std::atan2(sin_alpha, c);
  *alpha_rad = alpha;
  if (alpha < alpha0_) return false;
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
