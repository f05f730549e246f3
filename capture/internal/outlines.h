#pragma once
// From candidate circles to the pool of coarse outlines the verification
// judges (capture/detect.h, stages 2 and 3); internal.

#include <vector>

#include "capture/detect.h"
#include "capture/internal/pyramid.h"
#include "capture/internal/refine.h"

namespace mb::detect_internal {

// Every coarse outline the candidates lead to (CoarseHypotheses of each
// candidate, on `threads` threads), without near-duplicates (centre and
// equivalent radius within kSamePoolOutline of the radius; the better
// supported is kept). Deterministic for any thread count.
std::vector<CoarseBall> ProposeOutlines(const Pyramid& pyr, const std::vector<Candidate>& cands,
                                        const DetectOptions& opt, int threads,
                                        DetectTimings* timings);

// True if two outlines are one within `tol` of the smaller radius (centre
// and equivalent radius).
bool SameOutline(const Ellipse& a, const Ellipse& b, double tol);

}  // namespace mb::detect_internal
