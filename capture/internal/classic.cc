#include "capture/internal/classic.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <optional>

#include "capture/detect_candidates.h"
#include "capture/internal/proposals.h"
#include "capture/internal/pyramid.h"
#include "capture/internal/refine.h"
#include "core/parallel.h"

namespace mb::detect_internal {
namespace {

// The proposals: gradient voting on the luminance of the pyramid's levels.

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
constexpr double kVoteMinEdgeGradient = 0.01;
constexpr double kVoteEdgeGradientSnr = 4.0;
// Candidates refined per requested ball (the rest are texture that the
// circle voting ranked lower).
constexpr int kCandidatesPerBall = 3;
constexpr int kMinCandidates = 8;
// The kCandidatesPerLevel most significant candidates of each level (by
// score * sqrt(radius)) are ranked before all others (scores are in [0, 1],
// the bonus lifts them above).
constexpr int kCandidatesPerLevel = 3;
constexpr double kLevelQuotaBonus = 1.0;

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
// An enclosing outline counts only with at least this fraction of it inside
// the frame: an outline that the frame cuts more does not overturn one with
// more support.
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

// The candidates of the luminance voting, best score first (photo px).
std::vector<Candidate> ClassicCandidates(const Pyramid& pyr, const DetectOptions& opt,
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
      cs.min_gradient = std::max(kVoteMinEdgeGradient, kVoteEdgeGradientSnr * 0.3 * pyr.noise[li]);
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

// A coarse outline worth refining: its coarse score can still reach
// min_confidence, and it lies in the region and agrees with the hint.
bool Usable(const CoarseBall& b, const DetectOptions& options) {
  const double min_score =
      (b.cand.hinted ? kHintConfidenceFactor : 1.0) * kCoarseScoreMargin * options.min_confidence;
  return b.score >= min_score && InsideRegion(options, b.ellipse.center_px) &&
         AgreesWithHint(options, b.ellipse.center_px, b.ellipse.EquivalentRadius());
}

// Consensus outlines and passes on the candidates' levels (in parallel: each
// candidate keeps its own stage times, summed, so they are CPU times); the
// usable ones best first, and the hint's apart.
std::vector<CoarseBall> CoarseOutlines(const Pyramid& pyr, const std::vector<Candidate>& candidates,
                                       const DetectOptions& options, int threads,
                                       DetectTimings* timings, std::optional<CoarseBall>* hinted) {
  std::vector<std::optional<CoarseBall>> all(candidates.size());
  std::vector<DetectTimings> cand_timings(candidates.size());
  ParallelFor(candidates.size(), threads, [&](size_t b, size_t e) {
    for (size_t i = b; i < e; ++i)
      all[i] = CoarseStage(pyr, candidates[i], options, &cand_timings[i]);
  });
  for (const DetectTimings& tt : cand_timings) {
    timings->edges_ms += tt.edges_ms;
    timings->fit_ms += tt.fit_ms;
  }
  std::vector<CoarseBall> coarse;
  for (std::optional<CoarseBall>& b : all) {
    if (!b || !Usable(*b, options)) continue;
    if (b->cand.hinted) {
      *hinted = std::move(*b);
    } else {
      coarse.push_back(std::move(*b));
    }
  }
  std::stable_sort(coarse.begin(), coarse.end(),
                   [](const CoarseBall& a, const CoarseBall& b) { return a.score > b.score; });
  return coarse;
}

// Outside each of the best distinct outlines, one enclosing it: one with more
// support than the outline inside it competes in its own right, one with
// less is refined after the inner one (CoarseBall::enclosing).
void AddEnclosingOutlines(const Pyramid& pyr, const DetectOptions& options, int threads,
                          size_t limit, std::vector<CoarseBall>* coarse, DetectTimings* timings) {
  std::vector<size_t> seeds;  // indices into coarse
  for (size_t k = 0; k < coarse->size() && seeds.size() < limit; ++k) {
    const Ellipse& e = (*coarse)[k].ellipse;
    const double r = e.EquivalentRadius();
    const bool same = std::any_of(seeds.begin(), seeds.end(), [&](size_t j) {
      const Ellipse& f = (*coarse)[j].ellipse;
      return (f.center_px - e.center_px).norm() < kSameOutline * r &&
             std::abs(f.EquivalentRadius() - r) < kSameOutline * r;
    });
    if (!same) seeds.push_back(k);
  }
  std::vector<std::optional<CoarseBall>> outer(seeds.size());
  std::vector<DetectTimings> outer_timings(seeds.size());
  ParallelFor(seeds.size(), threads, [&](size_t b, size_t e) {
    for (size_t i = b; i < e; ++i) {
      const CoarseBall& seed = (*coarse)[seeds[i]];
      Candidate c = seed.cand;
      c.center_px = seed.ellipse.center_px;
      c.radius_px = seed.ellipse.EquivalentRadius();
      c.enclosing = true;
      outer[i] = CoarseStage(pyr, c, options, &outer_timings[i]);
    }
  });
  std::vector<CoarseBall> better;
  for (size_t i = 0; i < seeds.size(); ++i) {
    timings->edges_ms += outer_timings[i].edges_ms;
    timings->fit_ms += outer_timings[i].fit_ms;
    CoarseBall& seed = (*coarse)[seeds[i]];
    if (!outer[i] || !Usable(*outer[i], options) || outer[i]->in_frame < kEnclosingMinInFrame ||
        !Contains(outer[i]->ellipse, seed.ellipse)) {
      continue;
    }
    if (outer[i]->score >= seed.score) {
      better.push_back(std::move(*outer[i]));
    } else {
      seed.enclosing.push_back(std::move(*outer[i]));
    }
  }
  for (CoarseBall& b : better) coarse->push_back(std::move(b));
  std::stable_sort(coarse->begin(), coarse->end(),
                   [](const CoarseBall& a, const CoarseBall& b) { return a.score > b.score; });
}

// The coarse outlines merged (a ball may contain the outline of a round
// reflection, so an enclosing outline of comparable score wins, keeping the
// ones it replaced as alternatives), chrome first, at most `limit`.
std::vector<CoarseBall> MergeCoarse(const Pyramid& pyr, std::vector<CoarseBall> coarse,
                                    size_t limit) {
  std::vector<std::vector<CoarseBall>> replaced;
  std::vector<CoarseBall> kept = MergeOverlapping(
      std::move(coarse), [](const CoarseBall& b) -> const Ellipse& { return b.ellipse; },
      [](const CoarseBall& b) { return b.score; }, &replaced);
  for (size_t i = 0; i < kept.size(); ++i) kept[i].replaced = std::move(replaced[i]);
  for (CoarseBall& b : kept) {
    b.detail = ReflectedDetail(pyr, b.ellipse);
    b.is_chrome = b.detail / (b.detail + kChromeHalfDetail) >= kChromeThreshold;
  }
  std::stable_sort(kept.begin(), kept.end(), [](const CoarseBall& a, const CoarseBall& b) {
    if (a.is_chrome != b.is_chrome) return a.is_chrome;
    return a.score > b.score;
  });
  if (kept.size() > limit) kept.resize(limit);
  return kept;
}

// The photo-level stage: refines coarse outlines on the finer levels and the
// photo's pixels, keeping those in the region, at the hint and in the radius
// range.
class Refiner {
 public:
  Refiner(const PhotoLuma& photo_luma, const Pyramid& pyr, const DetectOptions& options,
          DetectResult* result)
      : photo_luma_(photo_luma), pyr_(pyr), options_(options), result_(result) {}

  // One outline; min_confidence is the options' unless given (the candidate
  // is dropped before the costly passes once it cannot reach it).
  std::optional<DetectedBall> Refine(const CoarseBall& c, double min_confidence = -1.0) {
    DetectOptions o = options_;
    if (min_confidence >= 0.0) o.min_confidence = min_confidence;
    std::optional<DetectedBall> b =
        RefineCandidate(photo_luma_, pyr_, c, o, &result_->timings, &result_->num_blur_estimates);
    if (!b || !InsideRegion(options_, b->ellipse.center_px) ||
        !AgreesWithHint(options_, b->ellipse.center_px, b->equivalent_radius_px) ||
        b->equivalent_radius_px < options_.min_radius_px * 0.8 ||
        (options_.max_radius_px > 0.0 && b->equivalent_radius_px > options_.max_radius_px * 1.25)) {
      return std::nullopt;
    }
    return b;
  }

  // An outline and, if it holds, the one enclosing it, if any (the final
  // merge judges the two), into `balls`. True if either held. The enclosing
  // outline is refined only as far as it can still win the merge; if the
  // inner one does not hold, it may be the ball itself (a faint rim around a
  // ring lamp reflected inside it).
  bool RefineWithEnclosing(const CoarseBall& c, std::vector<DetectedBall>* balls) {
    std::optional<DetectedBall> b = Refine(c);
    const bool held = b && b->confidence >= options_.min_confidence;
    double to_win = options_.min_confidence;
    if (held) to_win = std::max(to_win, kEnclosingWinsAt * b->confidence);
    if (b) balls->push_back(std::move(*b));
    bool enclosing_held = false;
    for (const CoarseBall& e : c.enclosing) {
      std::optional<DetectedBall> eb = Refine(e, to_win);
      if (!eb) continue;
      enclosing_held = enclosing_held || eb->confidence >= options_.min_confidence;
      balls->push_back(std::move(*eb));
    }
    return held || enclosing_held;
  }

 private:
  const PhotoLuma& photo_luma_;
  const Pyramid& pyr_;
  const DetectOptions& options_;
  DetectResult* result_;
};

// Refines the kept outlines. One that does not hold up gives way to its
// alternatives: the outlines it replaced (it was a circle of texture around
// the ball, larger than the frame), then those it kept out of the merge (a
// small circle of texture across the rim, with more dominance).
std::vector<DetectedBall> RefineKept(std::vector<CoarseBall>* kept, size_t limit,
                                     const DetectOptions& options, Refiner* refiner) {
  std::vector<DetectedBall> balls;
  for (CoarseBall& c : *kept) {
    if (c.replaced.size() > limit) c.replaced.resize(limit);
    if (refiner->RefineWithEnclosing(c, &balls)) continue;
    for (const CoarseBall& inner : c.replaced) {
      // One already found there (a near-identical outline kept apart).
      const bool found = std::any_of(balls.begin(), balls.end(), [&](const DetectedBall& f) {
        return f.confidence >= options.min_confidence && Overlap(f.ellipse, inner.ellipse);
      });
      if (found) continue;
      if (refiner->RefineWithEnclosing(inner, &balls)) break;
    }
  }
  return balls;
}

// The outline found at the hint replaces the others when the hint is clearly
// closer to it than to any of them: a hint on a dome's rim selects the rim,
// not the flange around it, while a rough hint near a ball still gives the
// ball's outline, not a ring reflected inside it. True if it did.
bool ApplyHint(const std::optional<CoarseBall>& hinted, const DetectOptions& options,
               Refiner* refiner, std::vector<DetectedBall>* balls) {
  if (!hinted) return false;
  std::optional<DetectedBall> at_hint = refiner->Refine(*hinted);
  if (!at_hint || at_hint->confidence < kHintConfidenceFactor * options.min_confidence) {
    return false;
  }
  auto hint_distance = [&](const DetectedBall& b) {
    return std::abs(b.equivalent_radius_px - options.hint->radius_px);
  };
  double nearest = std::numeric_limits<double>::infinity();
  for (const DetectedBall& b : *balls) {
    if (b.confidence >= options.min_confidence) nearest = std::min(nearest, hint_distance(b));
  }
  if (hint_distance(*at_hint) > kHintPreference * nearest) return false;
  balls->clear();
  balls->push_back(std::move(*at_hint));
  return true;
}

// Overlapping detections merged (an enclosing outline of comparable
// confidence wins), those below min_confidence dropped unless the hint chose
// them, chrome first, at most max_balls.
std::vector<DetectedBall> RankBalls(const Pyramid& pyr, std::vector<DetectedBall> balls,
                                    bool hint_wins, const DetectOptions& options) {
  std::stable_sort(balls.begin(), balls.end(), [](const DetectedBall& a, const DetectedBall& b) {
    return a.confidence > b.confidence;
  });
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
  return kept;
}

}  // namespace

DetectResult RunClassicDetection(const Image& photo, const DetectOptions& options) {
  const auto t_start = std::chrono::steady_clock::now();
  DetectResult result;
  result.image_width = photo.width;
  result.image_height = photo.height;
  const int threads = options.threads > 0 ? options.threads : 2;

  auto t0 = std::chrono::steady_clock::now();
  Pyramid pyr = BuildPyramid(photo, options.coarse_size_px, threads);
  const PhotoLuma photo_luma(photo);
  pyr.photo_noise = EstimateNoiseSigma(photo_luma);
  result.noise_sigma = pyr.photo_noise;
  pyr.clip_value = ClipValue(photo);
  result.timings.pyramid_ms = MsSince(t0);

  t0 = std::chrono::steady_clock::now();
  const std::vector<Candidate> candidates =
      ClassicCandidates(pyr, options, std::max(photo.width, photo.height), threads);
  result.num_candidates = static_cast<int>(candidates.size());
  result.timings.candidates_ms = MsSince(t0);

  t0 = std::chrono::steady_clock::now();
  std::optional<CoarseBall> hinted;
  std::vector<CoarseBall> coarse =
      CoarseOutlines(pyr, candidates, options, threads, &result.timings, &hinted);
  const size_t refine_limit = static_cast<size_t>(options.max_balls + kExtraRefined);
  AddEnclosingOutlines(pyr, options, threads, refine_limit, &coarse, &result.timings);
  std::vector<CoarseBall> kept = MergeCoarse(pyr, std::move(coarse), refine_limit);
  result.timings.coarse_ms = MsSince(t0);

  t0 = std::chrono::steady_clock::now();
  Refiner refiner(photo_luma, pyr, options, &result);
  std::vector<DetectedBall> balls = RefineKept(&kept, refine_limit, options, &refiner);
  const bool hint_wins = ApplyHint(hinted, options, &refiner, &balls);
  result.timings.fine_ms = MsSince(t0);

  t0 = std::chrono::steady_clock::now();
  result.balls = RankBalls(pyr, std::move(balls), hint_wins, options);
  result.timings.rank_ms = MsSince(t0);
  result.timings.total_ms = MsSince(t_start);
  return result;
}

}  // namespace mb::detect_internal
