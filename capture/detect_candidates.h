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

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "capture/detect_edges.h"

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

// The outline of a ball near a rough candidate circle, by consensus: along
// rays from the candidate's centre, every edge (a local maximum of the
// derivative of the Gaussian-smoothed profile) between inner and outer times
// its radius is a possible outline point; circles through three of them on
// rays far apart are scored by the number of rays with an edge within the
// tolerance, and the best is refined by a robust fit to its supporting edges.
// A ball's outline is the one closed curve that has an edge on nearly every
// ray; the concentric rings inside a mirror ball (the rim of a reflected
// room, the ball's own flange), the stand and texture have fewer. This copes
// with candidates whose centre is off by a tenth of the radius and whose
// radius by a quarter, which a local search along normals does not.
struct ConsensusSearch {
  double inner = 0.65;  // radial search range, times the candidate radius
  double outer = 1.35;
  double sigma_px = 1.0;      // Gaussian smoothing along the rays (level px)
  double step_px = 0.5;       // sample spacing along the rays (level px)
  double min_strength = 0.0;  // minimum |derivative| (value per px) of an edge
  int num_rays = 360;
  int peaks_per_ray = 4;  // the strongest edges kept on each ray
  int hypotheses = 600;   // circles tried
  uint32_t seed = 1;      // of the deterministic hypothesis sampler
  // Distance (level px) within which an edge supports a circle: the larger
  // of this and tolerance_rel times the radius.
  double tolerance_px = 1.0;
  double tolerance_rel = 0.01;
  // Centres searched within this many radii of the given one: in
  // FindHintedCircle, and in FindConsensusCircle when the search lies
  // outside the given circle (inner >= 1; else within 1 - inner radii).
  // FindHintedCircle only: the standard deviation (radii) of the Gaussian
  // prior on the distance of a circle's centre and radius from the given ones.
  double max_center_offset = 0.1;
  double hint_sigma = 0.03;
};

struct ConsensusCircle {
  bool ok = false;
  Eigen::Vector2d center_px = Eigen::Vector2d::Zero();  // level px
  double radius_px = 0.0;                               // level px
  // Fraction of the in-frame rays with an edge on the circle, [0, 1].
  double support = 0.0;
  // Fraction of the rays whose candidate-circle point lies inside the frame.
  double in_frame = 0.0;
};

ConsensusCircle FindConsensusCircle(const LumaSampler& luma, const Eigen::Vector2d& center_px,
                                    double radius_px, const ConsensusSearch& search);

// All the distinct consensus circles with at least min_ratio of the best
// one's support (at most max_circles, best supported first), each refined
// like FindConsensusCircle's choice: the concentric alternatives (a ball's
// rim and the rings reflected inside it, or a wall's reflection beside it)
// for a later judge.
std::vector<ConsensusCircle> FindConsensusCircles(const LumaSampler& luma,
                                                  const Eigen::Vector2d& center_px,
                                                  double radius_px, const ConsensusSearch& search,
                                                  double min_ratio, int max_circles);

// The outline the user pointed at (a hint): the same edges along rays, but
// every circle with its centre within max_center_offset radii of the given
// one and its radius within [inner, outer] times the given one is scored (a
// grid of one tolerance) by its support times a Gaussian of its distance from
// the given circle (hint_sigma), and the best is refined. Unlike
// FindConsensusCircle it finds a weak outline next to a stronger concentric
// ring (a dome mirror's rim inside its flange, beside the bright reflection
// of a ring of lamps) as long as the given radius is closer to it.
ConsensusCircle FindHintedCircle(const LumaSampler& luma, const Eigen::Vector2d& center_px,
                                 double radius_px, const ConsensusSearch& search);

}  // namespace mb::detect_internal
