#include "capture/detect.h"
#include "capture/internal/classic.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <random>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "capture/detect_candidates.h"
#include "capture/detect_edges.h"
#include "capture/detect_ellipse_fit.h"
#include "core/error.h"
#include "core/image_io.h"
#include "core/mirror_ball.h"
#include "core/outline.h"
#include "mapgen/projection.h"
#include "synth/render.h"
#include "synth/scene.h"
#include "synth/sensor.h"
#include "tests/scratch_dir.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using detect_internal::EllipseFitOptions;
using detect_internal::FitEllipseRobust;

// Targets of the issue (photo px), on 8-bit renders with shot and read noise.
// Full outline, radius >= 200 px: centre and semi-axes, median over seeds.
constexpr double kFullOutlineTolPx = 0.05;
// 20 % of the outline cut by the frame or hidden by a stand.
constexpr double kPartialOutlineTolPx = 0.2;
// A ball of radius 20 px.
constexpr double kSmallBallTolPx = 0.3;
// Axis ratio of a strongly elliptical outline: the fit must find the ellipse
// (ratio 1.39 here), to 1 % (a circle would be 39 % off).
constexpr double kAxisRatioTol = 0.01;
// ... and its axes to within the partial-outline tolerance (the sun's
// highlight sits on the rim in that view).
constexpr double kEllipticalAxesTolPx = 0.3;
// Real photos: the bounding square agrees with the hand annotation within 1 %
// of the radius plus 3 px (the annotations are hand-placed on the originals).
constexpr double kAnnotationRelTol = 0.01;
constexpr double kAnnotationAbsTolPx = 3.0;
// The environment itself seen behind the ball: the rim reflects what lies
// just behind the ball, so it has little contrast against a plain wall and
// none where both sides clip. Measured 0.27 px (centre) and 0.44 px (axes)
// on the scene below (0.19 and 0.35 px when the strongest edge was taken
// rather than the outermost strong one); the 0.2 px target for
// partial outlines is not met on such scenes, so this guards the figure
// reached, not the target.
constexpr double kLowContrastRimTolPx = 0.5;
// A ball whose reflection clips along part of its rim: the edge points there
// are dropped (they lie where the clipping ends), and what remains of the
// outline is less than half of it.
constexpr double kClippedRimTolPx = 2.0;
// A ball in a forest, the environment behind it: its rim has little
// contrast against the foliage beside it (0.60 and 0.34 px measured).
constexpr double kForestRimTolPx = 1.0;
// Linearised held-out-arc sums against explicit refits (one Gauss-Newton
// step from the fit to all points, on a full outline).
constexpr double kHeldOutLinearisationRelTol = 0.02;
// The largest difference of the axes (px) fitted to a centred ball's outline
// (a circle) where its rim fades: a free ellipse took 0.25 and 0.46 px there
// in 2 of 6 views.
constexpr double kCentredAxisDifferenceTolPx = 0.1;
// The same over 24 views (two environments, twelve turns of each): medians
// over the balls found, and how many are found. Measured 21 found, centre
// median 0.35 px and 75th percentile 0.78 px, axes median 0.25 px. Before
// the level quotas went by score * sqrt(radius) and a failed enclosing
// outline gave way to the ones inside it: 19 found, 0.35, 0.78 and 0.19 px
// (the two views found since are harder ones). With edges 3 px from clipped
// pixels kept: 0.38, 0.94 and 0.44 px. Taking the strongest edge on each
// normal (what lies behind the ball, reflected compressed just inside the
// rim, is often stronger than the rim) gave 18 found, 0.70, 2.4 and 1.10 px.
constexpr int kManyViewsMinFound = 20;
constexpr double kManyViewsMedianCentreTolPx = 0.5;
constexpr double kManyViewsP75CentreTolPx = 1.5;
constexpr double kManyViewsMedianAxesTolPx = 0.6;
// The reported uncertainties on those views. For Gaussian errors 99 % of
// the centre errors lie within 3 sigmas and the median radius error is 0.67
// sigmas. With the fit's own uncertainty alone: 59 % within 3 sigmas and a
// median of 2.28 sigmas; with the arc jackknifes 77 % and 1.35 (the rest
// are errors the whole outline shares, which no fit sees).
constexpr double kManyViewsMinCentreWithin3Sigmas = 0.7;
constexpr double kManyViewsMaxMedianRadiusSigmas = 1.75;
// A clipped sky behind the top of the rim (night.exr): the end of the
// clipping inside the ball is not the outline. 7.2 px off (centre) and 7.9 px
// (axes) when edges 3 px from a clipped pixel were kept as measurements; 1.6
// and 1.9 px when edges 4 px from one were dropped; 0.55 and 0.77 px with
// them as bounds the outline encloses (2026-12-21).
constexpr double kClippedSkyTolPx = 1.0;
// A ball in front of a clipped background (interior.exr, turn 150, radius
// 170 px): 6.8 px off (centre and axes) when the edges against clipped
// pixels were dropped (6 % of the outline left), 0.85 and 0.54 px as bounds.
constexpr double kClippedBackgroundTolPx = 1.5;
// Balls among circles of texture (city.exr, 8-bit renders with the
// environment behind the ball). Radius 170 px, turn 270: 0.15 px (centre)
// and 0.27 px (axes); missed when each level's quota went by the score
// alone (the ball ranked 7th on its level, behind circles of 6 to 28 px).
constexpr double kTexturedSmallTolPx = 0.5;
// Radius 511 px, turn 150: 1.0 px and 0.62 px; missed when the quotas went
// by the score alone (the ball's outline was 12th by edge dominance, behind
// circles of 15 to 80 px, and only the best max_balls + 2 are refined).
constexpr double kTexturedLargeTolPx = 2.0;
// A circle larger than the frame around the ball (studio.exr, radius 511 px,
// turn 150) replaces the ball's outline as the enclosing one, then fails on
// the photo; the ball inside it is refined instead. Measured 4.3 px off
// (centre) and 5.0 px (axes): the bottom of the rim reflects the dark
// curtain behind it and is taken 9 px inside. This guards that the ball is
// found (before: no ball), to within this fraction of its radius.
constexpr double kFallbackFoundFraction = 0.02;
// Blur estimates on a 480 x 360 view of the courtyard, where texture
// candidates that cannot reach min_confidence are dropped before it: 3
// measured, 5 without that cut.
constexpr int kMaxBlurEstimatesTextured = 3;
// A photo blurred by its lens (a Gaussian PSF of sigma px on top of the
// render's own pixel area): centre and semi-axes within this many px per px
// of sigma, median over seeds. Measured 0.03 / 0.08 px (centre / axes) at
// sigma 1 and 0.08 / 0.32 px at sigma 3. The blur taken from a grid of
// blurs (0.5, 0.7, 1.0, 1.4, 2.0, 3.0), the model fitted on a window of
// fixed width, gave 0.03 / 0.20 px and 0.22 / 0.56 px.
constexpr double kBlurredOutlineTolPerBlur = 0.15;
// ... and the estimated blur within this fraction of the total blur,
// sqrt(sigma^2 + kRenderBlurPx^2): measured 2 to 5 % low; 10 % of blur
// moves the outline by 0.15 to 0.4 px.
constexpr double kBlurEstimateRelTol = 0.1;
// A small ball (radius 20 px) blurred by 2 px (sigma), 6 seeds: all found,
// median errors within these. Measured 0.37 px (centre) and 0.63 px (axes)
// (0.41 and 0.64 with 120 blur profiles on every outline).
// 2 of the 6 were missed (confidence 0.29 and 0.31) when the edge dominance
// counted only edges within 1.25 px of the outline whatever the blur: the
// strongest edge of a rim blurred that much lies 1.0 px outside it (median)
// and beyond 1.25 px on a third of the normals. The 0.3 px for
// radius 20 is for a sharp photo; this guards the figure reached.
constexpr int kBlurredSmallSeeds = 6;
// An outline offered as a hint leads to the ball: its centre within this
// fraction of the radius (a hint within 10 % of the radius always works).
constexpr double kHintReach = 0.1;
constexpr double kBlurredSmallCentreTolPx = 0.5;
constexpr double kBlurredSmallAxesTolPx = 0.8;
// The blur of a sharp render as the detector samples it: pixel area (1/12
// px^2) and bilinear interpolation (1/6 px^2).
constexpr double kRenderBlurPx = 0.5;
// The reported centre uncertainty against the scatter of the centre over
// 100 outlines: within this factor either way (the scatter of 100 samples is
// itself good to about 7 %). Measured 0.85 times the scatter with edge errors
// correlated over 1/60 of the perimeter and 0.98 with white ones; without
// the correlation the uncertainty was 7 (600 points) and 14 (2400 points)
// times too small.
constexpr double kUncertaintyRatioTol = 1.5;
// The reported uncertainty (the largest of the fit's and of delete-one-arc
// jackknifes of 16, 8 and 4 arcs) against the RMS error over 200 outlines
// of 600 points, within this factor either way. One sector of 45 to 135
// degrees offset by 1 px (sd), and 0.05 px of white noise: measured 0.83
// (centre) and 0.72 (radius) times the error for a circle, 0.55 and 0.58
// for an ellipse, whose shape takes up part of the sector's error; the
// fit's own uncertainty alone gave 0.12 to 0.18. The jackknife is
// conservative for white noise (removing a quarter of a five-parameter
// outline): 1.51 and 1.45 (circle), 1.96 and 2.23 (ellipse).
constexpr double kJackknifeRatioTol = 2.5;
// Bounds lie at most this many noise sigmas outside the outline fitted to
// them (beyond its margin): the noise of 620 bounds reaches about 3.2.
constexpr double kBoundNoiseSigmas = 4.0;
// Exact synthetic points: the fit reproduces the ellipse to rounding.
constexpr double kExactFitTolPx = 1e-6;

// A chrome (Fresnel) ball reflecting a sky with a sun, in front of a dark
// wall, seen by a pinhole camera; 8-bit sRGB with shot and read noise.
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
  s.render.supersample = 4;
  return s;
}

Ellipse TruthEllipse(const synth::Scene& s) {
  const std::optional<Ellipse> e = OutlineEllipse(
      synth::MakeCamera(s), MirrorBall::FromCenter(s.ball.center_in_cam, s.ball.radius));
  EXPECT_TRUE(e.has_value());
  return e.value_or(Ellipse{});
}

// The 8-bit photo, decoded to linear as ReadImage would.
Image RenderPhoto(const synth::Scene& s, const std::function<void(Image*)>& edit = nullptr) {
  synth::RenderOptions ro;
  ro.threads = 2;
  const synth::RenderResult r = synth::Render(s, ro);
  Image encoded = synth::EncodeFrame(r.linear_frames[0], s.sensor.response, 8);
  if (edit) edit(&encoded);
  for (float& v : encoded.pixels) v = SrgbToLinear(v);
  encoded.encoding = Encoding::kLinear;
  return encoded;
}

