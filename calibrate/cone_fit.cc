#include "calibrate/cone_fit.h"

#include <algorithm>
#include <cmath>

#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <Eigen/Eigenvalues>

#include "core/error.h"

namespace mb {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

// s * (angle(u, a) - gamma) for one edge ray u (unit, constant), where s is
// the image scale (px per radian) across the outline at that point.
struct ConeResidual {
  ConeResidual(const Eigen::Vector3d& ray, double px_per_rad) : ray_(ray), focal_px_(px_per_rad) {}

  template <typename T>
  bool operator()(const T* const axis, const T* const gamma, T* residual) const {
    const T u[3] = {T(ray_.x()), T(ray_.y()), T(ray_.z())};
    T cross[3];
    ceres::CrossProduct(u, axis, cross);
    const T sin_part =
        ceres::sqrt(cross[0] * cross[0] + cross[1] * cross[1] + cross[2] * cross[2] + T(1e-300));
    const T cos_part = ceres::DotProduct(u, axis);
    residual[0] = T(focal_px_) * (ceres::atan2(sin_part, cos_part) - gamma[0]);
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector3d& ray, double focal_px) {
    return new ceres::AutoDiffCostFunction<ConeResidual, 1, 3, 1>(new ConeResidual(ray, focal_px));
  }

