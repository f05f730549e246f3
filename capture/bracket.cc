#include "capture/bracket.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <sstream>
#include <type_traits>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/photo.hpp>
#include <opencv2/video/tracking.hpp>

#include "core/check.h"
#include "core/error.h"
#include "core/image_io.h"
#include "core/timer.h"

namespace mb {
namespace {

constexpr int kCodes = 256;  // codes of the response curve (8-bit)
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// Two exposure times closer than this (relative) are the same exposure.
constexpr double kSameExposureRel = 1e-3;
// Response recovery is ill-posed below this exposure ratio (longest /
// shortest): the frames hardly differ.
constexpr double kMinExposureRatio = 1.5;
// Alignment works on the region downscaled by an integer factor to at most
// this many pixels (ECC cost is linear in it; 1 MP keeps a 24 MP frame's
// shift error under 0.1 px) ...
constexpr double kAlignMaxPixels = 1.0e6;
// ... with a pyramid whose coarsest level has at most this many pixels
// (phase correlation there gives the starting shift).
constexpr double kAlignCoarsePixels = 160.0 * 160.0;
// A frame pair needs this many pixels usable in both to be aligned.
constexpr int kAlignMinPixels = 100;
// ... of which this many must be above the noise floor in both (a sun of
// two pixels still aligns to a few tenths of a pixel) ...
constexpr int kAlignMinInformative = 2;
// ... and below this many the result is flagged as weak.
constexpr int kAlignWeakPixels = 50;
// Shifts below this are not resampled: far below what the alignment
// resolves, and an unmoved frame stays exact.
constexpr double kMinWarpPx = 1.0 / 64;
// Rows per band of the final merge (bands are processed in parallel).
constexpr int kMergeBandRows = 64;
// Response recovery: n x n samples for Debevec (OpenCV solves its system by
// a dense SVD whose cost grows with the cube of the sample count: 100
// samples x 5 frames take ~0.1 s per channel), more for Robertson (it
// iterates over the sample image, cheap).
constexpr int kDebevecSamplesSide = 10;
constexpr int kRobertsonSamplesSide = 64;
// Debevec's smoothness weight. With a constant exposure ratio r (as every
// camera brackets) the data determine the curve only up to a perturbation
// periodic in log exposure with period log r; only the smoothness term
// removes it, and OpenCV's default (10) leaves a +-8 % wobble at 3 EV steps.
// 150 for 100 samples x 5 frames (measured on rendered sRGB brackets: median
// merge error 2.4 %, against 2.2 % with the exact curve and 4.4 % with 10);
// scaled with the square root of the number of data equations so that the
// balance stays the same.
constexpr double kDebevecLambdaAt500 = 150.0;
float DebevecLambda(int samples, int frames) {
  return static_cast<float>(kDebevecLambdaAt500 * std::sqrt(samples * frames / 500.0));
}
// ECC's own Gaussian pre-filter (1 = none): the pyramid levels are already
// area-averaged, and at the finest level blurring costs accuracy on JPEG
// brackets (0.05 px shift error unblurred, 0.1 px with OpenCV's default 5).
constexpr int kEccBlurPx = 1;
// Candidate positions for the samples (a grid over the image).
constexpr int kSampleCandidates = 40000;
// The mid-grey codes over which a recovered curve is scaled to the sRGB
// decoding (see the header).
constexpr int kMidGreyLo = 96, kMidGreyHi = 160;
// Recovery is ill-posed when the samples cover less than this fraction of
// the usable codes.
constexpr double kMinCodeCoverage = 0.5;
// A recovered curve is determined by the data up to the highest unclipped
// code that at least this many sample observations reach (per channel):
// above it Debevec's curve rests on one or two samples of low weight and on
// the smoothness term.
constexpr int kMinTopSupport = 3;
// The bracket's own evidence about the response and the exposure times
// (ExposurePairs): pixels on a grid of about this many positions, compared
// between frames adjacent in exposure where both stored values are in
// [kWellExposedLo, clip level) in every channel. 0.1 of full scale: 8-bit
// sRGB code 26 (linear 0.01), where quantisation and read noise stay at a
// few per cent.
constexpr double kPairCandidates = 40000.0;
constexpr double kWellExposedLo = 0.1;
// A pair needs this many such pixels to say anything.
constexpr int kMinPairPixels = 50;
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
constexpr double kExactFitRel = 0.15;
constexpr double kMisfitSlack = 0.003;
// Exposure times against the pixels: the median ratio of two adjacent
// frames' linear values against the ratio of their times. The measured
// ratio is good to about 0.02 stop with the right response (sRGB renders:
// at most 0.022 stop; with a recovered curve, gamma-2.2 camera: 0.07);
// shutter times are nominal
// (1/125 s is 1/128) and a third of a stop is a common error of real
// cameras, so a disagreement above a quarter stop is warned about; a
// longer exposure that is the darker photo (times swapped, a frame from
// another bracket) is refused.
constexpr double kExposureWarnStops = 0.25;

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

int Bits(const Frame& f) {
  return f.data.depth() == CV_8U ? 8 : f.data.depth() == CV_16U ? 16 : 32;
}
double FullScale(int depth) { return depth == CV_8U ? 255.0 : depth == CV_16U ? 65535.0 : 1.0; }

std::string Num(double v, int precision = 6) {
  std::ostringstream os;
  os.precision(precision);
  os << v;
  return os.str();
}

// A response curve: the linear value of each 8-bit code, per channel.
using Curve = std::vector<std::array<double, 3>>;

// The hat weight of a stored value x in [0, 1] (see the header).
double Hat(double x) {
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

SampleTables MakeTables(const Frame& f, const Linearization& lin, const MergeParams& p) {
  SampleTables t;
  if (f.data.depth() == CV_32F) return t;
  t.integer = true;
  const int n = f.data.depth() == CV_8U ? 256 : 65536;
  const double scale = 1.0 / (n - 1);
  t.clip.resize(n);
  for (int c = 0; c < 3; ++c) {
    t.value[c].resize(n);
    t.weight[c].resize(n);
  }
  for (int z = 0; z < n; ++z) {
    const double x = z * scale;
    const bool clipped = x >= p.clip_level;
    t.clip[z] = clipped ? 1 : 0;
    for (int c = 0; c < 3; ++c) {
      const double v = lin(x, c);
      t.value[c][z] = static_cast<float>(v);
      t.weight[c][z] = (clipped || v <= p.noise_floor) ? 0.0f : static_cast<float>(Hat(x));
    }
  }
  return t;
}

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

// ----------------------------------------------------------------- input

cv::Mat ToMat3(const Image& image, int depth, const std::string& name) {
  if (image.channels < 1 || image.channels > 4) {
    throw InputError(name + ": has " + std::to_string(image.channels) +
                     " channels (a bracket needs grey, RGB or RGBA frames)");
  }
  // Grey (and grey + alpha) is repeated into R, G, B; alpha is ignored.
  const int src_c = image.channels;
  const int map[3] = {0, src_c >= 3 ? 1 : 0, src_c >= 3 ? 2 : 0};
  cv::Mat out(image.height, image.width, CV_MAKETYPE(depth, 3));
  const double scale = FullScale(depth);
  for (int y = 0; y < image.height; ++y) {
    const float* in = image.row(y);
    for (int x = 0; x < image.width; ++x) {
      for (int c = 0; c < 3; ++c) {
        const float v = in[x * src_c + map[c]];
        if (depth == CV_32F) {
          out.ptr<float>(y)[x * 3 + c] = v;
        } else {
          const double q = std::round(std::clamp(static_cast<double>(v), 0.0, 1.0) * scale);
          if (depth == CV_8U) {
            out.ptr<std::uint8_t>(y)[x * 3 + c] = static_cast<std::uint8_t>(q);
          } else {
            out.ptr<std::uint16_t>(y)[x * 3 + c] = static_cast<std::uint16_t>(q);
          }
        }
      }
    }
  }
  return out;
}

// Where an 8/16-bit file's alpha channel is 0 (CV_8U, 1 there), or empty
// when it has no alpha channel or no transparent pixel.
cv::Mat TransparentPixels(const IntegerPixels& px) {
  const int a = px.metadata.alpha_channel;
  if (a < 0 || a >= px.channels) return {};
  cv::Mat out(px.height, px.width, CV_8U);
  bool any = false;
  const size_t n = static_cast<size_t>(px.width) * px.height;
  for (size_t i = 0; i < n; ++i) {
    const size_t k = i * px.channels + a;
    const bool clear = px.bits == 8 ? px.bytes[k] == 0 : px.words[k] == 0;
    out.data[i] = clear ? 1 : 0;
    any = any || clear;
  }
  return any ? out : cv::Mat();
}

// 8/16-bit pixels as a 3-channel Mat (grey repeated, alpha dropped).
cv::Mat IntegerToMat3(const IntegerPixels& px, const std::string& name) {
  const int depth = px.bits == 8 ? CV_8U : CV_16U;
  void* data = px.bits == 8 ? static_cast<void*>(const_cast<std::uint8_t*>(px.bytes.data()))
                            : static_cast<void*>(const_cast<std::uint16_t*>(px.words.data()));
  const cv::Mat in(px.height, px.width, CV_MAKETYPE(depth, px.channels), data);
  cv::Mat out;
  switch (px.channels) {
    case 1:
      cv::cvtColor(in, out, cv::COLOR_GRAY2RGB);
      break;
    case 2: {
      cv::Mat grey;
      cv::extractChannel(in, grey, 0);
      cv::cvtColor(grey, out, cv::COLOR_GRAY2RGB);
      break;
    }
    case 3:
      out = in.clone();
      break;
    case 4:
      cv::cvtColor(in, out, cv::COLOR_RGBA2RGB);
      break;
    default:
      throw InputError(name + ": has " + std::to_string(px.channels) +
                       " channels (a bracket needs grey, RGB or RGBA frames)");
  }
  return out;
}

void CheckExposures(const std::vector<Frame>& frames) {
  for (const Frame& f : frames) {
    if (!std::isfinite(f.exposure_s) || f.exposure_s <= 0.0) {
      throw InputError(f.name + ": exposure time " + Num(f.exposure_s) + " s is not positive");
    }
  }
  for (size_t i = 0; i < frames.size(); ++i) {
    for (size_t k = i + 1; k < frames.size(); ++k) {
      const double a = frames[i].exposure_s, b = frames[k].exposure_s;
      if (std::abs(a - b) <= kSameExposureRel * std::max(a, b)) {
        throw InputError(frames[k].name + ": has the same exposure time (" + Num(b) + " s) as " +
                         frames[i].name +
                         "; a bracket needs distinct exposures (give the right ones with "
                         "--exposures, or leave the duplicate out)");
      }
    }
  }
}

void CheckSameFormat(const std::vector<Frame>& frames) {
  const Frame& a = frames[0];
  for (const Frame& f : frames) {
    if (f.data.cols != a.data.cols || f.data.rows != a.data.rows) {
      throw InputError(f.name + ": is " + std::to_string(f.data.cols) + " x " +
                       std::to_string(f.data.rows) + " but " + a.name + " is " +
                       std::to_string(a.data.cols) + " x " + std::to_string(a.data.rows) +
                       " (the frames of a bracket must have the same size)");
    }
    if (f.data.depth() != a.data.depth() || f.linear != a.linear) {
      auto describe = [](const Frame& x) {
        return std::to_string(Bits(x)) + "-bit " + (x.linear ? "linear" : "display-encoded");
      };
      throw InputError(f.name + ": is " + describe(f) + " but " + a.name + " is " + describe(a) +
                       " (the frames of a bracket must have the same bit depth and encoding)");
    }
  }
}

// ------------------------------------------------------------ statistics

struct FrameStats {
  double clipped = 0, dark = 0, invalid = 0;
};

FrameStats ComputeStats(const Frame& f, const SampleTables& tables, const Linearization& lin,
                        const MergeParams& p) {
  const double n = 3.0 * f.data.total();
  FrameStats st;
  if (tables.integer) {
    const int codes = f.data.depth() == CV_8U ? 256 : 65536;
    std::vector<std::array<double, 3>> hist(codes, {0, 0, 0});
    for (int y = 0; y < f.data.rows; ++y) {
      const std::uint8_t* clear = f.transparent.empty() ? nullptr : f.transparent.ptr(y);
      for (int i = 0; i < f.data.cols * 3; ++i) {
        if (clear && clear[i / 3]) {
          st.invalid += 1;
          continue;
        }
        const int z = f.data.depth() == CV_8U ? f.data.ptr<std::uint8_t>(y)[i]
                                              : f.data.ptr<std::uint16_t>(y)[i];
        hist[z][i % 3] += 1;
      }
    }
    for (int z = 0; z < codes; ++z) {
      for (int c = 0; c < 3; ++c) {
        if (tables.clip[z]) {
          st.clipped += hist[z][c];
        } else if (tables.value[c][z] <= p.noise_floor) {
          st.dark += hist[z][c];
        }
      }
    }
  } else {
    for (int y = 0; y < f.data.rows; ++y) {
      const float* in = f.data.ptr<float>(y);
      for (int i = 0; i < f.data.cols * 3; ++i) {
        const float x = in[i];
        if (!std::isfinite(x) || x < 0.0f) {
          st.invalid += 1;
        } else if (!f.linear) {
          if (x >= p.clip_level) {
            st.clipped += 1;
          } else if (lin(x, i % 3) <= p.noise_floor) {
            st.dark += 1;
          }
        }
      }
    }
  }
  st.clipped /= n;
  st.dark /= n;
  st.invalid /= n;
  return st;
}

// ------------------------------------------------------------- alignment

// What a frame shows for alignment, over a crop, downscaled by `scale`: the
// log of the exposure-normalised maximum channel, where clipped pixels hold
// the log of their clipping level (a lower bound of the truth) and dark ones
// that of the noise floor (an upper bound). Two frames are compared after
// clamping both to the range that both resolve (EstimateShift): then a sun
// clipped in the brighter frame is a plateau of the same value in both, and
// its outline and the unclipped ring around it align the frames even when
// the darker one shows nothing else.
struct AlignImage {
  cv::Mat log_max;         // CV_32F
  cv::Mat valid;           // CV_8U, 255 where the frame has data (and inside the disc)
  double log_floor = 0.0;  // log(noise floor / t)
  double log_clip = 0.0;   // log(clip level / t); +inf for float linear input
  double exposure_s = 1.0;
  bool float_linear = false;
};

// For float linear input (no clipping, no noise floor): values below this
// (fraction of 1) are taken as the floor, so that log stays finite.
constexpr double kFloatFloor = 1e-12;

AlignImage MakeAlignImage(const Frame& f, const SampleTables& tables, const Linearization& lin,
                          const MergeParams& p, const cv::Rect& crop, int scale,
                          const std::optional<Eigen::Vector3d>& disc) {
  AlignImage a;
  const double t = f.exposure_s;
  const bool float_linear = f.linear && f.data.depth() == CV_32F;
  // The clip level and the floor as linear sensor values (the channels share
  // the response's scale closely enough for bounds).
  const double clip_v = float_linear ? INFINITY : std::max(lin(p.clip_level, 1), 1e-12);
  const double floor_v = float_linear ? kFloatFloor : std::max(p.noise_floor, kFloatFloor);
  a.log_floor = std::log(floor_v / t);
  a.log_clip = float_linear ? INFINITY : std::log(clip_v / t);
  a.exposure_s = t;
  a.float_linear = float_linear;
  const float log_floor = static_cast<float>(a.log_floor);
  const float log_clip = static_cast<float>(float_linear ? 1e30 : a.log_clip);
  const FrameSampler sampler(f, tables, lin, p);
  cv::Mat lum(crop.height, crop.width, CV_32F), ok(crop.height, crop.width, CV_32F);
  cv::parallel_for_(cv::Range(0, crop.height), [&](const cv::Range& r) {
    Sample px[3];
    for (int y = r.start; y < r.end; ++y) {
      float* l = lum.ptr<float>(y);
      float* o = ok.ptr<float>(y);
      for (int x = 0; x < crop.width; ++x) {
        sampler.Get(crop.x + x, crop.y + y, px);
        bool usable =
            std::isfinite(px[0].value) && std::isfinite(px[1].value) && std::isfinite(px[2].value);
        if (usable && disc) {
          const double dx = crop.x + x - disc->x(), dy = crop.y + y - disc->y();
          usable = dx * dx + dy * dy <= disc->z() * disc->z();
        }
        float value = 0.0f;
        if (usable) {
          const float m = std::max({px[0].value, px[1].value, px[2].value});
          if (px[0].clip || px[1].clip || px[2].clip) {
            value = log_clip;
          } else if (!(m * t > floor_v)) {
            value = log_floor;
          } else {
            value = std::min(std::log(m), log_clip);
          }
        }
        l[x] = value;
        o[x] = usable ? 1.0f : 0.0f;
      }
    }
  });
  cv::Mat log_sum = lum, count = ok;
  if (scale > 1) {
    const cv::Size small(crop.width / scale, crop.height / scale);
    cv::resize(lum, log_sum, small, 0, 0, cv::INTER_AREA);
    cv::resize(ok, count, small, 0, 0, cv::INTER_AREA);
  }
  // INTER_AREA averaged value * ok and ok: a pixel has data when all of its
  // block had.
  a.valid = count >= 0.999f;
  cv::divide(log_sum, cv::max(count, 1e-6f), a.log_max);
  a.log_max.setTo(0.0f, ~a.valid);
  return a;
}

// Fills unusable pixels with a smooth continuation of the usable ones
// (normalised box filtering), so that blurring and gradients near the mask
// edge do not see a step.
cv::Mat FillInvalid(const cv::Mat& image, const cv::Mat& valid) {
  cv::Mat m, num, den;
  valid.convertTo(m, CV_32F, 1.0 / 255.0);
  cv::Mat masked = image.mul(m);
  const int k = 2 * std::max(3, std::min(image.cols, image.rows) / 16) + 1;
  cv::boxFilter(masked, num, CV_32F, {k, k});
  cv::boxFilter(m, den, CV_32F, {k, k});
  double mean = 0.0;
  const int n = cv::countNonZero(valid);
  if (n > 0) mean = cv::sum(masked)[0] / n;
  cv::Mat fill = num / cv::max(den, 1e-6);
  fill.setTo(mean, den < 1e-3);
  cv::Mat out = fill.clone();
  image.copyTo(out, valid);
  return out;
}

struct PairShift {
  bool ok = false;
  Eigen::Vector2d shift = Eigen::Vector2d::Zero();  // content of a at x is at x + shift in b
  double correlation = 0.0;
  int pixels = 0;  // pixels above the noise floor in both frames
  std::string problem;
};

// `valid` (CV_8U) moved by `shift`: out(x + shift) = valid(x).
cv::Mat ShiftMask(const cv::Mat& valid, const Eigen::Vector2d& shift) {
  cv::Mat out;
  const cv::Mat m = (cv::Mat_<double>(2, 3) << 1, 0, shift.x(), 0, 1, shift.y());
  cv::warpAffine(valid, out, m, valid.size(), cv::INTER_NEAREST, cv::BORDER_CONSTANT, 0);
  return out;
}

// Half the size (INTER_AREA); a mask pixel stays usable when its whole block was.
void Halve(const cv::Mat& image, const cv::Mat& valid, cv::Mat* image_half, cv::Mat* valid_half) {
  const cv::Size half(image.cols / 2, image.rows / 2);
  const cv::Rect even(0, 0, half.width * 2, half.height * 2);
  cv::resize(image(even), *image_half, half, 0, 0, cv::INTER_AREA);
  cv::Mat vf, vh;
  valid(even).convertTo(vf, CV_32F, 1.0 / 255.0);
  cv::resize(vf, vh, half, 0, 0, cv::INTER_AREA);
  *valid_half = vh >= 0.999f;
}

// The translation between two alignment images (same crop and scale).
PairShift EstimateShift(const AlignImage& a, const AlignImage& b, double max_shift) {
  PairShift result;
  // The range both frames resolve (log radiance).
  const double lo = std::max(a.log_floor, b.log_floor), hi = std::min(a.log_clip, b.log_clip);
  if (!(hi > lo)) {
    result.problem = "the two exposures resolve no common range of radiance";
    return result;
  }
  // Compared in the darker frame's display encoding (sRGB of its sensor
  // value): there the noise of an 8-bit frame is nearly uniform, where in log
  // it explodes towards the noise floor. Float linear input stays in log.
  const double t_dark = std::min(a.exposure_s, b.exposure_s);
  auto clamp = [&](const AlignImage& x) {
    cv::Mat c = cv::max(cv::min(x.log_max, hi), lo);
    if (!x.float_linear) {
      cv::Mat e;
      cv::exp(c + std::log(t_dark), e);
      for (int y = 0; y < e.rows; ++y) {
        float* row = e.ptr<float>(y);
        for (int i = 0; i < e.cols; ++i) row[i] = LinearToSrgb(row[i]);
      }
      c = e;
    }
    c.setTo(0.0f, ~x.valid);
    return c;
  };
  const cv::Mat ca = clamp(a), cb = clamp(b);
  // Pixels above the floor in both carry the information (the outline of a
  // plateau clipped in one of them too).
  const float above_floor = a.float_linear
                                ? static_cast<float>(lo + 1e-4)
                                : LinearToSrgb(static_cast<float>(std::exp(lo) * t_dark)) * 1.0001f;
  const cv::Mat lit = (ca > above_floor) & (cb > above_floor) & a.valid & b.valid;
  const int usable = cv::countNonZero(lit);
  result.pixels = usable;
  if (usable < kAlignMinInformative) {
    result.problem = "only " + std::to_string(usable) + " pixels show more than noise in both";
    return result;
  }
  // Pyramid: level 0 = the alignment images, each next level half the size.
  std::vector<cv::Mat> ia{FillInvalid(ca, a.valid)}, ib{FillInvalid(cb, b.valid)};
  std::vector<cv::Mat> va{a.valid}, vb{b.valid};
  while (static_cast<double>(ia.back().total()) > kAlignCoarsePixels && ia.back().cols >= 64 &&
         ia.back().rows >= 64) {
    cv::Mat x, vx, y, vy;
    Halve(ia.back(), va.back(), &x, &vx);
    Halve(ib.back(), vb.back(), &y, &vy);
    // A level is only worth it while it keeps enough usable pixels.
    if (cv::countNonZero(vx & vy) < kAlignMinPixels) break;
    ia.push_back(x);
    va.push_back(vx);
    ib.push_back(y);
    vb.push_back(vy);
  }
  const int levels = static_cast<int>(ia.size());
  const double coarse_scale = std::ldexp(1.0, levels - 1);
  // Coarse: phase correlation (a global search) on the coarsest level.
  cv::Mat window;
  cv::createHanningWindow(window, ia.back().size(), CV_32F);
  const cv::Point2d pc = cv::phaseCorrelate(ia.back(), ib.back(), window);
  Eigen::Vector2d shift(pc.x, pc.y);  // in coarsest-level pixels
  if (!(shift.norm() * coarse_scale <= max_shift)) shift.setZero();
  // Fine: ECC from the coarsest level down. A coarse level that fails only
  // loses its refinement; the finest must succeed.
  for (int level = levels - 1; level >= 0; --level) {
    // ECC's mask is in b's grid: usable in b, and in a where b's pixel came
    // from; eroded so that its blur and gradients stay off unusable pixels.
    cv::Mat mask = vb[level] & ShiftMask(va[level], shift);
    cv::erode(mask, mask, cv::Mat());
    const int usable_here = cv::countNonZero(mask);
    cv::Mat warp = (cv::Mat_<float>(2, 3) << 1, 0, shift.x(), 0, 1, shift.y());
    std::string problem;
    if (usable_here < kAlignMinPixels / 2) {
      problem = "only " + std::to_string(usable_here) + " pixels usable in both frames";
    } else {
      try {
        result.correlation = cv::findTransformECC(
            ia[level], ib[level], warp, cv::MOTION_TRANSLATION,
            cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 50, 1e-6), mask,
            kEccBlurPx);
      } catch (const cv::Exception& e) {
        problem = std::string("ECC did not converge (") + e.err + ")";
      }
    }
    if (!problem.empty()) {
      if (level == 0) {
        result.problem = problem;
        return result;
      }
    } else {
      shift = Eigen::Vector2d(warp.at<float>(0, 2), warp.at<float>(1, 2));
    }
    if (level > 0) shift *= 2.0;
  }
  result.ok = true;
  result.shift = shift;
  return result;
}

// ------------------------------------------------------ response recovery

struct ResponseSamples {
  std::vector<cv::Point> points;  // in the reference grid
  double code_coverage = 0.0;     // fraction of the usable codes seen
  // Per channel, the lowest code the samples show (in any frame) and the
  // highest unclipped one that kMinTopSupport observations reach: the
  // recovered curve is determined by the data only between them.
  std::array<int, 3> lowest{{255, 255, 255}};
  std::array<int, 3> highest{{0, 0, 0}};
};

// 8-bit code of a stored value.
int Code8(const Frame& f, int x, int y, int c) {
  switch (f.data.depth()) {
    case CV_8U:
      return f.data.ptr<std::uint8_t>(y)[3 * x + c];
    case CV_16U:
      return (f.data.ptr<std::uint16_t>(y)[3 * x + c] * 255 + 32767) / 65535;
    default: {
      const float v = f.data.ptr<float>(y)[3 * x + c];
      return static_cast<int>(
          std::lround(std::clamp(std::isfinite(v) ? v : 0.0f, 0.0f, 1.0f) * 255));
    }
  }
}

// The 8-bit code at a sub-pixel position (bilinear; inside the frame).
double CodeAt(const Frame& f, double x, double y, int c) {
  const int x0 = std::clamp(static_cast<int>(std::floor(x)), 0, f.data.cols - 2);
  const int y0 = std::clamp(static_cast<int>(std::floor(y)), 0, f.data.rows - 2);
  const double fx = x - x0, fy = y - y0;
  return (1 - fy) * ((1 - fx) * Code8(f, x0, y0, c) + fx * Code8(f, x0 + 1, y0, c)) +
         fy * ((1 - fx) * Code8(f, x0, y0 + 1, c) + fx * Code8(f, x0 + 1, y0 + 1, c));
}

// Pixels for the response recovery: smooth in every frame (so that a
// residual sub-pixel misalignment does not matter), spread evenly over the
// log radiance range (so that every code is seen).
ResponseSamples ChooseSamples(const std::vector<Frame>& frames, const std::vector<int>& order,
                              const std::vector<Eigen::Vector2d>& shifts, int count,
                              const MergeParams& p) {
  const int w = frames[0].data.cols, h = frames[0].data.rows;
  const double step = std::max(1.0, std::sqrt(static_cast<double>(w) * h / kSampleCandidates));
  struct Candidate {
    cv::Point p;
    double log_e;
  };
  std::vector<Candidate> candidates;
  const int clip_code = static_cast<int>(std::ceil(p.clip_level * 255.0));
  for (double yf = 1.0; yf < h - 1; yf += step) {
    for (double xf = 1.0; xf < w - 1; xf += step) {
      const int x = static_cast<int>(xf), y = static_cast<int>(yf);
      bool smooth = true;
      double sum = 0.0, weight = 0.0;
      for (int i : order) {
        const int fx = x + static_cast<int>(std::lround(shifts[i].x()));
        const int fy = y + static_cast<int>(std::lround(shifts[i].y()));
        if (fx < 1 || fy < 1 || fx >= w - 1 || fy >= h - 1) {
          smooth = false;
          break;
        }
        // No transparent pixel among the taps (they hold no data).
        if (!frames[i].transparent.empty() &&
            cv::countNonZero(frames[i].transparent(cv::Rect(fx - 1, fy - 1, 3, 3))) > 0) {
          smooth = false;
          break;
        }
        // Smooth: the samples are interpolated at the aligned position,
        // which is exact only where the image is nearly linear.
        for (int c = 0; c < 3 && smooth; ++c) {
          int lo = 255, hi = 0;
          for (int dy = -1; dy <= 1; ++dy) {
            for (int dx = -1; dx <= 1; ++dx) {
              const int z = Code8(frames[i], fx + dx, fy + dy, c);
              lo = std::min(lo, z);
              hi = std::max(hi, z);
            }
          }
          smooth = hi - lo <= std::max(4, hi / 10);
        }
        const int z = Code8(frames[i], fx, fy, 1);
        if (z >= 16 && z < std::min(clip_code, 240)) {
          sum += std::log(SrgbToLinear(z / 255.0f) / frames[i].exposure_s);
          weight += 1.0;
        }
      }
      if (smooth && weight > 0) candidates.push_back({cv::Point(x, y), sum / weight});
    }
  }
  ResponseSamples out;
  if (candidates.empty()) return out;
  std::sort(candidates.begin(), candidates.end(),
            [](const Candidate& a, const Candidate& b) { return a.log_e < b.log_e; });
  const double lo = candidates.front().log_e, hi = candidates.back().log_e;
  std::vector<bool> used(candidates.size(), false);
  const int n = static_cast<int>(candidates.size());
  for (int k = 0; k < count && static_cast<int>(out.points.size()) < n; ++k) {
    const double target = count == 1 ? lo : lo + (hi - lo) * k / (count - 1);
    int i = static_cast<int>(
        std::lower_bound(candidates.begin(), candidates.end(), target,
                         [](const Candidate& c, double t) { return c.log_e < t; }) -
        candidates.begin());
    // The nearest unused candidate on either side.
    int below = std::min(i, n - 1), above = i;
    while (below >= 0 && used[below]) --below;
    while (above < n && used[above]) ++above;
    int pick = -1;
    if (below >= 0 && above < n) {
      pick = target - candidates[below].log_e <= candidates[above].log_e - target ? below : above;
    } else if (below >= 0) {
      pick = below;
    } else if (above < n) {
      pick = above;
    }
    if (pick < 0) break;
    used[pick] = true;
    out.points.push_back(candidates[pick].p);
  }
  // Which usable codes the samples show (in any frame, any channel).
  std::vector<bool> seen(256, false);
  std::array<std::vector<int>, 3> count_at;  // sample observations per code
  for (auto& v : count_at) v.assign(256, 0);
  for (const cv::Point& q : out.points) {
    for (int i : order) {
      for (int c = 0; c < 3; ++c) {
        const int z = static_cast<int>(
            std::lround(CodeAt(frames[i], q.x + shifts[i].x(), q.y + shifts[i].y(), c)));
        seen[z] = true;
        ++count_at[c][z];
        out.lowest[c] = std::min(out.lowest[c], z);
      }
    }
  }
  for (int c = 0; c < 3; ++c) {
    int above = 0;
    for (int z = std::min(clip_code, 256) - 1; z >= 0; --z) {
      above += count_at[c][z];
      if (above >= kMinTopSupport) {
        out.highest[c] = z;
        break;
      }
    }
  }
  const int floor_code = 6;
  int usable = 0, covered = 0;
  for (int z = floor_code; z < clip_code; ++z) {
    ++usable;
    covered += seen[z] ? 1 : 0;
  }
  out.code_coverage = usable > 0 ? static_cast<double>(covered) / usable : 0.0;
  return out;
}

// The samples of every frame as an image for OpenCV's calibration. Debevec
// picks its points on a regular grid: an n x n set of samples is laid out in
// 2 x 2 blocks of a (2n + 1)^2 image (the last row and column wrap around),
// so that its grid for n^2 points (step 2, in any of OpenCV's versions)
// lands on each sample exactly once. Robertson uses every pixel: a plain
// n x n image (`blocks` false).
std::vector<cv::Mat> SampleImages(const std::vector<Frame>& frames, const std::vector<int>& order,
                                  const std::vector<Eigen::Vector2d>& shifts,
                                  const std::vector<cv::Point>& points, int n, bool blocks) {
  std::vector<cv::Mat> images;
  const int side = blocks ? 2 * n + 1 : n;
  for (int i : order) {
    cv::Mat img(side, side, CV_8UC3);
    for (int y = 0; y < side; ++y) {
      for (int x = 0; x < side; ++x) {
        const int sx = blocks ? (x / 2) % n : x, sy = blocks ? (y / 2) % n : y;
        const cv::Point& q = points[(sy * n + sx) % points.size()];
        for (int c = 0; c < 3; ++c) {
          const double z = CodeAt(frames[i], q.x + shifts[i].x(), q.y + shifts[i].y(), c);
          img.ptr<std::uint8_t>(y)[3 * x + c] = static_cast<std::uint8_t>(std::lround(z));
        }
      }
    }
    images.push_back(img);
  }
  return images;
}

// ------------------------------------------- the bracket's own evidence

// One pixel seen in two frames adjacent in exposure: its stored values (in
// [0, 1] for 8/16-bit files, as stored for float ones), per channel.
struct PairPixel {
  std::array<float, 3> shorter, longer;
};
struct ExposurePair {
  int shorter = 0, longer = 0;  // frame indices
  std::vector<PairPixel> pixels;
};

// The stored value of a pixel (NaN where transparent).
float StoredAt(const Frame& f, int x, int y, int c) {
  if (!f.transparent.empty() && f.transparent.at<std::uint8_t>(y, x)) return kNaN;
  switch (f.data.depth()) {
    case CV_8U:
      return f.data.ptr<std::uint8_t>(y)[3 * x + c] / 255.0f;
    case CV_16U:
      return f.data.ptr<std::uint16_t>(y)[3 * x + c] / 65535.0f;
    default:
      return f.data.ptr<float>(y)[3 * x + c];
  }
}

// Whether the 3 x 3 neighbourhood of a pixel is nearly flat in every channel
// (as for the response samples: a residual sub-pixel misalignment then does
// not matter).
bool Smooth3x3(const Frame& f, int x, int y) {
  for (int c = 0; c < 3; ++c) {
    int lo = 255, hi = 0;
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        const int z = Code8(f, x + dx, y + dy, c);
        lo = std::min(lo, z);
        hi = std::max(hi, z);
      }
    }
    if (hi - lo > std::max(4, hi / 10)) return false;
  }
  return true;
}

