// Properties of the resampler. The photos here are made with the ball's own
// backward map (photo pixel -> direction), so these tests check the
// resampler's plumbing and filters; independence from the geometry comes from
// the renderer-based tests (synth/), which trace rays of their own.

#include "mapgen/unwrap.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <memory>
#include <random>
#include <utility>

#include "core/error.h"
#include "core/frames.h"
#include "core/outline.h"

namespace mb {
namespace {

// A constant photo comes out exactly constant: every filter is a convex
// combination of equal values (float round-off only).
constexpr float kConstantTol = 1e-6f;

Camera TestCamera() { return Camera(640, 480, 600, 600, 319.5, 239.5); }

// The photo position showing a world direction, from core's exact forward
// map (independent of the resampler's table).
class PhotoMapperForTest {
 public:
  PhotoMapperForTest(const Camera& cam, const MirrorBall& ball) : cam_(cam), ball_(ball) {}
  bool operator()(const Eigen::Vector3d& dir_in_world, Eigen::Vector2d* px) const {
    const MirrorBall::DirView view = ball_.ViewDirection(WorldFromCam().transpose() * dir_in_world);
    return view.visibility == Visibility::kVisible && cam_.PixelFromRay(view.ray_in_cam, px) &&
           cam_.Contains(*px);
  }

