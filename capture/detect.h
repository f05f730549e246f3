#pragma once
// Finding mirror balls in a photo, to sub-pixel accuracy. The stages and
// the verdict are described in docs/detect.md; in short:
//  1. Luminance pyramid (internal/pyramid.h): the photo averaged into F x F
//     blocks (the "fine" level, long side <= 1024 px), halved down to the
//     "coarse" level (long side <= DetectOptions::coarse_size_px), with a
//     texture channel and the structure tensor per level.
//  2. Two paths on it. The classic path (internal/classic.h): circle voting
//     on luminance, consensus outlines, refinement passes, ranked by the
//     refinement's own evidence. The verified path (internal/pipeline.h):
//     four proposers, outlines on luminance, texture and anisotropy, each
//     judged by a model of physical evidence (internal/score.h).
//  3. Refinement, level by level down to the photo's own pixels: the
//     sub-pixel edge along normals of the outline (the rim model of
//     detect_edges.h on the last pass), edges near clipped pixels dropped,
//     an ellipse fitted by iteratively reweighted least squares on the
//     Sampson distance with Tukey's biweight, or a circle when the ellipse's
//     two extra parameters do not pay for themselves (BIC on the inliers).
//  4. One verdict (internal/reconcile.h): a ball where the paths agree, or
//     where one finds it and the other nothing there; nothing where they
//     find different outlines of one ball; chrome balls before smooth ones.
//
// Profiles are smoothed only along the normal, which passes through the
// centre of curvature, so the sigma^2/(2R) inward bias of 2-D smoothing
// (docs/conventions.md) does not arise; the refinement works on linear
// luminance, where an anti-aliased edge is a coverage-weighted mix.
//
// Coordinates are photo pixels in OpenCV's convention (the centre of pixel
// (0,0) at (0,0)); the ellipse convention is core/outline.h's. Pixels outside
// the frame are never sampled: a partly visible ball is fitted to its visible
// arc and `visible_fraction` says how much of the outline that is.
//
// A photo without a ball gives an empty result (a runtime outcome); invalid
// options throw mb::InputError.

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/image.h"
#include "core/outline.h"

namespace mb {

// An approximate ball given by the user (photo pixels).
struct CircleHint {
  Eigen::Vector2d center_px = Eigen::Vector2d::Zero();
  double radius_px = 0.0;
};

// A rectangle of the photo in pixels: columns [x, x + width), rows [y, y + height).
struct PixelRegion {
  int x = 0;
  int y = 0;
  int width = 0;
  int height = 0;
};

struct DetectOptions {
  // Approximate centre and radius of the ball (photo px). With a hint only
  // balls whose centre lies within 0.5 radius of it and whose radius is
  // within a factor 1.5 of it are considered, and the outline nearest to it
  // (detect_candidates.h FindHintedCircle) replaces the usual choice, the
  // outermost closed outline, when the hint's radius is clearly closer to
  // it (a hint on a dome mirror's rim, inside its flange). Default none
  // (search the photo).
  std::optional<CircleHint> hint;
  // Search only for balls whose centre lies in this rectangle (photo px); the
  // outline may extend beyond it. Default none (the whole photo). Must overlap
  // the photo.
  std::optional<PixelRegion> region;
  // Report at most this many balls, best first. Default 4; >= 1.
  int max_balls = 4;
  // Smallest and largest ball radius searched for (photo px). Defaults 16 px
  // and 0 (= no upper limit: up to the photo's long side). min >= 4; max is 0
  // or > min. On photos larger than 1024 px the smallest ball found without a
  // hint is 4 px of the fine level (4 F photo px: 24 px on a 24 MP photo).
  double min_radius_px = 16.0;
  double max_radius_px = 0.0;
  // Balls whose confidence is below this are not reported. Default 0.35; in [0, 1].
  double min_confidence = 0.35;
  // The pyramid is halved until its long side is at most this (px); large
  // balls are found on that coarsest level, smaller ones on finer levels.
  // Default 128; in [64, 4096].
  int coarse_size_px = 128;
  // Normals sampled around the outline at the photo's resolution (about one
  // per pixel of perimeter, at least 360, at most this). Default 2000; in [64, 20000].
  int max_normals = 2000;
  // Standard deviation of the Gaussian that smooths each profile along its
  // normal before the edge is located (photo px). Default 1.0; in [0.3, 8].
  double edge_sigma_px = 1.0;
  // Blur of the photo at the outline (standard deviation of a Gaussian
  // point spread function, px) for the rim model that locates each edge
  // point; 0 = estimated per ball (0.5 to 4.5 px, to 0.5 %). The outline
  // moves inwards by about 1.2 to 1.8 px per px of blur assumed, so a wrong
  // blur biases the radius. Default 0; 0 or in [0.2, 10].
  double edge_psf_sigma_px = 0.0;
  // Refine -> fit iterations at the photo's resolution. Default 3; in [1, 10].
  int refine_iterations = 3;
  // Fit a circle instead of an ellipse (for an orthographic or centred view).
  // Default false: an ellipse, except on outlines with less than
  // min_arc_for_ellipse of their length visible, where a free ellipse is not
  // determined and a circle is fitted (reported in DetectedBall::model).
  bool circle_only = false;
  // Visible fraction of the outline below which a circle is fitted instead of
  // an ellipse. Default 0.35; in [0, 1].
  double min_arc_for_ellipse = 0.35;
  // Worker threads for the pass over the full photo (0 = up to 2, this
  // project's target machine; more do not help a memory-bound pass). Default 0; >= 0.
  int threads = 0;

