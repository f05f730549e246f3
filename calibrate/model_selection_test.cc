#include "calibrate/model_selection.h"

#include <cmath>

#include <gtest/gtest.h>

#include "calibrate/test_outlines.h"
#include "core/error.h"

namespace mb {
namespace {

using testing_outlines::BallAt;
using testing_outlines::OutlinePixels;

// The targets for the intrinsics.
constexpr double kFocalRelTol = 0.005;
constexpr double kK1Tol = 0.01;
// Edge noise of the detector on renders (px RMS, measured 0.13 to 0.16).
constexpr double kNoisePx = 0.15;

bool Contains(const std::string& s, const std::string& part) {
  return s.find(part) != std::string::npos;
}

const ModelCandidate* Step(const ModelSelectionResult& r, const std::string& adds) {
  for (const ModelCandidate& c : r.candidates) {
    if (c.adds == adds) return &c;
  }
  return nullptr;
}

// A camera whose focal length is a stated assumption (50 % uncertainty).
IntrinsicsPrior AssumedFocal(const Camera& truth, double focal_factor) {
  IntrinsicsPrior prior;
  prior.camera =
      Camera(truth.width(), truth.height(), truth.fx() * focal_factor, truth.fy() * focal_factor,
             0.5 * (truth.width() - 1), 0.5 * (truth.height() - 1));
  prior.focal_words = "the assumed focal length";
  prior.focal_sigma_rel = 0.5;
  return prior;
}

const Camera kTruth(1600, 1200, 1200, 1200, 799.5, 599.5);

TEST(ModelSelectionTest, ACentredBallKeepsTheFocalLength) {
  const auto edges = OutlinePixels(kTruth, BallAt(0.0, 0.0, 0.1), 1200, 360, kNoisePx, 1);
  const ModelSelectionResult r = SelectCameraModel(AssumedFocal(kTruth, 1.15), {edges});
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_EQ(r.chosen, "fixed");
  ASSERT_NE(Step(r, "focal"), nullptr);
  EXPECT_FALSE(Step(r, "focal")->accepted);
  EXPECT_TRUE(Contains(Step(r, "focal")->verdict, "not determined")) << Step(r, "focal")->verdict;
  EXPECT_TRUE(Contains(r.reason, "too close to the centre to tell the focal length")) << r.reason;
  EXPECT_EQ(r.fit.camera.fx(), 1200 * 1.15);
  // What keeping it costs is said, as a number.
  EXPECT_GT(r.kept_direction_error_median_deg, 0.0);
  EXPECT_TRUE(Contains(r.reason, "median over the ball")) << r.reason;
}

TEST(ModelSelectionTest, AnOffAxisBallFitsTheFocalLength) {
  const auto edges = OutlinePixels(kTruth, BallAt(25.0, 20.0, 0.1), 1200, 360, kNoisePx, 2);
  const ModelSelectionResult r = SelectCameraModel(AssumedFocal(kTruth, 1.15), {edges});
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_EQ(r.chosen, "focal") << r.reason;
  EXPECT_NEAR(r.fit.camera.fx() / 1200.0, 1.0, kFocalRelTol);
  EXPECT_TRUE(Contains(r.reason, "Focal length fitted")) << r.reason;
  // The angle stated is the fitted camera's (25 deg), not the assumed one's
  // (about 22 deg with a focal length 15 % long).
  ASSERT_EQ(r.off_axis_deg.size(), 1u);
  EXPECT_NEAR(r.off_axis_deg[0], 25.0, 0.1);
  EXPECT_TRUE(Contains(r.reason, "The ball is 25.0 deg from the image centre")) << r.reason;
  // One outline: the principal point is not determined, distortion not tried.
  EXPECT_FALSE(Step(r, "principal")->accepted);
  EXPECT_TRUE(Contains(r.reason, "One outline cannot separate lens distortion")) << r.reason;
}

// A focal length from EXIF (3 %), as on a real photo.
IntrinsicsPrior ExifFocalPrior(const Camera& truth) {
  IntrinsicsPrior prior = AssumedFocal(truth, 1.0);
  prior.focal_words = "the EXIF focal length";
  prior.focal_sigma_rel = 0.03;
  return prior;
}

// One off-axis ellipse has five numbers; with the focal length kept, the
// ball's axis and eps and the principal point are five too, so the fit
// "determines" the principal point from the ellipse's tilt alone, and any
// outline error (ghosting of a misaligned bracket, the stand) moves it by
// hundreds of pixels with a sigma of a few (issue 27: five real photos). One
// outline never frees it: it stays at the image centre.
TEST(ModelSelectionTest, OneOutlineKeepsThePrincipalPointAtTheCentre) {
  // A close ball far off axis, with the edge noise of a good detection.
  const MirrorBall ball = BallAt(30.0, 35.0, 0.3);
  // Ghosting: a second image of the outline shifted by 3 px towards azimuth
  // 0 widens that side (the union of two outlines).
  auto ghosted = OutlinePixels(kTruth, ball, 2000, 360, 0.05, 5);
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  for (const Eigen::Vector2d& p : ghosted) centre += p / double(ghosted.size());
  for (Eigen::Vector2d& p : ghosted) {
    const Eigen::Vector2d out = (p - centre).normalized();
    p += 3.0 * std::max(0.0, out.x()) * out;
  }
  for (const auto& edges : {OutlinePixels(kTruth, ball, 2000, 360, 0.05, 5), ghosted}) {
    const ModelSelectionResult r = SelectCameraModel(ExifFocalPrior(kTruth), {edges});
    ASSERT_TRUE(r.ok) << r.message;
    EXPECT_FALSE(r.fit.free.principal) << r.chosen << ": " << r.reason;
    EXPECT_EQ(r.fit.camera.cx(), 799.5);
    EXPECT_EQ(r.fit.camera.cy(), 599.5);
    const ModelCandidate* principal = Step(r, "principal");
    ASSERT_NE(principal, nullptr);
    EXPECT_FALSE(principal->accepted);
    EXPECT_TRUE(Contains(principal->verdict, "from one outline")) << principal->verdict;
    EXPECT_TRUE(Contains(r.reason, "principal point")) << r.reason;
  }
}

TEST(ModelSelectionTest, ThreeBallsWithDistortionFitK1) {
  const Camera truth(1200, 900, 600, 600, 606.5, 444.5, {-0.1, 0, 0, 0, 0});
  std::vector<std::vector<Eigen::Vector2d>> edges;
  int seed = 10;
  for (const MirrorBall& ball :
       {BallAt(1.0, 0.0, 0.15), BallAt(25.0, 30.0, 0.15), BallAt(44.0, 217.0, 0.15)}) {
    edges.push_back(OutlinePixels(truth, ball, 600, 360, kNoisePx, seed++));
  }
  const ModelSelectionResult r = SelectCameraModel(AssumedFocal(truth, 1.15), edges);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_TRUE(r.fit.free.focal && r.fit.free.k1) << r.chosen << ": " << r.reason;
  EXPECT_NEAR(r.fit.camera.fx() / 600.0, 1.0, kFocalRelTol);
  EXPECT_NEAR(r.fit.camera.distortion()[0], -0.1, kK1Tol);
  EXPECT_TRUE(Contains(r.reason, "Radial distortion fitted")) << r.reason;
}

TEST(ModelSelectionTest, GivenIntrinsicsAreKept) {
  const auto edges = OutlinePixels(kTruth, BallAt(25.0, 20.0, 0.1), 1200, 360, kNoisePx, 3);
  IntrinsicsPrior prior = AssumedFocal(kTruth, 1.0);
  prior.focal_given = true;
  prior.focal_words = "the focal length from the command line";
  const ModelSelectionResult r = SelectCameraModel(prior, {edges});
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_FALSE(r.fit.free.focal);
  EXPECT_EQ(Step(r, "focal")->verdict, "given: kept");
  EXPECT_TRUE(Contains(r.reason, "as given")) << r.reason;
}

TEST(ModelSelectionTest, HeldOutArcsRejectAModelThatFitsASystematicEdgeError) {
  // The focal length is right, but 40 deg of the outline lie 1 px outside
  // (a highlight or a soft background bleeding into the edge). Fitting f
  // explains part of it: the information criterion alone would take it;
  // the held-out arcs do not improve.
  const MirrorBall ball = BallAt(6.0, 20.0, 0.1);
  auto edges = OutlinePixels(kTruth, ball, 1200, 360, kNoisePx, 1);
  Eigen::Vector2d centre;
  ASSERT_TRUE(kTruth.PixelFromRay(ball.axis_in_cam(), &centre));
  for (size_t i = 0; i < edges.size() * 40 / 360; ++i) {
    edges[i] += 1.0 * (edges[i] - centre).normalized();
  }
  const ModelSelectionResult r = SelectCameraModel(AssumedFocal(kTruth, 1.0), {edges});
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_EQ(r.chosen, "fixed") << r.reason;
  const ModelCandidate* focal = Step(r, "focal");
  ASSERT_NE(focal, nullptr);
  EXPECT_LT(focal->delta_bic, 0.0);
  EXPECT_GE(focal->held_out_cost, focal->held_out_cost_current);
  EXPECT_TRUE(Contains(focal->verdict, "held-out")) << focal->verdict;
}

TEST(ModelSelectionTest, AForcedModelIsFittedWithAWarning) {
  const auto edges = OutlinePixels(kTruth, BallAt(2.0, 0.0, 0.1), 1200, 360, kNoisePx, 4);
  ModelSelectionOptions options;
  options.choice = ModelChoice::kFocal;
  const ModelSelectionResult r = SelectCameraModel(AssumedFocal(kTruth, 1.1), {edges}, options);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_TRUE(r.forced);
  EXPECT_EQ(r.chosen, "focal");
  EXPECT_TRUE(Contains(r.reason, "--model focal")) << r.reason;
  EXPECT_TRUE(Contains(r.reason, "Warning: the focal length is not determined")) << r.reason;
}

TEST(ModelSelectionTest, ModelNamesParse) {
  EXPECT_EQ(ParseModelChoice("auto"), ModelChoice::kAuto);
  EXPECT_EQ(ParseModelChoice("fixed"), ModelChoice::kFixed);
  EXPECT_EQ(ParseModelChoice("focal"), ModelChoice::kFocal);
  EXPECT_EQ(ParseModelChoice("focal+principal"), ModelChoice::kFocalPrincipal);
  EXPECT_EQ(ParseModelChoice("full"), ModelChoice::kFull);
  EXPECT_EQ(ParseModelChoice("focal+principal+k1"), ModelChoice::kFull);
  EXPECT_FALSE(ParseModelChoice("everything").has_value());
  ModelSelectionOptions bad;
  bad.held_out_arcs = 5;
  EXPECT_THROW(SelectCameraModel(AssumedFocal(kTruth, 1.0), {}, bad), InputError);
}

}  // namespace
}  // namespace mb