 private:
  const Camera& cam_;
  const MirrorBall& ball_;
};

// Photo whose pixels show a smooth function of the reflected direction
// (world frame), anti-aliased by averaging 4x4 backward-mapped sub-samples.
Image SmoothPhoto(const Camera& cam, const MirrorBall& ball) {
  Image photo(cam.width(), cam.height(), 3);
  for (int y = 0; y < cam.height(); ++y) {
    for (int x = 0; x < cam.width(); ++x) {
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      for (int j = 0; j < 4; ++j) {
        for (int i = 0; i < 4; ++i) {
          Eigen::Vector3d ray;
          if (!cam.RayFromPixel({x - 0.375 + 0.25 * i, y - 0.375 + 0.25 * j}, &ray)) continue;
          const MirrorBall::RayHit hit = ball.ReflectRay(ray);
          if (!hit.hits_ball) continue;
          const Eigen::Vector3d d = WorldFromCam() * hit.dir_in_cam;
          sum += 0.5 * (d + Eigen::Vector3d::Ones());
        }
      }
      for (int c = 0; c < 3; ++c) photo.at(x, y, c) = static_cast<float>(sum[c] / 16.0);
    }
  }
  return photo;
}

TEST(UnwrapTest, ConstantPhotoGivesConstantMapForEveryFilter) {
  const Camera cam = TestCamera();
  const MirrorBall ball(Eigen::Vector3d(0.05, -0.03, 1.0), 0.2);
  Image photo(cam.width(), cam.height(), 3);
  std::fill(photo.pixels.begin(), photo.pixels.end(), 0.75f);
  const LatLongProjection latlong(256, 128);
  for (SampleFilter filter :
       {SampleFilter::kNearest, SampleFilter::kBilinear, SampleFilter::kAdaptive}) {
    UnwrapOptions opt;
    opt.filter = filter;
    UnwrapStats stats;
    const Image map = UnwrapBall(photo, cam, ball, latlong, opt, &stats);
    int valid = 0;
    for (int y = 0; y < map.height; ++y) {
      for (int x = 0; x < map.width; ++x) {
        if (map.at(x, y, 3) == 0.0f) continue;
        ++valid;
        for (int c = 0; c < 3; ++c) ASSERT_NEAR(map.at(x, y, c), 0.75f, kConstantTol);
      }
    }
    EXPECT_GT(valid, map.width * map.height / 2);
    EXPECT_GT(stats.valid_fraction, 0.9);
    // Energy: the blind cone's share of the sphere is (1 - cos(asin eps)) / 2.
    const double blind = (1.0 - std::cos(std::asin(0.2))) / 2.0;
    // A lat-long of 128 rows resolves solid angles to a few texels' worth.
    constexpr double kSolidAngleFractionTol = 3e-3;
    EXPECT_NEAR(stats.blind_cone_fraction, blind, kSolidAngleFractionTol);
  }
}

// Every map type, with the default (adaptive) filter: on a cube layout the
// footprint of a face's last row and column stays on that face (its outer
// pixel edge belongs to the next cell of the layout).
TEST(UnwrapTest, MapShowsTheDirectionsTheBallReflects) {
  const Camera cam = TestCamera();
  const MirrorBall ball(Eigen::Vector3d(0.1, 0.05, 1.0), 0.25);
  const Image photo = SmoothPhoto(cam, ball);
  const std::pair<MapType, int> maps[] = {{MapType::kLatLong, 128},
                                          {MapType::kCube, 64},
                                          {MapType::kCubeHorizontalCross, 64},
                                          {MapType::kCubeVerticalCross, 64},
                                          {MapType::kAngular, 256},
                                          {MapType::kSphere, 256}};
  for (const auto& [type, size] : maps) {
    SCOPED_TRACE(MapTypeName(type));
    const std::unique_ptr<MapProjection> target = MakeProjection(type, size);
    UnwrapOptions opt;
    // 25 degrees is the outer 3.8 px of this 155 px ball: the photo's last
    // texels mix the ball with the background, which no filter can undo.
    opt.rim_band_deg = 25.0;
    const Image map = UnwrapBall(photo, cam, ball, *target, opt);
    double max_err_deg = 0;
    int checked = 0;
    for (int y = 0; y < map.height; ++y) {
      for (int x = 0; x < map.width; ++x) {
        if (map.at(x, y, 3) != 1.0f) continue;
        Eigen::Vector3d dir;
        ASSERT_TRUE(target->DirFromPixel({double(x), double(y)}, &dir));
        const Eigen::Vector3d coded(2.0 * map.at(x, y, 0) - 1.0, 2.0 * map.at(x, y, 1) - 1.0,
                                    2.0 * map.at(x, y, 2) - 1.0);
        const double err = std::atan2(coded.normalized().cross(dir).norm(), coded.dot(dir));
        max_err_deg = std::max(max_err_deg, err * 180.0 / M_PI);
        ++checked;
      }
    }
    EXPECT_GT(checked, 1000);
    std::cout << MapTypeName(type) << ": max direction error outside the rim band: " << max_err_deg
              << " deg\n";
    // The coded photo (a smooth function of the direction) is interpolated
    // linearly across photo texels and averaged over each map texel's
    // footprint: second-order errors, measured 0.07 to 0.10 degrees. Before
    // the footprint stayed on its face, the strip cube was 90 degrees off.
    constexpr double kInterpolationTolDeg = 0.25;
    EXPECT_LT(max_err_deg, kInterpolationTolDeg);
  }
}

TEST(UnwrapTest, OutputIsBitIdenticalForAnyThreadCount) {
  const Camera cam = TestCamera();
  const MirrorBall ball(Eigen::Vector3d(-0.1, 0.05, 1.0), 0.3);
  const Image photo = SmoothPhoto(cam, ball);
  const CubeProjection cube(64);
  UnwrapOptions opt;
  opt.density_channel = true;
  opt.threads = 1;
  const Image one = UnwrapBall(photo, cam, ball, cube, opt);
  opt.threads = 2;
  const Image two = UnwrapBall(photo, cam, ball, cube, opt);
  opt.threads = 5;
  const Image five = UnwrapBall(photo, cam, ball, cube, opt);
  EXPECT_EQ(one.pixels, two.pixels);
  EXPECT_EQ(one.pixels, five.pixels);
  // The same with a photo mask (invalid and clipped regions) and a lat-long,
  // whose directions take the separable path.
  std::vector<std::uint8_t> mask(static_cast<size_t>(cam.width()) * cam.height(), kPhotoMaskOk);
  for (size_t i = 0; i < mask.size(); ++i) mask[i] = static_cast<std::uint8_t>((i / 7919) % 3);
  opt.photo_mask = &mask;
  const LatLongProjection latlong(200, 100);
  opt.threads = 1;
  const Image masked_one = UnwrapBall(photo, cam, ball, latlong, opt);
  opt.threads = 2;
  const Image masked_two = UnwrapBall(photo, cam, ball, latlong, opt);
  EXPECT_EQ(masked_one.channels, 6);
  EXPECT_EQ(masked_one.pixels, masked_two.pixels);
}

TEST(UnwrapTest, BlindConeAndOutsideThePhotoHaveZeroAlpha) {
  const Camera cam = TestCamera();
  // Ball partly outside the right edge of the frame.
  const MirrorBall ball(Eigen::Vector3d(0.5, 0.0, 1.0), 0.2);
  Image photo(cam.width(), cam.height(), 3);
  std::fill(photo.pixels.begin(), photo.pixels.end(), 1.0f);
  const LatLongProjection latlong(128, 64);
  UnwrapStats stats;
  const Image map = UnwrapBall(photo, cam, ball, latlong, UnwrapOptions{}, &stats);
  EXPECT_GT(stats.outside_photo_fraction, 0.05);
  // The direction straight behind the ball (its axis, in world coordinates).
  const Eigen::Vector3d behind = WorldFromCam() * ball.axis_in_cam();
  const Eigen::Vector2d px = latlong.PixelFromDir(behind);
  EXPECT_EQ(map.at(static_cast<int>(std::lround(px.x())), static_cast<int>(std::lround(px.y())), 3),
            0.0f);
  EXPECT_NEAR(stats.valid_fraction + stats.rim_band_fraction + stats.blind_cone_fraction +
                  stats.outside_photo_fraction,
              1.0, 1e-9);
}

TEST(UnwrapTest, RimBandWidthMatchesTheDesignsConditioning) {
  // docs/conventions.md, mirror geometry: a 0.1 px error in the outline radius moves the rim
  // directions by 3.2 deg on a 250 px ball. Conversely the outermost 0.1 px of
  // a 250 px ball shows about 3.2 degrees of directions.
  const Camera cam(2000, 2000, 5000, 5000, 999.5, 999.5);
  const double image_radius = 250.0;
  const double eps = std::sin(std::atan(image_radius / 5000.0));
  const MirrorBall ball(Eigen::Vector3d::UnitZ(), eps);
  constexpr double kDesignQuotedTolPx = 0.01;  // 3.2 is quoted to 2 digits
  EXPECT_NEAR(RimBandWidthPx(cam, ball, 3.2), 0.1, kDesignQuotedTolPx);
}

// A 300 px ball at D/r = 7, on axis.
struct RimCase {
  Camera cam{2000, 2000, 2000, 2000, 999.5, 999.5};
  MirrorBall ball{Eigen::Vector3d::UnitZ(), std::sin(std::atan(300.0 / 2000.0))};
};

TEST(UnwrapTest, RimBandWithoutUncertaintyIsTheWiderFloor) {
  const RimCase c;
  RimBandRule rule;
  rule.floor_px = 1.0;
  const RimBandChoice choice = RimBandFromFit(c.cam, c.ball, 0.0, 0.0, rule);
  EXPECT_EQ(choice.uncertainty_deg, 0.0);
  // The outermost pixel of a 300 px ball shows about sqrt(8 / 300) rad =
  // 9.4 degrees (1 - sin(theta) ~ band^2 / 8 near the rim).
  constexpr double kBisectionTolPx = 1e-6;
  EXPECT_NEAR(RimBandWidthPx(c.cam, c.ball, choice.floor_px_deg), 1.0, kBisectionTolPx);
  EXPECT_NEAR(choice.floor_px_deg, std::sqrt(8.0 / 300.0) * 180.0 / M_PI, 0.5);
  EXPECT_EQ(choice.band_deg, choice.floor_px_deg);
  EXPECT_NEAR(choice.band_px, 1.0, kBisectionTolPx);
  // A wider floor in degrees wins.
  rule.floor_deg = 20.0;
  EXPECT_EQ(RimBandFromFit(c.cam, c.ball, 0.0, 0.0, rule).band_deg, 20.0);
}

TEST(UnwrapTest, RimBandFollowsTheEpsUncertainty) {
  // For a fixed view ray sin(beta) = eps sin(theta), so a relative change of
  // eps moves theta by -tan(theta) d(eps)/eps and the reflected direction
  // (pi - 2 theta + beta) by 2 tan(theta) d(eps)/eps: the band starts where
  // 2 tan(theta) sigma = the error threshold.
  const RimCase c;
  RimBandRule rule;
  rule.floor_deg = 0.0;
  rule.floor_px = 0.0;
  rule.max_error_deg = 0.25;
  double previous = 0.0;
  // (Below 1e-5 the band is a fraction of a degree, where a moved ball misses
  // the outermost rays and the linearisation no longer holds.)
  for (double sigma : {5e-5, 1e-4, 3e-4}) {
    const RimBandChoice choice = RimBandFromFit(c.cam, c.ball, 0.0, sigma, rule);
    const double theta_b = std::atan(rule.max_error_deg * M_PI / 180.0 / (2.0 * sigma));
    const double expected_deg =
        (ReflectionAngleFromIncidence(theta_b, c.ball.eps()) - c.ball.angular_radius_rad()) *
        180.0 / M_PI;
    std::cout << "sigma(eps)/eps " << sigma << ": band " << choice.band_deg << " deg ("
              << choice.band_px << " px), linearised " << expected_deg << " deg\n";
    // The scan steps theta by 0.045 deg (the band by 0.09 deg), and the
    // linearisation is a few per cent off at the largest sigma.
    EXPECT_NEAR(choice.band_deg, expected_deg, 0.05 * expected_deg + 0.1);
    EXPECT_EQ(choice.band_deg, choice.uncertainty_deg);
    EXPECT_GT(choice.band_deg, previous);
    previous = choice.band_deg;
  }
}

TEST(UnwrapTest, RimBandFollowsTheAxisUncertainty) {
  // An axis error delta shifts the ball's disc by delta / eps, which moves
  // the directions by 2 delta / eps at the centre and 2 delta / (eps cos
  // theta) radially towards the rim.
  const RimCase c;
  RimBandRule rule;
  rule.floor_deg = 0.0;
  rule.floor_px = 0.0;
  const double sigma_deg = 0.005;
  const RimBandChoice choice = RimBandFromFit(c.cam, c.ball, sigma_deg, 0.0, rule);
  const double center_deg = 2.0 * sigma_deg / c.ball.eps();
  constexpr double kLinearisationTol = 0.05;  // relative
  EXPECT_NEAR(choice.center_error_deg, center_deg, kLinearisationTol * center_deg);
  const double theta_b = std::acos(center_deg / rule.max_error_deg);
  const double expected_deg =
      (ReflectionAngleFromIncidence(theta_b, c.ball.eps()) - c.ball.angular_radius_rad()) * 180.0 /
      M_PI;
  std::cout << "axis sigma " << sigma_deg << " deg: band " << choice.band_deg << " deg, linearised "
            << expected_deg << " deg\n";
  EXPECT_NEAR(choice.band_deg, expected_deg, kLinearisationTol * expected_deg + 0.1);

  // A fit whose error is above the threshold even at the centre: the cap.
  const RimBandChoice hopeless = RimBandFromFit(c.cam, c.ball, 0.2, 0.0, rule);
  EXPECT_EQ(hopeless.band_deg, 45.0);
  EXPECT_NE(hopeless.reason.find("even at the ball's centre"), std::string::npos);
}

TEST(UnwrapTest, OrthographicMappingMisplacesDirectionsAsTheDesignSays) {
  // At D/r = 10, on axis, the orthographic mapping's largest direction error is
  // 5.7 degrees: the same photo unwrapped both ways differs by about that.
  const Camera cam(800, 800, 2000, 2000, 399.5, 399.5);
  const MirrorBall ball(Eigen::Vector3d::UnitZ(), 0.1);
  const Image photo = SmoothPhoto(cam, ball);
  const LatLongProjection latlong(256, 128);
  UnwrapOptions opt;
  opt.rim_band_deg = 0.0;
  opt.filter = SampleFilter::kBilinear;
  opt.mapping = BallMapping::kOrthographic;
  const Image ortho = UnwrapBall(photo, cam, ball, latlong, opt);
  double max_err_deg = 0;
  for (int y = 0; y < ortho.height; ++y) {
    for (int x = 0; x < ortho.width; ++x) {
      if (ortho.at(x, y, 3) != 1.0f) continue;
      const Eigen::Vector3d coded(2.0 * ortho.at(x, y, 0) - 1.0, 2.0 * ortho.at(x, y, 1) - 1.0,
                                  2.0 * ortho.at(x, y, 2) - 1.0);
      if (coded.norm() < 0.5) continue;  // outside the ball in the photo
      Eigen::Vector3d dir;
      ASSERT_TRUE(latlong.DirFromPixel({double(x), double(y)}, &dir));
      // Skip the outermost 15 degrees where photo texels are too coarse.
      if (std::acos(std::clamp(dir.z(), -1.0, 1.0)) > M_PI * (165.0 / 180.0)) continue;
      const double err = std::atan2(coded.normalized().cross(dir).norm(), coded.dot(dir));
      max_err_deg = std::max(max_err_deg, err * 180.0 / M_PI);
    }
  }
  EXPECT_GT(max_err_deg, 4.0);
  EXPECT_LT(max_err_deg, 7.5);
}

// A photo mask over the ball: pixels left of column `split` marked `value`.
std::vector<std::uint8_t> LeftMask(const Camera& cam, double split, std::uint8_t value) {
  std::vector<std::uint8_t> mask(static_cast<size_t>(cam.width()) * cam.height(), kPhotoMaskOk);
  for (int y = 0; y < cam.height(); ++y)
    for (int x = 0; x < cam.width() && x < split; ++x) mask[y * cam.width() + x] = value;
  return mask;
}

TEST(UnwrapTest, InvalidPhotoPixelsNeverContribute) {
  // Constant 0.75 where valid, 1000 where the mask says invalid: any weight
  // on an invalid pixel shows as a value far from 0.75.
  const Camera cam = TestCamera();
  const MirrorBall ball(Eigen::Vector3d(0.05, -0.03, 1.0), 0.2);
  const double split = 330.0;  // through the ball's image
  Image photo(cam.width(), cam.height(), 3);
  for (int y = 0; y < photo.height; ++y)
    for (int x = 0; x < photo.width; ++x)
      for (int c = 0; c < 3; ++c) photo.at(x, y, c) = x < split ? 1000.0f : 0.75f;
  const std::vector<std::uint8_t> mask = LeftMask(cam, split, kPhotoMaskInvalid);
  const LatLongProjection latlong(256, 128);
  const PhotoMapperForTest photo_of(cam, ball);
  for (SampleFilter filter :
       {SampleFilter::kNearest, SampleFilter::kBilinear, SampleFilter::kAdaptive}) {
    UnwrapOptions opt;
    opt.filter = filter;
    opt.photo_mask = &mask;
    UnwrapStats stats;
    const Image map = UnwrapBall(photo, cam, ball, latlong, opt, &stats);
    ASSERT_EQ(map.channels, 4);  // no clipped pixel: no "clipped" channel
    int valid_left = 0, masked_left = 0, valid_right = 0;
    for (int y = 0; y < map.height; ++y) {
      for (int x = 0; x < map.width; ++x) {
        Eigen::Vector3d dir;
        ASSERT_TRUE(latlong.DirFromPixel({double(x), double(y)}, &dir));
        Eigen::Vector2d px;
        if (!photo_of(dir, &px)) continue;
        const bool valid = map.at(x, y, 3) == 1.0f;
        if (valid) {
          for (int c = 0; c < 3; ++c) ASSERT_NEAR(map.at(x, y, c), 0.75f, kConstantTol);
        }
        // Well inside the invalid part (more than any footprint: 8 px here)
        // nothing is valid and the colour is 0.
        if (px.x() < split - 8.0) {
          EXPECT_FALSE(valid) << px.transpose();
          EXPECT_EQ(map.at(x, y, 0), 0.0f);
          valid_left += valid;
          masked_left += !valid;
        }
        if (px.x() > split + 8.0 && valid) ++valid_right;
      }
    }
    EXPECT_EQ(valid_left, 0) << SampleFilterName(filter);
    EXPECT_GT(masked_left, 1000) << SampleFilterName(filter);
    EXPECT_GT(valid_right, 1000) << SampleFilterName(filter);
    EXPECT_GT(stats.masked_fraction, 0.1);
    EXPECT_NEAR(stats.valid_fraction + stats.rim_band_fraction + stats.blind_cone_fraction +
                    stats.outside_photo_fraction + stats.masked_fraction,
                1.0, 1e-9);
  }
}

TEST(UnwrapTest, ClippedPixelsAreFlaggedInTheirOwnChannel) {
  const Camera cam = TestCamera();
  const MirrorBall ball(Eigen::Vector3d(0.05, -0.03, 1.0), 0.2);
  const double split = 330.0;
  Image photo(cam.width(), cam.height(), 3);
  std::fill(photo.pixels.begin(), photo.pixels.end(), 0.75f);
  const std::vector<std::uint8_t> mask = LeftMask(cam, split, kPhotoMaskClipped);
  const LatLongProjection latlong(256, 128);
  const PhotoMapperForTest photo_of(cam, ball);
  UnwrapOptions opt;
  opt.photo_mask = &mask;
  opt.density_channel = true;
  UnwrapStats stats;
  const Image map = UnwrapBall(photo, cam, ball, latlong, opt, &stats);
  ASSERT_EQ(map.channels, 6);
  EXPECT_EQ(stats.channel_names, (std::vector<std::string>{"R", "G", "B", "A", "D", "clipped"}));
  int full = 0, none = 0, partial = 0;
  for (int y = 0; y < map.height; ++y) {
    for (int x = 0; x < map.width; ++x) {
      if (map.at(x, y, 3) != 1.0f) continue;
      // Clipped pixels are data (a lower bound): they are used.
      for (int c = 0; c < 3; ++c) ASSERT_NEAR(map.at(x, y, c), 0.75f, kConstantTol);
      Eigen::Vector3d dir;
      ASSERT_TRUE(latlong.DirFromPixel({double(x), double(y)}, &dir));
      Eigen::Vector2d px;
      ASSERT_TRUE(photo_of(dir, &px));
      const float share = map.at(x, y, 5);
      ASSERT_GE(share, 0.0f);
      ASSERT_LE(share, 1.0f + kConstantTol);
      if (px.x() < split - 8.0) {
        EXPECT_NEAR(share, 1.0f, kConstantTol);
        ++full;
      } else if (px.x() > split + 8.0) {
        EXPECT_EQ(share, 0.0f);
        ++none;
      } else if (share > 0.0f && share < 1.0f) {
        ++partial;
      }
    }
  }
  EXPECT_GT(full, 1000);
  EXPECT_GT(none, 1000);
  EXPECT_GT(partial, 10);
  EXPECT_GT(stats.clipped_fraction, 0.1);
  EXPECT_EQ(stats.masked_fraction, 0.0);

  // Without any clipped pixel the channel is not there.
  const std::vector<std::uint8_t> ok(mask.size(), kPhotoMaskOk);
  opt.photo_mask = &ok;
  const Image plain = UnwrapBall(photo, cam, ball, latlong, opt, &stats);
  EXPECT_EQ(plain.channels, 5);
  EXPECT_EQ(stats.channel_names, (std::vector<std::string>{"R", "G", "B", "A", "D"}));
}

TEST(UnwrapTest, AllOkMaskMatchesNoMask) {
  const Camera cam = TestCamera();
  const MirrorBall ball(Eigen::Vector3d(0.1, 0.05, 1.0), 0.25);
  const Image photo = SmoothPhoto(cam, ball);
  const LatLongProjection latlong(128, 64);
  const std::vector<std::uint8_t> ok(static_cast<size_t>(cam.width()) * cam.height(), kPhotoMaskOk);
  for (SampleFilter filter :
       {SampleFilter::kNearest, SampleFilter::kBilinear, SampleFilter::kAdaptive}) {
    UnwrapOptions opt;
    opt.filter = filter;
    const Image plain = UnwrapBall(photo, cam, ball, latlong, opt);
    opt.photo_mask = &ok;
    const Image masked = UnwrapBall(photo, cam, ball, latlong, opt);
    ASSERT_EQ(plain.pixels.size(), masked.pixels.size());
    // The masked path weighs taps explicitly instead of lerping: the same
    // filter, in another order of float operations.
    constexpr float kReorderTol = 1e-6f;
    for (size_t i = 0; i < plain.pixels.size(); ++i)
      ASSERT_NEAR(plain.pixels[i], masked.pixels[i], kReorderTol) << SampleFilterName(filter);
  }
}

TEST(UnwrapTest, BadPhotoMasksAreRejected) {
  const Camera cam = TestCamera();
  const MirrorBall ball(Eigen::Vector3d::UnitZ(), 0.2);
  Image photo(cam.width(), cam.height(), 3);
  const LatLongProjection latlong(64, 32);
  UnwrapOptions opt;
  std::vector<std::uint8_t> short_mask(100, kPhotoMaskOk);
  opt.photo_mask = &short_mask;
  EXPECT_THROW(UnwrapBall(photo, cam, ball, latlong, opt), InputError);
  std::vector<std::uint8_t> bad(static_cast<size_t>(cam.width()) * cam.height(), kPhotoMaskOk);
  bad[1234] = 3;
  opt.photo_mask = &bad;
  EXPECT_THROW(UnwrapBall(photo, cam, ball, latlong, opt), InputError);
}

TEST(UnwrapTest, MapsAboveTheSizeLimitAreRejected) {
  const Camera cam = TestCamera();
  const MirrorBall ball(Eigen::Vector3d::UnitZ(), 0.2);
  Image photo(cam.width(), cam.height(), 3);
  // One row more than the limit's 16384 x 8192 lat-long; nothing is allocated.
  const LatLongProjection huge(16384, 8193);
  EXPECT_THROW(UnwrapBall(photo, cam, ball, huge, UnwrapOptions{}), InputError);
}

TEST(UnwrapTest, BadOptionsAreRejected) {
  UnwrapOptions opt;
  opt.rim_band_deg = -1;
  EXPECT_FALSE(opt.ValidationError().empty());
  opt = UnwrapOptions{};
  opt.max_supersample = 0;
  EXPECT_FALSE(opt.ValidationError().empty());
  opt = UnwrapOptions{};
  opt.rotation = 2.0 * Eigen::Matrix3d::Identity();
  EXPECT_FALSE(opt.ValidationError().empty());
}

}  // namespace
}  // namespace mb
