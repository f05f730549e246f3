#include "capture/internal/score.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "capture/internal/verify.h"

namespace mb::detect_internal {

const std::array<const char*, kNumFeatures> kFeatureNames = {"support",
                                                             "outer_support",
                                                             "inner_support",
                                                             "chance_support",
                                                             "dominance",
                                                             "log_step",
                                                             "concentric_in",
                                                             "concentric_out",
                                                             "detail_ratio",
                                                             "texture_change",
                                                             "chrome",
                                                             "in_frame",
                                                             "log_axis_ratio",
                                                             "log_radius",
                                                             "shape_misfit",
                                                             "saturation_diff",
                                                             "saturation_in",
                                                             "range_diff",
                                                             "visible",
                                                             "log_rms",
                                                             "abs_texture_change",
                                                             "abs_detail_ratio",
                                                             "concentric_gain",
                                                             "log_chroma_spread_in",
                                                             "log_chroma_spread_ratio",
                                                             "surround_texture",
                                                             "surround_spread"};

namespace {

// Logistic weights: bias first, then one per feature (kFeatureNames order).
// Fitted by tests/povray/fit_score.py on the POV-Ray training set (seed
// 1001) and the small CI set; see docs/detect.md.
constexpr std::array<double, kNumFeatures + 1> kCoarseWeights = {
    -13.7875, 8.40275,  -0.538124, 4.11355,   -9.24844,  6.01977, -0.74494,
    0.576804, 0.198266, 0.351915,  -0.467858, 4.96895,   5.44689, -5.27682,
    1.0137,   -19.5725, -0.649581, -1.71448,  0.10261,   0,       0,
    0.307054, 0.347726, 0.362394,  1.73556,   -0.310186, 0,       0};
// The ball model is fitted on the refined outlines of both paths (the
// classic path's outlines are the ones it must judge), on POV-Ray's training
// set, the negatives and the even half of the project's own renders, with
// log_step left out: a brightness step at the rim is a property of the
// scene (a dark wall behind a chrome ball, none before a perfect mirror in
// its environment), not of a ball, and one renderer's balls taught the
// model to distrust it.
constexpr std::array<double, kNumFeatures + 1> kBallWeights = {
    -1.21149,  6.36045,   -5.59115,  3.92742,  -4.62106,  3.3982,   0,
    0.29579,   -0.189666, -0.198462, 0.23653,  -2.44761,  0.871103, -1.19062,
    0.816113,  -31.1378,  -2.21165,  -1.26691, -0.786491, 4.61806,  0.22461,
    -0.447793, 0.380316,  0.338168,  2.37754,  -0.591601, 0,        0};

double Logistic(const std::array<double, kNumFeatures + 1>& w, const OutlineFeatures& f) {
  double z = w[0];
  for (int i = 0; i < kNumFeatures; ++i) z += w[i + 1] * f.v[i];
  return 1.0 / (1.0 + std::exp(-std::clamp(z, -40.0, 40.0)));
}

// Physics-and-shape features shared by coarse and refined outlines.
void SharedFeatures(const Pyramid& pyr, const Image& photo, const Ellipse& e, OutlineFeatures* f) {
  const OutlineEvidence ev = MeasureOutline(pyr, e);
  const ColourEvidence col = MeasureColour(photo, e);
  const double detail = ReflectedDetail(pyr, e);
  const double r = e.EquivalentRadius();
  const double diag = std::hypot(photo.width, photo.height);
  const Eigen::Vector2d centre(0.5 * (photo.width - 1), 0.5 * (photo.height - 1));
  const Eigen::Vector2d d = e.center_px - centre;
  const double q = e.semi_major_px / std::max(e.semi_minor_px, 1e-9);
  double misalign = 0.0;
  if (d.norm() > 1e-6 * diag) {
    const double th = e.angle_deg * M_PI / 180.0;
    const Eigen::Vector2d u(std::cos(th), std::sin(th));
    misalign = std::abs(u.x() * d.y() - u.y() * d.x()) / d.norm();
  }
  f->v = {ev.support,
          ev.outer_support,
          ev.inner_support,
          ev.chance_support,
          0.0,
          std::log(ev.step + 0.1),
          ev.concentric_in,
          ev.concentric_out,
          ev.detail_ratio,
          ev.texture_change,
          detail / (detail + kChromeHalfDetail),
          ev.in_frame,
          std::log(q),
          std::log(std::max(r / diag, 1e-4)),
          std::log(q) * misalign,
          col.saturation_in - col.saturation_out,
          col.saturation_in,
          col.range_in - col.range_out,
          0.0,
          0.0,
          std::abs(ev.texture_change),
          std::abs(ev.detail_ratio),
          ev.concentric_in - ev.concentric_out,
          std::log(col.chroma_spread_in + 1e-3),
          std::log((col.chroma_spread_in + 1e-3) / (col.chroma_spread_out + 1e-3)),
          ev.surround_texture,
          ev.surround_spread};
}

}  // namespace

bool WallReflectionEdge(const OutlineFeatures& f, double radius_px) {
  if (radius_px < kMinWallEdgeRadiusPx) return false;
  constexpr int kConcentricIn = 6, kTextureChange = 9;  // kFeatureNames
  return f.v[kNumFeatures - 2] < kPlainTexture && f.v[kNumFeatures - 1] < kPlainSpread &&
         f.v[kTextureChange] > kInsideTexture && f.v[kConcentricIn] < kMaxConcentric;
}

OutlineFeatures CoarseFeatures(const Pyramid& pyr, const Image& photo, const CoarseBall& b) {
  OutlineFeatures f;
  SharedFeatures(pyr, photo, b.ellipse, &f);
  f.v[4] = b.dominance;
  return f;
}

OutlineFeatures BallFeatures(const Pyramid& pyr, const Image& photo, const DetectedBall& b) {
  OutlineFeatures f;
  SharedFeatures(pyr, photo, b.ellipse, &f);
  f.v[4] = b.edge_dominance;
  f.v[18] = b.visible_fraction;
  f.v[19] = std::log((b.rms_px + 0.05) / (0.5 + 0.003 * b.equivalent_radius_px));
  return f;
}

double CoarseScore(const OutlineFeatures& f) { return Logistic(kCoarseWeights, f); }
double BallScore(const OutlineFeatures& f) { return Logistic(kBallWeights, f); }

std::string FeaturesToString(const OutlineFeatures& f) {
  std::ostringstream os;
  for (int i = 0; i < kNumFeatures; ++i) os << (i ? "\t" : "") << f.v[i];
  return os.str();
}

}  // namespace mb::detect_internal
