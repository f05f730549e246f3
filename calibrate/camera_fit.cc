#include "calibrate/camera_fit.h"

#include "calibrate/cone_residual.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <random>

#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "core/check.h"
#include "core/error.h"
#include "core/math_util.h"

namespace mb {
namespace {

using internal::DistortionJacobian;
using internal::PixelConeResidual;
using internal::RayConeResidual;
using internal::UndistortNormalized;

// Relative ridge added to the Jacobi-scaled normal matrix before inverting:
// far below any real parameter's information, so it only bounds the variance
// of directions the data do not determine (at ~1e6 times the residual scale).
constexpr double kRidge = 1e-12;
// Arcs of each outline whose edge errors may be correlated (the clusters of
// the sandwich covariance): 16 arcs of 22.5 degrees.
constexpr int kUncertaintyArcs = 16;
// Disc sampled for direction errors: rings x azimuths.
constexpr int kRings = 6;
constexpr int kAzimuths = 12;
// Adaptive loss: scale in robust standard deviations, rounds of re-estimation.
constexpr double kLossSigmas = 3.0;
constexpr int kMaxLossRounds = 4;
// RANSAC start cones (RansacCone): random triples tried, rays scored per cone, and
// the distance from a cone (px, at the starting focal length) that counts as
// support: a few times the edge noise, far below the outliers' distances.
constexpr int kStartSamples = 200;
constexpr size_t kStartScoredRays = 400;
constexpr double kStartTolPx = 3.0;
// A ball with less than this fraction of its edge points within kStartTolPx
// of its fitted outline is fitted again from a RANSAC start.
constexpr double kRetrySupport = 0.5;

double Angle(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

// The residual (px) of one edge pixel against a cone under a camera: the
// fit's own functor, evaluated in double.
bool ResidualPx(const Camera& camera, const OutlineCone& cone, const Eigen::Vector2d& pixel,
                double* residual) {
  const auto d = camera.distortion();
  const PixelConeResidual functor(pixel, camera.fy() / camera.fx(), {d[2], d[3], d[4]});
  const double focal = camera.fx(), principal[2] = {camera.cx(), camera.cy()};
  const double k1 = d[0], k2 = d[1];
  const double gamma = std::asin(cone.eps);
  Eigen::Vector2d axis_px;
  if (!camera.PixelFromRay(cone.axis_in_cam, &axis_px)) return false;
  return functor(&focal, principal, &k1, &k2, axis_px.data(), &gamma, residual) &&
         std::isfinite(*residual);
}

// Parameters of a fit, in the blocks Ceres sees.
struct State {
  double focal = 0.0;
  double principal[2] = {0.0, 0.0};
  double k1 = 0.0;
  double k2 = 0.0;
  std::vector<std::array<double, 3>> axes;     // unit; fixed intrinsics
  std::vector<std::array<double, 2>> axis_px;  // image of the axis; free intrinsics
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

// The unit axis whose image is `axis_px` under intrinsics (f, cx, cy, k1, k2).
bool AxisFromPixel(const Setup& s, const double* intr, const double* axis_px,
                   Eigen::Vector3d* axis) {
  const double d[5] = {intr[kK1], intr[kK2], s.fixed_p1_p2_k3[0], s.fixed_p1_p2_k3[1],
                       s.fixed_p1_p2_k3[2]};
  double x, y;
  const double f = intr[kFocal];
  if (!UndistortNormalized(d, (axis_px[0] - intr[kCx]) / f,
                           (axis_px[1] - intr[kCy]) / (f * s.aspect), &x, &y)) {
    return false;
  }
  *axis = Eigen::Vector3d(x, y, 1.0).normalized();
  return true;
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
// gamma (exact for a full, evenly sampled outline, far off on a partial one
// or among many outliers).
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

// How many of `rays` (at most kStartScoredRays of them, evenly spread) lie
// within tol_rad of the cone (axis, gamma).
int ConeSupport(const std::vector<Eigen::Vector3d>& rays, const Eigen::Vector3d& axis, double gamma,
                double tol_rad) {
  const size_t stride = std::max<size_t>(1, rays.size() / kStartScoredRays);
  int support = 0;
  for (size_t i = 0; i < rays.size(); i += stride) {
    if (std::abs(Angle(rays[i], axis) - gamma) <= tol_rad) ++support;
  }
  return support;
}

// The best supported of the cones through kStartSamples random triples of
// rays (RANSAC: three rays determine a cone, its axis the normal of the plane
// through their tips), starting from `best`. Deterministic (a fixed seed).
OutlineCone RansacCone(const std::vector<Eigen::Vector3d>& rays, double tol_rad, OutlineCone best) {
  if (rays.size() < 3) return best;
  int best_support = ConeSupport(rays, best.axis_in_cam, std::asin(best.eps), tol_rad);
  std::mt19937 rng(20261214);
  std::uniform_int_distribution<size_t> pick(0, rays.size() - 1);
  for (int k = 0; k < kStartSamples; ++k) {
    const Eigen::Vector3d& r0 = rays[pick(rng)];
    const Eigen::Vector3d& r1 = rays[pick(rng)];
    const Eigen::Vector3d& r2 = rays[pick(rng)];
    Eigen::Vector3d axis = (r1 - r0).cross(r2 - r0);
    if (!(axis.norm() > 1e-14)) continue;
    axis.normalize();
    if (axis.dot(r0) < 0.0) axis = -axis;
    const double gamma = Angle(r0, axis);
    if (!(gamma > 0.0) || std::sin(gamma) > MirrorBall::kMaxEps) continue;
    const int support = ConeSupport(rays, axis, gamma, tol_rad);
    if (support > best_support) {
      best_support = support;
      best.axis_in_cam = axis;
      best.eps = std::sin(gamma);
    }
  }
  return best;
}

// Dense Jacobian (rows: points of all balls in order; columns: the 5
// intrinsics, then per ball the axis' 2 coordinates (tangent coordinates on
// the sphere with fixed intrinsics, the axis pixel otherwise) and gamma) and
// residuals, without the loss, at `state`.
bool EvaluateJacobian(const Setup& s, State state,
                      const std::vector<std::vector<Eigen::Vector2d>>& edges,
                      const std::vector<std::vector<Eigen::Vector2d>>* fixed_normalized,
                      const std::vector<std::vector<std::array<double, 4>>>* fixed_maps,
                      Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals) {
  // With the intrinsics fixed, the cheaper ray functor gives the cone
  // columns; the intrinsics' columns stay zero.
  const bool rays_only = fixed_normalized != nullptr;
  ceres::Problem::Options problem_options;
  ceres::Problem problem(problem_options);
  std::vector<double*> blocks;
  if (!rays_only) blocks = {&state.focal, state.principal, &state.k1, &state.k2};
  for (size_t b = 0; b < edges.size(); ++b) {
    for (size_t i = 0; i < edges[b].size(); ++i) {
      if (rays_only) {
        problem.AddResidualBlock(
            RayConeResidual::Create((*fixed_normalized)[b][i], (*fixed_maps)[b][i]), nullptr,
            state.axes[b].data(), &state.gammas[b]);
      } else {
        problem.AddResidualBlock(PixelConeResidual::Create(edges[b][i], s.aspect, s.fixed_p1_p2_k3),
                                 nullptr, &state.focal, state.principal, &state.k1, &state.k2,
                                 state.axis_px[b].data(), &state.gammas[b]);
      }
    }
    if (rays_only) {
      problem.SetManifold(state.axes[b].data(), new ceres::SphereManifold<3>());
      blocks.push_back(state.axes[b].data());
    } else {
      blocks.push_back(state.axis_px[b].data());
    }
    blocks.push_back(&state.gammas[b]);
  }
  ceres::Problem::EvaluateOptions eval;
  eval.parameter_blocks = blocks;
  eval.apply_loss_function = false;
  ceres::CRSMatrix crs;
  std::vector<double> r;
  if (!problem.Evaluate(eval, nullptr, &r, nullptr, &crs)) return false;
  const int offset = rays_only ? kNumFitIntrinsics : 0;
  jacobian->setZero(crs.num_rows, crs.num_cols + offset);
  for (int row = 0; row < crs.num_rows; ++row) {
    for (int k = crs.rows[row]; k < crs.rows[row + 1]; ++k) {
      (*jacobian)(row, offset + crs.cols[k]) = crs.values[k];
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

std::vector<double> ConeResidualsPx(const Camera& camera, const OutlineCone& cone,
                                    const std::vector<Eigen::Vector2d>& edge_px) {
  std::vector<double> out;
  out.reserve(edge_px.size());
  for (const Eigen::Vector2d& p : edge_px) {
    double r;
    out.push_back(ResidualPx(camera, cone, p, &r) ? r : std::numeric_limits<double>::quiet_NaN());
  }
  return out;
}

double MaxDirectionChangeDeg(const Camera& camera_a, const OutlineCone& cone_a,
                             const Camera& camera_b, const OutlineCone& cone_b, double rim_band_deg,
                             double* median_deg) {
  const MirrorBall a(cone_a.axis_in_cam, cone_a.eps), b(cone_b.axis_in_cam, cone_b.eps);
  std::vector<double> changes;
  for (const Eigen::Vector2d& px : DiscSamplePixels(camera_a, a, rim_band_deg)) {
    Eigen::Vector3d ray_a, ray_b;
    if (!camera_a.RayFromPixel(px, &ray_a) || !camera_b.RayFromPixel(px, &ray_b)) continue;
    const MirrorBall::RayHit ha = a.ReflectRay(ray_a), hb = b.ReflectRay(ray_b);
    if (!ha.hits_ball || !hb.hits_ball) continue;
    changes.push_back(Angle(ha.dir_in_cam, hb.dir_in_cam) * kRadToDeg);
  }
  if (median_deg) *median_deg = Median(changes);
  return changes.empty() ? 0.0 : *std::max_element(changes.begin(), changes.end());
}

namespace {

// The edge points under the starting camera: rays (for the start cones),
// normalised coordinates and pixel-to-normalised maps (the residuals with
// fixed intrinsics).
struct StartRays {
  std::vector<std::vector<Eigen::Vector3d>> rays;
  std::vector<std::vector<Eigen::Vector2d>> normalized;
  std::vector<std::vector<std::array<double, 4>>> maps;
};

bool UndistortEdges(const Camera& start, const std::vector<std::vector<Eigen::Vector2d>>& edges,
                    StartRays* out, std::string* message) {
  const auto dist = start.distortion();
  const size_t num_balls = edges.size();
  out->rays.resize(num_balls);
  out->normalized.resize(num_balls);
  out->maps.resize(num_balls);
  for (size_t b = 0; b < num_balls; ++b) {
    for (const Eigen::Vector2d& px : edges[b]) {
      double x, y;
      if (!UndistortNormalized(dist.data(), (px.x() - start.cx()) / start.fx(),
                               (px.y() - start.cy()) / start.fy(), &x, &y)) {
        *message = "an edge point lies beyond the lens model's valid radius";
        return false;
      }
      std::array<double, 4> m;
      internal::NormalizedFromPixelJacobian(dist.data(), x, y, start.fx(), start.fy(), m.data());
      out->rays[b].push_back(Eigen::Vector3d(x, y, 1.0).normalized());
      out->normalized[b].push_back({x, y});
      out->maps[b].push_back(m);
    }
  }
  return true;
}

// The starting parameters: the camera's intrinsics, and each ball's cone
// (given, or the outline's mean ray) with the pixel of its axis.
bool StartState(const Camera& start, bool any_free, const StartRays& rays,
                const std::vector<OutlineCone>& start_cones, State* state, std::string* message) {
  const auto dist = start.distortion();
  state->focal = start.fx();
  state->principal[0] = start.cx();
  state->principal[1] = start.cy();
  state->k1 = dist[0];
  state->k2 = dist[1];
  for (size_t b = 0; b < rays.rays.size(); ++b) {
    const OutlineCone cone = start_cones.empty() ? MeanRayCone(rays.rays[b]) : start_cones[b];
    const Eigen::Vector3d axis = cone.axis_in_cam.normalized();
    state->axes.push_back({axis.x(), axis.y(), axis.z()});
    state->gammas.push_back(std::asin(std::clamp(cone.eps, 1e-300, MirrorBall::kMaxEps)));
    Eigen::Vector2d axis_px = Eigen::Vector2d::Zero();
    if (any_free && !start.PixelFromRay(axis, &axis_px)) {
      *message = "a ball's centre lies beyond the lens model's valid radius";
      return false;
    }
    state->axis_px.push_back({axis_px.x(), axis_px.y()});
  }
  return true;
}

// One residual per edge point (cone_residual.h): with the pixel undistorted
// inside the functor when any intrinsic is free, else on the precomputed ray.
void AddResiduals(const Setup& setup, const std::vector<std::vector<Eigen::Vector2d>>& edges,
                  const StartRays& rays, bool any_free, ceres::LossFunction* loss, State* state,
                  ceres::Problem* problem) {
  for (size_t b = 0; b < edges.size(); ++b) {
    double* axis = any_free ? state->axis_px[b].data() : state->axes[b].data();
    double* gamma = &state->gammas[b];
    for (size_t i = 0; i < edges[b].size(); ++i) {
      if (any_free) {
        problem->AddResidualBlock(
            PixelConeResidual::Create(edges[b][i], setup.aspect, setup.fixed_p1_p2_k3), loss,
            &state->focal, state->principal, &state->k1, &state->k2, axis, gamma);
      } else {
        problem->AddResidualBlock(RayConeResidual::Create(rays.normalized[b][i], rays.maps[b][i]),
                                  loss, axis, gamma);
      }
    }
    if (!any_free) problem->SetManifold(axis, new ceres::SphereManifold<3>());
    problem->SetParameterLowerBound(gamma, 0, 0.0);
    problem->SetParameterUpperBound(gamma, 0, std::asin(MirrorBall::kMaxEps));
  }
}

// The intrinsics that are not free held constant; generous bounds that keep
// the solver in the physical range on those that are.
void ConstrainIntrinsics(const Camera& start, const FreeIntrinsics& free, State* state,
                         ceres::Problem* problem) {
  if (!free.focal) problem->SetParameterBlockConstant(&state->focal);
  if (!free.principal) problem->SetParameterBlockConstant(state->principal);
  if (!free.k1) problem->SetParameterBlockConstant(&state->k1);
  if (!free.k2) problem->SetParameterBlockConstant(&state->k2);
  if (free.focal) {
    problem->SetParameterLowerBound(&state->focal, 0, start.fx() / 20.0);
    problem->SetParameterUpperBound(&state->focal, 0, start.fx() * 20.0);
  }
  if (free.principal) {
    problem->SetParameterLowerBound(state->principal, 0, -1.0 * start.width());
    problem->SetParameterUpperBound(state->principal, 0, 2.0 * start.width());
    problem->SetParameterLowerBound(state->principal, 1, -1.0 * start.height());
    problem->SetParameterUpperBound(state->principal, 1, 2.0 * start.height());
  }
  for (double* k : {&state->k1, &state->k2}) {
    if ((k == &state->k1 && free.k1) || (k == &state->k2 && free.k2)) {
      problem->SetParameterLowerBound(k, 0, -2.0);
      problem->SetParameterUpperBound(k, 0, 2.0);
    }
  }
}

// Solves with the loss scale of the option, or kLossSigmas robust standard
// deviations of the residuals if larger, re-estimated after each solve until
// it settles. False when Ceres found no usable solution.
bool SolveWithAdaptiveLoss(const CameraFitOptions& options, ceres::Problem* problem,
                           ceres::LossFunctionWrapper* loss, CameraFitResult* result) {
  ceres::Solver::Options solver;
  solver.linear_solver_type = ceres::DENSE_QR;
  solver.max_num_iterations = options.max_iterations;
  // Steps of 1e-10 relative are far below every target (1e-10 rad of axis
  // is 6e-9 deg); tighter tolerances only add the slow linear tail of the
  // robust loss on a model that does not fit.
  solver.function_tolerance = 1e-10;
  solver.gradient_tolerance = 1e-12;
  solver.parameter_tolerance = 1e-10;
  solver.num_threads = 1;
  auto adapted_scale = [&]() {
    ceres::Problem::EvaluateOptions eval;
    eval.apply_loss_function = false;
    std::vector<double> r;
    if (!problem->Evaluate(eval, nullptr, &r, nullptr, nullptr)) return options.loss_scale_px;
    for (double& v : r) v = std::abs(v);
    return std::max(options.loss_scale_px, kLossSigmas * 1.4826 * Median(r));
  };
  double scale = adapted_scale();
  int iterations = 0;
  ceres::Solver::Summary summary;
  for (int round = 0; round < kMaxLossRounds; ++round) {
    loss->Reset(new ceres::CauchyLoss(scale), ceres::TAKE_OWNERSHIP);
    ceres::Solve(solver, problem, &summary);
    iterations += static_cast<int>(summary.iterations.size());
    if (!summary.IsSolutionUsable()) break;
    const double next = adapted_scale();
    if (next > scale / 1.5) break;
    scale = next;
  }
  result->message = summary.BriefReport() + " (" + std::to_string(iterations) +
                    " iterations in all, loss scale " + std::to_string(scale) + " px)";
  // A usable solution that has not converged (a flat direction the data
  // do not determine) is still evaluated: its covariance says which one.
  result->converged = summary.IsSolutionUsable() && summary.termination_type == ceres::CONVERGENCE;
  return summary.IsSolutionUsable();
}

// The fitted camera, and with free intrinsics each ball's unit axis from
// its pixel. False (result says why) when the camera is not valid or the
// lens model folds over at a ball's centre.
bool FinishCamera(const Setup& setup, const FreeIntrinsics& free, bool any_free, State* state,
                  CameraFitResult* result) {
  const std::string cam_error = CameraError(setup, *state);
  if (!cam_error.empty()) {
    result->converged = false;
    result->message = "the fitted camera is not valid: " + cam_error;
    return false;
  }
  result->camera = CameraOf(setup, *state);
  result->num_params = free.NumParams() + 3 * static_cast<int>(state->gammas.size());
  const double intr0[kNumFitIntrinsics] = {state->focal, state->principal[0], state->principal[1],
                                           state->k1, state->k2};
  if (!any_free) return true;
  for (size_t b = 0; b < state->axes.size(); ++b) {
    Eigen::Vector3d axis;
    if (!AxisFromPixel(setup, intr0, state->axis_px[b].data(), &axis)) {
      result->converged = false;
      result->message = "the fitted lens model folds over at a ball's centre";
      return false;
    }
    state->axes[b] = {axis.x(), axis.y(), axis.z()};
  }
  return true;
}

// Each ball's cone, residuals (with the weights of the solution), robust
// scale and inliers. False (result says why) for a cone of zero size or an
// edge point the fitted lens model cannot unproject.
bool FitBalls(const std::vector<std::vector<Eigen::Vector2d>>& edges,
              const CameraFitOptions& options, State* state, CameraFitResult* result) {
  for (size_t b = 0; b < edges.size(); ++b) {
    BallFit ball;
    Eigen::Map<Eigen::Vector3d> axis(state->axes[b].data());
    axis.normalize();
    ball.cone.axis_in_cam = axis;
    ball.cone.eps = std::sin(state->gammas[b]);
    if (!(ball.cone.eps > 0.0)) {
      result->converged = false;
      result->message = "the fitted outline has zero size";
      return false;
    }
    ball.num_points = static_cast<int>(edges[b].size());
    for (const Eigen::Vector2d& px : edges[b]) {
      double r;
      Eigen::Vector3d ray;
      if (!result->camera.RayFromPixel(px, &ray) ||
          !ResidualPx(result->camera, ball.cone, px, &r)) {
        result->converged = false;
        result->message = "the fitted lens model folds over at an edge point";
        return false;
      }
      ball.residuals_px.push_back(r);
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
    result->num_inliers += ball.num_inliers;
    result->balls.push_back(ball);
  }
  return true;
}

// The linearised covariance at the solution, over the inlier rows of the
// Jacobian of the free parameters (free intrinsics, then 3 per ball).
struct Covariance {
  std::vector<int> inlier_rows;  // rows of the full Jacobian
  std::vector<int> cols;         // the free columns
  std::vector<int> col_of_intrinsic{std::vector<int>(kNumFitIntrinsics, -1)};  // or -1
  Eigen::MatrixXd jf;                                                          // n x p, inlier rows
  Eigen::VectorXd res;                                                         // all rows
  Eigen::MatrixXd normal_inv;                                                  // (J^T J)^-1
  Eigen::MatrixXd cov;  // variance * normal_inv
  int n = 0, p = 0;
};

// The covariance (Jacobi column scaling and a tiny ridge, so that a
// parameter the data do not determine gets a huge standard deviation), and
// the intrinsics' sigmas and correlations in *result. False when it cannot
// be formed.
bool ComputeCovariance(const Setup& setup, const State& state,
                       const std::vector<std::vector<Eigen::Vector2d>>& edges,
                       const StartRays& rays, const FreeIntrinsics& free, bool any_free,
                       CameraFitResult* result, Covariance* c) {
  Eigen::MatrixXd jac;
  if (!EvaluateJacobian(setup, state, edges, any_free ? nullptr : &rays.normalized,
                        any_free ? nullptr : &rays.maps, &jac, &c->res)) {
    return false;
  }
  int row = 0;
  for (const BallFit& ball : result->balls) {
    for (bool in : ball.inlier) {
      if (in) c->inlier_rows.push_back(row);
      ++row;
    }
  }
  const bool intrinsic_free[kNumFitIntrinsics] = {free.focal, free.principal, free.principal,
                                                  free.k1, free.k2};
  for (int k = 0; k < kNumFitIntrinsics; ++k) {
    if (intrinsic_free[k]) c->cols.push_back(k);
  }
  for (int col = kNumFitIntrinsics; col < jac.cols(); ++col) c->cols.push_back(col);
  const int p = c->p = static_cast<int>(c->cols.size());
  const int n = c->n = static_cast<int>(c->inlier_rows.size());
  if (n <= p) return false;
  c->jf.resize(n, p);
  double sum_sq = 0.0;
  for (int i = 0; i < n; ++i) {
    for (int col = 0; col < p; ++col) c->jf(i, col) = jac(c->inlier_rows[i], c->cols[col]);
    sum_sq += c->res(c->inlier_rows[i]) * c->res(c->inlier_rows[i]);
  }
  const double variance = sum_sq / (n - p);
  result->residual_sigma_px = std::sqrt(variance);
  const Eigen::MatrixXd normal = c->jf.transpose() * c->jf;
  Eigen::VectorXd scale(p);
  for (int col = 0; col < p; ++col) {
    scale(col) = normal(col, col) > 0 ? 1.0 / std::sqrt(normal(col, col)) : 1.0;
  }
  Eigen::MatrixXd scaled = scale.asDiagonal() * normal * scale.asDiagonal();
  scaled.diagonal().array() += kRidge;
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(scaled);
  if (ldlt.info() != Eigen::Success) return false;
  c->normal_inv =
      scale.asDiagonal() * ldlt.solve(Eigen::MatrixXd::Identity(p, p)) * scale.asDiagonal();
  c->cov = variance * c->normal_inv;
  if (!c->cov.allFinite()) return false;
  result->covariance_ok = true;

  for (int col = 0; col < p; ++col) {
    if (c->cols[col] < kNumFitIntrinsics) c->col_of_intrinsic[c->cols[col]] = col;
  }
  const Eigen::MatrixXd& cov = c->cov;
  for (int k = 0; k < kNumFitIntrinsics; ++k) {
    const int ck = c->col_of_intrinsic[k];
    if (ck < 0) continue;
    result->sigma[k] = std::sqrt(std::max(cov(ck, ck), 0.0));
    double worst = 0.0;
    for (int c2 = 0; c2 < p; ++c2) {
      if (c2 == ck) continue;
      const double rho = cov(ck, c2) / std::sqrt(cov(ck, ck) * cov(c2, c2));
      worst = std::max(worst, std::abs(rho));
      if (c->cols[c2] < kNumFitIntrinsics) result->correlation(k, c->cols[c2]) = rho;
    }
    result->max_abs_correlation[k] = worst;
  }
  return true;
}

// Edge errors are not independent from point to point: what the rim
// reflects (a bright band, a window, a dark doorway) biases the edge over
// whole arcs, which the residuals' variance over independent points
// understates by up to the square root of the points per arc. The
// cluster-robust (sandwich) covariance over arcs of each outline sees that;
// each parameter's sigma becomes the larger of the two, with the independent
// model's correlations (a covariance still: D R D). Only at a solution (the
// sandwich assumes the scores sum to zero), and not for the intrinsics'
// sigmas, which say whether the data determine them.
void InflateForCorrelatedArcs(const std::vector<std::vector<Eigen::Vector2d>>& edges,
                              CameraFitResult* result, Covariance* c) {
  const int n = c->n, p = c->p;
  const int num_balls = static_cast<int>(edges.size());
  std::vector<int> cluster(n);
  int row = 0, k = 0;
  for (int b = 0; b < num_balls; ++b) {
    const BallFit& ball = result->balls[b];
    Eigen::Vector2d centre = Eigen::Vector2d::Zero();
    for (const Eigen::Vector2d& px : edges[b]) centre += px / static_cast<double>(edges[b].size());
    for (size_t i = 0; i < edges[b].size(); ++i, ++row) {
      if (!ball.inlier[i]) continue;
      const Eigen::Vector2d d = edges[b][i] - centre;
      const double turn = (std::atan2(d.y(), d.x()) + M_PI) / (2.0 * M_PI);
      const int arc = std::min(kUncertaintyArcs - 1, static_cast<int>(turn * kUncertaintyArcs));
      cluster[k++] = b * kUncertaintyArcs + arc;
    }
  }
  std::vector<Eigen::VectorXd> score(static_cast<size_t>(num_balls) * kUncertaintyArcs,
                                     Eigen::VectorXd::Zero(p));
  std::vector<bool> used(score.size(), false);
  for (int i = 0; i < n; ++i) {
    score[cluster[i]] += c->jf.row(i).transpose() * c->res(c->inlier_rows[i]);
    used[cluster[i]] = true;
  }
  const int groups = static_cast<int>(std::count(used.begin(), used.end(), true));
  if (groups <= p) return;
  Eigen::MatrixXd meat = Eigen::MatrixXd::Zero(p, p);
  for (size_t g = 0; g < score.size(); ++g) {
    if (used[g]) meat += score[g] * score[g].transpose();
  }
  // The usual small-sample factor G / (G - 1) * (n - 1) / (n - p).
  const double factor = groups / (groups - 1.0) * (n - 1.0) / (n - p);
  const Eigen::MatrixXd robust = factor * c->normal_inv * meat * c->normal_inv;
  if (!robust.allFinite()) return;
  Eigen::VectorXd sd(p);
  for (int col = 0; col < p; ++col) {
    const double independent = std::max(c->cov(col, col), 0.0);
    const double clustered = std::max(robust(col, col), 0.0);
    sd(col) = independent > 0.0 ? std::sqrt(std::max(independent, clustered) / independent) : 1.0;
    result->arc_correlation_inflation = std::max(result->arc_correlation_inflation, sd(col));
  }
  c->cov = sd.asDiagonal() * c->cov * sd.asDiagonal();
}

// Per ball: the cone's sigmas and the predicted direction error, by
// propagating the covariance of the free intrinsics and the ball's 3
// parameters through central differences of the axis and of the directions
// that pixels of its disc show.
void PropagateToBalls(const Setup& setup, const State& state, bool any_free,
                      const CameraFitOptions& options, const Covariance& c,
                      CameraFitResult* result) {
  const int p = c.p;
  const int num_balls = static_cast<int>(result->balls.size());
  const Eigen::MatrixXd& cov = c.cov;
  const std::vector<int>& col_of_intrinsic = c.col_of_intrinsic;
  const double intr0[kNumFitIntrinsics] = {state.focal, state.principal[0], state.principal[1],
                                           state.k1, state.k2};
  const ceres::SphereManifold<3> sphere;
  for (int b = 0; b < num_balls; ++b) {
    BallFit& ball = result->balls[b];
    const int base = p - 3 * (num_balls - b);  // this ball's columns in cov
    const double gamma = state.gammas[b];
    ball.eps_sigma_rel =
        std::cos(gamma) * std::sqrt(std::max(cov(base + 2, base + 2), 0.0)) / ball.cone.eps;

    // The parameters that move this ball: the free intrinsics and its own 3.
    std::vector<int> sel;    // indices into cov
    std::vector<int> sel_g;  // 0..4 intrinsic, 5..7 the ball's parameters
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
    const int nsel = static_cast<int>(sel.size());
    Eigen::MatrixXd cov_sel(nsel, nsel);
    for (int i = 0; i < nsel; ++i) {
      for (int j = 0; j < nsel; ++j) cov_sel(i, j) = cov(sel[i], sel[j]);
    }
    const Eigen::Vector3d axis0 = ball.cone.axis_in_cam;
    const double radius_px = state.focal * std::tan(gamma);
    const double ball_step = any_free ? 1e-4 * std::max(1.0, radius_px) : 1e-4 * gamma;
    const double steps[kNumFitIntrinsics + 3] = {
        1e-6 * state.focal, 1e-3, 1e-3, 1e-6, 1e-6, ball_step, ball_step, 1e-4 * gamma};
    // The cone after moving parameter j (0..7) by h.
    auto moved_cone = [&](int j, double h, double* intr, Eigen::Vector3d* axis, double* g) {
      std::copy(intr0, intr0 + kNumFitIntrinsics, intr);
      double q[2] = {state.axis_px[b][0], state.axis_px[b][1]};
      double tangent[2] = {0.0, 0.0};
      *g = gamma;
      if (j < kNumFitIntrinsics) {
        intr[j] += h;
      } else if (j < kNumFitIntrinsics + 2) {
        (any_free ? q : tangent)[j - kNumFitIntrinsics] += h;
      } else {
        *g += h;
      }
      if (any_free) return AxisFromPixel(setup, intr, q, axis);
      sphere.Plus(axis0.data(), tangent, axis->data());
      return true;
    };
    // The axis' covariance, for its angular sigma.
    Eigen::MatrixXd axis_jac = Eigen::MatrixXd::Zero(3, nsel);
    bool axis_ok = true;
    for (int i = 0; i < nsel && axis_ok; ++i) {
      const int j = sel_g[i];
      Eigen::Vector3d a[2];
      double intr[kNumFitIntrinsics], g;
      axis_ok =
          moved_cone(j, -steps[j], intr, &a[0], &g) && moved_cone(j, steps[j], intr, &a[1], &g);
      axis_jac.col(i) = (a[1] - a[0]) / (2.0 * steps[j]);
    }
    if (axis_ok) {
      const Eigen::Matrix3d axis_cov = axis_jac * cov_sel * axis_jac.transpose();
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> axis_eig(axis_cov);
      ball.axis_sigma_deg = std::sqrt(std::max(axis_eig.eigenvalues()(2), 0.0)) * kRadToDeg;
    }
    double worst_sigma = 0.0;
    for (const Eigen::Vector2d& px :
         DiscSamplePixels(result->camera, ball.ball(), options.rim_band_deg)) {
      Eigen::MatrixXd gd(3, nsel);
      bool ok = true;
      for (int i = 0; i < nsel && ok; ++i) {
        const int j = sel_g[i];
        Eigen::Vector3d dir[2];
        for (int side = 0; side < 2 && ok; ++side) {
          double intr[kNumFitIntrinsics], g;
          Eigen::Vector3d axis;
          ok = moved_cone(j, side ? steps[j] : -steps[j], intr, &axis, &g) &&
               DirectionOfPixel(setup, intr, axis, g, px, &dir[side]);
        }
        if (ok) gd.col(i) = (dir[1] - dir[0]) / (2.0 * steps[j]);
      }
      if (!ok) continue;
      const Eigen::Matrix3d dir_cov = gd * cov_sel * gd.transpose();
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> dir_eig(dir_cov);
      worst_sigma = std::max(worst_sigma, std::sqrt(std::max(dir_eig.eigenvalues()(2), 0.0)));
    }
    ball.predicted_direction_error_deg = worst_sigma * kRadToDeg;
  }
}

CameraFitResult Run(const Camera& start, const FreeIntrinsics& free,
                    const std::vector<std::vector<Eigen::Vector2d>>& edges,
                    const std::vector<OutlineCone>& start_cones, const CameraFitOptions& options,
                    bool solve) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  MB_CHECK(start_cones.empty() || start_cones.size() == edges.size());
  MB_CHECK(solve || !start_cones.empty());
  CameraFitResult result;
  result.free = free;
  result.camera = start;
  if (edges.empty()) {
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
  const bool any_free = free.NumParams() > 0;
  StartRays rays;
  State state;
  if (!UndistortEdges(start, edges, &rays, &result.message) ||
      !StartState(start, any_free, rays, start_cones, &state, &result.message)) {
    return result;
  }

  // One loss for all residuals, whose scale adapts to them (camera_fit.h).
  ceres::LossFunctionWrapper loss(new ceres::CauchyLoss(options.loss_scale_px),
                                  ceres::TAKE_OWNERSHIP);
  ceres::Problem::Options problem_options;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  AddResiduals(setup, edges, rays, any_free, &loss, &state, &problem);
  if (any_free) ConstrainIntrinsics(start, free, &state, &problem);
  if (solve) {
    if (!SolveWithAdaptiveLoss(options, &problem, &loss, &result)) return result;
  } else {
    result.converged = true;
    result.message = "evaluated at the given parameters";
  }
  if (!FinishCamera(setup, free, any_free, &state, &result)) return result;
  if (!FitBalls(edges, options, &state, &result)) return result;

  // Covariance of the free parameters and sensitivities of the kept ones,
  // from the Jacobian of all parameters at the solution (inlier rows).
  Covariance c;
  if (!ComputeCovariance(setup, state, edges, rays, free, any_free, &result, &c)) return result;
  if (solve) InflateForCorrelatedArcs(edges, &result, &c);
  PropagateToBalls(setup, state, any_free, options, c, &result);
  return result;
}

}  // namespace

CameraFitResult FitCameraAndBalls(const Camera& start, const FreeIntrinsics& free,
                                  const std::vector<std::vector<Eigen::Vector2d>>& edges,
                                  const std::vector<OutlineCone>& start_cones,
                                  const CameraFitOptions& options) {
  CameraFitResult fit = Run(start, free, edges, start_cones, options, true);
  if (!start_cones.empty()) return fit;
  // From the mean-ray start, a ball whose edge points are not mostly on the
  // fitted outline may have been pulled between two outlines (a start far
  // from the truth among many outliers: a second ball, a lamp's ring). Those
  // balls are fitted again from RANSAC start cones (the other balls from
  // their fit), and the fit with more points on its outlines is kept.
  auto support = [&](const CameraFitResult& r, size_t b) {
    if (b >= r.balls.size() || r.balls[b].residuals_px.empty()) return 0.0;
    int near = 0;
    for (double v : r.balls[b].residuals_px) near += std::abs(v) <= kStartTolPx;
    return static_cast<double>(near) / r.balls[b].residuals_px.size();
  };
  std::vector<OutlineCone> retry_cones;
  std::vector<size_t> retried;
  bool retry = false;
  for (size_t b = 0; b < edges.size(); ++b) {
    const bool fitted = b < fit.balls.size();
    std::vector<Eigen::Vector3d> rays;
    for (const Eigen::Vector2d& px : edges[b]) {
      Eigen::Vector3d ray;
      if (start.RayFromPixel(px, &ray)) rays.push_back(ray.normalized());
    }
    if (rays.empty()) return fit;
    OutlineCone cone = fitted ? fit.balls[b].cone : MeanRayCone(rays);
    if (support(fit, b) < kRetrySupport) {
      cone = RansacCone(rays, kStartTolPx / start.fx(), MeanRayCone(rays));
      retried.push_back(b);
      retry = true;
    }
    retry_cones.push_back(cone);
  }
  if (!retry) return fit;
  CameraFitResult again = Run(start, free, edges, retry_cones, options, true);
  // Kept only when every retried ball now has most of its points on its
  // outline: a model that does not fit (wrong intrinsics held fixed) also
  // leaves few points near the outline, and a RANSAC start would then trade
  // the whole outline for the arc that fits best.
  for (size_t b : retried) {
    if (support(again, b) < kRetrySupport) return fit;
  }
  double before = 0.0, after = 0.0;
  for (size_t b = 0; b < edges.size(); ++b) {
    before += support(fit, b);
    after += support(again, b);
  }
  return after > before ? again : fit;
}

CameraFitResult AssessCameraAndBalls(const Camera& camera, const FreeIntrinsics& free,
                                     const std::vector<std::vector<Eigen::Vector2d>>& edges,
                                     const std::vector<OutlineCone>& cones,
                                     const CameraFitOptions& options) {
  return Run(camera, free, edges, cones, options, false);
}

}  // namespace mb
