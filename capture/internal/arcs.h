#pragma once
// Circle proposals from arcs of edge chains (capture/detect.h, stage 2);
// internal.
//
// Canny edges of a level are linked into chains, the chains split into arcs
// that a circle fits to within a pixel, and the arcs grouped by the circle
// they lie on: a ball's outline gives arcs of one circle wherever its rim
// has contrast, however broken (a stand, a rim that fades where it reflects
// what lies behind it, the frame), while texture's arcs scatter. Every group
// whose arcs cover enough of its in-frame circumference is a candidate.

#include <vector>

#include "capture/detect_candidates.h"
#include "capture/detect_edges.h"

namespace mb::detect_internal {

struct ArcSearch {
  double min_radius_px = 5.0;    // level px
  double max_radius_px = 100.0;  // level px
  // Canny's hysteresis thresholds on the step of the level's values across
  // an edge (value units, e.g. 0.02 = 2 % of white on encoded luminance).
  double low_step = 0.02;
  double high_step = 0.04;
  int max_candidates = 12;
  double min_coverage = 0.12;  // fraction of the in-frame circumference
};

// Candidates (level px), best first by coverage * sqrt(in-frame fraction).
std::vector<CircleCandidate> FindArcCircles(const LumaPlane& plane, const ArcSearch& search);

}  // namespace mb::detect_internal
