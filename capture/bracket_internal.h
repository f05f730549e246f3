#pragma once
// The merge of an exposure bracket (capture/bracket.h) in stages, for
// capture/ only. bracket.cc reads the frames, takes their statistics and
// runs the stages, each in its own file:
//   bracket_align.cc     AlignFrames: sub-pixel shifts of hand-held frames,
//                        chained from the reference frame outwards
//   bracket_response.cc  DecideResponse: the camera response (recovered, or
//                        an exact decoding) and the bracket's own evidence
//                        about it and about the exposure times
//   bracket_merge.cc     MergeBands: the weighted merge, in bands of rows
// This header holds what they share: the frames, how stored values become
// linear ones, the per-code tables and the sampler.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "capture/bracket.h"
#include "core/image.h"

namespace mb::bracket_internal {

inline constexpr int kCodes = 256;  // codes of the response curve (8-bit)
inline constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// Two exposure times closer than this (relative) are the same exposure.
inline constexpr double kSameExposureRel = 1e-3;
// Response recovery is ill-posed below this exposure ratio (longest /
// shortest): the frames hardly differ.
inline constexpr double kMinExposureRatio = 1.5;
// Alignment works on the region downscaled by an integer factor to at most
// this many pixels (ECC cost is linear in it; 1 MP keeps a 24 MP frame's
// shift error under 0.1 px) ...
inline constexpr double kAlignMaxPixels = 1.0e6;
// ... with a pyramid whose coarsest level has at most this many pixels
// (phase correlation there gives the starting shift).
inline constexpr double kAlignCoarsePixels = 160.0 * 160.0;
// A frame pair needs this many pixels usable in both to be aligned.
inline constexpr int kAlignMinPixels = 100;
// ... of which this many must be above the noise floor in both (a sun of
// two pixels still aligns to a few tenths of a pixel) ...
inline constexpr int kAlignMinInformative = 2;
// ... and below this many the result is flagged as weak.
inline constexpr int kAlignWeakPixels = 50;
// Shifts below this are not resampled: far below what the alignment
// resolves, and an unmoved frame stays exact.
inline constexpr double kMinWarpPx = 1.0 / 64;
// Frames whose width or height differs from the reference frame's by more
// than this fraction are refused; closer ones (cropped by hand) are placed
// centred on its grid and aligned.
inline constexpr double kMaxSizeDifference = 0.1;
// Rows per band of the final merge (bands are processed in parallel).
inline constexpr int kMergeBandRows = 64;
// Response recovery: n x n samples for Debevec (OpenCV solves its system by
// a dense SVD whose cost grows with the cube of the sample count: 100
// samples x 5 frames take ~0.1 s per channel), more for Robertson (it
// iterates over the sample image, cheap).
inline constexpr int kDebevecSamplesSide = 10;
inline constexpr int kRobertsonSamplesSide = 64;
// Debevec's smoothness weight. With a constant exposure ratio r (as every
// camera brackets) the data determine the curve only up to a perturbation
// periodic in log exposure with period log r; only the smoothness term
// removes it, and OpenCV's default (10) leaves a +-8 % wobble at 3 EV steps.
// 150 for 100 samples x 5 frames (measured on rendered sRGB brackets: median
// merge error 2.4 %, against 2.2 % with the exact curve and 4.4 % with 10);
// scaled with the square root of the number of data equations so that the
// balance stays the same.
inline constexpr double kDebevecLambdaAt500 = 150.0;
inline float DebevecLambda(int samples, int frames) {
  return static_cast<float>(kDebevecLambdaAt500 * std::sqrt(samples * frames / 500.0));
}
// ECC's own Gaussian pre-filter (1 = none): the pyramid levels are already
// area-averaged, and at the finest level blurring costs accuracy on JPEG
// brackets (0.05 px shift error unblurred, 0.1 px with OpenCV's default 5).
inline constexpr int kEccBlurPx = 1;
// Candidate positions for the samples (a grid over the image).
inline constexpr int kSampleCandidates = 40000;
// The mid-grey codes over which a recovered curve is scaled to the sRGB
// decoding (see the header).
inline constexpr int kMidGreyLo = 96, kMidGreyHi = 160;
// Recovery is ill-posed when the samples cover less than this fraction of
// the usable codes.
inline constexpr double kMinCodeCoverage = 0.5;
// A recovered curve is determined by the data up to the highest unclipped
// code that at least this many sample observations reach (per channel):
// above it Debevec's curve rests on one or two samples of low weight and on
// the smoothness term.
inline constexpr int kMinTopSupport = 3;
// The bracket's own evidence about the response and the exposure times
// (ExposurePairs): pixels on a grid of about this many positions, compared
// between frames adjacent in exposure where both stored values are in
// [kWellExposedLo, clip level) in every channel. 0.1 of full scale: 8-bit
// sRGB code 26 (linear 0.01), where quantisation and read noise stay at a
// few per cent.
inline constexpr double kPairCandidates = 40000.0;
inline constexpr double kWellExposedLo = 0.1;
// A pair needs this many such pixels to say anything.
inline constexpr int kMinPairPixels = 50;
// Whether one decoding fits the bracket clearly worse than another: its
// misfit (the spread of the frame-to-frame ratios, EvaluatePairs) more than
// this much larger, relative, plus kMisfitSlack absolute (noise-free renders
// have a misfit of a few 1e-3). Decides linear against sRGB for the files'
// own encoding (a warning when it contradicts their tag) and for the
// fallback when recovery is ill-posed. Measured misfits (EvaluatePairs, log units), exact against
// recovered: sRGB renders, 8-bit PNG 0.0352 / 0.0351, JPEG 0.0279 / 0.0298
// (samples/bracket) and 0.0433 / 0.0415 (sunrise, bracket_test), noise-free
// sky 0.0102 / 0.0127; a gamma-2.2 camera: sRGB 0.064 / 0.037 (recovered
// wins); 16-bit linear tagged sRGB: linear 0.0177 / 0.0278, sRGB 1.39.
inline constexpr double kExactFitRel = 0.15;
inline constexpr double kMisfitSlack = 0.003;
// Exposure times against the pixels: the median ratio of two adjacent
// frames' linear values against the ratio of their times. The measured
// ratio is good to about 0.02 stop with the right response (sRGB renders:
// at most 0.022 stop; with a recovered curve, gamma-2.2 camera: 0.07);
// shutter times are nominal
// (1/125 s is 1/128) and a third of a stop is a common error of real
// cameras, so a disagreement above a quarter stop is warned about; a
// longer exposure that is the darker photo (times swapped, a frame from
// another bracket) is refused.
inline constexpr double kExposureWarnStops = 0.25;

struct Frame {
  cv::Mat data;  // CV_8UC3, CV_16UC3 or CV_32FC3, rows of RGB
  // 8/16-bit frames with alpha: CV_8U, 1 where alpha is 0 (the pixel holds
  // no data, as ReadPhoto masks it); empty otherwise. Float frames carry NaN
  // there instead.
  cv::Mat transparent;
  bool linear = false;  // stored values are linear (else display-encoded)
  double exposure_s = 0;
  std::string name;
};

inline int Bits(const Frame& f) {
  return f.data.depth() == CV_8U ? 8 : f.data.depth() == CV_16U ? 16 : 32;
}
inline double FullScale(int depth) {
  return depth == CV_8U ? 255.0 : depth == CV_16U ? 65535.0 : 1.0;
}

inline std::string Num(double v, int precision = 6) {
  std::ostringstream os;
  os.precision(precision);
  os << v;
  return os.str();
}

// A response curve: the linear value of each 8-bit code, per channel.
using Curve = std::vector<std::array<double, 3>>;

// The hat weight of a stored value x in [0, 1] (see the header).
inline double Hat(double x) {
  const double u = 2.0 * x - 1.0;
  const double u2 = u * u, u4 = u2 * u2;
  return std::max(0.0, 1.0 - u4 * u4 * u4);
}

// How stored values become linear sensor values: a function of the stored
// value x in [0, 1] per channel.
struct Linearization {
  enum Kind { kIdentity, kSrgb, kCurve } kind = kIdentity;
  Curve curve;  // kCurve: linear value at x = code / 255, interpolated between codes