// The photo of a lens with a Gaussian PSF of `blur_px`: the radiance blurred
// before the sensor's noise, then encoded to 8 bits and decoded.
Image RenderBlurredPhoto(const synth::Scene& s, double blur_px) {
  synth::RenderOptions ro;
  ro.threads = 2;
  Image radiance = synth::Render(s, ro).radiance;
  cv::Mat m(radiance.height, radiance.width, CV_32FC3, radiance.pixels.data());
  cv::GaussianBlur(m, m, cv::Size(0, 0), blur_px);
  Image encoded =
      synth::EncodeFrame(synth::ExposeFrame(radiance, s.sensor, 0), s.sensor.response, 8);
  for (float& v : encoded.pixels) v = SrgbToLinear(v);
  encoded.encoding = Encoding::kLinear;
  return encoded;
}

struct Errors {
  double center = 0.0;  // |centre error|, px
  double axes = 0.0;    // max |semi-axis error|, px
};

Errors Compare(const DetectedBall& b, const Ellipse& t) {
  Errors e;
  e.center = (b.ellipse.center_px - t.center_px).norm();
  e.axes = std::max(std::abs(b.ellipse.semi_major_px - t.semi_major_px),
                    std::abs(b.ellipse.semi_minor_px - t.semi_minor_px));
  return e;
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

TEST(DetectEllipseFit, RecoversAnExactEllipseDespiteOutliers) {
  Ellipse truth;
  truth.center_px = Eigen::Vector2d(412.25, 301.5);
  truth.semi_major_px = 180.0;
  truth.semi_minor_px = 131.0;
  truth.angle_deg = 33.0;
  std::vector<Eigen::Vector2d> pts;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> off(5.0, 40.0);
  for (int i = 0; i < 600; ++i) {
    Eigen::Vector2d p, n;
    detect_internal::EllipsePointAndNormal(truth, 2.0 * M_PI * i / 600, &p, &n);
    // A "stand": a tenth of the points pushed outwards by 5..40 px.
    if (i % 10 == 3) p += off(rng) * n;
    pts.push_back(p);
  }
  Ellipse init = truth;
  init.center_px += Eigen::Vector2d(4.0, -3.0);
  init.semi_major_px = init.semi_minor_px = 150.0;
  init.angle_deg = 0.0;
  const auto fit = FitEllipseRobust(pts, init, EllipseFitOptions{});
  ASSERT_TRUE(fit.ok);
  EXPECT_NEAR(fit.ellipse.center_px.x(), truth.center_px.x(), kExactFitTolPx);
  EXPECT_NEAR(fit.ellipse.center_px.y(), truth.center_px.y(), kExactFitTolPx);
  EXPECT_NEAR(fit.ellipse.semi_major_px, truth.semi_major_px, kExactFitTolPx);
  EXPECT_NEAR(fit.ellipse.semi_minor_px, truth.semi_minor_px, kExactFitTolPx);
  EXPECT_NEAR(fit.ellipse.angle_deg, truth.angle_deg, 1e-6);
  int rejected = 0;
  for (size_t i = 0; i < pts.size(); ++i)
    rejected += std::abs(fit.residuals_px[i]) > fit.threshold_px;
  EXPECT_EQ(rejected, 60);
}

// Points on an ellipse at eccentric anomalies [t0, t1), each moved along the
// normal by bias(t) and by Gaussian noise of sigma px.
std::vector<Eigen::Vector2d> ArcPoints(const Ellipse& e, int n, double t0, double t1, double sigma,
                                       const std::function<double(double)>& bias, int seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, sigma);
  std::vector<Eigen::Vector2d> pts;
  for (int i = 0; i < n; ++i) {
    const double t = t0 + (t1 - t0) * (i + 0.5) / n;
    Eigen::Vector2d p, nrm;
    detect_internal::EllipsePointAndNormal(e, t, &p, &nrm);
    pts.push_back(p + (bias(t) + (sigma > 0.0 ? noise(rng) : 0.0)) * nrm);
  }
  return pts;
}

Ellipse CircleOf(const Ellipse& e) {
  Ellipse c = e;
  c.semi_major_px = c.semi_minor_px = e.EquivalentRadius();
  c.angle_deg = 0.0;
  return c;
}

TEST(DetectEllipseFit, HeldOutArcsMatchRefitsAndFavourTheTrueModel) {
  // A full noisy outline of a true ellipse (2 px between the axes): the
  // linearised leave-one-arc-out sums agree with explicit refits to the other
  // arcs, and the ellipse predicts the arcs better than the circle.
  Ellipse truth;
  truth.center_px = Eigen::Vector2d(500.3, 401.7);
  truth.semi_major_px = 201.0;
  truth.semi_minor_px = 199.0;
  truth.angle_deg = 30.0;
  const auto zero = [](double) { return 0.0; };
  const std::vector<Eigen::Vector2d> pts = ArcPoints(truth, 800, 0.0, 2.0 * M_PI, 0.2, zero, 3);
  EllipseFitOptions lsq;  // as good as least squares on Gaussian noise
  lsq.tukey_c = lsq.huber_k = 1e6;
  EllipseFitOptions circle_lsq = lsq;
  circle_lsq.circle_only = true;
  const auto fe = FitEllipseRobust(pts, truth, lsq);
  const auto fc = FitEllipseRobust(pts, CircleOf(truth), circle_lsq);
  ASSERT_TRUE(fe.ok && fc.ok);
  constexpr int kArcs = 16;
  const detect_internal::HeldOutArcErrors lin =
      detect_internal::PredictHeldOutArcs(pts, fe.ellipse, fc.ellipse, kArcs);
  double refit_e = 0.0, refit_c = 0.0;
  for (int a = 0; a < kArcs; ++a) {
    std::vector<Eigen::Vector2d> rest, held;
    for (const Eigen::Vector2d& p : pts) {
      const Eigen::Vector2d d = (p - fe.ellipse.center_px) / fe.ellipse.EquivalentRadius();
      const int arc = std::min(
          kArcs - 1, static_cast<int>((std::atan2(d.y(), d.x()) + M_PI) / (2.0 * M_PI) * kArcs));
      (arc == a ? held : rest).push_back(p);
    }
    const auto re = FitEllipseRobust(rest, fe.ellipse, lsq);
    const auto rc = FitEllipseRobust(rest, fc.ellipse, circle_lsq);
    ASSERT_TRUE(re.ok && rc.ok);
    for (const Eigen::Vector2d& p : held) {
      refit_e += std::pow(detect_internal::EllipseSampsonDistance(re.ellipse, p), 2);
      refit_c += std::pow(detect_internal::EllipseSampsonDistance(rc.ellipse, p), 2);
    }
  }
  RecordProperty("linearised_ellipse_sse", std::to_string(lin.ellipse_sse_px2));
  RecordProperty("refit_ellipse_sse", std::to_string(refit_e));
  EXPECT_NEAR(lin.ellipse_sse_px2, refit_e, kHeldOutLinearisationRelTol * refit_e);
  EXPECT_NEAR(lin.circle_sse_px2, refit_c, kHeldOutLinearisationRelTol * refit_c);
  EXPECT_LT(lin.ellipse_sse_px2, lin.circle_sse_px2);
}

// White noise smoothed (circularly) by a Gaussian of `length` samples, scaled
// to standard deviation `sigma`.
std::vector<double> SmoothNoise(size_t n, double length, double sigma, std::mt19937* rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<double> w(n), out(n, 0.0);
  for (double& v : w) v = g(*rng);
  const int reach = static_cast<int>(std::ceil(4.0 * length));
  for (size_t i = 0; i < n; ++i) {
    for (int k = -reach; k <= reach; ++k) {
      out[i] += std::exp(-0.5 * k * k / (length * length)) * w[(i + n + k) % n];
    }
  }
  double ss = 0.0;
  for (double v : out) ss += v * v;
  const double scale = sigma / std::sqrt(ss / n);
  for (double& v : out) v *= scale;
  return out;
}

TEST(DetectEllipseFit, CentreUncertaintyCoversCorrelatedEdgeErrors) {
  // Edge points whose errors are correlated along the outline (as texture
  // and reflections near a rim make them): the reported uncertainty must
  // match the scatter of the fitted centre over many outlines, however
  // densely the outline is sampled.
  Ellipse truth;
  truth.center_px = Eigen::Vector2d(300.5, 250.25);
  truth.semi_major_px = 210.0;
  truth.semi_minor_px = 190.0;
  truth.angle_deg = 20.0;
  std::mt19937 rng(5);
  struct Case {
    int n;
    double correlated_px;  // smoothed over 1/60 of the perimeter
    double white_px;
  };
  for (const Case& c : {Case{600, 0.3, 0.05}, Case{2400, 0.3, 0.05}, Case{600, 0.0, 0.3}}) {
    const int n = c.n;
    std::vector<double> cx, cy, sigma;
    for (int trial = 0; trial < 100; ++trial) {
      const std::vector<double> err = SmoothNoise(n, n / 60.0, c.correlated_px, &rng);
      std::normal_distribution<double> white(0.0, c.white_px);
      std::vector<Eigen::Vector2d> pts;
      for (int i = 0; i < n; ++i) {
        Eigen::Vector2d p, nrm;
        detect_internal::EllipsePointAndNormal(truth, 2.0 * M_PI * i / n, &p, &nrm);
        pts.push_back(p + (err[i] + white(rng)) * nrm);
      }
      const auto fit = FitEllipseRobust(pts, truth, EllipseFitOptions{});
      ASSERT_TRUE(fit.ok);
      cx.push_back(fit.ellipse.center_px.x());
      cy.push_back(fit.ellipse.center_px.y());
      sigma.push_back(std::sqrt(0.5 * (fit.covariance(0, 0) + fit.covariance(1, 1))));
    }
    auto spread = [](const std::vector<double>& v) {
      double m = 0.0, ss = 0.0;
      for (double x : v) m += x;
      m /= v.size();
      for (double x : v) ss += (x - m) * (x - m);
      return std::sqrt(ss / (v.size() - 1));
    };
    const double scatter = std::sqrt(0.5 * (spread(cx) * spread(cx) + spread(cy) * spread(cy)));
    const double reported = Median(sigma);
    const std::string tag =
        "n" + std::to_string(n) + (c.correlated_px > 0.0 ? "_correlated" : "_white");
    RecordProperty(tag + "_scatter_px", std::to_string(scatter));
    RecordProperty(tag + "_reported_px", std::to_string(reported));
    EXPECT_GT(reported, scatter / kUncertaintyRatioTol) << tag;
    EXPECT_LT(reported, scatter * kUncertaintyRatioTol) << tag;
  }
}

