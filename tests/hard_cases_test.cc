// Numerical stability on the hard cases (issue 8). Each test can fail; each
// tolerance is a named constant with its reason. Where a case exercises a
// module that is still being worked on and fails for a bug of that module, the
// test says so in a "KNOWN FAILURE" comment and keeps its assertion.
//
// Where float (32-bit) is used on the way from a photo to a map (the rest is
// double):
//  - pixel values: mb::Image stores float radiance (core/image.h); a
//    direction-coded value in float is exact to ~1e-7, i.e. 1e-5 degrees;
//  - bilinear weights: the fractional sample position is converted to float
//    after the integer part is subtracted in double (mapgen/unwrap.cc,
//    SampleBilinear), so it is exact to 6e-8 px at any image size;
//  - the adaptive filter's sum of sub-samples and the density channel
//    (mapgen/unwrap.cc);
//  - maps written as EXR half (the default --format exr): 11 significant bits,
//    a relative radiance error up to 2^-11 and about 0.015 degrees of
//    direction-code quantisation (core/image_io_test.cc checks the bits).
// Sample positions, directions, camera and ball geometry are double; the
// coordinate-coded tests below check that they stay accurate to 1e-4 px even
// where the photo coordinates are large (a ball of radius 5000 px).

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <random>
#include <sstream>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "calibrate/cone_fit.h"
#include "capture/detect.h"
#include "core/camera.h"
#include "core/error.h"
#include "core/frames.h"
#include "core/image_io.h"
#include "core/mirror_ball.h"
#include "core/outline.h"
#include "mapgen/projection.h"
#include "mapgen/unwrap.h"
#include "pipeline/calibrate_job.h"
#include "synth/render.h"
#include "synth/scene.h"
#include "synth/sensor.h"
#include "tests/cli_runner.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
constexpr double kDeg = M_PI / 180.0;