  // Empty if the options are usable, otherwise what is wrong (naming the field).
  std::string ValidationError() const;
};

struct DetectedBall {
  // The fitted outline (photo px, core/outline.h convention).
  Ellipse ellipse;
  // Circle-equivalent: the ellipse's centre and the radius of the circle with
  // the same area, sqrt(semi_major * semi_minor) (photo px).
  double equivalent_radius_px = 0.0;
  // The blur used by the rim model (DetectOptions::edge_psf_sigma_px), px:
  // estimated, the photo's blur at the outline (lens, focus, demosaicing,
  // and 0.5 px of pixel area and interpolation).
  double edge_blur_px = 0.0;
  // "ellipse" or "circle": the model fitted (see DetectOptions::circle_only).
  std::string model = "ellipse";
  // Sub-pixel edge points (photo px) used by the final fit, and those rejected
  // as outliers (stand, occluders, highlights, reflections near the rim).
  std::vector<Eigen::Vector2d> edge_points_px;
  std::vector<Eigen::Vector2d> rejected_points_px;
  // RMS of the inliers' distances to the fitted outline (photo px).
  double rms_px = 0.0;
  // Robust scale of the residuals (1.4826 MAD, photo px).
  double residual_scale_px = 0.0;
  // 1-sigma uncertainty of the centre (per axis, the RMS of the two) and of
  // the equivalent radius (photo px): the largest of the fit's covariance,
  // inflated for edge errors correlated along the outline
  // (detect_ellipse_fit.h correlation_inflation), and delete-one-arc
  // jackknifes with 16, 8 and 4 arcs (ArcJackknifeCovariance), which see
  // errors that persist along a stretch of the rim. A bias shared by the
  // whole outline is not in it: a rim that fades into the background it
  // reflects all round is found inside the outline (renders with the
  // environment behind the ball: the centre 4.3 px off at radius 511 px,
  // 0.73 px reported).
  double center_sigma_px = 0.0;
  double radius_sigma_px = 0.0;
  // Fraction of the outline's length that lies inside the frame and has an
  // accepted edge point, in [0, 1].
  double visible_fraction = 0.0;
  // Fraction of the outline's length inside the frame, in [0, 1].
  double in_frame_fraction = 0.0;
  // Fraction of the in-frame outline on which the outline is the strongest
  // edge within a window of max(5 px, 1.5 % of the radius), in [0, 1].
  double edge_dominance = 0.0;
  // Normals sampled at the final pass (all around the outline).
  int num_normals = 0;
  // How much the outline is worth trusting, in [0, 1]: edge_dominance, times
  // 1 / (1 + (rms / (0.5 px + 0.003 radius))^2) for the residual, times
  // min(1, in_frame_fraction / 0.25).
  double confidence = 0.0;
  // Reflected detail inside the outline, in [0, 1]: d / (d + 0.05) for the
  // spread d of the encoded luminance (95th - 5th percentile, less 4 noise
  // sigma). Near 1 for a chrome ball, near 0 for an evenly lit grey ball.
  double chrome_score = 0.0;
  bool is_chrome = false;
  // Which path found the outline (docs/detect.md, "One verdict"): "both",
  // "verification" or "classic" (the classic path alone).
  std::string found_by;
  // The verification's probability that the outline is a ball's rim (within
  // 2 % of its radius), in [0, 1]; empty where it cannot judge (greyscale).
  std::optional<double> rim_probability;
  // The outline looks like the edge of a plain wall's reflection inside a
  // ball, not like a rim: its surroundings are featureless (no texture
  // beyond the noise, the same brightness all round) but just inside it
  // there is texture. A mirror's rim reflects what lies just behind it, so
  // inside a rim before a plain wall lies the wall's reflection, plain too;
  // the ball's true rim is further out, seamless, and the photo cannot show
  // it. Such an outline is reported only with a hint.
  bool wall_reflection_edge = false;
};

// Time of each stage (milliseconds). The stages in order (wall clock):
// pyramid, candidates, coarse, fine, rank; they sum to about total. Across
// the coarse and fine stages, edges and fit split the work by kind (summed
// over threads, so CPU time).
// pyramid + candidates + coarse + fine + rank = total (the stages, in
// order); edges and fit are work within coarse and fine, summed over threads.
struct DetectTimings {
  double pyramid_ms = 0.0;     // luminance pyramid and noise estimate
  double candidates_ms = 0.0;  // circle voting on the levels
  double coarse_ms = 0.0;      // consensus outlines and passes on the candidates' levels, ranking
  double fine_ms = 0.0;        // passes on the finer levels and the photo's pixels, best candidates
  double edges_ms = 0.0;       // sampling profiles and locating edges, all levels
  double fit_ms = 0.0;         // robust ellipse fits, all levels
  double rank_ms = 0.0;        // chrome score, merging, ranking
  double total_ms = 0.0;
};

struct DetectResult {
  int image_width = 0;
  int image_height = 0;
  // Best first: chrome balls before smooth ones, then by confidence.
  std::vector<DetectedBall> balls;
  // Outlines that were refined but are not reported, best first: below
  // min_confidence, or the best outline of a ball whose concentric
  // alternative (a ring inside it, a wall's reflection around it) is about
  // as likely, and the other outlines of the balls reported. What to try as
  // --hint when no ball is reported.
  std::vector<DetectedBall> alternatives;
  // Why outlines were not reported, one line each, for the message.
  std::vector<std::string> notes;
  // Circle candidates found on the levels (and the hint's).
  int num_candidates = 0;
  // Outlines that got the blur estimate for the last pass on the photo: the
  // costly step, skipped for those already far below min_confidence.
  int num_blur_estimates = 0;
  // Estimated noise of the photo's linear luminance (standard deviation, in
  // the photo's linear units).
  double noise_sigma = 0.0;
  DetectTimings timings;
};

// Finds the balls. Throws InputError if options.ValidationError() is not
// empty or the photo is empty. Deterministic for any thread count.
DetectResult DetectBalls(const Image& photo, const DetectOptions& options = {});

struct DetectJsonOptions {
  // Include the accepted and rejected edge points. Default true.
  bool include_points = true;
  // Recorded as "photo" in the JSON when not empty.
  std::string photo_path;
};

// The result as JSON: {"photo", "image": {"width", "height"}, "balls": [{
// "ellipse": {"center": [x, y], "axes": [semi_major, semi_minor], "angle_deg"},
// "circle": {"center", "radius"}, "rms_px", "visible_fraction", "confidence",
// "chrome_score", ... , "edge_points_px": [[x, y], ...], ...}], "timings_ms"}.
std::string DetectResultToJson(const DetectResult& result, const DetectJsonOptions& options = {});

// What to try when no ball was found in a photo of this size with these
// options, for the message: without a hint or region, give one; with a hint,
// check it (its centre in photo pixels, possibly outside the photo for a
// ball cut by the frame) or lower --min-confidence; likewise a region.
std::string NoBallAdvice(const DetectOptions& options, int width, int height);
// The same, followed by the result's alternatives as "--hint X,Y,R" lines
// with their confidences, ready to paste.
std::string NoBallAdvice(const DetectOptions& options, const DetectResult& result);

// A copy of the photo (linear, RGB, for a PNG preview: HDR photos are scaled
// so that their 99th luminance percentile is 0.9) with, for each ball, the
// fitted outline (green for the first ball, cyan for the others), its centre,
// the accepted edge points (yellow, every few) and the rejected ones (red);
// the alternatives not reported dashed in magenta with their confidence.
Image DrawDetectOverlay(const Image& photo, const DetectResult& result);

}  // namespace mb