// For each two frames adjacent in exposure, the pixels on a grid (aligned by
// the rounded shifts) that are smooth, unclipped in every channel and
// well-exposed (stored value >= kWellExposedLo) in some channel in both.
std::vector<ExposurePair> CollectPairs(const std::vector<Frame>& frames,
                                       const std::vector<int>& order,
                                       const std::vector<Eigen::Vector2d>& shifts,
                                       const MergeParams& p) {
  std::vector<ExposurePair> pairs;
  const int w = frames[0].data.cols, h = frames[0].data.rows;
  if (w < 3 || h < 3) return pairs;
  const bool float_linear = frames[0].linear && frames[0].data.depth() == CV_32F;
  const double step = std::max(1.0, std::sqrt(static_cast<double>(w) * h / kPairCandidates));
  for (size_t k = 0; k + 1 < order.size(); ++k) {
    ExposurePair pair;
    pair.shorter = order[k];
    pair.longer = order[k + 1];
    const Frame& a = frames[pair.shorter];
    const Frame& b = frames[pair.longer];
    for (double yf = 1.0; yf < h - 1; yf += step) {
      for (double xf = 1.0; xf < w - 1; xf += step) {
        const int x = static_cast<int>(xf), y = static_cast<int>(yf);
        const int ax = x + static_cast<int>(std::lround(shifts[pair.shorter].x()));
        const int ay = y + static_cast<int>(std::lround(shifts[pair.shorter].y()));
        const int bx = x + static_cast<int>(std::lround(shifts[pair.longer].x()));
        const int by = y + static_cast<int>(std::lround(shifts[pair.longer].y()));
        if (std::min({ax, ay, bx, by}) < 1 || std::max(ax, bx) >= w - 1 ||
            std::max(ay, by) >= h - 1) {
          continue;
        }
        PairPixel px;
        bool ok = true, exposed = false;
        for (int c = 0; c < 3 && ok; ++c) {
          px.shorter[c] = StoredAt(a, ax, ay, c);
          px.longer[c] = StoredAt(b, bx, by, c);
          const float lo = std::min(px.shorter[c], px.longer[c]);
          const float hi = std::max(px.shorter[c], px.longer[c]);
          ok = std::isfinite(lo) && std::isfinite(hi) && lo >= 0.0f &&
               (float_linear || hi < p.clip_level);
          exposed = exposed || (float_linear ? lo > 0.0f : lo >= kWellExposedLo);
        }
        if (!ok || !exposed) continue;
        if (!float_linear && !(Smooth3x3(a, ax, ay) && Smooth3x3(b, bx, by))) continue;
        pair.pixels.push_back(px);
      }
    }
    pairs.push_back(std::move(pair));
  }
  return pairs;
}

