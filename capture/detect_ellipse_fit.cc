#include "capture/detect_ellipse_fit.h"

#include <algorithm>
#include <cmath>
#include <complex>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include "core/check.h"

namespace mb::detect_internal {
namespace {

constexpr double kMadToSigma = 1.4826;  // 1 / Phi^-1(3/4): MAD -> sigma for Gaussian noise
// A rest whose normal matrix has a reciprocal condition number below this
// does not determine the model (numerically singular).
constexpr double kMinRestRcond = 1e-12;

// Conic parameters in normalised coordinates q = (p - origin) / unit:
// x = (cx, cy, a11, a12, a22) with F(q) = (q - c)^T A (q - c) - 1, or, for a
// circle, x = (cx, cy, R).
using Vec5 = Eigen::Matrix<double, 5, 1>;

struct Frame {
  Eigen::Vector2d origin;
  double unit;
};

Ellipse EllipseFromConic(const Vec5& x, const Frame& f, bool* ok) {
  Eigen::Matrix2d a;
  a << x(2), x(3), x(3), x(4);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(a);
  const Eigen::Vector2d lambda = eig.eigenvalues();  // ascending
  Ellipse e;
  *ok = lambda(0) > 0.0 && std::isfinite(lambda(1));
  if (!*ok) return e;
  e.center_px = f.origin + f.unit * x.head<2>();
  e.semi_major_px = f.unit / std::sqrt(lambda(0));
  e.semi_minor_px = f.unit / std::sqrt(lambda(1));
  const Eigen::Vector2d major = eig.eigenvectors().col(0);
  double angle = std::atan2(major.y(), major.x()) * 180.0 / M_PI;
  if (angle < 0.0) angle += 180.0;
  if (angle >= 180.0) angle -= 180.0;
  e.angle_deg = angle;
  return e;
}

Vec5 ConicFromEllipse(const Ellipse& e, const Frame& f) {
  const double t = e.angle_deg * M_PI / 180.0;
  Eigen::Matrix2d r;
  r << std::cos(t), -std::sin(t), std::sin(t), std::cos(t);
  const double a = e.semi_major_px / f.unit;
  const double b = e.semi_minor_px / f.unit;
  const Eigen::Matrix2d m =
      r * Eigen::Vector2d(1.0 / (a * a), 1.0 / (b * b)).asDiagonal() * r.transpose();
  Vec5 x;
  x.head<2>() = (e.center_px - f.origin) / f.unit;
  x(2) = m(0, 0);
  x(3) = m(0, 1);
  x(4) = m(1, 1);
  return x;
}

// Sampson distance and its gradient with respect to x (normalised units).
double ConicResidual(const Vec5& x, const Eigen::Vector2d& p, Vec5* jac) {
  const Eigen::Vector2d q = p - x.head<2>();
  const double a11 = x(2), a12 = x(3), a22 = x(4);
  const Eigen::Vector2d g(a11 * q.x() + a12 * q.y(), a12 * q.x() + a22 * q.y());
  const double f = q.dot(g) - 1.0;
  const double n = std::max(g.norm(), 1e-300);
  const double d = f / (2.0 * n);
  if (jac != nullptr) {
    const Eigen::Vector2d ag(a11 * g.x() + a12 * g.y(), a12 * g.x() + a22 * g.y());
    Vec5 df, dn;
    df << -2.0 * g.x(), -2.0 * g.y(), q.x() * q.x(), 2.0 * q.x() * q.y(), q.y() * q.y();
    dn << -ag.x() / n, -ag.y() / n, g.x() * q.x() / n, (g.x() * q.y() + g.y() * q.x()) / n,
        g.y() * q.y() / n;
    *jac = df / (2.0 * n) - f * dn / (2.0 * n * n);
  }
  return d;
}

double CircleResidual(const Eigen::Vector3d& x, const Eigen::Vector2d& p, Eigen::Vector3d* jac) {
  const Eigen::Vector2d q = p - x.head<2>();
  const double rho = std::max(q.norm(), 1e-300);
  if (jac != nullptr) *jac << -q.x() / rho, -q.y() / rho, -1.0;
  return rho - x(2);
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + mid, v.end());
  return v[mid];
}

// The shared IRLS/LM loop over a parameter vector of size N. `residual(x, p,
// jac)` returns the residual of point p (normalised units) and its gradient;
// `valid(x)` says whether x is an admissible shape.
template <int N, typename ResidualFn, typename ValidFn>
bool RunIrls(const std::vector<Eigen::Vector2d>& q, const EllipseFitOptions& opt, double unit,
             ResidualFn residual, ValidFn valid, Eigen::Matrix<double, N, 1>* x,
             std::vector<double>* res, std::vector<double>* w, double* scale, int* iterations,
             Eigen::Matrix<double, N, N>* normal_matrix) {
  using VecN = Eigen::Matrix<double, N, 1>;
  using MatN = Eigen::Matrix<double, N, N>;
  const size_t n = q.size();
  res->assign(n, 0.0);
  w->assign(n, 1.0);
  const double min_scale = opt.min_scale_px / unit;
  double lambda = 1e-6;
  std::vector<double> abs_res(n);
  const bool any_one_sided =
      std::find(opt.one_sided.begin(), opt.one_sided.end(), true) != opt.one_sided.end();
  auto bound = [&](size_t i) { return any_one_sided && opt.one_sided[i]; };
  size_t num_two_sided = n;
  if (any_one_sided) {
    num_two_sided =
        static_cast<size_t>(std::count(opt.one_sided.begin(), opt.one_sided.end(), false));
  }
  std::vector<double> two_sided_abs;
  // The residual a point contributes: a bound only beyond the margin.
  double margin = 0.0;
  auto effective = [&](size_t i, double r) {
    if (!bound(i)) return r;
    return r > margin ? r - margin : 0.0;
  };
  for (int it = 0; it < opt.max_iterations; ++it) {
    *iterations = it + 1;
    two_sided_abs.clear();
    for (size_t i = 0; i < n; ++i) {
      (*res)[i] = residual(*x, q[i], nullptr);
      abs_res[i] = std::abs((*res)[i]);
      if (!bound(i)) two_sided_abs.push_back(abs_res[i]);
    }
    // The scale from the measurements when there are enough of them.
    *scale =
        kMadToSigma * Median(num_two_sided >= static_cast<size_t>(2 * N) ? two_sided_abs : abs_res);
    const double s = std::max(*scale, min_scale);
    margin = opt.one_sided_margin * s;
    const bool huber = it < opt.huber_iterations;
    int num_weighted = 0;
    for (size_t i = 0; i < n; ++i) {
      if (bound(i) && !((*res)[i] > margin)) {
        (*w)[i] = 0.0;
        continue;
      }
      const double u = std::abs(effective(i, (*res)[i])) / s;
      double wi;
      if (huber) {
        wi = u <= opt.huber_k ? 1.0 : opt.huber_k / u;
      } else {
        const double v = u / opt.tukey_c;
        wi = v < 1.0 ? (1.0 - v * v) * (1.0 - v * v) : 0.0;
      }
      (*w)[i] = wi;
      if (wi > 0.0) ++num_weighted;
    }
    if (num_weighted < N + 2) return false;
    MatN h = MatN::Zero();
    VecN g = VecN::Zero();
    double cost = 0.0;
    VecN jac;
    for (size_t i = 0; i < n; ++i) {
      if ((*w)[i] == 0.0) continue;
      const double r = effective(i, residual(*x, q[i], &jac));
      h.noalias() += (*w)[i] * jac * jac.transpose();
      g.noalias() += (*w)[i] * r * jac;
      cost += (*w)[i] * r * r;
    }
    *normal_matrix = h;
    // Levenberg-Marquardt on the weighted problem with the weights held fixed.
    bool stepped = false;
    VecN step = VecN::Zero();
    for (int tries = 0; tries < 12 && !stepped; ++tries) {
      MatN damped = h;
      damped.diagonal() *= 1.0 + lambda;
      step = damped.ldlt().solve(-g);
      if (!step.allFinite()) {
        lambda *= 10.0;
        continue;
      }
      const VecN trial = *x + step;
      if (!valid(trial)) {
        lambda *= 10.0;
        continue;
      }
      double trial_cost = 0.0;
      for (size_t i = 0; i < n; ++i) {
        if ((*w)[i] == 0.0) continue;
        const double r = effective(i, residual(trial, q[i], nullptr));
        trial_cost += (*w)[i] * r * r;
      }
      if (trial_cost <= cost * (1.0 + 1e-12)) {
        *x = trial;
        lambda = std::max(lambda / 10.0, 1e-9);
        stepped = true;
      } else {
        lambda *= 10.0;
      }
    }
    // Converged: no improving step, or a negligible one after the Huber
    // phase (the normalised unit is the ball radius: 1e-9 of it is far below
    // any pixel).
    if (!huber && (!stepped || step.norm() < 1e-9)) break;
  }
  for (size_t i = 0; i < n; ++i) (*res)[i] = residual(*x, q[i], nullptr);
  return true;
}

// How much larger the residuals' power at the lowest frequencies the fit
// leaves (modes kFirstFreeMode .. kLastFreeMode of the angle around the
// ellipse) is than white noise of the same variance would give: the factor
// by which correlated edge errors inflate the parameters' variance. The
// ellipse absorbs modes 0 to 2 (radius, centre, shape) of the errors, which
// are what make its errors; the next modes stand in for them (a spectrum
// flat at low frequencies). At least 1.
double LowFrequencyInflation(const std::vector<Eigen::Vector2d>& q, const std::vector<double>& r,
                             const std::vector<double>& w, const Ellipse& e_norm) {
  constexpr int kFirstFreeMode = 3, kLastFreeMode = 6;
  const double th = e_norm.angle_deg * M_PI / 180.0;
  const Eigen::Vector2d u(std::cos(th), std::sin(th)), v(-std::sin(th), std::cos(th));
  // Per mode: sums of r cos, r sin, cos^2, sin^2 of m t, t the eccentric
  // anomaly; cos and sin of m t by complex powers of e^(i t).
  constexpr int kModes = kLastFreeMode - kFirstFreeMode + 1;
  double rc[kModes] = {}, rs[kModes] = {}, cc[kModes] = {}, sn[kModes] = {};
  double ss = 0.0;
  size_t n = 0;
  for (size_t i = 0; i < q.size(); ++i) {
    if (w[i] == 0.0) continue;
    const Eigen::Vector2d d = q[i] - e_norm.center_px;
    const std::complex<double> z(d.dot(u) / e_norm.semi_major_px, d.dot(v) / e_norm.semi_minor_px);
    const double len2 = std::norm(z);
    if (!(len2 > 0.0)) continue;
    const std::complex<double> unit_z = z / std::sqrt(len2);
    std::complex<double> zm = unit_z;
    for (int k = 1; k < kFirstFreeMode; ++k) zm *= unit_z;
    for (int k = 0; k < kModes; ++k, zm *= unit_z) {
      rc[k] += r[i] * zm.real();
      rs[k] += r[i] * zm.imag();
      cc[k] += zm.real() * zm.real();
      sn[k] += zm.imag() * zm.imag();
    }
    ss += r[i] * r[i];
    ++n;
  }
  if (n < 4 * kLastFreeMode || !(ss > 0.0)) return 1.0;
  // The least-squares amplitude of a mode's cosine, sum r c / sum c^2, has
  // variance s2 / sum c^2 for white noise of variance s2 (about 2 s2 / n).
  const double s2 = ss / static_cast<double>(n);
  double ratio = 0.0;
  int terms = 0;
  for (int k = 0; k < kModes; ++k) {
    if (cc[k] > 0.0) {
      ratio += rc[k] * rc[k] / (cc[k] * s2);
      ++terms;
    }
    if (sn[k] > 0.0) {
      ratio += rs[k] * rs[k] / (sn[k] * s2);
      ++terms;
    }
  }
  return terms > 0 ? std::max(1.0, ratio / terms) : 1.0;
}

}  // namespace

