#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "capture/bracket_internal.h"
#include "core/error.h"
#include "core/parallel.h"

namespace mb::bracket_internal {
namespace {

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
                          const std::optional<Eigen::Vector3d>& disc, int threads) {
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
  // Rows are independent: the same at any thread count.
  ParallelFor(crop.height, threads, [&](size_t row_begin, size_t row_end) {
    Sample px[3];
    for (int y = static_cast<int>(row_begin); y < static_cast<int>(row_end); ++y) {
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

}  // namespace

std::vector<Eigen::Vector2d> AlignFrames(const std::vector<Frame>& frames,
                                         const std::vector<SampleTables>& tables,
                                         const Linearization& lin, const MergeParams& params,
                                         const std::vector<int>& order,
                                         const BracketOptions& options, MergedBracket* merged) {
  MergedBracket& out = *merged;
  const int count = static_cast<int>(frames.size());
  const int w = frames[0].data.cols, h = frames[0].data.rows;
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
      images[i] = MakeAlignImage(frames[i], tables[i], lin, params, crop, scale,
                                 options.align_region, options.threads);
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

  return shifts;
}

}  // namespace mb::bracket_internal
