#include <algorithm>
#include <cmath>
#include <numeric>

#include <opencv2/imgproc.hpp>
#include <opencv2/photo.hpp>

#include "capture/bracket_internal.h"
#include "core/error.h"

namespace mb::bracket_internal {
namespace {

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

// The misfit of a decoding on the frame pairs (EvaluatePairs).
double Misfit(const std::vector<ExposurePair>& pairs, const std::vector<Frame>& frames,
              const Linearization& lin) {
  return EvaluatePairs(pairs, frames, lin).misfit;
}

// Whether misfit `a` is clearly worse than `b` (NaN: cannot tell, no).
bool Worse(double a, double b) { return a > b * (1.0 + kExactFitRel) + kMisfitSlack; }

Linearization Exact(Linearization::Kind kind) {
  Linearization lin;
  lin.kind = kind;
  return lin;
}

// A gross contradiction of the exposure times: a longer exposure that is the
// darker photo (BrightnessVotes). Throws InputError.
void CheckExposureOrder(const std::vector<Frame>& frames, const std::vector<int>& order,
                        const std::vector<Eigen::Vector2d>& shifts) {
  for (size_t k = 0; k + 1 < order.size(); ++k) {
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
}

// auto: how well the exact decodings fit the bracket, and a warning when
// files tagged linear fit sRGB clearly better.
void CheckTheFilesEncoding(const std::vector<ExposurePair>& pairs, const std::vector<Frame>& frames,
                           const ResponseChoice& choice, MergedBracket* out) {
  if (!choice.float_input && frames.size() > 1 && choice.method == ResponseMethod::kAuto) {
    out->response_check.misfit_srgb = Misfit(pairs, frames, Exact(Linearization::kSrgb));
    out->response_check.misfit_linear = Misfit(pairs, frames, Exact(Linearization::kIdentity));
  }
  const MergedBracket::ResponseCheck& check = out->response_check;
  if (choice.linear_input && !choice.float_input && Worse(check.misfit_linear, check.misfit_srgb)) {
    out->warnings.push_back(frames[0].name +
                            ": the files say they are linear, but the bracket fits "
                            "the sRGB decoding better (misfit " +
                            Num(check.misfit_srgb, 3) + " against " + Num(check.misfit_linear, 3) +
                            " linear): if they are display-encoded, give --response srgb");
  }
}

struct RecoveredCurve {
  std::string problem;  // why recovery is ill-posed; empty when it worked
  Curve curve;
  CurveShape shape;
};

// Debevec's or Robertson's recovery (OpenCV) on samples chosen across the
// frames, or why it is ill-posed.
RecoveredCurve RecoverCurve(const std::vector<Frame>& frames, const std::vector<int>& order,
                            const std::vector<Eigen::Vector2d>& shifts, const MergeParams& params,
                            const ResponseChoice& choice) {
  RecoveredCurve r;
  const int count = static_cast<int>(frames.size());
  const bool robertson = choice.method == ResponseMethod::kRobertson;
  const int n = robertson ? kRobertsonSamplesSide : kDebevecSamplesSide;
  if (count < 2) {
    r.problem = "a single photo";
    return r;
  }
  if (choice.ratio < kMinExposureRatio) {
    r.problem = "the exposures differ by only a factor " + Num(choice.ratio, 3);
    return r;
  }
  const ResponseSamples samples = ChooseSamples(frames, order, shifts, n * n, params);
  if (static_cast<int>(samples.points.size()) < n * n / 2) {
    r.problem = "only " + std::to_string(samples.points.size()) +
                " smooth, aligned sample pixels were found";
    return r;
  }
  if (samples.code_coverage < kMinCodeCoverage) {
    r.problem = "the samples show only " + Num(100 * samples.code_coverage, 3) + " % of the codes";
    return r;
  }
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
  r.problem = FinishCurve(raw, samples, clip_code, &r.curve, &r.shape);
  return r;
}

// The recovered curve, bounded and scaled like the exact decoding its shape
// is closer to; the exact decoding only where recovery is ill-posed (sRGB,
// unless the files are clearly linear). The recovered curve is kept even
// where an exact decoding fits as well: the ball fitted on that merge was
// better on the sample bracket (docs/algorithms.md, exposure brackets).
Linearization ChooseRecoveredOrExact(const RecoveredCurve& r,
                                     const std::vector<ExposurePair>& pairs,
                                     const std::vector<Frame>& frames, const ResponseChoice& choice,
                                     MergedBracket* out) {
  const ResponseMethod method = choice.method;
  const std::string name = method == ResponseMethod::kRobertson ? "robertson" : "debevec";
  Linearization recovered;
  recovered.kind = Linearization::kCurve;
  recovered.curve = r.curve;
  if (r.problem.empty()) {
    out->response_check.shape_to_srgb = r.shape.to_srgb;
    out->response_check.shape_to_linear = r.shape.to_linear;
    out->response_check.looks_like = r.shape.Name();
    if (method == ResponseMethod::kAuto) {
      out->response_check.misfit_recovered = Misfit(pairs, frames, recovered);
    }
  }
  const MergedBracket::ResponseCheck& check = out->response_check;
  const bool exact_linear =
      method == ResponseMethod::kAuto && Worse(check.misfit_srgb, check.misfit_linear);
  const std::string file_says_srgb =
      frames[0].name +
      ": the files say (or are taken to be) sRGB-encoded, but the bracket's "
      "own response is linear";
  Linearization lin;
  if (r.problem.empty()) {
    lin = recovered;
    out->response_used = name + " (recovered, shaped like " + r.shape.Name() + ")";
    if (r.shape.LinearLike()) {
      out->warnings.push_back(file_says_srgb + " (the recovered curve is " +
                              Num(r.shape.to_linear, 3) + " from the linear decoding's shape, " +
                              Num(r.shape.to_srgb, 3) + " from sRGB's): scaled as linear");
    }
  } else {
    lin = Exact(exact_linear ? Linearization::kIdentity : Linearization::kSrgb);
    out->response_used = std::string(exact_linear ? "linear" : "srgb") + " (fallback: " + name +
                         " recovery is ill-posed: " + r.problem +
                         (exact_linear ? "; linear fits the bracket better than sRGB" : "") + ")";
    if (method != ResponseMethod::kAuto) {
      out->warnings.push_back("--response " + name + ": " + r.problem +
                              "; used the sRGB decoding instead");
    }
  }
  const bool display_encoded = !choice.linear_input && method != ResponseMethod::kLinear;
  if (lin.kind == Linearization::kIdentity && display_encoded) {
    out->warnings.push_back(file_says_srgb + " (misfit " + Num(check.misfit_linear, 3) +
                            " linear against " + Num(check.misfit_srgb, 3) +
                            " sRGB): decoded as linear; give --response srgb to override");
  }
  return lin;
}

// The exposure times against the pixels, with the response in use: the
// disagreement of each pair, and a warning above kExposureWarnStops.
void CheckExposureTimes(const std::vector<ExposurePair>& pairs, const std::vector<Frame>& frames,
                        const Linearization& lin, MergedBracket* out) {
  if (pairs.empty()) return;
  const PairEvidence ev = EvaluatePairs(pairs, frames, lin);
  for (size_t k = 0; k < pairs.size(); ++k) {
    const double error_stops = ev.median_log_error[k] / std::log(2.0);
    out->exposure_disagreement_stops.push_back(error_stops);
    if (!(std::abs(error_stops) > kExposureWarnStops)) continue;  // NaN: too few pixels
    const Frame& a = frames[pairs[k].shorter];
    const Frame& b = frames[pairs[k].longer];
    const double stated_stops = std::log2(b.exposure_s / a.exposure_s);
    out->warnings.push_back(
        b.name + " is " + Num(std::exp2(stated_stops + error_stops), 3) + " times as bright as " +
        a.name + " (median of " + std::to_string(ev.values[k]) +
        " well-exposed values), but their exposure times (" + Num(b.exposure_s) + " s, " +
        Num(a.exposure_s) + " s) say " + Num(b.exposure_s / a.exposure_s, 3) + " (" +
        Num(std::abs(error_stops), 2) + " stop" + (error_stops > 0 ? "s brighter" : "s darker") +
        " than stated, more than the " + Num(kExposureWarnStops) +
        " stop that nominal shutter times explain): check the exposure times (EXIF, or "
        "--exposures)");
  }
}

}  // namespace

void DecideResponse(const std::vector<Frame>& frames, const std::vector<int>& order,
                    const std::vector<Eigen::Vector2d>& shifts, const MergeParams& params,
                    const ResponseChoice& choice, Linearization* lin,
                    std::vector<SampleTables>* tables, MergedBracket* out) {
  // The bracket's own evidence: frames adjacent in exposure compared on the
  // same pixels.
  const std::vector<ExposurePair> pairs =
      frames.size() > 1 ? CollectPairs(frames, order, shifts, params) : std::vector<ExposurePair>();
  CheckExposureOrder(frames, order, shifts);
  CheckTheFilesEncoding(pairs, frames, choice, out);
  if (choice.recover) {
    const RecoveredCurve recovered = RecoverCurve(frames, order, shifts, params, choice);
    *lin = ChooseRecoveredOrExact(recovered, pairs, frames, choice, out);
    for (size_t i = 0; i < frames.size(); ++i) (*tables)[i] = MakeTables(frames[i], *lin, params);
  }
  CheckExposureTimes(pairs, frames, *lin, out);
  if (!choice.linear_input || frames[0].data.depth() != CV_32F) {
    out->response_curve.resize(kCodes);
    for (int z = 0; z < kCodes; ++z) {
      for (int c = 0; c < 3; ++c) {
        out->response_curve[z][c] = static_cast<float>((*lin)(z / 255.0, c));
      }
    }
  }
}

}  // namespace mb::bracket_internal
