#include "capture/internal/refine.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>

#include "capture/detect_candidates.h"
#include "capture/detect_ellipse_fit.h"
#include "capture/internal/outline_search.h"

namespace mb::detect_internal {
namespace {

// An edge peak along a normal must exceed the derivative noise by this factor...
constexpr double kEdgeSnr = 4.0;
// ... and this fraction of the median peak strength of its pass (which drops
// the faint peaks where the rim's contrast vanishes).
constexpr double kRelativeStrength = 0.3;
// Passes take the outermost edge within this fraction of the strongest's
// strength (detect_edges.h ProfileSearch::outermost_fraction): what lies
// behind the ball is reflected compressed towards the rim, its edges a pixel
// or a few inside the outline. On renders with the environment behind the
// ball the median centre error drops from 0.9 to 0.26 px (docs/detect.md).
constexpr double kOutermostEdgeFraction = 0.3;
// Refinement on a level: the edge is sought within this many level px of the
// outline (the previous level's fit is good to about half of its pixel,
// i.e. one pixel here).
constexpr double kLevelSearchPx = 3.0;
// Passes on the candidate's level, where an outline that is far from its
// candidate circle (a strongly elliptical one) grows into shape.
constexpr int kCandidateLevelPasses = 4;
// The consensus search runs on the coarsest level where the candidate has at
// least this radius (level px): enough rays and pixels to tell the outline
// from concentric rings, few enough samples to stay cheap.
constexpr double kConsensusLevelRadius = 96.0;
// The hint's own candidate is sought within this fraction of the hinted
// radius (radius and centre), keeping this many edges per ray (a weak rim
// beside the strong edges of a flange or of reflected lamps).
constexpr double kHintRadiusRange = 0.1;
constexpr int kHintPeaksPerRay = 8;
// ... on the coarsest level where it has at least this radius (level px):
// a flange's edges a percent of the radius apart stay apart there.
constexpr double kHintLevelRadius = 256.0;
// Of the outlines in that range the best supported wins, its support
// weighted by a Gaussian of its distance from the hint with this standard
// deviation (fraction of the radius): a hint good to a few percent picks the
// rim, not the flange line 2 % away with more support.
constexpr double kHintSigma = 0.015;
// Passes on the levels after the hinted outline is found prefer edges near
// it (a Gaussian weight of this many level px), not the strongest nearby.
constexpr double kHintLevelPriorPx = 1.0;
// A ball's outline may have less support than a ring reflected inside it (a
// ring lamp around the photographer, a dome mirror's ceiling lamps) and so
// not be a candidate of its own. Outside each of the best outlines the
// consensus looks for one that encloses it, between these multiples of its
// radius. One with more support than the inner outline competes in its own
// right; one with less is refined after the inner outline (as far as it can
// still win the merge if that holds), and the merge then judges the two
// (kEnclosingWinsAt).
constexpr double kEnclosingInner = 1.04;
// CoarseHypotheses: the consensus circles with at least this fraction of
// the best one's support, at most kLumaHypotheses of luminance edges and
// kTextureHypotheses of texture edges (an edge there steps by at least
// kTextureEdgeStrength per level px), enclosing ones up to this radius.
constexpr double kHypothesisSupportRatio = 0.4;
constexpr int kLumaHypotheses = 4;
constexpr int kTextureHypotheses = 2;
constexpr double kTextureEdgeStrength = 0.02;
// The anisotropy channel (outline_search.h EdgeChannel::structure): an edge
// there steps by at least this per level px; its energy floor.
constexpr double kAnisotropyEdgeStrength = 0.05;
constexpr double kAnisotropyFloor = 1e-5;
constexpr double kHypothesisEnclosingOuter = 1.6;
constexpr double kEnclosingOuter = 1.5;
// ... with its centre within this many radii of the inner one's, and at
// least this fraction of it inside the frame: an outline that the frame
// cuts more does not overturn one with more support.
constexpr double kEnclosingCenterOffset = 0.15;

// Passes on the photo's pixels prefer edges near the prediction: a Gaussian
// weight of this many fine-level pixels (the coarser fit is good to half of
// one).
constexpr double kPhotoPriorPerFactor = 1.0;
// An ellipse counts as pointing at the frame's centre (PointsAtFrameCentre)
// with its axes at least this far apart, its centre at least this fraction
// of the half-diagonal from the frame's centre, and its major axis within
// this many degrees of the line to it.
constexpr double kMinTellingAxisRatio = 1.02;
constexpr double kMinTellingOffset = 0.1;
constexpr double kMaxAxisMisalignmentDeg = 12.0;
// A pass that moves the outline anywhere by more than this many times its
// search window is not taken: a partial outline's robust fit can jump to
// another circle through part of its edges, far from the one it refines.
constexpr double kMaxPassMoveWindows = 2.0;
// Edge points with a clipped pixel within ClipReachPx along their normal are
// bounds, not measurements: the edge of the clipping, at the rim or inside
// it. The derivative that locates an edge sees kClipReachSigmas of its
// Gaussian each side, and the point itself is good to a pixel. Dropped
// instead (until 2026-12-21), the fit rested on the rest: a ball in front
// of a clipped window, 6 % of it measured, was fitted 6.8 px inside.
constexpr double kClipReachSigmas = 3.0;
// Arcs of equal angle held out in turn to check that an ellipse preferred by
// the information criterion predicts what it was not fitted to: 22.5
// degrees. Measured with robust refits of the rest: with 45 degrees the free
// ellipse, bridging a held-out arc next to a clipped or faded one, lost a
// true ellipse of a partial outline (1.5 px between the axes over 200
// degrees; centre error 0.6 -> 1.8 px) and one of the real photos; with 11.25
// fewer of the faded rims' false ellipses were rejected.
constexpr int kHeldOutArcs = 16;
// The reported uncertainties are the largest of the fit's and of
// delete-one-arc jackknifes with arcs of these counts (22.5, 45 and 90
// degrees): edge errors persist along arcs of every length (a clipped
// stretch, a side of the rim that fades into what it reflects). On the 48
// renders of bench/detect_env_behind the centre errors were 2.1 times the
// fit's own (median; 29 of 46 within 3), 1.5 times with 16 arcs alone (35),
// 1.1 times with all three (41; for Gaussian errors 1.18 and 45.5).
constexpr std::array<int, 3> kJackknifeArcs = {16, 8, 4};
// Sanity bounds on a refined outline relative to its candidate.
constexpr double kMaxAxisRatio = 3.0;
constexpr double kMaxRadiusChange = 1.8;
// Residual that a clean edge leaves (px): rms below this costs little
// confidence. Real photos at 1024 px leave about 1 px (blur, JPEG, a rim
// that is not a perfect step), clean renders 0.1 px.
constexpr double kRmsRefBasePx = 0.5;
constexpr double kRmsRefPerRadius = 0.003;
// A candidate whose confidence before the last photo pass is below this times
// min_confidence is dropped (RefineCandidate).
constexpr double kProvisionalConfidenceFactor = 0.5;
// Edge dominance is measured on the coarsest level where the ball has at
// least this radius (level px), within kDominanceWindowPx outside the
// outline, an edge counting when it lies within kDominanceTolPx of it.
constexpr double kDominanceLevelRadius = 60.0;
constexpr double kDominanceWindowPx = 4.0;
constexpr double kDominanceTolPx = 1.25;
// ... but the window reaches only this many tolerances inside the outline.
// Just inside a mirror ball's rim what lies behind the ball is reflected
// compressed without bound, and its edges (a bright band against a dark
// reflection) are often stronger than the rim against what the photo shows
// beside the ball: with the full window inwards, a ball on a plain backdrop
// had a dominance of 0.3 to 0.5, below the circles of texture inside it. A
// ring reflected farther in (a ring lamp at 0.91 of the radius) stays
// outside this reach.
constexpr double kDominanceInnerTols = 2.0;

// Blurs (px) tried for the rim model, and the profiles used to choose.
// 0.5 px is a sharp render sampled bilinearly (box 1/12 + tent 1/6 px^2).
constexpr double kBlurCandidates[] = {0.5, 0.7, 1.0, 1.4, 2.0, 3.0, 4.5};
// One profile per kBlurProfileSpacingPx of the outline (profiles closer
// than that share most of their pixels), kMinBlurProfiles to kBlurProfiles.
constexpr int kBlurProfiles = 120;
constexpr int kMinBlurProfiles = 32;
constexpr double kBlurProfileSpacingPx = 2.0;
// The estimate is refined by up to kBlurRefinements parabolic steps, until
// a step would be shorter than kBlurRelTol in log blur (0.5 %).
constexpr int kBlurRefinements = 4;
constexpr double kBlurRelTol = 0.005;
// The rim model is fitted within max(kMinModelMarginPx, kModelMarginPerBlur
// * blur) px beyond its search range (ModelMargin); the blur is estimated
// again on the window of its estimate, at most kMaxMarginRounds times in
// all, until the window changes by less than kMarginRelTol.
constexpr double kMinModelMarginPx = 2.5;
constexpr double kModelMarginPerBlur = 4.0;
constexpr int kMaxMarginRounds = 3;
constexpr double kMarginRelTol = 0.1;

}  // namespace

double MsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

double MedianOf(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + mid, v.end());
  return v[mid];
}

