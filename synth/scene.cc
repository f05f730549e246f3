#include "synth/scene.h"

#include <cmath>
#include <sstream>

#include <Eigen/Geometry>
#include <Eigen/LU>

#include "core/check.h"
#include "core/error.h"
#include "core/frames.h"
#include "core/mirror_ball.h"

namespace mb::synth {
namespace {

// How far a given rotation matrix may be from orthonormal: loose enough for
// matrices typed with 7 digits, tight enough to catch a scale or a shear.
constexpr double kRotationTolerance = 1e-6;
// Focal lengths above this many image widths (a field of view under 0.06
// deg) are taken for a mistake (e.g. millimetres times 1000).
constexpr double kMaxFocalOverSize = 1000.0;

std::string Num(double v) {
  std::ostringstream os;
  os.precision(10);
  os << v;
  return os.str();
}

std::string Vec(const Eigen::Vector3d& v) {
  return "(" + Num(v.x()) + ", " + Num(v.y()) + ", " + Num(v.z()) + ")";
}

[[noreturn]] void Fail(const std::string& field, const std::string& problem) {
  throw InputError(field + ": " + problem);
}

bool Finite(const Eigen::Vector3d& v) { return v.allFinite(); }

void CheckRgb(const Eigen::Vector3d& rgb, const std::string& field) {
  if (!Finite(rgb) || (rgb.array() < 0.0).any()) {
    Fail(field, "radiance must be finite and >= 0 (got " + Vec(rgb) + ")");
  }
}

void ValidateImageAndCamera(const Scene& scene) {
  const int w = scene.image.width_px, h = scene.image.height_px;
  if (w <= 0 || h <= 0) {
    Fail("image",
         "size must be positive (got " + std::to_string(w) + " x " + std::to_string(h) + ")");
  }
  if (w > kMaxImageSide || h > kMaxImageSide ||
      static_cast<double>(w) * h / 1e6 > kMaxImageMegapixels) {
    Fail("image", "size " + std::to_string(w) + " x " + std::to_string(h) +
                      " is absurd (limits: " + std::to_string(kMaxImageSide) + " px a side, " +
                      Num(kMaxImageMegapixels) + " megapixels)");
  }
  const Intrinsics& c = scene.camera;
  const std::string error =
      Camera::ValidationError(w, h, c.fx_px, c.fy_px, c.cx_px, c.cy_px, c.distortion);
  if (!error.empty()) Fail("camera", error);
  const double max_focal = kMaxFocalOverSize * std::max(w, h);
  if (c.fx_px > max_focal || c.fy_px > max_focal) {
    Fail("camera", "focal length " + Num(std::max(c.fx_px, c.fy_px)) + " px is absurd for a " +
                       std::to_string(w) + " x " + std::to_string(h) + " image (more than " +
                       Num(kMaxFocalOverSize) + " image sides)");
  }
  const double max_offset = 100.0 * std::max(w, h);
  if (std::abs(c.cx_px) > max_offset || std::abs(c.cy_px) > max_offset) {
    Fail("camera", "principal point (" + Num(c.cx_px) + ", " + Num(c.cy_px) +
                       ") is absurdly far from the image");
  }
  // Every sample position (up to one pixel beyond the border, where the
  // renderer's footprint estimates look) must have a unique ray.
  const Camera camera = MakeCamera(scene);
  if (!camera.has_distortion()) return;
  auto check = [&](double x, double y) {
    Eigen::Vector3d ray;
    if (!camera.RayFromPixel(Eigen::Vector2d(x, y), &ray)) {
      Fail("camera.distortion",
           "the lens model folds over inside the image: pixel (" + Num(x) + ", " + Num(y) +
               ") has no unique ray; the coefficients do not describe this image");
    }
  };
  for (int x = -1; x <= w; ++x) {
    check(x, -1);
    check(x, h);
  }
  for (int y = -1; y <= h; ++y) {
    check(-1, y);
    check(w, y);
  }
}

// The ball's image must be at least this big (radius, px): a smaller one
// cannot be rendered, found or unwrapped.
constexpr double kMinBallImageRadiusPx = 0.5;

void ValidateBall(const Scene& scene) {
  const BallSpec& ball = scene.ball;
  const std::string error = BallGeometryError(ball);
  if (!error.empty()) throw InputError(error);
  const Eigen::Vector3d& c = ball.center_in_cam;
  const double eps = ball.radius / c.norm();
  const double radius_px =
      std::min(scene.camera.fx_px, scene.camera.fy_px) * eps / std::sqrt((1.0 - eps) * (1.0 + eps));
  if (!(radius_px >= kMinBallImageRadiusPx)) {
    Fail("ball.center_in_cam", "the ball is too far to be seen: its image would be " +
                                   Num(radius_px) + " px in radius (at least " +
                                   Num(kMinBallImageRadiusPx) + " px)");
  }
  // Completely outside the frame? The outline points, the image of the
  // centre, or the ball covering the whole frame (seen from a corner).
  const BallTruth truth = ComputeBallTruth(scene);
  const Camera camera = MakeCamera(scene);
  if (truth.center_px && camera.Contains(*truth.center_px)) return;
  Eigen::Vector2d lo(INFINITY, INFINITY), hi(-INFINITY, -INFINITY);
  for (const auto& p : truth.outline_points_px) {
    if (!p) continue;
    if (camera.Contains(*p)) return;
    lo = lo.cwiseMin(*p);
    hi = hi.cwiseMax(*p);
  }
  const double w = scene.image.width_px, h = scene.image.height_px;
  for (const Eigen::Vector2d& corner :
       {Eigen::Vector2d(-0.5, -0.5), Eigen::Vector2d(w - 0.5, -0.5), Eigen::Vector2d(-0.5, h - 0.5),
        Eigen::Vector2d(w - 0.5, h - 0.5)}) {
    Eigen::Vector3d ray;
    if (!camera.RayFromPixel(corner, &ray)) continue;
    const double along = ray.dot(c);
    if (along > 0.0 && ray.cross(c).norm() < ball.radius) return;
  }
  std::string where = "its outline cannot be projected with this lens";
  if (lo.allFinite()) {
    where = "its outline spans x in [" + Num(lo.x()) + ", " + Num(hi.x()) + "], y in [" +
            Num(lo.y()) + ", " + Num(hi.y()) + "] px";
  }
  Fail("ball.center_in_cam", "the ball is completely outside the " +
                                 std::to_string(scene.image.width_px) + " x " +
                                 std::to_string(scene.image.height_px) + " frame (" + where + ")");
}

void ValidateReflectance(const ReflectanceSpec& r) {
  if (r.model == ReflectanceModel::kConstant) {
    if (!std::isfinite(r.value) || r.value < 0.0 || r.value > 1.0) {
      Fail("ball.reflectance.value", "must be in [0, 1] (got " + Num(r.value) + ")");
    }
  } else {
    if (!std::isfinite(r.n) || r.n <= 0.0) {
      Fail("ball.reflectance.n", "must be positive (got " + Num(r.n) + ")");
    }
    if (!std::isfinite(r.k) || r.k < 0.0) {
      Fail("ball.reflectance.k", "must be >= 0 (got " + Num(r.k) + ")");
    }
  }
}

void ValidateEnv(const EnvSpec& env) {
  if (!std::isfinite(env.scale) || env.scale < 0.0) {
    Fail("env.scale", "must be finite and >= 0 (got " + Num(env.scale) + ")");
  }
  switch (env.source) {
    case EnvSource::kFile:
      if (env.file.empty()) Fail("env.file", "is empty");
      break;
    case EnvSource::kConstant:
      CheckRgb(env.constant_rgb, "env.value");
      break;
    case EnvSource::kDirection:
      break;
    case EnvSource::kChecker: {
      const CheckerParams& p = env.checker;
      const double cells = 180.0 / p.cell_deg;
      if (!std::isfinite(p.cell_deg) || p.cell_deg <= 0.0 || p.cell_deg > 90.0 ||
          std::abs(cells - std::round(cells)) > 1e-9 * cells) {
        Fail("env.cell_deg",
             "must divide 180 degrees into a whole number of cells (got " + Num(p.cell_deg) + ")");
      }
      if (!std::isfinite(p.line_deg) || p.line_deg < 0.0 || p.line_deg >= p.cell_deg) {
        Fail("env.line_deg", "must be in [0, cell_deg) (got " + Num(p.line_deg) + ")");
      }
      CheckRgb(p.rgb_a, "env.color_a");
      CheckRgb(p.rgb_b, "env.color_b");
      CheckRgb(p.line_rgb, "env.line_color");
      break;
    }
    case EnvSource::kSky: {
      const SkyParams& p = env.sky;
      CheckRgb(p.zenith_rgb, "env.zenith");
      CheckRgb(p.horizon_rgb, "env.horizon");
      CheckRgb(p.ground_rgb, "env.ground");
      CheckRgb(p.sun_rgb, "env.sun_radiance");
      if (!Finite(p.sun_dir_in_env) || !(p.sun_dir_in_env.norm() > 0.0)) {
        Fail("env.sun_direction", "must be a finite, non-zero vector");
      }
      if (!std::isfinite(p.sun_diameter_deg) || p.sun_diameter_deg <= 0.0 ||
          p.sun_diameter_deg > 20.0) {
        Fail("env.sun_diameter_deg", "must be in (0, 20] (got " + Num(p.sun_diameter_deg) + ")");
      }
      break;
    }
  }
  const EnvRotation& rot = env.rotation;
  if (rot.from_yaw_pitch_roll) {
    if (!std::isfinite(rot.yaw_deg) || !std::isfinite(rot.pitch_deg) ||
        !std::isfinite(rot.roll_deg)) {
      Fail("env.rotation", "yaw, pitch and roll must be finite");
    }
  } else {
    const Eigen::Matrix3d& m = rot.matrix;
    if (!m.allFinite() ||
        (m * m.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() >
            kRotationTolerance ||
        std::abs(m.determinant() - 1.0) > kRotationTolerance) {
      Fail("env.rotation.env_from_world",
           "is not a rotation matrix (orthonormal with determinant +1, to 1e-6)");
    }
  }
}

void ValidateSensor(const SensorSpec& s) {
  if (s.exposure_times_s.empty()) Fail("sensor.exposure_times_s", "is empty");
  if (static_cast<int>(s.exposure_times_s.size()) > kMaxExposures) {
    Fail("sensor.exposure_times_s", "has " + std::to_string(s.exposure_times_s.size()) +
                                        " entries, more than " + std::to_string(kMaxExposures));
  }
  for (double t : s.exposure_times_s) {
    if (!std::isfinite(t) || t <= 0.0) {
      Fail("sensor.exposure_times_s",
           "every exposure time must be positive (got " + Num(t) + " s)");
    }
  }
  if (!std::isfinite(s.gain) || s.gain <= 0.0) {
    Fail("sensor.gain", "must be positive (got " + Num(s.gain) + ")");
  }
  const ResponseSpec& r = s.response;
  if (r.kind == ResponseKind::kGamma && (!std::isfinite(r.gamma) || r.gamma <= 0.0)) {
    Fail("sensor.response.gamma", "must be positive (got " + Num(r.gamma) + ")");
  }
  if (r.kind == ResponseKind::kTable) {
    if (r.table.size() < 2 || r.table.size() > 65536) {
      Fail("sensor.response.table",
           "needs 2 to 65536 values (got " + std::to_string(r.table.size()) + ")");
    }
    for (size_t i = 0; i < r.table.size(); ++i) {
      const double v = r.table[i];
      if (!std::isfinite(v) || v < 0.0 || v > 1.0) {
        Fail("sensor.response.table",
             "value " + std::to_string(i) + " (" + Num(v) + ") is not in [0, 1]");
      }
      if (i > 0 && v < r.table[i - 1]) {
        Fail("sensor.response.table",
             "must be non-decreasing (value " + std::to_string(i) + " is below the one before)");
      }
    }
  }
  if (!std::isfinite(s.noise.photons_at_full_scale) || s.noise.photons_at_full_scale < 0.0) {
    Fail("sensor.noise.photons_at_full_scale", "must be >= 0 (0 = no shot noise)");
  }
  if (!std::isfinite(s.noise.read_sigma) || s.noise.read_sigma < 0.0) {
    Fail("sensor.noise.read_sigma", "must be >= 0");
  }
  if (s.bits != 0 && s.bits != 8 && s.bits != 16 && s.bits != 32) {
    Fail("sensor.bits", "must be 8, 16 or 32 (got " + std::to_string(s.bits) + ")");
  }
  if (s.jpeg_quality < 1 || s.jpeg_quality > 100) {
    Fail("sensor.jpeg_quality", "must be in [1, 100] (got " + std::to_string(s.jpeg_quality) + ")");
  }
  if (!s.frame_offsets_px.empty()) {
    if (s.frame_offsets_px.size() != s.exposure_times_s.size()) {
      Fail("sensor.frame_offsets_px", "needs one [dx, dy] per exposure time (got " +
                                          std::to_string(s.frame_offsets_px.size()) + " for " +
                                          std::to_string(s.exposure_times_s.size()) +
                                          " exposures)");
    }
    for (const Eigen::Vector2d& d : s.frame_offsets_px) {
      if (!d.allFinite() || d.cwiseAbs().maxCoeff() > kMaxFrameOffsetPx) {
        Fail("sensor.frame_offsets_px", "offsets must be finite and at most " +
                                            Num(kMaxFrameOffsetPx) + " px (got [" + Num(d.x()) +
                                            ", " + Num(d.y()) + "])");
      }
    }
  }
}

}  // namespace

std::string BallGeometryError(const BallSpec& ball) {
  if (!Finite(ball.center_in_cam)) return "ball.center_in_cam: must be finite";
  if (!std::isfinite(ball.radius) || ball.radius <= 0.0) {
    return "ball.radius: must be positive and finite (got " + Num(ball.radius) + ")";
  }
  const Eigen::Vector3d& c = ball.center_in_cam;
  // The norm of c / radius overflows less often than |c| itself, but
  // [1e308, 0, 1e308] overflows both: such a ball is absurdly far.
  const double distance_over_radius = (c / ball.radius).norm();
  const double eps = 1.0 / distance_over_radius;
  if (!std::isfinite(distance_over_radius) || eps < MirrorBall::kMinInputEps) {
    return "ball.center_in_cam: the ball is absurdly far: " + Num(distance_over_radius) +
           " radii from the camera (at most " + Num(1.0 / MirrorBall::kMinInputEps) + ")";
  }
  if (distance_over_radius <= 1.0) {
    return "ball.center_in_cam: the camera is inside the ball (distance " + Num(c.norm()) +
           " <= radius " + Num(ball.radius) + ")";
  }
  if (eps > MirrorBall::kMaxEps) {
    return "ball.center_in_cam: the camera is (almost) touching the ball: radius / distance = " +
           Num(eps) + " > " + Num(MirrorBall::kMaxEps);
  }
  if (c.z() <= 0.0) {
    return "ball.center_in_cam: the ball is behind the camera (z = " + Num(c.z()) +
           " <= 0; the camera looks along +z)";
  }
  if (c.z() <= ball.radius) {
    return "ball.center_in_cam: the ball reaches behind the camera (z = " + Num(c.z()) +
           " <= radius " + Num(ball.radius) + "), so its image is unbounded";
  }
  return "";
}

Eigen::Matrix3d EnvRotation::EnvFromWorld() const {
  if (from_yaw_pitch_roll) return RotationFromYawPitchRoll(yaw_deg, pitch_deg, roll_deg);
  return matrix;
}

void ValidateScene(const Scene& scene) {
  ValidateImageAndCamera(scene);
  ValidateReflectance(scene.reflectance);
  ValidateEnv(scene.env);
  if (scene.background.kind == BackgroundKind::kConstant) {
    CheckRgb(scene.background.rgb, "background.value");
  }
  if (scene.background.kind == BackgroundKind::kImage && scene.background.file.empty()) {
    Fail("background.file", "is empty");
  }
  ValidateSensor(scene.sensor);
  if (!scene.sensor.frame_offsets_px.empty() && scene.background.kind == BackgroundKind::kImage) {
    Fail("sensor.frame_offsets_px",
         "cannot move the frames over an image background (it is fixed to the pixel grid); use "
         "the env or a constant background");
  }
  if (scene.render.supersample < 1 || scene.render.supersample > kMaxSupersample) {
    Fail("render.supersample", "must be in [1, " + std::to_string(kMaxSupersample) + "] (got " +
                                   std::to_string(scene.render.supersample) + ")");
  }
  ValidateBall(scene);  // last: it needs a valid camera
}

Camera MakeCamera(const Scene& scene) {
  const Intrinsics& c = scene.camera;
  return Camera(scene.image.width_px, scene.image.height_px, c.fx_px, c.fy_px, c.cx_px, c.cy_px,
                c.distortion);
}

Eigen::Vector2d FrameOffsetPx(const SensorSpec& sensor, int frame_index) {
  if (sensor.frame_offsets_px.empty()) return Eigen::Vector2d::Zero();
  MB_CHECK_GE(frame_index, 0);
  MB_CHECK_LT(frame_index, static_cast<int>(sensor.frame_offsets_px.size()));
  return sensor.frame_offsets_px[frame_index];
}

Scene SceneOfFrame(const Scene& scene, int frame_index) {
  MB_CHECK_GE(frame_index, 0);
  MB_CHECK_LT(frame_index, static_cast<int>(scene.sensor.exposure_times_s.size()));
  Scene s = scene;
  const Eigen::Vector2d d = FrameOffsetPx(scene.sensor, frame_index);
  s.camera.cx_px += d.x();
  s.camera.cy_px += d.y();
  s.sensor.exposure_times_s = {scene.sensor.exposure_times_s[frame_index]};
  s.sensor.frame_offsets_px.clear();
  return s;
}

double FocalFromHorizontalFov(int width_px, double hfov_deg) {
  MB_CHECK_GT(hfov_deg, 0.0);
  MB_CHECK_LT(hfov_deg, 180.0);
  return 0.5 * width_px / std::tan(0.5 * hfov_deg * M_PI / 180.0);
}

Eigen::Vector3d BallCenterFromPixel(const Scene& scene, const Eigen::Vector2d& center_px,
                                    double distance_over_radius, double radius) {
  ValidateImageAndCamera(scene);
  if (!center_px.allFinite()) Fail("ball.center_px", "must be finite");
  if (!std::isfinite(distance_over_radius) || distance_over_radius <= 1.0) {
    Fail("ball.distance_over_radius", "must be above 1 (the camera must be outside the ball; got " +
                                          Num(distance_over_radius) + ")");
  }
  if (distance_over_radius * MirrorBall::kMinInputEps > 1.0) {
    Fail("ball.distance_over_radius", "is absurdly far (" + Num(distance_over_radius) +
                                          " radii; at most " + Num(1.0 / MirrorBall::kMinInputEps) +
                                          ")");
  }
  if (!std::isfinite(radius) || radius <= 0.0) {
    Fail("ball.radius", "must be positive and finite (got " + Num(radius) + ")");
  }
  Eigen::Vector3d ray;
  if (!MakeCamera(scene).RayFromPixel(center_px, &ray)) {
    Fail("ball.center_px", "pixel (" + Num(center_px.x()) + ", " + Num(center_px.y()) +
                               ") has no ray under this lens model");
  }
  return ray * (distance_over_radius * radius);
}

BallTruth ComputeBallTruth(const Scene& scene, int num_outline_points) {
  MB_CHECK_GE(num_outline_points, 0);
  const Eigen::Vector3d& c = scene.ball.center_in_cam;
  const double r = scene.ball.radius;
  const double distance = c.norm();
  MB_CHECK_GT(distance, r);
  BallTruth t;
  t.eps = r / distance;
  t.distance_over_radius = distance / r;
  t.axis_in_cam = c / distance;
  const double cos_beta = std::sqrt((1.0 - t.eps) * (1.0 + t.eps));
  t.angular_radius_deg = std::atan2(t.eps, cos_beta) * 180.0 / M_PI;
  const Camera camera = MakeCamera(scene);
  Eigen::Vector2d px;
  if (camera.PixelFromRay(c, &px)) t.center_px = px;
  if (!camera.has_distortion() && t.eps <= MirrorBall::kMaxEps) {
    t.outline_ellipse = OutlineEllipse(camera, MirrorBall::FromCenter(c, r));
  }
  // A basis about the axis: e1 is +x_cam made perpendicular to the axis (or
  // +y_cam when the axis is along x), e2 = axis x e1 (towards +y_cam).
  const Eigen::Vector3d& a = t.axis_in_cam;
  Eigen::Vector3d e1 = Eigen::Vector3d::UnitX() - a.x() * a;
  if (e1.norm() < 1e-6) e1 = Eigen::Vector3d::UnitY() - a.y() * a;
  e1.normalize();
  const Eigen::Vector3d e2 = a.cross(e1);
  t.outline_points_px.reserve(num_outline_points);
  for (int k = 0; k < num_outline_points; ++k) {
    const double phi = 2.0 * M_PI * k / num_outline_points;
    const Eigen::Vector3d ray = cos_beta * a + t.eps * (std::cos(phi) * e1 + std::sin(phi) * e2);
    if (camera.PixelFromRay(ray, &px)) {
      t.outline_points_px.emplace_back(px);
    } else {
      t.outline_points_px.emplace_back(std::nullopt);
    }
  }
  return t;
}

}  // namespace mb::synth