double AngleBetween(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

// A test name from a case name (letters, digits and underscores only).
std::string SafeName(std::string s) {
  for (char& ch : s)
    if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
  return s;
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(v.begin(), v.end());
  return v[static_cast<size_t>(q * (v.size() - 1))];
}

// ---------------------------------------------------------------------------
// An independent forward map in long double: the photo position (distortion-
// free pinhole) at which the ball shows a direction, by bisection on
// g(theta) = 2 theta - asin(eps sin theta) = pi - alpha (docs/conventions.md, mirror geometry),
// not by core's Newton solve. False in the blind cone.
bool ReferencePhotoPosition(const Camera& cam, const Eigen::Vector3d& axis_in, double eps,
                            const Eigen::Vector3d& dir_in_cam, Eigen::Vector2d* px) {
  using L = long double;
  const Eigen::Vector3d a = axis_in.normalized();
  const Eigen::Vector3d d = dir_in_cam.normalized();
  const L ax = a.x(), ay = a.y(), az = a.z(), dx = d.x(), dy = d.y(), dz = d.z();
  const L cx = dy * az - dz * ay, cy = dz * ax - dx * az, cz = dx * ay - dy * ax;
  const L sin_alpha = std::sqrt(cx * cx + cy * cy + cz * cz);
  const L alpha = std::atan2(sin_alpha, dx * ax + dy * ay + dz * az);
  const L gamma = std::asin(static_cast<L>(eps));
  if (alpha < gamma) return false;
  const L pi = 3.141592653589793238462643383279502884L;
  const L target = pi - alpha;
  L lo = 0, hi = pi / 2;
  for (int i = 0; i < 200; ++i) {
    const L mid = 0.5L * (lo + hi);
    const L g = 2 * mid - std::asin(static_cast<L>(eps) * std::sin(mid));
    (g < target ? lo : hi) = mid;
  }
  const L theta = 0.5L * (lo + hi);
  const L beta = std::asin(static_cast<L>(eps) * std::sin(theta));
  // e: unit vector perpendicular to a towards d (any perpendicular at alpha = pi).
  L ex = dx - (dx * ax + dy * ay + dz * az) * ax;
  L ey = dy - (dx * ax + dy * ay + dz * az) * ay;
  L ez = dz - (dx * ax + dy * ay + dz * az) * az;
  L en = std::sqrt(ex * ex + ey * ey + ez * ez);
  if (!(en > 1e-300L)) {
    const Eigen::Vector3d o = a.unitOrthogonal();
    ex = o.x(), ey = o.y(), ez = o.z(), en = 1;
  }
  const L rx = std::cos(beta) * ax + std::sin(beta) * ex / en;
  const L ry = std::cos(beta) * ay + std::sin(beta) * ey / en;
  const L rz = std::cos(beta) * az + std::sin(beta) * ez / en;
  if (!(rz > 0)) return false;
  *px = Eigen::Vector2d(static_cast<double>(cam.fx() * (rx / rz) + cam.cx()),
                        static_cast<double>(cam.fy() * (ry / rz) + cam.cy()));
  return true;
}

// A photo that stores its own pixel coordinates (x - x_ref, y - y_ref, 0),
// so that a bilinear sample returns the sample position (a linear function is
// interpolated exactly). The offsets keep the float values small.
Image CoordinatePhoto(int w, int h, const Eigen::Vector2d& ref) {
  Image photo(w, h, 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      photo.at(x, y, 0) = static_cast<float>(x - ref.x());
      photo.at(x, y, 1) = static_cast<float>(y - ref.y());
    }
  return photo;
}

// The map's colour read as a photo position (see CoordinatePhoto).
Eigen::Vector2d SampledPosition(const Image& map, int x, int y, const Eigen::Vector2d& ref) {
  return Eigen::Vector2d(map.at(x, y, 0) + ref.x(), map.at(x, y, 1) + ref.y());
}

// Float values of magnitude <= 256 are rounded to 1.5e-5 px; the double
// geometry is good to ~1e-9 px. 1e-4 px is therefore several float roundings,
// and it is reached by float32 arithmetic on photo coordinates of ~5000 px
// (rounding up to 2.4e-4 px) - which docs/conventions.md, mirror geometry asks to rule out.
constexpr double kSamplePositionTolPx = 1e-4;

// A "map" whose pixels are chosen directions (one row), to send exactly the
// directions a test wants through the resampler.
class DirectionListProjection final : public MapProjection {
 public:
  explicit DirectionListProjection(std::vector<Eigen::Vector3d> dirs_in_world)
      : dirs_(std::move(dirs_in_world)) {}
  MapType type() const override { return MapType::kLatLong; }
  int width() const override { return static_cast<int>(dirs_.size()); }
  int height() const override { return 1; }
  bool DirFromPixel(const Eigen::Vector2d& px, Eigen::Vector3d* dir) const override {
    // Only the pixel centres hold a direction (no footprint, no solid angle).
    if (px.y() != 0.0 || px.x() != std::floor(px.x()) || px.x() < 0 || px.x() >= width())
      return false;
    *dir = dirs_[static_cast<size_t>(px.x())];
    return true;
  }
  Eigen::Vector2d PixelFromDir(const Eigen::Vector3d&) const override {
    return Eigen::Vector2d::Zero();
  }

 private:
  std::vector<Eigen::Vector3d> dirs_;
};

struct PositionCase {
  const char* name;
  double radius_px;  // image radius of the ball's outline
  double eps;
  // The photo is a crop of the camera's frame: its top-left pixel, relative
  // to the image of the ball's centre, and its size.
  Eigen::Vector2d crop_offset_px;
  int crop_w, crop_h;
};

class SamplePositionTest : public ::testing::TestWithParam<PositionCase> {};

// Directions seen at a grid of photo positions (and in the last 1e-3 of the
// rim) are resampled from a coordinate-coded photo: each must be sampled where
// the long-double forward map says the ball shows it. The resampler adds no
// error of its own, for tiny and huge balls, near-orthographic to very close.
TEST_P(SamplePositionTest, BilinearSamplesLandOnTheExactForwardMap) {
  const PositionCase c = GetParam();
  const double f = c.radius_px / std::tan(std::asin(c.eps));
  // The ball 3 degrees off axis; the crop placed relative to its image.
  const Eigen::Vector3d axis(std::sin(3 * kDeg), 0.0, std::cos(3 * kDeg));
  const Eigen::Vector2d ball_px(f * std::tan(3 * kDeg), 0.0);  // from the principal point
  const Eigen::Vector2d origin = ball_px + c.crop_offset_px;   // the crop's pixel (0, 0)
  const Camera cam(c.crop_w, c.crop_h, f, f, -origin.x(), -origin.y());
  const MirrorBall ball(axis, c.eps);
  const Eigen::Vector2d ref(0.5 * c.crop_w, 0.5 * c.crop_h);
  const Image photo = CoordinatePhoto(c.crop_w, c.crop_h, ref);

  // Photo positions: a grid over the crop, and rays in the outermost 1e-3 of
  // the ball's disc (where the backward map is ill-conditioned).
  std::vector<Eigen::Vector2d> positions;
  const double step = std::max(c.crop_w, c.crop_h) / 60.0;
  for (double y = 0; y <= c.crop_h - 1; y += step)
    for (double x = 0; x <= c.crop_w - 1; x += step) positions.emplace_back(x, y);
  for (int k = 0; k < 2000; ++k) {
    const double rho = 1.0 - 1e-3 * (k % 100) / 100.0;
    const double phi = 2 * M_PI * k / 2000.0;
    Eigen::Vector2d px;
    if (cam.PixelFromRay(ball.RayFromDisc({rho * std::cos(phi), rho * std::sin(phi)}), &px) &&
        px.x() >= 0 && px.y() >= 0 && px.x() <= c.crop_w - 1 && px.y() <= c.crop_h - 1)
      positions.push_back(px);
  }
  std::vector<Eigen::Vector3d> dirs_in_world;
  std::vector<Eigen::Vector2d> expected;
  for (const Eigen::Vector2d& p : positions) {
    Eigen::Vector3d ray;
    ASSERT_TRUE(cam.RayFromPixel(p, &ray));
    const MirrorBall::RayHit hit = ball.ReflectRay(ray);
    if (!hit.hits_ball) continue;
    Eigen::Vector2d ref_px;
    if (!ReferencePhotoPosition(cam, axis, c.eps, hit.dir_in_cam, &ref_px)) continue;
    // Bilinear samples are clamped at the last pixel centres.
    if (ref_px.x() < 0 || ref_px.y() < 0 || ref_px.x() > c.crop_w - 1 || ref_px.y() > c.crop_h - 1)
      continue;
    dirs_in_world.push_back(WorldFromCam() * hit.dir_in_cam);
    expected.push_back(ref_px);
  }
  ASSERT_GT(expected.size(), 200u) << c.name;
  const DirectionListProjection list(dirs_in_world);
  UnwrapOptions opt;
  opt.filter = SampleFilter::kBilinear;
  opt.rim_band_deg = 0.0;
  const Image map = UnwrapBall(photo, cam, ball, list, opt);
  double worst = 0.0;
  for (int i = 0; i < list.width(); ++i) {
    const double err = (SampledPosition(map, i, 0, ref) - expected[i]).norm();
    worst = std::max(worst, err);
    if (err > kSamplePositionTolPx) {
      ADD_FAILURE() << c.name << ": direction " << i << " sampled at "
                    << SampledPosition(map, i, 0, ref).transpose() << ", expected "
                    << expected[i].transpose();
      return;
    }
  }
  RecordProperty("worst_position_error_px", std::to_string(worst));
}

INSTANTIATE_TEST_SUITE_P(
    Radii, SamplePositionTest,
    ::testing::Values(
        // Whole balls of radius 8 and 20 px, near-orthographic and very close.
        PositionCase{"r8_eps1e-6", 8.0, 1e-6, {-9.0, -9.0}, 19, 19},
        PositionCase{"r8_eps0.9", 8.0, 0.9, {-9.0, -9.0}, 19, 19},
        PositionCase{"r20_eps0.01", 20.0, 0.01, {-21.0, -21.0}, 43, 43},
        PositionCase{"r20_eps0.5", 20.0, 0.5, {-21.0, -21.0}, 43, 43},
        // 512 x 512 crops of a ball of radius 5000 px (a 10000 px image): over
        // its rim, where photo coordinates are ~5000 px from the ball's
        // centre, and at its centre.
        PositionCase{"r5000_rim_eps0.01", 5000.0, 0.01, {4700.0, -256.0}, 512, 512},
        PositionCase{"r5000_rim_eps1e-6", 5000.0, 1e-6, {4700.0, -256.0}, 512, 512},
        PositionCase{"r5000_centre_eps0.1", 5000.0, 0.1, {-256.0, -256.0}, 512, 512}),
    [](const ::testing::TestParamInfo<PositionCase>& p) { return SafeName(p.param.name); });

// ---------------------------------------------------------------------------
// Exact special directions through the resampler.

struct SpecialCase {
  double eps;
  double off_axis_deg;
};

class SpecialDirectionsTest : public ::testing::TestWithParam<SpecialCase> {};

TEST_P(SpecialDirectionsTest, CentreBlindConeBoundaryAndRimThroughTheResampler) {
  const SpecialCase c = GetParam();
  const double radius_px = 150.0;
  const double f = radius_px / std::tan(std::asin(c.eps));
  const double off = c.off_axis_deg * kDeg;
  const Eigen::Vector3d axis(std::sin(off), 0.0, std::cos(off));
  // Frame around the ball's image.
  const double bx = f * std::tan(off);
  const int w = 400, h = 400;
  const Camera cam(w, h, f, f, 199.5 - bx, 199.5);
  const MirrorBall ball(axis, c.eps);
  const Eigen::Vector2d ref(200, 200);
  const Image photo = CoordinatePhoto(w, h, ref);
  const double gamma = std::asin(c.eps);
  const Eigen::Vector3d e = ball.e2();  // perpendicular to the axis
  auto at_angle = [&](double alpha) {
    return Eigen::Vector3d(std::cos(alpha) * axis + std::sin(alpha) * e);
  };
  const std::vector<Eigen::Vector3d> dirs_in_cam = {
      -axis,                        // 0: alpha = pi, back at the camera: the ball's centre
      at_angle(M_PI - 1e-12),       // 1: a hair off the centre
      at_angle(gamma),              // 2: exactly the blind-cone boundary: the rim
      at_angle(gamma - 1e-9),       // 3: just inside the blind cone (beyond round-off)
      axis,                         // 4: straight behind the ball
      at_angle(gamma + 1 * kDeg),   // 5: inside the 2-degree rim band
      at_angle(gamma + 30 * kDeg),  // 6: an ordinary direction
  };
  std::vector<Eigen::Vector3d> dirs;
  for (const auto& d : dirs_in_cam) dirs.push_back(WorldFromCam() * d);
  const DirectionListProjection list(dirs);
  UnwrapOptions opt;
  opt.filter = SampleFilter::kBilinear;
  opt.rim_band_deg = 2.0;
  const Image map = UnwrapBall(photo, cam, ball, list, opt);

  auto expect_sample_at = [&](int i, const Eigen::Vector3d& ray, float alpha) {
    Eigen::Vector2d px;
    ASSERT_TRUE(cam.PixelFromRay(ray, &px));
    EXPECT_NEAR((SampledPosition(map, i, 0, ref) - px).norm(), 0.0, kSamplePositionTolPx)
        << "direction " << i << " at eps " << c.eps;
    EXPECT_EQ(map.at(i, 0, 3), alpha) << "direction " << i;
  };
  // The centre shows the camera: sampled at the image of the ball's axis (not
  // the ellipse's centre, which differs off axis).
  expect_sample_at(0, axis, 1.0f);
  expect_sample_at(1, axis, 1.0f);
  // The boundary is the rim: the tangent ray, in the rim band (A = 0, colour
  // still written).
  expect_sample_at(2, std::cos(gamma) * axis + std::sin(gamma) * e, 0.0f);
  for (int i : {3, 4}) {
    EXPECT_EQ(map.at(i, 0, 3), 0.0f) << "blind cone " << i;
    EXPECT_EQ(map.at(i, 0, 0), 0.0f) << "blind cone " << i;
    EXPECT_EQ(map.at(i, 0, 1), 0.0f) << "blind cone " << i;
  }
  EXPECT_EQ(map.at(5, 0, 3), 0.0f) << "rim band";
  EXPECT_EQ(map.at(6, 0, 3), 1.0f);
  for (int i : {5, 6}) {
    Eigen::Vector2d px;
    ASSERT_TRUE(ReferencePhotoPosition(cam, axis, c.eps, dirs_in_cam[i], &px));
    EXPECT_NEAR((SampledPosition(map, i, 0, ref) - px).norm(), 0.0, kSamplePositionTolPx) << i;
  }
}

std::string SpecialName(const ::testing::TestParamInfo<SpecialCase>& p) {
  return SafeName("eps" + std::to_string(p.param.eps) + "_off" +
                  std::to_string(static_cast<int>(p.param.off_axis_deg)) + "deg");
}

INSTANTIATE_TEST_SUITE_P(Distances, SpecialDirectionsTest,
                         ::testing::Values(SpecialCase{1e-6, 0.0}, SpecialCase{1e-6, 20.0},
                                           SpecialCase{0.1, 20.0}, SpecialCase{0.9, 10.0}),
                         SpecialName);

// ---------------------------------------------------------------------------
// Photo pixels exactly on the outline ellipse (core/outline.h): in the corner
// of a 120-degree lens, where the outline is strongly elliptical, and behind
// a long telephoto lens (focal length 1000 image widths, the largest the
// camera model accepts), from near-orthographic to close.

struct OutlineCase {
  const char* name;
  int width, height;
  double focal_px;
  Eigen::Vector2d ball_px;  // image of the ball's centre
  double eps;
};

class OutlinePixelsTest : public ::testing::TestWithParam<OutlineCase> {};

// The outline ellipse is the cone's image to this accuracy (px): it is
// computed in closed form, so only round-off is allowed, and the outline is
// used where 0.01 px matters (the orthographic mapping's radius, rim-band
// widths, detection comparisons at the 0.05 px target).
constexpr double kOutlineTolPx = 1e-6;

TEST_P(OutlinePixelsTest, PixelsOnTheOutlineReflectGrazingAndMapBack) {
  const OutlineCase c = GetParam();
  const Camera cam(c.width, c.height, c.focal_px, c.focal_px, 0.5 * (c.width - 1),
                   0.5 * (c.height - 1));
  Eigen::Vector3d centre_ray;
  ASSERT_TRUE(cam.RayFromPixel(c.ball_px, &centre_ray));
  const MirrorBall ball(centre_ray, c.eps);
  const auto ellipse = OutlineEllipse(cam, ball);
  ASSERT_TRUE(ellipse.has_value());
  const double gamma = ball.angular_radius_rad();
  const Eigen::Vector3d& a = ball.axis_in_cam();
  const double t = ellipse->angle_deg * kDeg;
  const Eigen::Vector2d u(std::cos(t), std::sin(t)), v(-std::sin(t), std::cos(t));
  double worst_px = 0;
  for (int k = 0; k < 360; ++k) {
    const double phi = 2 * M_PI * k / 360;
    const Eigen::Vector2d px = ellipse->center_px + ellipse->semi_major_px * std::cos(phi) * u +
                               ellipse->semi_minor_px * std::sin(phi) * v;
    Eigen::Vector3d ray;
    ASSERT_TRUE(cam.RayFromPixel(px, &ray));
    // The true outline point at this azimuth about the axis: the tangent ray
    // in the plane of the axis and this pixel's ray.
    const Eigen::Vector3d perp = (ray - ray.dot(a) * a).normalized();
    Eigen::Vector2d on_cone;
    ASSERT_TRUE(cam.PixelFromRay(std::cos(gamma) * a + std::sin(gamma) * perp, &on_cone));
    worst_px = std::max(worst_px, (on_cone - px).norm());
    EXPECT_LE((on_cone - px).norm(), kOutlineTolPx) << c.name << " k " << k;

    // How far the pixel's ray is from the cone (radians, positive outside).
    const double delta = AngleBetween(ray, a) - gamma;
    const MirrorBall::RayHit hit = ball.ReflectRay(ray);
    if (!hit.hits_ball) {
      EXPECT_GT(delta, -1e-15) << c.name << ": a ray inside the outline must hit";
      continue;
    }
    // A ray |delta| inside the outline reflects 2 sqrt(2 |delta| / eps) away
    // from grazing (docs/conventions.md: the rim is ill-conditioned), with 1e-15 rad of
    // round-off in the ray itself.
    const double tol = 2.0 * std::sqrt(2.0 * (std::abs(delta) + 1e-15) / c.eps) * 1.01 + 1e-12;
    EXPECT_LE(AngleBetween(hit.dir_in_cam, ray), tol) << c.name << " k " << k;
    // The reflected (grazing) direction maps back onto the same pixel: the
    // forward map is well conditioned at the rim (slope 2), so the pixel ->
    // direction -> pixel round trip holds to round-off (core's tolerance).
    const MirrorBall::DirView view = ball.ViewDirection(hit.dir_in_cam);
    ASSERT_EQ(view.visibility, Visibility::kVisible) << c.name << " k " << k;
    Eigen::Vector2d back;
    ASSERT_TRUE(cam.PixelFromRay(view.ray_in_cam, &back));
    constexpr double kRoundTripTolPx = 1e-7;  // core/mirror_ball_test.cc
    EXPECT_LE((back - px).norm(), kRoundTripTolPx) << c.name << " k " << k;
  }
  RecordProperty("worst_outline_error_px", std::to_string(worst_px));
}

INSTANTIATE_TEST_SUITE_P(
    Lenses, OutlinePixelsTest,
    ::testing::Values(
        // 120-degree lens (f = 346 px), ball centre near the top-right corner.
        OutlineCase{"wide_corner_eps1e-6", 1200, 900, 346.41, {1100.0, 90.0}, 1e-6},
        OutlineCase{"wide_corner_eps0.02", 1200, 900, 346.41, {1100.0, 90.0}, 0.02},
        OutlineCase{"wide_corner_eps0.3", 1200, 900, 346.41, {1100.0, 90.0}, 0.3},
        // Telephoto, f = 1000 image widths: balls of radius 4 px at eps 1e-6
        // and 100 px at eps 2.5e-5.
        // At 9c890dc OutlineEllipse built the conic from a a^T - (1 - eps^2)
        // I, whose O(eps^2) part cancels against O(1) terms: 2.6e-4 px off at
        // eps 1e-6; it is now in closed form (core/outline.cc).
        OutlineCase{"telephoto_eps1e-6", 4000, 3000, 4e6, {2500.0, 1000.0}, 1e-6},
        OutlineCase{"telephoto_eps2.5e-5", 4000, 3000, 4e6, {2500.0, 1000.0}, 2.5e-5}),
    [](const ::testing::TestParamInfo<OutlineCase>& p) { return SafeName(p.param.name); });

// ---------------------------------------------------------------------------
// End to end against the renderer (its own ray tracing, synth/render.h) from
// D/r = 2000 to 1.11: direction-coded photos unwrapped with the true geometry
// decode to the true directions.

struct RenderedDirections {
  synth::Scene scene;
  Image photo;  // linear float
};

synth::Scene DirectionScene(int w, int h, double f, const Eigen::Vector2d& principal,
                            const Eigen::Vector3d& center_in_cam) {
  synth::Scene s;
  s.image.width_px = w;
  s.image.height_px = h;
  s.camera.fx_px = s.camera.fy_px = f;
  s.camera.cx_px = principal.x();
  s.camera.cy_px = principal.y();
  s.ball.center_in_cam = center_in_cam;
  s.ball.radius = 1.0;
  s.env.source = synth::EnvSource::kDirection;
  s.background.kind = synth::BackgroundKind::kConstant;
  s.sensor.bits = 32;
  s.render.supersample = 2;
  return s;
}

Image RenderRadiance(const synth::Scene& s) {
  synth::RenderOptions ro;
  ro.threads = 2;
  return synth::Render(s, ro).radiance;
}

struct Misregistration {
  double median_deg = 0, p95_deg = 0, max_deg = 0;
  int count = 0;
};

// Decoded direction errors of a lat-long unwrapped from a direction-coded
// photo, over the map pixels with A = 1 outside `exclude_deg` of the truth's
// blind cone.
Misregistration MeasureMisregistration(const Image& map, const LatLongProjection& latlong,
                                       const MirrorBall& truth, double exclude_deg) {
  const Eigen::Vector3d axis_in_world = WorldFromCam() * truth.axis_in_cam();
  std::vector<double> errors;
  for (int y = 0; y < map.height; ++y)
    for (int x = 0; x < map.width; ++x) {
      if (map.at(x, y, 3) != 1.0f) continue;
      Eigen::Vector3d dir;
      latlong.DirFromPixel({double(x), double(y)}, &dir);
      if (AngleBetween(dir, axis_in_world) < truth.angular_radius_rad() + exclude_deg * kDeg)
        continue;
      const Eigen::Vector3d coded(2.0 * map.at(x, y, 0) - 1.0, 2.0 * map.at(x, y, 1) - 1.0,
                                  2.0 * map.at(x, y, 2) - 1.0);
      errors.push_back(AngleBetween(coded, dir) / kDeg);
    }
  Misregistration m;
  m.count = static_cast<int>(errors.size());
  m.median_deg = Percentile(errors, 0.5);
  m.p95_deg = Percentile(errors, 0.95);
  m.max_deg = Percentile(errors, 1.0);
  return m;
}

// Issue targets for the maps (mapgen): median <= 0.05 deg, 95th percentile
// <= 0.25 deg outside a 3-degree rim band.
constexpr double kMedianTargetDeg = 0.05;
constexpr double kP95TargetDeg = 0.25;
constexpr double kRimBandDeg = 3.0;

class ExtremeDistanceTest : public ::testing::TestWithParam<double> {};

TEST_P(ExtremeDistanceTest, DirectionCodedRenderUnwrapsToTheTrueDirections) {
  const double eps = GetParam();
  // The targets' conditions: a ball of image radius 300 px (filling most of a
  // 640 x 640 photo, 2 degrees off axis) into a 1024 x 512 lat-long.
  const double radius_px = 300.0;
  const double f = radius_px / std::tan(std::asin(eps));
  const double off = 2.0 * kDeg;
  const double d = 1.0 / eps;
  const Eigen::Vector3d centre = d * Eigen::Vector3d(std::sin(off), 0.0, std::cos(off));
  const double bx = f * std::tan(off);
  const synth::Scene s = DirectionScene(640, 640, f, {319.5 - bx, 319.5}, centre);
  const Image photo = RenderRadiance(s);
  const Camera cam = synth::MakeCamera(s);
  const MirrorBall ball(centre, eps);
  const LatLongProjection latlong(1024, 512);
  UnwrapOptions opt;
  opt.filter = SampleFilter::kBilinear;
  opt.rim_band_deg = kRimBandDeg;
  const Image map = UnwrapBall(photo, cam, ball, latlong, opt);
  const Misregistration m = MeasureMisregistration(map, latlong, ball, kRimBandDeg);
  RecordProperty("median_deg", std::to_string(m.median_deg));
  RecordProperty("p95_deg", std::to_string(m.p95_deg));
  ASSERT_GT(m.count, 100000) << eps;
  EXPECT_LE(m.median_deg, kMedianTargetDeg) << "eps " << eps;
  EXPECT_LE(m.p95_deg, kP95TargetDeg) << "eps " << eps;
}

std::string DistanceName(const ::testing::TestParamInfo<double>& p) {
  const char* names[] = {"dr2000", "dr100", "dr2", "dr1_11"};
  return names[p.index];
}

// The renderer's camera accepts focal lengths up to 1000 image sides
// (Camera::ValidationError), so a 300 px ball in a 640 px photo is at most
// ~2100 radii away; smaller eps are covered by the geometry tests above.
INSTANTIATE_TEST_SUITE_P(Distances, ExtremeDistanceTest, ::testing::Values(5e-4, 0.01, 0.5, 0.9),
                         DistanceName);

// The orthographic limit: at eps -> 0 the exact mapping becomes the
// orthographic one (docs/conventions.md, mirror geometry), end to end on one photo of a
// centred ball (the orthographic mapping assumes the view along the optical
// axis).
TEST(OrthographicLimitTest, ExactAndOrthographicMapsAgreeAtEps5e4) {
  const double eps = 5e-4;  // the smallest the renderer's camera allows here
  const double radius_px = 110.0;
  const double f = radius_px / std::tan(std::asin(eps));
  const synth::Scene s = DirectionScene(256, 256, f, {127.5, 127.5}, {0.0, 0.0, 1.0 / eps});
  const Image photo = RenderRadiance(s);
  const Camera cam = synth::MakeCamera(s);
  const MirrorBall ball(Eigen::Vector3d::UnitZ(), eps);
  const LatLongProjection latlong(512, 256);
  UnwrapOptions opt;
  opt.filter = SampleFilter::kBilinear;
  opt.rim_band_deg = kRimBandDeg;
  const Image exact = UnwrapBall(photo, cam, ball, latlong, opt);
  opt.mapping = BallMapping::kOrthographic;
  const Image ortho = UnwrapBall(photo, cam, ball, latlong, opt);
  // The two sample the photo at positions eps * radius_px apart at most (the
  // term asin(eps sin theta)); the coded direction changes by at most
  // 2 / (R cos theta) radians per px, cos theta >= sin(rim band / 2) outside
  // the rim band. Plus the float code's round-off.
  const double cos_theta_min = std::sin(0.5 * kRimBandDeg * kDeg);
  const double tol_rad = eps * radius_px * 2.0 / (radius_px * cos_theta_min) + 1e-6;
  double worst = 0;
  int compared = 0;
  for (int y = 0; y < exact.height; ++y)
    for (int x = 0; x < exact.width; ++x) {
      if (exact.at(x, y, 3) != 1.0f) continue;
      const Eigen::Vector3d a(2.0 * exact.at(x, y, 0) - 1, 2.0 * exact.at(x, y, 1) - 1,
                              2.0 * exact.at(x, y, 2) - 1);
      const Eigen::Vector3d b(2.0 * ortho.at(x, y, 0) - 1, 2.0 * ortho.at(x, y, 1) - 1,
                              2.0 * ortho.at(x, y, 2) - 1);
      worst = std::max(worst, AngleBetween(a, b));
      ++compared;
    }
  RecordProperty("worst_difference_rad", std::to_string(worst));
  ASSERT_GT(compared, 50000);
  EXPECT_LE(worst, tol_rad);
}

// A crop of a ball of radius 5000 px, rendered: the renderer and the
// resampler agree at photo coordinates ~5000 px from the ball's centre.
TEST(LargeBallTest, CropOfARadius5000BallUnwrapsToTheTrueDirections) {
  const double eps = 0.05;
  const double radius_px = 5000.0;
  const double f = radius_px / std::tan(std::asin(eps));
  // A 200 x 600 crop from 4820 px right of the ball's centre (its outline at
  // 5000 px) to beyond the rim.
  const synth::Scene s = DirectionScene(200, 600, f, {-4820.0, 299.5}, {0.0, 0.0, 1.0 / eps});
  const Image photo = RenderRadiance(s);
  const Camera cam = synth::MakeCamera(s);
  const MirrorBall ball(Eigen::Vector3d::UnitZ(), eps);
  // The crop shows a band of directions from ~28 degrees of the blind cone to
  // its edge, 7 degrees wide in azimuth; a fine lat-long resolves it.
  const LatLongProjection latlong(1536, 768);
  UnwrapOptions opt;
  opt.filter = SampleFilter::kBilinear;
  opt.rim_band_deg = kRimBandDeg;
  const Image map = UnwrapBall(photo, cam, ball, latlong, opt);
  const Misregistration m = MeasureMisregistration(map, latlong, ball, kRimBandDeg);
  RecordProperty("median_deg", std::to_string(m.median_deg));
  ASSERT_GT(m.count, 1000);
  EXPECT_LE(m.median_deg, kMedianTargetDeg);
  EXPECT_LE(m.p95_deg, kP95TargetDeg);
}

// Balls of radius 8 and 20 px: each photo pixel spans 2 / R radians at the
// centre of the ball, 14 and 6 degrees. The resampler interpolates the coded
// directions; it may not add errors beyond a tenth of that pixel angle.
TEST(SmallBallTest, TinyBallsUnwrapWithinTheirPixelResolution) {
  for (double radius_px : {8.0, 20.0}) {
    const double eps = 0.1;
    const double f = radius_px / std::tan(std::asin(eps));
    const int size = static_cast<int>(2 * radius_px + 8);
    const double c = 0.5 * (size - 1);
    const synth::Scene s = DirectionScene(size, size, f, {c, c}, {0.0, 0.0, 10.0});
    const Image photo = RenderRadiance(s);
    const MirrorBall ball(Eigen::Vector3d::UnitZ(), eps);
    const LatLongProjection latlong(128, 64);
    UnwrapOptions opt;
    opt.filter = SampleFilter::kBilinear;
    opt.rim_band_deg = kRimBandDeg;
    const Image map = UnwrapBall(photo, synth::MakeCamera(s), ball, latlong, opt);
    // Directions seen in the outer photo pixel ring mix the ball with the
    // background (at 8 px that ring is 40 degrees of directions): compare
    // where the disc radius is below 1 - 1.5 / R.
    double theta_max;
    const double rho_max = 1.0 - 1.5 / radius_px;
    const double alpha_min = ReflectionAngleFromIncidence(std::asin(rho_max), eps);
    ASSERT_TRUE(IncidenceFromReflectionAngle(alpha_min, eps, &theta_max));
    const Misregistration m =
        MeasureMisregistration(map, latlong, ball, (alpha_min - ball.angular_radius_rad()) / kDeg);
    const double pixel_angle_deg = 2.0 / radius_px / kDeg;
    RecordProperty("median_deg_r" + std::to_string(int(radius_px)), std::to_string(m.median_deg));
    ASSERT_GT(m.count, 500) << radius_px;
    EXPECT_LE(m.median_deg, 0.1 * pixel_angle_deg) << "radius " << radius_px;
  }
}

// ---------------------------------------------------------------------------
// Detection and fit on hard photos, against the truth. The property checked
// everywhere: a calibration reported as good is good - its axis and eps are
// within 4 of its own sigmas of the truth (plus a floor for the renderer's
// anti-aliasing) - and the detected outline is where the truth says.

synth::Scene ChromeScene(int w, int h, double hfov_deg, const Eigen::Vector2d& center_px,
                         double radius_px, uint64_t seed) {
  synth::Scene s;
  s.image.width_px = w;
  s.image.height_px = h;
  const double f = synth::FocalFromHorizontalFov(w, hfov_deg);
  s.camera.fx_px = s.camera.fy_px = f;
  s.camera.cx_px = (w - 1) / 2.0;
  s.camera.cy_px = (h - 1) / 2.0;
  const double eps = std::sin(std::atan(radius_px / f));
  s.ball.radius = 1.0;
  s.ball.center_in_cam = synth::BallCenterFromPixel(s, center_px, 1.0 / eps, 1.0);
  s.reflectance.model = synth::ReflectanceModel::kFresnel;
  s.env.source = synth::EnvSource::kSky;
  s.background.kind = synth::BackgroundKind::kConstant;
  s.background.rgb = Eigen::Vector3d::Constant(0.05);
  s.sensor.gain = 0.8;
  s.sensor.noise.photons_at_full_scale = 2000.0;
  s.sensor.noise.read_sigma = 0.002;
  s.sensor.seed = seed;
  s.sensor.bits = 8;
  s.render.supersample = 3;
  return s;
}

// The 8-bit photo, decoded to linear as ReadImage would.
Image RenderPhoto8(const synth::Scene& s) {
  synth::RenderOptions ro;
  ro.threads = 2;
  const synth::RenderResult r = synth::Render(s, ro);
  Image encoded = synth::EncodeFrame(r.linear_frames[0], s.sensor.response, 8);
  for (float& v : encoded.pixels) v = SrgbToLinear(v);
  encoded.encoding = Encoding::kLinear;
  return encoded;
}

struct FitErrors {
  bool found = false;
  double axis_err_deg = 0, axis_sigma_deg = 0;
  double eps_rel_err = 0, eps_sigma_rel = 0;
  double center_err_px = 0, axes_err_px = 0;
  double confidence = 0, visible_fraction = 0;
  // The scale that turns pixels into fit parameters: the focal length and
  // the truth outline's circle-equivalent radius (px).
  double focal_px = 0, radius_px = 0;
};

// Detect + fit with the true focal length (what `calibrate --focal-px` does).
FitErrors CalibrateAgainstTruth(const synth::Scene& s, const Image& photo,
                                DetectOptions detect = {}) {
  const synth::BallTruth truth = synth::ComputeBallTruth(s);
  CalibrateOptions opt;
  opt.intrinsics.focal_px = s.camera.fx_px;
  opt.intrinsics.principal_px = Eigen::Vector2d(s.camera.cx_px, s.camera.cy_px);
  opt.detect = detect;
  FitErrors e;
  PhotoCalibration cal;
  try {
    cal = CalibratePhoto(photo, "render", ExifFocal{}, opt);
  } catch (const OutcomeError& error) {
    // No ball (exit 3) or no fit (exit 1): a reported outcome.
    EXPECT_TRUE(error.exit_status() == kExitNoBall || error.exit_status() == kExitFailure)
        << error.what();
    return e;
  }
  e.found = true;
  const BallCalibration& b = cal.calibration.balls[0];
  e.axis_err_deg = AngleBetween(b.axis_in_cam, truth.axis_in_cam) / kDeg;
  e.axis_sigma_deg = b.axis_sigma_deg;
  e.eps_rel_err = b.eps / truth.eps - 1.0;
  e.eps_sigma_rel = b.eps_sigma_rel;
  if (truth.outline_ellipse) {
    const Ellipse& t = *truth.outline_ellipse;
    const Ellipse& d = cal.detection.ellipse;
    e.center_err_px = (d.center_px - t.center_px).norm();
    e.axes_err_px = std::max(std::abs(d.semi_major_px - t.semi_major_px),
                             std::abs(d.semi_minor_px - t.semi_minor_px));
  }
  e.confidence = cal.detection.confidence;
  e.visible_fraction = cal.detection.visible_fraction;
  e.focal_px = s.camera.fx_px;
  e.radius_px = truth.outline_ellipse ? truth.outline_ellipse->EquivalentRadius()
                                      : s.camera.fx_px * std::tan(std::asin(truth.eps));
  return e;
}

constexpr double kHonestSigmas = 4.0;

// A calibration is wrong when its error exceeds both 4 of its own sigmas and
// the project's detection target for that kind of photo (`target_px`, below):
// edge points carry errors the covariance does not know about (anti-aliasing,
// highlights, correlated along the outline), so an error within the target is
// not "wrong" whatever the sigma says. Pixels become parameters through the
// focal length (axis: the outline moves by at least f px per radian) and the
// outline's radius (eps: relative change = relative change of the radius).
void ExpectHonest(const FitErrors& e, const char* what, double target_px) {
  if (!e.found) return;
  const double axis_floor_deg = target_px / e.focal_px / kDeg;
  const double eps_floor_rel = target_px / e.radius_px;
  EXPECT_LE(e.axis_err_deg, kHonestSigmas * e.axis_sigma_deg + axis_floor_deg)
      << what << ": axis error " << e.axis_err_deg << " deg, sigma " << e.axis_sigma_deg;
  EXPECT_LE(std::abs(e.eps_rel_err), kHonestSigmas * e.eps_sigma_rel + eps_floor_rel)
      << what << ": eps error " << e.eps_rel_err << ", sigma " << e.eps_sigma_rel;
}

void Record(const FitErrors& e) {
  ::testing::Test::RecordProperty("found", e.found ? "yes" : "no");
  ::testing::Test::RecordProperty("axis_err_deg", std::to_string(e.axis_err_deg));
  ::testing::Test::RecordProperty("axis_sigma_deg", std::to_string(e.axis_sigma_deg));
  ::testing::Test::RecordProperty("eps_rel_err", std::to_string(e.eps_rel_err));
  ::testing::Test::RecordProperty("eps_sigma_rel", std::to_string(e.eps_sigma_rel));
  ::testing::Test::RecordProperty("center_err_px", std::to_string(e.center_err_px));
  ::testing::Test::RecordProperty("axes_err_px", std::to_string(e.axes_err_px));
  ::testing::Test::RecordProperty("confidence", std::to_string(e.confidence));
}

// Detection targets of issue 4 (photo px) for partial outlines and small
// balls; they apply to the hard cases too.
constexpr double kPartialOutlineTolPx = 0.2;
constexpr double kSmallBallTolPx = 0.3;

TEST(HardPhotoTest, BallInTheCornerOfA120DegreeLens) {
  // The ball's centre at (650, 140); its outline (82 x 50 px, axis ratio
  // 1.65) reaches to 730 px and 88 px from the corner's edges.
  const synth::Scene s = ChromeScene(800, 600, 120.0, {650.0, 140.0}, 30.0, 21);
  const synth::BallTruth truth = synth::ComputeBallTruth(s);
  ASSERT_TRUE(truth.outline_ellipse.has_value());
  ASSERT_GT(truth.outline_ellipse->semi_major_px / truth.outline_ellipse->semi_minor_px, 1.4);
  const FitErrors e = CalibrateAgainstTruth(s, RenderPhoto8(s));
  Record(e);
  ASSERT_TRUE(e.found);
  EXPECT_LE(e.center_err_px, kPartialOutlineTolPx);
  EXPECT_LE(e.axes_err_px, kPartialOutlineTolPx);
  ExpectHonest(e, "120-degree corner", kPartialOutlineTolPx);
}

// KNOWN FAILURE at 9c890dc (capture/detect): with less than 35 % of the
// outline visible the detector fits a circle (DetectOptions::
// min_arc_for_ellipse); on this ball, 35 degrees off axis (outline 207 x 176
// px), the circle's centre is 49 px from the truth, reported with confidence
// 0.79. The calibration from the same edge points (the cone fit with known
// intrinsics) is right. The assertion stays: a confident outline is a right one.
TEST(HardPhotoTest, ThirtyPercentOfTheOutlineVisible) {
  // The image of the ball's centre 0.59 radii beyond the right edge: about
  // 30 % of the outline in the frame.
  const double r = 150.0;
  const synth::Scene s = ChromeScene(640, 480, 50.0, {639.5 + 0.59 * r, 240.0}, r, 22);
  const FitErrors e = CalibrateAgainstTruth(s, RenderPhoto8(s));
  Record(e);
  if (!e.found) return;  // not finding it is a reported outcome
  EXPECT_NEAR(e.visible_fraction, 0.3, 0.06);
  ExpectHonest(e, "30 % of the outline", kPartialOutlineTolPx);
  // A partial outline may be less accurate; 4x the partial-outline target is
  // still an outline, 49 px is not.
  constexpr double kConfident = 0.5;
  if (e.confidence > kConfident) {
    EXPECT_LE(e.center_err_px, 4 * kPartialOutlineTolPx) << "confident but wrong";
    EXPECT_LE(e.axes_err_px, 4 * kPartialOutlineTolPx) << "confident but wrong";
  }
}

TEST(HardPhotoTest, FivePercentNoise) {
  synth::Scene s = ChromeScene(640, 480, 50.0, {330.0, 230.0}, 120.0, 23);
  s.sensor.noise.photons_at_full_scale = 0.0;
  s.sensor.noise.read_sigma = 0.05;  // 5 % of full scale, per pixel and channel
  const FitErrors e = CalibrateAgainstTruth(s, RenderPhoto8(s));
  Record(e);
  ASSERT_TRUE(e.found);
  // 5 % noise on a 120 px ball's edge (contrast ~0.5 of full scale): ~0.1 px
  // per edge point, 0.01 px on the centre from ~750 points; the partial-
  // outline target leaves room for the blur the noise forces on the edges.
  EXPECT_LE(e.center_err_px, kPartialOutlineTolPx);
  EXPECT_LE(e.axes_err_px, kPartialOutlineTolPx);
  ExpectHonest(e, "5 % noise", kPartialOutlineTolPx);
}

TEST(HardPhotoTest, SaturatedSunOnTheRim) {
  synth::Scene s = ChromeScene(640, 480, 50.0, {300.0, 250.0}, 110.0, 24);
  // The sun just outside the blind cone: the ball shows it in its outermost
  // ring. The rim shows directions at angle gamma from the axis (world frame:
  // away from the camera); 1 degree more puts the sun on the rim's last pixel.
  const synth::BallTruth truth = synth::ComputeBallTruth(s);
  const Eigen::Vector3d axis_world = WorldFromCam() * truth.axis_in_cam;
  const Eigen::Vector3d perp = axis_world.cross(Eigen::Vector3d::UnitX()).normalized();
  const double a = truth.angular_radius_deg * kDeg + 1.0 * kDeg;
  s.env.sky.sun_dir_in_env = std::cos(a) * axis_world + std::sin(a) * perp;
  s.env.sky.sun_diameter_deg = 2.0;
  s.env.sky.sun_rgb = Eigen::Vector3d::Constant(1e5);  // clipped at any exposure
  const Image photo = RenderPhoto8(s);
  const FitErrors e = CalibrateAgainstTruth(s, photo);
  Record(e);
  ASSERT_TRUE(e.found);
  EXPECT_LE(e.center_err_px, kPartialOutlineTolPx);
  EXPECT_LE(e.axes_err_px, kPartialOutlineTolPx);
  ExpectHonest(e, "sun on the rim", kPartialOutlineTolPx);
}

TEST(HardPhotoTest, BallOfRadius8And20Px) {
  for (double r : {8.0, 20.0}) {
    const synth::Scene s = ChromeScene(320, 240, 50.0, {150.3, 110.7}, r, 25);
    DetectOptions d;
    d.min_radius_px = std::min(6.0, r - 2.0);  // the default (16 px) would skip r = 8
    const FitErrors e = CalibrateAgainstTruth(s, RenderPhoto8(s), d);
    Record(e);
    if (r >= 20.0) {
      ASSERT_TRUE(e.found) << r;
    }
    if (!e.found) continue;  // not finding an 8 px ball is a clear, reported outcome
    // Found: the outline must be right. The 20 px target scaled by
    // sqrt(20 / r): the edge points' noise is the same, there are r / 20 as
    // many, so the fit's error grows as 1 / sqrt(r).
    EXPECT_LE(e.center_err_px, kSmallBallTolPx * std::sqrt(20.0 / r)) << r;
    EXPECT_LE(e.axes_err_px, kSmallBallTolPx * std::sqrt(20.0 / r)) << r;
    ExpectHonest(e, r < 10 ? "8 px ball" : "20 px ball", kSmallBallTolPx * std::sqrt(20.0 / r));
  }
}

// ---------------------------------------------------------------------------
// The outline-cone fit (calibrate/cone_fit.h) from a far start. The fit
// starts from the mean edge ray; these point sets put that start 30 to 60
// degrees off the axis and eps several times off. It must converge to the
// truth, or say it failed (not converged, no covariance, or a minority of
// inliers); a converged answer must be within 4 of its own sigmas.

double MeanRayAngleFromAxisDeg(const Camera& cam, const std::vector<Eigen::Vector2d>& pts,
                               const Eigen::Vector3d& axis, double* mean_gamma) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3d> rays;
  for (const auto& p : pts) {
    Eigen::Vector3d r;
    cam.RayFromPixel(p, &r);
    rays.push_back(r);
    mean += r;
  }
  mean.normalize();
  double g = 0;
  for (const auto& r : rays) g += AngleBetween(r, mean);
  *mean_gamma = g / rays.size();
  return AngleBetween(mean, axis) / kDeg;
}