TEST(DetectEllipseFit, ArcJackknifeCoversEdgeErrorsThatPersistAlongArcs) {
  // A stretch of the rim whose edges are all off by the same amount (a side
  // that fades into what it reflects, edges beside clipped pixels): one
  // sector of 45 to 135 degrees, anywhere, offset by a Gaussian amount. The
  // fit's own uncertainty sees such errors only through the residuals'
  // lowest free modes; the largest of it and the delete-one-arc jackknifes
  // (what DetectBalls reports) must match the scatter of the centre and the
  // radius over many outlines. A smooth error of the lowest modes alone
  // (the whole rim found inside, or a shift) is the outline to any fit and
  // is not in either.
  Ellipse truth;
  truth.center_px = Eigen::Vector2d(300.5, 250.25);
  truth.semi_major_px = 210.0;
  truth.semi_minor_px = 190.0;
  truth.angle_deg = 20.0;
  std::mt19937 rng(11);
  struct Case {
    double sector_px;  // standard deviation of the sector's offset
    double white_px;
    bool circle;
  };
  for (const Case& c : {Case{1.0, 0.05, true}, Case{1.0, 0.05, false}, Case{0.0, 0.3, false},
                        Case{0.0, 0.3, true}}) {
    constexpr int kPoints = 600;
    Ellipse shape = truth;
    if (c.circle) shape.semi_major_px = shape.semi_minor_px = 200.0;
    std::vector<double> cx, cy, r, fit_sigma, sigma, fit_rsigma, rsigma;
    std::map<int, std::vector<double>> per_scale;
    std::uniform_real_distribution<double> start(0.0, 2.0 * M_PI), length(M_PI / 4, 3 * M_PI / 4);
    std::normal_distribution<double> offset(0.0, c.sector_px), white(0.0, c.white_px);
    for (int trial = 0; trial < 200; ++trial) {
      const double t0 = start(rng), len = length(rng), off = offset(rng);
      std::vector<Eigen::Vector2d> pts;
      for (int i = 0; i < kPoints; ++i) {
        const double t = 2.0 * M_PI * i / kPoints;
        const bool in_sector = std::remainder(t - t0 - 0.5 * len, 2.0 * M_PI) <= 0.5 * len &&
                               std::remainder(t - t0 - 0.5 * len, 2.0 * M_PI) >= -0.5 * len;
        Eigen::Vector2d p, nrm;
        detect_internal::EllipsePointAndNormal(shape, t, &p, &nrm);
        pts.push_back(p + ((in_sector ? off : 0.0) + white(rng)) * nrm);
      }
      EllipseFitOptions o;
      o.circle_only = c.circle;
      const auto fit = FitEllipseRobust(pts, shape, o);
      ASSERT_TRUE(fit.ok);
      cx.push_back(fit.ellipse.center_px.x() - shape.center_px.x());
      cy.push_back(fit.ellipse.center_px.y() - shape.center_px.y());
      r.push_back(fit.ellipse.EquivalentRadius() - shape.EquivalentRadius());
      double center_var = 0.5 * (fit.covariance(0, 0) + fit.covariance(1, 1));
      double radius_var = fit.covariance(2, 2);
      fit_sigma.push_back(std::sqrt(center_var));
      fit_rsigma.push_back(std::sqrt(radius_var));
      for (int arcs : {16, 8, 4}) {
        const auto jack = detect_internal::ArcJackknifeCovariance(pts, fit.ellipse, c.circle, arcs);
        ASSERT_TRUE(jack.ok);
        ASSERT_EQ(jack.arcs, arcs);
        per_scale[arcs].push_back(std::sqrt(0.5 * (jack.covariance(0, 0) + jack.covariance(1, 1))));
        center_var = std::max(center_var, 0.5 * (jack.covariance(0, 0) + jack.covariance(1, 1)));
        radius_var = std::max(radius_var, jack.covariance(2, 2));
      }
      sigma.push_back(std::sqrt(center_var));
      rsigma.push_back(std::sqrt(radius_var));
    }
    // Root mean squares: the errors' about the truth, the sigmas' (their
    // means would be biased low by the sigmas' own spread).
    auto rms = [](const std::vector<double>& v) {
      double ss = 0.0;
      for (double x : v) ss += x * x;
      return std::sqrt(ss / v.size());
    };
    const double scatter = std::sqrt(0.5 * (rms(cx) * rms(cx) + rms(cy) * rms(cy)));
    const std::string tag =
        std::string(c.circle ? "circle" : "ellipse") + (c.sector_px > 0.0 ? "_sector" : "_white");
    RecordProperty(tag + "_center_scatter_px", std::to_string(scatter));
    RecordProperty(tag + "_center_fit_sigma_px", std::to_string(rms(fit_sigma)));
    RecordProperty(tag + "_center_reported_px", std::to_string(rms(sigma)));
    for (const auto& [k, v] : per_scale)
      RecordProperty(tag + "_center_jack" + std::to_string(k), std::to_string(rms(v)));
    RecordProperty(tag + "_radius_scatter_px", std::to_string(rms(r)));
    RecordProperty(tag + "_radius_fit_sigma_px", std::to_string(rms(fit_rsigma)));
    RecordProperty(tag + "_radius_reported_px", std::to_string(rms(rsigma)));
    EXPECT_GT(rms(sigma), scatter / kJackknifeRatioTol) << tag;
    EXPECT_LT(rms(sigma), scatter * kJackknifeRatioTol) << tag;
    EXPECT_GT(rms(rsigma), rms(r) / kJackknifeRatioTol) << tag;
    EXPECT_LT(rms(rsigma), rms(r) * kJackknifeRatioTol) << tag;
  }
}

TEST(DetectEllipseFit, BoundsHoldTheOutlineWhereTheyAreAndNothingElse) {
  // Edges against clipped pixels are bounds: the outline encloses them.
  Ellipse truth;
  truth.center_px = Eigen::Vector2d(400.25, 300.5);
  truth.semi_major_px = truth.semi_minor_px = 150.0;
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.1);
  std::uniform_real_distribution<double> inside(0.0, 0.3);
  auto on_outline = [&](double t, double offset) {
    Eigen::Vector2d p, n;
    detect_internal::EllipsePointAndNormal(truth, t, &p, &n);
    return Eigen::Vector2d(p + offset * n);
  };
  Ellipse start = truth;
  start.center_px += Eigen::Vector2d(1.5, -1.0);
  start.semi_major_px = start.semi_minor_px = 148.0;
  EllipseFitOptions o;
  o.circle_only = true;
  // 1. A 60-degree arc measured 0.8 px inside the rim (a rim that fades
  // into what it reflects is found inside); the rest of the rim against
  // clipped pixels, bounds at it or up to 0.3 px inside. The arc alone gives
  // an outline inside the bounds; with them it encloses every bound to
  // within the margin (2 robust scales) and the noise. (It is then 1.5 px
  // too large, off-centre: the measured arc is wrong, and no outline
  // through it encloses the bounds.)
  {
    std::vector<Eigen::Vector2d> measured, pts;
    std::vector<bool> bound;
    for (int i = 0; i < 720; ++i) {
      const double t = 2.0 * M_PI * i / 720;
      const bool is_bound = t >= M_PI / 3.0;
      const Eigen::Vector2d p = on_outline(t, (is_bound ? -inside(rng) : -0.8) + noise(rng));
      pts.push_back(p);
      bound.push_back(is_bound);
      if (!is_bound) measured.push_back(p);
    }
    const auto measured_only = FitEllipseRobust(measured, start, o);
    EllipseFitOptions ob = o;
    ob.one_sided = bound;
    const auto held = FitEllipseRobust(pts, start, ob);
    ASSERT_TRUE(measured_only.ok);
    ASSERT_TRUE(held.ok);
    auto worst_bound = [&](const Ellipse& e) {
      double worst = -1e9;
      for (size_t i = 0; i < pts.size(); ++i) {
        if (bound[i]) worst = std::max(worst, detect_internal::EllipseSampsonDistance(e, pts[i]));
      }
      return worst;
    };
    const double allowed = ob.one_sided_margin * std::max(held.scale_px, ob.min_scale_px) +
                           kBoundNoiseSigmas * noise.stddev();
    RecordProperty("measured_only_worst_bound_px",
                   std::to_string(worst_bound(measured_only.ellipse)));
    RecordProperty("with_bounds_worst_bound_px", std::to_string(worst_bound(held.ellipse)));
    RecordProperty("measured_only_radius_err_px",
                   std::to_string(measured_only.ellipse.semi_major_px - 150.0));
    RecordProperty("with_bounds_radius_err_px", std::to_string(held.ellipse.semi_major_px - 150.0));
    EXPECT_GT(worst_bound(measured_only.ellipse), allowed);
    EXPECT_LE(worst_bound(held.ellipse), allowed);
  }
  // 2. A whole outline measured and bounds well inside it (where a clipped
  // reflection ends): they change nothing.
  {
    std::vector<Eigen::Vector2d> measured, pts;
    std::vector<bool> bound;
    for (int i = 0; i < 720; ++i) {
      const double t = 2.0 * M_PI * i / 720;
      const Eigen::Vector2d p = on_outline(t, noise(rng));
      measured.push_back(p);
      pts.push_back(p);
      bound.push_back(false);
      if (i % 3 == 0) {
        pts.push_back(on_outline(t, -2.0 - inside(rng)));
        bound.push_back(true);
      }
    }
    const auto plain = FitEllipseRobust(measured, start, o);
    EllipseFitOptions ob = o;
    ob.one_sided = bound;
    const auto with_inner = FitEllipseRobust(pts, start, ob);
    ASSERT_TRUE(plain.ok);
    ASSERT_TRUE(with_inner.ok);
    EXPECT_NEAR(with_inner.ellipse.center_px.x(), plain.ellipse.center_px.x(), kExactFitTolPx);
    EXPECT_NEAR(with_inner.ellipse.center_px.y(), plain.ellipse.center_px.y(), kExactFitTolPx);
    EXPECT_NEAR(with_inner.ellipse.semi_major_px, plain.ellipse.semi_major_px, kExactFitTolPx);
  }
}

TEST(DetectEllipseFit, SampsonDistanceIsTheRadialDistanceOnACircle) {
  Ellipse c;
  c.center_px = Eigen::Vector2d(10.0, 20.0);
  c.semi_major_px = c.semi_minor_px = 50.0;
  // (rho^2 - R^2) / (2 rho): 0.2 px outside gives 0.2 * (1 + 0.1/50) / (1 + 0.2/50).
  const double d = detect_internal::EllipseSampsonDistance(c, Eigen::Vector2d(60.2, 20.0));
  EXPECT_NEAR(d, 0.2 * (1.0 + 0.1 / 50.0) / (1.0 + 0.2 / 50.0), 1e-12);
}

