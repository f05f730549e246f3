#include "calibrate/camera_fit.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>

#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "core/check.h"
#include "core/error.h"

namespace mb {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;
// Newton undistortion stops when the distortion of the estimate reproduces
// the distorted point to this (normalised units: 1e-10 px at f = 1e4 px).
constexpr double kUndistortTol = 1e-14;
constexpr int kUndistortMaxIter = 30;
// Relative ridge added to the Jacobi-scaled normal matrix before inverting:
// far below any real parameter's information, so it only bounds the variance
// of directions the data do not determine (at ~1e6 times the residual scale).
constexpr double kRidge = 1e-12;
// Disc sampled for direction errors: rings x azimuths.
constexpr int kRings = 6;
constexpr int kAzimuths = 12;

double Scalar(double v) { return v; }
template <typename T, int N>
double Scalar(const ceres::Jet<T, N>& v) {
  return v.a;
}

// Jacobian of DistortNormalized with respect to (x, y).
Eigen::Matrix2d DistortionJacobian(const double* d, double x, double y) {
  const double k1 = d[0], k2 = d[1], p1 = d[2], p2 = d[3], k3 = d[4];
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  const double dradial_dr2 = k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3);
  Eigen::Matrix2d j;
  j(0, 0) = radial + 2.0 * x * x * dradial_dr2 + 2.0 * p1 * y + 6.0 * p2 * x;
  j(0, 1) = 2.0 * x * y * dradial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y;
  j(1, 0) = j(0, 1);
  j(1, 1) = radial + 2.0 * y * y * dradial_dr2 + 6.0 * p1 * y + 2.0 * p2 * x;
  return j;
}

// Slope of the radial distortion r (1 + k1 r^2 + k2 r^4 + k3 r^6) in r.
double RadialSlope(const double* d, double r2) {
  return 1.0 + r2 * (3.0 * d[0] + r2 * (5.0 * d[1] + r2 * 7.0 * d[4]));
}

// Undistorted normalised (x, y) of distorted (xd, yd), by Newton's method.
// False when it does not converge or the point lies past the fold-over
// radius (where the radial distortion stops increasing, checked at the
// point and at three smaller radii).
bool UndistortNormalized(const double* d, double xd, double yd, double* x, double* y) {
  double px = xd, py = yd;
  for (int iter = 0; iter < kUndistortMaxIter; ++iter) {
    double ex, ey;
    DistortNormalized(d, px, py, &ex, &ey);
    ex -= xd;
    ey -= yd;
    if (std::hypot(ex, ey) <= kUndistortTol * std::max(1.0, std::hypot(xd, yd))) {
      const double r2 = px * px + py * py;
      for (double s : {1.0, 0.5625, 0.25, 0.0625}) {
        if (!(RadialSlope(d, s * r2) > 0.0)) return false;
      }
      *x = px;
      *y = py;
      return true;
    }
    const Eigen::Matrix2d j = DistortionJacobian(d, px, py);
    const double det = j.determinant();
    if (!(std::abs(det) > 1e-12)) return false;
    Eigen::Vector2d step = j.inverse() * Eigen::Vector2d(ex, ey);
    const double max_step = 0.25 * std::max(1.0, std::hypot(px, py));
    if (step.norm() > max_step) step *= max_step / step.norm();
    px -= step.x();
    py -= step.y();
  }
  return false;
}

// Angle between u (any length) and the unit axis a.
template <typename T>
T AngleToAxis(const T* u, const T* axis) {
  T cross[3];
  ceres::CrossProduct(u, axis, cross);
  const T sin_part =
      ceres::sqrt(cross[0] * cross[0] + cross[1] * cross[1] + cross[2] * cross[2] + T(1e-300));
  return ceres::atan2(sin_part, ceres::DotProduct(u, axis));
}

// Intrinsics fixed: weight * (angle(u, a) - gamma) for a precomputed ray u.
struct RayConeResidual {
  RayConeResidual(const Eigen::Vector3d& ray, double weight_px_per_rad)
      : ray_(ray), weight_(weight_px_per_rad) {}