// The order of brightness of two frames, which needs no response (any
// monotonic one keeps the order of the codes): on a grid of pixels (aligned
// by the rounded shifts) where the two differ by more than a 255th in the
// sum of the channels, how many are brighter in `longer` and how many darker
// (refused when more than twice as many are darker: noise splits the votes
// of two nearly equal exposures).
// Unlike the pairs' ratio this needs no pixel well-exposed in both, so it
// also judges frames many stops apart (times swapped end to end).
std::pair<int, int> BrightnessVotes(const std::vector<Frame>& frames, int shorter, int longer,
                                    const std::vector<Eigen::Vector2d>& shifts) {
  const int w = frames[0].data.cols, h = frames[0].data.rows;
  const double step = std::max(1.0, std::sqrt(static_cast<double>(w) * h / kPairCandidates));
  int brighter = 0, darker = 0;
  for (double yf = 0.0; yf < h; yf += step) {
    for (double xf = 0.0; xf < w; xf += step) {
      const int x = static_cast<int>(xf), y = static_cast<int>(yf);
      const int ax = x + static_cast<int>(std::lround(shifts[shorter].x()));
      const int ay = y + static_cast<int>(std::lround(shifts[shorter].y()));
      const int bx = x + static_cast<int>(std::lround(shifts[longer].x()));
      const int by = y + static_cast<int>(std::lround(shifts[longer].y()));
      if (std::min({ax, ay, bx, by}) < 0 || std::max(ax, bx) >= w || std::max(ay, by) >= h) {
        continue;
      }
      double sa = 0.0, sb = 0.0;
      for (int c = 0; c < 3; ++c) {
        sa += StoredAt(frames[shorter], ax, ay, c);
        sb += StoredAt(frames[longer], bx, by, c);
      }
      if (!std::isfinite(sa) || !std::isfinite(sb) || std::abs(sb - sa) <= 1.0 / 255) continue;
      ++(sb > sa ? brighter : darker);
    }
  }
  return {brighter, darker};
}

