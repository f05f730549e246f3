#pragma once
// Exposure brackets: from several photos of the same scene at different
// exposure times to one linear HDR radiance image (docs/algorithms.md, exposure brackets).
//
// What a merged value means: radiance = linear sensor value / exposure time,
// in the reference frame's pixel grid (OpenCV pixel convention, core/image.h),
// where the linear sensor value is in units of full scale (1 = the clipping
// point of an sRGB-like camera). So a scene point that an sRGB camera records
// as code 128 (linear 0.2158) at 1/100 s has radiance 21.58.
//
// The steps:
// 1. Response (ResponseMethod): how stored values become linear sensor
//    values. Float input (EXR, HDR, float TIFF) and integer files that say
//    they are linear (camera RAW through OIIO) are linear already. 8/16-bit
//    display-encoded input needs a response curve: the sRGB decoding, or one
//    recovered from the bracket itself with OpenCV's Debevec-Malik (1997) or
//    Robertson (2003) calibration. A recovered curve is defined only up to a
//    scale; its shape is compared with the sRGB and the linear decodings and
//    it is scaled to the closer one at mid-grey (the geometric mean of curve
//    / decoding over codes 96..160 is 1). Under `auto` the exact decodings
//    are also tried on the bracket's own evidence (frames adjacent in
//    exposure, well-exposed unclipped pixels: the spread of their ratios
//    against the times' ratio); one that fits as well as the recovered curve
//    is used instead (bracket.cc kExactFitRel). The samples are pixels that
//    are smooth in every (aligned) frame, spread evenly over the log radiance
//    range. Codes above the highest unclipped one the samples reach or below
//    the darkest are not determined by the data: there the curve follows the
//    closer decoding's shape from the last code determined, never above 1
//    (full scale), and clipped codes read 1 (a lower bound). With a
//    constant exposure ratio (as cameras bracket) the data fix the curve only
//    up to a wobble periodic in log exposure; Debevec's smoothness term
//    removes it (its weight is tuned for that, see bracket.cc), Robertson has
//    none, and on such brackets its curve usually fails the monotonicity
//    check. Recovery needs at least two distinct exposure times and samples
//    over most of the code range; when it is ill-posed (or the curve comes
//    out non-monotonic) the sRGB decoding is used instead and
//    `response_used` says why (with a warning when the method was asked for).
// 2. Alignment (hand-held brackets move by a few pixels): each frame's
//    translation relative to the reference frame (the middle exposure),
//    estimated with sub-pixel accuracy inside `align_region` (e.g. the
//    detected ball). Frames are aligned to their neighbour in exposure order
//    (neighbours resolve the most radiance in common) and the translations
//    are chained to the reference. A pair is compared on the exposure-
//    normalised maximum channel, clamped to the range of radiance both
//    frames resolve (above the darker one's noise floor, below the brighter
//    one's clipping level) and expressed in the darker frame's sRGB encoding
//    (where 8-bit noise is nearly uniform): so a sun clipped in one frame is a
//    plateau of the same value in both, and a frame that shows nothing but
//    the sun still aligns by it (to a few tenths of a pixel: the frame's
//    align_pixels says how much it had). OpenCV phase correlation gives the
//    coarse shift, then ECC (Evangelidis and Psarakis 2008,
//    cv::findTransformECC, MOTION_TRANSLATION) refines it on an image
//    pyramid. Each frame is resampled bilinearly (linear values, before
//    merging) onto the reference grid.
// 3. Merge: per pixel and channel, the weighted mean of value / time over
//    the frames where the sample is usable: weight = t * hat(stored value),
//    hat(x) = 1 - (2x - 1)^12 (flat in the mid-tones, falling at both ends),
//    zero for clipped pixels (a stored value >= clip_level in any channel:
//    JPEG shares chroma between neighbours and cameras mix the channels of a
//    saturated pixel, so its other channels are not trusted either; the
//    clipped area is grown by clip_grow_px to cover JPEG ringing and
//    resampling), for samples under the noise floor, and for NaN, infinite
//    or negative input and transparent pixels (alpha 0 in a file with alpha:
//    no data, as core/image_io.h ReadPhoto masks them for a single photo;
//    `mirrorball merge` and `unwrap` with several photos both merge here). For float linear input
//    (hat = 1) the mean is sum(v) / sum(t), exact for noise-free data. A pixel with no usable
//    sample gets, in that order: the darkest frame's value when it is clipped there (a lower bound;
//    mask kMaskClipped), else the longest unclipped exposure's value (dark everywhere: noisy but
//    not biased), else no value (kMaskInvalid, radiance 0).