 private:
  const Eigen::Vector3d ray_;
  const double focal_px_;
};

double Angle(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

// Largest change of reflected directions over the disc (outside the rim band)
// between two balls.
double MaxDirectionChange(const MirrorBall& a, const MirrorBall& b, double rim_band_deg) {
  double theta_max = M_PI_2;
  IncidenceFromReflectionAngle(a.angular_radius_rad() + rim_band_deg / kRadToDeg, a.eps(),
                               &theta_max);
  const double rho_max = std::sin(theta_max);
  double worst = 0.0;
  for (int ring = 0; ring <= 8; ++ring) {
    const double rho = rho_max * ring / 8.0;
    for (int k = 0; k < 16; ++k) {
      const double phi = 2.0 * M_PI * k / 16.0;
      const Eigen::Vector3d ray = a.RayFromDisc({rho * std::cos(phi), rho * std::sin(phi)});
      const MirrorBall::RayHit ha = a.ReflectRay(ray), hb = b.ReflectRay(ray);
      if (!ha.hits_ball || !hb.hits_ball) continue;
      worst = std::max(worst, Angle(ha.dir_in_cam, hb.dir_in_cam));
    }
  }
  return worst;
}

}  // namespace

std::string ConeFitOptions::ValidationError() const {
  if (!(loss_scale_px > 0)) return "the loss scale must be positive";
  if (!(outlier_sigmas > 0)) return "the outlier threshold must be positive";
  if (max_iterations < 1) return "max_iterations must be >= 1";
  if (!(rim_band_deg >= 0)) return "the rim band must be >= 0 degrees";
  return "";
}

ConeFitResult FitOutlineCone(const Camera& camera, const std::vector<Eigen::Vector2d>& edge_px,
                             const ConeFitOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  ConeFitResult result;
  result.num_points = static_cast<int>(edge_px.size());
  std::vector<Eigen::Vector3d> rays;
  rays.reserve(edge_px.size());
  for (const Eigen::Vector2d& px : edge_px) {
    Eigen::Vector3d ray;
    if (!camera.RayFromPixel(px, &ray)) {
      result.message = "an edge point lies beyond the lens model's valid radius";
      return result;
    }
    rays.push_back(ray);
  }
  if (rays.size() < 5) {
    result.message = "too few edge points (" + std::to_string(rays.size()) + ") for a fit";
    return result;
  }

  // Start: the mean ray as axis, the mean angle to it as gamma. Exact for a
  // full, evenly sampled outline; good enough for Ceres otherwise.
  Eigen::Vector3d axis = Eigen::Vector3d::Zero();
  for (const auto& r : rays) axis += r;
  axis.normalize();
  double gamma = 0.0;
  for (const auto& r : rays) gamma += Angle(r, axis);
  gamma /= static_cast<double>(rays.size());

  // Pixels per radian across the outline at each point (from the starting
  // cone, with the lens model), so that residuals and the loss scale are in
  // pixels: f / cos^2 at the image centre, more towards a wide lens' corners.
  std::vector<double> px_per_rad(rays.size());
  for (size_t i = 0; i < rays.size(); ++i) {
    const Eigen::Vector3d& u = rays[i];
    Eigen::Vector3d t = u - u.dot(axis) * axis;
    t = t.norm() > 0 ? Eigen::Vector3d(t.normalized()) : axis.unitOrthogonal();
    constexpr double kStepRad = 1e-6;
    Eigen::Vector2d p0, p1;
    // u turned away from the axis by kStepRad, in the plane of u and the axis.
    const double angle = Angle(u, axis) + kStepRad;
    const Eigen::Vector3d u_moved = std::cos(angle) * axis + std::sin(angle) * t;
    const bool ok = camera.PixelFromRay(u, &p0) && camera.PixelFromRay(u_moved, &p1);
    px_per_rad[i] = ok ? (p1 - p0).norm() / kStepRad : 0.5 * (camera.fx() + camera.fy());
  }
  ceres::Problem problem;
  for (size_t i = 0; i < rays.size(); ++i) {
    const Eigen::Vector3d& r = rays[i];
    problem.AddResidualBlock(ConeResidual::Create(r, px_per_rad[i]),
                             new ceres::CauchyLoss(options.loss_scale_px), axis.data(), &gamma);
  }
  problem.SetManifold(axis.data(), new ceres::SphereManifold<3>());
  problem.SetParameterLowerBound(&gamma, 0, 0.0);
  problem.SetParameterUpperBound(&gamma, 0, std::asin(MirrorBall::kMaxEps));

  ceres::Solver::Options solver;
  solver.linear_solver_type = ceres::DENSE_QR;
  solver.max_num_iterations = options.max_iterations;
  solver.function_tolerance = 1e-12;
  solver.gradient_tolerance = 1e-14;
  solver.parameter_tolerance = 1e-14;
  solver.num_threads = 1;
  ceres::Solver::Summary summary;
  ceres::Solve(solver, &problem, &summary);
  result.message = summary.BriefReport();
  result.converged = summary.IsSolutionUsable() && summary.termination_type == ceres::CONVERGENCE;
  axis.normalize();
  result.axis_in_cam = axis;
  result.eps = std::sin(gamma);
  if (!(result.eps > 0.0)) {
    result.converged = false;
    result.message = "the fitted outline has zero size";
    return result;
  }

  // Inliers by a robust scale (MAD) of the residuals.
  std::vector<double> residuals;
  for (size_t i = 0; i < rays.size(); ++i) {
    residuals.push_back(px_per_rad[i] * (Angle(rays[i], axis) - gamma));
  }
  std::vector<double> abs_res;
  for (double r : residuals) abs_res.push_back(std::abs(r));
  std::nth_element(abs_res.begin(), abs_res.begin() + abs_res.size() / 2, abs_res.end());
  const double robust_sigma = 1.4826 * abs_res[abs_res.size() / 2];
  const double threshold = std::max(options.outlier_sigmas * robust_sigma, 1.0);
  double sum_sq = 0.0;
  result.inlier.resize(rays.size());
  for (size_t i = 0; i < rays.size(); ++i) {
    result.inlier[i] = std::abs(residuals[i]) <= threshold;
    if (result.inlier[i]) {
      ++result.num_inliers;
      sum_sq += residuals[i] * residuals[i];
    }
  }
  result.rms_px = result.num_inliers ? std::sqrt(sum_sq / result.num_inliers) : 0.0;

  // Covariance of (axis tangent, gamma), scaled by the inliers' variance.
  ceres::Covariance::Options cov_options;
  cov_options.algorithm_type = ceres::DENSE_SVD;
  cov_options.null_space_rank = -1;
  ceres::Covariance covariance(cov_options);
  std::vector<std::pair<const double*, const double*>> blocks = {
      {axis.data(), axis.data()}, {&gamma, &gamma}, {axis.data(), &gamma}};
  const int dof = result.num_inliers - 3;
  if (dof > 0 && covariance.Compute(blocks, &problem)) {
    double tangent[3 * 3];
    const double* params[2] = {axis.data(), &gamma};
    if (covariance.GetCovarianceMatrixInTangentSpace({params[0], params[1]}, tangent)) {
      // Residuals are weighted by the Cauchy loss at the solution; for inliers
      // it is close to 1, so the plain residual variance is the right scale.
      const double variance = sum_sq / dof;
      Eigen::Matrix3d cov = Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(tangent);
      cov *= variance;
      const Eigen::Matrix2d axis_cov = cov.topLeftCorner<2, 2>();
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> axis_eig(axis_cov);
      result.axis_sigma_deg = std::sqrt(std::max(axis_eig.eigenvalues()(1), 0.0)) * kRadToDeg;
      const double gamma_sigma = std::sqrt(std::max(cov(2, 2), 0.0));
      // d eps = cos(gamma) d gamma.
      result.eps_sigma_rel = std::cos(gamma) * gamma_sigma / result.eps;
      result.covariance_ok = true;

      // Predicted map error: move along each principal axis by one sigma.
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
      const MirrorBall fitted(axis, result.eps);
      double sum_sq_change = 0.0;
      // Tangent basis of the axis: any orthonormal pair perpendicular to it.
      const Eigen::Vector3d t1 = fitted.e1(), t2 = fitted.e2();
      for (int k = 0; k < 3; ++k) {
        const double sigma = std::sqrt(std::max(eig.eigenvalues()(k), 0.0));
        const Eigen::Vector3d delta = sigma * eig.eigenvectors().col(k);
        // The tangent coordinates of Ceres' SphereManifold are an orthonormal
        // basis of the tangent plane, but not necessarily (e1, e2); the change
        // of directions is rotation invariant about the axis only to first
        // order, so the largest of both in-plane assignments is used.
        double worst = 0.0;
        for (int swap = 0; swap < 2; ++swap) {
          const Eigen::Vector3d moved =
              (axis + (swap ? delta(1) * t1 + delta(0) * t2 : delta(0) * t1 + delta(1) * t2))
                  .normalized();
          const double moved_gamma = std::clamp(gamma + delta(2), 0.0, std::asin(0.999));
          worst =
              std::max(worst, MaxDirectionChange(fitted, MirrorBall(moved, std::sin(moved_gamma)),
                                                 options.rim_band_deg));
        }
        sum_sq_change += worst * worst;
      }
      result.predicted_direction_error_deg = std::sqrt(sum_sq_change) * kRadToDeg;
    }
  }
  return result;
}

}  // namespace mb
