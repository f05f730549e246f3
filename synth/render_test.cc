#include "synth/render.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>

#include <Eigen/Eigenvalues>

#include "core/error.h"
#include "core/frames.h"
#include "core/image_io.h"
#include "synth/scene_json.h"
#include "synth/sensor.h"
#include "tests/scratch_dir.h"

namespace mb::synth {
namespace {

namespace fs = std::filesystem;
using Real = long double;
using Vec3L = Eigen::Matrix<Real, 3, 1>;

// A fresh, empty folder for one test.
std::string TestDir() { return ::mb::testing::FreshTempDir("render"); }

bool FolderEmpty(const std::string& dir) { return fs::is_empty(dir); }

// A small scene: an off-axis ball (about 8 degrees from the optical axis, so
// the outline is a slightly elongated ellipse), about 50 px in radius.
Scene BaseScene(int size_px = 256) {
  Scene s;
  s.image.width_px = size_px;
  s.image.height_px = size_px;
  s.camera.fx_px = s.camera.fy_px = 500.0 * size_px / 256.0;
  s.camera.cx_px = s.camera.cy_px = 0.5 * (size_px - 1);
  s.ball.center_in_cam = Eigen::Vector3d(1.2, -0.8, 10.0);
  s.ball.radius = 1.0;
  return s;
}

bool BitIdentical(const Image& a, const Image& b) {
  return a.width == b.width && a.height == b.height && a.channels == b.channels &&
         std::memcmp(a.pixels.data(), b.pixels.data(), a.pixels.size() * sizeof(float)) == 0;
}

// ---------------------------------------------------------------------------
// An independent reference: straightforward ray tracing in long double, with
// its own undistortion (the fixed-point iteration OpenCV uses) and the
// textbook quadratic, nothing shared with the renderer but the conventions.

struct RefHit {
  bool hit = false;
  Real cos_incidence = 0;
  Real margin = 0;   // r^2 - |C x u|^2 over r^2: how far inside the outline
  Vec3L dir_in_env;  // reflected ray (hit) or view ray (miss), env frame
};

Vec3L RefRay(const Scene& s, Real px, Real py) {
  const Intrinsics& c = s.camera;
  const Real xd = (px - c.cx_px) / c.fx_px, yd = (py - c.cy_px) / c.fy_px;
  const Real k1 = c.distortion[0], k2 = c.distortion[1], p1 = c.distortion[2], p2 = c.distortion[3],
             k3 = c.distortion[4];
  Real x = xd, y = yd;
  const bool distorted = k1 != 0 || k2 != 0 || p1 != 0 || p2 != 0 || k3 != 0;
  for (int i = 0; distorted && i < 500; ++i) {
    const Real r2 = x * x + y * y;
    const Real radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
    const Real dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
    const Real dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
    const Real x_next = (xd - dx) / radial, y_next = (yd - dy) / radial;
    const bool converged = std::abs(x_next - x) + std::abs(y_next - y) < 1e-18L;
    x = x_next;
    y = y_next;
    if (converged) break;
  }
  return Vec3L(x, y, 1).normalized();
}

RefHit RefTrace(const Scene& s, Real px, Real py) {
  const Vec3L u = RefRay(s, px, py);
  const Vec3L c = s.ball.center_in_cam.cast<Real>();
  const Real r = s.ball.radius;
  // |t u - C|^2 = r^2:  t^2 - 2 b t + (|C|^2 - r^2) = 0 with b = u.C.
  const Real b = u.dot(c);
  const Real disc = b * b - (c.squaredNorm() - r * r);
  RefHit h;
  Eigen::Matrix<Real, 3, 3> env_from_cam =
      (s.env.rotation.EnvFromWorld() * WorldFromCam()).cast<Real>();
  h.margin = disc / (r * r);
  Vec3L dir = u;
  if (disc > 0 && b > 0) {
    const Real t = b - std::sqrt(disc);
    const Vec3L n = (t * u - c) / r;
    h.hit = true;
    h.cos_incidence = -u.dot(n);
    dir = u - 2 * u.dot(n) * n;
  }
  h.dir_in_env = (env_from_cam * dir).normalized();
  return h;
}

Real AngleDeg(const Vec3L& a, const Vec3L& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b)) * 180 / M_PI;
}

Vec3L DecodeDirection(const Image& img, int x, int y) {
  return Vec3L(2 * Real(img.at(x, y, 0)) - 1, 2 * Real(img.at(x, y, 1)) - 1,
               2 * Real(img.at(x, y, 2)) - 1)
      .normalized();
}

// Fresnel reflectance of a conductor in the real-arithmetic form (e.g.
// Lagarde, "Memo on Fresnel equations", 2013), independent of the complex
// form in synth/sensor.cc.
Real RefFresnel(Real cos_i, Real n, Real k) {
  const Real c2 = cos_i * cos_i, s2 = 1 - c2;
  const Real t0 = n * n - k * k - s2;
  const Real a2b2 = std::sqrt(t0 * t0 + 4 * n * n * k * k);
  const Real a = std::sqrt(0.5L * (a2b2 + t0));
  const Real rs = (a2b2 - 2 * a * cos_i + c2) / (a2b2 + 2 * a * cos_i + c2);
  const Real t1 = c2 * a2b2, t2 = 2 * a * cos_i * s2, t3 = s2 * s2;
  const Real rp = rs * (t1 - t2 + t3) / (t1 + t2 + t3);
  return 0.5L * (rs + rp);
}