std::vector<Eigen::Vector2d> OutlineArc(const Camera& cam, const MirrorBall& ball, int n,
                                        double phi0, double arc_rad, double noise_px,
                                        std::mt19937* rng) {
  std::normal_distribution<double> noise(0.0, noise_px);
  const double gamma = ball.angular_radius_rad();
  std::vector<Eigen::Vector2d> pts;
  for (int i = 0; i < n; ++i) {
    const double phi = phi0 + arc_rad * (i + 0.5) / n;
    const Eigen::Vector3d ray =
        std::cos(gamma) * ball.axis_in_cam() +
        std::sin(gamma) * (std::cos(phi) * ball.e1() + std::sin(phi) * ball.e2());
    Eigen::Vector2d px;
    EXPECT_TRUE(cam.PixelFromRay(ray, &px));
    pts.push_back(px + Eigen::Vector2d(noise(*rng), noise(*rng)));
  }
  return pts;
}

struct FarStartCase {
  const char* name;
  double eps;
  double arc_deg;            // visible arc of the true outline
  double outlier_fraction;   // extra points on a decoy cone
  double decoy_off_deg;      // decoy cone's axis, degrees from the true axis
  double decoy_eps_factor;   // decoy eps / true eps
  double min_start_off_deg;  // the start must be at least this far off
};

