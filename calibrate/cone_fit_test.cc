#include "calibrate/cone_fit.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

namespace mb {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

struct Outline {
  std::vector<Eigen::Vector2d> points;
  int num_outliers = 0;
};

// Outline pixels of a ball over an arc of the given length, with Gaussian
// noise (px) along the image-plane normal direction (approximated by the
// radial direction from the outline's centre) and optional outliers pushed
// inwards (a stand or a highlight).
Outline MakeOutline(const Camera& cam, const MirrorBall& ball, int n, double arc_deg,
                    double noise_px, double outlier_fraction, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_px);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const double gamma = std::asin(ball.eps());
  Eigen::Vector2d centre;
  cam.PixelFromRay(ball.axis_in_cam(), &centre);
  Outline out;
  for (int i = 0; i < n; ++i) {
    const double phi = arc_deg / kRadToDeg * (i + 0.5) / n;
    const Eigen::Vector3d ray =
        std::cos(gamma) * ball.axis_in_cam() +
        std::sin(gamma) * (std::cos(phi) * ball.e1() + std::sin(phi) * ball.e2());
    Eigen::Vector2d px;
    EXPECT_TRUE(cam.PixelFromRay(ray, &px));
    const Eigen::Vector2d normal = (px - centre).normalized();
    double offset = noise(rng);
    if (u01(rng) < outlier_fraction) {
      offset -= 5.0 + 15.0 * u01(rng);
      ++out.num_outliers;
    }
    out.points.push_back(px + offset * normal);
  }
  return out;
}

double AxisErrorDeg(const ConeFitResult& fit, const MirrorBall& truth) {
  return std::atan2(fit.axis_in_cam.cross(truth.axis_in_cam()).norm(),
                    fit.axis_in_cam.dot(truth.axis_in_cam())) *
         kRadToDeg;
}

struct FitCase {
  double eps;
  double focal_px;
};

class ConeFitTest : public ::testing::TestWithParam<FitCase> {};

TEST_P(ConeFitTest, RecoversTheConeFromANoisyFullOutline) {
  const FitCase c = GetParam();
  const Camera cam(4000, 3000, c.focal_px, c.focal_px, 1999.5, 1499.5);
  const MirrorBall truth(Eigen::Vector3d(0.08, -0.05, 1.0), c.eps);
  const Outline outline = MakeOutline(cam, truth, 720, 360, 0.1, 0.0, 1);
  const ConeFitResult fit = FitOutlineCone(cam, outline.points);
  ASSERT_TRUE(fit.converged) << fit.message;
  // Radius >= 200 px with 0.1 px noise on 720 points: the centre is known to
  // ~0.1 / sqrt(360) px, i.e. far below the 0.005-degree axis target.
  constexpr double kAxisTolDeg = 0.005;
  constexpr double kEpsRelTol = 1e-3;
  EXPECT_LT(AxisErrorDeg(fit, truth), kAxisTolDeg);
  EXPECT_NEAR(fit.eps / c.eps, 1.0, kEpsRelTol);
  EXPECT_NEAR(fit.rms_px, 0.1, 0.02);
  ASSERT_TRUE(fit.covariance_ok);
  // The reported sigma must be honest: the error is within 4 sigma.
  EXPECT_LT(AxisErrorDeg(fit, truth), 4.0 * fit.axis_sigma_deg + 1e-9);
  EXPECT_LT(std::abs(fit.eps / c.eps - 1.0), 4.0 * fit.eps_sigma_rel + 1e-12);
  EXPECT_GT(fit.predicted_direction_error_deg, 0.0);
}

// Image radius ~300 px in each case: from a telephoto far away (eps = 1e-5)
// to a ball close to a wide lens (eps = 0.7).
INSTANTIATE_TEST_SUITE_P(Distances, ConeFitTest,
                         ::testing::Values(FitCase{1e-5, 3e7}, FitCase{1e-3, 3e5},
                                           FitCase{0.05, 6000}, FitCase{0.3, 950},
                                           FitCase{0.7, 300}));

TEST(ConeFitTest, RejectsOutliersWithTheRobustLoss) {
  const Camera cam(3000, 2000, 2500, 2500, 1499.5, 999.5);
  const MirrorBall truth(Eigen::Vector3d(-0.1, 0.12, 1.0), 0.1);
  const Outline outline = MakeOutline(cam, truth, 600, 360, 0.15, 0.2, 2);
  const ConeFitResult fit = FitOutlineCone(cam, outline.points);
  ASSERT_TRUE(fit.converged) << fit.message;
  constexpr double kAxisTolDeg = 0.01;  // 20 % outliers cost little accuracy
  EXPECT_LT(AxisErrorDeg(fit, truth), kAxisTolDeg);
  EXPECT_NEAR(fit.eps / 0.1, 1.0, 2e-3);
  const int rejected = fit.num_points - fit.num_inliers;
  EXPECT_GE(rejected, outline.num_outliers * 9 / 10);
  EXPECT_LE(rejected, outline.num_outliers + 15);
}

TEST(ConeFitTest, PartialArcStillFitsAndReportsLargerUncertainty) {
  const Camera cam(3000, 2000, 2500, 2500, 1499.5, 999.5);
  const MirrorBall truth(Eigen::Vector3d(0.05, 0.02, 1.0), 0.1);
  const ConeFitResult full =
      FitOutlineCone(cam, MakeOutline(cam, truth, 360, 360, 0.2, 0, 3).points);
  const ConeFitResult quarter =
      FitOutlineCone(cam, MakeOutline(cam, truth, 360, 90, 0.2, 0, 3).points);
  ASSERT_TRUE(full.converged && quarter.converged);
  EXPECT_GT(quarter.axis_sigma_deg, 2.0 * full.axis_sigma_deg);
  EXPECT_LT(AxisErrorDeg(quarter, truth), 4.0 * quarter.axis_sigma_deg + 1e-9);
  // docs/algorithms.md: 90 degrees of arc with 0.2 px noise still gives the axis to
  // about a thousandth of a degree with known intrinsics.
  EXPECT_LT(AxisErrorDeg(quarter, truth), 0.01);
}

TEST(ConeFitTest, TooFewPointsIsAReportedOutcome) {
  const Camera cam(100, 100, 100, 100, 50, 50);
  const ConeFitResult fit = FitOutlineCone(cam, {{1, 1}, {2, 2}});
  EXPECT_FALSE(fit.converged);
  EXPECT_FALSE(fit.message.empty());
}

}  // namespace
}  // namespace mb
