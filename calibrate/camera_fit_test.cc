#include "calibrate/camera_fit.h"

#include <cmath>
#include <iostream>
#include <random>

#include <gtest/gtest.h>

#include "calibrate/cone_residual.h"
#include "calibrate/test_outlines.h"

namespace mb {
namespace {

using testing_outlines::BallAt;
using testing_outlines::kRadToDeg;
using testing_outlines::OutlinePixels;

double AngleDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b)) * kRadToDeg;
}

Camera WithFocal(const Camera& c, double f) {
  return Camera(c.width(), c.height(), f, f * c.fy() / c.fx(), c.cx(), c.cy(), c.distortion());
}

TEST(ConeResidualTest, ImplicitUndistortionDerivativesMatchCentralDifferences) {
  // The functor's Jacobian (autodiff through one Newton step at the converged
  // undistortion) against central differences of its own double evaluation.
  const Eigen::Vector2d pixel(1710.0, 310.0);
  const std::array<double, 3> fixed = {0.001, -0.002, 0.01};
  const double aspect = 1.01;
  std::unique_ptr<ceres::CostFunction> cost(
      internal::PixelConeResidual::Create(pixel, aspect, fixed));
  double focal = 1500.0, principal[2] = {960.0, 540.0}, k1 = -0.12, k2 = 0.03;
  // The axis is parametrised by its image (a pixel), two values.
  double axis_px[2] = {1560.0, 240.0};
  double gamma = 0.1;
  double* params[6] = {&focal, principal, &k1, &k2, axis_px, &gamma};
  const std::vector<int32_t>& sizes = cost->parameter_block_sizes();
  ASSERT_EQ(sizes.size(), 6u);
  double residual = 0.0;
  double j0[1], j1[2], j2[1], j3[1], j4[3], j5[1];
  double* jacobians[6] = {j0, j1, j2, j3, j4, j5};
  ASSERT_TRUE(cost->Evaluate(params, &residual, jacobians));
  // Relative agreement: central differences in double carry ~1e-8 error.
  constexpr double kRelTol = 1e-6;
  for (int b = 0; b < 6; ++b) {
    for (int k = 0; k < sizes[b]; ++k) {
      const double saved = params[b][k];
      const double h = 1e-6 * std::max(1.0, std::abs(saved));
      double plus = 0.0, minus = 0.0;
      params[b][k] = saved + h;
      ASSERT_TRUE(cost->Evaluate(params, &plus, nullptr));
      params[b][k] = saved - h;
      ASSERT_TRUE(cost->Evaluate(params, &minus, nullptr));
      params[b][k] = saved;
      const double numeric = (plus - minus) / (2.0 * h);
      EXPECT_NEAR(jacobians[b][k], numeric, kRelTol * std::max(1.0, std::abs(numeric)))
          << "block " << b << " component " << k;
    }
  }
}

TEST(ConeResidualTest, UndistortionInvertsTheDistortionLikeTheCamera) {
  const Camera cam(2000, 1500, 1400, 1400, 1000, 750, {-0.25, 0.08, 0.001, -0.0005, 0.0});
  const auto d = cam.distortion();
  for (double xd : {-0.6, -0.2, 0.0, 0.3, 0.55}) {
    for (double yd : {-0.4, 0.1, 0.45}) {
      double x, y;
      ASSERT_TRUE(internal::UndistortNormalized(d.data(), xd, yd, &x, &y));
      double rx, ry;
      DistortNormalized(d.data(), x, y, &rx, &ry);
      constexpr double kRoundTripTol = 1e-13;  // normalised units
      EXPECT_NEAR(rx, xd, kRoundTripTol);
      EXPECT_NEAR(ry, yd, kRoundTripTol);
      Eigen::Vector2d via_camera;
      ASSERT_TRUE(cam.Undistort({xd, yd}, &via_camera));
      EXPECT_NEAR(via_camera.x(), x, 1e-12);
      EXPECT_NEAR(via_camera.y(), y, 1e-12);
    }
  }
  // k1 = -0.25 alone folds over at r = 1 / sqrt(0.75) = 1.155, whose image
  // is at r_d = 0.770: beyond it there is no answer.
  const double k1_only[5] = {-0.25, 0, 0, 0, 0};
  double x, y;
  EXPECT_TRUE(internal::UndistortNormalized(k1_only, 0.76, 0.0, &x, &y));
  EXPECT_FALSE(internal::UndistortNormalized(k1_only, 0.78, 0.0, &x, &y));
}

