#pragma once
// Refining a candidate into an outline (capture/detect.h, stages 3 and 4);
// internal.
//
// CoarseStage: on a level where the candidate has about 100 px of radius,
// the consensus outline (detect_candidates.h) and a few refine -> fit passes
// that let it grow into an ellipse. RefineCandidate: one pass on each finer
// level, then passes on the photo's own pixels in linear luminance, the
// last with the rim model (detect_edges.h) and the photo's estimated blur.
// Each pass samples profiles along the outline's normals, locates the
// outermost strong edge on each, and fits an ellipse robustly
// (detect_ellipse_fit.h); a circle when the ellipse's extra parameters do
// not pay for themselves.

#include <chrono>
#include <optional>
#include <vector>

#include "capture/detect.h"
#include "capture/detect_edges.h"
#include "capture/internal/proposals.h"
#include "capture/internal/pyramid.h"

namespace mb::detect_internal {

// The outline found at the hint is reported if its confidence is at least
// this fraction of min_confidence: the hint is evidence of its own, and a
// dome's rim beside the stronger edges of its flange has little dominance.
constexpr double kHintConfidenceFactor = 0.5;
// Chrome score: the reflected detail (ReflectedDetail, encoded units) that
// maps to 0.5; detail d gives d / (d + kChromeHalfDetail).
constexpr double kChromeHalfDetail = 0.05;
constexpr double kChromeThreshold = 0.5;

// DetectOptions::threads, 0 meaning 2 (this project's target machine).
inline int WorkerThreads(const DetectOptions& opt) { return opt.threads > 0 ? opt.threads : 2; }
double MsSince(std::chrono::steady_clock::time_point t0);
double MedianOf(std::vector<double> v);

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
                                      const DetectOptions& opt, DetectTimings* timings);

// Every outline a candidate may lead to (photo px): the distinct consensus
// circles on luminance and on the texture channel, on the level where the
// candidate has about 96 px of radius, each after a few passes on that
// level. With `enclosing`, circles 1.04 to 1.6 times the candidate's radius.
std::vector<CoarseBall> CoarseHypotheses(const Pyramid& pyr, const Candidate& cand,
                                         const DetectOptions& opt, bool enclosing,
                                         DetectTimings* timings);

// The candidate refined down to the photo's pixels; nullopt if it fails on
// the way or cannot reach opt.min_confidence (times kHintConfidenceFactor
// for a hinted one). *blur_estimates counts the costly blur estimates.
std::optional<DetectedBall> RefineCandidate(const PhotoLuma& photo_luma, const Pyramid& pyr,
                                            const CoarseBall& coarse, const DetectOptions& opt,
                                            DetectTimings* timings, int* blur_estimates);

// The fraction of in-frame normals whose strongest edge nearby lies on the
// outline (see refine.cc); blur_px the photo's blur if known.
double EdgeDominance(const Pyramid& pyr, const Ellipse& photo_ellipse, DetectTimings* timings,
                     double blur_px = 0.0);

// Reflected detail inside the outline (encoded units, see refine.cc).
double ReflectedDetail(const Pyramid& pyr, const Ellipse& e);

}  // namespace mb::detect_internal