double EllipsePerimeter(const Ellipse& e) {
  const double a = e.semi_major_px, b = e.semi_minor_px;
  if (a + b <= 0.0) return 0.0;
  const double h = ((a - b) / (a + b)) * ((a - b) / (a + b));
  return M_PI * (a + b) * (1.0 + 3.0 * h / (10.0 + std::sqrt(4.0 - 3.0 * h)));
}

void EllipsePointAndNormal(const Ellipse& e, double t, Eigen::Vector2d* point_px,
                           Eigen::Vector2d* normal) {
  const double th = e.angle_deg * M_PI / 180.0;
  const Eigen::Vector2d u(std::cos(th), std::sin(th));
  const Eigen::Vector2d v(-std::sin(th), std::cos(th));
  const double ct = std::cos(t), st = std::sin(t);
  *point_px = e.center_px + e.semi_major_px * ct * u + e.semi_minor_px * st * v;
  *normal = ((ct / e.semi_major_px) * u + (st / e.semi_minor_px) * v).normalized();
}

std::vector<double> EllipseEvenArcParameters(const Ellipse& e, int n) {
  MB_CHECK_GT(n, 0);
  const int grid = std::max(4 * n, 1024);
  std::vector<double> cumulative(grid + 1, 0.0);
  const double a = e.semi_major_px, b = e.semi_minor_px;
  for (int k = 0; k < grid; ++k) {
    const double t = 2.0 * M_PI * (k + 0.5) / grid;
    cumulative[k + 1] = cumulative[k] + std::hypot(a * std::sin(t), b * std::cos(t));
  }
  std::vector<double> ts(n);
  const double total = cumulative[grid];
  int k = 0;
  for (int i = 0; i < n; ++i) {
    const double target = total * i / n;
    while (k < grid && cumulative[k + 1] < target) ++k;
    const double span = cumulative[k + 1] - cumulative[k];
    const double frac = span > 0.0 ? (target - cumulative[k]) / span : 0.0;
    ts[i] = 2.0 * M_PI * (k + frac) / grid;
  }
  return ts;
}

