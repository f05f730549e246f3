#pragma once
// The cost functors of the outline-cone fits (calibrate/camera_fit.h), for
// use inside calibrate/ and its tests only: the residual of one edge point
// against its ball's cone, with the intrinsics fixed (a precomputed ray) or as
// parameters (the pixel undistorted inside the functor). See camera_fit.h for
// the formulation.

#include <array>
#include <cmath>

#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <Eigen/Core>
#include <Eigen/LU>

#include "core/camera.h"

namespace mb::internal {

// Newton undistortion stops when the distortion of the estimate reproduces
// the distorted point to this, relative to max(1, |x_d|) (normalised units:
// 1e-10 px at f = 1e4 px).
inline constexpr double kUndistortTol = 1e-14;
inline constexpr int kUndistortMaxIter = 30;

inline double Scalar(double v) { return v; }
template <typename T, int N>
double Scalar(const ceres::Jet<T, N>& v) {
  return v.a;
}

// Jacobian of DistortNormalized with respect to (x, y), row-major.
template <typename T>
void DistortionJacobianT(const T* d, const T& x, const T& y, T* j) {
  const T& k1 = d[0];
  const T& k2 = d[1];
  const T& p1 = d[2];
  const T& p2 = d[3];
  const T& k3 = d[4];
  const T r2 = x * x + y * y;
  const T radial = T(1) + r2 * (k1 + r2 * (k2 + r2 * k3));
  const T dradial_dr2 = k1 + r2 * (T(2) * k2 + r2 * T(3) * k3);
  j[0] = radial + T(2) * x * x * dradial_dr2 + T(2) * p1 * y + T(6) * p2 * x;
  j[1] = T(2) * x * y * dradial_dr2 + T(2) * p1 * x + T(2) * p2 * y;
  j[2] = j[1];
  j[3] = radial + T(2) * y * y * dradial_dr2 + T(6) * p1 * y + T(2) * p2 * x;
}

inline Eigen::Matrix2d DistortionJacobian(const double* d, double x, double y) {
  double j[4];
  DistortionJacobianT(d, x, y, j);
  Eigen::Matrix2d m;
  m << j[0], j[1], j[2], j[3];
  return m;
}

// The 2 x 2 map m = d(x, y) / d(pixel) (row-major) from pixels to undistorted
// normalised coordinates at (x, y): J_distortion^-1 diag(1 / fx, 1 / fy).
template <typename T>
void NormalizedFromPixelJacobian(const T* d, const T& x, const T& y, const T& fx, const T& fy,
                                 T* m) {
  T j[4];
  DistortionJacobianT(d, x, y, j);
  const T det = j[0] * j[3] - j[1] * j[2];
  m[0] = j[3] / (det * fx);
  m[1] = -j[1] / (det * fy);
  m[2] = -j[2] / (det * fx);
  m[3] = j[0] / (det * fy);
}

// Slope of the radial distortion r (1 + k1 r^2 + k2 r^4 + k3 r^6) in r.
inline double RadialSlope(const double* d, double r2) {
  return 1.0 + r2 * (3.0 * d[0] + r2 * (5.0 * d[1] + r2 * 7.0 * d[4]));
}

// Undistorted normalised (x, y) of distorted (xd, yd), by Newton's method.
// False when it does not converge or the point lies past the fold-over
// radius (where the radial distortion stops increasing, checked at the
// point and at three smaller radii).
inline bool UndistortNormalized(const double* d, double xd, double yd, double* x, double* y) {
  double px = xd, py = yd;
  const double tol = kUndistortTol * std::max(1.0, std::sqrt(xd * xd + yd * yd));
  for (int iter = 0; iter < kUndistortMaxIter; ++iter) {
    double ex, ey;
    DistortNormalized(d, px, py, &ex, &ey);
    ex -= xd;
    ey -= yd;
    if (ex * ex + ey * ey <= tol * tol) {
      const double r2 = px * px + py * py;
      for (double s : {1.0, 0.5625, 0.25, 0.0625}) {
        if (!(RadialSlope(d, s * r2) > 0.0)) return false;
      }
      *x = px;
      *y = py;
      return true;
    }
    const Eigen::Matrix2d j = DistortionJacobian(d, px, py);
    const double det = j.determinant();
    if (!(std::abs(det) > 1e-12)) return false;
    Eigen::Vector2d step = j.inverse() * Eigen::Vector2d(ex, ey);
    const double max_step = 0.25 * std::max(1.0, std::sqrt(px * px + py * py));
    if (step.norm() > max_step) step *= max_step / step.norm();
    px -= step.x();
    py -= step.y();
  }
  return false;
}

// The residual of one edge point: the angle alpha between its ray
// u = (x, y, 1) and the unit axis a, minus the cone's half-angle gamma, over
// |grad_pixel alpha|: the first-order pixel distance from the edge point to
// the image of the cone. m = d(x, y) / d(pixel) (row-major, see
// NormalizedFromPixelJacobian). With u = (x, y, 1), |u| sin(alpha) = |u x a|,
// |u| cos(alpha) = u.a and
//   grad_(x,y) alpha = -((a |u|^2 - (u.a) u)_(x,y)) / (|u|^2 |u x a|),
// free of cancellation at small eps (a telephoto far away).
template <typename T>
T PixelDistanceToCone(const T& x, const T& y, const T* m, const T* axis, const T& gamma) {
  const T u[3] = {x, y, T(1)};
  T cross[3];
  ceres::CrossProduct(u, axis, cross);
  const T sin_part =
      ceres::sqrt(cross[0] * cross[0] + cross[1] * cross[1] + cross[2] * cross[2] + T(1e-300));
  const T dot = ceres::DotProduct(u, axis);
  const T alpha = ceres::atan2(sin_part, dot);
  const T norm2 = x * x + y * y + T(1);
  const T gx = -(axis[0] * norm2 - dot * x) / (norm2 * sin_part);
  const T gy = -(axis[1] * norm2 - dot * y) / (norm2 * sin_part);
  const T grad_px = gx * m[0] + gy * m[2];
  const T grad_py = gx * m[1] + gy * m[3];
  return (alpha - gamma) / ceres::sqrt(grad_px * grad_px + grad_py * grad_py);
}

// Intrinsics fixed: the ray (x, y, 1) and the map m are precomputed.
struct RayConeResidual {
  RayConeResidual(const Eigen::Vector2d& normalized, const std::array<double, 4>& m)
      : xy_(normalized), m_(m) {}