namespace {

// Outline points and outward normals spaced evenly in arc length.
void OutlineSamples(const Ellipse& e, int n, std::vector<Eigen::Vector2d>* pts,
                    std::vector<Eigen::Vector2d>* nrm) {
  const std::vector<double> ts = EllipseEvenArcParameters(e, n);
  pts->resize(n);
  nrm->resize(n);
  for (int i = 0; i < n; ++i) {
    EllipsePointAndNormal(e, ts[i], &(*pts)[i], &(*nrm)[i]);
  }
}

// One refine -> fit pass on a level (or on the photo when plane is null).
struct PassResult {
  bool ok = false;
  Ellipse ellipse;                         // photo px
  std::vector<Eigen::Vector2d> points_px;  // edge points found (photo px)
  std::vector<double> residuals_px;        // of points_px to the fit (photo px)
  // Per point: an edge against clipped pixels, a bound the outline encloses
  // (EllipseFitOptions::one_sided) rather than a measurement of it.
  std::vector<bool> bound;
  EllipseFitResult fit;  // residual scale and threshold in photo px
  int num_normals = 0;
  int num_in_frame = 0;
  bool circle = false;
};

// The reach (px) of the clipping test for edges located with a derivative
// of Gaussian of sigma_px: 4 px for the default 1 px.
int ClipReachPx(double sigma_px) {
  return static_cast<int>(std::ceil(kClipReachSigmas * sigma_px)) + 1;
}

// True if a pixel within reach_px of p along the normal has a channel at or
// above the clipping level.
bool NearClipped(const Image& photo, const Eigen::Vector2d& p, const Eigen::Vector2d& normal,
                 float clip_value, int reach_px) {
  for (int k = -reach_px; k <= reach_px; ++k) {
    const Eigen::Vector2d q = p + k * normal;
    const int x = static_cast<int>(std::lround(q.x())), y = static_cast<int>(std::lround(q.y()));
    if (x < 0 || y < 0 || x >= photo.width || y >= photo.height) continue;
    const float* px = photo.pixels.data() + photo.index(x, y);
    for (int c = 0; c < std::min(photo.channels, 3); ++c) {
      if (px[c] >= clip_value) return true;
    }
  }
  return false;
}

// True if the ellipse predicts arcs of the outline left out of its fit at
// least as well as the circle does (PredictHeldOutArcs, on the ellipse's
// inliers). Systematic edge errors (a rim fading where it reflects what lies
// behind the ball, edges dropped beside clipped pixels) let a free ellipse
// lower the residual of a partial outline, and with many points the
// information criterion then takes it; an ellipse that the data determines
// also predicts the arcs it was not fitted to.
bool EllipsePredictsHeldOutArcs(const std::vector<Eigen::Vector2d>& points,
                                const std::vector<bool>& bound, const EllipseFitResult& ellipse_fit,
                                const EllipseFitResult& circle_fit) {
  std::vector<Eigen::Vector2d> inliers;
  inliers.reserve(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    if (!bound[i] && std::abs(ellipse_fit.residuals_px[i]) <= ellipse_fit.threshold_px) {
      inliers.push_back(points[i]);
    }
  }
  const HeldOutArcErrors e =
      PredictHeldOutArcs(inliers, ellipse_fit.ellipse, circle_fit.ellipse, kHeldOutArcs);
  return e.ellipse_sse_px2 <= e.circle_sse_px2;
}

// True if an elongated ellipse's major axis points at the frame's centre, as
// a ball's outline does at the principal point (at the centre for all but
// cropped photos): the physical reason for an ellipse, which a free fit to
// a rim's systematic errors has not. Outlines near the centre, or nearly
// circles, do not tell.
bool PointsAtFrameCentre(const Ellipse& e, const Eigen::Vector2d& centre) {
  const Eigen::Vector2d d = e.center_px - centre;
  if (e.semi_major_px < kMinTellingAxisRatio * e.semi_minor_px ||
      d.norm() < kMinTellingOffset * centre.norm()) {
    return false;
  }
  const double th = e.angle_deg * M_PI / 180.0;
  const double cos_angle = std::abs(std::cos(th) * d.x() + std::sin(th) * d.y()) / d.norm();
  return cos_angle >= std::cos(kMaxAxisMisalignmentDeg * M_PI / 180.0);
}

// The largest distance (px) between two outlines along 64 directions from
// the first's centre.
double OutlineMove(const Ellipse& a, const Ellipse& b) {
  double worst = 0.0;
  for (int i = 0; i < 64; ++i) {
    Eigen::Vector2d p, n;
    EllipsePointAndNormal(a, 2.0 * M_PI * i / 64, &p, &n);
    worst = std::max(worst, std::abs(EllipseSampsonDistance(b, p)));
  }
  return worst;
}

// The rim model's window beyond its search range for a blur (px): a few
// blurs, at least the margin that sharp photos need.
double ModelMargin(double blur) { return std::max(kMinModelMarginPx, kModelMarginPerBlur * blur); }

PassResult RefinePass(const LumaSampler& luma, const LumaPlane* plane, const Ellipse& photo_ellipse,
                      int min_normals, int max_normals, double search_px, double prior_px,
                      double sigma_px, double noise, const DetectOptions& opt,
                      DetectTimings* timings, double psf_sigma = 0.0, const Image* photo = nullptr,
                      float clip_value = 0.0f) {
  PassResult out;
  auto t0 = std::chrono::steady_clock::now();
  const Ellipse e = ToLevel(photo_ellipse, plane);
  const int n =
      std::clamp(static_cast<int>(std::lround(EllipsePerimeter(e))), min_normals, max_normals);
  out.num_normals = n;
  std::vector<Eigen::Vector2d> pts, nrm;
  OutlineSamples(e, n, &pts, &nrm);
  ProfileSearch s;
  s.search_px = search_px;
  s.sigma_px = sigma_px;
  s.step_px = std::clamp(0.5 * sigma_px, 0.25, 1.0);
  s.prior_sigma_px = prior_px;
  s.min_strength = kEdgeSnr * DerivativeNoiseSigma(noise, sigma_px);
  s.model_psf_sigma_px = psf_sigma;
  s.model_margin_px = ModelMargin(psf_sigma);
  s.outermost_fraction = kOutermostEdgeFraction;
  // Threads pay off for the long profiles on the photo's pixels only.
  s.threads = plane == nullptr ? WorkerThreads(opt) : 1;
  const std::vector<EdgeHit> hits = FindEdgesAlongNormals(luma, pts, nrm, s);
  std::vector<double> strengths;
  for (const EdgeHit& h : hits) {
    out.num_in_frame += h.in_frame;
    if (h.found) strengths.push_back(h.strength);
  }
  const double min_strength = kRelativeStrength * MedianOf(strengths);
  std::vector<Eigen::Vector2d> level_points, measured;
  std::vector<bool> bound;
  for (size_t i = 0; i < hits.size(); ++i) {
    const EdgeHit& h = hits[i];
    if (!h.found || h.strength < min_strength) continue;
    // An edge against clipped pixels is where the clipping ends: at the rim,
    // or inside it where the rim, reflecting what lies just behind the ball,
    // clips too. Not a measurement of the outline but a bound on it: the
    // outline encloses it (within EllipseFitOptions::one_sided_margin; a
    // blurred step far brighter than the clip reaches it a little outside).
    const bool is_bound =
        plane == nullptr && clip_value > 0.0f &&
        NearClipped(*photo, h.point_px, nrm[i], clip_value, ClipReachPx(sigma_px));
    level_points.push_back(h.point_px);
    bound.push_back(is_bound);
    if (!is_bound) measured.push_back(h.point_px);
  }
  timings->edges_ms += MsSince(t0);
  t0 = std::chrono::steady_clock::now();
  EllipseFitOptions fo;
  const double found_fraction = static_cast<double>(measured.size()) / n;
  out.circle = opt.circle_only || found_fraction < opt.min_arc_for_ellipse;
  fo.circle_only = out.circle;
  // The scale floor: 0.1 px on the photo, 0.05 level px on a level.
  fo.min_scale_px = plane == nullptr ? 0.1 : 0.05;
  fo.one_sided = bound;
  EllipseFitResult fit = FitEllipseRobust(level_points, e, fo);
  if (fit.ok && !out.circle) {
    // Model choice on the ellipse's inliers: the ellipse's two extra
    // parameters must pay for themselves by the Bayesian information
    // criterion (n ln(RSS / n) + k ln n). On a short or noisy arc a free
    // ellipse fits noise, and the circle is the better outline.
    EllipseFitOptions co = fo;
    co.circle_only = true;
    EllipseFitResult cfit = FitEllipseRobust(level_points, e, co);
    if (cfit.ok) {
      double rss_e = 0.0, rss_c = 0.0;
      int n_in = 0;
      for (size_t i = 0; i < level_points.size(); ++i) {
        if (bound[i] || std::abs(fit.residuals_px[i]) > fit.threshold_px) continue;
        ++n_in;
        rss_e += fit.residuals_px[i] * fit.residuals_px[i];
        rss_c += cfit.residuals_px[i] * cfit.residuals_px[i];
      }
      if (n_in > 8) {
        const double bic_e = n_in * std::log(std::max(rss_e, 1e-300) / n_in) + 5.0 * std::log(n_in);
        const double bic_c = n_in * std::log(std::max(rss_c, 1e-300) / n_in) + 3.0 * std::log(n_in);
        const Eigen::Vector2d frame_centre(0.5 * (luma.width() - 1), 0.5 * (luma.height() - 1));
        if (bic_c <= bic_e || (!EllipsePredictsHeldOutArcs(level_points, bound, fit, cfit) &&
                               !PointsAtFrameCentre(fit.ellipse, frame_centre))) {
          fit = std::move(cfit);
          out.circle = true;
        }
      }
    }
  }
  timings->fit_ms += MsSince(t0);
  if (!fit.ok) return out;
  const double f = plane == nullptr ? 1.0 : plane->factor;
  out.ok = true;
  out.ellipse = ToPhoto(fit.ellipse, plane);
  out.points_px.reserve(level_points.size());
  for (size_t i = 0; i < level_points.size(); ++i) {
    out.points_px.push_back(plane == nullptr ? level_points[i] : plane->ToPhoto(level_points[i]));
    out.residuals_px.push_back(fit.residuals_px[i] * f);
  }
  out.bound = std::move(bound);
  fit.threshold_px *= f;
  fit.scale_px *= f;
  out.fit = std::move(fit);
  return out;
}

bool Plausible(const Ellipse& e, const Candidate& c) {
  if (!(e.semi_minor_px > 0.0) || e.semi_major_px > kMaxAxisRatio * e.semi_minor_px) return false;
  const double r = e.EquivalentRadius();
  if (r > kMaxRadiusChange * c.radius_px || r < c.radius_px / kMaxRadiusChange) return false;
  return (e.center_px - c.center_px).norm() < c.radius_px;
}

// The blur (standard deviation of a Gaussian PSF, px) of the photo at the
// outline: the one under which the rim model fits a subset of the profiles
// best. The outline the model finds moves inwards by 1.2 to 1.8 px per px of
// blur assumed on a Fresnel rim (the cusp and the blur trade off), so a grid
// of blurs alone would bias it by a few tenths of a pixel: the best of
// kBlurCandidates is refined by parabolic steps in log blur. Fits compare
// only on the same window; the window is ModelMargin of the estimate, so the
// estimate is repeated on the window of the last one until the window
// changes by less than kMarginRelTol.
double EstimateRimBlur(const PhotoLuma& luma, const Ellipse& e, const Pyramid& pyr, int threads,
                       DetectTimings* timings) {
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<Eigen::Vector2d> pts, nrm;
  const int num_profiles = std::clamp(static_cast<int>(EllipsePerimeter(e) / kBlurProfileSpacingPx),
                                      kMinBlurProfiles, kBlurProfiles);
  OutlineSamples(e, num_profiles, &pts, &nrm);
  ProfileSearch s;
  s.search_px = 2.5;
  s.sigma_px = 1.0;
  s.step_px = 0.25;
  s.min_strength = kEdgeSnr * DerivativeNoiseSigma(pyr.photo_noise, 1.0);
  s.threads = threads;
  auto fits = [&](double blur) {
    s.model_psf_sigma_px = blur;
    return FindEdgesAlongNormals(luma, pts, nrm, s);
  };
  constexpr int kNumCandidates = static_cast<int>(std::size(kBlurCandidates));
  auto estimate = [&]() {
    // The profiles whose fits work under every candidate blur are the ones
    // compared; a blur under which one of them fails is not chosen.
    std::vector<std::vector<EdgeHit>> grid;
    for (double b : kBlurCandidates) grid.push_back(fits(b));
    std::vector<size_t> used;
    for (size_t i = 0; i < pts.size(); ++i) {
      bool every = true;
      for (const auto& hits : grid) every = every && hits[i].model_sse >= 0.0;
      if (every) used.push_back(i);
    }
    if (used.empty()) return kBlurCandidates[0];
    auto total = [&](const std::vector<EdgeHit>& hits) {
      double sum = 0.0;
      for (size_t i : used) {
        if (hits[i].model_sse < 0.0) return std::numeric_limits<double>::infinity();
        sum += hits[i].model_sse;
      }
      return sum;
    };
    // Successive parabolic interpolation in log blur: the vertex of the
    // parabola through the best point and its neighbours, kBlurRefinements
    // times, kept inside the bracket; the best point found is the estimate.
    std::vector<std::pair<double, double>> pts_f;  // (log blur, sse), sorted
    for (int k = 0; k < kNumCandidates; ++k) {
      pts_f.emplace_back(std::log(kBlurCandidates[k]), total(grid[k]));
    }
    for (int it = 0; it < kBlurRefinements; ++it) {
      size_t m = 0;
      for (size_t k = 1; k < pts_f.size(); ++k)
        if (pts_f[k].second < pts_f[m].second) m = k;
      if (m == 0 || m + 1 == pts_f.size()) break;  // at the end of the grid
      const auto [xa, fa] = pts_f[m - 1];
      const auto [xb, fb] = pts_f[m];
      const auto [xc, fc] = pts_f[m + 1];
      const double num = (xb - xa) * (xb - xa) * (fb - fc) - (xb - xc) * (xb - xc) * (fb - fa);
      const double den = (xb - xa) * (fb - fc) - (xb - xc) * (fb - fa);
      // The vertex (the middle of the wider side if the three are collinear);
      // done when it is the best point, else kept a tenth of a side inside.
      const double left = xb - xa, right = xc - xb;
      double x =
          den != 0.0 ? xb - 0.5 * num / den : (right > left ? xb + 0.5 * right : xb - 0.5 * left);
      if (std::abs(x - xb) < kBlurRelTol) break;
      x = std::clamp(x, xa + 0.1 * left, xc - 0.1 * right);
      const double f = total(fits(std::exp(x)));
      pts_f.insert(std::upper_bound(pts_f.begin(), pts_f.end(), std::pair{x, f},
                                    [](const auto& u, const auto& v) { return u.first < v.first; }),
                   {x, f});
    }
    double best_log = pts_f[0].first, best_sse = pts_f[0].second;
    for (const auto& [x, f] : pts_f) {
      if (f < best_sse) {
        best_sse = f;
        best_log = x;
      }
    }
    return std::exp(best_log);
  };
  s.model_margin_px = kMinModelMarginPx;
  double blur = estimate();
  for (int round = 1; round < kMaxMarginRounds; ++round) {
    const double margin = ModelMargin(blur);
    if (std::abs(margin - s.model_margin_px) <= kMarginRelTol * s.model_margin_px) break;
    s.model_margin_px = margin;
    blur = estimate();
  }
  timings->edges_ms += MsSince(t0);
  return blur;
}

}  // namespace

