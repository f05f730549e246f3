#pragma once
// The forward map (direction -> photo pixel) of one ball, fast: what the
// resampler (mapgen/unwrap.h) evaluates several times per output pixel.
//
// The exact forward map (core/mirror_ball.h, MirrorBall::ViewDirection) solves
// 2 theta - asin(eps sin theta) = pi - alpha by Newton's method for every
// direction. Everything about it that is not a rotation is one 1-D relation
// of the ball, which depends only on eps: the view angle beta of the ray that
// sees a direction at angle alpha from the axis. Here sin(beta) is tabulated
// as a function of alpha on [asin(eps), pi] and interpolated by cubic Hermite
// splines with exact derivatives:
//     sin(beta) = eps sin(theta(alpha)),
//     d sin(beta) / d alpha = -eps cos(theta) / g'(theta),
//     g'(theta) = 2 - eps cos(theta) / cos(beta)   (in [2 - eps, 2]),
// which is smooth on the whole range, rim and centre included, for every eps
// in [0, MirrorBall::kMaxEps] (theta(alpha) has slope in [1/2, 1/(2 - eps)]).
// sin(beta) and not beta, theta or a ratio of sines is tabulated because it
// stays smooth in alpha as eps -> 0 (the ratio tan(beta) / sin(alpha) varies
// on the scale eps next to the rim).
//
// Per direction d (camera frame, unit): c = d.a, w = d - c a (|w| = sin alpha),
// alpha = atan2(|w|, c), s = sin(beta) from the table, and the view ray
//     ray = cos(beta) a + (s / |w|) w       (ray = a at the centre, w = 0),
// then the camera's projection (with its distortion). The Hermite error on
// sin(beta) is below 1e-12 for every eps at kTableIntervals (checked against
// the Newton solve in forward_map_test.cc, which also bounds the photo
// position error by kMaxErrorPx for balls of up to 5000 px radius).

#include <vector>

#include <Eigen/Core>

#include "core/camera.h"
#include "core/mirror_ball.h"

namespace mb {

class ForwardMapTable {
 public:
  static constexpr int kTableIntervals = 2048;
  // Photo position error against the exact forward map, px, for balls of up
  // to 5000 px image radius (tested).
  static constexpr double kMaxErrorPx = 1e-6;

  ForwardMapTable(const Camera& camera, const MirrorBall& ball);

  // The photo position of a direction in the camera frame (unit length: the
  // caller's directions come from map projections). Returns false in the blind
  // cone (alpha < asin(eps)) and where the camera cannot image the ray (behind
  // it, beyond the distortion's fold-over); *px may then be anything. *alpha_rad
  // receives the direction's angle from the ball's axis in every case.
  bool PhotoPixel(const Eigen::Vector3d& dir_in_cam, Eigen::Vector2d* px, double* alpha_rad) const;

  // The interpolated sin(beta) at alpha (radians, clamped to the table's range).
  double SinViewAngle(double alpha_rad) const;

 private:
  const Camera& camera_;
  Eigen::Vector3d axis_;
  double eps_;
  double alpha0_;  // asin(eps): the rim
  double step_;    // table spacing in alpha
  double inv_step_;
  bool distortion_;
  // Per interval: the cubic in t = (alpha - node) / step, lowest power first.
  std::vector<double> poly_;
};

}  // namespace mb