  template <typename T>
  bool operator()(const T* const axis, const T* const gamma, T* residual) const {
    const T m[4] = {T(m_[0]), T(m_[1]), T(m_[2]), T(m_[3])};
    residual[0] = PixelDistanceToCone(T(xy_.x()), T(xy_.y()), m, axis, gamma[0]);
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector2d& normalized,
                                     const std::array<double, 4>& m) {
    return new ceres::AutoDiffCostFunction<RayConeResidual, 1, 3, 1>(
        new RayConeResidual(normalized, m));
  }

 private:
  const Eigen::Vector2d xy_;
  const std::array<double, 4> m_;
};

// Undistorted normalised coordinates (x, y) of a pixel (a constant or a
// parameter) under intrinsics that are parameters: Newton's method in double,
// then one Newton step in T from the converged point x0, whose value stays
// x0 and whose derivative is the implicit function theorem's (see
// camera_fit.h). At the constant x0 the distortion is linear in k1, k2.
template <typename T>
bool UndistortPixel(const T* focal, const T* principal, const T* k1, const T* k2, double aspect,
                    const std::array<double, 3>& p1_p2_k3, const T& px, const T& py, T* x, T* y) {
  const T fx = focal[0];
  const T fy = focal[0] * T(aspect);
  const T xd = (px - principal[0]) / fx;
  const T yd = (py - principal[1]) / fy;
  const double p1 = p1_p2_k3[0], p2 = p1_p2_k3[1], k3 = p1_p2_k3[2];
  const double d0[5] = {Scalar(k1[0]), Scalar(k2[0]), p1, p2, k3};
  double x0, y0;
  if (!UndistortNormalized(d0, Scalar(xd), Scalar(yd), &x0, &y0)) return false;
  const double r2 = x0 * x0 + y0 * y0, r4 = r2 * r2;
  const double radial0 = 1.0 + k3 * r4 * r2;
  const double dx0 = x0 * radial0 + 2.0 * p1 * x0 * y0 + p2 * (r2 + 2.0 * x0 * x0);
  const double dy0 = y0 * radial0 + p1 * (r2 + 2.0 * y0 * y0) + 2.0 * p2 * x0 * y0;
  const T ex = dx0 + k1[0] * (x0 * r2) + k2[0] * (x0 * r4) - xd;
  const T ey = dy0 + k1[0] * (y0 * r2) + k2[0] * (y0 * r4) - yd;
  const Eigen::Matrix2d jinv = DistortionJacobian(d0, x0, y0).inverse();
  *x = x0 - (jinv(0, 0) * ex + jinv(0, 1) * ey);
  *y = y0 - (jinv(1, 0) * ex + jinv(1, 1) * ey);
  return true;
}

// Intrinsics as parameters: the edge pixel is undistorted inside the functor,
// and the ball's axis is parametrised by its image: the pixel where the ray
// along the axis lands (with distortion). Changing the intrinsics then leaves
// each ball where the data put it in the image, instead of rotating all the
// axes along with the focal length, which straightens the long focal length /
// distortion valley (the fit of f and k1 from a focal-only start took 101
// iterations with the axes on the unit sphere).
struct PixelConeResidual {
  PixelConeResidual(const Eigen::Vector2d& pixel, double aspect,
                    const std::array<double, 3>& p1_p2_k3)
      : pixel_(pixel), aspect_(aspect), fixed_(p1_p2_k3) {}

  template <typename T>
  bool operator()(const T* const focal, const T* const principal, const T* const k1,
                  const T* const k2, const T* const axis_px, const T* const gamma,
                  T* residual) const {
    T x, y, ax, ay;
    if (!UndistortPixel(focal, principal, k1, k2, aspect_, fixed_, T(pixel_.x()), T(pixel_.y()), &x,
                        &y) ||
        !UndistortPixel(focal, principal, k1, k2, aspect_, fixed_, axis_px[0], axis_px[1], &ax,
                        &ay)) {
      return false;
    }
    const T norm = ceres::sqrt(ax * ax + ay * ay + T(1));
    const T axis[3] = {ax / norm, ay / norm, T(1) / norm};
    const T d[5] = {k1[0], k2[0], T(fixed_[0]), T(fixed_[1]), T(fixed_[2])};
    T m[4];
    NormalizedFromPixelJacobian(d, x, y, focal[0], focal[0] * T(aspect_), m);
    residual[0] = PixelDistanceToCone(x, y, m, axis, gamma[0]);
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector2d& pixel, double aspect,
                                     const std::array<double, 3>& fixed) {
    return new ceres::AutoDiffCostFunction<PixelConeResidual, 1, 1, 2, 1, 1, 2, 1>(
        new PixelConeResidual(pixel, aspect, fixed));
  }

 private:
  const Eigen::Vector2d pixel_;
  const double aspect_;
  const std::array<double, 3> fixed_;
};

}  // namespace mb::internal