TEST(CameraFitTest, OneOffAxisBallDeterminesTheFocalLength) {
  const Camera truth(1600, 1200, 1200, 1200, 799.5, 599.5);
  const MirrorBall ball = BallAt(25.0, 20.0, 0.1);
  const auto edges = OutlinePixels(truth, ball, 1200, 360, 0.1, 1);
  const Camera start = WithFocal(truth, 1200 * 1.15);  // 15 % off
  const CameraFitResult fixed = FitCameraAndBalls(start, {}, {edges}, {});
  ASSERT_TRUE(fixed.converged) << fixed.message;
  FreeIntrinsics free;
  free.focal = true;
  const CameraFitResult fit = FitCameraAndBalls(start, free, {edges}, {fixed.balls[0].cone});
  ASSERT_TRUE(fit.converged) << fit.message;
  ASSERT_TRUE(fit.covariance_ok);
  // docs/algorithms.md: ~0.2 % at 20 deg off axis (for a smaller ball); the issue's
  // target is 0.5 %.
  constexpr double kFocalRelTol = 0.005;
  EXPECT_NEAR(fit.camera.fx() / 1200.0, 1.0, kFocalRelTol);
  EXPECT_LT(std::abs(fit.camera.fx() - 1200.0), 4.0 * fit.sigma[kFocal] + 1e-9);
  EXPECT_LT(fit.sigma[kFocal] / 1200.0, 0.005);
  // The axis inherits the focal length's uncertainty (its angle from the
  // optical axis scales with 1 / f); the reported sigma must cover it.
  EXPECT_LT(AngleDeg(fit.balls[0].cone.axis_in_cam, ball.axis_in_cam()),
            4.0 * fit.balls[0].axis_sigma_deg);
  EXPECT_NEAR(fit.balls[0].cone.eps / 0.1, 1.0, 4.0 * fit.balls[0].eps_sigma_rel);
  EXPECT_NEAR(fit.balls[0].rms_px, 0.1, 0.02);
  // The wrong focal length is visible in the residuals of the fixed fit.
  EXPECT_GT(fixed.balls[0].rms_px, 2.0 * fit.balls[0].rms_px);
}

// What the rim reflects biases the edge over whole arcs of the outline (a
// bright window, a dark doorway): errors correlated along it, which the
// residuals' variance over independent points understates by about the
// square root of the points per arc. The balls' sigmas must cover the error
// such a bias causes; with independent noise alone they stay about the
// least-squares ones.
TEST(CameraFitTest, SigmasCoverAnEdgeBiasOverAnArcOfTheOutline) {
  const Camera camera(1600, 1200, 1500, 1500, 799.5, 599.5);
  const MirrorBall ball = BallAt(10.0, 30.0, 0.1);
  constexpr int kPoints = 1500;
  const std::vector<Eigen::Vector2d> noisy = OutlinePixels(camera, ball, kPoints, 360, 0.05, 7);
  // A bias of up to 1.5 px inwards over a 70-degree arc, smooth (a raised
  // cosine), as a strong reflection edge next to the rim gives.
  Eigen::Vector2d centre;
  ASSERT_TRUE(camera.PixelFromRay(ball.axis_in_cam(), &centre));
  std::vector<Eigen::Vector2d> biased = noisy;
  constexpr double kArcDeg = 70.0, kBiasPx = 1.5;
  for (int i = 0; i < kPoints; ++i) {
    const double phi_deg = 360.0 * (i + 0.5) / kPoints;
    if (phi_deg > kArcDeg) continue;
    const double w = 0.5 - 0.5 * std::cos(2.0 * M_PI * phi_deg / kArcDeg);
    biased[i] -= kBiasPx * w * (biased[i] - centre).normalized();
  }
  const CameraFitResult independent = FitCameraAndBalls(camera, {}, {noisy}, {});
  const CameraFitResult correlated = FitCameraAndBalls(camera, {}, {biased}, {});
  ASSERT_TRUE(independent.converged && correlated.converged) << correlated.message;
  ASSERT_TRUE(independent.covariance_ok && correlated.covariance_ok);
  // Independent noise: the clustered sigma is a noisy estimate of the same
  // thing (16 arcs), so it may exceed the least-squares one a little.
  constexpr double kIndependentInflationMax = 1.6;
  EXPECT_LT(independent.arc_correlation_inflation, kIndependentInflationMax);
  const BallFit& b = correlated.balls[0];
  const double axis_error = AngleDeg(b.cone.axis_in_cam, ball.axis_in_cam());
  const double eps_error = std::abs(b.cone.eps / ball.eps() - 1.0);
  std::cout << "arc bias: axis error " << axis_error << " deg (sigma " << b.axis_sigma_deg
            << "), eps error " << eps_error << " (sigma " << b.eps_sigma_rel << "), inflation "
            << correlated.arc_correlation_inflation << "\n";
  // The error is well above what independent errors of this RMS would give.
  EXPECT_GT(correlated.arc_correlation_inflation, 3.0);
  // Within 4 sigma. The sandwich estimates the spread of arc biases from 16
  // arcs, of which one is biased here: the error is one draw (measured: 3.0
  // sigma for the axis, 2.4 for eps; with the least-squares sigmas alone, 23
  // and 17 sigma).
  constexpr double kCoverSigmas = 4.0;
  EXPECT_LT(axis_error, kCoverSigmas * b.axis_sigma_deg);
  EXPECT_LT(eps_error, kCoverSigmas * b.eps_sigma_rel);
}

