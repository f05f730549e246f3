#include "validate/fit_validation.h"

#include <algorithm>
#include <limits>
#include <sstream>

#include "core/check.h"
#include "core/error.h"
#include "core/frames.h"
#include "core/math_util.h"

namespace mb {
namespace {

using namespace synth;  // NOLINT: the truth's types (Scene, BallTruth, ...)

constexpr double kMaxRimBandDeg = 45.0;
// Vertices of the polylines that outline residuals are measured against:
// 0.1 degree apart, so a chord's sagitta, (2 pi R / N)^2 / (8 R), stays below
// 2e-3 px for outlines up to 5000 px in radius.
constexpr int kOutlinePolylineVertices = 3600;
// The truth outline points (ComputeBallTruth): one per degree of azimuth.
constexpr int kTruthOutlinePoints = 360;
// Disc samples per axis for a calibration's direction error (about 3200
// samples on the disc).
constexpr int kDirectionGridSize = 64;

std::string Num(double v, int precision = 6) {
  std::ostringstream os;
  os.precision(precision);
  os << v;
  return os.str();
}

std::string Size(int w, int h) { return std::to_string(w) + " x " + std::to_string(h); }

// ---------------------------------------------------------------------------
// Outlines.

using Polyline = std::vector<std::optional<Eigen::Vector2d>>;

Polyline EllipsePolyline(const Ellipse& e) {
  const double angle = e.angle_deg * kDegToRad;
  const Eigen::Vector2d u(std::cos(angle), std::sin(angle));
  const Eigen::Vector2d v(-std::sin(angle), std::cos(angle));
  Polyline poly;
  poly.reserve(kOutlinePolylineVertices);
  for (int k = 0; k < kOutlinePolylineVertices; ++k) {
    const double t = 2.0 * M_PI * k / kOutlinePolylineVertices;
    poly.emplace_back(e.center_px + e.semi_major_px * std::cos(t) * u +
                      e.semi_minor_px * std::sin(t) * v);
  }
  return poly;
}

// The image of a ball's outline cone (rays at asin(eps) from the axis) under
// a camera, with its distortion; nullopt where the lens model cannot project.
Polyline ConePolyline(const Camera& camera, const MirrorBall& ball) {
  const double eps = ball.eps();
  const double cos_beta = std::sqrt((1.0 - eps) * (1.0 + eps));
  Polyline poly;
  poly.reserve(kOutlinePolylineVertices);
  for (int k = 0; k < kOutlinePolylineVertices; ++k) {
    const double phi = 2.0 * M_PI * k / kOutlinePolylineVertices;
    const Eigen::Vector3d ray = cos_beta * ball.axis_in_cam() +
                                eps * (std::cos(phi) * ball.e1() + std::sin(phi) * ball.e2());
    Eigen::Vector2d px;
    if (camera.PixelFromRay(ray, &px)) {
      poly.emplace_back(px);
    } else {
      poly.emplace_back(std::nullopt);
    }
  }
  return poly;
}

double SegmentDistance(const Eigen::Vector2d& p, const Eigen::Vector2d& a,
                       const Eigen::Vector2d& b) {
  const Eigen::Vector2d ab = b - a;
  const double len2 = ab.squaredNorm();
  const double t = len2 > 0.0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  return (a + t * ab - p).norm();
}

// RMS and max distance from the points to a closed polyline (segments only
// between consecutive projectable vertices). NaN without segments or points.
std::pair<double, double> OutlineResidual(const std::vector<std::optional<Eigen::Vector2d>>& points,
                                          const Polyline& poly) {
  std::vector<std::pair<Eigen::Vector2d, Eigen::Vector2d>> segments;
  for (size_t k = 0; k < poly.size(); ++k) {
    const auto& a = poly[k];
    const auto& b = poly[(k + 1) % poly.size()];
    if (a && b) segments.emplace_back(*a, *b);
  }
  double sum2 = 0.0, max = 0.0;
  int n = 0;
  if (segments.empty()) return {NAN, NAN};
  for (const auto& p : points) {
    if (!p) continue;
    double best = std::numeric_limits<double>::infinity();
    for (const auto& [a, b] : segments) best = std::min(best, SegmentDistance(*p, a, b));
    sum2 += best * best;
    max = std::max(max, best);
    ++n;
  }
  if (n == 0) return {NAN, NAN};
  return {std::sqrt(sum2 / n), max};
}

}  // namespace

FitValidationResult ValidateFit(const Scene& truth, const FitEstimate& estimate,
                                double rim_band_deg) {
  if (!(rim_band_deg >= 0.0 && rim_band_deg <= kMaxRimBandDeg)) {
    throw InputError("rim band must be in [0, 45] degrees (got " + Num(rim_band_deg) + ")");
  }
  MB_CHECK(!estimate.ball || estimate.camera);
  ValidateScene(truth);
  const BallTruth bt = ComputeBallTruth(truth, kTruthOutlinePoints);
  const Camera truth_camera = MakeCamera(truth);
  const MirrorBall truth_ball(bt.axis_in_cam, bt.eps);
  FitValidationResult r;

  if (estimate.outline) {
    r.has_detection = true;
    r.detected_ellipse = *estimate.outline;
    if (bt.outline_ellipse) {
      const Ellipse& te = *bt.outline_ellipse;
      const Ellipse& de = *estimate.outline;
      r.truth_ellipse_available = true;
      r.truth_ellipse = te;
      r.center_offset_px = de.center_px - te.center_px;
      r.center_error_px = r.center_offset_px.norm();
      r.semi_major_error_px = de.semi_major_px - te.semi_major_px;
      r.semi_minor_error_px = de.semi_minor_px - te.semi_minor_px;
      if ((te.semi_major_px - te.semi_minor_px) / te.semi_major_px >= kMinEllipticityForAngle) {
        double d = std::fmod(de.angle_deg - te.angle_deg, 180.0);
        if (d > 90.0) d -= 180.0;
        if (d <= -90.0) d += 180.0;
        r.angle_error_deg = d;
      }
    }
    std::tie(r.outline_rms_px, r.outline_max_px) =
        OutlineResidual(bt.outline_points_px, EllipsePolyline(*estimate.outline));
  }

  if (estimate.camera && estimate.ball) {
    const Camera& cam = *estimate.camera;
    const MirrorBall& ball = *estimate.ball;
    if (cam.width() != truth.image.width_px || cam.height() != truth.image.height_px) {
      throw InputError("the calibration is for " + Size(cam.width(), cam.height()) +
                       " photos, but the truth photo is " +
                       Size(truth.image.width_px, truth.image.height_px));
    }
    r.has_calibration = true;
    r.axis_error_deg = AngleBetweenRad(ball.axis_in_cam(), bt.axis_in_cam) * kRadToDeg;
    r.eps_rel_error = ball.eps() / bt.eps - 1.0;
    r.focal_rel_error = cam.fx() / truth.camera.fx_px - 1.0;
    r.fy_rel_error = cam.fy() / truth.camera.fy_px - 1.0;
    r.principal_point_error_px =
        std::hypot(cam.cx() - truth.camera.cx_px, cam.cy() - truth.camera.cy_px);
    std::tie(r.calib_outline_rms_px, r.calib_outline_max_px) =
        OutlineResidual(bt.outline_points_px, ConePolyline(cam, ball));

    // Direction error over the truth ball's image, outside the rim band.
    const double rim_rad = truth_ball.angular_radius_rad() + rim_band_deg * kDegToRad;
    std::vector<std::pair<double, double>> vw;
    for (int j = 0; j < kDirectionGridSize; ++j) {
      for (int i = 0; i < kDirectionGridSize; ++i) {
        const Eigen::Vector2d q(2.0 * (i + 0.5) / kDirectionGridSize - 1.0,
                                2.0 * (j + 0.5) / kDirectionGridSize - 1.0);
        if (q.norm() >= 1.0) continue;
        const Eigen::Vector3d dir_true = truth_ball.DirFromDisc(q);
        if (AngleBetweenRad(dir_true, truth_ball.axis_in_cam()) < rim_rad) continue;
        Eigen::Vector2d px;
        if (!truth_camera.PixelFromRay(truth_ball.RayFromDisc(q), &px) ||
            !truth_camera.Contains(px)) {
          continue;
        }
        Eigen::Vector3d ray;
        if (!cam.RayFromPixel(px, &ray)) {
          ++r.direction_misses;
          continue;
        }
        const MirrorBall::RayHit hit = ball.ReflectRay(ray);
        if (!hit.hits_ball) {
          ++r.direction_misses;
          continue;
        }
        vw.emplace_back(AngleBetweenRad(hit.dir_in_cam, dir_true) * kRadToDeg, 1.0);
      }
    }
    r.direction_error_deg = ComputeStats(&vw);
  }
  return r;
}

}  // namespace mb
