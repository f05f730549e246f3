#include "capture/detect.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "capture/detect_candidates.h"
#include "capture/detect_edges.h"
#include "capture/detect_ellipse_fit.h"
#include "core/check.h"
#include "core/error.h"

namespace mb {

using detect_internal::EdgeHit;
using detect_internal::EllipseFitOptions;
using detect_internal::EllipseFitResult;
using detect_internal::LumaPlane;
using detect_internal::LumaSampler;
using detect_internal::PhotoLuma;
using detect_internal::ProfileSearch;

namespace {

// The fine level's long side (px): one pass over the photo averages it into
// F x F blocks, F = ceil(long side / this), and it is the finest level
// searched for candidates (a ball of 4 F photo px is 4 px there: 24 px on a
// 24 MP photo). Every photo of a scene, whatever its resolution, is searched
// on about the same levels.
constexpr int kFineMaxSide = 1024;
// The pyramid stops halving when the short side would drop below this (px).
constexpr int kMinLevelShortSide = 24;
// Circle voting on a level looks for radii of at least this many level px
// (below, the gradient directions of a thinned edge are too coarse), 4 on
// the fine level, where nothing finer can take over.
constexpr double kMinLevelRadius = 5.0;
constexpr double kMinFineLevelRadius = 4.0;
// A level finer than the coarsest searches radii up to this (level px):
// larger ones have at least kMinLevelRadius on the next coarser level.
constexpr double kFinerLevelMaxRadius = 10.5;
// Edge pixels of the circle voting: gradient of the encoded luminance at
// least this (per px: a step of 2 % spread over two pixels) and this many
// times the noise of the gradient.
constexpr double kMinEdgeGradient = 0.01;
constexpr double kEdgeGradientSnr = 4.0;
// The least noise assumed of a pyramid level (encoded values, white = 1):
// the rounding noise q / sqrt(12) of a half float at white, q = 2^-11 (half
// is what most renderers write). The levels' edge thresholds are multiples
// of their noise; on a noise-free photo (a float render: 4e-8, a clean 8-bit
// render: 0) they fell to nothing and every ripple of a smooth background
// (beside a rim, the tail of the derivative filter: 1e-4 of the rim's
// strength) counted as an edge. The consensus then took such a ring 9 px
// outside the ball for its outline. Measured: a floor of 1e-5 still misses
// the ball, 5e-5 finds it; one 8-bit code's rounding (1.1e-3) also finds it
// but moves outlines on renders with the environment behind the ball. The
// passes on the photo's own pixels keep the estimate: their edges are also
// judged against the others' strength (kRelativeStrength,
// kOutermostEdgeFraction).
constexpr double kMinLevelNoise = 1.0 / (2048.0 * 3.4641016151377544);  // 2^-11 / sqrt(12)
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
// Candidates refined per requested ball (the rest are texture that the
// circle voting ranked lower).
constexpr int kCandidatesPerBall = 3;
constexpr int kMinCandidates = 8;
// The kCandidatesPerLevel most significant candidates of each level (by
// score * sqrt(radius)) are ranked before all others (scores are in [0, 1],
// the bonus lifts them above).
constexpr int kCandidatesPerLevel = 3;
constexpr double kLevelQuotaBonus = 1.0;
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
// The outline found at the hint is reported if its confidence is at least
// this fraction of min_confidence: the hint is evidence of its own, and a
// dome's rim beside the stronger edges of its flange has little dominance.
constexpr double kHintConfidenceFactor = 0.5;
// ... and if its radius is at most this fraction as far from the hinted one
// as the nearest other ball's found there (the others near a hint are
// concentric with it: a ball's reflected rings, a dome's flange).
constexpr double kHintPreference = 1.0 / 3.0;
// When outlines of one ball are merged, one that encloses the others wins if
// its score (confidence) is at least this fraction of the best of them: a
// ball may contain the outlines of round reflections.
constexpr double kEnclosingWinsAt = 0.5;
// ... and so does one with no more than this fraction of its radius whose
// centre lies inside it (AccountsFor).
constexpr double kStraddlingRadiusFraction = 0.5;
// A ball's outline may have less support than a ring reflected inside it (a
// ring lamp around the photographer, a dome mirror's ceiling lamps) and so
// not be a candidate of its own. Outside each of the best outlines the
// consensus looks for one that encloses it, between these multiples of its
// radius. One with more support than the inner outline competes in its own
// right; one with less is refined after the inner outline (as far as it can
// still win the merge if that holds), and the merge then judges the two
// (kEnclosingWinsAt).
constexpr double kEnclosingInner = 1.04;
constexpr double kEnclosingOuter = 1.5;
// ... with its centre within this many radii of the inner one's, and at
// least this fraction of it inside the frame: an outline that the frame
// cuts more does not overturn one with more support.
constexpr double kEnclosingCenterOffset = 0.15;
constexpr double kEnclosingMinInFrame = 0.75;
// Outlines this close (fraction of the radius, centre and radius) are one
// for the enclosing search.
constexpr double kSameOutline = 0.03;
// Candidates refined on the photo's pixels beyond the balls requested (the
// ranking before that stage is on coarse measures).
constexpr int kExtraRefined = 2;
// Candidates whose coarse score (an upper bound of the confidence, up to the
// change of the edge dominance in the last passes) is below this fraction of
// min_confidence are dropped before the finer passes.
constexpr double kCoarseScoreMargin = 0.8;
// Passes on the photo's pixels prefer edges near the prediction: a Gaussian
// weight of this many fine-level pixels (the coarser fit is good to half of
// one).
constexpr double kPhotoPriorPerFactor = 1.0;
// Edge points with a clipped pixel within ClipReachPx along their normal are
// bounds, not measurements: the edge of the clipping, at the rim or inside
// it. The derivative that locates an edge sees kClipReachSigmas of its
// Gaussian each side, and the point itself is good to a pixel. Dropped
// instead (until 2026-12-21), the fit rested on the rest: a ball in front
// of a clipped window, 6 % of it measured, was fitted 6.8 px inside.
constexpr double kClipReachSigmas = 3.0;
// A photo is clipped at its largest channel value if at least this fraction
// of a sparse sample of its pixels reach it (8- and 16-bit photos decoded).
constexpr double kMinClippedFraction = 1e-3;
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
// Chrome score: the reflected detail (ReflectedDetail, encoded units) that
// maps to 0.5; detail d gives d / (d + kChromeHalfDetail).
constexpr double kChromeHalfDetail = 0.05;
constexpr double kChromeThreshold = 0.5;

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

// DetectOptions::threads, 0 meaning 2 (this project's target machine).
int WorkerThreads(const DetectOptions& opt) { return opt.threads > 0 ? opt.threads : 2; }

double MsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

Ellipse Circle(const Eigen::Vector2d& c, double r) {
  Ellipse e;
  e.center_px = c;
  e.semi_major_px = e.semi_minor_px = r;
  return e;
}

// The ellipse in a level's coordinates (photo = F level + (F-1)/2), and back.
Ellipse ToLevel(const Ellipse& e, const LumaPlane* plane) {
  if (plane == nullptr) return e;
  Ellipse out = e;
  out.center_px = plane->FromPhoto(e.center_px);
  out.semi_major_px /= plane->factor;
  out.semi_minor_px /= plane->factor;
  return out;
}
Ellipse ToPhoto(const Ellipse& e, const LumaPlane* plane) {
  if (plane == nullptr) return e;
  Ellipse out = e;
  out.center_px = plane->ToPhoto(e.center_px);
  out.semi_major_px *= plane->factor;
  out.semi_minor_px *= plane->factor;
  return out;
}

double MedianOf(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + mid, v.end());
  return v[mid];
}

// The luminance pyramid, sRGB-encoded (linear photos scaled so that `white`
// is 1): perceptual values make the voting and the level passes equally
// sensitive in shadows and highlights. Only the passes on the photo's own
// pixels use linear luminance.
struct Pyramid {
  std::vector<LumaPlane> levels;  // finest (block factor F) first, coarsest last
  std::vector<double> noise;      // per level, of its encoded values
  double white = 1.0;             // linear luminance encoded as 1
  double photo_noise = 0.0;       // of the photo's linear luminance
  float clip_value = 0.0f;        // channel value of clipped pixels (0: none, HDR)
};

// sRGB encoding of v / white in [0, 1] through a table (linear
// interpolation: error below 1e-4, far below the 8-bit step).
class SrgbEncoder {
 public:
  static constexpr int kSize = 8192;
  explicit SrgbEncoder(double white) : scale_(kSize / white), table_(kSize + 2) {
    for (int i = 0; i <= kSize + 1; ++i) {
      table_[i] = LinearToSrgb(std::min(1.0f, static_cast<float>(i) / kSize));
    }
  }
  float operator()(float v) const {
    const float pos = std::clamp(static_cast<float>(v * scale_), 0.0f, static_cast<float>(kSize));
    const int i = static_cast<int>(pos);
    return table_[i] + (pos - i) * (table_[i + 1] - table_[i]);
  }