TEST(DetectEdges, RimModelFindsTheOutlineOfAStepWithACusp) {
  // A blurred profile: background 0.2 outside s0 = 0.3, inside 0.7 with a
  // Fresnel-like cusp rising towards the rim; the derivative's peak lies
  // inside, the model's s0 on the outline.
  constexpr double kS0 = 0.3, kSigma = 0.6, kStep = 0.25;
  std::vector<double> prof;
  for (int j = 0; j < 29; ++j) {
    const double s = -3.5 + j * kStep;
    double acc = 0.0, wsum = 0.0;
    for (int k = -400; k <= 400; ++k) {
      const double u = 4.0 * kSigma * k / 400.0;
      const double w = std::exp(-0.5 * u * u / (kSigma * kSigma));
      const double x = s - u;
      const double v = x > kS0 ? 0.2 : 0.7 - 0.3 * std::sqrt(kS0 - x);
      acc += w * v;
      wsum += w;
    }
    prof.push_back(acc / wsum);
  }
  double s0 = 0.0;
  ASSERT_TRUE(detect_internal::FitRimModel(prof, -3.5, kStep, 0.0, 1.2, kSigma, &s0));
  // Tolerance: the model is exact; the grid search and parabola leave 0.01 px.
  EXPECT_NEAR(s0, kS0, 0.01);
}

TEST(DetectEdges, OutermostStrongEdgeIsTakenOverAStrongerOneInside) {
  // Along +x from x = 50: a step of +0.6 at x = 48.5 (what the ball reflects
  // just inside its rim) and one of -0.3 at x = 51.5 (the rim itself).
  detect_internal::LumaPlane plane;
  plane.w = 100;
  plane.h = 20;
  for (int y = 0; y < plane.h; ++y) {
    for (int x = 0; x < plane.w; ++x) plane.values.push_back(x < 49 ? 0.1f : x < 52 ? 0.7f : 0.4f);
  }
  const std::vector<Eigen::Vector2d> pts = {Eigen::Vector2d(50.0, 10.0)};
  const std::vector<Eigen::Vector2d> nrm = {Eigen::Vector2d(1.0, 0.0)};
  detect_internal::ProfileSearch ps;
  ps.search_px = 2.5;
  // Each step's derivative peak lies on it, give or take the other's tail.
  constexpr double kPeakTolPx = 0.25;
  auto offset = [&](double fraction) {
    ps.outermost_fraction = fraction;
    const auto hits = detect_internal::FindEdgesAlongNormals(plane, pts, nrm, ps);
    EXPECT_TRUE(hits[0].found);
    return hits[0].offset_px;
  };
  EXPECT_NEAR(offset(0.0), -1.5, kPeakTolPx);  // the strongest
  EXPECT_NEAR(offset(0.3), 1.5, kPeakTolPx);   // the outer one is half as strong
  EXPECT_NEAR(offset(0.6), -1.5, kPeakTolPx);  // ... which is not enough here
}

TEST(DetectBallsTest, RejectsBadOptions) {
  Image img(64, 64, 3);
  DetectOptions o;
  o.max_balls = 0;
  EXPECT_FALSE(o.ValidationError().empty());
  EXPECT_THROW(DetectBalls(img, o), InputError);
  o = DetectOptions{};
  o.hint = CircleHint{Eigen::Vector2d(10, 10), -3.0};
  EXPECT_NE(o.ValidationError().find("hint"), std::string::npos);
  o = DetectOptions{};
  EXPECT_EQ(o.ValidationError(), "");
}

TEST(DetectBallsTest, NoBallInNoiseGivesAnEmptyResult) {
  Image img(640, 480, 3, Encoding::kLinear);
  std::mt19937 rng(11);
  std::normal_distribution<float> n(0.0f, 0.02f);
  for (float& v : img.pixels) v = std::max(0.0f, 0.3f + n(rng));
  const DetectResult r = DetectBalls(img);
  EXPECT_TRUE(r.balls.empty());
  const Image flat(320, 240, 3, Encoding::kLinear);
  EXPECT_TRUE(DetectBalls(flat).balls.empty());
}

TEST(DetectBallsTest, FullOutlineLargeBall) {
  std::vector<double> center_err, axes_err;
  for (uint64_t seed = 0; seed < 3; ++seed) {
    const synth::Scene s = ChromeScene(
        800, 600, 40.0, Eigen::Vector2d(401.3 + 7 * seed, 297.8 - 5 * seed), 215.0, seed);
    const Ellipse truth = TruthEllipse(s);
    ASSERT_GE(truth.semi_minor_px, 200.0);
    const DetectResult r = DetectBalls(RenderPhoto(s));
    ASSERT_EQ(r.balls.size(), 1u) << "seed " << seed;
    const Errors e = Compare(r.balls[0], truth);
    center_err.push_back(e.center);
    axes_err.push_back(e.axes);
    EXPECT_GT(r.balls[0].confidence, 0.8);
    EXPECT_TRUE(r.balls[0].is_chrome);
    RecordProperty("seed" + std::to_string(seed) + "_center_err_px", std::to_string(e.center));
    RecordProperty("seed" + std::to_string(seed) + "_axes_err_px", std::to_string(e.axes));
    RecordProperty("seed" + std::to_string(seed) + "_center_sigma_px",
                   std::to_string(r.balls[0].center_sigma_px));
    RecordProperty("seed" + std::to_string(seed) + "_radius_sigma_px",
                   std::to_string(r.balls[0].radius_sigma_px));
  }
  EXPECT_LE(Median(center_err), kFullOutlineTolPx);
  EXPECT_LE(Median(axes_err), kFullOutlineTolPx);
}

TEST(DetectBallsTest, OutlineCutByTheFrame) {
  // 20 % of the outline beyond the right edge: the centre 0.809 r inside.
  const synth::Scene s =
      ChromeScene(800, 600, 40.0, Eigen::Vector2d(799.5 - 0.809 * 215.0, 290.4), 215.0, 5);
  const Ellipse truth = TruthEllipse(s);
  const DetectResult r = DetectBalls(RenderPhoto(s));
  ASSERT_EQ(r.balls.size(), 1u);
  const Errors e = Compare(r.balls[0], truth);
  RecordProperty("center_err_px", std::to_string(e.center));
  RecordProperty("axes_err_px", std::to_string(e.axes));
  EXPECT_LE(e.center, kPartialOutlineTolPx);
  EXPECT_LE(e.axes, kPartialOutlineTolPx);
  // About 0.8: the truth places the image of the ball's centre, not the
  // outline's centre, 0.809 radii from the edge, and "in frame" stops at the
  // last pixel centre.
  EXPECT_NEAR(r.balls[0].in_frame_fraction, 0.8, 0.05);
  EXPECT_LE(r.balls[0].visible_fraction, r.balls[0].in_frame_fraction);
}

TEST(DetectBallsTest, OutlineHiddenByAStand) {
  const synth::Scene s = ChromeScene(800, 600, 40.0, Eigen::Vector2d(395.2, 260.6), 215.0, 6);
  const Ellipse truth = TruthEllipse(s);
  // A dark bar from below the centre to the bottom of the frame, as wide as
  // the chord that hides 20 % of the outline.
  const Image photo = RenderPhoto(s, [&](Image* p) {
    const double half = truth.semi_minor_px * std::sin(0.2 * M_PI);
    for (int y = static_cast<int>(truth.center_px.y() + 0.5 * truth.semi_minor_px); y < p->height;
         ++y)
      for (int x = 0; x < p->width; ++x)
        if (std::abs(x - truth.center_px.x()) < half)
          for (int c = 0; c < 3; ++c) p->at(x, y, c) = 0.35f;
  });
  const DetectResult r = DetectBalls(photo);
  ASSERT_EQ(r.balls.size(), 1u);
  const Errors e = Compare(r.balls[0], truth);
  RecordProperty("center_err_px", std::to_string(e.center));
  RecordProperty("axes_err_px", std::to_string(e.axes));
  EXPECT_LE(e.center, kPartialOutlineTolPx);
  EXPECT_LE(e.axes, kPartialOutlineTolPx);
  EXPECT_LT(r.balls[0].visible_fraction, 0.85);
}

TEST(DetectBallsTest, SmallBall) {
  const synth::Scene s = ChromeScene(480, 360, 50.0, Eigen::Vector2d(190.7, 220.2), 20.0, 8);
  const Ellipse truth = TruthEllipse(s);
  const DetectResult r = DetectBalls(RenderPhoto(s));
  ASSERT_GE(r.balls.size(), 1u);
  const Errors e = Compare(r.balls[0], truth);
  RecordProperty("center_err_px", std::to_string(e.center));
  RecordProperty("axes_err_px", std::to_string(e.axes));
  EXPECT_LE(e.center, kSmallBallTolPx);
  EXPECT_LE(e.axes, kSmallBallTolPx);
}

TEST(DetectBallsTest, StronglyEllipticalOutlineNearTheCornerOfAWideLens) {
  const synth::Scene s = ChromeScene(960, 720, 90.0, Eigen::Vector2d(848.0, 632.0), 36.0, 9);
  const Ellipse truth = TruthEllipse(s);
  const double truth_ratio = truth.semi_major_px / truth.semi_minor_px;
  ASSERT_GT(truth_ratio, 1.3);
  const DetectResult r = DetectBalls(RenderPhoto(s));
  ASSERT_GE(r.balls.size(), 1u);
  const DetectedBall& b = r.balls[0];
  EXPECT_EQ(b.model, "ellipse");
  EXPECT_NEAR(b.ellipse.semi_major_px / b.ellipse.semi_minor_px, truth_ratio,
              kAxisRatioTol * truth_ratio);
  // The major axis points at the principal point (docs/conventions.md, the outline).
  EXPECT_NEAR(b.ellipse.angle_deg, truth.angle_deg, 1.0);
  RecordProperty("axis_ratio", std::to_string(b.ellipse.semi_major_px / b.ellipse.semi_minor_px));
  RecordProperty("truth_axis_ratio", std::to_string(truth_ratio));
  RecordProperty("center_err_px", std::to_string(Compare(b, truth).center));
  RecordProperty("axes_err_px", std::to_string(Compare(b, truth).axes));
  EXPECT_LE(Compare(b, truth).axes, kEllipticalAxesTolPx);
}

