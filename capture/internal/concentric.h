#pragma once
// Circle proposals from concentric structure (capture/detect.h, stage 2);
// internal.
//
// Near its rim a mirror ball shows what lies behind it compressed radially
// without bound: the reflection there is a set of arcs concentric with the
// outline, whether or not the rim itself has a brightness step (a perfect
// mirror before its own environment has none). Every gradient pixel votes
// along its gradient line, both ways, for the centres of circles through it;
// a mirror ball's centre gathers votes from all those arcs and from the rim,
// texture's centres from a chance few. Each centre peak then gets radii: the
// circles around it best covered by radially oriented gradients, and the
// outer end of the zone where gradients are radial (where the compressed
// reflection gives way to the background).

#include <vector>

#include "capture/detect_candidates.h"
#include "capture/detect_edges.h"

namespace mb::detect_internal {

struct ConcentricSearch {
  double min_radius_px = 6.0;   // level px
  double max_radius_px = 48.0;  // level px
  double min_gradient = 0.01;   // |gradient| of a voting pixel (value per px)
  int max_centres = 10;         // centre peaks examined
  int radii_per_centre = 3;     // candidates per centre
};

// Candidates (level px), best first; CircleCandidate::score is the centre's
// concentric strength times the radius's coverage by radial gradients, and
// coverage the fraction of the circle with such gradients.
std::vector<CircleCandidate> FindConcentricCandidates(const LumaPlane& plane,
                                                      const ConcentricSearch& search);

}  // namespace mb::detect_internal
