#pragma once
// Coarse circle candidates by gradient voting; internal to the detector
// (capture/detect.h), exposed for its tests.
//
// Each edge pixel (thinned gradient maxima) votes along its gradient line, on
// both sides, for the centres of circles through it with radii in
// [min_radius, max_radius]: a ball's outline, whatever its polarity and even
// where it is cut by the frame or a stand, makes its centre a peak. Each peak
// gets radii from the histogram of distances of the edge pixels whose gradient
// points at it, scored by the fraction of the in-frame circumference they
// cover, and is refined by a least-squares circle through those pixels.

#include <vector>

#include <Eigen/Core>

namespace mb::detect_internal {

struct CircleCandidate {
  Eigen::Vector2d center_px = Eigen::Vector2d::Zero();  // level px
  double radius_px = 0.0;                               // level px
  double coverage = 0.0;  // fraction of the in-frame circumference with edge pixels, [0, 1]
  double in_frame = 0.0;  // fraction of the circumference inside the frame, [0, 1]
  // (coverage - the coverage texture gives 4 px off the radius) * sqrt(in_frame)
  double score = 0.0;
};

struct CandidateSearch {
  double min_radius_px = 4.0;    // level px
  double max_radius_px = 256.0;  // level px
  // Minimum gradient magnitude of an edge pixel (value units per px), e.g. a
  // multiple of the noise; edge pixels are also limited to the strongest
  // max_edge_pixels.
  double min_gradient = 0.0;
  int max_edge_pixels = 40000;
  int max_peaks = 60;       // accumulator peaks examined
  int max_candidates = 24;  // returned, best score first
  double min_coverage = 0.2;
};

// `values` is a w x h row-major image (any monotonic encoding of luminance;
// sRGB-encoded values in [0, 1] work best).
std::vector<CircleCandidate> FindCircleCandidates(const std::vector<float>& values, int w, int h,
                                                  const CandidateSearch& search);

}  // namespace mb::detect_internal