namespace {

// One Gauss-Newton step of unweighted least squares per arc, from x (the
// fit to all points) to the fit without that arc's points: the normal
// equations' share of each arc, subtracted from the whole. `determined[a]`
// is false where the rest does not determine the model (its step is 0).
// Also returns the residuals and gradients at x.
template <int N, typename ResidualFn>
void HeldOutSteps(const std::vector<Eigen::Vector2d>& q, const std::vector<int>& arc_of,
                  int num_arcs, const Eigen::Matrix<double, N, 1>& x, ResidualFn residual,
                  std::vector<double>* r, std::vector<Eigen::Matrix<double, N, 1>>* jac,
                  std::vector<Eigen::Matrix<double, N, 1>>* steps, std::vector<bool>* determined) {
  using VecN = Eigen::Matrix<double, N, 1>;
  using MatN = Eigen::Matrix<double, N, N>;
  const size_t n = q.size();
  r->assign(n, 0.0);
  jac->assign(n, VecN::Zero());
  std::vector<MatN> arc_jtj(num_arcs, MatN::Zero());
  std::vector<VecN> arc_jtr(num_arcs, VecN::Zero());
  MatN jtj = MatN::Zero();
  VecN jtr = VecN::Zero();
  for (size_t i = 0; i < n; ++i) {
    (*r)[i] = residual(x, q[i], &(*jac)[i]);
    arc_jtj[arc_of[i]] += (*jac)[i] * (*jac)[i].transpose();
    arc_jtr[arc_of[i]] += (*jac)[i] * (*r)[i];
  }
  for (int a = 0; a < num_arcs; ++a) {
    jtj += arc_jtj[a];
    jtr += arc_jtr[a];
  }
  steps->assign(num_arcs, VecN::Zero());
  determined->assign(num_arcs, false);
  for (int a = 0; a < num_arcs; ++a) {
    const MatN h = jtj - arc_jtj[a];
    const Eigen::LDLT<MatN> ldlt(h);
    VecN step = VecN::Zero();
    if (ldlt.info() == Eigen::Success) step = -ldlt.solve(jtr - arc_jtr[a]);
    if (!step.allFinite()) step.setZero();
    (*steps)[a] = step;
    (*determined)[a] = ldlt.info() == Eigen::Success && ldlt.isPositive() && step.allFinite() &&
                       ldlt.rcond() > kMinRestRcond;
  }
}

// The held-out-arc sums for one model of N parameters.
template <int N, typename ResidualFn>
double HeldOutSse(const std::vector<Eigen::Vector2d>& q, const std::vector<int>& arc_of,
                  int num_arcs, const Eigen::Matrix<double, N, 1>& x, ResidualFn residual) {
  using VecN = Eigen::Matrix<double, N, 1>;
  std::vector<double> r;
  std::vector<VecN> jac, steps;
  std::vector<bool> determined;
  HeldOutSteps<N>(q, arc_of, num_arcs, x, residual, &r, &jac, &steps, &determined);
  double sse = 0.0;
  for (int a = 0; a < num_arcs; ++a) {
    // A rest that does not determine the model predicts nothing (a zero
    // step): the arc counts with its residuals to the fit to all.
    for (size_t i = 0; i < q.size(); ++i) {
      if (arc_of[i] != a) continue;
      const double d = r[i] + jac[i].dot(steps[a]);
      sse += d * d;
    }
  }
  return sse;
}

// The arc (of num_arcs equal angles about the origin of q) of each point.
std::vector<int> ArcsOf(const std::vector<Eigen::Vector2d>& q, int num_arcs) {
  std::vector<int> arc_of(q.size());
  for (size_t i = 0; i < q.size(); ++i) {
    const double t = std::atan2(q[i].y(), q[i].x()) + M_PI;  // [0, 2 pi]
    arc_of[i] = std::min(num_arcs - 1, static_cast<int>(t / (2.0 * M_PI) * num_arcs));
  }
  return arc_of;
}

}  // namespace

