#include "capture/internal/rim_fit.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>

#include <ceres/ceres.h>
#include <Eigen/Dense>

#include "capture/detect_ellipse_fit.h"

namespace mb::detect_internal {
namespace {

// Sectors of about this much arc (px) share the model's coefficients.
constexpr double kSectorPx = 3.0;
constexpr int kMinSectors = 24;
constexpr int kMaxSectors = 4096;
// A sector needs this many pixels, at least kMinSidePixels of them more
// than a pixel inside and as many outside.
constexpr int kMinSectorPixels = 10;
constexpr int kMinSidePixels = 3;
// The window reaches this many blurs beyond options' inner_px / outer_px.
constexpr double kWindowBlurs = 2.5;
// The linear coefficients per sector: 1, t, Phi, ramp, cusp.
// A tiny ridge on the per-sector normal equations (relative to their
// trace): a sector whose pixels do not tell the cusp from the ramp stays
// solvable.
constexpr double kRidge = 1e-9;
// The Cauchy loss's scale, in units of the median sector cost (second pass).
constexpr double kLossScale = 2.0;
// Rounds of collecting the pixels around the current outline and fitting.
constexpr int kRounds = 3;
// A sector counts as having a clear step (for sector points) when its step
// coefficient is this many times the pixel noise, and its robust weight at
// least kMinSectorWeight.
constexpr double kClearStepNoise = 6.0;
constexpr double kMinSectorWeight = 0.5;
// The blur stays within these (effective sigma, px).
constexpr double kMinBlur = 0.3;
constexpr double kMaxBlur = 8.0;
// Jackknife arcs.
constexpr std::array<int, 2> kJackknifeArcs = {16, 8};
// The compression k (px of outside per sqrt(px) of depth): starts at
// kInitialKPerSqrtR sqrt(2 r) (D/r = 10) and stays in [kMinK, kMaxK]; its
// derivative is taken over a step of kLogKStep in log k.
constexpr double kInitialKPerSqrtR = 20.0;
constexpr double kMinK = 2.0;
constexpr double kMaxK = 3.0e4;
constexpr double kLogKStep = 1e-3;
// The outside profile reaches this far (px) and is extrapolated to the
// outline from its first kFitSamples samples.
constexpr int kProfileReach = 1500;
constexpr int kFitSamples = 6;
// Bins in sqrt(depth) for the inside's integrals.
constexpr int kInsideBins = 48;
// The Cauchy scale is at least this many times the noise's cost of a
// sector of kMinSectorPixels pixels.
constexpr double kNoiseCostFloor = 4.0;

// The unit Gaussian on a table (x in [-kGaussMax, kGaussMax]).
constexpr double kGaussMax = 6.0;
constexpr int kGaussRes = 2000;

struct GaussTable {
  std::vector<double> g;
  GaussTable() {
    const int n = static_cast<int>(2 * kGaussMax * kGaussRes) + 2;
    g.resize(n);
    for (int i = 0; i < n; ++i) {
      const double x = -kGaussMax + static_cast<double>(i) / kGaussRes;
      g[i] = std::exp(-0.5 * x * x) / std::sqrt(2.0 * M_PI);
    }
  }
  double operator()(double x) const {
    const double pos = (x + kGaussMax) * kGaussRes;
    if (pos <= 0.0 || pos >= g.size() - 1) return 0.0;
    const int i = static_cast<int>(pos);
    return g[i] + (pos - i) * (g[i + 1] - g[i]);
  }
};

const GaussTable& Gauss() {
  static const GaussTable table;
  return table;
}

// The outline as centre and A = (1 / r0^2) [[1 + u, v], [v, 1 + w]]:
// (x - c)^T A (x - c) = 1. Parameters (cx, cy, u, v, w); a circle has
// v = 0, w = u (then 3 parameters: cx, cy, u).
struct Geometry {
  double r0 = 1.0;
  bool circle = false;
  int Size() const { return circle ? 3 : 5; }
  void Matrix(const double* p, double* a11, double* a12, double* a22) const {
    const double k = 1.0 / (r0 * r0);
    *a11 = k * (1.0 + p[2]);
    *a12 = circle ? 0.0 : k * p[3];
    *a22 = k * (1.0 + (circle ? p[2] : p[4]));
  }
  double Distance(const double* p, double x, double y) const {
    double a11, a12, a22;
    Matrix(p, &a11, &a12, &a22);
    const double dx = x - p[0], dy = y - p[1];
    const double ax = a11 * dx + a12 * dy, ay = a12 * dx + a22 * dy;
    const double q = std::max(dx * ax + dy * ay, 1e-300);
    const double sq = std::sqrt(q);
    return (sq - 1.0) * sq / std::max(std::hypot(ax, ay), 1e-300);
  }
  // The distance and its gradient in the parameters (grad has Size() entries).
  double DistanceAndGradient(const double* p, double x, double y, double* grad) const {
    const double k = 1.0 / (r0 * r0);
    double a11, a12, a22;
    Matrix(p, &a11, &a12, &a22);
    const double dx = x - p[0], dy = y - p[1];
    const double nx = a11 * dx + a12 * dy, ny = a12 * dx + a22 * dy;
    const double q = std::max(dx * nx + dy * ny, 1e-300);
    const double sq = std::sqrt(q);
    const double nn = std::max(std::hypot(nx, ny), 1e-300);
    const double f = q - sq, fp = 1.0 - 0.5 / sq;
    // d(d)/dc = -2 f' n / |n| + f (A n) / |n|^3
    const double anx = a11 * nx + a12 * ny, any = a12 * nx + a22 * ny;
    const double n3 = nn * nn * nn;
    grad[0] = -2.0 * fp * nx / nn + f * anx / n3;
    grad[1] = -2.0 * fp * ny / nn + f * any / n3;
    // d(d)/d(alpha) = f' (y^T E y) / |n| - f (n^T E y) / |n|^3, E = dA/d(alpha).
    auto term = [&](double e11, double e12, double e22) {
      const double ey_x = e11 * dx + e12 * dy, ey_y = e12 * dx + e22 * dy;
      return fp * (dx * ey_x + dy * ey_y) / nn - f * (nx * ey_x + ny * ey_y) / n3;
    };
    if (circle) {
      grad[2] = term(k, 0.0, k);
    } else {
      grad[2] = term(k, 0.0, 0.0);
      grad[3] = term(0.0, k, 0.0);
      grad[4] = term(0.0, 0.0, k);
    }
    return f / nn;
  }
  void FromEllipse(const Ellipse& e, double* p) const {
    const double th = e.angle_deg * M_PI / 180.0, c = std::cos(th), s = std::sin(th);
    const double ia = 1.0 / (e.semi_major_px * e.semi_major_px);
    const double ib = 1.0 / (e.semi_minor_px * e.semi_minor_px);
    const double r2 = r0 * r0;
    p[0] = e.center_px.x();
    p[1] = e.center_px.y();
    if (circle) {
      p[2] = 0.5 * (ia + ib) * r2 - 1.0;
      return;
    }
    p[2] = (c * c * ia + s * s * ib) * r2 - 1.0;
    p[3] = c * s * (ia - ib) * r2;
    p[4] = (s * s * ia + c * c * ib) * r2 - 1.0;
  }
  bool ToEllipse(const double* p, Ellipse* e) const {
    double a11, a12, a22;
    Matrix(p, &a11, &a12, &a22);
    const double tr = a11 + a22, det = a11 * a22 - a12 * a12;
    const double disc = std::sqrt(std::max(0.0, 0.25 * tr * tr - det));
    const double l_small = 0.5 * tr - disc, l_large = 0.5 * tr + disc;
    if (!(l_small > 0.0)) return false;
    e->center_px = Eigen::Vector2d(p[0], p[1]);
    e->semi_major_px = 1.0 / std::sqrt(l_small);
    e->semi_minor_px = 1.0 / std::sqrt(l_large);
    double angle = std::abs(a12) < 1e-300 ? (a11 <= a22 ? 0.0 : 90.0)
                                          : std::atan2(l_small - a11, a12) * 180.0 / M_PI;
    e->angle_deg = std::fmod(angle + 360.0, 180.0);
    return true;
  }
};

struct Pixel {
  float x, y, v;
};

// Inside the rim the ball reflects what lies just behind it, which the
// photo shows just outside: at depth u below the outline the reflected ray
// is deflected by about 2 sqrt(2 u / r), the direction the camera sees at
// k sqrt(u) px outside along the same normal (k = 2 f sqrt(2 / r) for an
// environment at infinity, less for a wall close behind). So the scene
// inside is rho O(k sqrt(u)) + a + K sqrt(u): the outside profile O,
// compressed (rho the ball's reflectance near grazing), an offset, and a
// square-root trend (Fresnel reflectance rising to 1 at grazing); outside
// it is b + c t. Blurred by a Gaussian of sigma s, a pixel at distance d
// sees, with u = w^2,
//   b Phi(d/s) + c s ramp(d/s) + sum_bins G_s(d + w^2) (rho F_O + a F_1 + K F_sqrt)
// where F_* are the integrals of 2 w {O(k w), 1, w} dw over bins in w.
struct SectorProfile {
  Eigen::Vector2d base = Eigen::Vector2d::Zero();    // on the outline, the sector's middle
  Eigen::Vector2d normal = Eigen::Vector2d::Zero();  // outward
  // Q(s) = integral_0^s t O(t) dt at s = 0, 1, 2, ... px (O sampled along
  // the normal from a few blurs out, extrapolated linearly to the outline,
  // held at the mean of its last samples beyond the frame).
  std::vector<double> q;
  double tail = 0.0;  // O beyond the last sample
  double QAt(double s) const {
    const int n = static_cast<int>(q.size());
    if (s <= 0.0 || n == 0) return 0.0;
    if (s < n - 1) {
      const int i = static_cast<int>(s);
      return q[i] + (s - i) * (q[i + 1] - q[i]);
    }
    const double s1 = n - 1;
    return q.back() + 0.5 * tail * (s * s - s1 * s1);
  }
};

// Bins in w = sqrt(u) for the inside's integrals.
struct InsideBins {
  int n = 0;
  double dw = 0.0;
  std::vector<double> w2;      // w^2 at each bin's middle
  std::vector<double> f_one;   // integral of 2 w dw
  std::vector<double> f_sqrt;  // integral of 2 w^2 dw
  InsideBins(double u_max, int bins) : n(bins) {
    dw = std::sqrt(u_max) / n;
    for (int b = 0; b < n; ++b) {
      const double w0 = b * dw, w1 = (b + 1) * dw, wm = (b + 0.5) * dw;
      w2.push_back(wm * wm);
      f_one.push_back(w1 * w1 - w0 * w0);
      f_sqrt.push_back(2.0 / 3.0 * (w1 * w1 * w1 - w0 * w0 * w0));
    }
  }
  // integral of 2 w O(k w) dw over each bin = (2 / k^2) (Q(k w1) - Q(k w0)).
  void Profile(const SectorProfile& p, double k, std::vector<double>* f) const {
    f->resize(n);
    double prev = 0.0;
    for (int b = 0; b < n; ++b) {
      const double next = p.QAt(k * (b + 1) * dw);
      (*f)[b] = 2.0 / (k * k) * (next - prev);
      prev = next;
    }
  }
};

constexpr int kNumLinear = 5;  // b, c (s ramp), rho, a, K

// One sector's residuals: its pixels' values less the model with the
// sector's linear coefficients projected out (variable projection with
// Kaufman's Jacobian). Parameter blocks: the geometry, log s, log k.
class SectorCost final : public ceres::CostFunction {
 public:
  SectorCost(const Geometry* geo, const InsideBins* bins, SectorProfile profile,
             std::vector<Pixel> pixels)
      : geo_(geo), bins_(bins), prof_(std::move(profile)), px_(std::move(pixels)) {
    mutable_parameter_block_sizes()->push_back(geo_->Size());
    mutable_parameter_block_sizes()->push_back(1);
    mutable_parameter_block_sizes()->push_back(1);
    set_num_residuals(static_cast<int>(px_.size()));
  }
  int size() const { return static_cast<int>(px_.size()); }
  const std::vector<Pixel>& pixels() const { return px_; }