TEST(DetectBallsTest, EnvironmentBehindTheBall) {
  // A real environment (samples/hdri/courtyard.exr, CC0) both reflected and
  // seen directly around the ball; 8-bit, noisy, sun-lit wall behind it.
  synth::Scene s = ChromeScene(480, 360, 40.0, Eigen::Vector2d(240.3, 180.6), 1.0, 1);
  s.ball.center_in_cam = synth::BallCenterFromPixel(s, Eigen::Vector2d(240.3, 180.6), 4.0, 1.0);
  s.env.source = synth::EnvSource::kFile;
  s.env.file = (fs::path(MB_TEST_DATA_DIR).parent_path().parent_path() / "samples" / "hdri" /
                "courtyard.exr")
                   .string();
  s.env.rotation.yaw_deg = 30.0;
  s.background.kind = synth::BackgroundKind::kEnv;
  s.sensor.gain = 1.0;
  s.sensor.exposure_times_s = {0.5};
  s.render.supersample = 2;
  const Ellipse truth = TruthEllipse(s);
  ASSERT_GT(truth.semi_minor_px, 150.0);
  const DetectResult r = DetectBalls(RenderPhoto(s));
  ASSERT_GE(r.balls.size(), 1u);
  const Errors e = Compare(r.balls[0], truth);
  RecordProperty("center_err_px", std::to_string(e.center));
  RecordProperty("axes_err_px", std::to_string(e.axes));
  EXPECT_LE(e.center, kLowContrastRimTolPx);
  EXPECT_LE(e.axes, kLowContrastRimTolPx);
}

// A noise-free float render (no sensor noise, no quantisation), as a
// renderer writes it: `env` reflected and seen around the ball, the ball
// centred at (0.5, -0.3, 10) in front of a 1500 px lens, radius 151 px.
synth::Scene NoiseFreeScene(synth::EnvSource env) {
  synth::Scene s;
  s.image.width_px = s.image.height_px = 480;
  s.camera.fx_px = s.camera.fy_px = 900.0;
  s.camera.cx_px = s.camera.cy_px = 239.5;
  s.ball.center_in_cam = Eigen::Vector3d(0.5, -0.3, 6.0);
  s.env.source = env;
  s.background.kind = synth::BackgroundKind::kEnv;
  s.render.supersample = 2;
  return s;
}

TEST(DetectBallsTest, NoiseFreeFloatRenderIsFound) {
  // The noise estimate of such a render is its float rounding (4e-8); the
  // levels' edge thresholds, multiples of it, fell to nothing, the tail of
  // the derivative filter beside the rim counted as an edge and the
  // consensus took a ring 9 px outside the ball: no ball. The levels are
  // now taken to be no cleaner than a half float's rounding at white (kMinLevelNoise).
  // Measured: direction 0.01 px (centre) and 0.02 px (axes); sky 0.04 and
  // 0.02 px.
  for (synth::EnvSource env : {synth::EnvSource::kDirection, synth::EnvSource::kSky}) {
    SCOPED_TRACE(static_cast<int>(env));
    const synth::Scene s = NoiseFreeScene(env);
    const Ellipse truth = TruthEllipse(s);
    ASSERT_GT(truth.semi_minor_px, 140.0);
    synth::RenderOptions ro;
    ro.threads = 2;
    const Image photo = synth::Render(s, ro).linear_frames[0];
    const DetectResult r = DetectBalls(photo);
    ASSERT_GE(r.balls.size(), 1u);
    EXPECT_LT(r.noise_sigma, 1e-5);  // 4e-8 (direction) and 6e-6 (sky)
    const Errors e = Compare(r.balls[0], truth);
    const std::string which = std::to_string(static_cast<int>(env));
    RecordProperty("center_err_px_" + which, std::to_string(e.center));
    RecordProperty("axes_err_px_" + which, std::to_string(e.axes));
    EXPECT_LE(e.center, kPartialOutlineTolPx);
    EXPECT_LE(e.axes, kPartialOutlineTolPx);
  }
}

// A ball four radii from a 40-degree camera, the environment behind it,
// exposed for a median luminance of 0.18 as a camera would meter it; the
// photo `width` px wide (4:3), the ball's radius 0.354 of that.
synth::Scene EnvironmentScene(const std::string& env_file, double yaw_deg, int width = 960) {
  const Eigen::Vector2d center = Eigen::Vector2d(480.6, 361.2) * (width / 960.0);
  synth::Scene s = ChromeScene(width, width * 3 / 4, 40.0, center, 1.0, 1);
  s.ball.center_in_cam = synth::BallCenterFromPixel(s, center, 4.0, 1.0);
  s.env.source = synth::EnvSource::kFile;
  s.env.file = env_file;
  s.env.rotation.yaw_deg = yaw_deg;
  s.background.kind = synth::BackgroundKind::kEnv;
  s.sensor.gain = 1.0;
  s.render.supersample = 2;
  synth::Scene meter = s;
  meter.image.width_px = 240;
  meter.image.height_px = 180;
  meter.camera.fx_px = meter.camera.fy_px = s.camera.fx_px * 240.0 / width;
  meter.camera.cx_px = 119.5;
  meter.camera.cy_px = 89.5;
  meter.render.supersample = 1;
  meter.sensor.exposure_times_s = {1.0};
  synth::RenderOptions ro;
  ro.threads = 2;
  const Image preview = synth::Render(meter, ro).linear_frames[0];
  std::vector<double> luma;
  for (size_t i = 0; i + 2 < preview.pixels.size(); i += 3) {
    luma.push_back(0.2126 * preview.pixels[i] + 0.7152 * preview.pixels[i + 1] +
                   0.0722 * preview.pixels[i + 2]);
  }
  s.sensor.exposure_times_s = {0.18 / std::max(Median(luma), 1e-9)};
  return s;
}

TEST(DetectBallsTest, ClippedSkyBehindTheRim) {
#ifdef MB_SANITIZED
  GTEST_SKIP() << "a 1440 x 1080 render: release builds only";
#endif
  // Radius 511 px, the metered exposure clips the night sky's glow above the
  // ball and its reflection along the top of the rim.
  const synth::Scene s =
      EnvironmentScene((fs::path(MB_TEST_DATA_DIR) / "hdri" / "night.exr").string(), 270.0, 1440);
  const Ellipse truth = TruthEllipse(s);
  ASSERT_GT(truth.semi_minor_px, 500.0);
  const DetectResult r = DetectBalls(RenderPhoto(s));
  ASSERT_GE(r.balls.size(), 1u);
  const Errors e = Compare(r.balls[0], truth);
  RecordProperty("center_err_px", std::to_string(e.center));
  RecordProperty("axes_err_px", std::to_string(e.axes));
  EXPECT_LE(e.center, kClippedSkyTolPx);
  EXPECT_LE(e.axes, kClippedSkyTolPx);
}

TEST(DetectBallsTest, BallInFrontOfAClippedWindowIsFittedOnItsRim) {
  // Radius 170 px in front of white curtains lit by a window, clipped by the
  // metered exposure nearly all round the ball: the rim's edges are against
  // clipped pixels. As bounds they hold the outline at the rim; dropped,
  // the fit rested on the 6 % of the outline left and lay inside the rim.
  const synth::Scene s =
      EnvironmentScene((fs::path(MB_TEST_DATA_DIR) / "hdri" / "interior.exr").string(), 150.0, 480);
  const Ellipse truth = TruthEllipse(s);
  const DetectResult r = DetectBalls(RenderPhoto(s));
  ASSERT_GE(r.balls.size(), 1u);
  const Errors e = Compare(r.balls[0], truth);
  RecordProperty("center_err_px", std::to_string(e.center));
  RecordProperty("axes_err_px", std::to_string(e.axes));
  RecordProperty("visible_fraction", std::to_string(r.balls[0].visible_fraction));
  EXPECT_LE(e.center, kClippedBackgroundTolPx);
  EXPECT_LE(e.axes, kClippedBackgroundTolPx);
}

TEST(DetectBallsTest, BallOutranksShortArcsOfTextureOnItsLevel) {
  const synth::Scene s =
      EnvironmentScene((fs::path(MB_TEST_DATA_DIR) / "hdri" / "city.exr").string(), 270.0, 480);
  const Ellipse truth = TruthEllipse(s);
  const DetectResult r = DetectBalls(RenderPhoto(s));
  ASSERT_GE(r.balls.size(), 1u);
  const Errors e = Compare(r.balls[0], truth);
  RecordProperty("center_err_px", std::to_string(e.center));
  RecordProperty("axes_err_px", std::to_string(e.axes));
  EXPECT_LE(e.center, kTexturedSmallTolPx);
  EXPECT_LE(e.axes, kTexturedSmallTolPx);
}

TEST(DetectBallsTest, LargeBallAmongCirclesOfTexture) {
#ifdef MB_SANITIZED
  GTEST_SKIP() << "a 1440 x 1080 render: release builds only";
#endif
  const synth::Scene s =
      EnvironmentScene((fs::path(MB_TEST_DATA_DIR) / "hdri" / "city.exr").string(), 150.0, 1440);
  const Ellipse truth = TruthEllipse(s);
  ASSERT_GT(truth.semi_minor_px, 500.0);
  const DetectResult r = DetectBalls(RenderPhoto(s));
  ASSERT_GE(r.balls.size(), 1u);
  const Errors e = Compare(r.balls[0], truth);
  RecordProperty("center_err_px", std::to_string(e.center));
  RecordProperty("axes_err_px", std::to_string(e.axes));
  EXPECT_LE(e.center, kTexturedLargeTolPx);
  EXPECT_LE(e.axes, kTexturedLargeTolPx);
}

TEST(DetectBallsTest, FailedEnclosingOutlineGivesWayToTheBallInside) {
#ifdef MB_SANITIZED
  GTEST_SKIP() << "a 1440 x 1080 render: release builds only";
#endif
  const synth::Scene s =
      EnvironmentScene((fs::path(MB_TEST_DATA_DIR) / "hdri" / "studio.exr").string(), 150.0, 1440);
  const Ellipse truth = TruthEllipse(s);
  ASSERT_GT(truth.semi_minor_px, 500.0);
  const DetectResult r = DetectBalls(RenderPhoto(s));
  ASSERT_GE(r.balls.size(), 1u);
  const Errors e = Compare(r.balls[0], truth);
  RecordProperty("center_err_px", std::to_string(e.center));
  RecordProperty("axes_err_px", std::to_string(e.axes));
  EXPECT_LE(e.center, kFallbackFoundFraction * truth.semi_minor_px);
  EXPECT_LE(e.axes, kFallbackFoundFraction * truth.semi_minor_px);
}

