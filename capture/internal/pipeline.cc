#include "capture/internal/pipeline.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>

#include "capture/internal/outlines.h"
#include "capture/internal/proposals.h"
#include "capture/internal/pyramid.h"
#include "capture/internal/refine.h"

namespace mb::detect_internal {
namespace {

// Outlines refined on the photo's pixels: per requested ball, and beyond;
// at most kRefinePerGroup of one ball (overlapping outlines: its rim and the
// rings inside it, a wall's reflection around it).
constexpr int kRefinePerBall = 2;
constexpr int kRefineExtra = 4;
constexpr int kRefinePerGroup = 3;
// A ball whose best outline has a concentric alternative (a different
// outline of the same ball) within this much probability is not reported:
// the photo does not tell which is the rim.
constexpr double kAmbiguityMargin = 0.15;
// Outlines this close (fraction of the radius) are the same for the
// ambiguity test (the coarse and the refined rim).
constexpr double kSameRim = 0.03;
// With a hint, outlines are reported from this fraction of min_confidence:
// the hint is evidence of its own.
constexpr double kHintThresholdFactor = 0.7;
// ... and the outline found at the hint replaces the best one when its
// radius is at most this fraction as far from the hinted radius (a hint on a
// dome's rim selects the rim, not the flange around it).
constexpr double kHintPreference = 1.0 / 3.0;
// Enclosing outlines are sought around this many of the best distinct
// coarse outlines (distinct: apart by more than kSameSeed of the radius).
constexpr int kEnclosingSeeds = 6;
constexpr double kSameSeed = 0.03;
// Alternatives listed for hints.
constexpr int kMaxAlternatives = 5;

bool Contains(const Ellipse& outer, const Ellipse& inner) {
  const double d = (outer.center_px - inner.center_px).norm();
  return d + inner.EquivalentRadius() <= 1.05 * outer.EquivalentRadius() &&
         inner.EquivalentRadius() < 0.95 * outer.EquivalentRadius();
}

// True if the two outlines claim the same ball: their discs overlap by
// much, or one lies inside the other.
bool Overlap(const Ellipse& a, const Ellipse& b) {
  const double d = (a.center_px - b.center_px).norm();
  return d < 0.8 * (a.EquivalentRadius() + b.EquivalentRadius()) || Contains(a, b) ||
         Contains(b, a);
}

struct Scored {
  CoarseBall coarse;
  double score = 0.0;
};

// The coarse outlines to refine: best score first, at most kRefinePerGroup
// of one ball, at most `limit` in all.
std::vector<const Scored*> ChooseToRefine(const std::vector<Scored>& pool, size_t limit) {
  std::vector<const Scored*> order;
  for (const Scored& s : pool) order.push_back(&s);
  std::stable_sort(order.begin(), order.end(),
                   [](const Scored* a, const Scored* b) { return a->score > b->score; });
  std::vector<const Scored*> chosen;
  for (const Scored* s : order) {
    if (chosen.size() >= limit) break;
    int same_ball = 0;
    for (const Scored* c : chosen) same_ball += Overlap(c->coarse.ellipse, s->coarse.ellipse);
    if (same_ball < kRefinePerGroup || s->coarse.cand.hinted) chosen.push_back(s);
  }
  return chosen;
}

// Outlines enclosing the best few distinct ones (a ball's rim around the
// inner edge of a wall's reflection in it, where the texture changes but
// the brightness does not), added to the pool unscored.
void AddEnclosingOutlines(const Pyramid& pyr, const DetectOptions& opt, int threads,
                          std::vector<Scored>* pool, DetectTimings* timings) {
  std::vector<const Scored*> order;
  for (const Scored& s : *pool) order.push_back(&s);
  std::stable_sort(order.begin(), order.end(),
                   [](const Scored* a, const Scored* b) { return a->score > b->score; });
  std::vector<Candidate> seeds;
  for (const Scored* s : order) {
    if (static_cast<int>(seeds.size()) >= kEnclosingSeeds) break;
    const Ellipse& e = s->coarse.ellipse;
    const bool near = std::any_of(seeds.begin(), seeds.end(), [&](const Candidate& c) {
      return SameOutline(CircleEllipse(c.center_px, c.radius_px), e, kSameSeed);
    });
    if (near) continue;
    Candidate c = s->coarse.cand;
    c.center_px = e.center_px;
    c.radius_px = e.EquivalentRadius();
    c.enclosing = true;
    seeds.push_back(c);
  }
  std::vector<std::vector<CoarseBall>> found(seeds.size());
  std::vector<DetectTimings> tm(seeds.size());
  ParallelFor(seeds.size(), threads, [&](size_t b, size_t e) {
    for (size_t i = b; i < e; ++i) found[i] = CoarseHypotheses(pyr, seeds[i], opt, true, &tm[i]);
  });
  for (size_t i = 0; i < seeds.size(); ++i) {
    timings->edges_ms += tm[i].edges_ms;
    timings->fit_ms += tm[i].fit_ms;
    for (CoarseBall& b : found[i]) {
      const bool dup = std::any_of(pool->begin(), pool->end(), [&](const Scored& s) {
        return SameOutline(s.coarse.ellipse, b.ellipse, kSameSeed);
      });
      if (!dup && InsideRegion(opt, b.ellipse.center_px) &&
          AgreesWithHint(opt, b.ellipse.center_px, b.ellipse.EquivalentRadius())) {
        pool->push_back({std::move(b), 0.0});
      }
    }
  }
}

struct Refined {
  DetectedBall ball;
  bool hinted = false;
};

// The balls to report and the alternatives, from the refined outlines.
void Decide(std::vector<Refined> refined, const DetectOptions& opt, DetectResult* result) {
  std::stable_sort(refined.begin(), refined.end(), [](const Refined& a, const Refined& b) {
    return a.ball.confidence > b.ball.confidence;
  });
  const double threshold = (opt.hint ? kHintThresholdFactor : 1.0) * opt.min_confidence;
  std::vector<bool> used(refined.size(), false);
  std::vector<DetectedBall> kept, alternatives;
  for (size_t i = 0; i < refined.size(); ++i) {
    if (used[i]) continue;
    // The ball's group: every outline overlapping its best one.
    std::vector<size_t> group{i};
    for (size_t j = i + 1; j < refined.size(); ++j) {
      if (!used[j] && Overlap(refined[i].ball.ellipse, refined[j].ball.ellipse)) group.push_back(j);
    }
    for (size_t g : group) used[g] = true;
    size_t best = i;
    if (opt.hint) {
      // The hinted outline wins when it is clearly nearer the hinted radius.
      auto dist = [&](size_t k) {
        return std::abs(refined[k].ball.equivalent_radius_px - opt.hint->radius_px);
      };
      for (size_t g : group) {
        if (refined[g].hinted && refined[g].ball.confidence >= threshold &&
            dist(g) <= kHintPreference * dist(best)) {
          best = g;
        }
      }
    }
    bool ambiguous = false;
    for (size_t g : group) {
      if (g == best) continue;
      const DetectedBall& o = refined[g].ball;
      if (o.confidence >= refined[best].ball.confidence - kAmbiguityMargin &&
          !SameOutline(o.ellipse, refined[best].ball.ellipse, kSameRim) && !opt.hint) {
        ambiguous = true;
      }
    }
    if (refined[best].ball.confidence >= threshold && !ambiguous) {
      kept.push_back(refined[best].ball);
    } else {
      alternatives.push_back(refined[best].ball);
    }
    for (size_t g : group) {
      if (g != best) alternatives.push_back(refined[g].ball);
    }
  }
  std::stable_sort(kept.begin(), kept.end(), [](const DetectedBall& a, const DetectedBall& b) {
    if (a.is_chrome != b.is_chrome) return a.is_chrome;
    return a.confidence > b.confidence;
  });
  if (static_cast<int>(kept.size()) > opt.max_balls) kept.resize(opt.max_balls);
  std::stable_sort(
      alternatives.begin(), alternatives.end(),
      [](const DetectedBall& a, const DetectedBall& b) { return a.confidence > b.confidence; });
  if (alternatives.size() > kMaxAlternatives) alternatives.resize(kMaxAlternatives);
  result->balls = std::move(kept);
  result->alternatives = std::move(alternatives);
}

}  // namespace

DetectResult RunDetection(const Image& photo, const DetectOptions& options, DetectTrace* trace,
                          const std::vector<DetectedBall>& to_judge, std::vector<double>* judged,
                          std::vector<bool>* judged_wall_edge) {
  const auto t_start = std::chrono::steady_clock::now();
  DetectResult result;
  result.image_width = photo.width;
  result.image_height = photo.height;
  const int threads = WorkerThreads(options);

  auto t0 = std::chrono::steady_clock::now();
  Pyramid pyr = BuildPyramid(photo, options.coarse_size_px, threads);
  const PhotoLuma photo_luma(photo);
  pyr.photo_noise = EstimateNoiseSigma(photo_luma);
  result.noise_sigma = pyr.photo_noise;
  pyr.clip_value = ClipValue(photo);
  result.timings.pyramid_ms = MsSince(t0);

  t0 = std::chrono::steady_clock::now();
  std::vector<Candidate> cands =
      FindCandidates(pyr, options, std::max(photo.width, photo.height), threads);
  result.num_candidates = static_cast<int>(cands.size());
  result.timings.candidates_ms = MsSince(t0);

  t0 = std::chrono::steady_clock::now();
  std::vector<Candidate> plain;
  std::vector<CoarseBall> hinted;
  for (Candidate& c : cands) {
    c.bounded_moves = true;
    if (!c.hinted) {
      plain.push_back(c);
    } else if (std::optional<CoarseBall> b = CoarseStage(pyr, c, options, &result.timings)) {
      hinted.push_back(std::move(*b));
    }
  }
  std::vector<CoarseBall> outlines = ProposeOutlines(pyr, plain, options, threads, &result.timings);
  for (CoarseBall& b : hinted) outlines.push_back(std::move(b));
  std::vector<Scored> pool;
  for (CoarseBall& b : outlines) {
    const Ellipse& e = b.ellipse;
    if (!InsideRegion(options, e.center_px) ||
        !AgreesWithHint(options, e.center_px, e.EquivalentRadius())) {
      continue;
    }
    pool.push_back({std::move(b), 0.0});
  }
  std::vector<OutlineFeatures> coarse_features(pool.size());
  auto score_pool = [&](size_t from) {
    coarse_features.resize(pool.size());
    ParallelFor(pool.size() - from, threads, [&](size_t b, size_t e) {
      for (size_t i = from + b; i < from + e; ++i) {
        coarse_features[i] = CoarseFeatures(pyr, photo, pool[i].coarse);
        pool[i].score = CoarseScore(coarse_features[i]);
      }
    });
  };
  score_pool(0);
  AddEnclosingOutlines(pyr, options, threads, &pool, &result.timings);
  score_pool(coarse_features.size());
  if (trace) {
    for (size_t i = 0; i < pool.size(); ++i) {
      trace->coarse.push_back(
          {pool[i].coarse.ellipse, coarse_features[i], pool[i].score, pool[i].coarse.cand.hinted});
    }
  }
  result.timings.coarse_ms = MsSince(t0);

  t0 = std::chrono::steady_clock::now();
  const size_t limit = static_cast<size_t>(kRefinePerBall * options.max_balls + kRefineExtra);
  const std::vector<const Scored*> chosen = ChooseToRefine(pool, limit);
  DetectOptions ungated = options;
  ungated.min_confidence = 0.0;  // the verdict comes after the refinement
  ungated.threads = 1;           // the outlines are refined in parallel instead
  std::vector<std::optional<DetectedBall>> balls(chosen.size());
  std::vector<DetectTimings> tm(chosen.size());
  std::vector<int> blur_estimates(chosen.size(), 0);
  std::vector<OutlineFeatures> ball_features(chosen.size());
  ParallelFor(chosen.size(), threads, [&](size_t b, size_t e) {
    for (size_t i = b; i < e; ++i) {
      balls[i] =
          RefineCandidate(photo_luma, pyr, chosen[i]->coarse, ungated, &tm[i], &blur_estimates[i]);
      if (!balls[i]) continue;
      DetectedBall& ball = *balls[i];
      if (!InsideRegion(options, ball.ellipse.center_px) ||
          !AgreesWithHint(options, ball.ellipse.center_px, ball.equivalent_radius_px) ||
          ball.equivalent_radius_px < 0.8 * options.min_radius_px ||
          (options.max_radius_px > 0.0 &&
           ball.equivalent_radius_px > 1.25 * options.max_radius_px)) {
        balls[i].reset();
        continue;
      }
      const double detail = ReflectedDetail(pyr, ball.ellipse);
      ball.chrome_score = detail / (detail + kChromeHalfDetail);
      ball.is_chrome = ball.chrome_score >= kChromeThreshold;
      ball_features[i] = BallFeatures(pyr, photo, ball);
      ball.confidence = BallScore(ball_features[i]);
      ball.wall_reflection_edge = WallReflectionEdge(ball_features[i], ball.equivalent_radius_px);
    }
  });
  std::vector<Refined> refined;
  for (size_t i = 0; i < chosen.size(); ++i) {
    result.timings.edges_ms += tm[i].edges_ms;
    result.timings.fit_ms += tm[i].fit_ms;
    result.num_blur_estimates += blur_estimates[i];
    if (!balls[i]) continue;
    if (trace) {
      trace->refined.push_back({balls[i]->ellipse, ball_features[i], balls[i]->confidence,
                                chosen[i]->coarse.cand.hinted});
    }
    refined.push_back({std::move(*balls[i]), chosen[i]->coarse.cand.hinted});
  }
  result.timings.fine_ms = MsSince(t0);

  t0 = std::chrono::steady_clock::now();
  if (judged) judged->clear();
  if (judged_wall_edge) judged_wall_edge->clear();
  for (const DetectedBall& b : to_judge) {
    const OutlineFeatures f = BallFeatures(pyr, photo, b);
    const double p = BallScore(f);
    if (judged) judged->push_back(p);
    if (judged_wall_edge)
      judged_wall_edge->push_back(WallReflectionEdge(f, b.equivalent_radius_px));
    if (trace) trace->judged.push_back({b.ellipse, f, p, false});
  }
  Decide(std::move(refined), options, &result);
  result.timings.rank_ms = MsSince(t0);
  result.timings.total_ms = MsSince(t_start);
  return result;
}

std::vector<double> JudgeOutlines(const Image& photo, const DetectOptions& options,
                                  const std::vector<DetectedBall>& balls,
                                  std::vector<OutlineFeatures>* features) {
  Pyramid pyr = BuildPyramid(photo, options.coarse_size_px, WorkerThreads(options));
  pyr.photo_noise = EstimateNoiseSigma(PhotoLuma(photo));
  pyr.clip_value = ClipValue(photo);
  std::vector<double> out;
  if (features) features->clear();
  for (const DetectedBall& b : balls) {
    const OutlineFeatures f = BallFeatures(pyr, photo, b);
    out.push_back(BallScore(f));
    if (features) features->push_back(f);
  }
  return out;
}

}  // namespace mb::detect_internal