// What the pairs say under one linearisation.
struct PairEvidence {
  // Per pair: the median over its pixels and channels of
  // log(v_longer / v_shorter) - log(t_longer / t_shorter) (NaN with fewer
  // than kMinPairPixels), and how many values it rests on.
  std::vector<double> median_log_error;
  std::vector<int> values;
  // The misfit: the mean absolute log error, pooled over the pairs (the
  // worst 2 % left out as outliers: moving things, residual misalignment).
  // The right decoding leaves noise only; a wrong one makes the ratio
  // depend on the code, or differ from the times'. (Against the stated
  // times, not each pair's median: with the ratios free, any power law
  // x^g fits a constant-ratio bracket, and a small g compresses the noise.)
  // NaN when no pair says anything.
  double misfit = kNaN;
};

PairEvidence EvaluatePairs(const std::vector<ExposurePair>& pairs, const std::vector<Frame>& frames,
                           const Linearization& lin) {
  PairEvidence ev;
  const bool float_linear = frames[0].linear && frames[0].data.depth() == CV_32F;
  std::vector<double> deviations;
  for (const ExposurePair& pair : pairs) {
    const double log_t = std::log(frames[pair.longer].exposure_s / frames[pair.shorter].exposure_s);
    std::vector<double> e;
    e.reserve(pair.pixels.size() * 3);
    for (const PairPixel& px : pair.pixels) {
      for (int c = 0; c < 3; ++c) {
        const double xa = px.shorter[c], xb = px.longer[c];
        if (!float_linear && std::min(xa, xb) < kWellExposedLo) continue;
        const double va = lin(xa, c), vb = lin(xb, c);
        if (va > 0.0 && vb > 0.0) e.push_back(std::log(vb / va) - log_t);
      }
    }
    ev.values.push_back(static_cast<int>(e.size()));
    if (static_cast<int>(e.size()) < kMinPairPixels) {
      ev.median_log_error.push_back(kNaN);
      continue;
    }
    std::nth_element(e.begin(), e.begin() + e.size() / 2, e.end());
    ev.median_log_error.push_back(e[e.size() / 2]);
    for (double v : e) deviations.push_back(std::abs(v));
  }
  if (!deviations.empty()) {
    std::sort(deviations.begin(), deviations.end());
    const size_t keep = std::max<size_t>(1, deviations.size() * 98 / 100);
    ev.misfit = std::accumulate(deviations.begin(), deviations.begin() + keep, 0.0) / keep;
  }
  return ev;
}

// How a recovered curve's shape compares with the exact decodings: the RMS
// (log units, pooled over channels and the codes the samples determine, 26 to
// 240) of the recovered log curve minus the decoding's, after the best scale.
struct CurveShape {
  double to_srgb = 0.0;
  double to_linear = 0.0;
  bool LinearLike() const { return to_linear < to_srgb; }
  std::string Name() const { return LinearLike() ? "linear" : "srgb"; }
};