// The environment with a ring lamp around the photographer: a band of
// directions `angle_deg` from the direction back at the camera (world +Z),
// `width_deg` wide, `gain` times the environment's median luminance.
// Written as a lat-long EXR into `dir`; the path.
std::string EnvWithRingLamp(const std::string& env_file, const synth::EnvRotation& rotation,
                            double angle_deg, double width_deg, double gain,
                            const std::string& dir) {
  LoadedImage env = ReadImage(env_file);
  Image& img = env.image;
  std::vector<float> luma;
  for (size_t i = 0; i + 2 < img.pixels.size(); i += img.channels) {
    luma.push_back(0.2126f * img.pixels[i] + 0.7152f * img.pixels[i + 1] +
                   0.0722f * img.pixels[i + 2]);
  }
  std::nth_element(luma.begin(), luma.begin() + luma.size() / 2, luma.end());
  const float lamp = static_cast<float>(gain * luma[luma.size() / 2]);
  const LatLongProjection proj(img.width, img.height);
  const Eigen::Vector3d axis = rotation.EnvFromWorld() * Eigen::Vector3d::UnitZ();
  for (int y = 0; y < img.height; ++y) {
    for (int x = 0; x < img.width; ++x) {
      Eigen::Vector3d d;
      if (!proj.DirFromPixel(Eigen::Vector2d(x, y), &d)) continue;
      const double a = std::acos(std::clamp(d.dot(axis), -1.0, 1.0)) * 180.0 / M_PI;
      if (std::abs(a - angle_deg) > 0.5 * width_deg) continue;
      for (int c = 0; c < 3; ++c)
        img.pixels[(static_cast<size_t>(y) * img.width + x) * img.channels + c] = lamp;
    }
  }
  const std::string path = (fs::path(dir) / "ring_lamp.exr").string();
  WriteImage(path, img);
  return path;
}

TEST(DetectBallsTest, OutlineEnclosingARingLampReflectedInside) {
  // A ring lamp around the photographer (a band 116 degrees from the
  // direction back at the camera, 6 degrees wide, 20 times the environment's
  // median) shows as a bright ring at 0.91 of the ball's radius, concentric
  // with the outline and with more support than the rim, which reflects what
  // lies just behind the ball: the outline is not a candidate of its own.
  // Measured 0.40 px (centre) and 0.47 px (axes); before the search for an
  // outline enclosing the best ones, no ball was found.
  constexpr double kLampAngleDeg = 116.0;
  constexpr double kLampWidthDeg = 6.0;
  constexpr double kLampGain = 20.0;
  const fs::path dir = ::mb::testing::FreshTempDir("ring_lamp");
  synth::Scene s =
      EnvironmentScene((fs::path(MB_TEST_DATA_DIR) / "hdri" / "city.exr").string(), 30.0);
  s.env.file = EnvWithRingLamp(s.env.file, s.env.rotation, kLampAngleDeg, kLampWidthDeg, kLampGain,
                               dir.string());
  const Ellipse truth = TruthEllipse(s);
  const DetectResult r = DetectBalls(RenderPhoto(s));
  ASSERT_GE(r.balls.size(), 1u);
  const Errors e = Compare(r.balls[0], truth);
  RecordProperty("center_err_px", std::to_string(e.center));
  RecordProperty("axes_err_px", std::to_string(e.axes));
  EXPECT_LE(e.center, kLowContrastRimTolPx);
  EXPECT_LE(e.axes, kLowContrastRimTolPx);
}

TEST(DetectBallsTest, TextureCandidatesAreDroppedBeforeTheBlurEstimate) {
  // Small circles in the courtyard's texture reach the classic path's passes
  // on the photo; those already far below min_confidence there get no blur
  // estimate (the costly step).
  const synth::Scene s =
      EnvironmentScene((fs::path(MB_TEST_DATA_DIR) / "hdri" / "courtyard.exr").string(), 30.0, 480);
  const Ellipse truth = TruthEllipse(s);
  const DetectResult r = detect_internal::RunClassicDetection(RenderPhoto(s), DetectOptions{});
  ASSERT_GE(r.balls.size(), 1u);
  RecordProperty("blur_estimates", std::to_string(r.num_blur_estimates));

  EXPECT_LE(Compare(r.balls[0], truth).center, kLowContrastRimTolPx);
  EXPECT_GE(r.num_blur_estimates, 1);
  EXPECT_LE(r.num_blur_estimates, kMaxBlurEstimatesTextured);
}

TEST(DetectBallsTest, CentredBallWithAFadingRimIsNotFittedWithAFreeEllipse) {
  // A ball on the optical axis has a circle for its outline. Where the rim
  // reflects what lies just behind the ball its edges fade and shift, and
  // with hundreds of points the information criterion alone takes a free
  // ellipse for those systematic errors; held out, its arcs say otherwise.
  const fs::path hdri = fs::path(MB_TEST_DATA_DIR).parent_path().parent_path() / "samples" / "hdri";
  std::vector<double> axis_difference, axes_err;
  for (int yaw = 0; yaw < 360; yaw += 60) {
    synth::Scene s = ChromeScene(480, 360, 40.0, Eigen::Vector2d(239.5, 179.5), 1.0, 1);
    s.ball.center_in_cam = synth::BallCenterFromPixel(s, Eigen::Vector2d(239.5, 179.5), 4.0, 1.0);
    s.env.source = synth::EnvSource::kFile;
    s.env.file = (hdri / "courtyard.exr").string();
    s.env.rotation.yaw_deg = yaw;
    s.background.kind = synth::BackgroundKind::kEnv;
    s.sensor.gain = 1.0;
    s.sensor.exposure_times_s = {0.5};
    s.render.supersample = 2;
    const Ellipse truth = TruthEllipse(s);
    const DetectResult r = DetectBalls(RenderPhoto(s));
    if (r.balls.empty() ||
        (r.balls[0].ellipse.center_px - truth.center_px).norm() > 0.1 * truth.semi_minor_px) {
      continue;
    }
    axis_difference.push_back(r.balls[0].ellipse.semi_major_px - r.balls[0].ellipse.semi_minor_px);
    axes_err.push_back(Compare(r.balls[0], truth).axes);
    RecordProperty("yaw" + std::to_string(yaw) + "_axis_difference_px",
                   std::to_string(axis_difference.back()));
    RecordProperty("yaw" + std::to_string(yaw) + "_axes_err_px", std::to_string(axes_err.back()));
  }
  ASSERT_GE(axis_difference.size(), 5u);
  RecordProperty("median_axes_err_px", std::to_string(Median(axes_err)));
  EXPECT_LE(*std::max_element(axis_difference.begin(), axis_difference.end()),
            kCentredAxisDifferenceTolPx);
}

TEST(DetectBallsTest, RimBesideAStrongerReflectionInsideIsTheOutline) {
  // The forest behind the ball (radius 170 px, 8-bit, noisy): just inside
  // the rim the foliage is reflected compressed, with edges stronger than
  // the rim's against the foliage beside the ball. With the edge dominance's
  // window reaching 4 level px inwards the ball scored below circles of
  // foliage and both views were missed.
  const std::string forest = (fs::path(MB_TEST_DATA_DIR) / "hdri" / "forest.exr").string();
  for (const double yaw : {30.0, 150.0}) {
    const synth::Scene s = EnvironmentScene(forest, yaw, 480);
    const Ellipse truth = TruthEllipse(s);
    const DetectResult r = DetectBalls(RenderPhoto(s));
    const std::string name = "yaw" + std::to_string(static_cast<int>(yaw));
    ASSERT_GE(r.balls.size(), 1u) << name;
    const Errors e = Compare(r.balls[0], truth);
    RecordProperty(name + "_center_err_px", std::to_string(e.center));
    RecordProperty(name + "_axes_err_px", std::to_string(e.axes));
    EXPECT_LE(e.center, kForestRimTolPx) << name;
    EXPECT_LE(e.axes, kForestRimTolPx) << name;
  }
}

TEST(DetectBallsTest, EnvironmentBehindTheBallOverManyViews) {
#ifdef MB_SANITIZED
  // 24 renders take about 6 minutes under ASan + UBSan; EnvironmentBehindTheBall
  // runs the same code there on one view.
  GTEST_SKIP() << "statistics over 24 renders: release builds only";
#endif
  const fs::path hdri = fs::path(MB_TEST_DATA_DIR).parent_path().parent_path() / "samples" / "hdri";
  std::vector<double> center_err, axes_err, center_z, radius_z;
  for (const char* env : {"courtyard.exr", "studio.exr"}) {
    for (int yaw = 0; yaw < 360; yaw += 30) {
      const synth::Scene s = EnvironmentScene((hdri / env).string(), yaw);
      const Ellipse truth = TruthEllipse(s);
      const DetectResult r = DetectBalls(RenderPhoto(s));
      // The best ball, if it is this one (a miss otherwise).
      if (r.balls.empty() ||
          (r.balls[0].ellipse.center_px - truth.center_px).norm() > 0.1 * truth.semi_minor_px) {
        continue;
      }
      const Errors e = Compare(r.balls[0], truth);
      center_err.push_back(e.center);
      axes_err.push_back(e.axes);
      // The errors in units of the reported uncertainties.
      center_z.push_back(e.center / r.balls[0].center_sigma_px);
      radius_z.push_back(
          std::abs(r.balls[0].ellipse.EquivalentRadius() - truth.EquivalentRadius()) /
          r.balls[0].radius_sigma_px);
    }
  }
  RecordProperty("found", std::to_string(center_err.size()));
  ASSERT_GE(static_cast<int>(center_err.size()), kManyViewsMinFound);
  auto within3 = [](const std::vector<double>& z) {
    return static_cast<double>(
               std::count_if(z.begin(), z.end(), [](double v) { return v <= 3.0; })) /
           z.size();
  };
  RecordProperty("median_center_err_in_sigmas", std::to_string(Median(center_z)));
  RecordProperty("median_radius_err_in_sigmas", std::to_string(Median(radius_z)));
  RecordProperty("center_within_3_sigmas", std::to_string(within3(center_z)));
  RecordProperty("radius_within_3_sigmas", std::to_string(within3(radius_z)));
  EXPECT_GE(within3(center_z), kManyViewsMinCentreWithin3Sigmas);
  EXPECT_LE(Median(radius_z), kManyViewsMaxMedianRadiusSigmas);
  std::vector<double> sorted = center_err;
  std::sort(sorted.begin(), sorted.end());
  const double p75 = sorted[(3 * sorted.size()) / 4];
  RecordProperty("median_center_err_px", std::to_string(Median(center_err)));
  RecordProperty("p75_center_err_px", std::to_string(p75));
  RecordProperty("median_axes_err_px", std::to_string(Median(axes_err)));
  EXPECT_LE(Median(center_err), kManyViewsMedianCentreTolPx);
  EXPECT_LE(p75, kManyViewsP75CentreTolPx);
  EXPECT_LE(Median(axes_err), kManyViewsMedianAxesTolPx);
}