 private:
  double scale_;
  std::vector<float> table_;
};

Pyramid BuildPyramid(const Image& photo, const DetectOptions& opt, int threads) {
  Pyramid pyr;
  const int long_side = std::max(photo.width, photo.height);
  const int factor = std::max(1, (long_side + kFineMaxSide - 1) / kFineMaxSide);
  pyr.levels.push_back(detect_internal::BlockAverageLuma(photo, factor, threads));
  while (std::max(pyr.levels.back().w, pyr.levels.back().h) > opt.coarse_size_px &&
         std::min(pyr.levels.back().w, pyr.levels.back().h) >= 2 * kMinLevelShortSide) {
    pyr.levels.push_back(detect_internal::HalveLuma(pyr.levels.back()));
  }
  if (photo.encoding == Encoding::kLinear) {
    // White: the 99.5th percentile of the coarsest level, 1 for photos in
    // display range, so that HDR highlights do not crush the rest.
    std::vector<float> v = pyr.levels.back().values;
    const size_t k = std::min(v.size() - 1, static_cast<size_t>(0.995 * v.size()));
    std::nth_element(v.begin(), v.begin() + k, v.end());
    pyr.white = std::max(static_cast<double>(v[k]), 1e-12);
    if (pyr.white < 1.0 && v[k] > 0.05f) pyr.white = 1.0;
    const SrgbEncoder encode(pyr.white);
    for (LumaPlane& p : pyr.levels) {
      for (float& x : p.values) x = encode(x);
    }
  }
  for (const LumaPlane& p : pyr.levels) {
    pyr.noise.push_back(std::max(kMinLevelNoise, detect_internal::EstimateNoiseSigma(p)));
  }
  return pyr;
}

// The value at which the photo's channels clip: the largest value found on a
// sparse grid if enough pixels sit at it, else 0 (a linear HDR photo).
float ClipValue(const Image& photo) {
  const int step = std::max(
      1, static_cast<int>(std::sqrt(static_cast<double>(photo.width) * photo.height / 250000.0)));
  float max_v = 0.0f;
  size_t at_max = 0, total = 0;
  const int ch = std::min(photo.channels, 3);
  for (int y = 0; y < photo.height; y += step) {
    for (int x = 0; x < photo.width; x += step) {
      const float* px = photo.pixels.data() + photo.index(x, y);
      for (int c = 0; c < ch; ++c) {
        ++total;
        if (px[c] > max_v) {
          max_v = px[c];
          at_max = 1;
        } else if (px[c] == max_v) {
          ++at_max;
        }
      }
    }
  }
  if (max_v <= 0.0f || static_cast<double>(at_max) < kMinClippedFraction * total) return 0.0f;
  return max_v;
}

struct Candidate {
  Eigen::Vector2d center_px = Eigen::Vector2d::Zero();
  double radius_px = 0.0;
  double score = 0.0;
  int level = 0;           // pyramid level it was found on (where refinement starts)
  bool quota = false;      // one of its level's best few
  bool hinted = false;     // the user's hint (DetectOptions::hint)
  bool enclosing = false;  // an outline enclosing this circle is sought
};

bool InsideRegion(const DetectOptions& opt, const Eigen::Vector2d& c) {
  if (!opt.region) return true;
  const PixelRegion& r = *opt.region;
  return c.x() >= r.x - 0.5 && c.y() >= r.y - 0.5 && c.x() < r.x + r.width - 0.5 &&
         c.y() < r.y + r.height - 0.5;
}

bool AgreesWithHint(const DetectOptions& opt, const Eigen::Vector2d& c, double r) {
  if (!opt.hint) return true;
  const CircleHint& h = *opt.hint;
  return (c - h.center_px).norm() <= 0.5 * h.radius_px && r <= 1.5 * h.radius_px &&
         r >= h.radius_px / 1.5;
}

std::vector<Candidate> FindCandidates(const Pyramid& pyr, const DetectOptions& opt,
                                      int photo_long_side, int threads) {
  std::vector<Candidate> all;
  const int num_levels = static_cast<int>(pyr.levels.size());
  double max_r = opt.max_radius_px > 0.0 ? opt.max_radius_px : photo_long_side;
  double min_r = opt.min_radius_px;
  if (opt.hint) {
    max_r = std::min(max_r, 1.5 * opt.hint->radius_px);
    min_r = std::max(min_r, opt.hint->radius_px / 1.5);
  }
  // Coarsest level first; a finer level only for radii the coarser missed.
  std::vector<int> search_levels;
  std::vector<detect_internal::CandidateSearch> searches;
  for (int li = num_levels - 1; li >= 0; --li) {
    const LumaPlane& plane = pyr.levels[li];
    const double f = plane.factor;
    const double level_min = li == 0 ? kMinFineLevelRadius : kMinLevelRadius;
    detect_internal::CandidateSearch cs;
    cs.min_radius_px = std::max(level_min, min_r / f);
    cs.max_radius_px = std::min(max_r / f, static_cast<double>(std::max(plane.w, plane.h)));
    if (li != num_levels - 1) cs.max_radius_px = std::min(cs.max_radius_px, kFinerLevelMaxRadius);
    if (cs.min_radius_px < cs.max_radius_px) {
      // The voting's smoothed central differences have about 0.3 of the
      // pixel noise; an edge pixel stands well above that.
      cs.min_gradient = std::max(kMinEdgeGradient, kEdgeGradientSnr * 0.3 * pyr.noise[li]);
      cs.max_edge_pixels = std::max(20000, plane.w * plane.h / 8);
      search_levels.push_back(li);
      searches.push_back(cs);
    }
    if (min_r / f >= level_min) break;  // the levels so far cover the smallest radius
  }
  // The levels are independent; the finest (the largest) on one thread, the
  // others on the rest.
  std::vector<std::vector<detect_internal::CircleCandidate>> found(search_levels.size());
  auto search = [&](size_t b, size_t e) {
    for (size_t k = b; k < e; ++k) {
      const LumaPlane& plane = pyr.levels[search_levels[k]];
      found[k] = detect_internal::FindCircleCandidates(plane.values, plane.w, plane.h, searches[k]);
    }
  };
  // Two tasks: the finest level (the largest) and all the others.
  const size_t n_levels = search_levels.size();
  if (threads > 1 && n_levels > 1) {
    detect_internal::ParallelFor(2, 2, [&](size_t b, size_t e) {
      for (size_t task = b; task < e; ++task) {
        if (task == 0)
          search(n_levels - 1, n_levels);
        else
          search(0, n_levels - 1);
      }
    });
  } else {
    search(0, n_levels);
  }
  for (size_t k = 0; k < search_levels.size(); ++k) {
    const int li = search_levels[k];
    const LumaPlane& plane = pyr.levels[li];
    // Each level's most significant few are refined whatever the other
    // levels found. The score is a fraction of the circumference; texture
    // that lines up by chance along a short arc is common, along a long one
    // rare (a fraction over n edge pixels spreads as 1 / sqrt(n)), so the
    // quota goes by score * sqrt(radius).
    std::vector<size_t> order(found[k].size());
    std::iota(order.begin(), order.end(), size_t{0});
    auto significance = [&](size_t i) {
      return found[k][i].score * std::sqrt(found[k][i].radius_px);
    };
    std::stable_sort(order.begin(), order.end(),
                     [&](size_t a, size_t b) { return significance(a) > significance(b); });
    int taken = 0;
    for (size_t i : order) {
      const detect_internal::CircleCandidate& c = found[k][i];
      Candidate cand;
      cand.center_px = plane.ToPhoto(c.center_px);
      cand.radius_px = c.radius_px * plane.factor;
      cand.level = li;
      cand.score = c.score;
      if (!InsideRegion(opt, cand.center_px)) continue;
      if (!AgreesWithHint(opt, cand.center_px, cand.radius_px)) continue;
      if (taken++ < kCandidatesPerLevel) {
        cand.score += kLevelQuotaBonus;
        cand.quota = true;
      }
      all.push_back(cand);
    }
  }
  if (opt.hint) {
    Candidate h;
    h.center_px = opt.hint->center_px;
    h.radius_px = opt.hint->radius_px;
    h.score = 3.0;  // refined first
    // The coarsest level on which the hinted ball is still >= 16 px.
    for (int li = 0; li < num_levels; ++li) {
      if (h.radius_px / pyr.levels[li].factor >= 16.0) h.level = li;
    }
    all.push_back(h);
    // And as a hint proper (the outline nearest to it), kept apart from the
    // others below.
    h.hinted = true;
    all.push_back(h);
  }
  std::stable_sort(all.begin(), all.end(),
                   [](const Candidate& a, const Candidate& b) { return a.score > b.score; });
  // Near-identical candidates from neighbouring levels: keep the better.
  std::vector<Candidate> kept;
  const size_t limit =
      static_cast<size_t>(std::max(kMinCandidates, kCandidatesPerBall * opt.max_balls));
  for (const Candidate& c : all) {
    if (c.hinted) {
      kept.push_back(c);
      continue;
    }
    bool dup = false;
    for (const Candidate& k : kept) {
      if (k.hinted) continue;
      const double rmin = std::min(c.radius_px, k.radius_px);
      if ((c.center_px - k.center_px).norm() < 0.25 * rmin &&
          std::abs(c.radius_px - k.radius_px) < 0.15 * rmin) {
        dup = true;
        break;
      }
    }
    // The levels' quotas are always kept: the voting scores of levels do not compare.
    if (kept.size() >= limit && !c.quota) break;
    if (!dup) kept.push_back(c);
  }
  return kept;
}

// Outline points and outward normals spaced evenly in arc length.
void OutlineSamples(const Ellipse& e, int n, std::vector<Eigen::Vector2d>* pts,
                    std::vector<Eigen::Vector2d>* nrm) {
  const std::vector<double> ts = detect_internal::EllipseEvenArcParameters(e, n);
  pts->resize(n);
  nrm->resize(n);
  for (int i = 0; i < n; ++i) {
    detect_internal::EllipsePointAndNormal(e, ts[i], &(*pts)[i], &(*nrm)[i]);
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
  const detect_internal::HeldOutArcErrors e = detect_internal::PredictHeldOutArcs(
      inliers, ellipse_fit.ellipse, circle_fit.ellipse, kHeldOutArcs);
  return e.ellipse_sse_px2 <= e.circle_sse_px2;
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
  const int n = std::clamp(static_cast<int>(std::lround(detect_internal::EllipsePerimeter(e))),
                           min_normals, max_normals);
  out.num_normals = n;
  std::vector<Eigen::Vector2d> pts, nrm;
  OutlineSamples(e, n, &pts, &nrm);
  ProfileSearch s;
  s.search_px = search_px;
  s.sigma_px = sigma_px;
  s.step_px = std::clamp(0.5 * sigma_px, 0.25, 1.0);
  s.prior_sigma_px = prior_px;
  s.min_strength = kEdgeSnr * detect_internal::DerivativeNoiseSigma(noise, sigma_px);
  s.model_psf_sigma_px = psf_sigma;
  s.model_margin_px = ModelMargin(psf_sigma);
  s.outermost_fraction = kOutermostEdgeFraction;
  // Threads pay off for the long profiles on the photo's pixels only.
  s.threads = plane == nullptr ? WorkerThreads(opt) : 1;
  const std::vector<EdgeHit> hits = detect_internal::FindEdgesAlongNormals(luma, pts, nrm, s);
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
  EllipseFitResult fit = detect_internal::FitEllipseRobust(level_points, e, fo);
  if (fit.ok && !out.circle) {
    // Model choice on the ellipse's inliers: the ellipse's two extra
    // parameters must pay for themselves by the Bayesian information
    // criterion (n ln(RSS / n) + k ln n). On a short or noisy arc a free
    // ellipse fits noise, and the circle is the better outline.
    EllipseFitOptions co = fo;
    co.circle_only = true;
    EllipseFitResult cfit = detect_internal::FitEllipseRobust(level_points, e, co);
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
        if (bic_c <= bic_e || !EllipsePredictsHeldOutArcs(level_points, bound, fit, cfit)) {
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
  const int num_profiles =
      std::clamp(static_cast<int>(detect_internal::EllipsePerimeter(e) / kBlurProfileSpacingPx),
                 kMinBlurProfiles, kBlurProfiles);
  OutlineSamples(e, num_profiles, &pts, &nrm);
  ProfileSearch s;
  s.search_px = 2.5;
  s.sigma_px = 1.0;
  s.step_px = 0.25;
  s.min_strength = kEdgeSnr * detect_internal::DerivativeNoiseSigma(pyr.photo_noise, 1.0);
  s.threads = threads;
  auto fits = [&](double blur) {
    s.model_psf_sigma_px = blur;
    return detect_internal::FindEdgesAlongNormals(luma, pts, nrm, s);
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

// The coarsest level on which the ball has at least `radius` level px (the
// finest if none).
const LumaPlane& LevelForRadius(const Pyramid& pyr, double photo_radius, double radius,
                                int* index) {
  *index = 0;
  for (int li = 0; li < static_cast<int>(pyr.levels.size()); ++li) {
    if (photo_radius / pyr.levels[li].factor >= radius) *index = li;
  }
  return pyr.levels[*index];
}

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
                     double blur_px = 0.0) {
  const auto t0 = std::chrono::steady_clock::now();
  int li = 0;
  const LumaPlane& plane =
      LevelForRadius(pyr, photo_ellipse.EquivalentRadius(), kDominanceLevelRadius, &li);
  const double tol_px = std::max(kDominanceTolPx, blur_px / plane.factor);
  const Ellipse e = ToLevel(photo_ellipse, &plane);
  const int n =
      std::clamp(static_cast<int>(std::lround(detect_internal::EllipsePerimeter(e))), 64, 1000);
  std::vector<Eigen::Vector2d> pts, nrm;
  OutlineSamples(e, n, &pts, &nrm);
  ProfileSearch s;
  s.search_px = kDominanceWindowPx * tol_px / kDominanceTolPx;
  s.sigma_px = 1.0;
  s.step_px = 0.5;
  s.min_strength = kEdgeSnr * detect_internal::DerivativeNoiseSigma(pyr.noise[li], 1.0);
  // The window reaches kDominanceInnerTols tolerances inwards and its full
  // width outwards: searched as a symmetric window about points moved out
  // by half the difference.
  const double outer = s.search_px, inner = kDominanceInnerTols * tol_px;
  const double shift = 0.5 * (outer - inner);
  s.search_px = 0.5 * (outer + inner);
  for (size_t i = 0; i < pts.size(); ++i) pts[i] += shift * nrm[i];
  const std::vector<EdgeHit> hits = detect_internal::FindEdgesAlongNormals(plane, pts, nrm, s);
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

// A candidate after the consensus search and the passes on its level: the
// outline to refine, and what ranks it before the costly passes.
struct CoarseBall {
  Candidate cand;   // the consensus circle (photo px) and its level
  Ellipse ellipse;  // after the passes on the level (photo px)
  double dominance = 0.0;
  double in_frame = 0.0;
  double score = 0.0;   // dominance, less for balls mostly outside the frame
  double detail = 0.0;  // ReflectedDetail
  bool is_chrome = false;
  // Its alternatives (MergeOverlapping): the outlines it replaced, then those
  // it kept out of the merge.
  std::vector<CoarseBall> replaced;
  // An outline enclosing it with less support (none or one), refined after
  // this one, as far as it can still win the merge if this one holds.
  std::vector<CoarseBall> enclosing;
};

std::optional<CoarseBall> CoarseStage(const Pyramid& pyr, const Candidate& cand,
                                      const DetectOptions& opt, DetectTimings* timings) {
  auto t0 = std::chrono::steady_clock::now();
  int li = 0;
  const LumaPlane& plane = LevelForRadius(
      pyr, cand.radius_px, cand.hinted ? kHintLevelRadius : kConsensusLevelRadius, &li);
  detect_internal::ConsensusSearch cs;
  const double level_r = cand.radius_px / plane.factor;
  cs.num_rays = std::clamp(static_cast<int>(std::lround(2.0 * M_PI * level_r)), 90, 360);
  cs.min_strength = kEdgeSnr * detect_internal::DerivativeNoiseSigma(pyr.noise[li], 1.0);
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
  const detect_internal::ConsensusCircle cc =
      cand.hinted
          ? detect_internal::FindHintedCircle(plane, plane.FromPhoto(cand.center_px), level_r, cs)
          : detect_internal::FindConsensusCircle(plane, plane.FromPhoto(cand.center_px), level_r,
                                                 cs);
  timings->edges_ms += MsSince(t0);
  if (!cc.ok) return std::nullopt;
  CoarseBall out;
  out.cand = cand;
  out.cand.center_px = plane.ToPhoto(cc.center_px);
  out.cand.radius_px = cc.radius_px * plane.factor;
  out.cand.level = li;
  Ellipse e = Circle(out.cand.center_px, out.cand.radius_px);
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
    const detect_internal::ArcJackknife jack =
        detect_internal::ArcJackknifeCovariance(ball.edge_points_px, e, pass.circle, arcs);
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

// True if `outer` encloses `inner` and is clearly larger (near-identical
// outlines of one ball are left to the score).
bool Contains(const Ellipse& outer, const Ellipse& inner) {
  const double d = (outer.center_px - inner.center_px).norm();
  return d + inner.EquivalentRadius() <= 1.05 * outer.EquivalentRadius() &&
         inner.EquivalentRadius() < 0.95 * outer.EquivalentRadius();
}

// True if `outer` accounts for `inner` when outlines are merged: it contains
// it, or `inner` is at most kStraddlingRadiusFraction of its size with its
// centre inside it. Circles of a few edges of the rim and a few of the
// reflection beside it straddle the rim, and a strong arc of the rim gives
// them more dominance than the whole outline has.
bool AccountsFor(const Ellipse& outer, const Ellipse& inner) {
  if (Contains(outer, inner)) return true;
  return inner.EquivalentRadius() <= kStraddlingRadiusFraction * outer.EquivalentRadius() &&
         EllipseAlgebraicDistance(outer, inner.center_px) < 0.0;
}

// True if the two outlines claim the same ball: their discs overlap by much,
// or one lies inside the other.
bool Overlap(const Ellipse& a, const Ellipse& b) {
  const double d = (a.center_px - b.center_px).norm();
  return d < 0.8 * (a.EquivalentRadius() + b.EquivalentRadius()) || Contains(a, b) ||
         Contains(b, a);
}

// Merges detections of one ball, best first (`items` sorted by score,
// descending): an item overlapping kept ones is dropped, unless it accounts
// for all of them (AccountsFor) with at least half the best one's score (a
// ball may contain the outlines of round reflections), when it replaces them.
// If `replaced` is given, (*replaced)[i] receives the alternatives to kept[i]:
// those it replaced directly, best first, then those these had replaced or
// kept out, best first, then those it kept out itself (items overlapping it
// that did not replace it), best first.
template <typename T, typename EllipseOf, typename ScoreOf>
std::vector<T> MergeOverlapping(std::vector<T> items, EllipseOf ellipse_of, ScoreOf score_of,
                                std::vector<std::vector<T>>* replaced = nullptr) {
  std::vector<T> kept;
  std::vector<std::vector<T>> gone, blocked;
  for (T& b : items) {
    std::vector<size_t> overlapping;
    bool encloses_all = true;
    double best = 0.0;
    for (size_t i = 0; i < kept.size(); ++i) {
      if (!Overlap(ellipse_of(b), ellipse_of(kept[i]))) continue;
      overlapping.push_back(i);
      encloses_all = encloses_all && AccountsFor(ellipse_of(b), ellipse_of(kept[i]));
      best = std::max(best, score_of(kept[i]));
    }
    if (overlapping.empty()) {
      kept.push_back(std::move(b));
      gone.emplace_back();
      blocked.emplace_back();
    } else if (encloses_all && score_of(b) >= kEnclosingWinsAt * best) {
      // In the place of the first one it replaces (the order stays by score).
      // The outlines it replaces directly come first, then what they had
      // replaced (the ball before the circles of texture inside it).
      std::vector<T> now_gone, deeper;
      for (size_t i : overlapping) {
        now_gone.push_back(std::move(kept[i]));
        for (T& g : gone[i]) deeper.push_back(std::move(g));
        for (T& g : blocked[i]) deeper.push_back(std::move(g));
      }
      auto by_score = [&](const T& x, const T& y) { return score_of(x) > score_of(y); };
      std::stable_sort(now_gone.begin(), now_gone.end(), by_score);
      std::stable_sort(deeper.begin(), deeper.end(), by_score);
      for (T& g : deeper) now_gone.push_back(std::move(g));
      const size_t first = overlapping.front();
      for (size_t k = overlapping.size(); k-- > 1;) {
        kept.erase(kept.begin() + overlapping[k]);
        gone.erase(gone.begin() + overlapping[k]);
        blocked.erase(blocked.begin() + overlapping[k]);
      }
      kept[first] = std::move(b);
      gone[first] = std::move(now_gone);
      blocked[first].clear();
    } else {
      // Kept only as an alternative to the first kept one it overlaps.
      blocked[overlapping.front()].push_back(std::move(b));
    }
  }
  if (replaced) {
    for (size_t i = 0; i < kept.size(); ++i) {
      for (T& g : blocked[i]) gone[i].push_back(std::move(g));
    }
    *replaced = std::move(gone);
  }
  return kept;
}

}  // namespace

std::string DetectOptions::ValidationError() const {
  std::ostringstream os;
  if (hint) {
    if (!(hint->radius_px > 0.0) || !std::isfinite(hint->radius_px) ||
        !hint->center_px.allFinite()) {
      os << "hint: the radius must be > 0 px and the centre finite (got radius " << hint->radius_px
         << ")";
      return os.str();
    }
  }
  if (region && (region->width <= 0 || region->height <= 0)) {
    os << "region: width and height must be > 0 (got " << region->width << " x " << region->height
       << ")";
    return os.str();
  }
  if (max_balls < 1) return "max_balls must be >= 1 (got " + std::to_string(max_balls) + ")";
  if (!(min_radius_px >= 4.0)) {
    os << "min_radius_px must be >= 4 (got " << min_radius_px << ")";
    return os.str();
  }
  if (!(max_radius_px == 0.0 || max_radius_px > min_radius_px)) {
    os << "max_radius_px must be 0 (no limit) or > min_radius_px (got " << max_radius_px << ")";
    return os.str();
  }
  if (!(min_confidence >= 0.0 && min_confidence <= 1.0)) {
    os << "min_confidence must be in [0, 1] (got " << min_confidence << ")";
    return os.str();
  }
  if (coarse_size_px < 64 || coarse_size_px > 4096) {
    return "coarse_size_px must be in [64, 4096] (got " + std::to_string(coarse_size_px) + ")";
  }
  if (max_normals < 64 || max_normals > 20000) {
    return "max_normals must be in [64, 20000] (got " + std::to_string(max_normals) + ")";
  }
  if (!(edge_sigma_px >= 0.3 && edge_sigma_px <= 8.0)) {
    os << "edge_sigma_px must be in [0.3, 8] (got " << edge_sigma_px << ")";
    return os.str();
  }
  if (!(edge_psf_sigma_px == 0.0 || (edge_psf_sigma_px >= 0.2 && edge_psf_sigma_px <= 10.0))) {
    os << "edge_psf_sigma_px must be 0 (estimate) or in [0.2, 10] (got " << edge_psf_sigma_px
       << ")";
    return os.str();
  }
  if (refine_iterations < 1 || refine_iterations > 10) {
    return "refine_iterations must be in [1, 10] (got " + std::to_string(refine_iterations) + ")";
  }
  if (!(min_arc_for_ellipse >= 0.0 && min_arc_for_ellipse <= 1.0)) {
    os << "min_arc_for_ellipse must be in [0, 1] (got " << min_arc_for_ellipse << ")";
    return os.str();
  }
  if (threads < 0) return "threads must be >= 0 (got " + std::to_string(threads) + ")";
  return "";
}

DetectResult DetectBalls(const Image& photo, const DetectOptions& options) {
  const std::string problem = options.ValidationError();
  if (!problem.empty()) throw InputError("detect: " + problem);
  if (photo.empty() || photo.width < 8 || photo.height < 8) {
    throw InputError("detect: the photo is empty or smaller than 8 x 8 pixels");
  }
  if (options.region) {
    const PixelRegion& r = *options.region;
    if (r.x >= photo.width || r.y >= photo.height || r.x + r.width <= 0 || r.y + r.height <= 0) {
      throw InputError("detect: region does not overlap the photo");
    }
  }
  const auto t_start = std::chrono::steady_clock::now();
  DetectResult result;
  result.image_width = photo.width;
  result.image_height = photo.height;
  const int threads = options.threads > 0 ? options.threads : 2;

  auto t0 = std::chrono::steady_clock::now();
  Pyramid pyr = BuildPyramid(photo, options, threads);
  const PhotoLuma photo_luma(photo);
  pyr.photo_noise = detect_internal::EstimateNoiseSigma(photo_luma);
  result.noise_sigma = pyr.photo_noise;
  pyr.clip_value = ClipValue(photo);
  result.timings.pyramid_ms = MsSince(t0);

  t0 = std::chrono::steady_clock::now();
  const std::vector<Candidate> candidates =
      FindCandidates(pyr, options, std::max(photo.width, photo.height), threads);
  result.num_candidates = static_cast<int>(candidates.size());
  result.timings.candidates_ms = MsSince(t0);
  // Consensus outlines and passes on the candidates' levels; ranked, merged
  // (a ball may contain the outline of a round reflection, so an enclosing
  // outline of comparable score wins) and only the best few refined on the
  // finer levels and the photo.
  const auto t_coarse = std::chrono::steady_clock::now();
  // Candidates are independent: each keeps its own stage times (summed
  // below, so they are CPU times).
  std::vector<std::optional<CoarseBall>> coarse_all(candidates.size());
  {
    std::vector<DetectTimings> cand_timings(candidates.size());
    detect_internal::ParallelFor(candidates.size(), threads, [&](size_t b, size_t e) {
      for (size_t i = b; i < e; ++i) {
        coarse_all[i] = CoarseStage(pyr, candidates[i], options, &cand_timings[i]);
      }
    });
    for (const DetectTimings& tt : cand_timings) {
      result.timings.edges_ms += tt.edges_ms;
      result.timings.fit_ms += tt.fit_ms;
    }
  }
  auto usable = [&](const CoarseBall& b) {
    const double min_score =
        (b.cand.hinted ? kHintConfidenceFactor : 1.0) * kCoarseScoreMargin * options.min_confidence;
    return b.score >= min_score && InsideRegion(options, b.ellipse.center_px) &&
           AgreesWithHint(options, b.ellipse.center_px, b.ellipse.EquivalentRadius());
  };
  std::vector<CoarseBall> coarse;
  std::optional<CoarseBall> hinted;
  for (size_t ci = 0; ci < candidates.size(); ++ci) {
    std::optional<CoarseBall>& b = coarse_all[ci];
    if (!b || !usable(*b)) continue;
    if (b->cand.hinted) {
      hinted = std::move(*b);
    } else {
      coarse.push_back(std::move(*b));
    }
  }
  auto by_score = [](const CoarseBall& a, const CoarseBall& b) { return a.score > b.score; };
  std::stable_sort(coarse.begin(), coarse.end(), by_score);
  const size_t refine_limit = static_cast<size_t>(options.max_balls + kExtraRefined);
  {
    // Outside each of the best distinct outlines, one enclosing it.
    std::vector<size_t> seeds;  // indices into coarse
    for (size_t k = 0; k < coarse.size() && seeds.size() < refine_limit; ++k) {
      const Ellipse& e = coarse[k].ellipse;
      const double r = e.EquivalentRadius();
      const bool same = std::any_of(seeds.begin(), seeds.end(), [&](size_t j) {
        const Ellipse& f = coarse[j].ellipse;
        return (f.center_px - e.center_px).norm() < kSameOutline * r &&
               std::abs(f.EquivalentRadius() - r) < kSameOutline * r;
      });
      if (!same) seeds.push_back(k);
    }
    std::vector<std::optional<CoarseBall>> outer(seeds.size());
    std::vector<DetectTimings> outer_timings(seeds.size());
    detect_internal::ParallelFor(seeds.size(), threads, [&](size_t b, size_t e) {
      for (size_t i = b; i < e; ++i) {
        const CoarseBall& seed = coarse[seeds[i]];
        Candidate c = seed.cand;
        c.center_px = seed.ellipse.center_px;
        c.radius_px = seed.ellipse.EquivalentRadius();
        c.enclosing = true;
        outer[i] = CoarseStage(pyr, c, options, &outer_timings[i]);
      }
    });
    std::vector<CoarseBall> better;
    for (size_t i = 0; i < seeds.size(); ++i) {
      result.timings.edges_ms += outer_timings[i].edges_ms;
      result.timings.fit_ms += outer_timings[i].fit_ms;
      CoarseBall& seed = coarse[seeds[i]];
      if (!outer[i] || !usable(*outer[i]) || outer[i]->in_frame < kEnclosingMinInFrame ||
          !Contains(outer[i]->ellipse, seed.ellipse)) {
        continue;
      }
      // One with more support than the outline inside it competes in its own
      // right; one with less is refined after the inner one.
      if (outer[i]->score >= seed.score) {
        better.push_back(std::move(*outer[i]));
      } else {
        seed.enclosing.push_back(std::move(*outer[i]));
      }
    }
    for (CoarseBall& b : better) coarse.push_back(std::move(b));
    std::stable_sort(coarse.begin(), coarse.end(), by_score);
  }
  std::vector<std::vector<CoarseBall>> replaced;
  std::vector<CoarseBall> coarse_kept = MergeOverlapping(
      std::move(coarse), [](const CoarseBall& b) -> const Ellipse& { return b.ellipse; },
      [](const CoarseBall& b) { return b.score; }, &replaced);
  for (size_t i = 0; i < coarse_kept.size(); ++i) coarse_kept[i].replaced = std::move(replaced[i]);
  for (CoarseBall& b : coarse_kept) {
    b.detail = ReflectedDetail(pyr, b.ellipse);
    b.is_chrome = b.detail / (b.detail + kChromeHalfDetail) >= kChromeThreshold;
  }
  std::stable_sort(coarse_kept.begin(), coarse_kept.end(),
                   [](const CoarseBall& a, const CoarseBall& b) {
                     if (a.is_chrome != b.is_chrome) return a.is_chrome;
                     return a.score > b.score;
                   });
  if (coarse_kept.size() > refine_limit) coarse_kept.resize(refine_limit);
  result.timings.coarse_ms = MsSince(t_coarse);
  const auto t_fine = std::chrono::steady_clock::now();
  // min_confidence: the options' unless given (the candidate is dropped
  // before the costly passes once it cannot reach it).
  auto refine = [&](const CoarseBall& c,
                    double min_confidence = -1.0) -> std::optional<DetectedBall> {
    DetectOptions o = options;
    if (min_confidence >= 0.0) o.min_confidence = min_confidence;
    std::optional<DetectedBall> b =
        RefineCandidate(photo_luma, pyr, c, o, &result.timings, &result.num_blur_estimates);
    if (!b) return std::nullopt;
    if (!InsideRegion(options, b->ellipse.center_px)) return std::nullopt;
    if (!AgreesWithHint(options, b->ellipse.center_px, b->equivalent_radius_px)) {
      return std::nullopt;
    }
    if (b->equivalent_radius_px < options.min_radius_px * 0.8) return std::nullopt;
    if (options.max_radius_px > 0.0 && b->equivalent_radius_px > options.max_radius_px * 1.25) {
      return std::nullopt;
    }
    return b;
  };
  std::vector<DetectedBall> balls;
  // Refines an outline; if it holds, also the one enclosing it, if any (the
  // merge below then judges the two). True if it held.
  auto refine_with_enclosing = [&](const CoarseBall& c) {
    std::optional<DetectedBall> b = refine(c);
    const bool held = b && b->confidence >= options.min_confidence;
    // The enclosing outline is refined only as far as it can still win the
    // merge; if the inner one does not hold, it may be the ball itself (a
    // faint rim around a ring lamp reflected inside it).
    double to_win = options.min_confidence;
    if (held) to_win = std::max(to_win, kEnclosingWinsAt * b->confidence);
    if (b) balls.push_back(std::move(*b));
    bool enclosing_held = false;
    for (const CoarseBall& e : c.enclosing) {
      std::optional<DetectedBall> eb = refine(e, to_win);
      if (!eb) continue;
      enclosing_held = enclosing_held || eb->confidence >= options.min_confidence;
      balls.push_back(std::move(*eb));
    }
    return held || enclosing_held;
  };
  for (CoarseBall& c : coarse_kept) {
    if (c.replaced.size() > refine_limit) c.replaced.resize(refine_limit);
    if (refine_with_enclosing(c)) continue;
    // An outline that does not hold up gives way to its alternatives: the
    // outlines it replaced (it was a circle of texture around the ball,
    // larger than the frame), then those it kept out of the merge (it was a
    // small circle of texture across the rim, with more dominance).
    for (const CoarseBall& inner : c.replaced) {
      // One already found there (a near-identical outline kept apart).
      const bool found = std::any_of(balls.begin(), balls.end(), [&](const DetectedBall& f) {
        return f.confidence >= options.min_confidence && Overlap(f.ellipse, inner.ellipse);
      });
      if (found) continue;
      if (refine_with_enclosing(inner)) break;
    }
  }
  // The outline found at the hint replaces the others when the hint is
  // clearly closer to it than to any of them: a hint on a dome's rim selects
  // the rim, not the flange around it, while a rough hint near a ball still
  // gives the ball's outline, not a ring reflected inside it.
  bool hint_wins = false;
  if (hinted) {
    std::optional<DetectedBall> at_hint = refine(*hinted);
    if (at_hint && at_hint->confidence >= kHintConfidenceFactor * options.min_confidence) {
      auto hint_distance = [&](const DetectedBall& b) {
        return std::abs(b.equivalent_radius_px - options.hint->radius_px);
      };
      double nearest = std::numeric_limits<double>::infinity();
      for (const DetectedBall& b : balls) {
        if (b.confidence >= options.min_confidence) nearest = std::min(nearest, hint_distance(b));
      }
      hint_wins = hint_distance(*at_hint) <= kHintPreference * nearest;
      if (hint_wins) {
        balls.clear();
        balls.push_back(std::move(*at_hint));
      }
    }
  }

  result.timings.fine_ms = MsSince(t_fine);
  t0 = std::chrono::steady_clock::now();
  std::stable_sort(balls.begin(), balls.end(), [](const DetectedBall& a, const DetectedBall& b) {
    return a.confidence > b.confidence;
  });
  // Merge overlapping detections. A ball may contain the outline of a round
  // reflection, so an enclosing outline of comparable confidence wins.
  if (!hint_wins) {
    balls.erase(std::remove_if(
                    balls.begin(), balls.end(),
                    [&](const DetectedBall& b) { return b.confidence < options.min_confidence; }),
                balls.end());
  }
  std::vector<DetectedBall> kept = MergeOverlapping(
      std::move(balls), [](const DetectedBall& b) -> const Ellipse& { return b.ellipse; },
      [](const DetectedBall& b) { return b.confidence; });
  for (DetectedBall& b : kept) {
    const double detail = ReflectedDetail(pyr, b.ellipse);
    b.chrome_score = detail / (detail + kChromeHalfDetail);
    b.is_chrome = b.chrome_score >= kChromeThreshold;
  }
  std::stable_sort(kept.begin(), kept.end(), [](const DetectedBall& a, const DetectedBall& b) {
    if (a.is_chrome != b.is_chrome) return a.is_chrome;
    return a.confidence > b.confidence;
  });
  if (static_cast<int>(kept.size()) > options.max_balls) kept.resize(options.max_balls);
  result.balls = std::move(kept);
  result.timings.rank_ms = MsSince(t0);
  result.timings.total_ms = MsSince(t_start);
  return result;
}

std::string DetectResultToJson(const DetectResult& result, const DetectJsonOptions& options) {
  using nlohmann::json;
  json j;
  if (!options.photo_path.empty()) j["photo"] = options.photo_path;
  j["image"] = {{"width", result.image_width}, {"height", result.image_height}};
  j["conventions"] =
      "pixels: OpenCV (centre of pixel (0,0) at (0,0), x right, y down); ellipse angle: "
      "major axis from +x towards +y in degrees, [0, 180)";
  json balls = json::array();
  for (const DetectedBall& b : result.balls) {
    json jb;
    jb["ellipse"] = {{"center", {b.ellipse.center_px.x(), b.ellipse.center_px.y()}},
                     {"axes", {b.ellipse.semi_major_px, b.ellipse.semi_minor_px}},
                     {"angle_deg", b.ellipse.angle_deg}};
    jb["circle"] = {{"center", {b.ellipse.center_px.x(), b.ellipse.center_px.y()}},
                    {"radius", b.equivalent_radius_px}};
    jb["model"] = b.model;
    jb["rms_px"] = b.rms_px;
    jb["residual_scale_px"] = b.residual_scale_px;
    jb["edge_blur_px"] = b.edge_blur_px;
    jb["center_sigma_px"] = b.center_sigma_px;
    jb["radius_sigma_px"] = b.radius_sigma_px;
    jb["visible_fraction"] = b.visible_fraction;
    jb["in_frame_fraction"] = b.in_frame_fraction;
    jb["confidence"] = b.confidence;
    jb["chrome_score"] = b.chrome_score;
    jb["is_chrome"] = b.is_chrome;
    jb["num_normals"] = b.num_normals;
    jb["num_edge_points"] = b.edge_points_px.size();
    jb["num_rejected_points"] = b.rejected_points_px.size();
    if (options.include_points) {
      json pts = json::array(), rej = json::array();
      for (const Eigen::Vector2d& p : b.edge_points_px) pts.push_back({p.x(), p.y()});
      for (const Eigen::Vector2d& p : b.rejected_points_px) rej.push_back({p.x(), p.y()});
      jb["edge_points_px"] = std::move(pts);
      jb["rejected_points_px"] = std::move(rej);
    }
    balls.push_back(std::move(jb));
  }
  j["balls"] = std::move(balls);
  j["num_candidates"] = result.num_candidates;
  j["num_blur_estimates"] = result.num_blur_estimates;
  j["noise_sigma"] = result.noise_sigma;
  const DetectTimings& t = result.timings;
  j["timings_ms"] = {{"pyramid", t.pyramid_ms}, {"candidates", t.candidates_ms},
                     {"coarse", t.coarse_ms},   {"fine", t.fine_ms},
                     {"edges", t.edges_ms},     {"fit", t.fit_ms},
                     {"rank", t.rank_ms},       {"total", t.total_ms}};
  return j.dump(1) + "\n";
}

std::string NoBallAdvice(const DetectOptions& options, int width, int height) {
  std::ostringstream os;
  os.precision(6);
  if (options.hint) {
    const CircleHint& h = *options.hint;
    os << "none near the hint (centre " << h.center_px.x() << ", " << h.center_px.y() << ", radius "
       << h.radius_px << " px";
    const double r = h.radius_px;
    const Eigen::Vector2d& c = h.center_px;
    if (c.x() + r < 0 || c.y() + r < 0 || c.x() - r > width || c.y() - r > height) {
      os << ": a circle wholly outside the " << width << " x " << height << " photo";
    }
    os << "); check it (photo pixels, the ball's centre and radius) or lower --min-confidence";
  } else if (options.region) {
    const PixelRegion& g = *options.region;
    os << "none centred in the region (" << g.x << ", " << g.y << ", " << g.width << " x "
       << g.height << " px); check it or lower --min-confidence";
  } else {
    os << "try --hint X,Y,R (the ball's approximate centre and radius in pixels), --region "
          "X,Y,W,H or --min-confidence";
  }
  return os.str();
}

Image DrawDetectOverlay(const Image& photo, const DetectResult& result) {
  Image out(photo.width, photo.height, 3, Encoding::kLinear);
  const PhotoLuma luma(photo);
  // Linear RGB copy of the photo.
  std::vector<float> lum;
  lum.reserve(static_cast<size_t>(photo.width) * photo.height / 16 + 1);
  for (int y = 0; y < photo.height; ++y) {
    for (int x = 0; x < photo.width; ++x) {
      const float* p = photo.pixels.data() + photo.index(x, y);
      float* q = &out.at(x, y);
      for (int c = 0; c < 3; ++c) {
        float v = photo.channels >= 3 ? p[c] : p[0];
        if (photo.encoding == Encoding::kSrgb) v = SrgbToLinear(v);
        q[c] = v;
      }
      if ((x & 3) == 0 && (y & 3) == 0) lum.push_back(luma.At(x, y));
    }
  }
  if (photo.encoding == Encoding::kLinear && !lum.empty()) {
    const size_t k = std::min(lum.size() - 1, static_cast<size_t>(0.99 * lum.size()));
    std::nth_element(lum.begin(), lum.begin() + k, lum.end());
    if (lum[k] > 1.0f) {
      const float s = 0.9f / lum[k];
      for (float& v : out.pixels) v *= s;
    }
  }
  cv::Mat img(out.height, out.width, CV_32FC3, out.pixels.data());
  const int thick =
      std::max(1, static_cast<int>(std::lround(std::min(out.width, out.height) / 700.0)));
  constexpr int kShift = 4;  // sub-pixel bits of the polygon vertices
  auto pt = [](const Eigen::Vector2d& p) {
    return cv::Point(static_cast<int>(std::lround(p.x() * (1 << kShift))),
                     static_cast<int>(std::lround(p.y() * (1 << kShift))));
  };
  for (size_t bi = 0; bi < result.balls.size(); ++bi) {
    const DetectedBall& b = result.balls[bi];
    const cv::Scalar outline = bi == 0 ? cv::Scalar(0.0, 1.0, 0.0) : cv::Scalar(0.0, 1.0, 1.0);
    const int n =
        std::clamp(static_cast<int>(detect_internal::EllipsePerimeter(b.ellipse) / 2), 64, 4000);
    std::vector<cv::Point> poly(n);
    for (int i = 0; i < n; ++i) {
      Eigen::Vector2d p, nrm;
      detect_internal::EllipsePointAndNormal(b.ellipse, 2.0 * M_PI * i / n, &p, &nrm);
      poly[i] = pt(p);
    }
    cv::polylines(img, poly, true, outline, thick, cv::LINE_8, kShift);
    const double arm = std::max(4.0, 0.05 * b.equivalent_radius_px);
    const Eigen::Vector2d c = b.ellipse.center_px;
    cv::line(img, pt(c - Eigen::Vector2d(arm, 0)), pt(c + Eigen::Vector2d(arm, 0)), outline, thick,
             cv::LINE_8, kShift);
    cv::line(img, pt(c - Eigen::Vector2d(0, arm)), pt(c + Eigen::Vector2d(0, arm)), outline, thick,
             cv::LINE_8, kShift);
    const int dot = std::max(1, thick);
    const size_t every = std::max<size_t>(1, b.edge_points_px.size() / 200);
    for (size_t i = 0; i < b.edge_points_px.size(); i += every) {
      cv::circle(img, pt(b.edge_points_px[i]), dot << kShift, cv::Scalar(1.0, 1.0, 0.0), -1,
                 cv::LINE_8, kShift);
    }
    for (const Eigen::Vector2d& p : b.rejected_points_px) {
      cv::circle(img, pt(p), (dot + 1) << kShift, cv::Scalar(1.0, 0.0, 0.0), -1, cv::LINE_8,
                 kShift);
    }
  }
  return out;
}

}  // namespace mb
