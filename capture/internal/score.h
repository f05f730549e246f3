#pragma once
// The verification's verdict on an outline (capture/detect.h, stage
// "verification"): the physical evidence of internal/verify.h, the fit's own
// quality and the shape, combined by a logistic model into the probability
// that the outline is a mirror ball's rim (within 2 % of its radius).
// The models' weights are fitted on renders by POV-Ray and by this
// project's renderer (tests/povray/fit_score.py, docs/detect.md), never on
// the sets they are measured on.

#include <array>
#include <string>

#include "capture/detect.h"
#include "capture/internal/pyramid.h"
#include "capture/internal/refine.h"

namespace mb::detect_internal {

inline constexpr int kNumFeatures = 25;
extern const std::array<const char*, kNumFeatures> kFeatureNames;

struct OutlineFeatures {
  std::array<double, kNumFeatures> v{};
};

// Features of a coarse outline (the photo-level ones, which only a refined
// outline has, are 0).
OutlineFeatures CoarseFeatures(const Pyramid& pyr, const Image& photo, const CoarseBall& b);
// Features of a refined outline.
OutlineFeatures BallFeatures(const Pyramid& pyr, const Image& photo, const DetectedBall& b);

// Probability that a coarse outline leads to a ball's rim (it ranks the
// outlines to refine), and that a refined one is a ball's rim.
double CoarseScore(const OutlineFeatures& f);
double BallScore(const OutlineFeatures& f);

// The features as "name=value" pairs, for traces.
std::string FeaturesToString(const OutlineFeatures& f);

}  // namespace mb::detect_internal
