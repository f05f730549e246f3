#pragma once
// Pinhole camera with OpenCV's distortion model.
//
// Conventions (docs/conventions.md):
// - Photo pixels: x right, y down, the centre of pixel (0,0) at (0,0), exactly
//   OpenCV's convention, so K and distortion coefficients from
//   cv::calibrateCamera apply unchanged.
// - Camera frame: x right, y down, z forward.
// - Distortion (OpenCV's 5-coefficient model, k1, k2, p1, p2, k3), applied to
//   the normalised coordinates (x, y) = (X/Z, Y/Z) of a ray:
//     r2 = x^2 + y^2,  radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
//     xd = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
//     yd = y radial + p1 (r2 + 2 y^2) + 2 p2 x y
//     u  = fx xd + cx,  v = fy yd + cy
//
// Distortion polynomials fold over beyond some radius (for k1 < 0 the image of
// a wide ray comes back inwards; tangential terms make some directions fold
// sooner). The model is only used inside the largest disc on which the map is
// locally invertible (`max_normalized_radius()`); rays beyond it are reported
// as not imaged instead of being sent to a wrong pixel, and pixels whose only
// preimage lies beyond it have no ray.
//
// Undistortion (pixel -> ray) is Newton's method on the 2x2 distortion map,
// started at the inverse of the radial part and stopped when the distortion
// of the estimate reproduces the pixel to kUndistortTolerance in normalised
// units (1e-13, i.e. below 1e-9 px for focal lengths under 1e4 px).

#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace mb {

// Parameter block order used by the templated functions (and by Ceres later):
// fx, fy, cx, cy, k1, k2, p1, p2, k3.
inline constexpr int kCameraNumParams = 9;

// Distorts normalised coordinates. Usable with Ceres jets.
template <typename T>
void DistortNormalized(const T* dist, const T& x, const T& y, T* xd, T* yd) {
  const T& k1 = dist[0];
  const T& k2 = dist[1];
  const T& p1 = dist[2];
  const T& p2 = dist[3];
  const T& k3 = dist[4];
  const T r2 = x * x + y * y;
  const T radial = T(1) + r2 * (k1 + r2 * (k2 + r2 * k3));
  *xd = x * radial + T(2) * p1 * x * y + p2 * (r2 + T(2) * x * x);
  *yd = y * radial + p1 * (r2 + T(2) * y * y) + T(2) * p2 * x * y;
}

// Projects a ray in the camera frame to a pixel. Returns false for rays that
// do not point forward (z <= 0). It does not check the fold-over radius (that
// needs a precomputed bound; see Camera::PixelFromRay). Usable with Ceres jets.
template <typename T>
bool PixelFromRayT(const T* params, const T* ray_in_cam, T* pixel) {
  if (!(ray_in_cam[2] > T(0))) return false;
  const T x = ray_in_cam[0] / ray_in_cam[2];
  const T y = ray_in_cam[1] / ray_in_cam[2];
  T xd, yd;
  DistortNormalized(params + 4, x, y, &xd, &yd);
  pixel[0] = params[0] * xd + params[2];
  pixel[1] = params[1] * yd + params[3];
  return true;
}

class Camera {
 public:
  static constexpr double kUndistortTolerance = 1e-13;
  static constexpr int kUndistortMaxIterations = 50;

  Camera() = default;
  // Validates the intrinsics (CHECKs: callers validate user input with
  // ValidationError() first).
  Camera(int width_px, int height_px, double fx_px, double fy_px, double cx_px, double cy_px,
         const std::array<double, 5>& distortion = {0, 0, 0, 0, 0});
  // A distortion-free camera with the principal point at the image centre and
  // the given horizontal field of view.
  static Camera FromHorizontalFov(int width_px, int height_px, double hfov_deg);

  // Empty if the values describe a usable camera, otherwise what is wrong.
  static std::string ValidationError(int width_px, int height_px, double fx_px, double fy_px,
                                     double cx_px, double cy_px,
                                     const std::array<double, 5>& distortion);