HeldOutArcErrors PredictHeldOutArcs(const std::vector<Eigen::Vector2d>& points_px,
                                    const Ellipse& ellipse, const Ellipse& circle, int num_arcs) {
  MB_CHECK_GT(num_arcs, 1);
  HeldOutArcErrors out;
  if (points_px.empty() || !(ellipse.semi_minor_px > 0.0) || !(circle.semi_minor_px > 0.0)) {
    return out;
  }
  const Frame f{ellipse.center_px, ellipse.EquivalentRadius()};
  std::vector<Eigen::Vector2d> q(points_px.size());
  for (size_t i = 0; i < q.size(); ++i) q[i] = (points_px[i] - f.origin) / f.unit;
  const std::vector<int> arc_of = ArcsOf(q, num_arcs);
  const Vec5 xe = ConicFromEllipse(ellipse, f);
  const Eigen::Vector3d xc((circle.center_px - f.origin).x() / f.unit,
                           (circle.center_px - f.origin).y() / f.unit,
                           circle.EquivalentRadius() / f.unit);
  const double unit2 = f.unit * f.unit;
  out.ellipse_sse_px2 = unit2 * HeldOutSse<5>(q, arc_of, num_arcs, xe, ConicResidual);
  out.circle_sse_px2 = unit2 * HeldOutSse<3>(q, arc_of, num_arcs, xc, CircleResidual);
  return out;
}

