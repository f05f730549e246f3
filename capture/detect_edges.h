#pragma once
// Luminance levels and sub-pixel edges along normals; internal to the
// detector (capture/detect.h), exposed for its tests.
//
// Level coordinates: a level made by averaging F x F blocks of photo pixels
// has its pixel (x, y) centred on photo pixel (F x + (F - 1) / 2, F y +
// (F - 1) / 2), so photo = F * level + (F - 1) / 2 on both axes (F = 1 is the
// photo itself).

#include <functional>
#include <memory>
#include <vector>

#include <Eigen/Core>

#include "core/image.h"
#include "core/outline.h"

namespace mb::detect_internal {

// Rec. 709 / sRGB luminance weights (of linear RGB).
inline constexpr float kLumaR = 0.2126f;
inline constexpr float kLumaG = 0.7152f;
inline constexpr float kLumaB = 0.0722f;

// Bilinear samples of a luminance image in its own pixel coordinates.
class LumaSampler {
 public:
  virtual ~LumaSampler() = default;
  virtual int width() const = 0;
  virtual int height() const = 0;
  // Luminance of pixel (x, y), both in range.
  virtual float At(int x, int y) const = 0;
  // Bilinear interpolation; the position must satisfy Inside().
  double Sample(double x, double y) const;
  bool Inside(double x, double y) const {
    return x >= 0.0 && y >= 0.0 && x <= width() - 1 && y <= height() - 1;
  }
};

// A float plane (a pyramid level) with its block factor F.
struct LumaPlane final : LumaSampler {
  int w = 0;
  int h = 0;
  int factor = 1;  // F: photo pixels per level pixel along each axis
  std::vector<float> values;
  int width() const override { return w; }
  int height() const override { return h; }
  float At(int x, int y) const override { return values[static_cast<size_t>(y) * w + x]; }
  Eigen::Vector2d ToPhoto(const Eigen::Vector2d& p) const {
    return factor * p + Eigen::Vector2d::Constant(0.5 * (factor - 1));
  }
  Eigen::Vector2d FromPhoto(const Eigen::Vector2d& p) const {
    return (p - Eigen::Vector2d::Constant(0.5 * (factor - 1))) / factor;
  }
};

// The photo's linear luminance, computed per pixel on demand (sRGB-encoded
// photos are decoded through a table with linear interpolation, error < 1e-6).
class PhotoLuma final : public LumaSampler {
 public:
  explicit PhotoLuma(const Image& photo);
  int width() const override { return photo_.width; }
  int height() const override { return photo_.height; }
  float At(int x, int y) const override;
  const Image& photo() const { return photo_; }