  int width() const { return width_; }
  int height() const { return height_; }
  double fx() const { return params_[0]; }
  double fy() const { return params_[1]; }
  double cx() const { return params_[2]; }
  double cy() const { return params_[3]; }
  std::array<double, 5> distortion() const {
    return {params_[4], params_[5], params_[6], params_[7], params_[8]};
  }
  const std::array<double, kCameraNumParams>& params() const { return params_; }
  bool has_distortion() const;
  // Largest normalised radius sqrt(x^2 + y^2) inside which the distortion map
  // is locally invertible (its Jacobian determinant positive; without
  // tangential terms: the radial part increasing). Infinity without
  // distortion.
  double max_normalized_radius() const { return max_normalized_radius_; }

  // Pixel of a ray (any length) in the camera frame. False if the ray is not
  // in front of the camera or lies beyond the fold-over radius. The pixel may
  // be outside the image; see Contains().
  bool PixelFromRay(const Eigen::Vector3d& ray_in_cam, Eigen::Vector2d* pixel) const;
  // Unit ray through a pixel. False if the pixel lies beyond the image of the
  // fold-over radius (undistortion has no unique answer there).
  bool RayFromPixel(const Eigen::Vector2d& pixel, Eigen::Vector3d* ray_in_cam) const;
  // Normalised undistorted coordinates (x, y) for distorted normalised ones.
  bool Undistort(const Eigen::Vector2d& distorted, Eigen::Vector2d* undistorted) const;

  // True if the pixel position lies inside the image, between the centres of
  // the first and last pixels extended by half a pixel on each side.
  bool Contains(const Eigen::Vector2d& pixel) const {
    return pixel.x() >= -0.5 && pixel.y() >= -0.5 && pixel.x() < width_ - 0.5 &&
           pixel.y() < height_ - 0.5;
  }

 private:
  int width_ = 0;
  int height_ = 0;
  std::array<double, kCameraNumParams> params_{};
  double max_normalized_radius_ = std::numeric_limits<double>::infinity();
};

// Whether a camera's intrinsics are plausible (docs/robustness.md, plausible
// intrinsics). `error` (empty if none) for the impossible, `warnings` for the
// unusual:
// - the horizontal and vertical fields of view (from fx, fy and the image
//   size): impossible below kMinFovDeg (more than 1000 image widths of focal
//   length; a typo) or above kMaxFovDeg (a pinhole cannot reach 180 deg, and
//   the 5-coefficient model does not describe a fisheye); unusual below 1 deg
//   or above 120 deg;
// - fx / fy: impossible outside [1 / kMaxAspect, kMaxAspect] (square pixels
//   give 1, a 2x anamorphic squeeze 2), unusual beyond 5 % from 1;
// - the distortion must stay invertible (the model monotonic) over the whole
//   frame: every pixel of its border must have a ray.
struct CameraPlausibility {
  static constexpr double kMinFovDeg = 0.05;
  static constexpr double kMaxFovDeg = 170.0;
  static constexpr double kUnusualMinFovDeg = 1.0;
  static constexpr double kUnusualMaxFovDeg = 120.0;
  static constexpr double kMaxAspect = 2.0;
  static constexpr double kUnusualAspect = 1.05;

  std::string error;
  std::vector<std::string> warnings;
};
CameraPlausibility CheckPlausibility(const Camera& camera);

// The part of the camera's frame a photo shows, when it was cropped after
// it was taken (Lightroom and Camera Raw record this as crs:CropLeft, ...):
// fractions of the frame's width (left, right) and height (top, bottom),
// and the crop's rotation. The lens's focal length and principal point
// belong to the whole frame, so the intrinsics of a crop follow from it.
struct FrameCrop {
  double left = 0.0;
  double top = 0.0;
  double right = 1.0;
  double bottom = 1.0;
  double angle_deg = 0.0;

  bool IsValid() const {
    return left >= 0.0 && left < right && right <= 1.0 && top >= 0.0 && top < bottom &&
           bottom <= 1.0 && std::isfinite(angle_deg);
  }
  bool IsWholeFrame() const { return left == 0.0 && top == 0.0 && right == 1.0 && bottom == 1.0; }
};

}  // namespace mb