class FarStartTest : public ::testing::TestWithParam<FarStartCase> {};

TEST_P(FarStartTest, ConvergesToTheTruthOrFailsClearly) {
  const FarStartCase c = GetParam();
  const Camera cam(4000, 3000, 1500, 1500, 1999.5, 1499.5);
  const MirrorBall truth(Eigen::Vector3d(-0.2, 0.1, 1.0), c.eps);
  std::mt19937 rng(31);
  constexpr double kNoisePx = 0.2;
  std::vector<Eigen::Vector2d> pts =
      OutlineArc(cam, truth, 300, 0.3, c.arc_deg * kDeg, kNoisePx, &rng);
  if (c.outlier_fraction > 0) {
    const Eigen::Vector3d decoy_axis =
        Eigen::AngleAxisd(c.decoy_off_deg * kDeg, Eigen::Vector3d::UnitY()) * truth.axis_in_cam();
    const MirrorBall decoy(decoy_axis, std::min(0.95, c.eps * c.decoy_eps_factor));
    const int n = static_cast<int>(300 * c.outlier_fraction / (1 - c.outlier_fraction));
    const auto extra = OutlineArc(cam, decoy, n, 0.0, 2 * M_PI, kNoisePx, &rng);
    pts.insert(pts.end(), extra.begin(), extra.end());
  }
  double start_gamma;
  const double start_off = MeanRayAngleFromAxisDeg(cam, pts, truth.axis_in_cam(), &start_gamma);
  RecordProperty("start_axis_off_deg", std::to_string(start_off));
  RecordProperty("start_eps_factor", std::to_string(std::sin(start_gamma) / c.eps));
  ASSERT_GE(start_off, c.min_start_off_deg) << "the case does not start far enough";

  const ConeFitResult fit = FitOutlineCone(cam, pts);
  const double axis_err = AngleBetween(fit.axis_in_cam, truth.axis_in_cam()) / kDeg;
  const double eps_err = fit.eps / c.eps - 1.0;
  RecordProperty("axis_err_deg", std::to_string(axis_err));
  RecordProperty("eps_rel_err", std::to_string(eps_err));
  // 0.2 px noise on 300 points over >= 108 degrees of a >= 300 px outline:
  // the truth is known to a few thousandths of a degree.
  constexpr double kTruthAxisTolDeg = 0.02;
  constexpr double kTruthEpsTolRel = 2e-3;
  const bool at_truth =
      fit.converged && axis_err <= kTruthAxisTolDeg && std::abs(eps_err) <= kTruthEpsTolRel;
  const bool reported_failure =
      !fit.converged || !fit.covariance_ok || fit.num_inliers * 2 < fit.num_points;
  EXPECT_TRUE(at_truth || reported_failure)
      << c.name << ": converged to axis " << axis_err << " deg, eps " << eps_err << " off with "
      << fit.num_inliers << " of " << fit.num_points << " inliers, RMS " << fit.rms_px
      << " px, sigma axis " << fit.axis_sigma_deg << " deg, eps " << fit.eps_sigma_rel << " ("
      << fit.message << ")";
  if (fit.converged && fit.covariance_ok) {
    EXPECT_LE(axis_err, kHonestSigmas * fit.axis_sigma_deg + 1e-6) << c.name;
    EXPECT_LE(std::abs(eps_err), kHonestSigmas * fit.eps_sigma_rel + 1e-9) << c.name;
  }
}