  double operator()(double x, int c) const {
    switch (kind) {
      case kIdentity:
        return x;
      case kSrgb:
        return SrgbToLinear(static_cast<float>(x));
      case kCurve: {
        const double pos = std::clamp(x, 0.0, 1.0) * (kCodes - 1);
        const int i = std::min(static_cast<int>(pos), kCodes - 2);
        const double f = pos - i;
        return (1.0 - f) * curve[i][c] + f * curve[i + 1][c];
      }
    }
    return x;
  }
};

struct MergeParams {
  double clip_level = 0.98;
  double noise_floor = 0.002;
  int clip_grow_px = 2;
};

// Per-code tables for integer frames: linear value, unit weight (hat, or 0
// for clipped and dark codes) and the clip flag.
struct SampleTables {
  bool integer = false;
  std::array<std::vector<float>, 3> value;
  std::array<std::vector<float>, 3> weight;
  std::vector<std::uint8_t> clip;
};

SampleTables MakeTables(const Frame& f, const Linearization& lin, const MergeParams& p);

// One channel of one pixel of a frame, exposure-normalised.
struct Sample {
  float value = 0;    // linear / t; NaN where the input is NaN, infinite or negative
  float weight = 0;   // t * hat; 0 for clipped, dark or invalid samples
  bool clip = false;  // the stored value is at or above the clip level
};

// Reads the samples of one frame (its tables follow the response in use).
class FrameSampler {
 public:
  FrameSampler(const Frame& f, const SampleTables& tables, const Linearization& lin,
               const MergeParams& p)
      : f_(f),
        tables_(tables),
        lin_(lin),
        p_(p),
        t_(static_cast<float>(f.exposure_s)),
        inv_t_(static_cast<float>(1.0 / f.exposure_s)) {}