// The fraction of in-frame normals whose strongest edge within the window
// (kDominanceWindowPx outwards, kDominanceInnerTols tolerances inwards) lies
// within kDominanceTolPx of the outline: a true
// outline wins nearly everywhere it has contrast, a circle through texture
// only where a peak falls near it by chance. Where the photo's blur at the
// outline (`blur_px`, photo px; 0 if not known yet) is wider than the
// tolerance on the level, the strongest edge of the blurred rim scatters
// about one blur sigma around it: the tolerance is the blur then, and the
// window grows with it (the same chance for texture).
double EdgeDominance(const Pyramid& pyr, const Ellipse& photo_ellipse, DetectTimings* timings,
                     double blur_px) {
  const auto t0 = std::chrono::steady_clock::now();
  int li = 0;
  const LumaPlane& plane =
      LevelForRadius(pyr, photo_ellipse.EquivalentRadius(), kDominanceLevelRadius, &li);
  const double tol_px = std::max(kDominanceTolPx, blur_px / plane.factor);
  const Ellipse e = ToLevel(photo_ellipse, &plane);
  const int n = std::clamp(static_cast<int>(std::lround(EllipsePerimeter(e))), 64, 1000);
  std::vector<Eigen::Vector2d> pts, nrm;
  OutlineSamples(e, n, &pts, &nrm);
  ProfileSearch s;
  s.search_px = kDominanceWindowPx * tol_px / kDominanceTolPx;
  s.sigma_px = 1.0;
  s.step_px = 0.5;
  s.min_strength = kEdgeSnr * DerivativeNoiseSigma(pyr.noise[li], 1.0);
  // The window reaches kDominanceInnerTols tolerances inwards and its full
  // width outwards: searched as a symmetric window about points moved out
  // by half the difference.
  const double outer = s.search_px, inner = kDominanceInnerTols * tol_px;
  const double shift = 0.5 * (outer - inner);
  s.search_px = 0.5 * (outer + inner);
  for (size_t i = 0; i < pts.size(); ++i) pts[i] += shift * nrm[i];
  const std::vector<EdgeHit> hits = FindEdgesAlongNormals(plane, pts, nrm, s);
  int in = 0, near = 0;
  for (const EdgeHit& h : hits) {
    in += h.in_frame;
    near += h.found && std::abs(h.offset_px + shift) <= tol_px;
  }
  timings->edges_ms += MsSince(t0);
  return in > 0 ? static_cast<double>(near) / in : 0.0;
}

