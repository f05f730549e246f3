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

inline constexpr int kNumFeatures = 27;
extern const std::array<const char*, kNumFeatures> kFeatureNames;

struct OutlineFeatures {
  std::array<double, kNumFeatures> v{};
};

// Features of a coarse outline (the photo-level ones, which only a refined
// outline has, are 0).
OutlineFeatures CoarseFeatures(const Pyramid& pyr, const Image& photo, const CoarseBall& b);
// Features of a refined outline.
OutlineFeatures BallFeatures(const Pyramid& pyr, const Image& photo, const DetectedBall& b);

// The edge of a plain wall's reflection (DetectedBall::wall_reflection_edge):
// featureless surroundings, their texture (OutlineEvidence::surround_texture)
// under kPlainTexture and their spread of brightness around the outline
// (surround_spread) under kPlainSpread, with texture just inside
// (texture_change, the log of the tangential energy inside over outside)
// above kInsideTexture that is not concentric (concentric_in, the log of
// its radial over its tangential energy, under kMaxConcentric). A rim shows
// what lies behind the ball compressed radially without bound, so its
// inside is concentric; the edge of a wall's reflection at r cos(beta / 2)
// is compressed about 1.4 times (at 0.71 r). Chosen on the POV-Ray training
// renders (docs/detect.md): the edges of plain backdrops' reflections have
// texture_change 1.5 to 6 (17 of 25 above 2.5) and concentric_in -0.6 to
// 1.0; rims before a white wall or a patch of sky, texture_change under 1,
// or concentric inside. A ball reflecting a smooth sky before a black card
// has 1.8 (the project's own renders with a constant background): the
// threshold keeps clear of it.
inline constexpr double kPlainTexture = 0.05;
inline constexpr double kPlainSpread = 0.03;
inline constexpr double kInsideTexture = 2.5;
inline constexpr double kMaxConcentric = 1.2;
// Under this radius (photo px) the bands beside the outline are a few pixels
// wide, the one inside a sixth of the radius: not judged.
inline constexpr double kMinWallEdgeRadiusPx = 40.0;
bool WallReflectionEdge(const OutlineFeatures& f, double radius_px);

// Probability that a coarse outline leads to a ball's rim (it ranks the
// outlines to refine), and that a refined one is a ball's rim.
double CoarseScore(const OutlineFeatures& f);
double BallScore(const OutlineFeatures& f);

// The features as "name=value" pairs, for traces.
std::string FeaturesToString(const OutlineFeatures& f);

}  // namespace mb::detect_internal