TEST(CameraFitTest, ACentredBallDoesNotDetermineTheFocalLength) {
  const Camera truth(1600, 1200, 1200, 1200, 799.5, 599.5);
  const MirrorBall ball = BallAt(0.5, 0.0, 0.1);
  const auto edges = OutlinePixels(truth, ball, 1200, 360, 0.1, 2);
  // Fitted with a focal length 8 % off, then assessed with f free: the
  // outline is a circle for every f, so sigma(f) is a large fraction of f
  // (and fitting f would leave the solver wandering along a flat valley).
  const Camera start = WithFocal(truth, 1300);
  const CameraFitResult fixed = FitCameraAndBalls(start, {}, {edges}, {});
  ASSERT_TRUE(fixed.converged) << fixed.message;
  EXPECT_LT(fixed.balls[0].rms_px, 0.12);  // the wrong f does not show
  FreeIntrinsics free;
  free.focal = true;
  const CameraFitResult assessed =
      AssessCameraAndBalls(start, free, {edges}, {fixed.balls[0].cone});
  ASSERT_TRUE(assessed.covariance_ok);
  EXPECT_GT(assessed.sigma[kFocal] / start.fx(), 0.2);
  // The off-axis ball of the previous test, assessed the same way, is
  // determined to a small fraction.
  const MirrorBall off_axis = BallAt(25.0, 20.0, 0.1);
  const auto off_edges = OutlinePixels(truth, off_axis, 1200, 360, 0.1, 1);
  const CameraFitResult off_fixed = FitCameraAndBalls(truth, {}, {off_edges}, {});
  const CameraFitResult off_assessed =
      AssessCameraAndBalls(truth, free, {off_edges}, {off_fixed.balls.at(0).cone});
  ASSERT_TRUE(off_assessed.covariance_ok);
  EXPECT_LT(off_assessed.sigma[kFocal] / truth.fx(), 0.005);
}

TEST(CameraFitTest, OnePhotoCannotSeparateFocalLengthFromDistortion) {
  // docs/algorithms.md: on one outline, k1 and f trade off. Assessed at the truth
  // with both free, their correlation is near 1.
  const Camera truth(1600, 1200, 1200, 1200, 799.5, 599.5, {-0.1, 0, 0, 0, 0});
  const MirrorBall ball = BallAt(22.0, 30.0, 0.1);
  const auto edges = OutlinePixels(truth, ball, 1200, 360, 0.1, 3);
  const CameraFitResult fixed = FitCameraAndBalls(truth, {}, {edges}, {});
  ASSERT_TRUE(fixed.converged) << fixed.message;
  FreeIntrinsics free;
  free.focal = free.k1 = true;
  const CameraFitResult assessed =
      AssessCameraAndBalls(truth, free, {edges}, {fixed.balls[0].cone});
  ASSERT_TRUE(assessed.covariance_ok);
  EXPECT_GT(std::abs(assessed.correlation(kFocal, kK1)), 0.99);
  EXPECT_GT(assessed.max_abs_correlation[kK1], 0.99);
}

TEST(CameraFitTest, ThreeBallsDetermineFocalPrincipalPointAndK1) {
  const Camera truth(1600, 1200, 1200, 1200, 812.0, 590.0, {-0.1, 0, 0, 0, 0});
  // One ball near the centre, one half-way, one near a corner: distortion
  // grows with r^2, so different radii separate it from the focal length.
  const std::vector<MirrorBall> balls = {BallAt(1.0, 0.0, 0.15), BallAt(20.0, 35.0, 0.15),
                                         BallAt(33.0, 215.0, 0.15)};
  std::vector<std::vector<Eigen::Vector2d>> edges;
  for (size_t b = 0; b < balls.size(); ++b) {
    edges.push_back(OutlinePixels(truth, balls[b], 900, 360, 0.1, 10 + b));
  }
  const Camera start(1600, 1200, 1100, 1100, 799.5, 599.5);
  FreeIntrinsics free;
  free.focal = free.principal = free.k1 = true;
  const CameraFitResult fit = FitCameraAndBalls(start, free, edges, {});
  ASSERT_TRUE(fit.converged) << fit.message;
  ASSERT_TRUE(fit.covariance_ok);
  // The targets: focal length within 0.5 %, k1 within 0.01.
  EXPECT_NEAR(fit.camera.fx() / 1200.0, 1.0, 0.005);
  EXPECT_NEAR(fit.camera.distortion()[0], -0.1, 0.01);
  EXPECT_LT(std::abs(fit.camera.fx() - 1200.0), 4.0 * fit.sigma[kFocal]);
  EXPECT_NEAR(fit.camera.cx(), 812.0, 4.0 * fit.sigma[kCx] + 1e-9);
  EXPECT_NEAR(fit.camera.cy(), 590.0, 4.0 * fit.sigma[kCy] + 1e-9);
  EXPECT_LT(std::abs(fit.camera.distortion()[0] + 0.1), 4.0 * fit.sigma[kK1]);
  for (size_t b = 0; b < balls.size(); ++b) {
    EXPECT_LT(AngleDeg(fit.balls[b].cone.axis_in_cam, balls[b].axis_in_cam()),
              4.0 * fit.balls[b].axis_sigma_deg);
    EXPECT_NEAR(fit.balls[b].cone.eps / 0.15, 1.0, 4.0 * fit.balls[b].eps_sigma_rel);
  }
}