// ---------------------------------------------------------------------------

TEST(RenderTest, OutlineMatchesTruthEllipse) {
  // A white ball (constant environment 1, perfect mirror) on black: the
  // rendered value is the coverage of each pixel by the ball's image.
  Scene s = BaseScene();
  s.env.source = EnvSource::kConstant;
  s.background.kind = BackgroundKind::kConstant;
  const RenderResult r = Render(s);
  const Ellipse e = *ComputeBallTruth(s).outline_ellipse;

  // Moments of the coverage: area, centroid, covariance (a filled ellipse
  // has covariance R diag(a^2, b^2) R^T / 4). Sums are over pixel centres;
  // the S x S samples inside each pixel add (S^2 - 1) / (12 S^2) px^2 of
  // variance per axis (Sheppard's correction for the grid).
  double area = 0, mx = 0, my = 0;
  for (int y = 0; y < s.image.height_px; ++y) {
    for (int x = 0; x < s.image.width_px; ++x) {
      const double v = r.radiance.at(x, y, 0);
      area += v;
      mx += v * x;
      my += v * y;
    }
  }
  mx /= area;
  my /= area;
  Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
  for (int y = 0; y < s.image.height_px; ++y) {
    for (int x = 0; x < s.image.width_px; ++x) {
      const double v = r.radiance.at(x, y, 0);
      const Eigen::Vector2d d(x - mx, y - my);
      cov += v * d * d.transpose();
    }
  }
  const int ss = s.render.supersample;
  cov = cov / area + Eigen::Matrix2d::Identity() * (ss * ss - 1.0) / (12.0 * ss * ss);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(cov);
  const double measured_major = 2.0 * std::sqrt(eig.eigenvalues()(1));
  const double measured_minor = 2.0 * std::sqrt(eig.eigenvalues()(0));

  const double equivalent_radius_error = std::sqrt(area / M_PI) - e.EquivalentRadius();
  const double center_error = (Eigen::Vector2d(mx, my) - e.center_px).norm();
  std::cout << "outline: equivalent radius " << e.EquivalentRadius() << " px, error "
            << equivalent_radius_error << " px; centre error " << center_error
            << " px; semi-axes error " << measured_major - e.semi_major_px << ", "
            << measured_minor - e.semi_minor_px << " px\n";
  // Sub-sample quantisation of the coverage averages out along the ~300 px
  // perimeter; 0.01 px is 10x the expected residual and 1/10 of the 0.1 px
  // that matters for the rim directions (docs/conventions.md, mirror geometry).
  constexpr double kRadiusTolerancePx = 0.01;
  constexpr double kCenterTolerancePx = 0.01;
  // Second moments weigh the edge pixels more; Sheppard's correction is
  // approximate there.
  constexpr double kAxisTolerancePx = 0.02;
  EXPECT_NEAR(equivalent_radius_error, 0.0, kRadiusTolerancePx);
  EXPECT_LT(center_error, kCenterTolerancePx);
  EXPECT_NEAR(measured_major, e.semi_major_px, kAxisTolerancePx);
  EXPECT_NEAR(measured_minor, e.semi_minor_px, kAxisTolerancePx);
  EXPECT_GT(e.semi_major_px - e.semi_minor_px, 0.1);  // an ellipse, not a circle

  // Pixels whose square lies inside the ellipse are fully covered; pixels
  // well outside (1.5 px: the half diagonal plus the ellipse's parallel-curve
  // slack) are empty.
  const Ellipse outer{e.center_px, e.semi_major_px + 1.5, e.semi_minor_px + 1.5, e.angle_deg};
  int inside = 0, outside = 0;
  for (int y = 0; y < s.image.height_px; ++y) {
    for (int x = 0; x < s.image.width_px; ++x) {
      bool all_corners_in = true;
      for (double dx : {-0.5, 0.5}) {
        for (double dy : {-0.5, 0.5}) {
          all_corners_in &= EllipseAlgebraicDistance(e, Eigen::Vector2d(x + dx, y + dy)) < 0.0;
        }
      }
      const float v = r.radiance.at(x, y, 0);
      if (all_corners_in) {
        ++inside;
        ASSERT_EQ(v, 1.0f) << x << ", " << y;
      } else if (EllipseAlgebraicDistance(outer, Eigen::Vector2d(x, y)) > 0.0) {
        ++outside;
        ASSERT_EQ(v, 0.0f) << x << ", " << y;
      }
    }
  }
  EXPECT_GT(inside, 7000);
  EXPECT_GT(outside, 50000);
  // The coverage image agrees with the white-on-black radiance.
  EXPECT_NEAR(r.stats.ball_area_px, area, 1e-3);
}

