#include "core/mirror_ball.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>
#include <Eigen/Geometry>

#include "core/camera.h"
#include "core/outline.h"

namespace mb {
namespace {

// Double round-off on unit vectors and angles of order 1.
constexpr double kRoundOffRad = 1e-13;
// Norm of a computed unit vector: a few ulps.
constexpr double kUnitNormTol = 1e-15;
// pixel -> direction -> pixel is well conditioned everywhere, including the
// rim (the forward solve has slope >= 1): round-off on pixel coordinates of
// order 1e3 amplified by at most ~1e3 in the undistortion and solve.
constexpr double kPixelRoundTripTolPx = 1e-7;
// The Newton solve reaches kIncidenceTolerance in a handful of steps; more
// than this many would mean a bad start or a wrong slope.
constexpr int kMaxNewtonIterations = 7;

const double kEpsValues[] = {0.0, 1e-6, 0.01, 0.1, 0.5, 0.9};

double AngleBetween(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

Eigen::Vector3d RandomUnit(std::mt19937& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  return Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
}

// Independent reference: ray-sphere intersection and mirror reflection in
// long double, with the ball of radius 1 at distance 1/eps along the axis.
// Returns false if the ray misses.
bool BruteForceReflect(const Eigen::Vector3d& axis, double eps, const Eigen::Vector3d& ray,
                       Eigen::Vector3d* reflected) {
  using L = long double;
  const L d = 1.0L / eps;
  const L c[3] = {axis.x() * d, axis.y() * d, axis.z() * d};
  const Eigen::Vector3d un = ray.normalized();
  const L u[3] = {un.x(), un.y(), un.z()};
  const L uc = u[0] * c[0] + u[1] * c[1] + u[2] * c[2];
  // Squared distance from the centre to the ray line, via the cross product.
  const L x0 = u[1] * c[2] - u[2] * c[1], x1 = u[2] * c[0] - u[0] * c[2],
          x2 = u[0] * c[1] - u[1] * c[0];
  const L dist2 = x0 * x0 + x1 * x1 + x2 * x2;
  if (dist2 > 1.0L || uc <= 0) return false;
  const L t = uc - std::sqrt(1.0L - dist2);
  L n[3];
  for (int i = 0; i < 3; ++i) n[i] = t * u[i] - c[i];  // radius 1: already unit
  const L un_dot = u[0] * n[0] + u[1] * n[1] + u[2] * n[2];
  for (int i = 0; i < 3; ++i) (*reflected)[i] = static_cast<double>(u[i] - 2 * un_dot * n[i]);
  reflected->normalize();
  return true;
}

// A ray at angle asin(eps * rho) from the axis, towards azimuth e.
Eigen::Vector3d RayAtDiscRadius(const MirrorBall& ball, double rho, double phi) {
  const Eigen::Vector3d e = std::cos(phi) * ball.e1() + std::sin(phi) * ball.e2();
  const double beta = std::asin(ball.eps() * rho);
  return std::cos(beta) * ball.axis_in_cam() + std::sin(beta) * e;
}

TEST(MirrorBallTest, BackwardMapAgreesWithBruteForceRayTracing) {
  std::mt19937 rng(10);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  for (double eps : kEpsValues) {
    if (eps == 0.0) continue;  // no finite-distance ball to trace
    for (int trial = 0; trial < 20; ++trial) {
      Eigen::Vector3d axis = RandomUnit(rng);
      axis.z() = std::abs(axis.z()) + 0.3;
      const MirrorBall ball(axis, eps);
      for (int i = 0; i < 100; ++i) {
        // rho <= 0.999: the brute-force intersection loses digits at the
        // rim, where sqrt(1 - dist2) -> 0; the rim is tested separately.
        const double rho = 0.999 * std::sqrt(u01(rng));
        const Eigen::Vector3d ray = RayAtDiscRadius(ball, rho, 2 * M_PI * u01(rng));
        Eigen::Vector3d expected;
        ASSERT_TRUE(BruteForceReflect(ball.axis_in_cam(), eps, ray, &expected));
        const MirrorBall::RayHit hit = ball.ReflectRay(ray);
        ASSERT_TRUE(hit.hits_ball);
        // Both sides see round-off in sin(beta) of ~1e-16 divided by eps
        // (the disc coordinate), amplified by 1/cos(theta) <= 22.4.
        const double tol = kRoundOffRad + 1e-14 / eps;
        EXPECT_NEAR(AngleBetween(hit.dir_in_cam, expected), 0.0, tol)
            << "eps " << eps << " rho " << rho;
      }
    }
  }
}

TEST(MirrorBallTest, BackwardMapAgreesWithBruteForceNearTheRim) {
  // Approaching the outline the backward map is ill-conditioned: a view ray
  // known to ~1e-16 gives sin(theta) to ~1e-16 / eps, theta to that over
  // cos(theta). The tolerance is that condition number, not a fudge.
  for (double eps : {1e-6, 0.01, 0.5, 0.9}) {
    const MirrorBall ball(Eigen::Vector3d(0.1, -0.2, 1.0), eps);
    for (double gap : {1e-3, 1e-5, 1e-7, 1e-9}) {
      const double rho = 1.0 - gap;
      const Eigen::Vector3d ray = RayAtDiscRadius(ball, rho, 0.7);
      const MirrorBall::RayHit hit = ball.ReflectRay(ray);
      ASSERT_TRUE(hit.hits_ball) << eps << " " << gap;
      Eigen::Vector3d expected;
      ASSERT_TRUE(BruteForceReflect(ball.axis_in_cam(), eps, ray, &expected));
      const double cos_theta = std::sqrt(gap * (2.0 - gap));
      const double tol = kRoundOffRad + 1e-15 / (eps * cos_theta);
      EXPECT_NEAR(AngleBetween(hit.dir_in_cam, expected), 0.0, tol) << eps << " " << gap;
    }
    // Exactly on the outline (constructed in long double, then rounded): the
    // grazing ray reflects into itself, and at most a rounding step off.
    const Eigen::Vector3d rim_ray = RayAtDiscRadius(ball, 1.0, 0.7);
    const MirrorBall::RayHit hit = ball.ReflectRay(rim_ray);
    if (hit.hits_ball) {
      const double tol = 2.0 * std::sqrt(2.0 * 1e-15 / eps);
      EXPECT_NEAR(AngleBetween(hit.dir_in_cam, rim_ray.normalized()), 0.0, tol) << eps;
    }
  }
}

TEST(MirrorBallTest, OrthographicLimitIsExactAtEpsZero) {
  const MirrorBall ball(Eigen::Vector3d::UnitZ(), 0.0);
  for (double rho = 0.0; rho <= 1.0; rho += 0.01) {
    const Eigen::Vector3d dir = ball.DirFromDisc({rho, 0.0});
    const double alpha = AngleBetween(dir, ball.axis_in_cam());
    EXPECT_NEAR(alpha, M_PI - 2.0 * std::asin(rho), kRoundOffRad) << rho;
  }
}

TEST(MirrorBallTest, SmallEpsConvergesToTheOrthographicFormula) {
  // alpha(eps) - alpha_ortho = asin(eps * rho) <= eps: the difference must
  // vanish linearly in eps.
  for (double eps : {1e-2, 1e-4, 1e-6, 1e-8}) {
    const MirrorBall ball(Eigen::Vector3d(0.2, 0.1, 1.0), eps);
    double max_diff = 0.0;
    for (double rho = 0.0; rho < 1.0; rho += 0.013) {
      const MirrorBall::RayHit hit = ball.ReflectRay(RayAtDiscRadius(ball, rho, 1.0));
      ASSERT_TRUE(hit.hits_ball);
      const double alpha = AngleBetween(hit.dir_in_cam, ball.axis_in_cam());
      const double ortho = M_PI - 2.0 * std::asin(rho);
      max_diff = std::max(max_diff, std::abs(alpha - ortho));
    }
    // Round-off of the backward map grows as 1e-16 / eps near rho ~ 1.
    EXPECT_LE(max_diff, eps * 1.0001 + 1e-13 / eps) << eps;
    EXPECT_GE(max_diff, eps * 0.9) << eps;
  }
}

TEST(MirrorBallTest, ForwardSolveConvergesFastEverywhere) {
  for (double eps : kEpsValues) {
    for (double theta = 0.0; theta <= M_PI_2; theta += M_PI_2 / 997) {
      const double alpha = ReflectionAngleFromIncidence(theta, eps);
      double solved;
      int iterations;
      ASSERT_TRUE(IncidenceFromReflectionAngle(alpha, eps, &solved, &iterations));
      EXPECT_LE(iterations, kMaxNewtonIterations) << eps << " " << theta;
      // g' >= 1, so the theta error is at most the alpha round-off.
      EXPECT_NEAR(solved, theta, 4 * kRoundOffRad) << eps << " " << theta;
    }
  }
}

TEST(MirrorBallTest, DirectionRoundTripThroughTheForwardMap) {
  std::mt19937 rng(11);
  for (double eps : kEpsValues) {
    if (eps == 0.0) continue;
    const MirrorBall ball(Eigen::Vector3d(-0.3, 0.25, 1.0), eps);
    for (int i = 0; i < 3000; ++i) {
      const Eigen::Vector3d dir = RandomUnit(rng);
      const MirrorBall::DirView view = ball.ViewDirection(dir);
      if (view.visibility != Visibility::kVisible) continue;
      if (view.theta_rad > 89.0 * M_PI / 180.0) continue;  // rim: see the pixel test
      const MirrorBall::RayHit hit = ball.ReflectRay(view.ray_in_cam);
      ASSERT_TRUE(hit.hits_ball);
      // The backward map resolves sin(theta) to a few ulps of the ray's
      // components (2.2e-16 each) over eps, so theta to that over cos(theta)
      // >= cos(89 deg), and the direction to twice that.
      const double tol = kRoundOffRad + 2.0 * 5e-16 / (eps * std::cos(view.theta_rad));
      EXPECT_NEAR(AngleBetween(hit.dir_in_cam, dir), 0.0, tol) << eps;
    }
  }
}

TEST(MirrorBallTest, DiscRoundTripIncludingEpsZero) {
  std::mt19937 rng(12);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  for (double eps : kEpsValues) {
    const MirrorBall ball(Eigen::Vector3d(0.1, 0.3, 1.0), eps);
    for (int i = 0; i < 3000; ++i) {
      const double rho = std::sqrt(u01(rng)) * 0.99;
      const double phi = 2 * M_PI * u01(rng);
      const Eigen::Vector2d disc(rho * std::cos(phi), rho * std::sin(phi));
      const MirrorBall::DirView view = ball.ViewDirection(ball.DirFromDisc(disc));
      ASSERT_EQ(view.visibility, Visibility::kVisible);
      EXPECT_NEAR((view.disc - disc).norm(), 0.0, 1e-12) << eps;
    }
  }
}

struct PixelCase {
  double eps;
  double focal_px;
};

class MirrorBallPixelTest : public ::testing::TestWithParam<PixelCase> {};

TEST_P(MirrorBallPixelTest, PixelDirectionPixelRoundTrip) {
  const PixelCase c = GetParam();
  const Camera cam(1200, 1000, c.focal_px, c.focal_px, 599.5, 499.5, {-0.02, 0.004, 0, 0, 0});
  // Slightly off-axis so the outline is an ellipse.
  const MirrorBall ball(Eigen::Vector3d(0.02, -0.01, 1.0), c.eps);
  std::mt19937 rng(13);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  int checked = 0;
  for (int i = 0; i < 4000; ++i) {
    // Rays uniformly in the ball's disc, the last 1e-6 of the rim included.
    const double rho = (i % 10 == 0) ? 1.0 - 1e-6 * u01(rng) : std::sqrt(u01(rng));
    const Eigen::Vector3d ray = RayAtDiscRadius(ball, rho, 2 * M_PI * u01(rng));
    Eigen::Vector2d px;
    ASSERT_TRUE(cam.PixelFromRay(ray, &px));
    Eigen::Vector3d ray_from_px;
    ASSERT_TRUE(cam.RayFromPixel(px, &ray_from_px));
    const MirrorBall::RayHit hit = ball.ReflectRay(ray_from_px);
    if (!hit.hits_ball) {
      // Only allowed within round-off of the outline.
      EXPECT_GT(rho, 1.0 - 1e-6);
      continue;
    }
    const MirrorBall::DirView view = ball.ViewDirection(hit.dir_in_cam);
    ASSERT_EQ(view.visibility, Visibility::kVisible);
    Eigen::Vector2d back;
    ASSERT_TRUE(cam.PixelFromRay(view.ray_in_cam, &back));
    EXPECT_NEAR((back - px).norm(), 0.0, kPixelRoundTripTolPx) << "rho " << rho;
    ++checked;
  }
  EXPECT_GT(checked, 3900);
}

// Focal lengths chosen so the ball's image radius is a few hundred pixels.
INSTANTIATE_TEST_SUITE_P(Distances, MirrorBallPixelTest,
                         ::testing::Values(PixelCase{1e-6, 3e8}, PixelCase{0.01, 3e4},
                                           PixelCase{0.1, 3e3}, PixelCase{0.5, 500},
                                           PixelCase{0.9, 150}));

TEST(MirrorBallTest, BlindConeBoundaryAndCentre) {
  for (double eps : {1e-6, 0.01, 0.1, 0.5, 0.9}) {
    const MirrorBall ball(Eigen::Vector3d(0.0, 0.0, 1.0), eps);
    const double half = std::asin(eps);
    const Eigen::Vector3d axis = ball.axis_in_cam();
    // Exactly at the boundary: visible, at the rim.
    const Eigen::Vector3d on = std::cos(half) * axis + std::sin(half) * ball.e2();
    const MirrorBall::DirView at_rim = ball.ViewDirection(on);
    ASSERT_EQ(at_rim.visibility, Visibility::kVisible) << eps;
    EXPECT_NEAR(at_rim.theta_rad, M_PI_2, 1e-7);
    // Just inside the blind cone: hidden. Straight behind: hidden.
    const double inside = half * (1.0 - 1e-9);
    EXPECT_EQ(ball.ViewDirection(std::cos(inside) * axis + std::sin(inside) * ball.e2()).visibility,
              Visibility::kBlindCone);
    EXPECT_EQ(ball.ViewDirection(axis).visibility, Visibility::kBlindCone);
    // Straight back at the camera: the centre of the ball's image.
    const MirrorBall::DirView centre = ball.ViewDirection(-axis);
    ASSERT_EQ(centre.visibility, Visibility::kVisible);
    EXPECT_NEAR(centre.theta_rad, 0.0, kRoundOffRad);
    EXPECT_NEAR(AngleBetween(centre.ray_in_cam, axis), 0.0, kRoundOffRad);
    const MirrorBall::RayHit hit = ball.ReflectRay(axis);
    ASSERT_TRUE(hit.hits_ball);
    EXPECT_NEAR(AngleBetween(hit.dir_in_cam, -axis), 0.0, kRoundOffRad);
  }
}

// Near the axis the reflected direction and the view direction of a
// direction stay unit vectors to rounding: the component perpendicular to the
// axis was computed with cancellation and came out 1e-7 off perpendicular 1e-9
// rad from the axis (found by fuzz/fuzz_targets.cc).
TEST(MirrorBallTest, DirectionsNearTheAxisStayUnitVectors) {
  const MirrorBall ball(Eigen::Vector3d(0.31, -0.17, 0.93).normalized(), 1e-6);
  Eigen::Vector3d e1, e2;
  e1 = ball.axis_in_cam().unitOrthogonal();
  e2 = ball.axis_in_cam().cross(e1);
  for (double beta = 5e-7; beta > 1e-15; beta *= 0.1) {
    for (int k = 0; k < 16; ++k) {
      const double phi = 2.0 * M_PI * k / 16;
      const Eigen::Vector3d ray = std::cos(beta) * ball.axis_in_cam() +
                                  std::sin(beta) * (std::cos(phi) * e1 + std::sin(phi) * e2);
      const MirrorBall::RayHit hit = ball.ReflectRay(ray);
      ASSERT_TRUE(hit.hits_ball) << beta;
      EXPECT_NEAR(hit.dir_in_cam.norm(), 1.0, kUnitNormTol) << beta << " " << phi;
      const MirrorBall::DirView view = ball.ViewDirection(hit.dir_in_cam);
      ASSERT_EQ(view.visibility, Visibility::kVisible);
      EXPECT_NEAR(view.ray_in_cam.norm(), 1.0, kUnitNormTol) << beta << " " << phi;
    }
  }
}

TEST(MirrorBallTest, RaysOutsideTheOutlineMiss) {
  const MirrorBall ball(Eigen::Vector3d(0.0, 0.0, 1.0), 0.1);
  const double half = std::asin(0.1);
  const double outside = half * (1.0 + 1e-12);
  EXPECT_FALSE(ball.ReflectRay({std::sin(outside), 0.0, std::cos(outside)}).hits_ball);
  EXPECT_TRUE(ball.ReflectRay({std::sin(half), 0.0, std::cos(half)}).hits_ball);
  EXPECT_FALSE(ball.ReflectRay({0.0, 0.0, -1.0}).hits_ball);  // pointing away
}

TEST(MirrorBallTest, ReflectedDirectionIsContinuousAtTheRim) {
  // Approaching the outline, directions converge to the grazing ray.
  const MirrorBall ball(Eigen::Vector3d(0.0, 0.1, 1.0), 0.2);
  const Eigen::Vector3d rim_dir = ball.DirFromDisc({0.0, 1.0});
  double previous = M_PI;
  for (double gap : {1e-2, 1e-4, 1e-6, 1e-8, 1e-10}) {
    const double angle = AngleBetween(ball.DirFromDisc({0.0, 1.0 - gap}), rim_dir);
    EXPECT_LT(angle, previous);
    // d(alpha)/d(rho) ~ 2 / sqrt(2 gap) near the rim.
    EXPECT_LT(angle, 3.0 * std::sqrt(gap));
    previous = angle;
  }
}

TEST(MirrorBallTest, ReproducesTheOrthographicErrorTableOfTheDesign) {
  // docs/conventions.md, why a finite distance: a centred ball unwrapped with the orthographic
  // mapping (direction from the pixel's radius in units of the outline's image
  // radius). Max and disc-area mean of the direction error, in degrees.
  struct Row {
    double distance_over_radius, max_deg, mean_deg;
  };
  // The table quotes 2-3 significant digits.
  constexpr double kTableRoundingDeg = 0.006;
  for (const Row row : {Row{5, 11.5, 6.8}, Row{10, 5.7, 3.6}, Row{20, 2.9, 1.9},
                        Row{50, 1.15, 0.76}, Row{100, 0.57, 0.38}}) {
    const double eps = 1.0 / row.distance_over_radius;
    const Camera cam(2000, 2000, 1000, 1000, 999.5, 999.5);
    const MirrorBall ball(Eigen::Vector3d::UnitZ(), eps);
    const double image_radius = cam.fx() * std::tan(std::asin(eps));
    double max_err = 0, sum = 0, weight = 0;
    constexpr int kSamples = 20000;
    for (int i = 0; i < kSamples; ++i) {
      const double rho = (i + 0.5) / kSamples;
      Eigen::Vector3d ray;
      ASSERT_TRUE(cam.RayFromPixel({cam.cx() + rho * image_radius, cam.cy()}, &ray));
      const MirrorBall::RayHit hit = ball.ReflectRay(ray);
      ASSERT_TRUE(hit.hits_ball);
      const Eigen::Vector3d ortho = MirrorBall(Eigen::Vector3d::UnitZ(), 0.0).DirFromDisc({rho, 0});
      const double err = AngleBetween(hit.dir_in_cam, ortho) * 180.0 / M_PI;
      max_err = std::max(max_err, err);
      sum += err * rho;  // area weight on the disc
      weight += rho;
    }
    const double rel_tol = row.max_deg < 1.2 ? 0.01 : 0.05;  // digits quoted
    EXPECT_NEAR(max_err, row.max_deg, rel_tol + kTableRoundingDeg) << row.distance_over_radius;
    EXPECT_NEAR(sum / weight, row.mean_deg, rel_tol + kTableRoundingDeg)
        << row.distance_over_radius;
  }
}

TEST(MirrorBallTest, FromCenterUsesTheRatioOnly) {
  const MirrorBall a = MirrorBall::FromCenter({0.3, 0.1, 2.0}, 0.05);
  const MirrorBall b = MirrorBall::FromCenter({3.0, 1.0, 20.0}, 0.5);
  constexpr double kUlps = 1e-15;  // a few ulps of values of order 0.01 to 1
  EXPECT_NEAR(a.eps(), b.eps(), kUlps);
  EXPECT_NEAR((a.axis_in_cam() - b.axis_in_cam()).norm(), 0.0, kUlps);
}

TEST(MirrorBallTest, DiscFrameIsOrthonormalAndImageAligned) {
  const MirrorBall ball(Eigen::Vector3d(0.3, -0.2, 1.0), 0.1);
  EXPECT_NEAR(ball.e1().dot(ball.e2()), 0.0, 1e-15);
  EXPECT_NEAR(ball.e1().dot(ball.axis_in_cam()), 0.0, 1e-15);
  EXPECT_NEAR(ball.e1().cross(ball.e2()).dot(ball.axis_in_cam()), 1.0, 1e-15);
  EXPECT_GT(ball.e1().x(), 0.9);  // ~ image x
  EXPECT_GT(ball.e2().y(), 0.9);  // ~ image y
}

}  // namespace
}  // namespace mb
