#pragma once
// Circle proposals for the detector (capture/detect.h, stage 2); internal.
//
// Gradient-based circle voting (detect_candidates.h) on the pyramid's
// levels: the coarsest for large balls, finer ones for balls too small to
// show there; each level's few most significant candidates go on whatever
// the other levels found. With a hint, the hint itself is a candidate.

#include <vector>

#include <Eigen/Core>

#include "capture/detect.h"
#include "capture/internal/pyramid.h"

namespace mb::detect_internal {

struct Candidate {
  Eigen::Vector2d center_px = Eigen::Vector2d::Zero();
  double radius_px = 0.0;
  double score = 0.0;
  int level = 0;           // pyramid level it was found on (where refinement starts)
  bool quota = false;      // one of its level's best few
  bool hinted = false;     // the user's hint (DetectOptions::hint)
  bool enclosing = false;  // an outline enclosing this circle is sought
  // Refinement passes that move the outline by more than a few search
  // windows are not taken (the verified path; internal/refine.h).
  bool bounded_moves = false;
};

// True if the centre lies in the options' region (or there is none).
bool InsideRegion(const DetectOptions& opt, const Eigen::Vector2d& c);
// True if the circle agrees with the options' hint (or there is none):
// centre within half the hinted radius, radius within a factor 1.5.
bool AgreesWithHint(const DetectOptions& opt, const Eigen::Vector2d& c, double r);

// The candidates, best score first (photo px).
std::vector<Candidate> FindCandidates(const Pyramid& pyr, const DetectOptions& opt,
                                      int photo_long_side, int threads);

}  // namespace mb::detect_internal