TEST(RenderTest, OutlineMatchesTruthPointsWithDistortion) {
  // With distortion there is no ellipse; the projected outline points are the
  // truth. The area enclosed by the polygon of points equals the rendered area.
  Scene s = BaseScene();
  s.camera.distortion = {-0.2, 0.05, 0.001, -0.001, 0.0};
  s.env.source = EnvSource::kConstant;
  s.background.kind = BackgroundKind::kConstant;
  const RenderResult r = Render(s);
  const BallTruth t = ComputeBallTruth(s, 3600);
  EXPECT_FALSE(t.outline_ellipse.has_value());
  double polygon_area = 0;
  for (size_t i = 0; i < t.outline_points_px.size(); ++i) {
    const Eigen::Vector2d& a = *t.outline_points_px[i];
    const Eigen::Vector2d& b = *t.outline_points_px[(i + 1) % t.outline_points_px.size()];
    polygon_area += 0.5 * (a.x() * b.y() - a.y() * b.x());
  }
  polygon_area = std::abs(polygon_area);
  const double radius_px = std::sqrt(polygon_area / M_PI);
  const double error_px = std::sqrt(r.stats.ball_area_px / M_PI) - radius_px;
  std::cout << "distorted outline: equivalent radius " << radius_px << " px, error " << error_px
            << " px\n";
  // As above; the 3600-gon's area is short by ~1e-6 relative.
  constexpr double kRadiusTolerancePx = 0.01;
  EXPECT_NEAR(error_px, 0.0, kRadiusTolerancePx);
}

TEST(RenderTest, ConstantEnvironmentGivesConstantBall) {
  Scene s = BaseScene();
  s.env.source = EnvSource::kConstant;
  s.env.constant_rgb = Eigen::Vector3d(0.7, 0.5, 0.3);
  s.reflectance.value = 0.6;
  const RenderResult r = Render(s);  // background: the environment itself
  // Every pixel is the coverage-weighted mix of the ball (0.6 L) and the
  // background (L): no filter may add or lose energy.
  double max_rel = 0.0;
  int full = 0;
  for (int y = 0; y < s.image.height_px; ++y) {
    for (int x = 0; x < s.image.width_px; ++x) {
      const double cov = r.coverage.at(x, y);
      full += cov == 1.0;
      for (int c = 0; c < 3; ++c) {
        const double expected = s.env.constant_rgb[c] * (1.0 - 0.4 * cov);
        max_rel = std::max(max_rel, std::abs(r.radiance.at(x, y, c) / expected - 1.0));
      }
    }
  }
  std::cout << "constant environment: max relative deviation " << max_rel << "\n";
  // float storage of the average (2^-24 relative) and a 16-term sum.
  constexpr double kRelTolerance = 1e-6;
  EXPECT_LT(max_rel, kRelTolerance);
  EXPECT_GT(full, 7000);
}

TEST(RenderTest, FresnelBallFollowsTheIncidenceCurve) {
  Scene s = BaseScene();
  s.env.source = EnvSource::kConstant;
  s.background.kind = BackgroundKind::kConstant;
  s.reflectance.model = ReflectanceModel::kFresnel;
  s.reflectance.n = 3.17;
  s.reflectance.k = 3.30;
  s.render.supersample = 1;  // each pixel is exactly its centre's sample
  const RenderResult r = Render(s);
  double max_error = 0.0, min_value = 1.0, max_value = 0.0, max_incidence_deg = 0.0;
  for (int y = 0; y < s.image.height_px; ++y) {
    for (int x = 0; x < s.image.width_px; ++x) {
      const RefHit h = RefTrace(s, x, y);
      if (!h.hit || h.margin < 1e-9) continue;
      const double expected = static_cast<double>(RefFresnel(h.cos_incidence, 3.17L, 3.30L));
      const double v = r.radiance.at(x, y, 1);
      max_error = std::max(max_error, std::abs(v - expected));
      min_value = std::min(min_value, v);
      max_value = std::max(max_value, v);
      max_incidence_deg =
          std::max(max_incidence_deg, std::acos(static_cast<double>(h.cos_incidence)) * 180 / M_PI);
    }
  }
  std::cout << "fresnel: max error " << max_error << ", values " << min_value << " to " << max_value
            << " up to " << max_incidence_deg << " deg incidence\n";
  // float storage (6e-8) and the double vs long double incidence at the
  // rim, where cos_i changes fastest.
  constexpr double kTolerance = 1e-5;
  EXPECT_LT(max_error, kTolerance);
  // Chromium: 0.55 at normal incidence, a dip before rising to 1 at grazing.
  const double normal = static_cast<double>(RefFresnel(1.0L, 3.17L, 3.30L));
  EXPECT_NEAR(normal, ((3.17 - 1) * (3.17 - 1) + 3.3 * 3.3) / ((3.17 + 1) * (3.17 + 1) + 3.3 * 3.3),
              1e-12);
  EXPECT_GT(max_incidence_deg, 89.0);
  EXPECT_GT(max_value, 0.9);
}

TEST(RenderTest, CenterOfAnOnAxisBallShowsTheCamera) {
  Scene s;
  s.image.width_px = s.image.height_px = 129;
  s.camera.fx_px = s.camera.fy_px = 500.0;
  s.camera.cx_px = s.camera.cy_px = 64.0;  // the centre pixel is on the axis
  s.ball.center_in_cam = Eigen::Vector3d(0, 0, 10);
  s.env.source = EnvSource::kDirection;
  // Symmetric footprint: the 4 x 4 samples of the centre pixel average to +Z.
  constexpr double kToleranceDeg = 1e-4;  // float RGB storage: ~1e-5 deg
  {
    const RenderResult r = Render(s);
    const Vec3L d = DecodeDirection(r.radiance, 64, 64);
    EXPECT_LT(AngleDeg(d, Vec3L(0, 0, 1)), kToleranceDeg) << d.transpose();
  }
  // The generator codes directions in the environment's own frame: with a
  // rotation the centre shows env_from_world * (+Z world).
  s.env.rotation.yaw_deg = 90.0;
  s.env.rotation.pitch_deg = 20.0;
  const RenderResult r = Render(s);
  const Vec3L expected = (s.env.rotation.EnvFromWorld() * Eigen::Vector3d::UnitZ()).cast<Real>();
  EXPECT_LT(AngleDeg(DecodeDirection(r.radiance, 64, 64), expected), kToleranceDeg);
}

