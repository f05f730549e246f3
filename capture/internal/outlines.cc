#include "capture/internal/outlines.h"

#include <algorithm>
#include <cmath>

namespace mb::detect_internal {
namespace {

// Pool outlines this close (fraction of the smaller radius) are one.
constexpr double kSamePoolOutline = 0.02;

}  // namespace

bool SameOutline(const Ellipse& a, const Ellipse& b, double tol) {
  const double r = std::min(a.EquivalentRadius(), b.EquivalentRadius());
  return (a.center_px - b.center_px).norm() <= tol * r &&
         std::abs(a.EquivalentRadius() - b.EquivalentRadius()) <= tol * r;
}

std::vector<CoarseBall> ProposeOutlines(const Pyramid& pyr, const std::vector<Candidate>& cands,
                                        const DetectOptions& opt, int threads,
                                        DetectTimings* timings) {
  std::vector<std::vector<CoarseBall>> per(cands.size());
  std::vector<DetectTimings> tm(cands.size());
  ParallelFor(cands.size(), threads, [&](size_t b, size_t e) {
    for (size_t i = b; i < e; ++i) per[i] = CoarseHypotheses(pyr, cands[i], opt, false, &tm[i]);
  });
  std::vector<CoarseBall> all;
  for (size_t i = 0; i < cands.size(); ++i) {
    timings->edges_ms += tm[i].edges_ms;
    timings->fit_ms += tm[i].fit_ms;
    for (CoarseBall& b : per[i]) all.push_back(std::move(b));
  }
  // Best supported first (stable: candidates' order breaks ties), then
  // without near-duplicates.
  std::stable_sort(all.begin(), all.end(),
                   [](const CoarseBall& a, const CoarseBall& b) { return a.score > b.score; });
  std::vector<CoarseBall> kept;
  for (CoarseBall& b : all) {
    const bool dup = std::any_of(kept.begin(), kept.end(), [&](const CoarseBall& k) {
      return SameOutline(k.ellipse, b.ellipse, kSamePoolOutline);
    });
    if (!dup) kept.push_back(std::move(b));
  }
  return kept;
}

}  // namespace mb::detect_internal