ArcJackknife ArcJackknifeCovariance(const std::vector<Eigen::Vector2d>& points_px,
                                    const Ellipse& fit, bool circle, int num_arcs) {
  MB_CHECK_GT(num_arcs, 1);
  ArcJackknife out;
  if (points_px.empty() || !(fit.semi_minor_px > 0.0)) return out;
  const Frame f{fit.center_px, fit.EquivalentRadius()};
  std::vector<Eigen::Vector2d> q(points_px.size());
  for (size_t i = 0; i < q.size(); ++i) q[i] = (points_px[i] - f.origin) / f.unit;
  const std::vector<int> arc_of = ArcsOf(q, num_arcs);
  std::vector<int> count(num_arcs, 0);
  for (int a : arc_of) ++count[a];
  // (cx, cy, equivalent radius) in px of each replicate: the fit without
  // one arc, for every arc with points.
  std::vector<Eigen::Vector3d> reps;
  bool all_determined = true;
  auto collect = [&](auto x, auto residual, auto params) {
    using Vec = decltype(x);
    constexpr int kN = Vec::RowsAtCompileTime;
    std::vector<double> r;
    std::vector<Vec> jac, steps;
    std::vector<bool> determined;
    HeldOutSteps<kN>(q, arc_of, num_arcs, x, residual, &r, &jac, &steps, &determined);
    for (int a = 0; a < num_arcs; ++a) {
      if (count[a] == 0) continue;
      all_determined = all_determined && determined[a];
      reps.push_back(params(Vec(x + steps[a])));
    }
  };
  if (circle) {
    const Eigen::Vector3d x(0.0, 0.0, 1.0);  // the fit, in its own frame
    collect(x, CircleResidual, [&](const Eigen::Vector3d& v) {
      return Eigen::Vector3d(f.origin.x() + f.unit * v(0), f.origin.y() + f.unit * v(1),
                             f.unit * v(2));
    });
  } else {
    collect(ConicFromEllipse(fit, f), ConicResidual, [&](const Vec5& v) {
      // r_eq = det(A)^(-1/4) in the frame's units.
      const double det = v(2) * v(4) - v(3) * v(3);
      const double r_eq = det > 0.0 ? std::pow(det, -0.25) : 0.0;
      return Eigen::Vector3d(f.origin.x() + f.unit * v(0), f.origin.y() + f.unit * v(1),
                             f.unit * r_eq);
    });
  }
  out.arcs = static_cast<int>(reps.size());
  if (!all_determined || out.arcs < 2) return out;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3d& p : reps) mean += p;
  mean /= out.arcs;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const Eigen::Vector3d& p : reps) cov += (p - mean) * (p - mean).transpose();
  out.covariance = cov * (static_cast<double>(out.arcs - 1) / out.arcs);
  out.ok = out.covariance.allFinite();
  return out;
}