// Direction-coded renders decode to the directions of the reference tracer.
void CheckDirections(const Scene& scene, const char* label) {
  Scene s = scene;
  s.env.source = EnvSource::kDirection;
  s.env.rotation.yaw_deg = 30.0;
  s.env.rotation.pitch_deg = -20.0;
  s.env.rotation.roll_deg = 10.0;
  s.background.kind = BackgroundKind::kConstant;

  // Supersample 1: each pixel is the sample at its centre, exactly.
  s.render.supersample = 1;
  const RenderResult exact = Render(s);
  Real max_err = 0;
  int n = 0;
  for (int y = 0; y < s.image.height_px; ++y) {
    for (int x = 0; x < s.image.width_px; ++x) {
      const RefHit h = RefTrace(s, x, y);
      if (!h.hit || h.margin < 1e-9 || exact.coverage.at(x, y) != 1.0f) continue;
      max_err = std::max(max_err, AngleDeg(DecodeDirection(exact.radiance, x, y), h.dir_in_env));
      ++n;
    }
  }
  // The decode of float RGB: 2^-24 relative per channel, ~1e-5 deg.
  constexpr Real kExactToleranceDeg = 1e-4;
  EXPECT_LT(max_err, kExactToleranceDeg) << label;
  EXPECT_GT(n, 7000) << label;

  // Supersample 4, away from the rim: the average of the 16 samples is
  // centred on the pixel, so it differs from the centre's direction only by
  // a second-order term, far below the pixel's footprint (a half-sample
  // offset would show as 1/8 of it).
  s.render.supersample = 4;
  const RenderResult averaged = Render(s);
  Real max_ratio = 0;
  for (int y = 1; y + 1 < s.image.height_px; ++y) {
    for (int x = 1; x + 1 < s.image.width_px; ++x) {
      const RefHit h = RefTrace(s, x, y);
      if (!h.hit || h.margin < 0.2) continue;  // > ~10 px inside the outline
      const Real footprint = std::max(AngleDeg(RefTrace(s, x + 1, y).dir_in_env, h.dir_in_env),
                                      AngleDeg(RefTrace(s, x, y + 1).dir_in_env, h.dir_in_env));
      max_ratio = std::max(
          max_ratio, AngleDeg(DecodeDirection(averaged.radiance, x, y), h.dir_in_env) / footprint);
    }
  }
  constexpr Real kMaxFractionOfFootprint = 0.02;
  EXPECT_LT(max_ratio, kMaxFractionOfFootprint) << label;
  std::cout << label << ": direction decode error " << static_cast<double>(max_err) << " deg over "
            << n << " pixels (supersample 1); supersample 4 error up to "
            << static_cast<double>(max_ratio) << " of the pixel footprint\n";
}

TEST(RenderTest, DirectionCodedRenderDecodesToReferenceDirections) {
  CheckDirections(BaseScene(), "pinhole");
}

TEST(RenderTest, DirectionCodedRenderDecodesToReferenceDirectionsWithDistortion) {
  Scene s = BaseScene();
  s.camera.distortion = {-0.15, 0.03, 0.0005, -0.0008, 0.01};
  CheckDirections(s, "distorted");
}

TEST(RenderTest, DirectionCodedRenderDecodesInTheNearOrthographicLimit) {
  // eps = 1e-4 (10000 radii away, a 20 px ball through a long lens): the
  // renderer's stable forms must not lose the directions to cancellation.
  Scene s = BaseScene(256);
  s.camera.fx_px = s.camera.fy_px = 2e5;
  s.ball.center_in_cam = Eigen::Vector3d(0.3, -0.2, 1e4);
  s.env.source = EnvSource::kDirection;
  s.background.kind = BackgroundKind::kConstant;
  s.render.supersample = 1;
  const RenderResult r = Render(s);
  Real max_err = 0;
  int n = 0;
  for (int y = 0; y < s.image.height_px; ++y) {
    for (int x = 0; x < s.image.width_px; ++x) {
      const RefHit h = RefTrace(s, x, y);
      if (!h.hit || h.margin < 1e-6 || r.coverage.at(x, y) != 1.0f) continue;
      max_err = std::max(max_err, AngleDeg(DecodeDirection(r.radiance, x, y), h.dir_in_env));
      ++n;
    }
  }
  std::cout << "eps 1e-4: direction decode error " << static_cast<double>(max_err) << " deg over "
            << n << " pixels\n";
  constexpr Real kToleranceDeg = 1e-4;  // float RGB storage, as above
  EXPECT_LT(max_err, kToleranceDeg);
  EXPECT_GT(n, 1000);
}

TEST(RenderTest, AcceptsBallsPartlyOutsideOrFillingTheFrame) {
  Scene s = BaseScene(64);
  s.env.source = EnvSource::kConstant;
  s.background.kind = BackgroundKind::kConstant;
  s.ball.center_in_cam = Eigen::Vector3d(1.3, 0, 10);  // centre beyond the right edge
  RenderResult r = Render(s);
  EXPECT_GT(r.stats.ball_area_px, 10.0);
  EXPECT_LT(r.stats.ball_area_px, 64.0 * 64.0 / 2);
  s.ball.center_in_cam = Eigen::Vector3d(0, 0, 2);  // ball larger than the frame
  r = Render(s);
  EXPECT_EQ(r.stats.ball_area_px, 64.0 * 64.0);
}