// Cleans a recovered curve (non-finite or non-positive entries, from codes
// never seen, are interpolated in log; small dips are flattened), checks it,
// compares its shape with the sRGB and the linear decodings and scales it to
// the closer one at mid-grey (codes 96..160; the scale of a recovered curve
// is arbitrary, and a linear camera's read like sRGB was 2.3 times too
// dark). Empty problem when fine.
// Beyond the codes the samples determine (`samples.lowest`, `highest`) the
// data say nothing, and Debevec's smoothness term extends the log curve
// linearly (on a bracket whose samples stop at code 146 that read code 224
// as 1.5 times its sRGB value). There the curve follows the closer
// decoding's shape, continuous at the last code determined, and never reads
// more than that decoding's top (1, full scale) unless the determined curve
// already does. Clipped codes (>= clip_code) are a lower bound: the larger of
// 1 and the last unclipped code's value, the same in every channel when the
// curve stays below 1 (a clipped white stays white).
std::string FinishCurve(const cv::Mat& raw, const ResponseSamples& samples, int clip_code,
                        Curve* curve, CurveShape* shape) {
  curve->assign(kCodes, {0, 0, 0});
  std::array<std::vector<double>, 3> logs;  // log response per channel
  for (int c = 0; c < 3; ++c) {
    std::vector<double>& g = logs[c];
    g.assign(kCodes, NAN);
    for (int z = 0; z < kCodes; ++z) {
      const double v = raw.at<cv::Vec3f>(z, 0)[c];
      if (std::isfinite(v) && v > 0.0) g[z] = std::log(v);
    }
    std::vector<int> known;
    for (int z = 0; z < kCodes; ++z) {
      if (std::isfinite(g[z])) known.push_back(z);
    }
    if (static_cast<int>(known.size()) < kCodes / 2)
      return "the recovered curve is undefined for most codes";
    for (int z = 0; z < kCodes; ++z) {
      if (std::isfinite(g[z])) continue;
      const auto hi = std::upper_bound(known.begin(), known.end(), z);
      if (hi == known.begin()) {
        g[z] = g[known[0]] - (known[0] - z) * (g[known[1]] - g[known[0]]) / (known[1] - known[0]);
      } else if (hi == known.end()) {
        const int a = known[known.size() - 2], b = known.back();
        g[z] = g[b] + (z - b) * (g[b] - g[a]) / (b - a);
      } else {
        const int a = *(hi - 1), b = *hi;
        g[z] = g[a] + (g[b] - g[a]) * (z - a) / (b - a);
      }
    }
    // Monotonic over the mid-tones (a real response is): count the dips.
    int dips = 0;
    for (int z = 16; z < 240; ++z) {
      if (g[z + 1] < g[z] - 0.02) ++dips;
    }
    if (dips > 4) {
      return "the recovered curve is not monotonic (" + std::to_string(dips) + " dips in channel " +
             std::to_string(c) + ")";
    }
    for (int z = 1; z < kCodes; ++z) g[z] = std::max(g[z], g[z - 1]);
  }
  auto log_srgb = [](int z) { return std::log(SrgbToLinear(z / 255.0f)); };
  auto log_linear = [](int z) { return std::log(z / 255.0); };
  // The shape, over the determined codes where both decodings are finite
  // and 8-bit noise is small.
  double sum_srgb = 0.0, sum_linear = 0.0;
  int n = 0;
  for (int c = 0; c < 3; ++c) {
    const int lo = std::max(samples.lowest[c], 26), hi = std::min(samples.highest[c], 240);
    if (hi - lo < 8) continue;
    for (const bool linear : {false, true}) {
      double mean = 0.0, sq = 0.0;
      for (int z = lo; z <= hi; ++z) mean += logs[c][z] - (linear ? log_linear(z) : log_srgb(z));
      mean /= hi - lo + 1;
      for (int z = lo; z <= hi; ++z) {
        const double d = logs[c][z] - (linear ? log_linear(z) : log_srgb(z)) - mean;
        sq += d * d;
      }
      (linear ? sum_linear : sum_srgb) += sq;
    }
    n += hi - lo + 1;
  }
  if (n == 0) return "the samples determine too few codes";
  shape->to_srgb = std::sqrt(sum_srgb / n);
  shape->to_linear = std::sqrt(sum_linear / n);
  const bool linear = shape->LinearLike();
  auto log_ref = [&](int z) { return linear ? log_linear(z) : log_srgb(z); };
  for (int c = 0; c < 3; ++c) {
    std::vector<double>& g = logs[c];
    const int lo = samples.lowest[c], hi = samples.highest[c];
    if (lo <= hi) {
      for (int z = hi + 1; z < kCodes; ++z) g[z] = g[hi] + log_ref(z) - log_ref(hi);
      if (lo > 0) {
        for (int z = 0; z < lo; ++z) g[z] = g[lo] + log_ref(z) - log_ref(lo);  // code 0: 0
      }
    }
    double offset = 0.0;
    for (int z = kMidGreyLo; z <= kMidGreyHi; ++z) offset += log_ref(z) - g[z];
    offset /= (kMidGreyHi - kMidGreyLo + 1);
    for (int z = 0; z < kCodes; ++z) (*curve)[z][c] = std::exp(g[z] + offset);
    if (lo <= hi) {
      const double top = std::max(1.0, (*curve)[hi][c]);
      for (int z = hi + 1; z < kCodes; ++z) (*curve)[z][c] = std::min((*curve)[z][c], top);
    }
    const int first_clipped = std::clamp(clip_code, 1, kCodes);
    for (int z = first_clipped; z < kCodes; ++z) {
      (*curve)[z][c] = std::max(1.0, (*curve)[first_clipped - 1][c]);
    }
  }
  return "";
}

// --------------------------------------------------------------- the merge

// The bilinear resampling of a translated frame: destination (x, y) is
// sum_t k[t] * source(x + dx + ox[t], y + dy + oy[t]); the same four weights
// at every pixel. Taps of zero weight point at tap 0, so that they can
// neither reach outside the frame nor bring in a NaN.
struct Stencil {
  int dx = 0, dy = 0;             // integer part of the shift
  std::array<int, 4> ox{}, oy{};  // 0 or 1
  std::array<float, 4> k{};
  int max_ox = 0, max_oy = 0;
};