INSTANTIATE_TEST_SUITE_P(
    Starts, FarStartTest,
    ::testing::Values(
        // A wide cone (eps 0.7, 44 deg) seen over 30 % of its outline: the mean
        // ray is ~40 degrees off the axis and the mean angle ~4x too small.
        FarStartCase{"wide_cone_30pct_arc", 0.7, 108.0, 0.0, 0.0, 1.0, 30.0},
        FarStartCase{"cone_0.5_30pct_arc", 0.5, 108.0, 0.0, 0.0, 1.0, 20.0},
        // eps 0.9 (64 deg, a ball almost touching the lens) over 30 %: the
        // start is ~60 degrees off.
        FarStartCase{"cone_0.9_30pct_arc", 0.9, 108.0, 0.0, 0.0, 1.0, 45.0},
        // A decoy: 40 % of the points on a cone 60 degrees away with 10x eps
        // (a second ball, a lamp's ring): the start is pulled ~30 degrees off.
        FarStartCase{"decoy_60deg_eps10x", 0.05, 360.0, 0.4, 60.0, 10.0, 20.0},
        // The decoy concentric, 10x wider: the start's eps is ~5x off.
        FarStartCase{"decoy_concentric_eps10x", 0.05, 360.0, 0.4, 0.0, 10.0, 0.0},
        // The decoy 30 degrees away and as big: the start sits half-way.
        // At 9c890dc the fit stayed between the two outlines here, 13
        // degrees off with eps 2.6x, reported as converged; a fit with most
        // points off its outline is now fitted again from a RANSAC start
        // (calibrate/camera_fit.cc, FitCameraAndBalls).
        FarStartCase{"decoy_30deg_same_eps", 0.1, 360.0, 0.45, 30.0, 1.0, 10.0}),
    [](const ::testing::TestParamInfo<FarStartCase>& p) { return SafeName(p.param.name); });