TEST(RenderTest, BackgroundShowsTheEnvironmentFileDirectly) {
  // Away from the ball each pixel shows the environment along its view ray.
  // With supersample 1 and a footprint below one texel that is a bilinear
  // lookup, recomputed here from the file with the OpenEXR formula.
  Scene s = BaseScene(128);
  s.env.source = EnvSource::kFile;
  s.env.file = std::string(MB_TEST_DATA_DIR) + "/hdri/studio.exr";
  s.env.rotation.yaw_deg = 160.0;  // look at something other than the seam
  s.render.supersample = 1;
  const RenderResult r = Render(s);
  const Image env = ReadImage(s.env.file).image;
  const int w = env.width, h = env.height;
  double max_rel = 0.0;
  int n = 0;
  for (int y = 0; y < s.image.height_px; y += 3) {
    for (int x = 0; x < s.image.width_px; x += 3) {
      const RefHit hit = RefTrace(s, x, y);
      if (hit.hit || hit.margin > -0.5) continue;  // well away from the ball
      const Vec3L& d = hit.dir_in_env;
      const Real lon = std::atan2(d.x(), d.z());
      const Real lat = std::asin(d.y());
      const Real px = (w - 1) * (0.5L - lon / (2 * M_PI));
      const Real py = (h - 1) * (0.5L - lat / M_PI);
      const int x0 = static_cast<int>(px), y0 = static_cast<int>(py);
      const Real fx = px - x0, fy = py - y0;
      for (int c = 0; c < 3; ++c) {
        const Real expected =
            (1 - fy) * ((1 - fx) * env.at(x0, y0, c) + fx * env.at(x0 + 1, y0, c)) +
            fy * ((1 - fx) * env.at(x0, y0 + 1, c) + fx * env.at(x0 + 1, y0 + 1, c));
        max_rel = std::max(
            max_rel,
            static_cast<double>(std::abs(r.radiance.at(x, y, c) - expected) / (expected + 1e-3L)));
      }
      ++n;
    }
  }
  std::cout << "environment file seen directly: max relative error " << max_rel << " over " << n
            << " pixels\n";
  constexpr double kRelTolerance = 1e-5;  // float texels, float output
  EXPECT_LT(max_rel, kRelTolerance);
  EXPECT_GT(n, 1000);
}

TEST(RenderTest, FootprintFilterAgreesWithDenseSupersampling) {
  // A fine checker reflected in the ball: towards the rim one pixel covers
  // many cells. With the footprint filter, 1 x 1 and 2 x 2 renders match a
  // dense 12 x 12 one (whose samples are 6 to 12 times smaller) on average;
  // without it they would alias into a random pattern of whole cells.
  Scene s = BaseScene(128);
  s.env.source = EnvSource::kChecker;
  s.env.checker.cell_deg = 5.0;
  s.env.checker.line_deg = 0.25;
  s.background.kind = BackgroundKind::kConstant;
  s.render.supersample = 12;
  const RenderResult dense = Render(s);
  auto mean_abs_difference = [&](int supersample) {
    s.render.supersample = supersample;
    const RenderResult r = Render(s);
    double sum = 0.0;
    int n = 0;
    for (int y = 0; y < s.image.height_px; ++y) {
      for (int x = 0; x < s.image.width_px; ++x) {
        if (dense.coverage.at(x, y) < 1.0f) continue;
        for (int c = 0; c < 3; ++c) {
          sum += std::abs(r.radiance.at(x, y, c) - dense.radiance.at(x, y, c));
        }
        n += 3;
      }
    }
    return sum / n;
  };
  const double two = mean_abs_difference(2);
  const double one = mean_abs_difference(1);
  std::cout << "checker in the ball: mean |2x2 - 12x12| = " << two << ", |1x1 - 12x12| = " << one
            << " (cells 0.2 and 0.8)\n";
  // The checker's contrast is 0.6. Aliasing would give errors of order 0.1
  // to 0.3 near the rim; the box-shaped vs the exact pixel footprint leaves
  // a few hundredths.
  constexpr double kMeanTolerance2x2 = 0.02;
  constexpr double kMeanTolerance1x1 = 0.04;
  EXPECT_LT(two, kMeanTolerance2x2);
  EXPECT_LT(one, kMeanTolerance1x1);
}

TEST(RenderTest, OneAndTwoThreadsGiveBitIdenticalResults) {
  Scene s = BaseScene(96);
  s.env.source = EnvSource::kSky;
  s.camera.distortion = {-0.1, 0.0, 0.0, 0.0, 0.0};
  s.sensor.noise.photons_at_full_scale = 1000.0;
  s.sensor.noise.read_sigma = 0.01;
  s.sensor.seed = 42;
  s.sensor.exposure_times_s = {0.01, 0.1};
  RenderOptions one, two, three;
  one.threads = 1;
  two.threads = 2;
  three.threads = 3;
  const RenderResult a = Render(s, one), b = Render(s, two), c = Render(s, three);
  EXPECT_TRUE(BitIdentical(a.radiance, b.radiance));
  EXPECT_TRUE(BitIdentical(a.radiance, c.radiance));
  ASSERT_EQ(a.linear_frames.size(), 2u);
  for (size_t i = 0; i < 2; ++i) {
    EXPECT_TRUE(BitIdentical(a.linear_frames[i], b.linear_frames[i]));
    EXPECT_TRUE(BitIdentical(a.linear_frames[i], c.linear_frames[i]));
  }
  EXPECT_EQ(b.stats.threads, 2);
}

