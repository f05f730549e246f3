#include "core/frames.h"

#include <gtest/gtest.h>
#include <Eigen/Geometry>

namespace mb {
namespace {

constexpr double kRoundOff = 1e-14;  // a few ulps of unit-vector components

TEST(FramesTest, WorldFromCamMatchesDesign) {
  const Eigen::Matrix3d w = WorldFromCam();
  EXPECT_NEAR(w.determinant(), 1.0, kRoundOff);  // proper rotation
  // Camera forward (+z_cam) is world -Z; camera down (+y_cam) is world -Y.
  EXPECT_NEAR((w * Eigen::Vector3d::UnitZ() + Eigen::Vector3d::UnitZ()).norm(), 0, kRoundOff);
  EXPECT_NEAR((w * Eigen::Vector3d::UnitY() + Eigen::Vector3d::UnitY()).norm(), 0, kRoundOff);
  EXPECT_NEAR((w * Eigen::Vector3d::UnitX() - Eigen::Vector3d::UnitX()).norm(), 0, kRoundOff);
}

TEST(FramesTest, YawPitchRollAreRightHandedAboutOutputAxes) {
  // Yaw +90 about +Y takes +Z to +X.
  EXPECT_NEAR(
      (RotationFromYawPitchRoll(90, 0, 0) * Eigen::Vector3d::UnitZ() - Eigen::Vector3d::UnitX())
          .norm(),
      0, kRoundOff);
  // Pitch +90 about +X takes +Y to +Z.
  EXPECT_NEAR(
      (RotationFromYawPitchRoll(0, 90, 0) * Eigen::Vector3d::UnitY() - Eigen::Vector3d::UnitZ())
          .norm(),
      0, kRoundOff);
  // Roll +90 about +Z takes +X to +Y.
  EXPECT_NEAR(
      (RotationFromYawPitchRoll(0, 0, 90) * Eigen::Vector3d::UnitX() - Eigen::Vector3d::UnitY())
          .norm(),
      0, kRoundOff);
  const Eigen::Matrix3d r = RotationFromYawPitchRoll(12, -34, 56);
  EXPECT_NEAR((r * r.transpose() - Eigen::Matrix3d::Identity()).norm(), 0, kRoundOff);
}

TEST(FramesTest, UpVectorBecomesPlusY) {
  const Eigen::Vector3d up(0.1, 0.9, -0.3);
  const Eigen::Matrix3d r = RotationFromUp(up);
  EXPECT_NEAR((r * up.normalized() - Eigen::Vector3d::UnitY()).norm(), 0, kRoundOff);
  EXPECT_NEAR((RotationFromUp(Eigen::Vector3d::UnitY()) - Eigen::Matrix3d::Identity()).norm(), 0,
              kRoundOff);
}

}  // namespace
}  // namespace mb