// ---------------------------------------------------------------------------
// Bad photos through the command line.

using ::mb::testing::FreshTempDir;
using ::mb::testing::RunMirrorball;

// A direction-coded render (radius 60 px) with its truth file, written as a
// float EXR after `edit`. Returns the focal length (px) as text.
std::string WriteRenderedPhoto(const std::string& dir, const std::function<void(Image*)>& edit) {
  const double f = 60.0 / std::tan(std::asin(1.0 / 8.0));
  synth::Scene s = DirectionScene(200, 160, f, {99.5, 79.5}, {0.0, 0.0, 8.0});
  s.background.rgb = Eigen::Vector3d::Constant(0.02);
  synth::RenderOptions ro;
  ro.threads = 2;
  synth::RenderResult r = synth::Render(s, ro);
  edit(&r.linear_frames[0]);
  synth::WriteRender(s, r, dir + "/photo.exr");
  std::ostringstream os;
  os.precision(17);
  os << f;
  return os.str();
}

bool AllFinite(const Image& img) {
  return std::all_of(img.pixels.begin(), img.pixels.end(),
                     [](float v) { return std::isfinite(v); });
}

// KNOWN FAILURE at 9c890dc: NaN and Inf photo pixels are read as they are
// (core/image_io.cc); with --calib the resampler interpolates them into
// the maps (mapgen/unwrap.cc), and without it detection crashes (SIGSEGV in
// BuildPyramid, capture/detect.cc: SrgbEncoder casts a NaN position to int).
// Issue 9 (hardening) asks for them to be masked and reported. The assertion
// stays: a map never holds a non-finite value, and bad input is a clear error.
TEST(BadPhotoTest, NanAndInfPixelsNeverReachAMap) {
  const std::string dir = FreshTempDir("nan");
  const std::string focal = WriteRenderedPhoto(dir, [](Image* img) {
    const float nan = std::numeric_limits<float>::quiet_NaN();
    const float inf = std::numeric_limits<float>::infinity();
    // On the ball (a block near the centre and one near the rim) and beside it.
    for (int y = 70; y < 76; ++y)
      for (int x = 95; x < 101; ++x) img->at(x, y, x % 3) = (x + y) % 2 ? nan : inf;
    for (int y = 78; y < 82; ++y)
      for (int x = 150; x < 156; ++x) img->at(x, y, 1) = -inf;
    for (int y = 5; y < 10; ++y)
      for (int x = 5; x < 10; ++x) img->at(x, y, 0) = nan;
  });
  for (bool with_calib : {true, false}) {
    const std::string out = dir + (with_calib ? "/maps_calib" : "/maps_detect");
    std::vector<std::string> args = {"unwrap",  dir + "/photo.exr", "--out",     out,
                                     "--quiet", "--format",         "exr-float", "--latlong",
                                     "256",     "--no-preview"};
    if (with_calib) {
      args.push_back("--calib");
      args.push_back(dir + "/photo.json");
    } else {
      args.push_back("--focal-px");
      args.push_back(focal);
    }
    const auto r = RunMirrorball(args);
    if (r.exit_status != kExitOk) {
      // Rejected: a usage error naming the photo, nothing written.
      EXPECT_EQ(r.exit_status, kExitUsage) << r.err;
      EXPECT_NE(r.err.find("photo.exr"), std::string::npos) << r.err;
      EXPECT_FALSE(fs::exists(out + "/latlong.exr"));
      continue;
    }
    // Masked: every map finite, most of the sphere still valid.
    for (const char* name : {"latlong.exr", "cube.exr"}) {
      const Image map = ReadImage(out + "/" + name).image;
      EXPECT_TRUE(AllFinite(map)) << name << (with_calib ? " (--calib)" : " (detected)");
    }
  }
}