TEST(DetectBallsTest, BlurredOutline) {
  // Most photos are not as sharp as a render: the rim model must assume the
  // photo's own blur, since the outline it finds moves by about 1.5 px per
  // px of blur assumed.
  for (const double blur : {1.0, 3.0}) {
    std::vector<double> center_err, axes_err, blur_est;
    for (uint64_t seed = 0; seed < 3; ++seed) {
      synth::Scene s = ChromeScene(
          800, 600, 40.0, Eigen::Vector2d(401.3 + 7 * seed, 297.8 - 5 * seed), 215.0, seed);
      s.render.supersample = 2;  // the lens blur dominates the pixel's area
      const Ellipse truth = TruthEllipse(s);
      const DetectResult r = DetectBalls(RenderBlurredPhoto(s, blur));
      ASSERT_EQ(r.balls.size(), 1u) << "blur " << blur << " seed " << seed;
      const Errors e = Compare(r.balls[0], truth);
      center_err.push_back(e.center);
      axes_err.push_back(e.axes);
      blur_est.push_back(r.balls[0].edge_blur_px);
    }
    const std::string tag = "blur" + std::to_string(static_cast<int>(blur));
    RecordProperty(tag + "_median_center_err_px", std::to_string(Median(center_err)));
    RecordProperty(tag + "_median_axes_err_px", std::to_string(Median(axes_err)));
    RecordProperty(tag + "_median_blur_estimate_px", std::to_string(Median(blur_est)));
    EXPECT_LE(Median(center_err), kBlurredOutlineTolPerBlur * blur) << "blur " << blur;
    EXPECT_LE(Median(axes_err), kBlurredOutlineTolPerBlur * blur) << "blur " << blur;
    const double total_blur = std::hypot(blur, kRenderBlurPx);
    EXPECT_NEAR(Median(blur_est), total_blur, kBlurEstimateRelTol * total_blur) << "blur " << blur;
  }
}

TEST(DetectBallsTest, BlurredSmallBall) {
  // The classic path's refinement of a blurred 20 px ball is accurate. The
  // verification does not confirm such an outline (the blur spreads the rim
  // into a concentric ramp outside it, as a larger rim would), and on
  // POV-Ray renders the classic path's outlines under 40 px were mostly
  // wrong, so DetectBalls reports it or refuses with it as the first hint,
  // never another outline.
  constexpr double kBlur = 2.0;
  std::vector<double> center_err, axes_err;
  for (uint64_t seed = 0; seed < kBlurredSmallSeeds; ++seed) {
    synth::Scene s = ChromeScene(480, 360, 50.0,
                                 Eigen::Vector2d(190.7 + 3 * seed, 200.2 - 2 * seed), 20.0, seed);
    s.render.supersample = 2;  // the lens blur dominates the pixel's area
    const Ellipse truth = TruthEllipse(s);
    const Image photo = RenderBlurredPhoto(s, kBlur);
    const DetectResult r = detect_internal::RunClassicDetection(photo, DetectOptions{});
    ASSERT_GE(r.balls.size(), 1u) << "seed " << seed;
    const DetectResult d = DetectBalls(photo);
    const std::vector<DetectedBall>& said = d.balls.empty() ? d.alternatives : d.balls;
    ASSERT_GE(said.size(), 1u) << "seed " << seed;
    EXPECT_LE(Compare(said[0], truth).center, kHintReach * truth.EquivalentRadius())
        << "seed " << seed;
    const Errors e = Compare(r.balls[0], truth);
    center_err.push_back(e.center);
    axes_err.push_back(e.axes);
  }
  RecordProperty("median_center_err_px", std::to_string(Median(center_err)));
  RecordProperty("median_axes_err_px", std::to_string(Median(axes_err)));
  EXPECT_LE(Median(center_err), kBlurredSmallCentreTolPx);
  EXPECT_LE(Median(axes_err), kBlurredSmallAxesTolPx);
}

TEST(DetectBallsTest, BallOnAPlainBackdropOutranksCirclesAcrossItsRim) {
  // A chrome ball off-centre in front of a plain grey backdrop, its bright
  // reflection clipped along part of the rim. Small circles through a strong
  // arc of the rim and the reflection's edges beside it straddle the rim and
  // have more edge dominance than the whole outline. The outline accounts
  // for the small ones when outlines are merged (the first view was 46 px
  // off, the second missed), and one that a larger circle of texture kept
  // out of the merge is refined when that circle does not hold (the third,
  // centred, was missed). Views: with noise at 90 degrees of lens, without
  // at 62 degrees.
  struct View {
    double fx_px;
    Eigen::Vector3d center_in_cam;
    double photons;
    double read_sigma;
  };
  const View views[] = {{600.0, {-3.3, -2.2, 9.0}, 20000.0, 0.002},
                        {1000.0, {-2.6, -1.7, 8.0}, 0.0, 0.0},
                        {1000.0, {0.0, 0.0, 8.0}, 0.0, 0.0}};
  const fs::path hdri = fs::path(MB_TEST_DATA_DIR).parent_path().parent_path() / "samples" / "hdri";
  int k = 0;
  for (const View& v : views) {
    synth::Scene s;
    s.image.width_px = 1200;
    s.image.height_px = 900;
    s.camera.fx_px = s.camera.fy_px = v.fx_px;
    s.camera.cx_px = 599.5;
    s.camera.cy_px = 449.5;
    s.ball.radius = 1.0;
    s.ball.center_in_cam = v.center_in_cam;
    s.env.source = synth::EnvSource::kFile;
    s.env.file = (hdri / "courtyard.exr").string();
    s.background.kind = synth::BackgroundKind::kConstant;
    s.background.rgb = Eigen::Vector3d::Constant(0.25);
    s.sensor.gain = 1.0;
    s.sensor.exposure_times_s = {1.0};
    s.sensor.noise.photons_at_full_scale = v.photons;
    s.sensor.noise.read_sigma = v.read_sigma;
    s.sensor.seed = 2;
    s.sensor.bits = 8;
    s.render.supersample = 2;
    const Ellipse truth = TruthEllipse(s);
    const DetectResult r = DetectBalls(RenderPhoto(s));
    const std::string name = "view" + std::to_string(k++);
    ASSERT_GE(r.balls.size(), 1u) << name;
    const Errors e = Compare(r.balls[0], truth);
    RecordProperty(name + "_center_err_px", std::to_string(e.center));
    RecordProperty(name + "_axes_err_px", std::to_string(e.axes));
    EXPECT_LE(e.center, kClippedRimTolPx) << name;
    EXPECT_LE(e.axes, kClippedRimTolPx) << name;
  }
}

TEST(DetectBallsTest, ChromeBallIsRankedBeforeAGreyBall) {
  synth::Scene chrome = ChromeScene(800, 480, 50.0, Eigen::Vector2d(230.4, 240.3), 120.0, 3);
  synth::Scene grey = ChromeScene(800, 480, 50.0, Eigen::Vector2d(590.6, 250.1), 110.0, 4);
  grey.env.source = synth::EnvSource::kConstant;
  grey.env.constant_rgb = Eigen::Vector3d::Constant(0.5);
  synth::RenderOptions ro;
  ro.threads = 2;
  const synth::RenderResult a = synth::Render(chrome, ro);
  const synth::RenderResult b = synth::Render(grey, ro);
  // Both renders share the wall, and no pixel sees both balls: the sum minus
  // one wall is the photo of the two.
  Image frame = a.linear_frames[0];
  for (size_t i = 0; i < frame.pixels.size(); ++i) {
    frame.pixels[i] += b.linear_frames[0].pixels[i] - 0.05f * 0.8f;
  }
  Image photo = synth::EncodeFrame(frame, chrome.sensor.response, 8);
  const DetectResult r = DetectBalls(photo);  // sRGB-encoded input
  ASSERT_EQ(r.balls.size(), 2u);
  EXPECT_TRUE(r.balls[0].is_chrome);
  EXPECT_FALSE(r.balls[1].is_chrome);
  EXPECT_LT((r.balls[0].ellipse.center_px - TruthEllipse(chrome).center_px).norm(), 0.5);
  EXPECT_LT((r.balls[1].ellipse.center_px - TruthEllipse(grey).center_px).norm(), 0.5);
  DetectOptions one;
  one.max_balls = 1;
  const DetectResult r1 = DetectBalls(photo, one);
  ASSERT_EQ(r1.balls.size(), 1u);
  EXPECT_TRUE(r1.balls[0].is_chrome);
}

TEST(DetectBallsTest, HintRestrictsTheSearch) {
  const synth::Scene s = ChromeScene(480, 360, 50.0, Eigen::Vector2d(250.0, 170.0), 60.0, 2);
  const Image photo = RenderPhoto(s);
  DetectOptions o;
  o.hint = CircleHint{Eigen::Vector2d(255.0, 165.0), 55.0};
  const DetectResult r = DetectBalls(photo, o);
  ASSERT_EQ(r.balls.size(), 1u);
  EXPECT_LT((r.balls[0].ellipse.center_px - TruthEllipse(s).center_px).norm(), 0.3);
  o.hint = CircleHint{Eigen::Vector2d(60.0, 60.0), 30.0};  // nothing there
  EXPECT_TRUE(DetectBalls(photo, o).balls.empty());
}

// A bright flange around the ball's outline, out to `outer` times its size
// (about the outline's centre), painted on the encoded photo with each
// pixel's covered fraction (16 samples): a dome mirror's rim and its mount.
void PaintFlange(const Ellipse& outline, double outer, float value, Image* img) {
  Ellipse flange = outline;
  flange.semi_major_px *= outer;
  flange.semi_minor_px *= outer;
  const double th = outline.angle_deg * M_PI / 180.0;
  auto inside = [&](const Ellipse& e, double x, double y) {
    const double dx = x - e.center_px.x(), dy = y - e.center_px.y();
    const double u = (std::cos(th) * dx + std::sin(th) * dy) / e.semi_major_px;
    const double v = (-std::sin(th) * dx + std::cos(th) * dy) / e.semi_minor_px;
    return u * u + v * v <= 1.0;
  };
  for (int y = 0; y < img->height; ++y) {
    for (int x = 0; x < img->width; ++x) {
      int covered = 0;
      for (int k = 0; k < 16; ++k) {
        const double sx = x - 0.375 + 0.25 * (k % 4), sy = y - 0.375 + 0.25 * (k / 4);
        covered += inside(flange, sx, sy) && !inside(outline, sx, sy);
      }
      if (covered == 0) continue;
      for (int c = 0; c < img->channels; ++c) {
        float& v = img->at(x, y, c);
        v = std::clamp(v + covered / 16.0f * (value - v), 0.0f, 1.0f);
      }
    }
  }
}