TEST(RenderTest, TruthFileReRendersTheSamePhoto) {
  const std::string dir = TestDir();
  Scene s = BaseScene(96);
  s.env.source = EnvSource::kSky;
  s.env.rotation.yaw_deg = 25.0;
  s.camera.distortion = {-0.05, 0.01, 0.0, 0.0, 0.0};
  s.reflectance.model = ReflectanceModel::kFresnel;
  s.sensor.exposure_times_s = {0.25, 1.0};
  s.sensor.response.kind = ResponseKind::kGamma;
  s.sensor.response.gamma = 2.2;
  s.sensor.noise.photons_at_full_scale = 5000.0;
  s.sensor.noise.read_sigma = 0.002;
  s.sensor.seed = 7;
  s.render.supersample = 2;
  const RenderResult first = Render(s);
  const WrittenRender w1 = WriteRender(s, first, dir + "/a.png");
  ASSERT_EQ(w1.image_paths.size(), 2u);
  EXPECT_EQ(fs::path(w1.image_paths[0]).filename(), "a_0.png");
  EXPECT_EQ(fs::path(w1.truth_path).filename(), "a.json");

  const Scene again = ReadSceneFile(w1.truth_path);
  const RenderResult second = Render(again);
  for (size_t i = 0; i < 2; ++i) {
    EXPECT_TRUE(BitIdentical(first.linear_frames[i], second.linear_frames[i]));
  }
  fs::create_directories(dir + "/b");
  const WrittenRender w2 = WriteRender(again, second, dir + "/b/a.png");
  ReadOptions raw;
  raw.to_linear = false;
  for (size_t i = 0; i < 2; ++i) {
    const Image p1 = ReadImage(w1.image_paths[i], raw).image;
    const Image p2 = ReadImage(w2.image_paths[i], raw).image;
    EXPECT_TRUE(BitIdentical(p1, p2)) << i;
  }
  // The truth file is the scene (plus outputs): reading it gives it back.
  std::ifstream in(w1.truth_path);
  std::stringstream text;
  text << in.rdbuf();
  Json truth = Json::parse(text.str());
  EXPECT_EQ(truth["outputs"][1]["file"], "a_1.png");
  EXPECT_EQ(truth["outputs"][1]["exposure_time_s"], 1.0);
  EXPECT_EQ(truth["outputs"][1]["encoding"], "gamma");
  truth.erase("outputs");
  truth.erase("generated_by");
  EXPECT_EQ(SceneToJson(again), truth);
  // The written files are those of the plan and nothing else.
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), 4);
}

TEST(RenderTest, BracketWritesOneFilePerExposureWithItsTime) {
  const std::string dir = TestDir();
  Scene s = BaseScene(96);
  s.env.source = EnvSource::kSky;  // ~0.3 to 1.2, and a sun at 50000
  s.sensor.exposure_times_s = {1.0 / 64, 1.0 / 16, 0.25, 1.0};
  const RenderResult r = Render(s);
  ASSERT_EQ(r.linear_frames.size(), 4u);
  const WrittenRender w = WriteRender(s, r, dir + "/photo.png");
  ASSERT_EQ(w.image_paths.size(), 4u);
  ReadOptions raw;
  raw.to_linear = false;
  std::vector<Image> encoded;
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(fs::path(w.image_paths[i]).filename(), "photo_" + std::to_string(i) + ".png");
    const LoadedImage li = ReadImage(w.image_paths[i], raw);
    ASSERT_TRUE(li.metadata.exposure_time_s.has_value());
    // Stored as a float rational by the PNG/EXIF writer.
    EXPECT_NEAR(*li.metadata.exposure_time_s, s.sensor.exposure_times_s[i],
                1e-6 * s.sensor.exposure_times_s[i]);
    encoded.push_back(li.image);
  }
  // Linear frames scale with the exposure time (no noise here).
  int unclipped = 0, clipped = 0;
  for (size_t p = 0; p < r.radiance.pixels.size(); ++p) {
    for (size_t i = 0; i < 4; ++i) {
      const double v = r.radiance.pixels[p] * s.sensor.exposure_times_s[i];
      EXPECT_NEAR(r.linear_frames[i].pixels[p], v, 1e-7 * v);
      // 8-bit files: clipped at 1, else the sRGB code of the value.
      const double code = encoded[i].pixels[p] * 255.0;
      if (v >= 1.0) {
        EXPECT_EQ(code, 255.0);
        ++clipped;
      } else {
        EXPECT_NEAR(code, std::round(255.0 * LinearToSrgb(static_cast<float>(v))), 1e-3);
        ++unclipped;
      }
    }
  }
  EXPECT_GT(clipped, 1000);
  EXPECT_GT(unclipped, 1000);

  // Float EXR brackets are the linear frames, unclipped.
  const WrittenRender we = WriteRender(s, r, dir + "/photo.exr");
  for (size_t i = 0; i < 4; ++i) {
    const LoadedImage li = ReadImage(we.image_paths[i]);
    EXPECT_TRUE(BitIdentical(li.image, r.linear_frames[i])) << i;
    EXPECT_NEAR(*li.metadata.exposure_time_s, s.sensor.exposure_times_s[i], 1e-9);
  }
}

