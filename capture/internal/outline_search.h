#pragma once
// The outlines near a candidate circle (capture/detect.h, stage 3); internal.
//
// Along rays from the candidate's centre, every edge between inner and outer
// times its radius, on luminance and on the texture channel, is a possible
// outline point. Circles through three of them on rays far apart and
// ellipses through five are scored by the number of rays with an edge on
// them; the best distinct ones are refined by a robust fit to their
// supporting edges. A ball's outline is the closed curve with an edge on
// nearly every ray where its rim has contrast or ends a texture; the
// concentric rings inside a mirror ball, the boundary of a wall's
// reflection in it, a stand and texture have fewer, or are judged later
// (internal/verify.h): this returns the alternatives, not a choice. Ellipses
// reach the elongated outlines of balls far off the optical axis (axis
// ratio 1 / cos(off-axis angle), 1.22 at 35 degrees), which a circle
// misses by a tenth of the radius.

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "capture/detect_edges.h"
#include "capture/internal/pyramid.h"
#include "core/outline.h"

namespace mb::detect_internal {

struct OutlineSearch {
  double inner = 0.65;  // radial range searched, times the candidate's radius
  double outer = 1.4;
  double max_center_offset = 0.35;  // times the radius
  double max_axis_ratio = 1.6;
  int num_rays = 256;
  int peaks_per_ray = 4;  // per channel, the strongest
  double sigma_px = 1.0;  // Gaussian smoothing along the rays
  double step_px = 0.5;   // sample spacing along the rays
  int circle_hypotheses = 500;
  int ellipse_hypotheses = 700;
  // An edge supports an outline within the larger of these (px; fraction
  // of the radius).
  double tolerance_px = 1.0;
  double tolerance_rel = 0.012;
  int max_outlines = 5;
  double min_support_ratio = 0.35;  // of the best outline's support
  uint32_t seed = 1;
};

// One channel to search: a sampler and the least |derivative| of an edge.
// With `structure`, the channel is instead the anisotropy along the ray,
// log((tangential + floor) / (radial + floor)) / 4 of the structure
// tensor's gradient energies (floor `anisotropy_floor`): strongly negative
// where the image is concentric with the candidate (the radially compressed
// reflection inside a mirror ball's rim, even where it has no brightness
// step and the same texture energy as the wall it reflects), about 0 on
// isotropic texture; `sampler` then only tells the frame.
struct EdgeChannel {
  const LumaSampler* sampler = nullptr;
  double min_strength = 0.0;
  const StructureTensor* structure = nullptr;
  double anisotropy_floor = 0.0;
};

struct OutlineHypothesis {
  Ellipse ellipse;        // level px
  double support = 0.0;   // fraction of the in-frame rays with an edge on it
  double in_frame = 0.0;  // fraction of the rays whose outline point is in the frame
  int rays = 0;           // rays with an edge on it
};

// Best supported first; empty if fewer than 8 rays have edges.
std::vector<OutlineHypothesis> FindOutlines(const std::vector<EdgeChannel>& channels,
                                            const Eigen::Vector2d& center_px, double radius_px,
                                            const OutlineSearch& search);

}  // namespace mb::detect_internal
