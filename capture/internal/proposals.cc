#include "capture/internal/proposals.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "capture/detect_candidates.h"

namespace mb::detect_internal {
namespace {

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
// Candidates refined per requested ball (the rest are texture that the
// circle voting ranked lower).
constexpr int kCandidatesPerBall = 3;
constexpr int kMinCandidates = 8;
// The kCandidatesPerLevel most significant candidates of each level (by
// score * sqrt(radius)) are ranked before all others (scores are in [0, 1],
// the bonus lifts them above).
constexpr int kCandidatesPerLevel = 3;
constexpr double kLevelQuotaBonus = 1.0;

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
  std::vector<int> search_levels;
  std::vector<CandidateSearch> searches;
  for (int li = num_levels - 1; li >= 0; --li) {
    const LumaPlane& plane = pyr.levels[li];
    const double f = plane.factor;
    const double level_min = li == 0 ? kMinFineLevelRadius : kMinLevelRadius;
    CandidateSearch cs;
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
  std::vector<std::vector<CircleCandidate>> found(search_levels.size());
  auto search = [&](size_t b, size_t e) {
    for (size_t k = b; k < e; ++k) {
      const LumaPlane& plane = pyr.levels[search_levels[k]];
      found[k] = FindCircleCandidates(plane.values, plane.w, plane.h, searches[k]);
    }
  };
  // Two tasks: the finest level (the largest) and all the others.
  const size_t n_levels = search_levels.size();
  if (threads > 1 && n_levels > 1) {
    ParallelFor(2, 2, [&](size_t b, size_t e) {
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

}  // namespace mb::detect_internal