  // Residuals and (if jac) the Jacobian, n x (geometry + 2); the linear
  // coefficients in *coef if given; `offset` moves the outline outwards.
  bool Compute(const double* p, double log_s, double log_k, double* res, Eigen::MatrixXd* jac,
               Eigen::Matrix<double, kNumLinear, 1>* coef, double offset = 0.0) const {
    const int n = size(), g = geo_->Size();
    const double s = std::exp(log_s), k = std::exp(log_k);
    std::vector<double> fo, fo2;
    bins_->Profile(prof_, k, &fo);
    if (jac) bins_->Profile(prof_, k * std::exp(kLogKStep), &fo2);
    Eigen::Matrix<double, Eigen::Dynamic, kNumLinear> b(n, kNumLinear), bd(n, kNumLinear),
        bs(n, kNumLinear), bk(n, kNumLinear);
    Eigen::MatrixXd dd(n, g);
    Eigen::VectorXd v(n);
    const GaussTable& gauss = Gauss();
    for (int i = 0; i < n; ++i) {
      const Pixel& q = px_[i];
      double grad[5];
      const double d =
          (jac ? geo_->DistanceAndGradient(p, q.x, q.y, grad) : geo_->Distance(p, q.x, q.y)) -
          offset;
      const double x = d / s;
      const double phi = gauss(x);
      const double cdf = 0.5 * std::erfc(-x / std::sqrt(2.0));
      double in[3] = {0, 0, 0}, in_d[3] = {0, 0, 0}, in_s[3] = {0, 0, 0}, in_k = 0.0;
      for (int bb = 0; bb < bins_->n; ++bb) {
        const double z = (d + bins_->w2[bb]) / s;
        if (z > kGaussMax) break;  // w^2 grows with the bin
        if (z < -kGaussMax) continue;
        const double gz = gauss(z) / s;  // G_s(d + w^2)
        const double f[3] = {fo[bb], bins_->f_one[bb], bins_->f_sqrt[bb]};
        for (int m = 0; m < 3; ++m) {
          in[m] += gz * f[m];
          if (jac) {
            in_d[m] += -z / s * gz * f[m];
            in_s[m] += gz * (z * z - 1.0) * f[m];
          }
        }
        if (jac) in_k += gz * (fo2[bb] - fo[bb]) / kLogKStep;
      }
      b(i, 0) = cdf;
      b(i, 1) = d * cdf + s * phi;
      b(i, 2) = in[0];
      b(i, 3) = in[1];
      b(i, 4) = in[2];
      v(i) = q.v;
      if (jac) {
        bd.row(i) << phi / s, cdf, in_d[0], in_d[1], in_d[2];
        bs.row(i) << -x * phi, s * phi, in_s[0], in_s[1], in_s[2];
        bk.row(i) << 0.0, 0.0, in_k, 0.0, 0.0;
        for (int m = 0; m < g; ++m) dd(i, m) = grad[m];
      }
    }
    Eigen::Matrix<double, kNumLinear, kNumLinear> ntn = b.transpose() * b;
    ntn.diagonal().array() += kRidge * ntn.trace() + 1e-300;
    const Eigen::LDLT<Eigen::Matrix<double, kNumLinear, kNumLinear>> ldlt(ntn);
    const Eigen::Matrix<double, kNumLinear, 1> c = ldlt.solve(b.transpose() * v);
    if (!c.allFinite()) return false;
    if (coef) *coef = c;
    const Eigen::VectorXd r = v - b * c;
    for (int i = 0; i < n; ++i) res[i] = r(i);
    if (jac) {
      jac->resize(n, g + 2);
      const Eigen::VectorXd slope = bd * c;
      for (int m = 0; m < g; ++m) jac->col(m) = slope.cwiseProduct(dd.col(m));
      jac->col(g) = bs * c;
      jac->col(g + 1) = bk * c;
      const Eigen::MatrixXd proj = b * ldlt.solve(b.transpose() * *jac);
      *jac = -(*jac - proj);
    }
    return true;
  }