// Reflected detail inside the outline: the spread (95th minus 5th
// percentile) of the encoded luminance over the inner 85 % of the ball, less
// what the noise spreads (4 sigma), on the coarsest level where the ball has
// at least 48 px of radius. A mirror shows its surroundings (sky and ground,
// a room, the photographer): tenths. A grey ball lit evenly: the noise.
double ReflectedDetail(const Pyramid& pyr, const Ellipse& e) {
  int li = 0;
  const LumaPlane& p = LevelForRadius(pyr, e.EquivalentRadius(), 48.0, &li);
  const Ellipse el = ToLevel(e, &p);
  Ellipse inner = el;
  inner.semi_major_px *= 0.85;
  inner.semi_minor_px *= 0.85;
  const int x0 = std::max(0, static_cast<int>(el.center_px.x() - el.semi_major_px));
  const int x1 = std::min(p.w - 1, static_cast<int>(el.center_px.x() + el.semi_major_px) + 1);
  const int y0 = std::max(0, static_cast<int>(el.center_px.y() - el.semi_major_px));
  const int y1 = std::min(p.h - 1, static_cast<int>(el.center_px.y() + el.semi_major_px) + 1);
  const int step = std::max(1, (x1 - x0) / 128);
  std::vector<float> v;
  for (int y = y0; y <= y1; y += step) {
    for (int x = x0; x <= x1; x += step) {
      if (EllipseAlgebraicDistance(inner, Eigen::Vector2d(x, y)) <= 0.0) v.push_back(p.At(x, y));
    }
  }
  if (v.size() < 16) return 0.0;
  std::sort(v.begin(), v.end());
  const double spread = v[v.size() * 95 / 100] - v[v.size() * 5 / 100];
  return std::max(0.0, spread - 4.0 * pyr.noise[li]);
}

