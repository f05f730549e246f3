#include "core/camera.h"

#include <algorithm>
#include <sstream>

#include <Eigen/Geometry>
#include <Eigen/LU>

#include "core/check.h"

namespace mb {
namespace {

// Jacobian of the distortion map (x, y) -> (xd, yd) at (x, y); d = k1, k2,
// p1, p2, k3.
Eigen::Matrix2d DistortionJacobian(const double* d, double x, double y) {
  const double k1 = d[0], k2 = d[1], p1 = d[2], p2 = d[3], k3 = d[4];
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  const double dradial_dr2 = k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3);
  Eigen::Matrix2d jac;
  jac(0, 0) = radial + 2.0 * x * x * dradial_dr2 + 2.0 * p1 * y + 6.0 * p2 * x;
  jac(0, 1) = 2.0 * x * y * dradial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y;
  jac(1, 0) = jac(0, 1);
  jac(1, 1) = radial + 2.0 * y * y * dradial_dr2 + 6.0 * p1 * y + 2.0 * p2 * x;
  return jac;
}

// The radius of the largest disc (in normalised coordinates) on which the
// distortion map is locally invertible (its Jacobian determinant positive),
// or infinity. Without tangential terms the determinant is
// radial * d(r radial)/dr, so this is where the radial part stops increasing;
// tangential terms (p1, p2) make some directions fold over sooner (the image
// of two rays then coincides and undistortion has two answers, found by
// fuzz/fuzz_targets.cc). Scanned along rays up to r = 20 (87 degrees
// off-axis), then bisected.
double FoldOverRadius(const double* d) {
  if (std::all_of(d, d + 5, [](double v) { return v == 0.0; })) {
    return std::numeric_limits<double>::infinity();
  }
  constexpr double kMaxRadius = 20.0;
  const bool radial_only = d[2] == 0.0 && d[3] == 0.0;
  const int steps = radial_only ? 20000 : 2000;
  // The first radius along direction phi where the determinant is not
  // positive, if below `limit`; otherwise `limit`.
  auto fold_along = [&](double phi, double limit) {
    const double c = std::cos(phi), s = std::sin(phi);
    auto folds = [&](double r) { return !(DistortionJacobian(d, r * c, r * s).determinant() > 0); };
    double prev = 0.0;
    for (int i = 1; i <= steps; ++i) {
      const double r = std::min(limit, kMaxRadius * i / steps);
      if (!folds(r)) {
        if (r >= limit) return limit;
        prev = r;
        continue;
      }
      double lo = prev, hi = r;
      for (int b = 0; b < 100 && hi - lo > 1e-16 * hi; ++b) {
        const double mid = 0.5 * (lo + hi);
        (folds(mid) ? hi : lo) = mid;
      }
      return lo;
    }
    return limit;
  };
  const double infinity = std::numeric_limits<double>::infinity();
  if (radial_only) return fold_along(0.0, infinity);
  // 72 directions, then a golden-section search for the minimum between the
  // neighbours of the best one (the grid alone missed it by 0.1 %).
  constexpr int kDirections = 72;
  constexpr double kStep = 2.0 * M_PI / kDirections;
  double fold = infinity, best_phi = 0.0;
  for (int k = 0; k < kDirections; ++k) {
    const double r = fold_along(k * kStep, fold);
    if (r < fold) fold = r, best_phi = k * kStep;
  }
  if (!std::isfinite(fold)) return fold;
  const double golden = 0.5 * (std::sqrt(5.0) - 1.0);
  double lo = best_phi - kStep, hi = best_phi + kStep;
  double x1 = hi - golden * (hi - lo), x2 = lo + golden * (hi - lo);
  double f1 = fold_along(x1, infinity), f2 = fold_along(x2, infinity);
  for (int i = 0; i < 60; ++i) {
    if (f1 < f2) {
      hi = x2, x2 = x1, f2 = f1;
      x1 = hi - golden * (hi - lo), f1 = fold_along(x1, infinity);
    } else {
      lo = x1, x1 = x2, f1 = f2;
      x2 = lo + golden * (hi - lo), f2 = fold_along(x2, infinity);
    }
    fold = std::min({fold, f1, f2});
  }
  return fold;
}

}  // namespace

std::string Camera::ValidationError(int width_px, int height_px, double fx_px, double fy_px,
                                    double cx_px, double cy_px,
                                    const std::array<double, 5>& distortion) {
  std::ostringstream os;
  if (width_px <= 0 || height_px <= 0) {
    os << "image size must be positive (got " << width_px << " x " << height_px << ")";
  } else if (!std::isfinite(fx_px) || !std::isfinite(fy_px) || fx_px <= 0 || fy_px <= 0) {
    os << "focal lengths must be positive and finite (got fx = " << fx_px << ", fy = " << fy_px
       << " px)";
  } else if (!std::isfinite(cx_px) || !std::isfinite(cy_px)) {
    os << "principal point must be finite";
  } else if (std::any_of(distortion.begin(), distortion.end(),
                         [](double d) { return !std::isfinite(d); })) {
    os << "distortion coefficients must be finite";
  }
  return os.str();
}