 private:
  float Decode(float v) const;
  const Image& photo_;
  std::vector<float> table_;  // sRGB decode on [0, 1], empty for linear photos
};

// Averages F x F blocks of the photo's luminance (linear for linear photos,
// of the encoded values for sRGB photos: good enough for finding candidates)
// with up to `threads` threads. The result is deterministic.
LumaPlane BlockAverageLuma(const Image& photo, int factor, int threads);
// Averages 2 x 2 blocks.
LumaPlane HalveLuma(const LumaPlane& plane);

// Standard deviation of the pixel noise of the photo's luminance (in the
// units At() returns), robustly from the residual of each pixel against the
// mean of its four neighbours, on a sparse deterministic grid.
double EstimateNoiseSigma(const LumaSampler& luma);

struct ProfileSearch {
  double search_px = 3.0;       // edge sought within +-search of the predicted outline
  double sigma_px = 1.0;        // Gaussian smoothing along the profile
  double step_px = 0.5;         // sample spacing along the profile
  double prior_sigma_px = 0.0;  // > 0: prefer edges near the prediction (Gaussian weight)
  double min_strength = 0.0;    // minimum |derivative| (luminance per px) of an edge
  // > 0: the outermost edge whose (prior-weighted) strength is at least this
  // fraction of the strongest's is taken instead of the strongest. Inside a
  // mirror ball's outline what lies behind the ball is reflected compressed
  // without bound towards the rim, so its edges crowd just inside the
  // outline and can be stronger than the outline itself (which fades where
  // the rim reflects what the photo shows beside it). 0: the strongest.
  double outermost_fraction = 0.0;
  // > 0: refine each edge by fitting the rim model (see FitRimModel) to the
  // raw profile, with this standard deviation of the point spread function
  // of the sampled image (px). 0: the peak of the smoothed derivative.
  double model_psf_sigma_px = 0.0;
  // The model is fitted to the raw samples within this many px beyond the
  // range its outline is sought in (1.2 px each side of the derivative's
  // peak). A blurred step needs a few blurs each side to tell the blur from
  // the sides' slopes and the cusp; fits compare only on the same window.
  double model_margin_px = 2.5;
  int threads = 1;  // normals are split among this many threads
};

// Calls fn(begin, end) on contiguous ranges covering [0, n), on up to
// `threads` threads (the calling one included) with at least
// min_items_per_thread items each, and waits for them.
void ParallelFor(size_t n, int threads, const std::function<void(size_t, size_t)>& fn,
                 size_t min_items_per_thread = 1);

struct EdgeHit {
  bool in_frame = false;                               // the predicted outline point can be sampled
  bool found = false;                                  // an edge peak was located
  Eigen::Vector2d point_px = Eigen::Vector2d::Zero();  // the edge (level px)
  double offset_px = 0.0;   // along the outward normal, from the prediction
  double strength = 0.0;    // |derivative| at the peak (luminance per px)
  double contrast = 0.0;    // step height estimated from the peak, signed (outside - inside)
  double model_sse = -1.0;  // residual sum of squares of the rim model (< 0: not fitted)
};

// For each predicted point and outward unit normal (level px), the sub-pixel
// position of the strongest (prior-weighted) edge of the profile, or the
// outermost strong one (ProfileSearch::outermost_fraction): the peak of
// the derivative of the Gaussian-smoothed profile, located by fitting a
// Gaussian (a parabola to the log) through the peak sample and its
// neighbours. Only samples inside the frame are used; a peak closer than the
// smoothing support to the frame is not reported.
std::vector<EdgeHit> FindEdgesAlongNormals(const LumaSampler& luma,
                                           const std::vector<Eigen::Vector2d>& points,
                                           const std::vector<Eigen::Vector2d>& normals,
                                           const ProfileSearch& search);

// The sub-pixel outline position along a raw (unsmoothed) profile sampled at
// positions s_j = s_first + j * step: the s0 that minimises the squared
// residual of the rim model
//   U(s) = B0 + B1 (s - s0)                          outside (s > s0)
//   U(s) = A0 + A1 (s - s0) + K sqrt(s0 - s)         inside  (s < s0)
// blurred by a Gaussian of standard deviation psf_sigma. The background is
// smooth across the outline; the reflection inside ends in a step and, where
// the ball reflects grazing rays (Fresnel reflectance rising to 1, the
// environment compressed without bound), in a square-root cusp
// (sin(theta) = rho, so cos(theta) ~ sqrt(2 (1 - rho))). The peak of the
// derivative of such a profile lies up to a pixel off the outline, on the
// side of the cusp; the model does not. s0 is sought within +-range of
// s_init (grid of 0.1 px, then a parabola through the best three).
// Returns false if the fit is degenerate.
bool FitRimModel(const std::vector<double>& profile, double s_first, double step, double s_init,
                 double range, double psf_sigma, double* s0, double* sse = nullptr);

// Standard deviation of the derivative filter's response to white pixel
// noise of standard deviation `noise_sigma`: noise / (2 pi^(1/4) sigma^(3/2)).
double DerivativeNoiseSigma(double noise_sigma, double sigma_px);

}  // namespace mb::detect_internal