std::optional<CoarseBall> CoarseStage(const Pyramid& pyr, const Candidate& cand,
                                      const DetectOptions& opt, DetectTimings* timings) {
  auto t0 = std::chrono::steady_clock::now();
  int li = 0;
  const LumaPlane& plane = LevelForRadius(
      pyr, cand.radius_px, cand.hinted ? kHintLevelRadius : kConsensusLevelRadius, &li);
  ConsensusSearch cs;
  const double level_r = cand.radius_px / plane.factor;
  cs.num_rays = std::clamp(static_cast<int>(std::lround(2.0 * M_PI * level_r)), 90, 360);
  cs.min_strength = kEdgeSnr * DerivativeNoiseSigma(pyr.noise[li], 1.0);
  // The hint's own candidate: the outline nearest to it (within
  // kHintRadiusRange), however strong a concentric ring nearby.
  if (cand.hinted) {
    cs.inner = 1.0 - kHintRadiusRange;
    cs.outer = 1.0 + kHintRadiusRange;
    cs.max_center_offset = kHintRadiusRange;
    cs.peaks_per_ray = kHintPeaksPerRay;
    cs.hint_sigma = kHintSigma;
  } else if (cand.enclosing) {
    cs.inner = kEnclosingInner;
    cs.outer = kEnclosingOuter;
    cs.max_center_offset = kEnclosingCenterOffset;
  }
  const ConsensusCircle cc =
      cand.hinted ? FindHintedCircle(plane, plane.FromPhoto(cand.center_px), level_r, cs)
                  : FindConsensusCircle(plane, plane.FromPhoto(cand.center_px), level_r, cs);
  timings->edges_ms += MsSince(t0);
  if (!cc.ok) return std::nullopt;
  CoarseBall out;
  out.cand = cand;
  out.cand.center_px = plane.ToPhoto(cc.center_px);
  out.cand.radius_px = cc.radius_px * plane.factor;
  out.cand.level = li;
  Ellipse e = CircleEllipse(out.cand.center_px, out.cand.radius_px);
  // A few passes on the level let an outline far from its circle (a
  // strongly elliptical one) grow into shape.
  PassResult pass;
  for (int i = 0; i < kCandidateLevelPasses; ++i) {
    const double prior = i == 0 ? 2.0 : cand.hinted ? kHintLevelPriorPx : 0.0;
    pass = RefinePass(plane, &plane, e, 64, 720, kLevelSearchPx, prior, 1.0, pyr.noise[li], opt,
                      timings);
    if (!pass.ok || !Plausible(pass.ellipse, out.cand)) return std::nullopt;
    e = pass.ellipse;
  }
  out.ellipse = e;
  out.in_frame =
      pass.num_normals > 0 ? static_cast<double>(pass.num_in_frame) / pass.num_normals : 0.0;
  out.dominance = EdgeDominance(pyr, e, timings);
  out.score = out.dominance * std::min(1.0, out.in_frame / 0.25);
  return out;
}