struct EpsCase {
  double eps;
  double focal_px;
};

class CameraFitEpsTest : public ::testing::TestWithParam<EpsCase> {};

TEST_P(CameraFitEpsTest, FitsWithFreeIntrinsicsFromTelephotoToClose) {
  // ~300 px image radius in each case; the ball is 15 % of the field of view
  // off axis so that the fit has something to determine.
  const EpsCase c = GetParam();
  const Camera truth(2000, 2000, c.focal_px, c.focal_px, 999.5, 999.5);
  // Off axis by 600 px of the image or less, so that the far side of the
  // outline stays within 70 deg of the optical axis.
  const double off_deg =
      std::min(std::atan(600.0 / c.focal_px) * kRadToDeg, 70.0 - std::asin(c.eps) * kRadToDeg);
  const MirrorBall ball = BallAt(off_deg, 45.0, c.eps);
  const auto edges = OutlinePixels(truth, ball, 720, 360, 0.1, 4);
  FreeIntrinsics free;
  free.focal = true;
  const CameraFitResult fit =
      FitCameraAndBalls(WithFocal(truth, c.focal_px * 1.05), free, {edges}, {});
  ASSERT_TRUE(fit.converged) << fit.message;
  ASSERT_TRUE(fit.covariance_ok);
  EXPECT_NEAR(fit.balls[0].cone.eps / c.eps, 1.0, 5.0 * fit.balls[0].eps_sigma_rel + 1e-9);
  EXPECT_LT(std::abs(fit.camera.fx() / c.focal_px - 1.0),
            5.0 * fit.sigma[kFocal] / c.focal_px + 1e-9);
  EXPECT_NEAR(fit.balls[0].rms_px, 0.1, 0.02);
}

INSTANTIATE_TEST_SUITE_P(Distances, CameraFitEpsTest,
                         ::testing::Values(EpsCase{1e-5, 3e7}, EpsCase{0.05, 6000},
                                           EpsCase{0.7, 300}));

TEST(CameraFitTest, DirectionChangeIsZeroForTheSameCalibrationAndGrowsWithFocalError) {
  // The same outline calibrated with a focal length off by 1 % and by 5 %
  // (the cone refitted each time): the directions move, more for 5 %.
  const Camera cam(1600, 1200, 1200, 1200, 799.5, 599.5);
  const MirrorBall ball = BallAt(20.0, 0.0, 0.1);
  const auto edges = OutlinePixels(cam, ball, 720, 360, 0.0, 5);
  auto cone_under = [&](const Camera& c) {
    const CameraFitResult fit = FitCameraAndBalls(c, {}, {edges}, {});
    EXPECT_TRUE(fit.converged) << fit.message;
    return fit.balls.at(0).cone;
  };
  const OutlineCone truth = cone_under(cam);
  // Outside a 10-degree rim band: closer to the rim, the misfit of the wrong
  // f's cone sends pixels off the ball.
  constexpr double kRimBandDeg = 10.0;
  EXPECT_LT(MaxDirectionChangeDeg(cam, truth, cam, truth, kRimBandDeg), 1e-9);
  const Camera off1 = WithFocal(cam, 1212), off5 = WithFocal(cam, 1260);
  const double small = MaxDirectionChangeDeg(cam, truth, off1, cone_under(off1), kRimBandDeg);
  const double large = MaxDirectionChangeDeg(cam, truth, off5, cone_under(off5), kRimBandDeg);
  EXPECT_GT(small, 0.01);
  EXPECT_GT(large, 3.0 * small);
}

}  // namespace
}  // namespace mb
