#pragma once
// The world frame of every output map, and user rotations (docs/conventions.md).
//
// World frame: right-handed, Y up, fixed to the camera:
//   X_world = x_cam, Y_world = -y_cam, Z_world = -z_cam.
// The camera looks along -Z; +Z points back at the photographer, which is what
// the centre of the ball shows; the blind cone behind the ball is around -Z
// for a ball on the optical axis. This is Debevec's angular-map convention.
//
// A user rotation R is applied on top (an active rotation of directions):
//   dir_in_output = R * world_from_cam * dir_in_cam.
// RotationFromYawPitchRoll(yaw, pitch, roll) = Ry(yaw) * Rx(pitch) * Rz(roll),
// each a right-handed rotation about the output frame's own axis (Y up, X
// right, Z back), angles in degrees.

#include <Eigen/Core>

namespace mb {

// The fixed part: world_from_cam = diag(1, -1, -1), a proper rotation.
Eigen::Matrix3d WorldFromCam();

Eigen::Matrix3d RotationFromYawPitchRoll(double yaw_deg, double pitch_deg, double roll_deg);

// The smallest rotation taking the given vector (world frame, any length) to
// +Y, so that it becomes "up" in the output maps. CHECKs a non-zero vector.
Eigen::Matrix3d RotationFromUp(const Eigen::Vector3d& up_in_world);

// The angle between two directions of any non-zero length, radians: atan2 of
// |a x b| and a . b, accurate near 0 and pi (acos of the dot product is not).
double AngleBetweenRad(const Eigen::Vector3d& a, const Eigen::Vector3d& b);

// Whether `m` is a rotation: finite, m m^T = I and det m = 1 to `tolerance`
// per element.
bool IsRotation(const Eigen::Matrix3d& m, double tolerance);

}  // namespace mb