// The level passes from an outline (level px) of plane li: a coarse ball,
// or nullopt if the passes fail.
std::optional<CoarseBall> PassesOnLevel(const Pyramid& pyr, int li, const Candidate& cand,
                                        const Ellipse& level_ellipse, const DetectOptions& opt,
                                        DetectTimings* timings) {
  const LumaPlane& plane = pyr.levels[li];
  CoarseBall out;
  out.cand = cand;
  Ellipse e = ToPhoto(level_ellipse, &plane);
  out.cand.center_px = e.center_px;
  out.cand.radius_px = e.EquivalentRadius();
  out.cand.level = li;
  PassResult pass;
  for (int i = 0; i < kCandidateLevelPasses; ++i) {
    const double prior = i == 0 ? 2.0 : cand.hinted ? kHintLevelPriorPx : 0.0;
    pass = RefinePass(plane, &plane, e, 64, 720, kLevelSearchPx, prior, 1.0, pyr.noise[li], opt,
                      timings);
    if (!pass.ok || !Plausible(pass.ellipse, out.cand)) return std::nullopt;
    e = pass.ellipse;
  }
  out.ellipse = e;
  out.in_frame =
      pass.num_normals > 0 ? static_cast<double>(pass.num_in_frame) / pass.num_normals : 0.0;
  out.dominance = EdgeDominance(pyr, e, timings);
  out.score = out.dominance * std::min(1.0, out.in_frame / 0.25);
  return out;
}