// Camera shake: a frame offset d moves the whole image by d, exactly (it is a
// shift of the principal point), with and without distortion; the truth file
// says where each frame's principal point and ball centre are.
TEST(RenderTest, FrameOffsetsTranslateEachFrameExactly) {
  // The same rays in double arithmetic reached through two different pixel
  // positions: equal to rounding, far below any radiometric tolerance.
  constexpr double kShiftRelTolerance = 1e-5;
  const std::string dir = TestDir();
  for (const bool distorted : {false, true}) {
    Scene s = BaseScene(64);
    if (distorted) s.camera.distortion = {-0.1, 0.02, 0.0, 0.0, 0.0};
    s.env.source = EnvSource::kChecker;
    s.render.supersample = 2;
    s.sensor.exposure_times_s = {0.5, 1.0, 2.0};
    s.sensor.frame_offsets_px = {Eigen::Vector2d(3, -2), Eigen::Vector2d(0, 0),
                                 Eigen::Vector2d(3, -2)};
    const RenderResult r = Render(s);
    ASSERT_EQ(r.frame_radiance.size(), 3u);
    EXPECT_TRUE(BitIdentical(r.frame_radiance[1], r.radiance));
    EXPECT_TRUE(BitIdentical(r.frame_radiance[0], r.frame_radiance[2]));
    EXPECT_EQ(r.stats.samples, 2 * 64 * 64 * 4);  // two distinct offsets rendered
    double max_rel = 0.0;
    int compared = 0;
    for (int y = 0; y < 64; ++y) {
      for (int x = 0; x < 64; ++x) {
        const int xs = x + 3, ys = y - 2;
        if (xs >= 64 || ys < 0) continue;
        for (int c = 0; c < 3; ++c) {
          const double a = r.radiance.at(x, y, c), b = r.frame_radiance[0].at(xs, ys, c);
          max_rel = std::max(max_rel, std::abs(a - b) / std::max(1e-3, std::abs(a)));
          ++compared;
        }
      }
    }
    EXPECT_GT(compared, 3 * 55 * 55);
    EXPECT_LT(max_rel, kShiftRelTolerance) << "distorted " << distorted;
    // Frames are exposed from their own radiance.
    EXPECT_NEAR(r.linear_frames[0].at(40, 10, 1), 0.5 * r.frame_radiance[0].at(40, 10, 1), 1e-6);
  }

  Scene s = BaseScene(64);
  s.sensor.exposure_times_s = {0.5, 1.0};
  s.sensor.frame_offsets_px = {Eigen::Vector2d(1.25, -0.5), Eigen::Vector2d(0, 0)};
  const RenderResult r = Render(s);
  const WrittenRender w = WriteRender(s, r, dir + "/shake.png");
  std::ifstream in(w.truth_path);
  const Json truth = Json::parse(in);
  ASSERT_EQ(truth["sensor"]["frame_offsets_px"].size(), 2u);
  EXPECT_EQ(truth["sensor"]["frame_offsets_px"][0][0].get<double>(), 1.25);
  const Json& o = truth["outputs"][0];
  EXPECT_EQ(o["offset_px"][1].get<double>(), -0.5);
  EXPECT_EQ(o["principal_px"][0].get<double>(), s.camera.cx_px + 1.25);
  const BallTruth t = ComputeBallTruth(s, 0);
  EXPECT_NEAR(o["ball_center_px"][0].get<double>(), t.center_px->x() + 1.25, 1e-9);
  EXPECT_NEAR(o["ball_center_px"][1].get<double>(), t.center_px->y() - 0.5, 1e-9);
  // The truth re-renders the same frames.
  const Scene again = ReadSceneFile(w.truth_path);
  ASSERT_EQ(again.sensor.frame_offsets_px.size(), 2u);
  EXPECT_EQ(again.sensor.frame_offsets_px[0], s.sensor.frame_offsets_px[0]);

  // Bad offsets name the field.
  Scene bad = s;
  bad.sensor.frame_offsets_px.pop_back();
  EXPECT_THROW(ValidateScene(bad), InputError);
  bad = s;
  bad.sensor.frame_offsets_px[0].x() = NAN;
  EXPECT_THROW(ValidateScene(bad), InputError);
  bad = s;
  bad.background.kind = BackgroundKind::kImage;
  bad.background.file = "backdrop.exr";
  try {
    ValidateScene(bad);
    ADD_FAILURE() << "an image background with frame offsets was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("sensor.frame_offsets_px"), std::string::npos);
  }
}