Camera::Camera(int width_px, int height_px, double fx_px, double fy_px, double cx_px, double cy_px,
               const std::array<double, 5>& distortion)
    : width_(width_px), height_(height_px) {
  const std::string error =
      ValidationError(width_px, height_px, fx_px, fy_px, cx_px, cy_px, distortion);
  if (!error.empty()) internal::CheckFailed(__FILE__, __LINE__, "invalid camera: " + error);
  params_ = {fx_px,         fy_px,         cx_px,         cy_px,        distortion[0],
             distortion[1], distortion[2], distortion[3], distortion[4]};
  max_normalized_radius_ = FoldOverRadius(params_.data() + 4);
}

Camera Camera::FromHorizontalFov(int width_px, int height_px, double hfov_deg) {
  MB_CHECK_GT(hfov_deg, 0.0);
  MB_CHECK_LT(hfov_deg, 180.0);
  const double f = 0.5 * width_px / std::tan(0.5 * hfov_deg * M_PI / 180.0);
  return Camera(width_px, height_px, f, f, 0.5 * (width_px - 1), 0.5 * (height_px - 1));
}

bool Camera::has_distortion() const {
  return std::any_of(params_.begin() + 4, params_.end(), [](double d) { return d != 0.0; });
}

bool Camera::PixelFromRay(const Eigen::Vector3d& ray_in_cam, Eigen::Vector2d* pixel) const {
  if (!(ray_in_cam.z() > 0.0)) return false;
  const double x = ray_in_cam.x() / ray_in_cam.z();
  const double y = ray_in_cam.y() / ray_in_cam.z();
  if (std::hypot(x, y) > max_normalized_radius_) return false;
  return PixelFromRayT(params_.data(), ray_in_cam.data(), pixel->data());
}

bool Camera::Undistort(const Eigen::Vector2d& distorted, Eigen::Vector2d* undistorted) const {
  if (!has_distortion()) {
    *undistorted = distorted;
    return true;
  }
  const double* d = params_.data() + 4;
  const double k1 = d[0], k2 = d[1], k3 = d[4];
  // Start from the inverse of the radial part alone, by bisection (it is
  // increasing on [0, fold-over radius] when the tangential terms are zero,
  // and they are small). Newton from the distorted point itself starts beyond
  // the fold-over under strong pincushion distortion (radius 5.1 for 1.7) and
  // wanders off (found by fuzz/fuzz_targets.cc).
  Eigen::Vector2d p = distorted;
  const double rd = distorted.norm();
  if (rd > 0.0) {
    auto radial_image = [&](double r) {
      const double r2 = r * r;
      return r * (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)));
    };
    double lo = 0.0, hi = std::isfinite(max_normalized_radius_) ? max_normalized_radius_ : rd;
    for (int i = 0; i < 64 && !std::isfinite(max_normalized_radius_) && radial_image(hi) < rd;
         ++i) {
      hi *= 2.0;
    }
    for (int i = 0; i < 100 && hi - lo > 1e-15 * hi; ++i) {
      const double mid = 0.5 * (lo + hi);
      (radial_image(mid) < rd ? lo : hi) = mid;
    }
    p = distorted * (0.5 * (lo + hi) / rd);
  }
  for (int iter = 0; iter < kUndistortMaxIterations; ++iter) {
    double xd, yd;
    DistortNormalized(d, p.x(), p.y(), &xd, &yd);
    const Eigen::Vector2d residual(xd - distorted.x(), yd - distorted.y());
    if (residual.norm() <= kUndistortTolerance) {
      if (p.norm() > max_normalized_radius_) return false;
      *undistorted = p;
      return true;
    }
    const Eigen::Matrix2d jac = DistortionJacobian(d, p.x(), p.y());
    const double det = jac.determinant();
    if (!(std::abs(det) > 1e-12)) return false;
    Eigen::Vector2d step = jac.inverse() * residual;
    // Damping keeps Newton inside the monotonic region on strong distortion.
    const double max_step = 0.25 * std::max(1.0, p.norm());
    if (step.norm() > max_step) step *= max_step / step.norm();
    p -= step;
  }
  return false;
}

bool Camera::RayFromPixel(const Eigen::Vector2d& pixel, Eigen::Vector3d* ray_in_cam) const {
  const Eigen::Vector2d distorted((pixel.x() - cx()) / fx(), (pixel.y() - cy()) / fy());
  Eigen::Vector2d normalized;
  if (!Undistort(distorted, &normalized)) return false;
  *ray_in_cam = Eigen::Vector3d(normalized.x(), normalized.y(), 1.0).normalized();
  return true;
}