std::vector<CoarseBall> CoarseHypotheses(const Pyramid& pyr, const Candidate& cand,
                                         const DetectOptions& opt, bool enclosing,
                                         DetectTimings* timings) {
  auto t0 = std::chrono::steady_clock::now();
  int li = 0;
  const LumaPlane& plane = LevelForRadius(pyr, cand.radius_px, kConsensusLevelRadius, &li);
  const double level_r = cand.radius_px / plane.factor;
  OutlineSearch os;
  os.num_rays = std::clamp(static_cast<int>(std::lround(2.0 * M_PI * level_r)), 90, 360);
  if (enclosing) {
    os.inner = kEnclosingInner;
    os.outer = kHypothesisEnclosingOuter;
    os.max_center_offset = kEnclosingCenterOffset;
  }
  const double noise = pyr.noise[li];
  // Enclosing outlines are sought where the texture changes (the outer edge
  // of a wall's reflection inside the rim is no brightness edge).
  std::vector<EdgeChannel> channels = {{&pyr.texture[li], kTextureEdgeStrength}};
  if (!enclosing) {
    channels.insert(channels.begin(), {&plane, kEdgeSnr * DerivativeNoiseSigma(noise, 1.0)});
  }
  channels.push_back({&plane, kAnisotropyEdgeStrength, &pyr.structure[li],
                      kAnisotropyFloor + 4.0 * noise * noise});
  const std::vector<OutlineHypothesis> found =
      FindOutlines(channels, plane.FromPhoto(cand.center_px), level_r, os);
  timings->edges_ms += MsSince(t0);
  std::vector<CoarseBall> out;
  for (const OutlineHypothesis& h : found) {
    std::optional<CoarseBall> b = PassesOnLevel(pyr, li, cand, h.ellipse, opt, timings);
    if (b) out.push_back(std::move(*b));
  }
  return out;
}

namespace {

// RMS residual (px) of a pass's inliers, 0 if none.
double InlierRms(const PassResult& pass) {
  double sum2 = 0.0;
  size_t n = 0;
  for (size_t i = 0; i < pass.residuals_px.size(); ++i) {
    const double r = pass.residuals_px[i];
    if (pass.bound[i] || std::abs(r) > pass.fit.threshold_px) continue;
    sum2 += r * r;
    ++n;
  }
  return n > 0 ? std::sqrt(sum2 / n) : 0.0;
}

// The confidence's factors: for the RMS edge residual, against a reference
// that grows with the radius, and for the fraction of the outline inside the
// frame.
double ResidualFactor(double rms_px, double radius_px) {
  const double ref = kRmsRefBasePx + kRmsRefPerRadius * radius_px;
  return 1.0 / (1.0 + (rms_px / ref) * (rms_px / ref));
}
double FrameFactor(double in_frame_fraction) { return std::min(1.0, in_frame_fraction / 0.25); }

}  // namespace

