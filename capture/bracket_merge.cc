#include <algorithm>
#include <cmath>
#include <numeric>

#include <opencv2/imgproc.hpp>

#include "capture/bracket_internal.h"
#include "core/parallel.h"

namespace mb::bracket_internal {
namespace {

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

// The merged value of each pixel and channel of rows [y0, y1) from the
// band's sums: the weighted mean; else the darkest sample when it is clipped
// (a lower bound, kMaskClipped); else the longest unclipped one (dark: noisy
// but not biased); else none (kMaskInvalid, 0). Counts the band's clipped
// and invalid pixels.
void FinishBand(const BandState& st, int y0, int y1, MergedBracket* out, std::int64_t* clipped,
                std::int64_t* invalid) {
  const int w = out->radiance.width;
  for (int y = y0; y < y1; ++y) {
    const size_t row = static_cast<size_t>(y - y0) * w * 3;
    float* rad = out->radiance.row(y);
    std::uint8_t* mask = out->mask.data() + static_cast<size_t>(y) * w;
    for (int x = 0; x < w; ++x) {
      std::uint8_t m = kMaskOk;
      for (int c = 0; c < 3; ++c) {
        const size_t k = row + 3 * x + c;
        float merged = 0.0f;
        if (st.den[k] > 0.0f) {
          merged = st.num[k] / st.den[k];
        } else if (!std::isnan(st.dark[k]) && st.dark_clipped[k]) {
          merged = st.dark[k];
          m = std::max(m, kMaskClipped);
        } else if (!std::isnan(st.longest[k])) {
          merged = st.longest[k];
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
        ++*invalid;
      } else if (m == kMaskClipped) {
        ++*clipped;
      }
      mask[x] = m;
    }
  }
}

}  // namespace

void MergeBands(const std::vector<Frame>& frames, const std::vector<SampleTables>& tables,
                const Linearization& lin, const MergeParams& params, const std::vector<int>& order,
                const std::vector<Eigen::Vector2d>& shifts, int threads, MergedBracket* merged) {
  MergedBracket& out = *merged;
  const int count = static_cast<int>(frames.size());
  const int w = frames[0].data.cols, h = frames[0].data.rows;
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
  // Each band's pixels and counts are its own: the merge is the same at any
  // thread count.
  ParallelFor(bands, threads, [&](size_t band_begin, size_t band_end) {
    // Per pixel and channel of a band: the weighted sums, the darkest finite
    // sample (and whether it is clipped), the longest unclipped one.
    const size_t n = static_cast<size_t>(kMergeBandRows) * w * 3;
    std::vector<float> num(n), den(n), dark(n), longest(n);
    std::vector<std::uint8_t> dark_clipped(n);
    const BandState state{num.data(), den.data(), dark.data(), longest.data(), dark_clipped.data()};
    // Source planes: the band's rows and one more (the stencil's lower taps).
    const size_t plane = static_cast<size_t>(kMergeBandRows + 1) * w * 3;
    std::vector<float> value(plane), weight(plane), clip(plane);
    for (int b = static_cast<int>(band_begin); b < static_cast<int>(band_end); ++b) {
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
      FinishBand(state, y0, y1, &out, &band_clipped[b], &band_invalid[b]);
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
}

}  // namespace mb::bracket_internal
