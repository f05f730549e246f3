#pragma once
// Choosing the camera model that the data determine (docs/algorithms.md, fitting,
// "Model only what the scene needs").
//
// Nested models, each adding one group of intrinsics to the model accepted so
// far, in this order:
//   fixed -> + focal length -> + principal point -> + k1 -> + k2
// A group that is not accepted is skipped and the next one is tried on top of
// the model accepted so far (k2 only after k1), so a chosen model is one of
// "fixed", "focal", "focal+principal", "focal+principal+k1", ... or a subset
// such as "focal+k1" when the principal point is not determined.
//
// A group is accepted (auto mode) only if all of these hold, checked in order:
//  1. It was not given: intrinsics from the command line or a camera file are
//     a real calibration, better than any outline; they are kept. Radial
//     distortion is tried only with two or more outlines: on one outline it
//     trades off with the focal length and absorbs systematic edge errors
//     (a half-visible ball at the frame's edge gave k1 = 0.003 +- 0.001 for
//     a lens without distortion, measured). Nor is the principal point: with
//     the focal length kept, one outline's ellipse (five numbers) fixes the
//     ball and the point exactly, so the point follows every outline error
//     (real photos: 300 to 1200 px off centre, with sigmas of a few px).
//  2. Identifiable: at the current model's solution, with the group freed, the
//     linearised covariance (calibrate/camera_fit.h AssessCameraAndBalls) gives
//     each new parameter a standard deviation at most 1 / min_gain of its
//     prior uncertainty (the data must know it min_gain times better than the
//     prior does) and at most a cap (2 % of f, 0.5 % of the image diagonal
//     for the principal point, 0.02 for k1, 0.05 for k2: a parameter known
//     only roughly is fitted as much to systematic edge errors as to the
//     geometry), and no correlation above max_correlation with another
//     intrinsic. A cheap linearised pre-check (5 times looser) skips
//     hopeless fits; the decision is made on the fitted candidate.
//  3. The candidate fit converges.
//  4. Information criterion (BIC on robustly scaled residuals):
//       BIC = sum_i min((r_i / s_b)^2, 3^2) + k ln(n),
//     s_b the candidate's robust residual scale of ball b (1.4826 MAD, at least
//     0.001 px), the same scales for both models, k parameters, n points. The
//     truncation makes outliers count as a constant. The candidate must lower
//     it.
//  5. Held-out arcs: each outline is cut into held_out_arcs arcs of equal
//     azimuth about its axis; both models are fitted on the even arcs and
//     scored (the same truncated cost) on the odd ones, and the other way
//     round. The candidate must score lower on the held-out arcs as well: a
//     model that improves the fit but not the held-out arcs is fitting
//     systematic edge errors (thousands of edge points favour bigger models).
//  6. It matters: some direction of the map moves by more than
//     negligible_direction_deg between the two models.
//
// Prior uncertainties (one sigma; used for 2 and to say what a kept value
// costs): a focal length from EXIF 3 % (the nominal marking, rounded
// 35 mm-equivalent values, focus breathing at ball distances), an assumed one
// 50 % (a 50 mm-equivalent guess for a 24 to 100 mm lens); the principal
// point at the image centre 1.5 % of the image diagonal (typical of real
// cameras); k1 and k2 0.1 when not given.
//
// A forced model (--model) is fitted as asked, with warnings in the reason
// for the parameters the data do not determine.

#include <array>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "calibrate/calibration.h"
#include "calibrate/camera_fit.h"
#include "core/camera.h"

