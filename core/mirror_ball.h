#pragma once
// A mirror ball seen by a pinhole camera at finite distance (docs/conventions.md, mirror geometry).
//
// The ball has centre C in the camera frame and radius r. Only directions
// matter for the maps, and they depend on two things: the unit axis
// a = C / |C| (camera frame) and eps = r / |C| = sin(angular radius of the
// ball). eps = 0 is the orthographic limit, exactly, with no special case;
// eps -> 1 is the camera touching the ball. A metric radius only turns eps into
// a distance and is kept by the callers that have one.
//
// Everything is rotationally symmetric about a. For a view ray at angle beta
// from a (azimuth phi about a), the incidence angle theta at the hit point
// satisfies sin(beta) = eps sin(theta) and the reflected ray leaves at
//     alpha = pi - 2 theta + beta = pi - 2 theta + asin(eps sin theta)
// from +a, with the same azimuth phi. theta in [0, pi/2] is the natural
// parameter: theta = 0 is the centre of the ball's image (reflects straight
// back at the camera, alpha = pi), theta = pi/2 the rim (grazing, alpha =
// asin(eps), the half-angle of the blind cone around +a behind the ball).
//
// Disc coordinates: q = sin(theta) (cos phi, sin phi) in the unit disc, where
// phi is measured in the frame (e1, e2) obtained by the smallest rotation that
// takes the camera's z axis to a (so e1 ~ image x, e2 ~ image y). For eps = 0,
// q is the position on the image of an orthographic camera looking along a,
// in units of the ball's image radius: the ideal sphere map.
//
// Precision: theta is computed with atan2 (never asin near 1), beta from
// |u x a| (never acos near 1), eps is used directly (never D and r), and the
// forward map's 1-D solve is Newton's method safeguarded by bisection,
// converged to kIncidenceTolerance.

#include <cmath>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace mb {

// 1-D relations in a plane through the axis. Angles in radians.
double ReflectionAngleFromIncidence(double theta_rad, double eps);
double ViewAngleFromIncidence(double theta_rad, double eps);

// The incidence angle theta in [0, pi/2] whose reflection leaves at alpha from
// +a, i.e. the root of 2 theta - asin(eps sin theta) = pi - alpha. Returns false
// in the blind cone (alpha < asin(eps)). `iterations`, if given, receives the
// number of Newton steps taken.
bool IncidenceFromReflectionAngle(double alpha_rad, double eps, double* theta_rad,
                                  int* iterations = nullptr);

// Whether a world direction can be seen in the ball.
enum class Visibility {
  kVisible,    // reflected by the ball towards the camera
  kBlindCone,  // hidden behind the ball: alpha < asin(eps)
};

class MirrorBall {
 public:
  static constexpr double kIncidenceTolerance = 1e-15;  // radians, on theta
  static constexpr double kMaxEps = 0.999;
  // The smallest eps input may give (a ball a million radii away, a 25 mm
  // ball at 25 km): below it a ball is taken for a mistake (a centre of
  // 1e300) rather than a telephoto. eps = 0 itself is the orthographic
  // mapping, which code asks for explicitly, never input.
  static constexpr double kMinInputEps = 1e-6;
  // A direction this far (radians) inside the blind cone is still the rim:
  // the round-off of the angle alpha computed from a unit vector.
  static constexpr double kRimRoundOffRad = 4e-16 * M_PI;

  // axis_in_cam is normalised here; eps in [0, kMaxEps]. CHECKs: callers
  // validate user input first.
  MirrorBall(const Eigen::Vector3d& axis_in_cam, double eps);
  // From a ball centre in the camera frame and a radius (same unit). The
  // camera must be outside the ball.
  static MirrorBall FromCenter(const Eigen::Vector3d& center_in_cam, double radius);

  const Eigen::Vector3d& axis_in_cam() const { return axis_; }
  double eps() const { return eps_; }
  // The angular radius of the ball seen from the camera, which is also the
  // half-angle of the blind cone behind it: asin(eps).
  double angular_radius_rad() const { return angular_radius_; }
  const Eigen::Vector3d& e1() const { return e1_; }
  const Eigen::Vector3d& e2() const { return e2_; }

  // Backward map: a view ray (camera frame, any length) to the reflected
  // world direction (camera frame, unit).
  struct RayHit {
    bool hits_ball = false;
    double theta_rad = 0.0;  // incidence angle, valid when hits_ball
    Eigen::Vector3d dir_in_cam = Eigen::Vector3d::Zero();
    Eigen::Vector2d disc = Eigen::Vector2d::Zero();
  };
  RayHit ReflectRay(const Eigen::Vector3d& ray_in_cam) const;

  // Forward map: a world direction (camera frame, any length) to the view ray
  // (camera frame, unit) that sees it in the ball.
  struct DirView {
    Visibility visibility = Visibility::kBlindCone;
    double theta_rad = 0.0;  // valid when visible
    Eigen::Vector3d ray_in_cam = Eigen::Vector3d::Zero();
    Eigen::Vector2d disc = Eigen::Vector2d::Zero();
  };
  DirView ViewDirection(const Eigen::Vector3d& dir_in_cam) const;

  // Disc coordinates (see above). |disc| <= 1 (clamped).
  Eigen::Vector3d DirFromDisc(const Eigen::Vector2d& disc) const;
  Eigen::Vector3d RayFromDisc(const Eigen::Vector2d& disc) const;

 private:
  Eigen::Vector3d axis_;
  Eigen::Vector3d e1_;
  Eigen::Vector3d e2_;
  double eps_;
  double angular_radius_;

  // The unit vector perpendicular to the axis in the direction of v's
  // perpendicular part, or e1 when v is (anti)parallel to the axis.
  Eigen::Vector3d PerpendicularUnit(const Eigen::Vector3d& v, double* sin_angle) const;
};

}  // namespace mb