  template <typename T>
  bool operator()(const T* const axis, const T* const gamma, T* residual) const {
    const T u[3] = {T(ray_.x()), T(ray_.y()), T(ray_.z())};
    residual[0] = T(weight_) * (AngleToAxis(u, axis) - gamma[0]);
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector3d& ray, double weight) {
    return new ceres::AutoDiffCostFunction<RayConeResidual, 1, 3, 1>(
        new RayConeResidual(ray, weight));
  }

 private:
  const Eigen::Vector3d ray_;
  const double weight_;
};

// Intrinsics as parameters: f * g * (angle(u(p; f, c, k1, k2), a) - gamma).
struct PixelConeResidual {
  PixelConeResidual(const Eigen::Vector2d& pixel, double g, double aspect,
                    const std::array<double, 3>& p1_p2_k3)
      : pixel_(pixel), g_(g), aspect_(aspect), fixed_(p1_p2_k3) {}

  template <typename T>
  bool operator()(const T* const focal, const T* const principal, const T* const k1,
                  const T* const k2, const T* const axis, const T* const gamma, T* residual) const {
    const T fx = focal[0];
    const T fy = focal[0] * T(aspect_);
    const T xd = (T(pixel_.x()) - principal[0]) / fx;
    const T yd = (T(pixel_.y()) - principal[1]) / fy;
    const double d0[5] = {Scalar(k1[0]), Scalar(k2[0]), fixed_[0], fixed_[1], fixed_[2]};
    double x0, y0;
    if (!UndistortNormalized(d0, Scalar(xd), Scalar(yd), &x0, &y0)) return false;
    // One Newton step in T from the converged point: the value stays x0, the
    // derivative is the implicit function theorem's (see the header).
    const T d[5] = {k1[0], k2[0], T(fixed_[0]), T(fixed_[1]), T(fixed_[2])};
    T ex, ey;
    DistortNormalized(d, T(x0), T(y0), &ex, &ey);
    ex -= xd;
    ey -= yd;
    const Eigen::Matrix2d jinv = DistortionJacobian(d0, x0, y0).inverse();
    const T u[3] = {T(x0) - (jinv(0, 0) * ex + jinv(0, 1) * ey),
                    T(y0) - (jinv(1, 0) * ex + jinv(1, 1) * ey), T(1.0)};
    residual[0] = fx * T(g_) * (AngleToAxis(u, axis) - gamma[0]);
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector2d& pixel, double g, double aspect,
                                     const std::array<double, 3>& fixed) {
    return new ceres::AutoDiffCostFunction<PixelConeResidual, 1, 1, 2, 1, 1, 3, 1>(
        new PixelConeResidual(pixel, g, aspect, fixed));
  }

 private:
  const Eigen::Vector2d pixel_;
  const double g_;
  const double aspect_;
  const std::array<double, 3> fixed_;
};

