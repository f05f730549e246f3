#include "capture/detect_edges.h"

#include <algorithm>
#include <cmath>
#include <thread>

#include <Eigen/Cholesky>
#include <opencv2/core.hpp>

#include "core/check.h"

namespace mb::detect_internal {
namespace {

constexpr int kSrgbTableSize = 4096;  // intervals of the sRGB decode table on [0, 1]
constexpr double kMadToSigma = 1.4826;
// The rim model is fitted to the raw samples within kModelRange +
// ProfileSearch::model_margin_px of the derivative's peak, its outline sought
// within kModelRange of the peak.
constexpr double kModelRange = 1.2;
// ParallelFor gives each thread at least this many items (fewer do not pay
// for starting a thread).
constexpr size_t kMinItemsPerThread = 64;

// Luminance of one pixel from the photo's channels (no decoding).
inline float RawLuma(const float* px, int channels) {
  if (channels >= 3) return kLumaR * px[0] + kLumaG * px[1] + kLumaB * px[2];
  return px[0];
}

// Tables of the blurred rim-model basis functions in units of the blur:
// x = t / sigma on [-kTableMax, kTableMax] with step 1 / kTableRes.
constexpr double kTableMax = 12.0;
constexpr int kTableRes = 100;

struct RimTables {
  std::vector<double> phi;   // Phi(x), the unit Gaussian's CDF
  std::vector<double> ramp;  // (x H(x)) * g = x Phi(x) + phi(x)
  std::vector<double> cusp;  // (sqrt(-x) H(-x)) * g
  RimTables() {
    const int n = static_cast<int>(2 * kTableMax * kTableRes) + 1;
    phi.resize(n);
    ramp.resize(n);
    cusp.resize(n);
    constexpr int kQuad = 400;  // midpoint rule over +-8 sigma for the cusp
    for (int i = 0; i < n; ++i) {
      const double x = -kTableMax + static_cast<double>(i) / kTableRes;
      phi[i] = 0.5 * std::erfc(-x / std::sqrt(2.0));
      ramp[i] = x * phi[i] + std::exp(-0.5 * x * x) / std::sqrt(2.0 * M_PI);
      double acc = 0.0;
      for (int k = 0; k < kQuad; ++k) {
        const double u = -8.0 + 16.0 * (k + 0.5) / kQuad;
        const double arg = -(x - u);
        if (arg > 0.0) acc += std::sqrt(arg) * std::exp(-0.5 * u * u);
      }
      cusp[i] = acc * (16.0 / kQuad) / std::sqrt(2.0 * M_PI);
    }
  }
  static double Lookup(const std::vector<double>& t, double x) {
    const double pos = (x + kTableMax) * kTableRes;
    const int i = std::clamp(static_cast<int>(pos), 0, static_cast<int>(t.size()) - 2);
    const double f = std::clamp(pos - i, 0.0, 1.0);
    return t[i] + f * (t[i + 1] - t[i]);
  }
};

const RimTables& Tables() {
  static const RimTables tables;
  return tables;
}

// Residual sum of squares of the rim model with the outline at s0: the
// least-squares fit of the blurred basis {1, t, Phi, ramp, cusp} (the span of
// the model's two sides, t = s - s0) to the profile.
double RimModelSse(const std::vector<double>& profile, double s_first, double step, double s0,
                   double sigma, bool* ok) {
  const RimTables& tb = Tables();
  // The upper triangle of A^T A, A^T b and b^T b, accumulated by hand (this
  // is the detector's innermost loop).
  double m[5][5] = {};
  double atb[5] = {};
  double btb = 0.0;
  const double sqrt_sigma = std::sqrt(sigma);
  const double inv_sigma = 1.0 / sigma;
  for (size_t j = 0; j < profile.size(); ++j) {
    const double t = s_first + j * step - s0;
    const double x = t * inv_sigma;
    double ph, rp, cusp;
    if (x < -kTableMax) {
      ph = 0.0;
      rp = 0.0;
      cusp = std::sqrt(-t);
    } else if (x > kTableMax) {
      ph = 1.0;
      rp = t;
      cusp = 0.0;
    } else {
      const double pos = (x + kTableMax) * kTableRes;
      const int i = std::min(static_cast<int>(pos), static_cast<int>(tb.phi.size()) - 2);
      const double f = pos - i;
      ph = tb.phi[i] + f * (tb.phi[i + 1] - tb.phi[i]);
      rp = sigma * (tb.ramp[i] + f * (tb.ramp[i + 1] - tb.ramp[i]));
      cusp = sqrt_sigma * (tb.cusp[i] + f * (tb.cusp[i + 1] - tb.cusp[i]));
    }
    const double a[5] = {1.0, t, ph, rp, cusp};
    const double y = profile[j];
    for (int r = 0; r < 5; ++r) {
      for (int c = r; c < 5; ++c) m[r][c] += a[r] * a[c];
      atb[r] += a[r] * y;
    }
    btb += y * y;
  }
  Eigen::Matrix<double, 5, 5> ata;
  for (int r = 0; r < 5; ++r)
    for (int c = r; c < 5; ++c) ata(r, c) = ata(c, r) = m[r][c];
  const Eigen::Map<const Eigen::Matrix<double, 5, 1>> atb_v(atb);
  const Eigen::LDLT<Eigen::Matrix<double, 5, 5>> ldlt(ata);
  *ok = ldlt.info() == Eigen::Success;
  if (!*ok) return 0.0;
  const Eigen::Matrix<double, 5, 1> c = ldlt.solve(atb_v);
  *ok = c.allFinite();
  return btb - c.dot(atb_v);
}

}  // namespace

bool FitRimModel(const std::vector<double>& profile, double s_first, double step, double s_init,
                 double range, double psf_sigma, double* s0, double* sse_out) {
  if (profile.size() < 8 || !(psf_sigma > 0.0)) return false;
  // A coarse grid, then a fine one around its best, then a parabola.
  double best_s = s_init, best_sse = 0.0;
  bool have = false;
  auto eval = [&](double s, double* out) {
    bool ok = false;
    *out = RimModelSse(profile, s_first, step, s, psf_sigma, &ok);
    return ok;
  };
  constexpr double kCoarse = 0.3, kFine = 0.075;
  const int n = static_cast<int>(std::ceil(range / kCoarse));
  for (int i = -n; i <= n; ++i) {
    double v;
    if (!eval(s_init + i * kCoarse, &v)) return false;
    if (!have || v < best_sse) {
      have = true;
      best_sse = v;
      best_s = s_init + i * kCoarse;
    }
  }
  double sse[5];
  for (int i = -2; i <= 2; ++i) {
    if (!eval(best_s + i * kFine, &sse[i + 2])) return false;
  }
  int best = 2;
  for (int i = 0; i < 5; ++i)
    if (sse[i] < sse[best]) best = i;
  double delta = 0.0;
  if (best > 0 && best < 4) {
    const double den = sse[best - 1] - 2.0 * sse[best] + sse[best + 1];
    if (den > 0.0) delta = 0.5 * (sse[best - 1] - sse[best + 1]) / den;
  }
  *s0 = best_s + (best - 2 + std::clamp(delta, -0.5, 0.5)) * kFine;
  if (sse_out != nullptr) *sse_out = sse[best];
  return true;
}

void ParallelFor(size_t n, int threads, const std::function<void(size_t, size_t)>& fn,
                 size_t min_items_per_thread) {
  if (n == 0) return;
  const size_t t = std::min<size_t>(
      std::max(threads, 1), std::max<size_t>(1, n / std::max<size_t>(1, min_items_per_thread)));
  if (t <= 1) {
    fn(0, n);
    return;
  }
  // OpenCV's pool keeps its threads (and their scratch memory) between
  // calls; each stripe is one contiguous range whatever thread runs it.
  cv::parallel_for_(
      cv::Range(0, static_cast<int>(t)),
      [&](const cv::Range& r) {
        for (int i = r.start; i < r.end; ++i) fn(n * i / t, n * (i + 1) / t);
      },
      static_cast<double>(t));
}

double LumaSampler::Sample(double x, double y) const {
  const int x0 = std::min(static_cast<int>(x), std::max(width() - 2, 0));
  const int y0 = std::min(static_cast<int>(y), std::max(height() - 2, 0));
  const int x1 = std::min(x0 + 1, width() - 1);
  const int y1 = std::min(y0 + 1, height() - 1);
  const double fx = x - x0, fy = y - y0;
  const double top = (1.0 - fx) * At(x0, y0) + fx * At(x1, y0);
  const double bottom = (1.0 - fx) * At(x0, y1) + fx * At(x1, y1);
  return (1.0 - fy) * top + fy * bottom;
}

PhotoLuma::PhotoLuma(const Image& photo) : photo_(photo) {
  if (photo.encoding == Encoding::kSrgb) {
    table_.resize(kSrgbTableSize + 1);
    for (int i = 0; i <= kSrgbTableSize; ++i) {
      table_[i] = SrgbToLinear(static_cast<float>(i) / kSrgbTableSize);
    }
  }
}

float PhotoLuma::Decode(float v) const {
  if (!(v > 0.0f)) return 0.0f;
  if (v >= 1.0f) return SrgbToLinear(v);
  const float pos = v * kSrgbTableSize;
  const int i = static_cast<int>(pos);
  const float f = pos - i;
  return table_[i] + f * (table_[i + 1] - table_[i]);
}

float PhotoLuma::At(int x, int y) const {
  const float* px = photo_.pixels.data() + photo_.index(x, y);
  if (table_.empty()) return RawLuma(px, photo_.channels);
  if (photo_.channels >= 3) {
    return kLumaR * Decode(px[0]) + kLumaG * Decode(px[1]) + kLumaB * Decode(px[2]);
  }
  return Decode(px[0]);
}

LumaPlane BlockAverageLuma(const Image& photo, int factor, int threads) {
  MB_CHECK_GE(factor, 1);
  LumaPlane out;
  out.factor = factor;
  out.w = photo.width / factor;
  out.h = photo.height / factor;
  out.values.assign(static_cast<size_t>(out.w) * out.h, 0.0f);
  if (out.w == 0 || out.h == 0) return out;
  const int c = photo.channels;
  const float norm = 1.0f / static_cast<float>(factor * factor);
  // Each thread owns a band of output rows: the same sums in the same order
  // whatever the thread count.
  auto rows = [&](int y_begin, int y_end) {
    std::vector<float> acc(out.w);
    for (int y = y_begin; y < y_end; ++y) {
      std::fill(acc.begin(), acc.end(), 0.0f);
      for (int dy = 0; dy < factor; ++dy) {
        const float* src = photo.row(y * factor + dy);
        if (c >= 3) {
          for (int x = 0; x < out.w; ++x) {
            float s = 0.0f;
            const float* p = src + static_cast<size_t>(x) * factor * c;
            for (int dx = 0; dx < factor; ++dx, p += c) {
              s += kLumaR * p[0] + kLumaG * p[1] + kLumaB * p[2];
            }
            acc[x] += s;
          }
        } else {
          for (int x = 0; x < out.w; ++x) {
            float s = 0.0f;
            const float* p = src + static_cast<size_t>(x) * factor * c;
            for (int dx = 0; dx < factor; ++dx, p += c) s += p[0];
            acc[x] += s;
          }
        }
      }
      float* dst = out.values.data() + static_cast<size_t>(y) * out.w;
      for (int x = 0; x < out.w; ++x) dst[x] = acc[x] * norm;
    }
  };
  ParallelFor(static_cast<size_t>(out.h), threads,
              [&](size_t b, size_t e) { rows(static_cast<int>(b), static_cast<int>(e)); });
  return out;
}

LumaPlane HalveLuma(const LumaPlane& plane) {
  LumaPlane out;
  out.factor = plane.factor * 2;
  out.w = plane.w / 2;
  out.h = plane.h / 2;
  out.values.resize(static_cast<size_t>(out.w) * out.h);
  for (int y = 0; y < out.h; ++y) {
    const float* a = plane.values.data() + static_cast<size_t>(2 * y) * plane.w;
    const float* b = a + plane.w;
    float* dst = out.values.data() + static_cast<size_t>(y) * out.w;
    for (int x = 0; x < out.w; ++x) {
      dst[x] = 0.25f * (a[2 * x] + a[2 * x + 1] + b[2 * x] + b[2 * x + 1]);
    }
  }
  return out;
}

double EstimateNoiseSigma(const LumaSampler& luma) {
  const int w = luma.width(), h = luma.height();
  if (w < 3 || h < 3) return 0.0;
  // About 40000 samples on a grid whose step does not alias with 8x8 JPEG blocks.
  const double cells = static_cast<double>(w - 2) * (h - 2) / 40000.0;
  int step = std::max(1, static_cast<int>(std::sqrt(std::max(cells, 1.0))));
  if (step > 1 && step % 8 == 0) ++step;
  std::vector<double> r;
  r.reserve(static_cast<size_t>((w / step + 1) * (h / step + 1)));
  for (int y = 1; y < h - 1; y += step) {
    for (int x = 1; x < w - 1; x += step) {
      const double mean4 =
          0.25 * (luma.At(x - 1, y) + luma.At(x + 1, y) + luma.At(x, y - 1) + luma.At(x, y + 1));
      r.push_back(std::abs(luma.At(x, y) - mean4));
    }
  }
  const size_t mid = r.size() / 2;
  std::nth_element(r.begin(), r.begin() + mid, r.end());
  // For white noise of variance s^2 the residual has variance (1 + 4/16) s^2.
  return kMadToSigma * r[mid] / std::sqrt(1.25);
}

double DerivativeNoiseSigma(double noise_sigma, double sigma_px) {
  return noise_sigma / (2.0 * std::pow(M_PI, 0.25) * std::pow(sigma_px, 1.5));
}

std::vector<EdgeHit> FindEdgesAlongNormals(const LumaSampler& luma,
                                           const std::vector<Eigen::Vector2d>& points,
                                           const std::vector<Eigen::Vector2d>& normals,
                                           const ProfileSearch& search) {
  MB_CHECK_EQ(points.size(), normals.size());
  MB_CHECK_GT(search.step_px, 0.0);
  MB_CHECK_GT(search.sigma_px, 0.0);
  const double h = search.step_px;
  // Derivative-of-Gaussian kernel in samples, normalised to unit response to
  // a unit ramp (so the output is luminance per pixel).
  const int k_radius = static_cast<int>(std::ceil(3.0 * search.sigma_px / h));
  std::vector<double> kernel(2 * k_radius + 1);
  double ramp = 0.0;
  for (int i = -k_radius; i <= k_radius; ++i) {
    const double u = i * h;
    kernel[i + k_radius] = u * std::exp(-0.5 * u * u / (search.sigma_px * search.sigma_px));
    ramp += kernel[i + k_radius] * u;
  }
  for (double& k : kernel) k /= ramp;
  const int s_radius = static_cast<int>(std::ceil(search.search_px / h)) + 1;
  const double model_half = kModelRange + search.model_margin_px;
  const int model_radius =
      search.model_psf_sigma_px > 0.0 ? static_cast<int>(std::ceil(model_half / h)) : 0;
  // Samples each side of the prediction: the derivative's support, or the
  // rim model's window, beyond the search window.
  const int m = s_radius + std::max(k_radius, model_radius);
  const int len = 2 * m + 1;
  const double prior_inv_var =
      search.prior_sigma_px > 0.0 ? 1.0 / (search.prior_sigma_px * search.prior_sigma_px) : 0.0;

  std::vector<EdgeHit> hits(points.size());
  // Each normal is independent: contiguous ranges per thread, the same
  // result for any thread count.
  auto range = [&](size_t n_begin, size_t n_end) {
    std::vector<double> profile(len);
    std::vector<double> deriv(len);
    std::vector<double> model;
    for (size_t n = n_begin; n < n_end; ++n) {
      EdgeHit& hit = hits[n];
      const Eigen::Vector2d& p = points[n];
      const Eigen::Vector2d& dir = normals[n];
      if (!luma.Inside(p.x(), p.y())) continue;
      hit.in_frame = true;
      // The contiguous run of samples inside the frame around the prediction.
      int lo = m, hi = m;
      profile[m] = luma.Sample(p.x(), p.y());
      while (lo > 0) {
        const Eigen::Vector2d q = p + ((lo - 1 - m) * h) * dir;
        if (!luma.Inside(q.x(), q.y())) break;
        --lo;
        profile[lo] = luma.Sample(q.x(), q.y());
      }
      while (hi < len - 1) {
        const Eigen::Vector2d q = p + ((hi + 1 - m) * h) * dir;
        if (!luma.Inside(q.x(), q.y())) break;
        ++hi;
        profile[hi] = luma.Sample(q.x(), q.y());
      }
      // Derivative where the whole kernel fits, within the search window.
      const int d_lo = std::max(lo + k_radius, m - s_radius);
      const int d_hi = std::min(hi - k_radius, m + s_radius);
      if (d_hi - d_lo < 2) continue;
      for (int j = d_lo; j <= d_hi; ++j) {
        double s = 0.0;
        for (int i = -k_radius; i <= k_radius; ++i) s += kernel[i + k_radius] * profile[j + i];
        deriv[j] = s;
      }
      // The prior-weighted strength of the derivative's peak at j; 0 where
      // j is no peak or too weak.
      auto peak_score = [&](int j) {
        const double a = std::abs(deriv[j]);
        if (a < search.min_strength) return 0.0;
        if (!(a >= std::abs(deriv[j - 1]) && a > std::abs(deriv[j + 1]))) return 0.0;
        const double d = (j - m) * h;
        if (std::abs(d) > search.search_px) return 0.0;
        return a * std::exp(-0.5 * d * d * prior_inv_var);
      };
      int best = -1;
      double best_score = 0.0;
      for (int j = d_lo + 1; j < d_hi; ++j) {
        const double score = peak_score(j);
        if (score > best_score) {
          best_score = score;
          best = j;
        }
      }
      if (best >= 0 && search.outermost_fraction > 0.0) {
        const double min_score = search.outermost_fraction * best_score;
        for (int j = d_hi - 1; j > best; --j) {
          if (peak_score(j) >= min_score) {
            best = j;
            break;
          }
        }
      }
      if (best < 0) continue;
      const double g0 = deriv[best];
      const double gm = deriv[best - 1];
      const double gp = deriv[best + 1];
      double delta = 0.0;
      if (gm * g0 > 0.0 && gp * g0 > 0.0) {
        // Gaussian through three samples: a parabola through their logs.
        const double lm = std::log(std::abs(gm)), l0 = std::log(std::abs(g0)),
                     lp = std::log(std::abs(gp));
        const double den = lm - 2.0 * l0 + lp;
        if (den < 0.0) delta = 0.5 * (lm - lp) / den;
      } else {
        const double am = std::abs(gm), a0 = std::abs(g0), ap = std::abs(gp);
        const double den = am - 2.0 * a0 + ap;
        if (den < 0.0) delta = 0.5 * (am - ap) / den;
      }
      delta = std::clamp(delta, -0.5, 0.5);
      hit.found = true;
      hit.offset_px = (best - m + delta) * h;
      if (search.model_psf_sigma_px > 0.0) {
        // The rim model on the raw samples around the peak.
        const int j0 =
            std::max(lo, static_cast<int>(std::floor(m + (hit.offset_px - model_half) / h)));
        const int j1 =
            std::min(hi, static_cast<int>(std::ceil(m + (hit.offset_px + model_half) / h)));
        if (j1 - j0 >= 8) {
          model.assign(profile.begin() + j0, profile.begin() + j1 + 1);
          double s0 = 0.0, sse = 0.0;
          if (FitRimModel(model, (j0 - m) * h, h, hit.offset_px, kModelRange,
                          search.model_psf_sigma_px, &s0, &sse) &&
              std::abs(s0) <= search.search_px) {
            hit.offset_px = s0;
            hit.model_sse = sse;
          }
        }
      }
      hit.point_px = p + hit.offset_px * dir;
      hit.strength = std::abs(g0);
      hit.contrast = g0 * std::sqrt(2.0 * M_PI) * search.sigma_px;
    }
  };
  ParallelFor(points.size(), search.threads, range, kMinItemsPerThread);
  return hits;
}

}  // namespace mb::detect_internal