namespace {

std::string FovText(const char* which, double fov_deg, int size_px, double f_px) {
  std::ostringstream os;
  os.precision(4);
  os << "a " << which << " field of view of " << fov_deg << " deg (" << f_px << " px for "
     << size_px << " px)";
  return os.str();
}

// The field of view (deg) between the rays of two pixels on opposite edges,
// through the principal point: with distortion, what the frame really sees
// (k1 = 1e10 squeezes it to a hundredth of a degree). NaN if a pixel has no
// ray.
double FovBetween(const Camera& camera, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  Eigen::Vector3d ra, rb;
  if (!camera.RayFromPixel(a, &ra) || !camera.RayFromPixel(b, &rb)) return NAN;
  return std::atan2(ra.cross(rb).norm(), ra.dot(rb)) * 180.0 / M_PI;
}

// The field-of-view checks of one axis: `fov_deg` seen by `size_px` pixels
// of focal length `f_px`.
void CheckFov(const char* which, double fov_deg, int size_px, double f_px,
              CameraPlausibility* out) {
  const std::string text = FovText(which, fov_deg, size_px, f_px);
  std::ostringstream os;
  if (!(fov_deg >= CameraPlausibility::kMinFovDeg)) {
    os << "focal length: " << text << " is impossible (at least " << CameraPlausibility::kMinFovDeg
       << " deg; was it given in the wrong unit?)";
  } else if (!(fov_deg <= CameraPlausibility::kMaxFovDeg)) {
    os << "focal length: " << text << " is impossible for a pinhole camera with OpenCV "
       << "distortion (at most " << CameraPlausibility::kMaxFovDeg << " deg)";
  }
  if (!os.str().empty()) {
    if (out->error.empty()) out->error = os.str();
    return;
  }
  if (fov_deg < CameraPlausibility::kUnusualMinFovDeg ||
      fov_deg > CameraPlausibility::kUnusualMaxFovDeg) {
    out->warnings.push_back("focal length: " + text + " is unusual; check the focal length");
  }
}

// The first pixel of the frame's border (16 per side and the corners) that
// has no ray, if any.
bool BorderFolds(const Camera& camera, Eigen::Vector2d* pixel) {
  constexpr int kPerSide = 16;
  const double x0 = -0.5, y0 = -0.5, x1 = camera.width() - 0.5, y1 = camera.height() - 0.5;
  Eigen::Vector3d ray;
  for (int i = 0; i <= kPerSide; ++i) {
    const double t = static_cast<double>(i) / kPerSide;
    const double x = x0 + t * (x1 - x0), y = y0 + t * (y1 - y0);
    for (const Eigen::Vector2d& p : {Eigen::Vector2d(x, y0), Eigen::Vector2d(x, y1),
                                     Eigen::Vector2d(x0, y), Eigen::Vector2d(x1, y)}) {
      if (!camera.RayFromPixel(p, &ray)) {
        *pixel = p;
        return true;
      }
    }
  }
  return false;
}

}  // namespace

CameraPlausibility CheckPlausibility(const Camera& camera) {
  CameraPlausibility out;
  const double w = camera.width(), h = camera.height();
  double hfov = 2.0 * std::atan(0.5 * w / camera.fx()) * 180.0 / M_PI;
  double vfov = 2.0 * std::atan(0.5 * h / camera.fy()) * 180.0 / M_PI;
  const double cx = std::clamp(camera.cx(), -0.5, w - 0.5);
  const double cy = std::clamp(camera.cy(), -0.5, h - 0.5);
  if (camera.has_distortion()) {
    const double hd = FovBetween(camera, {-0.5, cy}, {w - 0.5, cy});
    const double vd = FovBetween(camera, {cx, -0.5}, {cx, h - 0.5});
    if (std::isfinite(hd)) hfov = hd;  // otherwise the fold-over check below says so
    if (std::isfinite(vd)) vfov = vd;
  }
  CheckFov("horizontal", hfov, camera.width(), camera.fx(), &out);
  CheckFov("vertical", vfov, camera.height(), camera.fy(), &out);
  const double aspect = camera.fx() / camera.fy();
  std::ostringstream os;
  os.precision(4);
  os << "fx / fy = " << camera.fx() << " / " << camera.fy() << " = " << aspect;
  if (out.error.empty() && !(aspect >= 1.0 / CameraPlausibility::kMaxAspect &&
                             aspect <= CameraPlausibility::kMaxAspect)) {
    out.error = "focal lengths: " + os.str() + " is impossible (pixels at most " +
                std::to_string(static_cast<int>(CameraPlausibility::kMaxAspect)) +
                " times as wide as high, or as high as wide)";
  } else if (aspect > CameraPlausibility::kUnusualAspect ||
             aspect < 1.0 / CameraPlausibility::kUnusualAspect) {
    out.warnings.push_back("focal lengths: " + os.str() +
                           " is unusual (pixels are nearly always square: fx = fy)");
  }
  Eigen::Vector2d pixel;
  if (out.error.empty() && camera.has_distortion() && BorderFolds(camera, &pixel)) {
    std::ostringstream e;
    e << "distortion: the lens model folds over inside the frame (pixel (" << pixel.x() << ", "
      << pixel.y() << ") has no unique ray): the coefficients do not describe this "
      << camera.width() << " x " << camera.height() << " image";
    out.error = e.str();
  }
  return out;
}

}  // namespace mb