Stencil MakeStencil(Eigen::Vector2d shift) {
  if (shift.cwiseAbs().maxCoeff() < kMinWarpPx) shift.setZero();
  Stencil st;
  st.dx = static_cast<int>(std::floor(shift.x()));
  st.dy = static_cast<int>(std::floor(shift.y()));
  const double fx = shift.x() - st.dx, fy = shift.y() - st.dy;
  const double k[4] = {(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy};
  for (int t = 0; t < 4; ++t) {
    const bool used = k[t] >= 1e-6;
    st.ox[t] = used ? t % 2 : 0;
    st.oy[t] = used ? t / 2 : 0;
    st.k[t] = used ? static_cast<float>(k[t]) : 0.0f;
    st.max_ox = std::max(st.max_ox, st.ox[t]);
    st.max_oy = std::max(st.max_oy, st.oy[t]);
  }
  return st;
}

// A weight that outweighs any sum of real ones: a resampled sample with a
// tap of this weight (one next to a clipped pixel) ends up negative, unused.
constexpr float kPoisonWeight = -1e30f;

// The samples of rows [r0, r1) of a frame as planes of w * 3 floats per row:
// value = linear / t (NaN for NaN, infinite or negative input), weight =
// t * hat (0 for clipped or dark samples, kPoisonWeight within the grown
// clip), clip = 1 where the stored value is clipped.
// The grown clip: a pixel with one clipped channel is clipped in all (JPEG
// shares chroma between 2 x 2 pixels, so a clipped white sun next to orange
// sky comes back with a blue channel that looks unclipped but is not the
// sun's; in-camera colour processing mixes the channels of a saturated
// pixel too), and the area is grown by clip_grow_px (JPEG ringing,
// resampling).
void FillPlanes(const Frame& f, const SampleTables& tables, const FrameSampler& sampler,
                const MergeParams& p, int r0, int r1, float* value, float* weight, float* clip) {
  const int w = f.data.cols, h = f.data.rows, g = p.clip_grow_px;
  const float t = static_cast<float>(f.exposure_s), inv_t = static_cast<float>(1.0 / f.exposure_s);
  // Any channel clipped, over the rows and g more on each side, then grown.
  const int a0 = std::max(0, r0 - g), a1 = std::min(h, r1 + g);
  cv::Mat any(a1 - a0, w, CV_8U);
  for (int y = a0; y < a1; ++y) {
    std::uint8_t* out = any.ptr<std::uint8_t>(y - a0);
    const std::uint8_t* clear = f.transparent.empty() ? nullptr : f.transparent.ptr(y);
    for (int x = 0; x < w; ++x) {
      bool clipped = false;
      if (clear && clear[x]) {  // no data: neither clipped nor usable
        out[x] = 0;
        continue;
      }
      switch (f.data.depth()) {
        case CV_8U: {
          const std::uint8_t* in = f.data.ptr<std::uint8_t>(y) + 3 * x;
          clipped = tables.clip[in[0]] | tables.clip[in[1]] | tables.clip[in[2]];
          break;
        }
        case CV_16U: {
          const std::uint16_t* in = f.data.ptr<std::uint16_t>(y) + 3 * x;
          clipped = tables.clip[in[0]] | tables.clip[in[1]] | tables.clip[in[2]];
          break;
        }
        default: {
          const float* in = f.data.ptr<float>(y) + 3 * x;
          clipped = !f.linear &&
                    (in[0] >= p.clip_level || in[1] >= p.clip_level || in[2] >= p.clip_level);
        }
      }
      out[x] = clipped ? 255 : 0;
    }
  }
  if (g > 0)
    cv::dilate(any, any, cv::getStructuringElement(cv::MORPH_RECT, {2 * g + 1, 2 * g + 1}));
  const float* const tv[3] = {tables.value[0].data(), tables.value[1].data(),
                              tables.value[2].data()};
  const float* const tw[3] = {tables.weight[0].data(), tables.weight[1].data(),
                              tables.weight[2].data()};
  const std::uint8_t* const tc = tables.clip.data();
  for (int y = r0; y < r1; ++y) {
    const size_t row = static_cast<size_t>(y - r0) * w * 3;
    float* v = value + row;
    float* wt = weight + row;
    float* cl = clip + row;
    const std::uint8_t* grown = any.ptr<std::uint8_t>(y - a0);
    const std::uint8_t* clear = f.transparent.empty() ? nullptr : f.transparent.ptr(y);
    auto codes = [&](const auto* in) {
      for (int x = 0; x < w; ++x) {
        for (int c = 0; c < 3; ++c) {
          const int z = in[3 * x + c];
          v[3 * x + c] = tv[c][z] * inv_t;
          wt[3 * x + c] = grown[x] ? kPoisonWeight : tw[c][z] * t;
          cl[3 * x + c] = tc[z] ? 1.0f : 0.0f;
        }
        if (clear && clear[x]) {  // transparent: no data, as NaN in a float frame
          for (int c = 0; c < 3; ++c) {
            v[3 * x + c] = kNaN;
            wt[3 * x + c] = 0.0f;
            cl[3 * x + c] = 0.0f;
          }
        }
      }
    };
    switch (f.data.depth()) {
      case CV_8U:
        codes(f.data.ptr<std::uint8_t>(y));
        break;
      case CV_16U:
        codes(f.data.ptr<std::uint16_t>(y));
        break;
      default: {
        Sample px[3];
        for (int x = 0; x < w; ++x) {
          sampler.Get(x, y, px);
          for (int c = 0; c < 3; ++c) {
            v[3 * x + c] = px[c].value;
            wt[3 * x + c] = grown[x] ? kPoisonWeight : px[c].weight;
            cl[3 * x + c] = px[c].clip ? 1.0f : 0.0f;
          }
        }
      }
    }
  }
}

// The merge state of a band of rows (per pixel and channel, row-major).
struct BandState {
  float* num;
  float* den;
  float* dark;                 // darkest finite sample (NaN: none yet)
  float* longest;              // longest unclipped sample (NaN: none yet)
  std::uint8_t* dark_clipped;  // whether `dark` is clipped
};

// Adds one frame's resampled samples of destination rows [y0, y1) to the
// band, from planes of source rows starting at `r0` (FillPlanes). Frames come
// in order of exposure, shortest first.
void Accumulate(const Stencil& st, int w, int h, int y0, int y1, int r0, const float* value,
                const float* weight, const float* clip, const BandState& s) {
  const int x_lo = std::max(0, -st.dx), x_hi = std::min(w, w - st.dx - st.max_ox);
  const std::ptrdiff_t stride = static_cast<std::ptrdiff_t>(w) * 3;
  std::ptrdiff_t off[4];
  for (int t = 0; t < 4; ++t) off[t] = st.oy[t] * stride + 3 * st.ox[t];
  const float k0 = st.k[0], k1 = st.k[1], k2 = st.k[2], k3 = st.k[3];
  for (int y = y0; y < y1; ++y) {
    const int sy = y + st.dy;
    if (sy < 0 || sy + st.max_oy >= h) continue;
    const std::ptrdiff_t src = static_cast<std::ptrdiff_t>(sy - r0) * stride + 3 * st.dx;
    const float* v = value + src;
    const float* wt = weight + src;
    const float* cl = clip + src;
    const size_t dst = static_cast<size_t>(y - y0) * w * 3;
    float* num = s.num + dst;
    float* den = s.den + dst;
    float* dark = s.dark + dst;
    float* longest = s.longest + dst;
    std::uint8_t* dark_clipped = s.dark_clipped + dst;
    for (int i = 3 * x_lo; i < 3 * x_hi; ++i) {
      const float vi =
          k0 * v[i + off[0]] + k1 * v[i + off[1]] + k2 * v[i + off[2]] + k3 * v[i + off[3]];
      const float wi =
          k0 * wt[i + off[0]] + k1 * wt[i + off[1]] + k2 * wt[i + off[2]] + k3 * wt[i + off[3]];
      const float ci =
          k0 * cl[i + off[0]] + k1 * cl[i + off[1]] + k2 * cl[i + off[2]] + k3 * cl[i + off[3]];
      // NaN input, and values that overflow when divided by the time.
      if (!std::isfinite(vi)) continue;
      if (wi > 0.0f) {
        num[i] += wi * vi;
        den[i] += wi;
      }
      const bool clipped = ci >= 0.5f;
      if (std::isnan(dark[i])) {
        dark[i] = vi;
        dark_clipped[i] = clipped ? 1 : 0;
      }
      if (!clipped) longest[i] = vi;
    }
  }
}

double SecondsSince(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

struct Plan {
  Clock::time_point start = Clock::now();    // when reading began
  std::vector<Frame> frames;                 // input order
  std::vector<std::string> exposure_source;  // per frame
  std::vector<std::string> warnings;
};

MergedBracket Merge(Plan plan, const BracketOptions& options) {
  auto stage = Clock::now();
  MergedBracket out;
  out.timings.read_s = std::chrono::duration<double>(stage - plan.start).count();
  std::vector<Frame>& frames = plan.frames;
  const int count = static_cast<int>(frames.size());
  const int w = frames[0].data.cols, h = frames[0].data.rows;
  MergeParams params;
  params.clip_level = options.clip_level;
  params.noise_floor = options.noise_floor;
  params.clip_grow_px = options.clip_grow_px;

  out.warnings = plan.warnings;
  std::vector<int> order(count);  // by exposure, shortest first
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(),
            [&](int a, int b) { return frames[a].exposure_s < frames[b].exposure_s; });
  const int ref = order[(count - 1) / 2];
  out.reference_index = ref;

  // Response.
  const bool linear_input = frames[0].linear;
  const bool float_input = frames[0].data.depth() == CV_32F && linear_input;
  ResponseMethod method = options.response;
  if (linear_input && method != ResponseMethod::kAuto && method != ResponseMethod::kLinear) {
    throw InputError(frames[0].name + ": is " + (float_input ? "float" : "declared") +
                     " linear data; --response " + ResponseMethodName(method) +
                     " applies to 8/16-bit display-encoded input (use linear or auto)");
  }
  const bool recover = method == ResponseMethod::kDebevec || method == ResponseMethod::kRobertson ||
                       (method == ResponseMethod::kAuto && !linear_input);
  const double ratio = frames[order.back()].exposure_s / frames[order.front()].exposure_s;
  if ((method == ResponseMethod::kDebevec || method == ResponseMethod::kRobertson) && count < 2) {
    throw InputError(frames[0].name + ": --response " + ResponseMethodName(method) +
                     " recovers the camera response from at least 2 exposures; got 1 photo "
                     "(use --response srgb or linear for a single photo)");
  }
  Linearization lin;
  lin.kind = linear_input || method == ResponseMethod::kLinear ? Linearization::kIdentity
                                                               : Linearization::kSrgb;
  if (linear_input) {
    out.response_used = float_input ? "linear (float input)" : "linear (the files say linear)";
  } else if (method == ResponseMethod::kLinear) {
    out.response_used = "linear (requested)";
  } else {
    out.response_used = "srgb" + std::string(method == ResponseMethod::kSrgb ? " (requested)" : "");
  }

  // Provisional tables (the final response may differ): statistics,
  // alignment and the choice of samples use them.
  std::vector<SampleTables> tables(count);
  for (int i = 0; i < count; ++i) tables[i] = MakeTables(frames[i], lin, params);
  out.frames.resize(count);
  std::vector<FrameStats> stats(count);
  for (int i = 0; i < count; ++i) {
    stats[i] = ComputeStats(frames[i], tables[i], lin, params);
    BracketFrameInfo& info = out.frames[i];
    info.path = frames[i].name;
    info.exposure_s = frames[i].exposure_s;
    info.exposure_source = plan.exposure_source[i];
    info.clipped_fraction = stats[i].clipped;
    info.dark_fraction = stats[i].dark;
    info.invalid_fraction = stats[i].invalid;
  }
  {
    bool any_usable = false;
    std::string list;
    for (int i = 0; i < count; ++i) {
      const double unusable = stats[i].clipped + stats[i].dark + stats[i].invalid;
      any_usable = any_usable || unusable < 0.999;
      list += "\n  " + frames[i].name + ": " + Num(100 * stats[i].clipped, 4) + " % clipped, " +
              Num(100 * stats[i].dark, 4) + " % dark, " + Num(100 * stats[i].invalid, 4) +
              " % invalid";
    }
    if (!any_usable) {
      throw InputError(
          "no frame of the bracket has usable pixels (every one is clipped, dark "
          "or invalid):" +
          list);
    }
  }

  // Alignment, chained from the reference outwards in exposure order.
  std::vector<Eigen::Vector2d> shifts(count, Eigen::Vector2d::Zero());
  if (options.align && count > 1) {
    cv::Rect crop(0, 0, w, h);
    if (options.align_region) {
      const Eigen::Vector3d& d = *options.align_region;
      const double m = d.z() + options.max_shift_px + 4;
      const int x0 = std::max(0, static_cast<int>(std::floor(d.x() - m)));
      const int y0 = std::max(0, static_cast<int>(std::floor(d.y() - m)));
      const int x1 = std::min(w, static_cast<int>(std::ceil(d.x() + m)) + 1);
      const int y1 = std::min(h, static_cast<int>(std::ceil(d.y() + m)) + 1);
      if (x1 - x0 < 16 || y1 - y0 < 16) {
        throw InputError("align region (" + Num(d.x()) + ", " + Num(d.y()) + ", " + Num(d.z()) +
                         ") does not overlap the " + std::to_string(w) + " x " + std::to_string(h) +
                         " frames");
      }
      crop = cv::Rect(x0, y0, x1 - x0, y1 - y0);
    }
    const int scale = std::max(
        1,
        static_cast<int>(std::ceil(std::sqrt(static_cast<double>(crop.area()) / kAlignMaxPixels))));
    crop.width -= crop.width % scale;
    crop.height -= crop.height % scale;
    std::vector<AlignImage> images(count);
    for (int i = 0; i < count; ++i) {
      images[i] =
          MakeAlignImage(frames[i], tables[i], lin, params, crop, scale, options.align_region);
    }
    const int ref_pos = (count - 1) / 2;
    for (int dir : {-1, 1}) {
      for (int pos = ref_pos + dir; pos >= 0 && pos < count; pos += dir) {
        const int i = order[pos], prev = order[pos - dir];
        const PairShift s = EstimateShift(images[prev], images[i], options.max_shift_px / scale);
        BracketFrameInfo& info = out.frames[i];
        const Eigen::Vector2d total = shifts[prev] + s.shift * scale;
        if (!s.ok) {
          out.warnings.push_back(frames[i].name + ": not aligned (" + s.problem + ")");
          shifts[i] = shifts[prev];
        } else if (total.norm() > options.max_shift_px) {
          out.warnings.push_back(frames[i].name + ": not aligned (the estimated shift of " +
                                 Num(total.norm(), 3) + " px exceeds max_shift_px " +
                                 Num(options.max_shift_px) + ")");
          shifts[i] = shifts[prev];
        } else {
          shifts[i] = total;
          info.aligned = true;
          info.align_correlation = s.correlation;
          if (s.pixels < kAlignWeakPixels) {
            out.warnings.push_back(frames[i].name + ": its alignment rests on only " +
                                   std::to_string(s.pixels) +
                                   " pixels that show more than noise in it and its neighbour "
                                   "(e.g. a frame that shows only the sun): the shift may be off "
                                   "by a few tenths of a pixel");
          }
        }
        info.align_pixels = s.pixels;
        info.shift_px = shifts[i];
      }
    }
  }

  out.timings.align_s = SecondsSince(stage);
  stage = Clock::now();
  // The bracket's own evidence: frames adjacent in exposure compared on the
  // same pixels. First a gross contradiction of the exposure times: a
  // longer exposure that is the darker photo (BrightnessVotes).
  const std::vector<ExposurePair> pairs =
      count > 1 ? CollectPairs(frames, order, shifts, params) : std::vector<ExposurePair>();
  auto stated_stops = [&](const ExposurePair& pair) {
    return std::log2(frames[pair.longer].exposure_s / frames[pair.shorter].exposure_s);
  };
  for (int k = 0; k + 1 < count; ++k) {
    const auto [brighter, darker] = BrightnessVotes(frames, order[k], order[k + 1], shifts);
    if (darker > 2 * brighter && darker >= kMinPairPixels) {
      const Frame& a = frames[order[k]];
      const Frame& b = frames[order[k + 1]];
      throw InputError(b.name + ": its exposure time (" + Num(b.exposure_s) + " s) is " +
                       Num(b.exposure_s / a.exposure_s, 3) + " times that of " + a.name + " (" +
                       Num(a.exposure_s) + " s), but it is the darker photo (" +
                       std::to_string(darker) + " of " + std::to_string(brighter + darker) +
                       " pixels that differ are darker in it): the exposure times contradict the "
                       "photos (swapped, or not of this bracket?); give the right ones with "
                       "--exposures, in the order of the photos");
    }
  }
  const bool display_encoded = !linear_input && method != ResponseMethod::kLinear;
  Linearization srgb_lin, identity_lin;
  srgb_lin.kind = Linearization::kSrgb;
  identity_lin.kind = Linearization::kIdentity;
  auto misfit = [&](const Linearization& l) { return EvaluatePairs(pairs, frames, l).misfit; };
  // Whether misfit `a` is clearly worse than `b` (NaN: cannot tell, no).
  auto worse = [](double a, double b) { return a > b * (1.0 + kExactFitRel) + kMisfitSlack; };
  if (!float_input && count > 1 && method == ResponseMethod::kAuto) {
    out.response_check.misfit_srgb = misfit(srgb_lin);
    out.response_check.misfit_linear = misfit(identity_lin);
  }
  const MergedBracket::ResponseCheck& check = out.response_check;
  if (linear_input && !float_input && worse(check.misfit_linear, check.misfit_srgb)) {
    out.warnings.push_back(frames[0].name +
                           ": the files say they are linear, but the bracket fits "
                           "the sRGB decoding better (misfit " +
                           Num(check.misfit_srgb, 3) + " against " + Num(check.misfit_linear, 3) +
                           " linear): if they are display-encoded, give --response srgb");
  }
  // Response recovery.
  if (recover) {
    std::string problem;
    const bool robertson = method == ResponseMethod::kRobertson;
    const int n = robertson ? kRobertsonSamplesSide : kDebevecSamplesSide;
    if (count < 2) {
      problem = "a single photo";
    } else if (ratio < kMinExposureRatio) {
      problem = "the exposures differ by only a factor " + Num(ratio, 3);
    }
    ResponseSamples samples;
    if (problem.empty()) {
      samples = ChooseSamples(frames, order, shifts, n * n, params);
      if (static_cast<int>(samples.points.size()) < n * n / 2) {
        problem = "only " + std::to_string(samples.points.size()) +
                  " smooth, aligned sample pixels were found";
      } else if (samples.code_coverage < kMinCodeCoverage) {
        problem =
            "the samples show only " + Num(100 * samples.code_coverage, 3) + " % of the codes";
      }
    }
    Curve curve;
    CurveShape shape;
    if (problem.empty()) {
      std::vector<float> times;
      for (int i : order) times.push_back(static_cast<float>(frames[i].exposure_s));
      const std::vector<cv::Mat> images =
          SampleImages(frames, order, shifts, samples.points, n, !robertson);
      cv::Mat raw;
      if (robertson) {
        cv::createCalibrateRobertson()->process(images, raw, times);
      } else {
        cv::createCalibrateDebevec(n * n, DebevecLambda(n * n, count), false)
            ->process(images, raw, times);
      }
      const int clip_code = static_cast<int>(std::ceil(params.clip_level * 255.0));
      problem = FinishCurve(raw, samples, clip_code, &curve, &shape);
    }
    const std::string name = robertson ? "robertson" : "debevec";
    Linearization recovered;
    recovered.kind = Linearization::kCurve;
    recovered.curve = curve;
    if (problem.empty()) {
      out.response_check.shape_to_srgb = shape.to_srgb;
      out.response_check.shape_to_linear = shape.to_linear;
      out.response_check.looks_like = shape.Name();
      if (method == ResponseMethod::kAuto) out.response_check.misfit_recovered = misfit(recovered);
    }
    // auto: the recovered curve, bounded and scaled like the exact decoding
    // its shape is closer to; the exact decoding only where recovery is
    // ill-posed (sRGB, unless the files are clearly linear). Preferring an
    // exact decoding that fits as well (misfits within kExactFitRel) was
    // tried: on the sample bracket the ball fitted on that merge was worse
    // (outline rms 0.65 against 0.31 px; its clipped pixels, all at the
    // bound, drop the edge points beside them) and the map's median error
    // went from 4.1 to 7.4 %.
    const bool exact_linear =
        method == ResponseMethod::kAuto && worse(check.misfit_srgb, check.misfit_linear);
    const std::string exact_name = exact_linear ? "linear" : "srgb";
    const std::string file_says_srgb =
        frames[0].name +
        ": the files say (or are taken to be) sRGB-encoded, but the bracket's "
        "own response is linear";
    if (problem.empty()) {
      lin = recovered;
      out.response_used = name + " (recovered, shaped like " + shape.Name() + ")";
      if (shape.LinearLike()) {
        out.warnings.push_back(file_says_srgb + " (the recovered curve is " +
                               Num(shape.to_linear, 3) + " from the linear decoding's shape, " +
                               Num(shape.to_srgb, 3) + " from sRGB's): scaled as linear");
      }
    } else {
      lin = exact_linear ? identity_lin : srgb_lin;
      out.response_used = exact_name + " (fallback: " + name +
                          " recovery is ill-posed: " + problem +
                          (exact_linear ? "; linear fits the bracket better than sRGB" : "") + ")";
      if (method != ResponseMethod::kAuto) {
        out.warnings.push_back("--response " + name + ": " + problem +
                               "; used the sRGB decoding instead");
      }
    }
    if (lin.kind == Linearization::kIdentity && display_encoded) {
      out.warnings.push_back(file_says_srgb + " (misfit " + Num(check.misfit_linear, 3) +
                             " linear against " + Num(check.misfit_srgb, 3) +
                             " sRGB): decoded as linear; give --response srgb to override");
    }
    for (int i = 0; i < count; ++i) tables[i] = MakeTables(frames[i], lin, params);
  }
  // The exposure times against the pixels, with the response in use.
  if (!pairs.empty()) {
    const PairEvidence ev = EvaluatePairs(pairs, frames, lin);
    for (size_t k = 0; k < pairs.size(); ++k) {
      const double error_stops = ev.median_log_error[k] / std::log(2.0);
      out.exposure_disagreement_stops.push_back(error_stops);
      if (std::abs(error_stops) > kExposureWarnStops) {
        const Frame& a = frames[pairs[k].shorter];
        const Frame& b = frames[pairs[k].longer];
        out.warnings.push_back(
            b.name + " is " + Num(std::exp2(stated_stops(pairs[k]) + error_stops), 3) +
            " times as bright as " + a.name + " (median of " + std::to_string(ev.values[k]) +
            " well-exposed values), but their exposure times (" + Num(b.exposure_s) + " s, " +
            Num(a.exposure_s) + " s) say " + Num(b.exposure_s / a.exposure_s, 3) + " (" +
            Num(std::abs(error_stops), 2) + " stop" +
            (error_stops > 0 ? "s brighter" : "s darker") + " than stated, more than the " +
            Num(kExposureWarnStops) +
            " stop that nominal shutter times explain): check the exposure times (EXIF, or "
            "--exposures)");
      }
    }
  }
  if (!linear_input || frames[0].data.depth() != CV_32F) {
    out.response_curve.resize(kCodes);
    for (int z = 0; z < kCodes; ++z) {
      for (int c = 0; c < 3; ++c) out.response_curve[z][c] = static_cast<float>(lin(z / 255.0, c));
    }
  }

  out.timings.response_s = SecondsSince(stage);
  stage = Clock::now();
  // The merge, in bands of rows. A shifted frame is resampled bilinearly:
  // for a translation the four weights are the same at every pixel, so they
  // are computed once here (cv::warpAffine would also quantise the sub-pixel
  // phase to 1/32 px) and applied as each destination pixel is merged, which
  // also keeps the classification of the four source samples (a tap that
  // is NaN, or within the grown clip, makes the resampled sample invalid or
  // unweighted).
  std::vector<Stencil> stencils(count);
  for (int i = 0; i < count; ++i) stencils[i] = MakeStencil(shifts[i]);
  std::vector<FrameSampler> samplers;
  samplers.reserve(count);
  for (int i = 0; i < count; ++i) samplers.emplace_back(frames[i], tables[i], lin, params);

  out.radiance = Image(w, h, 3, Encoding::kLinear);
  out.mask.assign(static_cast<size_t>(w) * h, kMaskOk);
  const int bands = (h + kMergeBandRows - 1) / kMergeBandRows;
  std::vector<std::int64_t> band_clipped(bands, 0), band_invalid(bands, 0);
  cv::parallel_for_(cv::Range(0, bands), [&](const cv::Range& r) {
    // Per pixel and channel of a band: the weighted sums, the darkest finite
    // sample (and whether it is clipped), the longest unclipped one.
    const size_t n = static_cast<size_t>(kMergeBandRows) * w * 3;
    std::vector<float> num(n), den(n), dark(n), longest(n);
    std::vector<std::uint8_t> dark_clipped(n);
    const BandState state{num.data(), den.data(), dark.data(), longest.data(), dark_clipped.data()};
    // Source planes: the band's rows and one more (the stencil's lower taps).
    const size_t plane = static_cast<size_t>(kMergeBandRows + 1) * w * 3;
    std::vector<float> value(plane), weight(plane), clip(plane);
    for (int b = r.start; b < r.end; ++b) {
      const int y0 = b * kMergeBandRows, y1 = std::min(h, y0 + kMergeBandRows);
      const size_t used = static_cast<size_t>(y1 - y0) * w * 3;
      std::fill(num.begin(), num.begin() + used, 0.0f);
      std::fill(den.begin(), den.begin() + used, 0.0f);
      std::fill(dark.begin(), dark.begin() + used, kNaN);
      std::fill(longest.begin(), longest.begin() + used, kNaN);
      for (int i : order) {
        const Stencil& st = stencils[i];
        const int r0 = std::clamp(y0 + st.dy, 0, h), r1 = std::clamp(y1 + st.dy + st.max_oy, 0, h);
        if (r1 <= r0) continue;
        FillPlanes(frames[i], tables[i], samplers[i], params, r0, r1, value.data(), weight.data(),
                   clip.data());
        Accumulate(st, w, h, y0, y1, r0, value.data(), weight.data(), clip.data(), state);
      }
      for (int y = y0; y < y1; ++y) {
        const size_t row = static_cast<size_t>(y - y0) * w * 3;
        float* rad = out.radiance.row(y);
        std::uint8_t* mask = out.mask.data() + static_cast<size_t>(y) * w;
        for (int x = 0; x < w; ++x) {
          std::uint8_t m = kMaskOk;
          for (int c = 0; c < 3; ++c) {
            const size_t k = row + 3 * x + c;
            float merged = 0.0f;
            if (den[k] > 0.0f) {
              merged = num[k] / den[k];
            } else if (!std::isnan(dark[k]) && dark_clipped[k]) {
              merged = dark[k];
              m = std::max(m, kMaskClipped);
            } else if (!std::isnan(longest[k])) {
              merged = longest[k];
            } else {
              m = kMaskInvalid;
            }
            // A weighted sum can overflow float (absurd float input): no
            // usable value, as for NaN input (never infinity in the output).
            if (!std::isfinite(merged)) m = kMaskInvalid;
            rad[3 * x + c] = merged;
          }
          if (m == kMaskInvalid) {
            for (int c = 0; c < 3; ++c) rad[3 * x + c] = 0.0f;
            ++band_invalid[b];
          } else if (m == kMaskClipped) {
            ++band_clipped[b];
          }
          mask[x] = m;
        }
      }
    }
  });
  const double pixels = static_cast<double>(w) * h;
  out.clipped_fraction =
      std::accumulate(band_clipped.begin(), band_clipped.end(), std::int64_t{0}) / pixels;
  out.invalid_fraction =
      std::accumulate(band_invalid.begin(), band_invalid.end(), std::int64_t{0}) / pixels;
  if (out.clipped_fraction > 0.0) {
    const std::int64_t clipped =
        std::accumulate(band_clipped.begin(), band_clipped.end(), std::int64_t{0});
    out.clipped_warning =
        std::to_string(clipped) + " pixels (" + Num(100 * out.clipped_fraction, 3) +
        " % of the frame) are clipped in every frame, the shortest exposure (" +
        frames[order.front()].name + ", " + Num(frames[order.front()].exposure_s) +
        " s) included: their values are lower bounds (a sun or a lamp), the light there is "
        "lower in the result than in the scene; a shorter exposure records it";
    out.warnings.push_back(out.clipped_warning);
  }
  out.timings.merge_s = SecondsSince(stage);
  out.seconds = SecondsSince(plan.start);
  return out;
}

}  // namespace