TEST(RenderTest, SixteenBitAndJpegOutputs) {
  const std::string dir = TestDir();
  Scene s = BaseScene(64);
  s.env.source = EnvSource::kChecker;
  s.sensor.response.kind = ResponseKind::kLinear;
  s.sensor.bits = 16;
  const RenderResult r = Render(s);
  const WrittenRender w = WriteRender(s, r, dir + "/p16.png");
  ReadOptions raw;
  raw.to_linear = false;
  const LoadedImage li = ReadImage(w.image_paths[0], raw);
  EXPECT_EQ(li.metadata.bits_per_sample, 16);
  // The same 16-bit codes as EncodeFrame's (float k / 65535 may differ in
  // the last bit between OIIO's conversion and ours).
  const Image expected = EncodeFrame(r.linear_frames[0], s.sensor.response, 16);
  ASSERT_EQ(li.image.pixels.size(), expected.pixels.size());
  for (size_t i = 0; i < expected.pixels.size(); ++i) {
    ASSERT_EQ(std::lround(li.image.pixels[i] * 65535.0), std::lround(expected.pixels[i] * 65535.0));
  }
  s.sensor.bits = 8;
  const WrittenRender wj = WriteRender(s, r, dir + "/p.jpg");
  const LoadedImage jpg = ReadImage(wj.image_paths[0], raw);
  EXPECT_EQ(jpg.image.width, 64);
  // EXIF stores the time as a rational; OIIO's conversion keeps ~5 digits.
  constexpr double kExifRelTolerance = 1e-4;
  ASSERT_TRUE(jpg.metadata.exposure_time_s.has_value());
  EXPECT_NEAR(*jpg.metadata.exposure_time_s, 1.0, kExifRelTolerance);
}

// ---------------------------------------------------------------------------
// Bad input: InputError naming the problem, and nothing written.

void ExpectRejected(const Scene& s, const std::string& needle,
                    const std::string& out_name = "photo.png") {
  const std::string dir = TestDir();
  try {
    const RenderResult r = Render(s);
    WriteRender(s, r, dir + "/" + out_name);
    ADD_FAILURE() << "accepted; expected an error containing '" << needle << "'";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos)
        << "message: " << e.what() << "\nexpected: " << needle;
  }
  EXPECT_TRUE(FolderEmpty(dir)) << needle;
}

TEST(RenderTest, RejectsBallBehindCamera) {
  Scene s = BaseScene(64);
  s.ball.center_in_cam = Eigen::Vector3d(0, 0, -10);
  ExpectRejected(s, "behind the camera");
  s.ball.center_in_cam = Eigen::Vector3d(3, 0, 0.5);  // straddles the camera plane
  ExpectRejected(s, "reaches behind the camera");
}

TEST(RenderTest, RejectsCameraInsideTheBall) {
  Scene s = BaseScene(64);
  s.ball.center_in_cam = Eigen::Vector3d(0, 0, 0.5);
  ExpectRejected(s, "camera is inside the ball");
}

TEST(RenderTest, RejectsBallOutsideTheFrame) {
  Scene s = BaseScene(64);
  s.ball.center_in_cam = Eigen::Vector3d(30, 0, 10);
  ExpectRejected(s, "completely outside the 64 x 64 frame");
}

TEST(RenderTest, RejectsBadIntrinsics) {
  Scene s = BaseScene(64);
  s.camera.fx_px = -5.0;
  ExpectRejected(s, "focal lengths must be positive");
  s = BaseScene(64);
  s.image.width_px = 0;
  ExpectRejected(s, "size must be positive");
  s = BaseScene(64);
  s.image.width_px = 100000;
  ExpectRejected(s, "absurd");
  s = BaseScene(64);
  s.camera.fy_px = 1e9;
  ExpectRejected(s, "absurd");
  s = BaseScene(64);
  s.camera.distortion = {-2.0, 0.0, 0.0, 0.0, 0.0};  // folds over inside the frame
  ExpectRejected(s, "camera.distortion");
}

TEST(RenderTest, RejectsMissingOrBadEnvironmentFile) {
  Scene s = BaseScene(64);
  s.env.source = EnvSource::kFile;
  s.env.file = "/nonexistent/env.exr";
  ExpectRejected(s, "env.file: /nonexistent/env.exr: no such file");
  // A file that is not 2:1 is not taken for a lat-long map (ExpectRejected
  // empties TestDir()).
  const std::string dir = ::mb::testing::FreshTempDir("square");
  WriteImage(dir + "/square.exr", Image(32, 32, 3));
  s.env.file = dir + "/square.exr";
  ExpectRejected(s, "not a lat-long environment");
}

TEST(RenderTest, RejectsBadSensorAndOutputSettings) {
  Scene s = BaseScene(64);
  s.sensor.exposure_times_s = {0.1, -1.0};
  ExpectRejected(s, "sensor.exposure_times_s");
  s = BaseScene(64);
  s.render.supersample = 0;
  ExpectRejected(s, "render.supersample");
  s = BaseScene(64);
  s.sensor.bits = 16;
  ExpectRejected(s, "cannot hold 16-bit", "photo.jpg");
  s.sensor.bits = 8;
  ExpectRejected(s, "cannot hold 8-bit", "photo.exr");
  ExpectRejected(s, "unknown image extension", "photo.bmpx");
  s = BaseScene(64);
  s.background.kind = BackgroundKind::kImage;
  s.background.file = "/nonexistent/bg.png";
  ExpectRejected(s, "background.file");
}

TEST(RenderTest, RefusesToOverwriteInputs) {
  const std::string dir = TestDir();
  const std::string env_path = dir + "/env.exr";
  WriteImage(env_path, Image(64, 32, 3));
  Scene s = BaseScene(64);
  s.env.source = EnvSource::kFile;
  s.env.file = env_path;
  const RenderResult r = Render(s);
  try {
    WriteRender(s, r, env_path);
    ADD_FAILURE() << "overwrote the environment";
  } catch (const OutputError& e) {
    EXPECT_NE(std::string(e.what()).find("would overwrite an input"), std::string::npos);
  }
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), 1);
}

}  // namespace
}  // namespace mb::synth