TEST(FindHintedCircleTest, PicksTheConcentricEdgeNearestTheHint) {
  // Two concentric steps, at radius 100 (weak, on three quarters of the
  // circle) and 106 (three times as strong, all round), anti-aliased over a
  // pixel: the consensus takes the outermost, a hint the one it is near,
  // though the other has more support.
  detect_internal::LumaPlane plane;
  plane.w = plane.h = 300;
  plane.values.resize(300 * 300);
  const Eigen::Vector2d c(151.3, 148.6);
  for (int y = 0; y < 300; ++y) {
    for (int x = 0; x < 300; ++x) {
      const double d = (Eigen::Vector2d(x, y) - c).norm();
      // The weak step is missing on a quarter of the circle.
      const double weak = std::atan2(y - c.y(), x - c.x()) > M_PI / 2.0 ? 0.0 : 0.1;
      plane.values[y * 300 + x] = static_cast<float>(0.2 + weak * std::clamp(d - 99.5, 0.0, 1.0) +
                                                     0.3 * std::clamp(d - 105.5, 0.0, 1.0));
    }
  }
  detect_internal::ConsensusSearch cs;
  const auto outer = detect_internal::FindConsensusCircle(plane, c, 103.0, cs);
  ASSERT_TRUE(outer.ok);
  EXPECT_NEAR(outer.radius_px, 106.0, 0.25);
  cs.inner = 0.9;
  cs.outer = 1.1;
  for (double hinted : {99.0, 101.5, 104.5, 107.0}) {
    const auto r =
        detect_internal::FindHintedCircle(plane, c + Eigen::Vector2d(2.0, -1.5), hinted, cs);
    ASSERT_TRUE(r.ok) << hinted;
    EXPECT_NEAR(r.radius_px, hinted < 103.0 ? 100.0 : 106.0, 0.25) << hinted;
    EXPECT_LT((r.center_px - c).norm(), 0.25) << hinted;
  }
}

TEST(FindConsensusCircleTest, SearchOutsideACircleFindsTheOneEnclosingIt) {
  // Concentric steps at radius 80 (strong, all round) and 100 (a third as
  // strong, on three quarters of the circle). Searched outside the inner one
  // (from 1.04 to 1.5 of its radius) from a centre 6 px off, the consensus
  // finds the outer one.
  detect_internal::LumaPlane plane;
  plane.w = plane.h = 300;
  plane.values.resize(300 * 300);
  const Eigen::Vector2d c(151.3, 148.6);
  for (int y = 0; y < 300; ++y) {
    for (int x = 0; x < 300; ++x) {
      const double d = (Eigen::Vector2d(x, y) - c).norm();
      const double weak = std::atan2(y - c.y(), x - c.x()) > M_PI / 2.0 ? 0.0 : 0.1;
      plane.values[y * 300 + x] = static_cast<float>(0.2 + 0.3 * std::clamp(d - 79.5, 0.0, 1.0) -
                                                     weak * std::clamp(d - 99.5, 0.0, 1.0));
    }
  }
  detect_internal::ConsensusSearch cs;
  cs.inner = 1.04;
  cs.outer = 1.5;
  cs.max_center_offset = 0.15;
  const auto r =
      detect_internal::FindConsensusCircle(plane, c + Eigen::Vector2d(5.0, -3.5), 80.0, cs);
  ASSERT_TRUE(r.ok);
  EXPECT_NEAR(r.radius_px, 100.0, 0.25);
  EXPECT_LT((r.center_px - c).norm(), 0.25);
}

TEST(DetectBallsTest, HintSelectsTheRimInsideAFlange) {
  // A dome mirror in its mount: a bright flange 6 % of the radius wide
  // around the rim. Without a hint the outermost closed outline, the
  // flange's, is taken for the ball; a hint near the rim selects the rim.
  // What is tested is that choice (the flange's outer edge is 9 px away): a
  // rim against a bright flange has the low contrast of a rim against the
  // environment (kLowContrastRimTolPx). Measured with this flange: centre
  // 0.39 px, axes below 0.2 px; 0.03 to 0.51 px for flange values 0.4 to 0.8.
  const synth::Scene s = ChromeScene(640, 480, 50.0, Eigen::Vector2d(330.0, 236.0), 150.0, 3);
  const Ellipse truth = TruthEllipse(s);
  constexpr double kFlange = 1.06;
  const Image photo = RenderPhoto(s, [&](Image* img) { PaintFlange(truth, kFlange, 0.6f, img); });
  DetectOptions o;
  o.max_balls = 1;
  const DetectResult automatic = DetectBalls(photo, o);
  ASSERT_EQ(automatic.balls.size(), 1u);
  EXPECT_GT(automatic.balls[0].equivalent_radius_px,
            truth.EquivalentRadius() * (1.0 + 0.8 * (kFlange - 1.0)));
  // A hint good to 1 % of the radius, off in either direction.
  for (double scale : {0.99, 1.01}) {
    o.hint =
        CircleHint{truth.center_px + Eigen::Vector2d(1.5, -1.0), scale * truth.EquivalentRadius()};
    const DetectResult r = DetectBalls(photo, o);
    ASSERT_EQ(r.balls.size(), 1u) << scale;
    const Errors e = Compare(r.balls[0], truth);
    EXPECT_LT(e.center, kLowContrastRimTolPx) << scale;
    EXPECT_LT(e.axes, kLowContrastRimTolPx) << scale;
  }
}

TEST(DetectBallsTest, JsonAndOverlay) {
  const synth::Scene s = ChromeScene(320, 240, 50.0, Eigen::Vector2d(160.0, 120.0), 50.0, 1);
  const Image photo = RenderPhoto(s);
  const DetectResult r = DetectBalls(photo);
  ASSERT_EQ(r.balls.size(), 1u);
  const nlohmann::json j = nlohmann::json::parse(DetectResultToJson(r));
  ASSERT_EQ(j["balls"].size(), 1u);
  const auto& b = j["balls"][0];
  EXPECT_NEAR(b["ellipse"]["center"][0].get<double>(), r.balls[0].ellipse.center_px.x(), 1e-9);
  EXPECT_EQ(b["ellipse"]["axes"].size(), 2u);
  for (const char* key : {"rms_px", "visible_fraction", "confidence"}) {
    EXPECT_TRUE(b.contains(key)) << key;
  }
  EXPECT_DOUBLE_EQ(b["edge_blur_px"].get<double>(), r.balls[0].edge_blur_px);
  EXPECT_EQ(b["edge_points_px"].size(), r.balls[0].edge_points_px.size());
  // The stages add up to the total (edges and fit are work within them).
  const auto& t = j["timings_ms"];
  double stages = 0.0;
  for (const char* stage : {"pyramid", "candidates", "coarse", "fine", "rank"}) {
    stages += t[stage].get<double>();
  }
  // Between the stages: argument checks and copying the result, microseconds.
  constexpr double kUntimedMs = 1.0;
  EXPECT_NEAR(stages, t["total"].get<double>(), kUntimedMs) << t.dump();
  const Image overlay = DrawDetectOverlay(photo, r);
  EXPECT_EQ(overlay.width, photo.width);
  EXPECT_EQ(overlay.channels, 3);
  // The outline (green) and the accepted points (yellow) are drawn: full
  // green, no blue.
  Eigen::Vector2d p, n;
  detect_internal::EllipsePointAndNormal(r.balls[0].ellipse, 0.3, &p, &n);
  const int x = static_cast<int>(std::lround(p.x())), y = static_cast<int>(std::lround(p.y()));
  float green = 0.0f;
  for (int dy = -1; dy <= 1; ++dy)
    for (int dx = -1; dx <= 1; ++dx)
      if (overlay.at(x + dx, y + dy, 2) < 0.1f)
        green = std::max(green, overlay.at(x + dx, y + dy, 1));
  EXPECT_GT(green, 0.9f);
}

TEST(DetectBallsTest, RealPhotosAgreeWithHandAnnotations) {
  const fs::path dir = fs::path(MB_TEST_DATA_DIR) / "photos";
  std::ifstream in(dir / "annotations.json");
  ASSERT_TRUE(in.good());
  const nlohmann::json anns = nlohmann::json::parse(in);
  ASSERT_GE(anns.size(), 3u);
  for (const auto& a : anns) {
    const std::string file = a["file"].get<std::string>();
    const LoadedImage img = ReadImage((dir / file).string());
    DetectOptions o;
    o.max_balls = 1;
    const DetectResult r = DetectBalls(img.image, o);
    ASSERT_EQ(r.balls.size(), 1u) << file;
    const Ellipse& e = r.balls[0].ellipse;
    const double th = e.angle_deg * M_PI / 180.0;
    const double hx = std::hypot(e.semi_major_px * std::cos(th), e.semi_minor_px * std::sin(th));
    const double hy = std::hypot(e.semi_major_px * std::sin(th), e.semi_minor_px * std::cos(th));
    // Distances from each image edge to the bounding square, in the same
    // sense as crop_px: pixel edges are at -0.5 and W - 0.5.
    const double left = e.center_px.x() - hx + 0.5;
    const double right = img.image.width - 0.5 - (e.center_px.x() + hx);
    const double top = e.center_px.y() - hy + 0.5;
    const double bot = img.image.height - 0.5 - (e.center_px.y() + hy);
    const double tol = kAnnotationRelTol * r.balls[0].equivalent_radius_px + kAnnotationAbsTolPx;
    const auto& c = a["crop_px"];
    EXPECT_NEAR(left, c["left"].get<double>(), tol) << file;
    EXPECT_NEAR(right, c["right"].get<double>(), tol) << file;
    EXPECT_NEAR(top, c["top"].get<double>(), tol) << file;
    EXPECT_NEAR(bot, c["bot"].get<double>(), tol) << file;
  }
}

}  // namespace
}  // namespace mb

namespace mb {
namespace {

// A hint narrows the search but does not lower the bar: what is reported
// is held to min_confidence (the stages let a hinted outline through at a
// fraction of it), and the ball becomes the first alternative instead.
TEST(DetectBallsTest, AHintDoesNotBypassTheMinimumConfidence) {
  const std::string studio = (fs::path(MB_TEST_DATA_DIR) / "hdri" / "studio.exr").string();
  const synth::Scene s = EnvironmentScene(studio, 150.0, 480);
  const Image photo = RenderPhoto(s);
  const Ellipse truth = TruthEllipse(s);
  const DetectResult free_run = DetectBalls(photo);
  ASSERT_FALSE(free_run.balls.empty());
  ASSERT_LT(free_run.balls[0].confidence, 1.0);
  DetectOptions hinted;
  hinted.hint = CircleHint{truth.center_px, std::sqrt(truth.semi_major_px * truth.semi_minor_px)};
  hinted.min_confidence = 1.0;  // above any confidence but a perfect one
  const DetectResult r = DetectBalls(photo, hinted);
  EXPECT_TRUE(r.balls.empty()) << "reported at " << r.balls[0].confidence;
  ASSERT_FALSE(r.alternatives.empty());
  EXPECT_LT((r.alternatives[0].ellipse.center_px - truth.center_px).norm(), 2.0);
}

}  // namespace
}  // namespace mb
