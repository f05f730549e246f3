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
#include "capture/internal/proposals.h"
#include "capture/internal/pyramid.h"
#include "capture/internal/refine.h"
#include "core/check.h"
#include "core/error.h"

namespace mb {

using detect_internal::Candidate;
using detect_internal::ClipValue;
using detect_internal::CoarseBall;
using detect_internal::AgreesWithHint;
using detect_internal::InsideRegion;
using detect_internal::MsSince;
using detect_internal::ReflectedDetail;
using detect_internal::kChromeHalfDetail;
using detect_internal::kChromeThreshold;
using detect_internal::kHintConfidenceFactor;
using detect_internal::EdgeHit;
using detect_internal::LevelForRadius;
using detect_internal::Pyramid;
using detect_internal::ToLevel;
using detect_internal::ToPhoto;
using detect_internal::EllipseFitOptions;
using detect_internal::EllipseFitResult;
using detect_internal::LumaPlane;
using detect_internal::LumaSampler;
using detect_internal::PhotoLuma;
using detect_internal::ProfileSearch;

namespace {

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
  Pyramid pyr = detect_internal::BuildPyramid(photo, options.coarse_size_px, threads);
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
