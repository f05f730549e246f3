#include "calibrate/model_selection.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "core/error.h"
#include "core/math_util.h"

namespace mb {
namespace {

constexpr double kTruncation = 3.0;       // robust standard deviations
constexpr double kMinScalePx = 1e-3;      // floor of the robust scale
constexpr double kExifFocalSigma = 0.03;  // see the header
constexpr double kAssumedFocalSigma = 0.5;
constexpr double kPrincipalSigmaDiagonal = 0.015;
constexpr double kDistortionSigma = 0.1;
// Caps on the standard deviation of a fitted intrinsic (MaxSigma).
constexpr double kMaxFocalSigmaRel = 0.02;
constexpr double kMaxPrincipalSigmaDiagonal = 0.005;
constexpr double kMaxK1Sigma = 0.02;
constexpr double kMaxK2Sigma = 0.05;
// The pre-check rejects only parameters this many times worse than allowed
// (it is linearised at the current model, which can be biased: k1 assessed
// at a focal-only fit that absorbed k1 = -0.1 showed 1.3 times its fitted
// sigma, measured).
constexpr double kPreCheckSlack = 5.0;
// Iterations of the held-out fits: they start from the full-data solution
// and only compare the two models.
constexpr int kMaxFoldIterations = 25;
const char* const kOneOutlineVerdict =
    "needs outlines at several places in the frame (one outline cannot separate it from the "
    "focal length and from systematic edge errors)";
// With the focal length kept, one off-axis outline (an ellipse: five
// numbers) and the ball (axis and eps) plus the principal point are five
// unknowns: the point is "determined" by the ellipse's tilt alone, and any
// outline error moves it (ghosting, the stand: 300 to 1200 px off centre
// with sigmas of a few px on five real photos, issue 27).
const char* const kOneOutlinePrincipalVerdict =
    "needs outlines at several places in the frame (from one outline it would follow the "
    "ellipse's tilt alone, and with it every outline error: ghosting, the stand)";
// Iterations of the refits that estimate what a kept value costs.
constexpr int kMaxKeptCostIterations = 30;

enum Group { kGroupFocal, kGroupPrincipal, kGroupK1, kGroupK2 };
const char* const kGroupNames[] = {"focal", "principal", "k1", "k2"};

FreeIntrinsics With(FreeIntrinsics f, Group g) {
  switch (g) {
    case kGroupFocal:
      f.focal = true;
      break;
    case kGroupPrincipal:
      f.principal = true;
      break;
    case kGroupK1:
      f.k1 = true;
      break;
    case kGroupK2:
      f.k2 = true;
      break;
  }
  return f;
}

bool IsFitted(const FreeIntrinsics& f, int k) {
  switch (k) {
    case kFocal:
      return f.focal;
    case kCx:
    case kCy:
      return f.principal;
    case kK1:
      return f.k1;
    case kK2:
      return f.k2;
  }
  return false;
}

std::vector<int> GroupParams(Group g) {
  switch (g) {
    case kGroupFocal:
      return {kFocal};
    case kGroupPrincipal:
      return {kCx, kCy};
    case kGroupK1:
      return {kK1};
    case kGroupK2:
      return {kK2};
  }
  return {};
}

const char* ParamWords(int k) {
  switch (k) {
    case kFocal:
      return "the focal length";
    case kCx:
      return "the principal point (x)";
    case kCy:
      return "the principal point (y)";
    case kK1:
      return "the radial distortion k1";
    case kK2:
      return "the radial distortion k2";
  }
  return "?";
}

std::string Fixed(double v, int digits) {
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(digits);
  os << v;
  return os.str();
}

// Two significant digits, for uncertainties and small angles (whole numbers
// from 100 up).
std::string Sig(double v) {
  if (std::abs(v) >= 100.0) return Fixed(v, 0);
  std::ostringstream os;
  os.precision(2);
  os << v;
  return os.str();
}

// Sig(v), with more digits while it reads the same as Sig(other): "+-5.71,
// it would need +-5.69", not "+-5.7, it would need +-5.7".
std::string SigApart(double v, double other) {
  if (Sig(v) != Sig(other) || v == other) return Sig(v);
  for (int digits = 3; digits <= 6; ++digits) {
    std::ostringstream a, b;
    a.precision(digits);
    b.precision(digits);
    a << v;
    b << other;
    if (a.str() != b.str()) return a.str();
  }
  return Sig(v);
}

std::vector<OutlineCone> ConesOf(const CameraFitResult& fit) {
  std::vector<OutlineCone> cones;
  for (const BallFit& b : fit.balls) cones.push_back(b.cone);
  return cones;
}

struct Scales {
  std::vector<double> per_ball;
};

Scales ScalesOf(const CameraFitResult& fit) {
  Scales s;
  for (const BallFit& b : fit.balls) s.per_ball.push_back(std::max(b.robust_scale_px, kMinScalePx));
  return s;
}

double TruncatedCost(const std::vector<double>& residuals, double scale) {
  double sum = 0.0;
  for (double r : residuals) {
    const double z = std::isfinite(r) ? r / scale : kTruncation;
    sum += std::min(z * z, kTruncation * kTruncation);
  }
  return sum;
}

double Bic(const CameraFitResult& fit, const Scales& scales) {
  double cost = 0.0;
  for (size_t b = 0; b < fit.balls.size(); ++b) {
    cost += TruncatedCost(fit.balls[b].residuals_px, scales.per_ball[b]);
  }
  return cost + fit.num_params * std::log(static_cast<double>(fit.num_points));
}

// The edge points of each ball split by arc: fold[f][b] = points of ball b
// on the arcs of parity f (azimuth about the ball's axis).
std::array<std::vector<std::vector<Eigen::Vector2d>>, 2> SplitArcs(
    const Camera& camera, const std::vector<OutlineCone>& cones,
    const std::vector<std::vector<Eigen::Vector2d>>& edges, int arcs) {
  std::array<std::vector<std::vector<Eigen::Vector2d>>, 2> folds;
  folds[0].resize(edges.size());
  folds[1].resize(edges.size());
  for (size_t b = 0; b < edges.size(); ++b) {
    const MirrorBall ball(cones[b].axis_in_cam, cones[b].eps);
    for (const Eigen::Vector2d& px : edges[b]) {
      Eigen::Vector3d ray;
      if (!camera.RayFromPixel(px, &ray)) continue;
      const double phi = std::atan2(ray.dot(ball.e2()), ray.dot(ball.e1())) + M_PI;
      const int arc = std::min(arcs - 1, static_cast<int>(phi / (2.0 * M_PI) * arcs));
      folds[arc % 2][b].push_back(px);
    }
  }
  return folds;
}

// A model fitted on each fold of the arcs (parts[f] on folds[f]).
struct FoldFits {
  std::array<std::vector<std::vector<Eigen::Vector2d>>, 2> folds;
  std::array<CameraFitResult, 2> parts;
  bool ok = false;
};

FoldFits FitFolds(const CameraFitResult& full,
                  const std::array<std::vector<std::vector<Eigen::Vector2d>>, 2>& folds,
                  const ModelSelectionOptions& options) {
  FoldFits out;
  out.folds = folds;
  for (const auto& fold : folds) {
    for (const auto& points : fold) {
      if (points.size() < 10) return out;
    }
  }
  CameraFitOptions fold_fit = options.fit;
  fold_fit.max_iterations = std::min(options.fit.max_iterations, kMaxFoldIterations);
  for (int f = 0; f < 2; ++f) {
    out.parts[f] = FitCameraAndBalls(full.camera, full.free, folds[f], ConesOf(full), fold_fit);
    if (out.parts[f].balls.size() != full.balls.size()) return out;
  }
  out.ok = true;
  return out;
}

// The held-out cost: each fold's fit scored on the other fold. NaN when a
// fold was too small to fit.
double HeldOutCost(const FoldFits& fits, const Scales& scales) {
  if (!fits.ok) return std::numeric_limits<double>::quiet_NaN();
  double cost = 0.0;
  for (int f = 0; f < 2; ++f) {
    const CameraFitResult& part = fits.parts[f];
    for (size_t b = 0; b < part.balls.size(); ++b) {
      cost += TruncatedCost(ConeResidualsPx(part.camera, part.balls[b].cone, fits.folds[1 - f][b]),
                            scales.per_ball[b]);
    }
  }
  return cost;
}

// The largest direction change over all balls; `median_deg`, if given,
// receives the largest of the balls' medians.
double MaxChangeDeg(const CameraFitResult& a, const CameraFitResult& b, double rim_band_deg,
                    double* median_deg = nullptr) {
  double worst = 0.0, worst_median = 0.0;
  for (size_t i = 0; i < a.balls.size(); ++i) {
    double median = 0.0;
    worst = std::max(worst, MaxDirectionChangeDeg(a.camera, a.balls[i].cone, b.camera,
                                                  b.balls[i].cone, rim_band_deg, &median));
    worst_median = std::max(worst_median, median);
  }
  if (median_deg) *median_deg = worst_median;
  return worst;
}

// The prior sigma of each intrinsic (camera_fit.h order); 0 when given.
std::array<double, kNumFitIntrinsics> PriorSigmas(const IntrinsicsPrior& prior) {
  const double diag = std::hypot(prior.camera.width(), prior.camera.height());
  const double pp =
      prior.principal_sigma_px > 0 ? prior.principal_sigma_px : kPrincipalSigmaDiagonal * diag;
  return {prior.focal_given ? 0.0 : prior.focal_sigma_rel * prior.camera.fx(),
          prior.principal_given ? 0.0 : pp, prior.principal_given ? 0.0 : pp,
          prior.distortion_given ? 0.0 : prior.k1_sigma,
          prior.distortion_given ? 0.0 : prior.k2_sigma};
}

// The linearised covariance of `free` at a model's solution, with the noise
// of its best-fitting ball: the current model may not fit (it lacks the very
// parameter being assessed), and its residuals would inflate every sigma.
CameraFitResult PreCheck(const CameraFitResult& at, const FreeIntrinsics& free,
                         const std::vector<std::vector<Eigen::Vector2d>>& edges,
                         const CameraFitOptions& options) {
  CameraFitResult r = AssessCameraAndBalls(at.camera, free, edges, ConesOf(at), options);
  double noise = std::numeric_limits<double>::infinity();
  for (const BallFit& b : at.balls)
    noise = std::min(noise, std::max(b.robust_scale_px, kMinScalePx));
  if (r.covariance_ok && r.residual_sigma_px > noise) {
    for (double& s : r.sigma) s *= noise / r.residual_sigma_px;
  }
  return r;
}

// The largest standard deviation a fitted intrinsic may have, whatever its
// prior: a parameter known only roughly is fitted as much to systematic edge
// errors as to the geometry (a 0.5 px bump on 40 deg of a ball 3 deg off
// axis moved f by 30 %, measured).
double MaxSigma(int k, const Camera& camera) {
  switch (k) {
    case kFocal:
      return kMaxFocalSigmaRel * camera.fx();
    case kCx:
    case kCy:
      return kMaxPrincipalSigmaDiagonal * std::hypot(camera.width(), camera.height());
    case kK1:
      return kMaxK1Sigma;
    case kK2:
      return kMaxK2Sigma;
  }
  return 0.0;
}

// Whether a group is identifiable in `fit`; if not, why (in words).
// `slack` multiplies the allowed standard deviation (1 for the decision; a
// large factor for the cheap pre-check, which is linearised at the current
// model's solution and can be far off when that model is biased).
bool Identifiable(const CameraFitResult& fit, Group g, const IntrinsicsPrior& prior,
                  const ModelSelectionOptions& options, double slack, bool check_correlation,
                  std::string* why) {
  if (!fit.covariance_ok) {
    *why = "the fit's covariance could not be computed (the data do not determine it)";
    return false;
  }
  const auto prior_sigma = PriorSigmas(prior);
  for (int k : GroupParams(g)) {
    const double sigma = fit.sigma[k];
    // A given value has no prior sigma; a forced or re-checked fit compares
    // with the default uncertainty instead.
    double limit = prior_sigma[k] > 0 ? prior_sigma[k] : 0.0;
    if (limit == 0.0) {
      IntrinsicsPrior free_prior = prior;
      free_prior.focal_given = free_prior.principal_given = free_prior.distortion_given = false;
      limit = PriorSigmas(free_prior)[k];
    }
    limit = std::min(limit / options.min_gain, MaxSigma(k, fit.camera));
    if (!(sigma <= slack * limit)) {
      std::ostringstream os;
      const double need = slack * limit;
      // Beyond these the value means "not at all".
      if (k == kFocal) {
        const double rel = 100.0 * sigma / fit.camera.fx();
        const double need_rel = 100.0 * need / fit.camera.fx();
        os << "the data give it only to "
           << (rel > 100.0 ? "worse than +-100" : "+-" + SigApart(rel, need_rel))
           << " % (it would need +-" << SigApart(need_rel, rel) << " % or better)";
      } else if (k == kCx || k == kCy) {
        os << "the data give it only to "
           << (sigma > 1000.0 ? "worse than +-1000" : "+-" + SigApart(sigma, need))
           << " px (it would need +-" << SigApart(need, sigma) << " px or better)";
      } else {
        os << "the data give it only to "
           << (sigma > 1.0 ? "worse than +-1" : "+-" + SigApart(sigma, need))
           << " (it would need +-" << SigApart(need, sigma) << " or better)";
      }
      *why = os.str();
      return false;
    }
  }
  if (!check_correlation) return true;
  for (int k : GroupParams(g)) {
    for (int other = 0; other < kNumFitIntrinsics; ++other) {
      if (other == k || fit.sigma[other] == 0.0) continue;
      if ((k == kCx && other == kCy) || (k == kCy && other == kCx)) continue;
      const double rho = fit.correlation(k, other);
      if (std::abs(rho) > options.max_correlation) {
        std::ostringstream os;
        os << "it cannot be separated from " << ParamWords(other) << " on this data (correlation "
           << Fixed(rho, 3) << ")";
        *why = os.str();
        return false;
      }
    }
  }
  return true;
}

std::vector<double> OffAxisDeg(const CameraFitResult& fit) {
  std::vector<double> off;
  for (const BallFit& b : fit.balls) {
    const Eigen::Vector3d& a = b.cone.axis_in_cam;
    off.push_back(std::atan2(std::hypot(a.x(), a.y()), a.z()) * kRadToDeg);
  }
  return off;
}

std::string Capitalized(std::string s) {
  if (!s.empty() && s[0] >= 'a' && s[0] <= 'z') s[0] = static_cast<char>(s[0] - 'a' + 'A');
  return s;
}

std::string OffAxisWords(const std::vector<double>& off_axis_deg) {
  std::ostringstream os;
  if (off_axis_deg.size() == 1) {
    os << "the ball is " << Fixed(off_axis_deg[0], 1) << " deg from the image centre";
  } else {
    const auto [lo, hi] = std::minmax_element(off_axis_deg.begin(), off_axis_deg.end());
    os << "the " << off_axis_deg.size() << " balls are " << Fixed(*lo, 1) << " to " << Fixed(*hi, 1)
       << " deg from the image centre";
  }
  return os.str();
}

std::string FittedWords(Group g, const CameraFitResult& fit, const IntrinsicsPrior& prior) {
  std::ostringstream os;
  const Camera& c = fit.camera;
  switch (g) {
    case kGroupFocal:
      os << "focal length fitted: " << Fixed(c.fx(), 1) << " +- " << Sig(fit.sigma[kFocal])
         << " px (" << Sig(100.0 * fit.sigma[kFocal] / c.fx()) << " %), instead of "
         << prior.focal_words << " (" << Fixed(prior.camera.fx(), 1) << " px)";
      break;
    case kGroupPrincipal:
      os << "principal point fitted: (" << Fixed(c.cx(), 1) << ", " << Fixed(c.cy(), 1) << ") +- "
         << Sig(std::max(fit.sigma[kCx], fit.sigma[kCy])) << " px";
      break;
    case kGroupK1:
      os << "radial distortion fitted: k1 = " << Fixed(c.distortion()[0], 4) << " +- "
         << Sig(fit.sigma[kK1]);
      break;
    case kGroupK2:
      os << "k2 = " << Fixed(c.distortion()[1], 4) << " +- " << Sig(fit.sigma[kK2]);
      break;
  }
  return os.str();
}

std::string KeptWords(Group g, const IntrinsicsPrior& prior) {
  std::ostringstream os;
  switch (g) {
    case kGroupFocal:
      os << "kept " << prior.focal_words << " (" << Fixed(prior.camera.fx(), 1) << " px)";
      break;
    case kGroupPrincipal:
      os << "kept the principal point at " << prior.principal_words << " ("
         << Fixed(prior.camera.cx(), 1) << ", " << Fixed(prior.camera.cy(), 1) << ")";
      break;
    case kGroupK1:
    case kGroupK2:
      os << "kept " << prior.distortion_words;
      break;
  }
  return os.str();
}

}  // namespace

std::optional<ModelChoice> ParseModelChoice(const std::string& name) {
  if (name == "auto") return ModelChoice::kAuto;
  if (name == "fixed") return ModelChoice::kFixed;
  if (name == "focal") return ModelChoice::kFocal;
  if (name == "focal+principal") return ModelChoice::kFocalPrincipal;
  if (name == "full" || name == "focal+principal+k1") return ModelChoice::kFull;
  return std::nullopt;
}

std::string ModelChoiceName(ModelChoice choice) {
  switch (choice) {
    case ModelChoice::kAuto:
      return "auto";
    case ModelChoice::kFixed:
      return "fixed";
    case ModelChoice::kFocal:
      return "focal";
    case ModelChoice::kFocalPrincipal:
      return "focal+principal";
    case ModelChoice::kFull:
      return "full";
  }
  return "?";
}

IntrinsicsPrior PriorFromResolved(const ResolvedIntrinsics& r) {
  IntrinsicsPrior p;
  p.camera = r.camera;
  std::ostringstream focal;
  switch (r.focal_source) {
    case FocalSource::kCommandLine:
      p.focal_given = true;
      p.focal_words = "the focal length from the command line";
      break;
    case FocalSource::kCameraFile:
      p.focal_given = true;
      p.focal_words = "the camera file's focal length";
      break;
    case FocalSource::kExif:
      focal << "the EXIF focal length (" << Sig(r.focal_35mm.value_or(0))
            << " mm 35 mm-equivalent)";
      p.focal_words = focal.str();
      p.focal_sigma_rel = kExifFocalSigma;
      break;
    case FocalSource::kAssumed:
      focal << "the assumed " << Sig(r.focal_35mm.value_or(0))
            << " mm 35 mm-equivalent focal length";
      p.focal_words = focal.str();
      p.focal_sigma_rel = kAssumedFocalSigma;
      break;
  }
  p.principal_given = r.principal_given;
  p.principal_words = r.principal_given ? "the given principal point"
                      : r.principal_at_frame_centre
                          ? "the centre of the frame the photo was cropped from"
                          : "the image centre";
  p.distortion_given = r.distortion_given;
  if (r.distortion_given) {
    p.distortion_words = "the given distortion";
  } else {
    p.distortion_words = "no lens distortion (k1 = k2 = 0)";
  }
  p.k1_sigma = p.k2_sigma = kDistortionSigma;
  return p;
}

std::string ModelSelectionOptions::ValidationError() const {
  std::string e = fit.ValidationError();
  if (!e.empty()) return e;
  if (!(min_gain >= 1.0)) return "min_gain must be >= 1";
  if (!(max_correlation > 0.0 && max_correlation < 1.0)) return "max_correlation must be in (0, 1)";
  if (!(negligible_direction_deg >= 0.0)) return "negligible_direction_deg must be >= 0";
  if (held_out_arcs < 4 || held_out_arcs > 64 || held_out_arcs % 2 != 0) {
    return "held_out_arcs must be even and in [4, 64]";
  }
  if (max_selection_points < 50) return "max_selection_points must be >= 50";
  return "";
}

// Every k-th point of each outline, so that the arcs stay evenly covered,
// with at most max_points per ball; *subsampled when any was dropped.
std::vector<std::vector<Eigen::Vector2d>> Subsample(
    const std::vector<std::vector<Eigen::Vector2d>>& edges, int max_points, bool* subsampled) {
  std::vector<std::vector<Eigen::Vector2d>> sub(edges.size());
  *subsampled = false;
  for (size_t b = 0; b < edges.size(); ++b) {
    const size_t step =
        std::max<size_t>(1, (edges[b].size() + max_points - 1) / static_cast<size_t>(max_points));
    for (size_t i = 0; i < edges[b].size(); i += step) sub[b].push_back(edges[b][i]);
    *subsampled = *subsampled || step > 1;
  }
  return sub;
}

// Tries adding group g to the current model (model_selection.h, steps 1 to
// 6); the candidate with its verdict and, when it is accepted, its fit in
// *accepted. The current model's fold fits are made once and kept in
// *current_folds until another model is accepted.
ModelCandidate TryGroup(Group g, const IntrinsicsPrior& prior,
                        const std::vector<std::vector<Eigen::Vector2d>>& sub, size_t num_outlines,
                        const CameraFitResult& current, const CameraFitResult& sub_base,
                        const ModelSelectionOptions& options,
                        std::optional<FoldFits>* current_folds, CameraFitResult* accepted) {
  ModelCandidate cand;
  cand.adds = kGroupNames[g];
  const FreeIntrinsics free = With(current.free, g);
  cand.name = free.Name();
  auto reject = [&](const std::string& verdict) {
    cand.verdict = verdict;
    return cand;
  };
  const bool given = (g == kGroupFocal && prior.focal_given) ||
                     (g == kGroupPrincipal && prior.principal_given) ||
                     ((g == kGroupK1 || g == kGroupK2) && prior.distortion_given);
  if (given) {
    return reject("given: kept");
  }
  if (g == kGroupK2 && !current.free.k1) {
    return reject("k2 is only tried after k1");
  }
  if ((g == kGroupK1 || g == kGroupK2) && num_outlines < 2) {
    return reject(kOneOutlineVerdict);
  }
  if (g == kGroupPrincipal && num_outlines < 2) {
    return reject(kOneOutlinePrincipalVerdict);
  }
  // Pre-check, linearised at the current solution: skip the fit of a
  // parameter that is hopelessly undetermined (the solver would wander
  // along a flat valley). The current model may have absorbed the new
  // parameter (a focal-only fit takes up k1 = -0.1 as an 80 % longer
  // focal length, measured), so a parameter that fails there is
  // assessed again at the fixed model's solution, and fitted from
  // whichever start passed.
  const CameraFitResult* start = &current;
  CameraFitResult assessed = PreCheck(current, free, sub, options.fit);
  std::string why;
  if (!Identifiable(assessed, g, prior, options, kPreCheckSlack, false, &why) &&
      current.free.NumParams() > 0) {
    const CameraFitResult at_base = PreCheck(sub_base, free, sub, options.fit);
    std::string why_base;
    if (Identifiable(at_base, g, prior, options, kPreCheckSlack, false, &why_base)) {
      assessed = at_base;
      start = &sub_base;
    }
  }
  cand.sigma = assessed.sigma;
  if (!Identifiable(assessed, g, prior, options, kPreCheckSlack, false, &why)) {
    return reject("not determined: " + why);
  }
  const CameraFitResult fit =
      FitCameraAndBalls(start->camera, free, sub, ConesOf(*start), options.fit);
  cand.sigma = fit.sigma;
  if (fit.balls.empty()) {
    return reject("the fit failed: " + fit.message);
  }
  if (!Identifiable(fit, g, prior, options, 1.0, true, &why)) {
    return reject("not determined: " + why);
  }
  if (!fit.converged) {
    return reject("the fit did not converge: " + fit.message);
  }
  const Scales scales = ScalesOf(fit);
  cand.delta_bic = Bic(fit, scales) - Bic(current, scales);
  if (!(cand.delta_bic < 0.0)) {
    return reject("does not improve the fit enough to be worth the parameter (BIC +" +
                  Fixed(cand.delta_bic, 1) + ")");
  }
  // Held-out arcs: the same arcs for both models.
  if (!*current_folds) {
    *current_folds = FitFolds(
        current, SplitArcs(current.camera, ConesOf(current), sub, options.held_out_arcs), options);
  }
  const double held_cand = HeldOutCost(FitFolds(fit, (*current_folds)->folds, options), scales);
  const double held_cur = HeldOutCost(**current_folds, scales);
  cand.held_out_cost = held_cand;
  cand.held_out_cost_current = held_cur;
  if (std::isfinite(held_cand) && std::isfinite(held_cur) && !(held_cand < held_cur)) {
    return reject(
        "improves the fit but not on held-out arcs of the outline (likely systematic edge "
        "errors)");
  }
  const double change = MaxChangeDeg(current, fit, options.fit.rim_band_deg);
  if (change < options.negligible_direction_deg) {
    return reject("changes the map's directions by only " + Sig(change) + " deg: not worth it");
  }
  cand.accepted = true;
  cand.verdict = "accepted (BIC " + Fixed(cand.delta_bic, 1) + ")";
  *accepted = fit;
  return cand;
}

// The forced model (--model), fitted as asked from the fixed model's cones.
bool FitForcedModel(const IntrinsicsPrior& prior,
                    const std::vector<std::vector<Eigen::Vector2d>>& sub,
                    const CameraFitResult& sub_base, const ModelSelectionOptions& options,
                    CameraFitResult* current, std::string* message) {
  FreeIntrinsics free;
  free.focal = options.choice != ModelChoice::kFixed;
  free.principal =
      options.choice == ModelChoice::kFocalPrincipal || options.choice == ModelChoice::kFull;
  free.k1 = options.choice == ModelChoice::kFull;
  if (free.NumParams() == 0) return true;
  *current = FitCameraAndBalls(prior.camera, free, sub, ConesOf(sub_base), options.fit);
  if (current->balls.empty()) {
    *message = "the forced model '" + free.Name() + "' could not be fitted: " + current->message;
    return false;
  }
  return true;
}

// The reason for a forced model, with warnings for the parameters the data
// do not determine.
void ForcedReason(const CameraFitResult& fit, const IntrinsicsPrior& prior,
                  const ModelSelectionOptions& options, std::ostringstream* out) {
  std::ostringstream& reason = *out;
  reason << "Model forced (--model " << ModelChoiceName(options.choice) << "): " << fit.free.Name()
         << ". " << Capitalized(OffAxisWords(OffAxisDeg(fit))) << ".";
  if (!fit.converged) reason << " Warning: the fit did not converge (" << fit.message << ").";
  for (Group g : {kGroupFocal, kGroupPrincipal, kGroupK1}) {
    if (!IsFitted(fit.free, GroupParams(g)[0])) continue;
    reason << " " << Capitalized(FittedWords(g, fit, prior)) << ".";
    std::string why;
    if (!Identifiable(fit, g, prior, options, 1.0, true, &why)) {
      reason << " Warning: " << ParamWords(GroupParams(g)[0])
             << " is not determined by this data: " << why << "; the auto model would keep it.";
    }
  }
}

// The reason for the auto model: what was fitted, and for each group that
// was not, why (in words a user understands).
void AutoReason(const CameraFitResult& fit, const IntrinsicsPrior& prior,
                const std::vector<ModelCandidate>& candidates, double max_off_axis,
                std::ostringstream* out) {
  std::ostringstream& reason = *out;
  reason << Capitalized(OffAxisWords(OffAxisDeg(fit))) << ".";
  for (const ModelCandidate& cand : candidates) {
    const Group g =
        static_cast<Group>(std::find(std::begin(kGroupNames), std::end(kGroupNames), cand.adds) -
                           std::begin(kGroupNames));
    if (cand.accepted) {
      reason << " " << Capitalized(FittedWords(g, fit, prior)) << ".";
      continue;
    }
    if (g == kGroupK2) continue;  // k2 is mentioned only when fitted
    const bool not_determined = cand.verdict.rfind("not determined: ", 0) == 0;
    const std::string detail =
        not_determined ? cand.verdict.substr(std::string("not determined: ").size()) : cand.verdict;
    if (cand.verdict == "given: kept") {
      reason << " " << Capitalized(KeptWords(g, prior)) << ", as given.";
    } else if (g == kGroupFocal && not_determined && max_off_axis < 10.0) {
      reason << " That is too close to the centre to tell the focal length (" << detail << "); "
             << KeptWords(g, prior) << ".";
    } else if (g == kGroupK1 && cand.verdict == kOneOutlineVerdict) {
      reason << " One outline cannot separate lens distortion from the focal length and from "
                "systematic edge errors: "
             << KeptWords(g, prior)
             << "; if the lens distorts, calibrate with several photos of the ball at "
                "different places in the frame, or give --distortion or --camera.";
    } else {
      const char* what = g == kGroupFocal       ? "The focal length"
                         : g == kGroupPrincipal ? "The principal point"
                                                : "Lens distortion";
      reason << " " << what << " is not fitted: " << (not_determined ? "not determined, " : "")
             << detail << "; " << KeptWords(g, prior) << ".";
    }
  }
  if (fit.free.NumParams() == 0) reason << " Only the ball's cone is fitted.";
}

// What the kept intrinsics' prior uncertainty costs: each kept (not given)
// focal length, principal point coordinate and k1 moved by +1 prior sigma,
// the fitted parameters refitted (on the subsample), the largest direction
// change; root sum of squares (out->kept_direction_error_deg, and of the
// medians). *kept names what was kept, for the reason.
void KeptIntrinsicsCost(const IntrinsicsPrior& prior, const CameraFitResult& fit,
                        const CameraFitResult& current,
                        const std::vector<std::vector<Eigen::Vector2d>>& sub,
                        const ModelSelectionOptions& options, ModelSelectionResult* out,
                        std::vector<std::string>* kept_words) {
  std::vector<std::string>& kept = *kept_words;
  const auto prior_sigma = PriorSigmas(prior);
  CameraFitOptions kept_cost_fit = options.fit;
  kept_cost_fit.max_iterations = std::min(options.fit.max_iterations, kMaxKeptCostIterations);
  double sum_sq = 0.0, sum_sq_median = 0.0;
  for (int k = kFocal; k <= kK1; ++k) {  // k2 is a second-order term
    if (IsFitted(fit.free, k) || prior_sigma[k] == 0.0) continue;
    const Camera& c = current.camera;
    double fx = c.fx(), fy = c.fy(), cx = c.cx(), cy = c.cy();
    auto dist = c.distortion();
    if (k == kFocal) {
      fx += prior_sigma[k];
      fy = fx * c.fy() / c.fx();
      kept.push_back("focal length +-" + Sig(100.0 * prior_sigma[k] / prior.camera.fx()) + " %");
    } else if (k == kCx) {
      cx += prior_sigma[k];
      kept.push_back("principal point +-" + Sig(prior_sigma[k]) + " px");
    } else if (k == kCy) {
      cy += prior_sigma[k];
    } else {
      dist[0] += prior_sigma[k];
      kept.push_back("k1 +-" + Sig(prior_sigma[k]));
    }
    if (!Camera::ValidationError(c.width(), c.height(), fx, fy, cx, cy, dist).empty()) continue;
    const Camera moved(c.width(), c.height(), fx, fy, cx, cy, dist);
    const CameraFitResult refit =
        FitCameraAndBalls(moved, current.free, sub, ConesOf(current), kept_cost_fit);
    if (refit.balls.size() != current.balls.size()) continue;
    double median = 0.0;
    const double change = MaxChangeDeg(current, refit, options.fit.rim_band_deg, &median);
    sum_sq += change * change;
    sum_sq_median += median * median;
  }
  out->kept_direction_error_deg = std::sqrt(sum_sq);
  out->kept_direction_error_median_deg = std::sqrt(sum_sq_median);
}

ModelSelectionResult SelectCameraModel(const IntrinsicsPrior& prior,
                                       const std::vector<std::vector<Eigen::Vector2d>>& edges,
                                       const ModelSelectionOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  ModelSelectionResult out;
  out.forced = options.choice != ModelChoice::kAuto;

  const CameraFitResult base = FitCameraAndBalls(prior.camera, {}, edges, {}, options.fit);
  if (!base.converged) {
    out.message = base.message;
    return out;
  }
  const std::vector<double> base_off_axis = OffAxisDeg(base);
  const double max_off_axis = *std::max_element(base_off_axis.begin(), base_off_axis.end());

  // The choice is made on at most max_selection_points per ball; the chosen
  // model is refitted with all points.
  bool subsampled = false;
  const std::vector<std::vector<Eigen::Vector2d>> sub =
      Subsample(edges, options.max_selection_points, &subsampled);
  const CameraFitResult sub_base =
      subsampled ? FitCameraAndBalls(prior.camera, {}, sub, ConesOf(base), options.fit) : base;
  CameraFitResult current = sub_base;

  if (out.forced) {
    if (!FitForcedModel(prior, sub, sub_base, options, &current, &out.message)) return out;
  } else {
    // The arcs are split by the current model's cones; its fold fits are
    // kept until another model is accepted.
    std::optional<FoldFits> current_folds;
    std::vector<Group> ladder = {kGroupFocal, kGroupPrincipal, kGroupK1};
    if (options.consider_k2) ladder.push_back(kGroupK2);
    for (Group g : ladder) {
      CameraFitResult accepted;
      out.candidates.push_back(TryGroup(g, prior, sub, edges.size(), current, sub_base, options,
                                        &current_folds, &accepted));
      if (out.candidates.back().accepted) {
        current = accepted;
        current_folds.reset();
      }
    }
  }

  // The chosen model with all points.
  if (current.free.NumParams() == 0) {
    out.fit = base;
  } else if (!subsampled) {
    out.fit = current;
  } else {
    out.fit = FitCameraAndBalls(current.camera, current.free, edges, ConesOf(current), options.fit);
    if (out.fit.balls.empty()) {
      out.message = "the chosen model '" + current.free.Name() +
                    "' could not be fitted to all points: " + out.fit.message;
      return out;
    }
  }
  if (!out.fit.converged && !out.forced) {
    out.message =
        "the chosen model '" + current.free.Name() + "' did not converge: " + out.fit.message;
    return out;
  }
  const CameraFitResult& fit = out.fit;

  // The reason, in words.
  std::ostringstream reason;
  if (out.forced) {
    ForcedReason(fit, prior, options, &reason);
  } else {
    AutoReason(fit, prior, out.candidates, max_off_axis, &reason);
  }
  std::vector<std::string> kept;
  KeptIntrinsicsCost(prior, fit, current, sub, options, &out, &kept);
  if (!kept.empty()) {
    reason << " If the kept values are off by their typical uncertainty (";
    for (size_t i = 0; i < kept.size(); ++i) reason << (i ? ", " : "") << kept[i];
    reason << "), the map's directions move by " << Sig(out.kept_direction_error_median_deg)
           << " deg (median over the ball), up to "
           << (out.kept_direction_error_deg > 90.0 ? "more than 90 deg (root sum of squares " +
                                                         Sig(out.kept_direction_error_deg) + ")"
                                                   : Sig(out.kept_direction_error_deg) + " deg")
           << " next to the rim band.";
  }
  double worst_fit = 0.0;
  for (const BallFit& b : fit.balls) {
    worst_fit = std::max(worst_fit, b.predicted_direction_error_deg);
  }
  // Both are linearised: beyond a right angle they only say that the data do
  // not determine the directions there.
  reason << " The fit's own uncertainty moves the map's directions by up to "
         << (worst_fit > 90.0 ? "more than 90 deg (linearised: " + Sig(worst_fit) + ")"
                              : Sig(worst_fit) + " deg")
         << " (1 sigma, at worst next to the " << Sig(options.fit.rim_band_deg)
         << "-degree rim band).";
  out.ok = true;
  out.chosen = fit.free.Name();
  out.off_axis_deg = OffAxisDeg(fit);
  out.reason = reason.str();
  return out;
}

}  // namespace mb