  bool Evaluate(double const* const* params, double* residuals, double** jacobians) const override {
    Eigen::MatrixXd jac;
    const bool want = jacobians != nullptr && (jacobians[0] != nullptr || jacobians[1] != nullptr ||
                                               jacobians[2] != nullptr);
    if (!Compute(params[0], params[1][0], params[2][0], residuals, want ? &jac : nullptr,
                 nullptr)) {
      return false;
    }
    if (!want) return true;
    const int n = size(), g = geo_->Size();
    if (jacobians[0]) {
      for (int i = 0; i < n; ++i) {
        for (int m = 0; m < g; ++m) jacobians[0][i * g + m] = jac(i, m);
      }
    }
    if (jacobians[1]) {
      for (int i = 0; i < n; ++i) jacobians[1][i] = jac(i, g);
    }
    if (jacobians[2]) {
      for (int i = 0; i < n; ++i) jacobians[2][i] = jac(i, g + 1);
    }
    return true;
  }

 private:
  const Geometry* geo_;
  const InsideBins* bins_;
  SectorProfile prof_;
  std::vector<Pixel> px_;
};

// The outside profile of a sector: the photo along the outward normal from
// `start` px (clear of the rim's blur) out to kProfileReach px or the frame
// or a clipped pixel, extrapolated linearly inwards to the outline (from
// the first kFitSamples), as the prefix integrals of t O(t).
SectorProfile OutsideProfile(const LumaSampler& luma, const Eigen::Vector2d& base,
                             const Eigen::Vector2d& normal, double start, double scale,
                             const Image& photo, float clip) {
  SectorProfile out;
  out.base = base;
  out.normal = normal;
  std::vector<double> o;
  const int first = static_cast<int>(std::ceil(start));
  const int ch = std::min(photo.channels, 3);
  for (int t = first; t <= kProfileReach; ++t) {
    const Eigen::Vector2d q = base + t * normal;
    if (!luma.Inside(q.x(), q.y())) break;
    if (clip > 0.0f) {
      const int xi = static_cast<int>(std::lround(q.x())),
                yi = static_cast<int>(std::lround(q.y()));
      const float* px = photo.pixels.data() + photo.index(xi, yi);
      bool clipped = false;
      for (int c = 0; c < ch; ++c) clipped = clipped || px[c] >= clip;
      if (clipped) break;
    }
    o.push_back(luma.Sample(q.x(), q.y()) / scale);
  }
  if (o.size() < 2) return out;  // empty q: unusable
  const int m = std::min<int>(kFitSamples, static_cast<int>(o.size()));
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (int i = 0; i < m; ++i) {
    const double t = first + i;
    sx += t;
    sy += o[i];
    sxx += t * t;
    sxy += t * o[i];
  }
  const double den = m * sxx - sx * sx;
  const double slope = den > 0 ? (m * sxy - sx * sy) / den : 0.0;
  const double icpt = (sy - slope * sx) / m;
  std::vector<double> full;
  for (int t = 0; t < first; ++t) full.push_back(icpt + slope * t);
  for (double v : o) full.push_back(v);
  out.q.assign(full.size(), 0.0);
  for (size_t t = 1; t < full.size(); ++t) {
    out.q[t] = out.q[t - 1] + 0.5 * ((t - 1.0) * full[t - 1] + t * full[t]);
  }
  const size_t tail_n = std::max<size_t>(1, full.size() / 8);
  double tail = 0.0;
  for (size_t t = full.size() - tail_n; t < full.size(); ++t) tail += full[t];
  out.tail = tail / tail_n;
  return out;
}

// The band's pixels, by sector (eccentric anomaly of the initial ellipse).
std::vector<std::vector<Pixel>> CollectPixels(const LumaSampler& luma, const Image& photo,
                                              const Geometry& geo, const double* p,
                                              const Ellipse& e, double inner, double outer,
                                              float clip, int sectors, double scale) {
  std::vector<std::vector<Pixel>> out(sectors);
  const double reach = e.semi_major_px + outer + 1.0;
  const double hole = std::max(0.0, e.semi_minor_px - inner - 1.0);
  const int y0 = std::max(0, static_cast<int>(std::floor(e.center_px.y() - reach)));
  const int y1 = std::min(luma.height() - 1, static_cast<int>(std::ceil(e.center_px.y() + reach)));
  const double th = e.angle_deg * M_PI / 180.0, ct = std::cos(th), st = std::sin(th);
  const int ch = std::min(photo.channels, 3);
  for (int y = y0; y <= y1; ++y) {
    const double dy = y - e.center_px.y();
    const double span2 = reach * reach - dy * dy;
    if (span2 < 0) continue;
    const double span = std::sqrt(span2);
    const double hole2 = hole * hole - dy * dy;
    const double in_span = hole2 > 0 ? std::sqrt(hole2) : -1.0;
    const int x0 = std::max(0, static_cast<int>(std::floor(e.center_px.x() - span)));
    const int x1 = std::min(luma.width() - 1, static_cast<int>(std::ceil(e.center_px.x() + span)));
    for (int x = x0; x <= x1; ++x) {
      const double dx = x - e.center_px.x();
      if (in_span > 0 && std::abs(dx) < in_span) continue;
      const double d = geo.Distance(p, x, y);
      if (d < -inner || d > outer) continue;
      if (clip > 0.0f) {
        const float* px = photo.pixels.data() + photo.index(x, y);
        bool clipped = false;
        for (int c = 0; c < ch; ++c) clipped = clipped || px[c] >= clip;
        if (clipped) continue;
      }
      // Eccentric anomaly in the ellipse's frame.
      const double lx = (dx * ct + dy * st) / e.semi_major_px;
      const double ly = (-dx * st + dy * ct) / e.semi_minor_px;
      double t = std::atan2(ly, lx);
      if (t < 0) t += 2.0 * M_PI;
      const int k = std::min(sectors - 1, static_cast<int>(t / (2.0 * M_PI) * sectors));
      out[k].push_back({static_cast<float>(x), static_cast<float>(y),
                        static_cast<float>(luma.At(x, y) / scale)});
    }
  }
  return out;
}

bool UsableSector(const std::vector<Pixel>& px, const Geometry& geo, const double* p) {
  if (static_cast<int>(px.size()) < kMinSectorPixels) return false;
  int in = 0, out = 0;
  for (const Pixel& q : px) {
    const double d = geo.Distance(p, q.x, q.y);
    in += d < -1.0;
    out += d > 1.0;
  }
  return in >= kMinSidePixels && out >= kMinSidePixels;
}

struct Solved {
  bool ok = false;
  std::vector<double> sector_cost;  // per sector, 1/2 squared norm
};

Solved Solve(ceres::Problem* problem, const std::vector<ceres::ResidualBlockId>& ids,
             int max_iterations) {
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_QR;
  so.max_num_iterations = max_iterations;
  so.num_threads = 1;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  so.function_tolerance = 1e-10;
  so.parameter_tolerance = 1e-10;
  ceres::Solver::Summary summary;
  ceres::Solve(so, problem, &summary);
  Solved out;
  out.ok = summary.IsSolutionUsable();
  ceres::Problem::EvaluateOptions eo;
  eo.residual_blocks = ids;
  eo.apply_loss_function = false;
  std::vector<double> res;
  problem->Evaluate(eo, nullptr, &res, nullptr, nullptr);
  size_t at = 0;
  for (ceres::ResidualBlockId id : ids) {
    const int n = problem->GetCostFunctionForResidualBlock(id)->num_residuals();
    double c = 0.0;
    for (int i = 0; i < n; ++i) c += res[at + i] * res[at + i];
    out.sector_cost.push_back(0.5 * c);
    at += n;
  }
  return out;
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

}  // namespace

RimFitResult FitRimToPixels(const LumaSampler& luma, const Image& photo, const Ellipse& initial,
                            double noise_sigma, const RimFitOptions& opt) {
  RimFitResult out;
  Geometry geo;
  geo.r0 = initial.EquivalentRadius();
  geo.circle = opt.circle_only;
  if (!(geo.r0 > 2.0)) return out;
  double p[5] = {0, 0, 0, 0, 0};
  geo.FromEllipse(initial, p);
  double log_s = std::log(std::sqrt(opt.blur_px * opt.blur_px + 1.0 / 12.0));
  // k from an assumed D/r of 10 (f = 10 r): 2 f sqrt(2 / r) = 20 sqrt(2 r).
  double log_k = std::log(kInitialKPerSqrtR * std::sqrt(2.0 * geo.r0));
  const double s0 = std::exp(log_s);
  const double inner = opt.inner_px + kWindowBlurs * s0;
  const double outer = opt.outer_px + kWindowBlurs * s0;
  const InsideBins bins(inner + kGaussMax * kMaxBlur, kInsideBins);
  const int sectors =
      std::clamp(static_cast<int>(EllipsePerimeter(initial) / kSectorPx), kMinSectors, kMaxSectors);
  // Values in units of a robust level of the band (costs of order 1).
  double scale = 0.0;
  {
    std::vector<std::vector<Pixel>> probe =
        CollectPixels(luma, photo, geo, p, initial, inner, outer, opt.clip_value, sectors, 1.0);
    std::vector<double> levels;
    for (const auto& sp : probe) {
      for (size_t i = 0; i < sp.size(); i += 7) levels.push_back(std::abs(sp[i].v));
    }
    scale = std::max(Median(levels), 1e-12);
  }
  const double noise = noise_sigma / scale;

  ceres::Problem::Options po;
  po.cost_function_ownership = ceres::TAKE_OWNERSHIP;
  po.loss_function_ownership = ceres::TAKE_OWNERSHIP;
  std::vector<std::unique_ptr<ceres::Problem>> problems;
  std::vector<const SectorCost*> costs;
  std::vector<int> sector_of;
  std::vector<double> scales;
  // Rounds: the pixels and outside profiles around the current outline, a
  // fit with a Cauchy loss per sector scaled by the sectors' median cost at
  // the start (and at least the noise's).
  for (int round = 0; round < kRounds; ++round) {
    Ellipse current;
    if (!geo.ToEllipse(p, &current)) return out;
    const std::vector<std::vector<Pixel>> by_sector =
        CollectPixels(luma, photo, geo, p, current, inner, outer, opt.clip_value, sectors, scale);
    costs.clear();
    sector_of.clear();
    std::vector<double> start_cost;
    const double start = kWindowBlurs * std::exp(log_s) + 1.0;
    for (size_t k = 0; k < by_sector.size(); ++k) {
      if (!UsableSector(by_sector[k], geo, p)) continue;
      const double t = 2.0 * M_PI * (k + 0.5) / sectors;
      Eigen::Vector2d base, normal;
      EllipsePointAndNormal(current, t, &base, &normal);
      SectorProfile prof = OutsideProfile(luma, base, normal, start, scale, photo, opt.clip_value);
      if (prof.q.empty()) continue;
      auto* c = new SectorCost(&geo, &bins, std::move(prof), by_sector[k]);
      std::vector<double> r(c->size());
      if (!c->Compute(p, log_s, log_k, r.data(), nullptr, nullptr)) {
        delete c;
        continue;
      }
      double cost = 0.0;
      for (double v : r) cost += v * v;
      start_cost.push_back(cost);
      costs.push_back(c);
      sector_of.push_back(static_cast<int>(k));
    }
    if (static_cast<int>(costs.size()) < kMinSectors / 2) {
      for (const SectorCost* c : costs) delete c;
      return out;
    }
    const double floor = kNoiseCostFloor * noise * noise * kMinSectorPixels;
    const double med = std::max(Median(start_cost), floor + 1e-24);
    scales.assign(costs.size(), std::sqrt(kLossScale * med));
    problems.push_back(std::make_unique<ceres::Problem>(po));
    ceres::Problem& problem = *problems.back();
    std::vector<ceres::ResidualBlockId> ids;
    for (size_t i = 0; i < costs.size(); ++i) {
      ids.push_back(problem.AddResidualBlock(const_cast<SectorCost*>(costs[i]),
                                             new ceres::CauchyLoss(scales[i]), p, &log_s, &log_k));
    }
    problem.SetParameterLowerBound(&log_s, 0, std::log(kMinBlur));
    problem.SetParameterUpperBound(&log_s, 0, std::log(kMaxBlur));
    problem.SetParameterLowerBound(&log_k, 0, std::log(kMinK));
    problem.SetParameterUpperBound(&log_k, 0, std::log(kMaxK));
    const Solved solved = Solve(&problem, ids, opt.max_iterations);
    if (!solved.ok) return out;
  }
  if (!geo.ToEllipse(p, &out.ellipse)) return out;

  // Covariance and jackknife from the per-sector Jacobians at the solution,
  // with the Cauchy weights.
  const int g = geo.Size() + 2;
  Eigen::MatrixXd h = Eigen::MatrixXd::Zero(g, g);
  std::vector<Eigen::MatrixXd> hj(costs.size());
  std::vector<Eigen::VectorXd> gj(costs.size());
  std::vector<double> weight(costs.size());
  double wss = 0.0;
  int npix = 0;
  for (size_t i = 0; i < costs.size(); ++i) {
    std::vector<double> r(costs[i]->size());
    Eigen::MatrixXd jac;
    Eigen::Matrix<double, kNumLinear, 1> coef;
    if (!costs[i]->Compute(p, log_s, log_k, r.data(), &jac, &coef)) {
      hj[i] = Eigen::MatrixXd::Zero(g, g);
      gj[i] = Eigen::VectorXd::Zero(g);
      weight[i] = 0.0;
      continue;
    }
    double c = 0.0;
    for (double v : r) c += v * v;
    const double a2 = scales[i] * scales[i];
    weight[i] = 1.0 / (1.0 + c / a2);  // Cauchy: rho'(s) at s = squared norm
    const Eigen::Map<const Eigen::VectorXd> rv(r.data(), r.size());
    hj[i] = weight[i] * jac.transpose() * jac;
    gj[i] = weight[i] * jac.transpose() * rv;
    h += hj[i];
    wss += weight[i] * c;
    npix += costs[i]->size();
  }
  const int dof = std::max(1, npix - kNumLinear * static_cast<int>(costs.size()) - g);
  const double sigma2 = wss / dof;
  Eigen::MatrixXd cov = h.ldlt().solve(Eigen::MatrixXd::Identity(g, g)) * sigma2;
  for (int arcs : kJackknifeArcs) {
    std::vector<Eigen::VectorXd> reps;
    for (int a = 0; a < arcs; ++a) {
      Eigen::MatrixXd ha = h;
      Eigen::VectorXd ga = Eigen::VectorXd::Zero(g);
      int members = 0;
      for (size_t i = 0; i < costs.size(); ++i) {
        if (sector_of[i] * arcs / sectors != a) continue;
        ha -= hj[i];
        ga += gj[i];
        ++members;
      }
      if (members == 0) continue;
      const Eigen::VectorXd delta = ha.ldlt().solve(ga);
      if (delta.allFinite()) reps.push_back(delta);
    }
    if (reps.size() < 2) continue;
    Eigen::VectorXd mean = Eigen::VectorXd::Zero(g);
    for (const auto& d : reps) mean += d;
    mean /= reps.size();
    Eigen::MatrixXd jk = Eigen::MatrixXd::Zero(g, g);
    for (const auto& d : reps) jk += (d - mean) * (d - mean).transpose();
    jk *= (reps.size() - 1.0) / reps.size();
    if (jk.trace() > cov.trace()) cov = jk;
  }
  // Propagate to centre, axes, angle, equivalent radius (numeric).
  const Ellipse base = out.ellipse;
  const int gg = geo.Size();
  Eigen::MatrixXd jq(5, gg);
  for (int k = 0; k < gg; ++k) {
    const double hstep = k < 2 ? 1e-3 : 1e-6;
    Ellipse up, dn;
    double pu[5], pd[5];
    std::copy(p, p + 5, pu);
    std::copy(p, p + 5, pd);
    pu[k] += hstep;
    pd[k] -= hstep;
    geo.ToEllipse(pu, &up);
    geo.ToEllipse(pd, &dn);
    double dang = up.angle_deg - dn.angle_deg;
    if (dang > 90) dang -= 180;
    if (dang < -90) dang += 180;
    jq(0, k) = (up.center_px.x() - dn.center_px.x()) / (2 * hstep);
    jq(1, k) = (up.center_px.y() - dn.center_px.y()) / (2 * hstep);
    jq(2, k) = (up.semi_major_px - dn.semi_major_px) / (2 * hstep);
    jq(3, k) = (up.semi_minor_px - dn.semi_minor_px) / (2 * hstep);
    jq(4, k) = dang / (2 * hstep);
  }
  const Eigen::MatrixXd ce = jq * cov.topLeftCorner(gg, gg) * jq.transpose();
  out.center_sigma_px = std::sqrt(std::max(0.0, 0.5 * (ce(0, 0) + ce(1, 1))));
  out.major_sigma_px = std::sqrt(std::max(0.0, ce(2, 2)));
  out.minor_sigma_px = std::sqrt(std::max(0.0, ce(3, 3)));
  out.angle_sigma_deg = std::sqrt(std::max(0.0, ce(4, 4)));
  {
    const double a = base.semi_major_px, b = base.semi_minor_px, r = std::sqrt(a * b);
    const Eigen::RowVector2d jr(b / (2 * r), a / (2 * r));
    out.radius_sigma_px =
        std::sqrt(std::max(0.0, (jr * ce.block<2, 2>(2, 2) * jr.transpose())(0, 0)));
  }
  const double s = std::exp(log_s);
  out.blur_px = std::sqrt(std::max(0.0, s * s - 1.0 / 12.0));
  out.compression = std::exp(log_k);
  out.pixels = npix;
  out.sectors = static_cast<int>(costs.size());
  out.rms = std::sqrt(wss / std::max(1, npix)) * scale;

  // Per-sector positions: each sector's own outline offset with the global
  // blur and compression (a few Gauss-Newton steps on the offset alone).
  for (size_t i = 0; i < costs.size(); ++i) {
    const SectorCost& c = *costs[i];
    double off = 0.0;
    Eigen::Matrix<double, kNumLinear, 1> coef;
    bool ok = true;
    for (int it = 0; it < 6 && ok; ++it) {
      std::vector<double> r0(c.size()), r1(c.size());
      const double hh = 1e-3;
      ok = c.Compute(p, log_s, log_k, r0.data(), nullptr, &coef, off) &&
           c.Compute(p, log_s, log_k, r1.data(), nullptr, nullptr, off + hh);
      if (!ok) break;
      double jj = 0.0, jr = 0.0;
      for (int k = 0; k < c.size(); ++k) {
        const double j = (r1[k] - r0[k]) / hh;
        jj += j * j;
        jr += j * r0[k];
      }
      if (!(jj > 0)) break;
      off = std::clamp(off - jr / jj, -inner, outer);
    }
    const double t = 2.0 * M_PI * (sector_of[i] + 0.5) / sectors;
    Eigen::Vector2d pt, nrm;
    EllipsePointAndNormal(out.ellipse, t, &pt, &nrm);
    const Eigen::Vector2d q = pt + off * nrm;
    if (std::getenv("MB_RIM_DEBUG")) {
      std::fprintf(stderr, "sector %d t %.3f off %.3f weight %.3f b %.4f rho %.4f n %d\n",
                   sector_of[i], t, off, weight[i], coef(0), coef(2), c.size());
    }
    // The step at the outline: outside level against the inside's at it.
    const double step = std::abs(coef(0) - coef(3));
    const bool clear = ok && step >= kClearStepNoise * noise && weight[i] >= kMinSectorWeight &&
                       std::abs(off) < 0.5 * std::min(inner, outer);
    (clear ? out.sector_points_px : out.weak_points_px).push_back(q);
  }
  out.ok = true;
  return out;
}

}  // namespace mb::detect_internal