double Angle(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

// The image scale across the outline at ray u of a cone (px per radian of
// angle from the axis), from the camera's projection.
double PxPerRadAcross(const Camera& camera, const Eigen::Vector3d& u, const Eigen::Vector3d& axis) {
  Eigen::Vector3d t = u - u.dot(axis) * axis;
  t = t.norm() > 0 ? Eigen::Vector3d(t.normalized()) : axis.unitOrthogonal();
  constexpr double kStepRad = 1e-6;
  const double angle = Angle(u, axis);
  const Eigen::Vector3d plus = std::cos(angle + kStepRad) * axis + std::sin(angle + kStepRad) * t;
  const Eigen::Vector3d minus = std::cos(angle - kStepRad) * axis + std::sin(angle - kStepRad) * t;
  Eigen::Vector2d p0, p1;
  if (!camera.PixelFromRay(minus, &p0) || !camera.PixelFromRay(plus, &p1)) return camera.fx();
  return (p1 - p0).norm() / (2.0 * kStepRad);
}

// Parameters of a fit, in the blocks Ceres sees.
struct State {
  double focal = 0.0;
  double principal[2] = {0.0, 0.0};
  double k1 = 0.0;
  double k2 = 0.0;
  std::vector<std::array<double, 3>> axes;
  std::vector<double> gammas;
};

struct Setup {
  int width = 0, height = 0;
  double aspect = 1.0;
  std::array<double, 3> fixed_p1_p2_k3{};
};

std::string CameraError(const Setup& s, const State& st) {
  return Camera::ValidationError(
      s.width, s.height, st.focal, st.focal * s.aspect, st.principal[0], st.principal[1],
      {st.k1, st.k2, s.fixed_p1_p2_k3[0], s.fixed_p1_p2_k3[1], s.fixed_p1_p2_k3[2]});
}

Camera CameraOf(const Setup& s, const State& st) {
  return Camera(s.width, s.height, st.focal, st.focal * s.aspect, st.principal[0], st.principal[1],
                {st.k1, st.k2, s.fixed_p1_p2_k3[0], s.fixed_p1_p2_k3[1], s.fixed_p1_p2_k3[2]});
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

// The direction (camera frame) a photo pixel shows under intrinsics
// (f, cx, cy, k1, k2) and a cone; false if the pixel misses the ball or
// cannot be unprojected.
bool DirectionOfPixel(const Setup& s, const double* intr, const Eigen::Vector3d& axis, double gamma,
                      const Eigen::Vector2d& pixel, Eigen::Vector3d* dir) {
  const double d[5] = {intr[kK1], intr[kK2], s.fixed_p1_p2_k3[0], s.fixed_p1_p2_k3[1],
                       s.fixed_p1_p2_k3[2]};
  double x, y;
  const double f = intr[kFocal];
  if (!UndistortNormalized(d, (pixel.x() - intr[kCx]) / f, (pixel.y() - intr[kCy]) / (f * s.aspect),
                           &x, &y)) {
    return false;
  }
  if (!(gamma > 0.0) || gamma >= std::asin(MirrorBall::kMaxEps)) return false;
  const MirrorBall ball(axis, std::sin(gamma));
  const MirrorBall::RayHit hit = ball.ReflectRay(Eigen::Vector3d(x, y, 1.0));
  if (!hit.hits_ball) return false;
  *dir = hit.dir_in_cam;
  return true;
}

// Photo pixels of a ball's disc outside the rim band (rings x azimuths and
// the centre), under a camera.
std::vector<Eigen::Vector2d> DiscSamplePixels(const Camera& camera, const MirrorBall& ball,
                                              double rim_band_deg) {
  double theta_max = M_PI_2;
  IncidenceFromReflectionAngle(ball.angular_radius_rad() + rim_band_deg / kRadToDeg, ball.eps(),
                               &theta_max);
  const double rho_max = std::sin(theta_max);
  std::vector<Eigen::Vector2d> pixels;
  for (int ring = 0; ring <= kRings; ++ring) {
    const double rho = rho_max * ring / kRings;
    for (int k = 0; k < (ring == 0 ? 1 : kAzimuths); ++k) {
      const double phi = 2.0 * M_PI * k / kAzimuths;
      Eigen::Vector2d px;
      if (camera.PixelFromRay(ball.RayFromDisc({rho * std::cos(phi), rho * std::sin(phi)}), &px)) {
        pixels.push_back(px);
      }
    }
  }
  return pixels;
}

// Start cone of an outline: the mean ray as axis, the mean angle to it as
// gamma (exact for a full, evenly sampled outline).
OutlineCone MeanRayCone(const std::vector<Eigen::Vector3d>& rays) {
  Eigen::Vector3d axis = Eigen::Vector3d::Zero();
  for (const auto& r : rays) axis += r;
  axis.normalize();
  double gamma = 0.0;
  for (const auto& r : rays) gamma += Angle(r, axis);
  gamma /= static_cast<double>(rays.size());
  OutlineCone cone;
  cone.axis_in_cam = axis;
  cone.eps = std::sin(gamma);
  return cone;
}

// Dense Jacobian (rows: points of all balls in order; columns: the 5
// intrinsics, then per ball the axis' 2 tangent coordinates and gamma) and
// residuals, without the loss, at `state`.
bool EvaluateJacobian(const Setup& s, State state,
                      const std::vector<std::vector<Eigen::Vector2d>>& edges,
                      const std::vector<std::vector<double>>& g, Eigen::MatrixXd* jacobian,
                      Eigen::VectorXd* residuals) {
  ceres::Problem::Options problem_options;
  ceres::Problem problem(problem_options);
  std::vector<double*> blocks = {&state.focal, state.principal, &state.k1, &state.k2};
  for (size_t b = 0; b < edges.size(); ++b) {
    for (size_t i = 0; i < edges[b].size(); ++i) {
      problem.AddResidualBlock(
          PixelConeResidual::Create(edges[b][i], g[b][i], s.aspect, s.fixed_p1_p2_k3), nullptr,
          &state.focal, state.principal, &state.k1, &state.k2, state.axes[b].data(),
          &state.gammas[b]);
    }
    problem.SetManifold(state.axes[b].data(), new ceres::SphereManifold<3>());
    blocks.push_back(state.axes[b].data());
    blocks.push_back(&state.gammas[b]);
  }
  ceres::Problem::EvaluateOptions eval;
  eval.parameter_blocks = blocks;
  eval.apply_loss_function = false;
  ceres::CRSMatrix crs;
  std::vector<double> r;
  if (!problem.Evaluate(eval, nullptr, &r, nullptr, &crs)) return false;
  jacobian->setZero(crs.num_rows, crs.num_cols);
  for (int row = 0; row < crs.num_rows; ++row) {
    for (int k = crs.rows[row]; k < crs.rows[row + 1]; ++k) {
      (*jacobian)(row, crs.cols[k]) = crs.values[k];
    }
  }
  *residuals = Eigen::Map<Eigen::VectorXd>(r.data(), static_cast<Eigen::Index>(r.size()));
  return jacobian->allFinite() && residuals->allFinite();
}

}  // namespace

std::string FreeIntrinsics::Name() const {
  std::string name;
  auto add = [&](bool on, const char* part) {
    if (!on) return;
    if (!name.empty()) name += "+";
    name += part;
  };
  add(focal, "focal");
  add(principal, "principal");
  add(k1, "k1");
  add(k2, "k2");
  return name.empty() ? "fixed" : name;
}

std::string CameraFitOptions::ValidationError() const {
  if (!(loss_scale_px > 0)) return "the loss scale must be positive";
  if (!(outlier_sigmas > 0)) return "the outlier threshold must be positive";
  if (max_iterations < 1) return "max_iterations must be >= 1";
  if (!(rim_band_deg >= 0)) return "the rim band must be >= 0 degrees";
  return "";
}

std::vector<double> ConeResidualsPx(const Camera& camera, const OutlineCone& cone,
                                    const std::vector<Eigen::Vector2d>& edge_px) {
  const double gamma = std::asin(cone.eps);
  std::vector<double> out;
  out.reserve(edge_px.size());
  for (const Eigen::Vector2d& p : edge_px) {
    Eigen::Vector3d ray;
    if (!camera.RayFromPixel(p, &ray)) {
      out.push_back(std::numeric_limits<double>::quiet_NaN());
      continue;
    }
    out.push_back(PxPerRadAcross(camera, ray, cone.axis_in_cam) *
                  (Angle(ray, cone.axis_in_cam) - gamma));
  }
  return out;
}

double MaxDirectionChangeDeg(const Camera& camera_a, const OutlineCone& cone_a,
                             const Camera& camera_b, const OutlineCone& cone_b,
                             double rim_band_deg) {
  const MirrorBall a(cone_a.axis_in_cam, cone_a.eps), b(cone_b.axis_in_cam, cone_b.eps);
  double worst = 0.0;
  for (const Eigen::Vector2d& px : DiscSamplePixels(camera_a, a, rim_band_deg)) {
    Eigen::Vector3d ray_a, ray_b;
    if (!camera_a.RayFromPixel(px, &ray_a) || !camera_b.RayFromPixel(px, &ray_b)) continue;
    const MirrorBall::RayHit ha = a.ReflectRay(ray_a), hb = b.ReflectRay(ray_b);
    if (!ha.hits_ball || !hb.hits_ball) continue;
    worst = std::max(worst, Angle(ha.dir_in_cam, hb.dir_in_cam));
  }
  return worst * kRadToDeg;
}

CameraFitResult FitCameraAndBalls(const Camera& start, const FreeIntrinsics& free,
                                  const std::vector<std::vector<Eigen::Vector2d>>& edges,
                                  const std::vector<OutlineCone>& start_cones,
                                  const CameraFitOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  MB_CHECK(start_cones.empty() || start_cones.size() == edges.size());
  CameraFitResult result;
  result.free = free;
  result.camera = start;
  const int num_balls = static_cast<int>(edges.size());
  if (num_balls == 0) {
    result.message = "no ball to fit";
    return result;
  }
  for (const auto& e : edges) {
    result.num_points += static_cast<int>(e.size());
    if (e.size() < 5) {
      result.message = "too few edge points (" + std::to_string(e.size()) + ") for a fit";
      return result;
    }
  }

  Setup setup;
  setup.width = start.width();
  setup.height = start.height();
  setup.aspect = start.fy() / start.fx();
  const auto dist = start.distortion();
  setup.fixed_p1_p2_k3 = {dist[2], dist[3], dist[4]};

  // Rays under the starting camera: start cones and the weights g_i.
  std::vector<std::vector<Eigen::Vector3d>> rays(num_balls);
  for (int b = 0; b < num_balls; ++b) {
    for (const Eigen::Vector2d& px : edges[b]) {
      Eigen::Vector3d ray;
      if (!start.RayFromPixel(px, &ray)) {
        result.message = "an edge point lies beyond the lens model's valid radius";
        return result;
      }
      rays[b].push_back(ray);
    }
  }
  State state;
  state.focal = start.fx();
  state.principal[0] = start.cx();
  state.principal[1] = start.cy();
  state.k1 = dist[0];
  state.k2 = dist[1];
  std::vector<std::vector<double>> g(num_balls);
  for (int b = 0; b < num_balls; ++b) {
    const OutlineCone cone = start_cones.empty() ? MeanRayCone(rays[b]) : start_cones[b];
    const Eigen::Vector3d axis = cone.axis_in_cam.normalized();
    state.axes.push_back({axis.x(), axis.y(), axis.z()});
    state.gammas.push_back(std::asin(std::clamp(cone.eps, 1e-300, MirrorBall::kMaxEps)));
    for (const Eigen::Vector3d& u : rays[b]) {
      g[b].push_back(PxPerRadAcross(start, u, axis) / start.fx());
    }
  }

  ceres::Problem problem;
  const bool any_free = free.NumParams() > 0;
  for (int b = 0; b < num_balls; ++b) {
    double* axis = state.axes[b].data();
    double* gamma = &state.gammas[b];
    for (size_t i = 0; i < edges[b].size(); ++i) {
      ceres::LossFunction* loss = new ceres::CauchyLoss(options.loss_scale_px);
      if (any_free) {
        problem.AddResidualBlock(
            PixelConeResidual::Create(edges[b][i], g[b][i], setup.aspect, setup.fixed_p1_p2_k3),
            loss, &state.focal, state.principal, &state.k1, &state.k2, axis, gamma);
      } else {
        problem.AddResidualBlock(RayConeResidual::Create(rays[b][i], start.fx() * g[b][i]), loss,
                                 axis, gamma);
      }
    }
    problem.SetManifold(axis, new ceres::SphereManifold<3>());
    problem.SetParameterLowerBound(gamma, 0, 0.0);
    problem.SetParameterUpperBound(gamma, 0, std::asin(MirrorBall::kMaxEps));
  }
  if (any_free) {
    if (!free.focal) problem.SetParameterBlockConstant(&state.focal);
    if (!free.principal) problem.SetParameterBlockConstant(state.principal);
    if (!free.k1) problem.SetParameterBlockConstant(&state.k1);
    if (!free.k2) problem.SetParameterBlockConstant(&state.k2);
    // Generous bounds that keep the solver in the physical range.
    if (free.focal) {
      problem.SetParameterLowerBound(&state.focal, 0, start.fx() / 20.0);
      problem.SetParameterUpperBound(&state.focal, 0, start.fx() * 20.0);
    }
    if (free.principal) {
      problem.SetParameterLowerBound(state.principal, 0, -1.0 * start.width());
      problem.SetParameterUpperBound(state.principal, 0, 2.0 * start.width());
      problem.SetParameterLowerBound(state.principal, 1, -1.0 * start.height());
      problem.SetParameterUpperBound(state.principal, 1, 2.0 * start.height());
    }
    for (double* k : {&state.k1, &state.k2}) {
      if ((k == &state.k1 && free.k1) || (k == &state.k2 && free.k2)) {
        problem.SetParameterLowerBound(k, 0, -2.0);
        problem.SetParameterUpperBound(k, 0, 2.0);
      }
    }
  }

  ceres::Solver::Options solver;
  solver.linear_solver_type = ceres::DENSE_QR;
  solver.max_num_iterations = options.max_iterations;
  solver.function_tolerance = 1e-12;
  solver.gradient_tolerance = 1e-14;
  solver.parameter_tolerance = 1e-12;
  solver.num_threads = 1;
  ceres::Solver::Summary summary;
  ceres::Solve(solver, &problem, &summary);
  result.message = summary.BriefReport();
  result.converged = summary.IsSolutionUsable() && summary.termination_type == ceres::CONVERGENCE;
  if (!result.converged) return result;
  const std::string cam_error = CameraError(setup, state);
  if (!cam_error.empty()) {
    result.converged = false;
    result.message = "the fitted camera is not valid: " + cam_error;
    return result;
  }
  result.camera = CameraOf(setup, state);
  result.num_params = free.NumParams() + 3 * num_balls;

  // Residuals with the weights of the solution, inliers per ball.
  std::vector<std::vector<double>> g_final(num_balls);
  for (int b = 0; b < num_balls; ++b) {
    BallFit ball;
    Eigen::Map<Eigen::Vector3d> axis(state.axes[b].data());
    axis.normalize();
    ball.cone.axis_in_cam = axis;
    ball.cone.eps = std::sin(state.gammas[b]);
    if (!(ball.cone.eps > 0.0)) {
      result.converged = false;
      result.message = "the fitted outline has zero size";
      return result;
    }
    ball.num_points = static_cast<int>(edges[b].size());
    for (const Eigen::Vector2d& px : edges[b]) {
      Eigen::Vector3d ray;
      if (!result.camera.RayFromPixel(px, &ray)) {
        result.converged = false;
        result.message = "the fitted lens model folds over at an edge point";
        return result;
      }
      g_final[b].push_back(PxPerRadAcross(result.camera, ray, axis) / result.camera.fx());
      ball.residuals_px.push_back(g_final[b].back() * result.camera.fx() *
                                  (Angle(ray, axis) - state.gammas[b]));
    }
    std::vector<double> abs_res;
    for (double r : ball.residuals_px) abs_res.push_back(std::abs(r));
    ball.robust_scale_px = 1.4826 * Median(abs_res);
    const double threshold = std::max(options.outlier_sigmas * ball.robust_scale_px, 1.0);
    double sum_sq = 0.0;
    for (double r : ball.residuals_px) {
      const bool in = std::abs(r) <= threshold;
      ball.inlier.push_back(in);
      if (in) {
        ++ball.num_inliers;
        sum_sq += r * r;
      }
    }
    ball.rms_px = ball.num_inliers ? std::sqrt(sum_sq / ball.num_inliers) : 0.0;
    result.num_inliers += ball.num_inliers;
    result.balls.push_back(ball);
  }

  // Covariance of the free parameters and sensitivities of the kept ones,
  // from the Jacobian of all parameters at the solution (inlier rows).
  Eigen::MatrixXd jac;
  Eigen::VectorXd res;
  if (!EvaluateJacobian(setup, state, edges, g_final, &jac, &res)) return result;
  std::vector<int> inlier_rows;
  {
    int row = 0;
    for (const BallFit& ball : result.balls) {
      for (bool in : ball.inlier) {
        if (in) inlier_rows.push_back(row);
        ++row;
      }
    }
  }
  const bool intrinsic_free[kNumFitIntrinsics] = {free.focal, free.principal, free.principal,
                                                  free.k1, free.k2};
  std::vector<int> cols;  // the free columns of jac
  for (int k = 0; k < kNumFitIntrinsics; ++k) {
    if (intrinsic_free[k]) cols.push_back(k);
  }
  for (int c = kNumFitIntrinsics; c < jac.cols(); ++c) cols.push_back(c);
  const int p = static_cast<int>(cols.size());
  const int n = static_cast<int>(inlier_rows.size());
  if (n <= p) return result;
  Eigen::MatrixXd jf(n, p);
  Eigen::MatrixXd jall(n, jac.cols());
  double sum_sq = 0.0;
  for (int i = 0; i < n; ++i) {
    jall.row(i) = jac.row(inlier_rows[i]);
    for (int c = 0; c < p; ++c) jf(i, c) = jac(inlier_rows[i], cols[c]);
    sum_sq += res(inlier_rows[i]) * res(inlier_rows[i]);
  }
  const double variance = sum_sq / (n - p);
  const Eigen::MatrixXd normal = jf.transpose() * jf;
  Eigen::VectorXd scale(p);
  for (int c = 0; c < p; ++c) scale(c) = normal(c, c) > 0 ? 1.0 / std::sqrt(normal(c, c)) : 1.0;
  Eigen::MatrixXd scaled = scale.asDiagonal() * normal * scale.asDiagonal();
  scaled.diagonal().array() += kRidge;
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(scaled);
  if (ldlt.info() != Eigen::Success) return result;
  // (J^T J)^-1 and the covariance.
  const Eigen::MatrixXd normal_inv =
      scale.asDiagonal() * ldlt.solve(Eigen::MatrixXd::Identity(p, p)) * scale.asDiagonal();
  const Eigen::MatrixXd cov = variance * normal_inv;
  if (!cov.allFinite()) return result;
  result.covariance_ok = true;

  std::vector<int> col_of_intrinsic(kNumFitIntrinsics, -1);
  for (int c = 0; c < p; ++c) {
    if (cols[c] < kNumFitIntrinsics) col_of_intrinsic[cols[c]] = c;
  }
  for (int k = 0; k < kNumFitIntrinsics; ++k) {
    const int c = col_of_intrinsic[k];
    if (c < 0) continue;
    result.sigma[k] = std::sqrt(std::max(cov(c, c), 0.0));
    double worst = 0.0;
    for (int c2 = 0; c2 < p; ++c2) {
      if (c2 == c) continue;
      const double rho = cov(c, c2) / std::sqrt(cov(c, c) * cov(c2, c2));
      worst = std::max(worst, std::abs(rho));
      if (cols[c2] < kNumFitIntrinsics) result.correlation(k, cols[c2]) = rho;
    }
    result.max_abs_correlation[k] = worst;
  }
  // Free parameters' first-order response to a unit change of each kept
  // intrinsic: -(J_F^T J_F)^-1 J_F^T J_k.
  std::array<Eigen::VectorXd, kNumFitIntrinsics> response;
  for (int k = 0; k < kNumFitIntrinsics; ++k) {
    if (col_of_intrinsic[k] >= 0) continue;
    response[k] = -normal_inv * (jf.transpose() * jall.col(k));
  }

  // Per ball: cone sigmas, predicted direction error, kept sensitivities.
  const double intr0[kNumFitIntrinsics] = {state.focal, state.principal[0], state.principal[1],
                                           state.k1, state.k2};
  const ceres::SphereManifold<3> sphere;
  for (int b = 0; b < num_balls; ++b) {
    BallFit& ball = result.balls[b];
    const int base = p - 3 * (num_balls - b);  // this ball's columns in cov
    Eigen::Matrix2d axis_cov = cov.block<2, 2>(base, base);
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> axis_eig(axis_cov);
    ball.axis_sigma_deg = std::sqrt(std::max(axis_eig.eigenvalues()(1), 0.0)) * kRadToDeg;
    const double gamma = state.gammas[b];
    ball.eps_sigma_rel =
        std::cos(gamma) * std::sqrt(std::max(cov(base + 2, base + 2), 0.0)) / ball.cone.eps;

    // Columns of this ball's direction Jacobian: 5 intrinsics, 3 cone.
    std::vector<int> sel;    // indices into cov of [free intrinsics..., cone 3]
    std::vector<int> sel_g;  // matching columns of the direction Jacobian
    for (int k = 0; k < kNumFitIntrinsics; ++k) {
      if (col_of_intrinsic[k] >= 0) {
        sel.push_back(col_of_intrinsic[k]);
        sel_g.push_back(k);
      }
    }
    for (int j = 0; j < 3; ++j) {
      sel.push_back(base + j);
      sel_g.push_back(kNumFitIntrinsics + j);
    }
    Eigen::MatrixXd cov_sel(sel.size(), sel.size());
    for (size_t i = 0; i < sel.size(); ++i) {
      for (size_t j = 0; j < sel.size(); ++j) cov_sel(i, j) = cov(sel[i], sel[j]);
    }
    const Eigen::Vector3d axis = ball.cone.axis_in_cam;
    const double steps[kNumFitIntrinsics + 3] = {
        1e-6 * state.focal, 1e-3, 1e-3, 1e-6, 1e-6, 1e-4 * gamma, 1e-4 * gamma, 1e-4 * gamma};
    double worst_sigma = 0.0;
    std::array<double, kNumFitIntrinsics> worst_kept{};
    for (const Eigen::Vector2d& px :
         DiscSamplePixels(result.camera, ball.ball(), options.rim_band_deg)) {
      Eigen::Matrix<double, 3, kNumFitIntrinsics + 3> gd;
      bool ok = true;
      for (int j = 0; j < kNumFitIntrinsics + 3 && ok; ++j) {
        Eigen::Vector3d dir[2];
        for (int side = 0; side < 2 && ok; ++side) {
          const double h = side ? steps[j] : -steps[j];
          double intr[kNumFitIntrinsics];
          std::copy(intr0, intr0 + kNumFitIntrinsics, intr);
          Eigen::Vector3d moved_axis = axis;
          double moved_gamma = gamma;
          if (j < kNumFitIntrinsics) {
            intr[j] += h;
          } else if (j < kNumFitIntrinsics + 2) {
            const double delta[2] = {j == kNumFitIntrinsics ? h : 0.0,
                                     j == kNumFitIntrinsics + 1 ? h : 0.0};
            sphere.Plus(axis.data(), delta, moved_axis.data());
          } else {
            moved_gamma += h;
          }
          ok = DirectionOfPixel(setup, intr, moved_axis, moved_gamma, px, &dir[side]);
        }
        if (ok) gd.col(j) = (dir[1] - dir[0]) / (2.0 * steps[j]);
      }
      if (!ok) continue;
      Eigen::MatrixXd gsel(3, sel.size());
      for (size_t i = 0; i < sel.size(); ++i) gsel.col(i) = gd.col(sel_g[i]);
      const Eigen::Matrix3d dir_cov = gsel * cov_sel * gsel.transpose();
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> dir_eig(dir_cov);
      worst_sigma = std::max(worst_sigma, std::sqrt(std::max(dir_eig.eigenvalues()(2), 0.0)));
      for (int k = 0; k < kNumFitIntrinsics; ++k) {
        if (col_of_intrinsic[k] >= 0) continue;
        Eigen::VectorXd resp_sel(sel.size());
        for (size_t i = 0; i < sel.size(); ++i) resp_sel(i) = response[k](sel[i]);
        const Eigen::Vector3d change = gd.col(k) + gsel * resp_sel;
        worst_kept[k] = std::max(worst_kept[k], change.norm());
      }
    }
    ball.predicted_direction_error_deg = worst_sigma * kRadToDeg;
    for (int k = 0; k < kNumFitIntrinsics; ++k) {
      result.kept_direction_deg_per_unit[k] =
          std::max(result.kept_direction_deg_per_unit[k], worst_kept[k] * kRadToDeg);
    }
  }
  return result;
}

}  // namespace mb