bool ResponseMethodFromName(const std::string& name, ResponseMethod* method) {
  for (ResponseMethod m : {ResponseMethod::kAuto, ResponseMethod::kLinear, ResponseMethod::kSrgb,
                           ResponseMethod::kDebevec, ResponseMethod::kRobertson}) {
    if (name == ResponseMethodName(m)) {
      *method = m;
      return true;
    }
  }
  return false;
}

std::string ResponseMethodName(ResponseMethod method) {
  switch (method) {
    case ResponseMethod::kAuto:
      return "auto";
    case ResponseMethod::kLinear:
      return "linear";
    case ResponseMethod::kSrgb:
      return "srgb";
    case ResponseMethod::kDebevec:
      return "debevec";
    case ResponseMethod::kRobertson:
      return "robertson";
  }
  return "";
}

std::string BracketOptions::ValidationError() const {
  for (double t : exposures_s) {
    if (!std::isfinite(t) || t <= 0.0) {
      return "--exposures: every exposure time must be a positive number of seconds (got " +
             Num(t) + ")";
    }
  }
  if (align_region) {
    const Eigen::Vector3d& d = *align_region;
    if (!d.allFinite() || !(d.z() > 0.0)) {
      return "align region (" + Num(d.x()) + ", " + Num(d.y()) + ", " + Num(d.z()) +
             "): needs a finite centre and a positive radius";
    }
  }
  if (!std::isfinite(max_shift_px) || max_shift_px <= 0.0) {
    return "max_shift_px must be positive (got " + Num(max_shift_px) + ")";
  }
  if (!std::isfinite(max_megapixels) || max_megapixels <= 0.0) {
    return "--max-megapixels must be positive (got " + Num(max_megapixels) + ")";
  }
  if (!(clip_level > 0.5 && clip_level <= 1.0)) {
    return "clip_level must be in (0.5, 1] (got " + Num(clip_level) + ")";
  }
  if (!(noise_floor >= 0.0 && noise_floor <= 0.1)) {
    return "noise_floor must be in [0, 0.1] (got " + Num(noise_floor) + ")";
  }
  if (clip_grow_px < 0 || clip_grow_px > 16) {
    return "clip_grow_px must be in [0, 16] (got " + std::to_string(clip_grow_px) + ")";
  }
  return "";
}