#include <array>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json_fwd.hpp>

#include "core/image.h"
#include "core/image_io.h"

namespace mb {

enum class ResponseMethod {
  kAuto,       // linear for float/linear input, else Debevec (sRGB when it is ill-posed)
  kLinear,     // stored values are linear sensor values
  kSrgb,       // stored values are sRGB-encoded (IEC 61966-2-1), 8/16-bit input only
  kDebevec,    // recover the curve (OpenCV CalibrateDebevec), 8/16-bit input only
  kRobertson,  // recover the curve (OpenCV CalibrateRobertson), 8/16-bit input only
};

// "auto", "linear", "srgb", "debevec", "robertson".
bool ResponseMethodFromName(const std::string& name, ResponseMethod* method);
std::string ResponseMethodName(ResponseMethod method);

// Values of MergedBracket::mask (per pixel: the worst of its channels).
inline constexpr std::uint8_t kMaskOk = 0;
inline constexpr std::uint8_t kMaskClipped =
    1;  // clipped in every frame: radiance is a lower bound
inline constexpr std::uint8_t kMaskInvalid =
    2;  // no usable sample (NaN/Inf/negative, or off-frame)

struct BracketOptions {
  // Exposure times in seconds, one per photo in the given order (each > 0),
  // overriding the files' EXIF ExposureTime. Empty (default): from EXIF.
  std::vector<double> exposures_s;
  ResponseMethod response = ResponseMethod::kAuto;  // Default auto.
  // Worker threads of the alignment and the merge; 0 (default): the
  // hardware's. The result does not depend on it (core/parallel.h).
  int threads = 0;
  // Estimate and undo each frame's translation to the reference. Default on.
  bool align = true;
  // (cx, cy, r) in pixels of the reference frame: only this disc is used to
  // estimate the translation (e.g. the detected ball, so that a moving
  // background does not count). r > 0. Default none: the whole frame.
  std::optional<Eigen::Vector3d> align_region;
  // A frame that seems to move more than this (pixels) is not aligned (shift
  // 0, a warning): it is more likely a failure than camera shake. > 0.
  // Default 16.
  double max_shift_px = 16.0;
  // Refuse photos above this many megapixels (ReadOptions::max_megapixels).
  // > 0. Default kDefaultMaxMegapixels (200), as for every reader.
  double max_megapixels = kDefaultMaxMegapixels;
  // Stored values at or above this fraction of full scale are clipped (8-bit:
  // codes >= 250; 16-bit linear files from RAW converters: 0.98 of 65535).
  // Float linear input (EXR, HDR) is radiance and never clipped. In
  // (0.5, 1]. Default 0.98.
  double clip_level = 0.98;
  // Linear sensor values (fraction of full scale) at or below this are
  // noise: weight 0 while another frame has a usable sample. Not for float
  // linear input. In [0, 0.1]. Default 0.002 (about sRGB code 6 of 255).
  double noise_floor = 0.002;
  // Clipped areas are grown by this many pixels before merging (JPEG ringing
  // near a clipped sun, resampling). In [0, 16]. Default 2.
  int clip_grow_px = 2;