namespace mb {

enum class ModelChoice {
  kAuto,            // choose (above)
  kFixed,           // intrinsics as given / EXIF / assumed
  kFocal,           // + focal length
  kFocalPrincipal,  // + principal point
  kFull,            // + k1 (focal+principal+k1)
};
// "auto", "fixed", "focal", "focal+principal", "full" (or
// "focal+principal+k1"); nullopt for anything else.
std::optional<ModelChoice> ParseModelChoice(const std::string& name);
std::string ModelChoiceName(ModelChoice choice);

// The starting intrinsics and how well they are known.
struct IntrinsicsPrior {
  Camera camera;
  // The focal length's source in words, for the reason ("the EXIF focal
  // length (35 mm-equivalent 28 mm)").
  std::string focal_words = "the starting focal length";
  std::string principal_words = "the image centre";
  std::string distortion_words = "no distortion";
  bool focal_given = false;       // command line or camera file
  bool principal_given = false;   // --principal or camera file
  bool distortion_given = false;  // --distortion or camera file
  double focal_sigma_rel = 0.5;   // one sigma, relative; > 0
  double principal_sigma_px = 0;  // one sigma; 0 = 1.5 % of the diagonal
  double k1_sigma = 0.1;          // one sigma; > 0
  double k2_sigma = 0.1;          // one sigma; > 0
};

// The prior of resolved intrinsics (calibration.h), with the uncertainties
// above.
IntrinsicsPrior PriorFromResolved(const ResolvedIntrinsics& resolved);

struct ModelSelectionOptions {
  ModelChoice choice = ModelChoice::kAuto;
  CameraFitOptions fit;
  // The data must know a parameter this many times better than its prior.
  // Default 2; >= 1.
  double min_gain = 2.0;
  // Largest |correlation| of a new intrinsic with another fitted intrinsic.
  // Default 0.995; in (0, 1).
  double max_correlation = 0.995;
  // A model that moves no direction of the map by more than this (deg) is
  // not worth its parameters. Default 0.01; >= 0.
  double negligible_direction_deg = 0.01;
  // Arcs per outline for the held-out check. Default 8; even, in [4, 64].
  int held_out_arcs = 8;
  // Try k2 after k1. Default true.
  bool consider_k2 = true;
  // Points per ball the choice is made on (every k-th point); the chosen
  // model is then refitted with all points. Default 500; >= 50.
  int max_selection_points = 500;
  std::string ValidationError() const;
};

// One model that was tried.
struct ModelCandidate {
  std::string name;  // the model, e.g. "focal+principal"
  std::string adds;  // the group it adds: "focal", "principal", "k1", "k2"
  bool accepted = false;
  std::string verdict;  // why, in words
  // Candidate minus current (< 0 favours the candidate); NaN if not reached.
  double delta_bic = std::numeric_limits<double>::quiet_NaN();
  double held_out_cost = std::numeric_limits<double>::quiet_NaN();
  double held_out_cost_current = std::numeric_limits<double>::quiet_NaN();
  // Standard deviations of the candidate's intrinsics (camera_fit.h order).
  std::array<double, kNumFitIntrinsics> sigma{};
};

struct ModelSelectionResult {
  bool ok = false;
  std::string message;  // why the fit failed when !ok
  bool forced = false;
  CameraFitResult fit;  // the chosen model's fit
  std::string chosen;   // fit.free.Name()
  std::string reason;   // in words a user understands
  std::vector<ModelCandidate> candidates;
  std::vector<double> off_axis_deg;  // per ball: angle from the optical axis
  // What the kept (not fitted) intrinsics' prior uncertainty costs: the
  // largest direction change of the map (deg, root sum of squares over the
  // kept focal length, principal point and k1; given ones excluded).
  double kept_direction_error_deg = 0.0;
  // The same, median over each ball's disc (largest over the balls).
  double kept_direction_error_median_deg = 0.0;
};

// Fits the fixed model, then chooses (or fits the forced model). Throws
// InputError for bad options; a failed base fit is ok = false.
ModelSelectionResult SelectCameraModel(
    const IntrinsicsPrior& prior, const std::vector<std::vector<Eigen::Vector2d>>& edge_px_per_ball,
    const ModelSelectionOptions& options = {});

}  // namespace mb