TEST(BadPhotoTest, AllBlackAndAllWhitePhotosHaveNoBall) {
  const std::string dir = FreshTempDir("flat");
  struct Flat {
    const char* name;
    float value;
    PixelFormat format;
  };
  for (const Flat& flat : {Flat{"black.exr", 0.0f, PixelFormat::kFloat},
                           Flat{"white.png", 1.0f, PixelFormat::kUint8}}) {
    Image img(320, 240, 3);
    std::fill(img.pixels.begin(), img.pixels.end(), flat.value);
    const std::string photo = dir + "/" + flat.name;
    WriteOptions w;
    w.format = flat.format;
    WriteImage(photo, img, w);
    const std::string out = dir + "/out_" + flat.name;
    const auto r = RunMirrorball({"unwrap", photo, "--out", out, "--quiet"});
    EXPECT_EQ(r.exit_status, kExitNoBall) << photo << ": " << r.err;
    EXPECT_NE(r.err.find(photo), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("no mirror ball"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(out + "/latlong.exr")) << out;
    EXPECT_FALSE(fs::exists(out + "/report.json")) << out;
  }
}

// ---------------------------------------------------------------------------
// Determinism: the same input gives the same bits at 1 and 2 threads.

TEST(DeterminismTest, DetectionIsBitIdenticalAtOneAndTwoThreads) {
  const synth::Scene s = ChromeScene(400, 300, 50.0, {190.0, 160.0}, 70.0, 26);
  const Image photo = RenderPhoto8(s);
  DetectOptions o;
  o.threads = 1;
  const DetectResult one = DetectBalls(photo, o);
  o.threads = 2;
  const DetectResult two = DetectBalls(photo, o);
  ASSERT_EQ(one.balls.size(), two.balls.size());
  ASSERT_FALSE(one.balls.empty());
  for (size_t i = 0; i < one.balls.size(); ++i) {
    const DetectedBall& a = one.balls[i];
    const DetectedBall& b = two.balls[i];
    EXPECT_EQ(a.ellipse.center_px, b.ellipse.center_px);
    EXPECT_EQ(a.ellipse.semi_major_px, b.ellipse.semi_major_px);
    EXPECT_EQ(a.ellipse.semi_minor_px, b.ellipse.semi_minor_px);
    EXPECT_EQ(a.ellipse.angle_deg, b.ellipse.angle_deg);
    EXPECT_EQ(a.edge_points_px, b.edge_points_px);
    EXPECT_EQ(a.rejected_points_px, b.rejected_points_px);
    EXPECT_EQ(a.confidence, b.confidence);
  }
  EXPECT_EQ(one.noise_sigma, two.noise_sigma);
}

TEST(DeterminismTest, UnwrapCommandIsBitIdenticalAtOneAndTwoThreads) {
  // Detection, fit and resampling (adaptive filter, density channel), as a
  // user runs them.
  const std::string dir = FreshTempDir("threads");
  const std::string focal = WriteRenderedPhoto(dir, [](Image*) {});
  std::vector<Image> maps;
  std::vector<nlohmann::json> calibs;
  for (const char* threads : {"1", "2"}) {
    const std::string out = dir + "/maps" + threads;
    const auto r =
        RunMirrorball({"unwrap", dir + "/photo.exr", "--out", out, "--quiet", "--focal-px", focal,
                       "--threads", threads, "--format", "exr-float", "--latlong", "128", "--cube",
                       "32", "--density", "--no-preview"});
    ASSERT_EQ(r.exit_status, 0) << r.err;
    maps.push_back(ReadImage(out + "/latlong.exr").image);
    maps.push_back(ReadImage(out + "/cube.exr").image);
    std::ifstream in(out + "/report.json");
    calibs.push_back(nlohmann::json::parse(in)["calibration"]);
  }
  EXPECT_EQ(maps[0].pixels, maps[2].pixels) << "lat-long";
  EXPECT_EQ(maps[1].pixels, maps[3].pixels) << "cube";
  EXPECT_EQ(calibs[0].dump(), calibs[1].dump());
}

}  // namespace
}  // namespace mb