  // Empty when valid; else what is wrong, naming the option.
  std::string ValidationError() const;
};

struct BracketFrameInfo {
  std::string path;             // file name (or the name given to MergeFrames)
  double exposure_s = 0;        // exposure time used
  std::string exposure_source;  // "exif", "given" (--exposures / MergeFrames)
  // Translation of this frame's content relative to the reference frame: a
  // scene point at pixel x in the reference is at x + shift_px here. Zero for
  // the reference and when not aligned.
  Eigen::Vector2d shift_px = Eigen::Vector2d::Zero();
  bool aligned = false;          // shift estimated (false: reference, --no-align, or failed)
  double align_correlation = 0;  // ECC correlation coefficient of the last step (in [-1, 1])
  // Pixels above the noise floor in both this frame and the neighbour it was
  // aligned to: what the shift rests on (a frame showing only the sun has a
  // handful, and a shift good to a few tenths of a pixel; warned below 50).
  int align_pixels = 0;
  double clipped_fraction = 0;  // samples (pixels x channels) at or above clip_level
  double dark_fraction = 0;     // samples at or below the noise floor
  double invalid_fraction = 0;  // NaN, infinite or negative samples
};

struct MergedBracket {
  // Linear RGB, value = linear sensor value / exposure_s (see the top of this
  // file), on the reference frame's pixel grid.
  Image radiance;
  // width * height, row-major: kMaskOk, kMaskClipped or kMaskInvalid.
  std::vector<std::uint8_t> mask;
  int reference_index = 0;  // the frame the others are aligned to (the middle exposure)
  std::vector<BracketFrameInfo> frames;  // in input order
  // What turned stored values into linear ones, e.g. "debevec (recovered)",
  // "linear (float input)", "srgb (fallback: ...)".
  std::string response_used;
  // 8/16-bit input: the linear value per 8-bit code (256 entries, R, G, B),
  // for 16-bit input interpolated between codes. Empty otherwise.
  std::vector<std::array<float, 3>> response_curve;
  // What the bracket itself says about its response (8/16-bit input; NaN
  // where not computed): the misfit of each decoding (log units: the mean
  // absolute deviation of frame-to-frame ratios of well-exposed pixels from
  // their pair's median; the right decoding leaves only noise), and how far
  // the recovered curve's shape is from the sRGB and the linear decodings
  // (RMS of the log difference after the best scale). `looks_like`: "srgb",
  // "linear", or empty when nothing was compared.
  struct ResponseCheck {
    double misfit_srgb = std::numeric_limits<double>::quiet_NaN();
    double misfit_linear = std::numeric_limits<double>::quiet_NaN();
    double misfit_recovered = std::numeric_limits<double>::quiet_NaN();
    double shape_to_srgb = std::numeric_limits<double>::quiet_NaN();
    double shape_to_linear = std::numeric_limits<double>::quiet_NaN();
    std::string looks_like;
  } response_check;
  // Per pair of frames adjacent in exposure (shortest first): the ratio of
  // their pixels' linear values (median over well-exposed, unclipped pixels)
  // against the ratio of their exposure times, in stops (log2 of measured /
  // stated; NaN: too few pixels in common). Above 0.25 stop: a warning.
  std::vector<double> exposure_disagreement_stops;
  double clipped_fraction = 0;  // of the pixels: clipped in every frame
  double invalid_fraction = 0;  // of the pixels: no usable sample
  // Things a user should know (a frame not aligned, a fallback); empty when
  // all went as planned.
  std::vector<std::string> warnings;
  // The one of `warnings` about pixels clipped in every frame, of the whole
  // frame (empty: none). `unwrap` says it of the ball instead.
  std::string clipped_warning;
  double seconds = 0;  // wall-clock time of the whole call
  struct Timings {
    double read_s = 0;      // reading and converting the photos (MergeFrames: converting)
    double align_s = 0;     // statistics and alignment
    double response_s = 0;  // response recovery
    double merge_s = 0;     // resampling and combining
  } timings;

  // For report.json: everything above but the pixels.
  nlohmann::json ToJson() const;
};

// Reads, validates and merges the photos of one bracket (grey is repeated
// into R, G, B; an alpha channel marks transparent pixels, then is dropped).
// Throws InputError
// naming the file and the problem for: an unreadable file, sizes that differ
// from the reference frame's by more than 10 % (frames cropped by hand to
// slightly different sizes are placed centred on the reference frame's grid,
// with a warning, and aligned from there; their pixels outside it hold no
// data),
// mixed bit depths or channel counts, a missing exposure time (suggests
// --exposures; a single photo without one gets 1 s and a warning), duplicate
// exposure times, every frame clipped or dark, fewer distinct exposures than
// the chosen response needs (Debevec, Robertson: 2), a response that does not
// apply to the input (srgb/debevec/robertson on float files), bad options.
MergedBracket MergeBracket(const std::vector<std::string>& paths, const BracketOptions& options);

// The same for frames already in memory (tests). Values as ReadImage gives
// them with to_linear = false: Encoding::kSrgb means display-encoded values
// in [0, 1] (8/16-bit files; the sRGB decoding or a recovered response
// applies), Encoding::kLinear means linear values (float files). 1 (grey), 3
// or 4 (alpha ignored) channels. `names` (one per frame, or empty for
// "frame 0", ...) name the frames in messages. options.exposures_s, when not
// empty, overrides `exposures_s`.
MergedBracket MergeFrames(const std::vector<Image>& frames, const std::vector<double>& exposures_s,
                          const std::vector<std::string>& names, const BracketOptions& options);

}  // namespace mb