std::optional<DetectedBall> RefineCandidate(const PhotoLuma& photo_luma, const Pyramid& pyr,
                                            const CoarseBall& coarse, const DetectOptions& opt,
                                            DetectTimings* timings, int* blur_estimates) {
  const Candidate& cand = coarse.cand;
  Ellipse e = coarse.ellipse;
  PassResult pass;
  // One pass on each finer level.
  for (int li = cand.level - 1; li >= 0; --li) {
    const LumaPlane& level = pyr.levels[li];
    pass = RefinePass(level, &level, e, 64, 1000, kLevelSearchPx,
                      cand.hinted ? kHintLevelPriorPx : 0.0, 1.0, pyr.noise[li], opt, timings);
    if (!pass.ok || !Plausible(pass.ellipse, cand)) return std::nullopt;
    if (cand.bounded_moves &&
        OutlineMove(e, pass.ellipse) > kMaxPassMoveWindows * kLevelSearchPx * level.factor) {
      break;
    }
    e = pass.ellipse;
  }
  // Confidence never exceeds the edge dominance: a candidate that cannot
  // reach min_confidence is dropped before the costly passes on the photo.
  const double min_confidence = (cand.hinted ? kHintConfidenceFactor : 1.0) * opt.min_confidence;
  const double level_dominance = EdgeDominance(pyr, e, timings);
  if (level_dominance < min_confidence) return std::nullopt;
  // Stage 3, on the photo's own pixels, in linear luminance; the last pass
  // locates the edges with the rim model and the blur that fits best.
  const double sigma = opt.edge_sigma_px;
  const Ellipse level_ellipse = e;
  const double fine_factor = pyr.levels.front().factor;
  double psf = opt.edge_psf_sigma_px;
  for (int i = 0; i < opt.refine_iterations; ++i) {
    const bool last = i + 1 == opt.refine_iterations;
    if (last && psf <= 0.0) {
      // The confidence so far, with edges not yet located by the rim model
      // (the edge dominance of the outline the photo's passes have found so
      // far): a candidate far below min_confidence (texture) is dropped
      // before the costly blur estimate. The rim model lowers the RMS
      // residual; over the 72 candidates of the 48 renders that reached it,
      // the final confidence was at most 1.39 times this, and the balls
      // that held had at least 0.28.
      if (i > 0) {
        const double provisional =
            EdgeDominance(pyr, e, timings) * ResidualFactor(InlierRms(pass), e.EquivalentRadius()) *
            FrameFactor(static_cast<double>(pass.num_in_frame) / pass.num_normals);
        if (provisional < kProvisionalConfidenceFactor * min_confidence) return std::nullopt;
      }
      psf = EstimateRimBlur(photo_luma, level_ellipse, pyr, WorkerThreads(opt), timings);
      ++*blur_estimates;
    }
    const double search =
        i == 0 ? std::max(2.5, 1.0 * fine_factor + 1.0) : std::max(2.0, 2.0 * sigma);
    // The prior keeps a pass where the rim has little contrast (it reflects
    // what lies just behind the ball) from following texture inside.
    pass = RefinePass(photo_luma, nullptr, e, 360, opt.max_normals, search,
                      kPhotoPriorPerFactor * fine_factor, sigma, pyr.photo_noise, opt, timings,
                      last ? psf : 0.0, &photo_luma.photo(), pyr.clip_value);
    if (!pass.ok || !Plausible(pass.ellipse, cand)) return std::nullopt;
    if (cand.bounded_moves && OutlineMove(e, pass.ellipse) > kMaxPassMoveWindows * search) {
      // Kept from the pass before; the last pass's edges and fit are then
      // those of a refit on the kept outline with the rim model.
      if (!last) continue;
      pass = RefinePass(photo_luma, nullptr, e, 360, opt.max_normals, 0.5 * search,
                        kPhotoPriorPerFactor * fine_factor, sigma, pyr.photo_noise, opt, timings,
                        psf, &photo_luma.photo(), pyr.clip_value);
      if (!pass.ok) return std::nullopt;
    }
    e = pass.ellipse;
  }
  DetectedBall ball;
  ball.ellipse = e;
  ball.equivalent_radius_px = e.EquivalentRadius();
  ball.model = pass.circle ? "circle" : "ellipse";
  ball.edge_blur_px = psf;
  // The RMS on the measured inliers; bounds on the outline count as seen
  // (and in the jackknifes: they hold the outline where they are).
  double sum2 = 0.0;
  std::vector<Eigen::Vector2d> measured;
  for (size_t i = 0; i < pass.points_px.size(); ++i) {
    if (std::abs(pass.residuals_px[i]) <= pass.fit.threshold_px) {
      ball.edge_points_px.push_back(pass.points_px[i]);
      if (!pass.bound[i]) {
        measured.push_back(pass.points_px[i]);
        sum2 += pass.residuals_px[i] * pass.residuals_px[i];
      }
    } else {
      ball.rejected_points_px.push_back(pass.points_px[i]);
    }
  }
  const size_t inliers = ball.edge_points_px.size();
  ball.rms_px = measured.empty() ? 0.0 : std::sqrt(sum2 / measured.size());
  ball.residual_scale_px = pass.fit.scale_px;
  // The largest of the fit's own uncertainty and the delete-one-arc
  // jackknifes', which see edge errors that persist along arcs of the rim.
  double center_var = 0.5 * (pass.fit.covariance(0, 0) + pass.fit.covariance(1, 1));
  double radius_var = pass.fit.covariance(2, 2);
  for (int arcs : kJackknifeArcs) {
    const ArcJackknife jack = ArcJackknifeCovariance(ball.edge_points_px, e, pass.circle, arcs);
    if (!jack.ok) continue;
    center_var = std::max(center_var, 0.5 * (jack.covariance(0, 0) + jack.covariance(1, 1)));
    radius_var = std::max(radius_var, jack.covariance(2, 2));
  }
  ball.center_sigma_px = std::sqrt(std::max(0.0, center_var));
  ball.radius_sigma_px = std::sqrt(std::max(0.0, radius_var));
  ball.num_normals = pass.num_normals;
  ball.visible_fraction = static_cast<double>(inliers) / pass.num_normals;
  ball.in_frame_fraction = static_cast<double>(pass.num_in_frame) / pass.num_normals;
  ball.edge_dominance = EdgeDominance(pyr, e, timings, psf);
  ball.confidence =
      std::clamp(ball.edge_dominance * ResidualFactor(ball.rms_px, ball.equivalent_radius_px) *
                     FrameFactor(ball.in_frame_fraction),
                 0.0, 1.0);
  return ball;
}

}  // namespace mb::detect_internal