nlohmann::json MergedBracket::ToJson() const {
  nlohmann::json j;
  j["width"] = radiance.width;
  j["height"] = radiance.height;
  j["reference_index"] = reference_index;
  j["response_used"] = response_used;
  j["clipped_fraction"] = clipped_fraction;
  j["invalid_fraction"] = invalid_fraction;
  nlohmann::json fr = nlohmann::json::array();
  for (const BracketFrameInfo& f : frames) {
    fr.push_back({{"path", f.path},
                  {"exposure_s", f.exposure_s},
                  {"exposure_source", f.exposure_source},
                  {"shift_px", {f.shift_px.x(), f.shift_px.y()}},
                  {"aligned", f.aligned},
                  {"align_correlation", f.align_correlation},
                  {"align_pixels", f.align_pixels},
                  {"clipped_fraction", f.clipped_fraction},
                  {"dark_fraction", f.dark_fraction},
                  {"invalid_fraction", f.invalid_fraction}});
  }
  j["frames"] = fr;
  nlohmann::json curve = nlohmann::json::array();
  for (const auto& rgb : response_curve) curve.push_back({rgb[0], rgb[1], rgb[2]});
  j["response_curve"] = curve;
  auto number = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); };
  j["response_check"] = {{"misfit_srgb", number(response_check.misfit_srgb)},
                         {"misfit_linear", number(response_check.misfit_linear)},
                         {"misfit_recovered", number(response_check.misfit_recovered)},
                         {"shape_to_srgb", number(response_check.shape_to_srgb)},
                         {"shape_to_linear", number(response_check.shape_to_linear)},
                         {"looks_like", response_check.looks_like}};
  nlohmann::json disagreement = nlohmann::json::array();
  for (double v : exposure_disagreement_stops) disagreement.push_back(number(v));
  j["exposure_disagreement_stops"] = disagreement;
  j["warnings"] = warnings;
  j["seconds"] = seconds;
  j["timings_s"] = {{"read", timings.read_s},
                    {"align", timings.align_s},
                    {"response", timings.response_s},
                    {"merge", timings.merge_s}};
  return j;
}

MergedBracket MergeFrames(const std::vector<Image>& images, const std::vector<double>& exposures_s,
                          const std::vector<std::string>& names, const BracketOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  if (images.empty()) throw InputError("a bracket needs at least one frame");
  if (!names.empty() && names.size() != images.size()) {
    throw InputError("got " + std::to_string(names.size()) + " names for " +
                     std::to_string(images.size()) + " frames");
  }
  const std::vector<double>& times =
      options.exposures_s.empty() ? exposures_s : options.exposures_s;
  if (times.size() != images.size()) {
    throw InputError("got " + std::to_string(times.size()) + " exposure times for " +
                     std::to_string(images.size()) + " frames");
  }
  Plan plan;
  for (size_t i = 0; i < images.size(); ++i) {
    Frame f;
    f.name = names.empty() ? "frame " + std::to_string(i) : names[i];
    if (images[i].empty()) throw InputError(f.name + ": has no pixels");
    f.linear = images[i].encoding == Encoding::kLinear;
    f.data = ToMat3(images[i], CV_32F, f.name);
    f.exposure_s = times[i];
    plan.frames.push_back(std::move(f));
    plan.exposure_source.push_back("given");
  }
  CheckSameFormat(plan.frames);
  CheckExposures(plan.frames);
  return Merge(std::move(plan), options);
}

MergedBracket MergeBracket(const std::vector<std::string>& paths, const BracketOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  if (paths.empty()) throw InputError("no photos given");
  if (!options.exposures_s.empty() && options.exposures_s.size() != paths.size()) {
    throw InputError("--exposures: got " + std::to_string(options.exposures_s.size()) +
                     " exposure times for " + std::to_string(paths.size()) +
                     " photos (give one per photo, in the same order)");
  }
  ReadOptions read;
  read.to_linear = false;
  read.max_megapixels = options.max_megapixels;
  Plan plan;
  std::vector<ImageMetadata> metadata;
  for (size_t i = 0; i < paths.size(); ++i) {
    int width = 0, height = 0, channels = 0;
    const ImageMetadata header = ReadImageMetadata(paths[i], &width, &height, &channels);
    Frame f;
    f.name = paths[i];
    ImageMetadata m;
    if (header.is_float_file || header.bits_per_sample > 16) {
      // Float (and 32-bit integer) files: float values, kept as they are.
      LoadedImage loaded = ReadImage(paths[i], read);
      m = loaded.metadata;
      f.linear = loaded.image.encoding == Encoding::kLinear;
      f.data = ToMat3(loaded.image, CV_32F, f.name);
      // Transparent pixels (alpha <= 0) hold no data, as ReadPhoto masks them:
      // NaN, which the merge gives no weight.
      const int a = m.alpha_channel;
      if (a >= 0 && a < loaded.image.channels) {
        for (int y = 0; y < loaded.image.height; ++y) {
          const float* in = loaded.image.row(y);
          float* rgb = f.data.ptr<float>(y);
          for (int x = 0; x < loaded.image.width; ++x) {
            if (!(in[x * loaded.image.channels + a] > 0.0f)) {
              for (int c = 0; c < 3; ++c) rgb[3 * x + c] = kNaN;
            }
          }
        }
      }
    } else {
      // 8/16-bit files as stored: no float copy of a 24 MP photo.
      IntegerPixels px = ReadIntegerPixels(paths[i], read);
      m = px.metadata;
      f.linear = !px.srgb_encoded;
      f.data = IntegerToMat3(px, f.name);
      f.transparent = TransparentPixels(px);
    }
    if (!options.exposures_s.empty()) {
      f.exposure_s = options.exposures_s[i];
      plan.exposure_source.push_back("given");
    } else if (m.exposure_time_s) {
      f.exposure_s = *m.exposure_time_s;
      plan.exposure_source.push_back("exif");
    } else if (paths.size() == 1) {
      f.exposure_s = 1.0;
      plan.exposure_source.push_back("assumed");
      plan.warnings.push_back(f.name + ": no exposure time in its metadata; assumed 1 s");
    } else if (!m.invalid_exposure_time.empty()) {
      throw InputError(f.name + ": its exposure time in the metadata (EXIF ExposureTime) is " +
                       m.invalid_exposure_time +
                       ", not a positive number of seconds; give the times of all photos with "
                       "--exposures T1,T2,... (seconds, in the order of the photos)");
    } else {
      throw InputError(f.name +
                       ": has no exposure time in its metadata (EXIF ExposureTime); give the "
                       "times of all photos with --exposures T1,T2,... (seconds, in the order "
                       "of the photos)");
    }
    metadata.push_back(m);
    plan.frames.push_back(std::move(f));
  }
  for (size_t i = 1; i < plan.frames.size(); ++i) {
    if (metadata[i].bits_per_sample != metadata[0].bits_per_sample ||
        metadata[i].is_float_file != metadata[0].is_float_file) {
      auto describe = [](const ImageMetadata& m) {
        return std::to_string(m.bits_per_sample) + "-bit" + (m.is_float_file ? " float" : "");
      };
      throw InputError(paths[i] + ": is " + describe(metadata[i]) + " but " + paths[0] + " is " +
                       describe(metadata[0]) +
                       " (the frames of a bracket must have the same bit depth)");
    }
  }
  CheckSameFormat(plan.frames);
  CheckExposures(plan.frames);
  return Merge(std::move(plan), options);
}

}  // namespace mb
