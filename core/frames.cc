#include "core/frames.h"

#include <cmath>

#include <Eigen/Geometry>

#include "core/check.h"
#include "core/math_util.h"

namespace mb {

Eigen::Matrix3d WorldFromCam() { return Eigen::Vector3d(1.0, -1.0, -1.0).asDiagonal(); }

Eigen::Matrix3d RotationFromYawPitchRoll(double yaw_deg, double pitch_deg, double roll_deg) {
  return (Eigen::AngleAxisd(yaw_deg * kDegToRad, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(pitch_deg * kDegToRad, Eigen::Vector3d::UnitX()) *
          Eigen::AngleAxisd(roll_deg * kDegToRad, Eigen::Vector3d::UnitZ()))
      .toRotationMatrix();
}

Eigen::Matrix3d RotationFromUp(const Eigen::Vector3d& up_in_world) {
  MB_CHECK_GT(up_in_world.norm(), 0.0);
  return Eigen::Quaterniond::FromTwoVectors(up_in_world.normalized(), Eigen::Vector3d::UnitY())
      .toRotationMatrix();
}

double AngleBetweenRad(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

bool IsRotation(const Eigen::Matrix3d& m, double tolerance) {
  return m.allFinite() &&
         (m * m.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() <= tolerance &&
         std::abs(m.determinant() - 1.0) <= tolerance;
}

}  // namespace mb