  void Get(int x, int y, Sample out[3]) const {
    if (!f_.transparent.empty() && f_.transparent.at<std::uint8_t>(y, x)) {
      for (int c = 0; c < 3; ++c) out[c] = {kNaN, 0.0f, false};
      return;
    }
    switch (f_.data.depth()) {
      case CV_8U:
        FromCodes(f_.data.ptr<std::uint8_t>(y) + 3 * x, out);
        break;
      case CV_16U:
        FromCodes(f_.data.ptr<std::uint16_t>(y) + 3 * x, out);
        break;
      default:
        FromFloats(f_.data.ptr<float>(y) + 3 * x, out);
        break;
    }
  }

 private:
  template <typename T>
  void FromCodes(const T* in, Sample out[3]) const {
    for (int c = 0; c < 3; ++c) {
      const int z = in[c];
      out[c].value = tables_.value[c][z] * inv_t_;
      out[c].weight = tables_.weight[c][z] * t_;
      out[c].clip = tables_.clip[z] != 0;
    }
  }

  void FromFloats(const float* in, Sample out[3]) const {
    for (int c = 0; c < 3; ++c) {
      const float x = in[c];
      if (!std::isfinite(x) || x < 0.0f) {
        out[c] = {kNaN, 0.0f, false};
      } else if (f_.linear) {
        // Float linear data (EXR, HDR): unclipped radiance, no noise floor.
        out[c] = {x * inv_t_, t_, false};
      } else {
        // Display-encoded floats (MergeFrames with 8/16-bit values).
        const double v = lin_(x, c);
        const bool clipped = x >= p_.clip_level;
        const float w = (clipped || v <= p_.noise_floor) ? 0.0f : static_cast<float>(Hat(x)) * t_;
        out[c] = {static_cast<float>(v) * inv_t_, w, clipped};
      }
    }
  }

  const Frame& f_;
  const SampleTables& tables_;
  const Linearization& lin_;
  const MergeParams& p_;
  float t_, inv_t_;
};

// How the response is chosen (bracket.cc, from the options and the files).
struct ResponseChoice {
  ResponseMethod method = ResponseMethod::kAuto;
  bool linear_input = false;  // the files hold linear values (float, or tagged linear)
  bool float_input = false;   // float files
  bool recover = false;       // recover a curve from the bracket
  double ratio = 1.0;         // longest / shortest exposure
};

// The shift of each frame (input order; the reference frame's is 0), and
// per frame whether and how well it was aligned (merged->frames) and what
// went wrong (merged->warnings). `order`: frame indices by exposure,
// shortest first.
std::vector<Eigen::Vector2d> AlignFrames(const std::vector<Frame>& frames,
                                         const std::vector<SampleTables>& tables,
                                         const Linearization& lin, const MergeParams& params,
                                         const std::vector<int>& order,
                                         const BracketOptions& options, MergedBracket* merged);

// The response in use (*lin, and *tables made with it), and what the
// bracket says about it and about the exposure times (merged->response_used,
// response_check, response_curve, exposure_disagreement_stops, warnings).
// Throws InputError when the exposure times contradict the photos.
void DecideResponse(const std::vector<Frame>& frames, const std::vector<int>& order,
                    const std::vector<Eigen::Vector2d>& shifts, const MergeParams& params,
                    const ResponseChoice& choice, Linearization* lin,
                    std::vector<SampleTables>* tables, MergedBracket* merged);

// The merged radiance and mask (on `threads`, core/parallel.h), the clipped and invalid fractions
// and the warning about pixels clipped in every frame (merged->clipped_warning).
void MergeBands(const std::vector<Frame>& frames, const std::vector<SampleTables>& tables,
                const Linearization& lin, const MergeParams& params, const std::vector<int>& order,
                const std::vector<Eigen::Vector2d>& shifts, int threads, MergedBracket* merged);

}  // namespace mb::bracket_internal