double EllipseSampsonDistance(const Ellipse& ellipse, const Eigen::Vector2d& point_px) {
  const Frame f{ellipse.center_px, std::max(ellipse.EquivalentRadius(), 1e-12)};
  const Vec5 x = ConicFromEllipse(ellipse, f);
  return f.unit * ConicResidual(x, (point_px - f.origin) / f.unit, nullptr);
}

EllipseFitResult FitEllipseRobust(const std::vector<Eigen::Vector2d>& points_px,
                                  const Ellipse& initial, const EllipseFitOptions& options) {
  EllipseFitResult out;
  const int num_params = options.circle_only ? 3 : 5;
  MB_CHECK(options.one_sided.empty() || options.one_sided.size() == points_px.size());
  if (static_cast<int>(points_px.size()) < num_params + 2) return out;
  MB_CHECK_GT(initial.semi_minor_px, 0.0);
  const Frame f{initial.center_px, initial.EquivalentRadius()};
  std::vector<Eigen::Vector2d> q(points_px.size());
  for (size_t i = 0; i < q.size(); ++i) q[i] = (points_px[i] - f.origin) / f.unit;

  double scale = 0.0;
  if (options.circle_only) {
    Eigen::Vector3d x((initial.center_px - f.origin).x() / f.unit,
                      (initial.center_px - f.origin).y() / f.unit, 1.0);
    Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
    const bool ok = RunIrls<3>(
        q, options, f.unit, CircleResidual, [](const Eigen::Vector3d& v) { return v(2) > 0.0; }, &x,
        &out.residuals_px, &out.weights, &scale, &out.iterations, &h);
    if (!ok) return out;
    out.ellipse.center_px = f.origin + f.unit * x.head<2>();
    out.ellipse.semi_major_px = out.ellipse.semi_minor_px = f.unit * x(2);
    out.ellipse.angle_deg = 0.0;
    out.ok = true;
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    if (std::abs(h.determinant()) > 0.0) cov = h.inverse();
    out.covariance = cov * f.unit * f.unit;
  } else {
    Vec5 x = ConicFromEllipse(initial, f);
    Eigen::Matrix<double, 5, 5> h = Eigen::Matrix<double, 5, 5>::Zero();
    const auto valid = [](const Vec5& v) {
      return v(2) > 0.0 && v(4) > 0.0 && v(2) * v(4) - v(3) * v(3) > 0.0;
    };
    const bool ok = RunIrls<5>(q, options, f.unit, ConicResidual, valid, &x, &out.residuals_px,
                               &out.weights, &scale, &out.iterations, &h);
    if (!ok) return out;
    out.ellipse = EllipseFromConic(x, f, &out.ok);
    if (!out.ok) return out;
    Eigen::Matrix<double, 5, 5> cov = Eigen::Matrix<double, 5, 5>::Zero();
    if (std::abs(h.determinant()) > 0.0) cov = h.inverse();
    // r_eq = det(A)^(-1/4): its gradient with respect to (a11, a12, a22).
    const double det = x(2) * x(4) - x(3) * x(3);
    const double k = -0.25 * std::pow(det, -1.25);
    Eigen::Matrix<double, 3, 5> jac = Eigen::Matrix<double, 3, 5>::Zero();
    jac(0, 0) = 1.0;
    jac(1, 1) = 1.0;
    jac(2, 2) = k * x(4);
    jac(2, 3) = k * -2.0 * x(3);
    jac(2, 4) = k * x(2);
    out.covariance = jac * cov * jac.transpose() * f.unit * f.unit;
  }
  // Residuals back to pixels; the weighted normal matrix gives the
  // covariance once multiplied by the inliers' residual variance.
  double sum_w = 0.0, sum_wr2 = 0.0;
  for (size_t i = 0; i < q.size(); ++i) {
    out.residuals_px[i] *= f.unit;
    sum_w += out.weights[i];
    sum_wr2 += out.weights[i] * out.residuals_px[i] * out.residuals_px[i];
  }
  const double dof = std::max(sum_w - num_params, 1.0);
  Ellipse e_norm = out.ellipse;
  e_norm.center_px = (out.ellipse.center_px - f.origin) / f.unit;
  e_norm.semi_major_px /= f.unit;
  e_norm.semi_minor_px /= f.unit;
  out.correlation_inflation = LowFrequencyInflation(q, out.residuals_px, out.weights, e_norm);
  out.covariance *= out.correlation_inflation * sum_wr2 / dof / (f.unit * f.unit);
  out.scale_px = scale * f.unit;
  out.threshold_px = options.tukey_c * std::max(out.scale_px, options.min_scale_px);
  return out;
}

}  // namespace mb::detect_internal
