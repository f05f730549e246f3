#include "capture/internal/proposals.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <numeric>
#include <string>

#include <opencv2/imgproc.hpp>

#include "capture/detect_candidates.h"
#include "capture/internal/arcs.h"
#include "capture/internal/concentric.h"

namespace mb::detect_internal {
namespace {

// Circle voting on a level looks for radii of at least this many level px
// (below, the gradient directions of a thinned edge are too coarse), 4 on
// the fine level, where nothing finer can take over.
constexpr double kMinLevelRadius = 5.0;
constexpr double kMinFineLevelRadius = 4.0;
// A level finer than the coarsest searches radii up to this (level px):
// larger ones have at least 24 px on the next coarser level, where the
// voting is cheaper and as reliable.
constexpr double kLevelMaxRadius = 48.0;
// Edge pixels of the circle voting: gradient of the encoded luminance at
// least this (per px: a step of 2 % spread over two pixels) and this many
// times the noise of the gradient.
constexpr double kMinEdgeGradient = 0.01;
constexpr double kEdgeGradientSnr = 4.0;
// Candidates refined per requested ball (the rest are texture that the
// circle voting ranked lower).
// Candidates this close (fraction of the smaller radius, in centre and in
// radius) are one; closer than the rings inside a ball are to its rim.
constexpr double kSameCandidate = 0.05;
constexpr int kCandidatesPerBall = 6;
constexpr int kMinCandidates = 24;
// The kCandidatesPerLevel most significant candidates of each level (by
// score * sqrt(radius)) are ranked before all others (scores are in [0, 1],
// the bonus lifts them above).
constexpr int kCandidatesPerLevel = 3;
constexpr double kLevelQuotaBonus = 1.0;
// Edge pixels of the texture channel's voting are at least this steep (per
// px: e^0.12 in energy).
constexpr double kMinTextureGradient = 0.01;
// Arc proposals: on the kArcLevels finest levels, radii from kArcMinRadius
// level px to kArcMaxRadiusFraction of the long side, Canny's low threshold
// a step of kArcLowStep (or kArcNoiseSteps noise sigmas) on luminance and
// kArcTextureLowStep on the texture channel; the kArcsPerSearch best of
// each search ranked with the quotas.
constexpr int kArcLevels = 2;
constexpr double kArcMinRadius = 5.0;
constexpr double kArcMaxRadiusFraction = 0.8;
constexpr double kArcLowStep = 0.02;
constexpr double kArcNoiseSteps = 4.0;
constexpr double kArcTextureLowStep = 0.04;
constexpr int kArcsPerSearch = 3;
// Concentric proposals (internal/concentric.h) on every level, for radii in
// this range of level px (on the coarsest up to kConcentricCoarsestMax of its
// long side: a ball that fills the frame), the best kConcentricPerLevel of
// each level ranked with the levels' quotas.
constexpr double kConcentricMinRadius = 6.0;
constexpr double kConcentricMaxRadius = 48.0;
constexpr double kConcentricCoarsestMax = 0.8;
constexpr int kConcentricPerLevel = 3;

// Arc proposals (internal/arcs.h) on the fine level and the next, on
// luminance and on the texture channel, the best kArcsPerSearch of each
// ranked with the levels' quotas.
std::vector<Candidate> ArcCandidates(const Pyramid& pyr, const DetectOptions& opt, double min_r,
                                     double max_r, int threads) {
  struct Search {
    int level;
    bool texture;
    ArcSearch as;
  };
  std::vector<Search> searches;
  const int num_levels = static_cast<int>(pyr.levels.size());
  for (int li = 0; li < std::min(num_levels, kArcLevels); ++li) {
    const LumaPlane& plane = pyr.levels[li];
    ArcSearch as;
    as.min_radius_px = std::max(kArcMinRadius, min_r / plane.factor);
    as.max_radius_px =
        std::min(max_r / plane.factor, kArcMaxRadiusFraction * std::max(plane.w, plane.h));
    if (as.max_radius_px <= as.min_radius_px) continue;
    const double noise_step = kArcNoiseSteps * pyr.noise[li];
    as.low_step = std::max(kArcLowStep, noise_step);
    as.high_step = 2.0 * as.low_step;
    searches.push_back({li, false, as});
    as.low_step = kArcTextureLowStep;
    as.high_step = 2.0 * as.low_step;
    searches.push_back({li, true, as});
  }
  std::vector<std::vector<CircleCandidate>> found(searches.size());
  ParallelFor(searches.size(), threads, [&](size_t b, size_t e) {
    for (size_t k = b; k < e; ++k) {
      const Search& sr = searches[k];
      found[k] = FindArcCircles(sr.texture ? pyr.texture[sr.level] : pyr.levels[sr.level], sr.as);
    }
  });
  std::vector<Candidate> out;
  for (size_t k = 0; k < searches.size(); ++k) {
    const LumaPlane& plane = pyr.levels[searches[k].level];
    int taken = 0;
    for (const CircleCandidate& c : found[k]) {
      Candidate cand;
      cand.center_px = plane.ToPhoto(c.center_px);
      cand.radius_px = c.radius_px * plane.factor;
      cand.level = searches[k].level;
      cand.score = c.score;
      if (!InsideRegion(opt, cand.center_px)) continue;
      if (!AgreesWithHint(opt, cand.center_px, cand.radius_px)) continue;
      if (taken++ < kArcsPerSearch) {
        cand.score += kLevelQuotaBonus;
        cand.quota = true;
      }
      out.push_back(cand);
    }
  }
  return out;
}

// The concentric proposals of every level (photo px), each level's best few
// marked as quota.
std::vector<Candidate> ConcentricCandidates(const Pyramid& pyr, const DetectOptions& opt,
                                            double min_r, double max_r) {
  std::vector<Candidate> out;
  const int num_levels = static_cast<int>(pyr.levels.size());
  for (int li = 0; li < num_levels; ++li) {
    const LumaPlane& plane = pyr.levels[li];
    const double f = plane.factor;
    ConcentricSearch cs;
    cs.min_radius_px = std::max(kConcentricMinRadius, min_r / f);
    cs.max_radius_px = li + 1 == num_levels ? kConcentricCoarsestMax * std::max(plane.w, plane.h)
                                            : kConcentricMaxRadius;
    cs.max_radius_px = std::min(cs.max_radius_px, max_r / f);
    if (cs.max_radius_px <= cs.min_radius_px) continue;
    cs.min_gradient = std::max(kMinEdgeGradient, kEdgeGradientSnr * 0.3 * pyr.noise[li]);
    int taken = 0;
    for (const CircleCandidate& c : FindConcentricCandidates(plane, cs)) {
      Candidate cand;
      cand.center_px = plane.ToPhoto(c.center_px);
      cand.radius_px = c.radius_px * f;
      cand.level = li;
      cand.score = c.coverage;
      if (!InsideRegion(opt, cand.center_px)) continue;
      if (!AgreesWithHint(opt, cand.center_px, cand.radius_px)) continue;
      if (taken++ < kConcentricPerLevel) {
        cand.score += kLevelQuotaBonus;
        cand.quota = true;
      }
      out.push_back(cand);
    }
  }
  return out;
}

}  // namespace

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
  struct Search {
    int level;
    bool texture;
    CandidateSearch cs;
  };
  std::vector<Search> searches;
  for (int li = num_levels - 1; li >= 0; --li) {
    const LumaPlane& plane = pyr.levels[li];
    const double f = plane.factor;
    const double level_min = li == 0 ? kMinFineLevelRadius : kMinLevelRadius;
    CandidateSearch cs;
    cs.min_radius_px = std::max(level_min, min_r / f);
    cs.max_radius_px = std::min(max_r / f, static_cast<double>(std::max(plane.w, plane.h)));
    if (li != num_levels - 1) cs.max_radius_px = std::min(cs.max_radius_px, kLevelMaxRadius);
    if (cs.min_radius_px < cs.max_radius_px) {
      // The voting's smoothed central differences have about 0.3 of the
      // pixel noise; an edge pixel stands well above that.
      cs.min_gradient = std::max(kMinEdgeGradient, kEdgeGradientSnr * 0.3 * pyr.noise[li]);
      cs.max_edge_pixels = std::max(20000, plane.w * plane.h / 8);
      searches.push_back({li, false, cs});
      cs.min_gradient = kMinTextureGradient;
      searches.push_back({li, true, cs});
    }
  }
  std::vector<std::vector<CircleCandidate>> found(searches.size());
  ParallelFor(searches.size(), threads, [&](size_t b, size_t e) {
    for (size_t k = b; k < e; ++k) {
      const LumaPlane& plane = pyr.levels[searches[k].level];
      if (searches[k].texture) {
        found[k] = FindCircleCandidates(pyr.texture[searches[k].level].values, plane.w, plane.h,
                                        searches[k].cs);
      } else {
        found[k] = FindCircleCandidates(plane.values, plane.w, plane.h, searches[k].cs);
      }
    }
  });
  for (size_t k = 0; k < searches.size(); ++k) {
    const int li = searches[k].level;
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
      const CircleCandidate& c = found[k][i];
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
  for (Candidate& c : ArcCandidates(pyr, opt, min_r, max_r, threads)) all.push_back(c);
  for (Candidate& c : ConcentricCandidates(pyr, opt, min_r, max_r)) all.push_back(c);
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
      if ((c.center_px - k.center_px).norm() < kSameCandidate * rmin &&
          std::abs(c.radius_px - k.radius_px) < kSameCandidate * rmin) {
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

}  // namespace mb::detect_internal
