#include "fuzz/fuzz_targets.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calibrate/calibration.h"
#include "capture/detect.h"
#include "core/camera.h"
#include "core/check.h"
#include "core/error.h"
#include "core/frames.h"
#include "core/image_io.h"
#include "core/mirror_ball.h"
#include "core/outline.h"
#include "synth/scene.h"

namespace mb::fuzz {
namespace {

// Round trips of a map whose inverse is well conditioned: the solvers stop at
// 1e-13 .. 1e-15 in their own variables (Camera::kUndistortTolerance,
// MirrorBall::kIncidenceTolerance), so 1e-9 rad (0.2 milliarcseconds) is
// rounding with a wide margin, and far below anything that matters.
constexpr double kRoundTripRad = 1e-9;
// Pixel round trips: 1e-13 in normalised units times the focal length (up to
// 1e5 px here) with a margin.
constexpr double kUndistortRel = 1e-11;
// Rays are compared where the inverse is conditioned: inside this fraction
// of the fold-over radius, and away from the rim of the ball's disc.
constexpr double kFoldOverMargin = 0.8;
constexpr double kMaxDiscRadius = 0.999;

// Reads numbers from the fuzzer's bytes (zeros once they run out), so that
// every byte string is a valid set of parameters.
class Bytes {
 public:
  Bytes(const std::uint8_t* data, std::size_t size) : data_(data), size_(size) {}
  // In [0, 1].
  double Unit() {
    std::uint32_t v = 0;
    for (int i = 0; i < 4; ++i) v = (v << 8) | (pos_ < size_ ? data_[pos_++] : 0);
    return v / 4294967295.0;
  }
  double Range(double lo, double hi) { return lo + (hi - lo) * Unit(); }
  // Log-uniform in [lo, hi], lo > 0.
  double LogRange(double lo, double hi) {
    // exp(log(hi)) can round above hi (0.999 -> 0.99900000000000155).
    return std::clamp(std::exp(std::log(lo) + (std::log(hi) - std::log(lo)) * Unit()), lo, hi);
  }
  bool Bool() { return Unit() >= 0.5; }
  Eigen::Vector3d UnitVector() {
    const double z = Range(-1, 1), phi = Range(0, 2 * M_PI), r = std::sqrt(1 - z * z);
    return Eigen::Vector3d(r * std::cos(phi), r * std::sin(phi), z);
  }

 private:
  const std::uint8_t* data_;
  std::size_t size_;
  std::size_t pos_ = 0;
};

double Angle(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

bool Finite(const Eigen::Vector3d& v) { return v.allFinite(); }

// The file each image input is written to, removed when the process ends.
class TempImageFile {
 public:
  TempImageFile() {
    const char* dir = std::getenv("TMPDIR");
    // No extension: OpenImageIO tries every reader on the content.
    path_ =
        std::string(dir && *dir ? dir : "/tmp") + "/mb_fuzz_image_" + std::to_string(::getpid());
  }
  ~TempImageFile() { std::remove(path_.c_str()); }
  TempImageFile(const TempImageFile&) = delete;
  TempImageFile& operator=(const TempImageFile&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

void CheckBall(const Camera& camera, const MirrorBall& ball, Bytes& in) {
  const double eps = ball.eps();
  // 1-D relation: theta -> alpha -> theta is well conditioned (|d theta /
  // d alpha| <= 1: the slope of 2 theta - asin(eps sin theta) is in [1, 2]).
  const double theta = in.Range(0, M_PI / 2);
  const double alpha = ReflectionAngleFromIncidence(theta, eps);
  MB_CHECK(std::isfinite(alpha));
  double theta_back = -1;
  MB_CHECK(IncidenceFromReflectionAngle(alpha, eps, &theta_back) ||
           alpha < ball.angular_radius_rad() + kRoundTripRad);
  if (theta_back >= 0) MB_CHECK_LT(std::abs(theta_back - theta), kRoundTripRad);

  // Backward then forward: a view ray that hits the ball, its reflection,
  // and the view ray that sees that reflection again.
  const Eigen::Vector3d ray = in.UnitVector();
  const MirrorBall::RayHit hit = ball.ReflectRay(ray);
  if (hit.hits_ball) {
    MB_CHECK(Finite(hit.dir_in_cam));
    MB_CHECK_LT(std::abs(hit.dir_in_cam.norm() - 1.0), 1e-12);
    MB_CHECK_LE(hit.disc.norm(), 1.0 + 1e-12);
    const MirrorBall::DirView view = ball.ViewDirection(hit.dir_in_cam);
    if (view.visibility == Visibility::kVisible) {
      MB_CHECK(Finite(view.ray_in_cam));
      MB_CHECK_LT(Angle(view.ray_in_cam, ray), kRoundTripRad);
    } else {  // only at the rim: the reflection grazes the blind cone
      MB_CHECK_GT(hit.theta_rad, M_PI / 2 - 1e-6);
    }
  }

  // Disc -> direction -> disc, away from the rim (where the disc coordinate
  // of a direction is ill-conditioned).
  const double q_radius = in.Range(0, kMaxDiscRadius), q_phi = in.Range(0, 2 * M_PI);
  const Eigen::Vector2d q(q_radius * std::cos(q_phi), q_radius * std::sin(q_phi));
  const Eigen::Vector3d dir = ball.DirFromDisc(q);
  MB_CHECK(Finite(dir));
  MB_CHECK(Finite(ball.RayFromDisc(q)));
  const MirrorBall::DirView from_disc = ball.ViewDirection(dir);
  MB_CHECK(from_disc.visibility == Visibility::kVisible);
  // d q / d alpha = cos(theta) / (2 - eps cos(theta) / cos(beta)): q is
  // determined to (1e-15 / |d alpha / d q|), with |d alpha / d q| >= 1 / cos(theta).
  MB_CHECK_LT((from_disc.disc - q).norm(), 1e-9);

  // A random direction: visible or in the blind cone, never NaN.
  const Eigen::Vector3d d = in.UnitVector();
  const MirrorBall::DirView v = ball.ViewDirection(d);
  if (v.visibility == Visibility::kVisible) {
    MB_CHECK(Finite(v.ray_in_cam));
    MB_CHECK(std::isfinite(v.theta_rad));
  } else {
    MB_CHECK_LE(Angle(d, ball.axis_in_cam()), ball.angular_radius_rad() + kRoundTripRad);
  }

  const std::optional<Ellipse> e = OutlineEllipse(camera, ball);
  if (e) {
    MB_CHECK(e->center_px.allFinite());
    MB_CHECK(std::isfinite(e->semi_major_px) && std::isfinite(e->semi_minor_px));
    MB_CHECK_GE(e->semi_major_px, e->semi_minor_px);
    MB_CHECK_GT(e->semi_minor_px, 0.0);
  }
}

void CheckCamera(const Camera& camera, Bytes& in) {
  // Ray -> pixel -> ray, inside the conditioned part of the lens model.
  const double r = in.Range(0, 1) * std::min(2.0, kFoldOverMargin * camera.max_normalized_radius());
  const double phi = in.Range(0, 2 * M_PI);
  const Eigen::Vector3d ray(r * std::cos(phi), r * std::sin(phi), 1.0);
  Eigen::Vector2d px;
  MB_CHECK(camera.PixelFromRay(ray, &px));
  MB_CHECK(px.allFinite());
  Eigen::Vector3d back;
  MB_CHECK(camera.RayFromPixel(px, &back));
  MB_CHECK_LT(Angle(back, ray), kRoundTripRad);

  // Pixel -> ray -> pixel, anywhere it is defined.
  const Eigen::Vector2d p(in.Range(-camera.width(), 2.0 * camera.width()),
                          in.Range(-camera.height(), 2.0 * camera.height()));
  Eigen::Vector3d through;
  if (camera.RayFromPixel(p, &through)) {
    MB_CHECK(Finite(through));
    Eigen::Vector2d again;
    MB_CHECK(camera.PixelFromRay(through, &again));
    MB_CHECK_LT((again - p).norm(), kUndistortRel * std::max(camera.fx(), camera.fy()) + 1e-9);
  }
}

}  // namespace

int FuzzImageDetect(const std::uint8_t* data, std::size_t size) {
  static const TempImageFile file;
  const std::string& path = file.path();
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  ReadOptions read;
  // Keeps each input fast (a textured 0.1 MP image takes ~0.5 s in a release build,
  // ~20 s instrumented); the limit itself is tested.
  read.max_megapixels = 0.1;
  try {
    const LoadedImage photo = ReadPhoto(path, read);
    const Image& image = photo.image;
    MB_CHECK_EQ(image.channels, 3);
    MB_CHECK_EQ(image.pixels.size(), static_cast<size_t>(image.width) * image.height * 3);
    for (float v : image.pixels) MB_CHECK(std::isfinite(v) && v >= 0.0f);
    DetectOptions options;
    options.max_balls = 2;
    const DetectResult result = DetectBalls(image, options);
    for (const DetectedBall& b : result.balls) {
      MB_CHECK(b.ellipse.center_px.allFinite());
      MB_CHECK(std::isfinite(b.ellipse.semi_major_px) && std::isfinite(b.ellipse.semi_minor_px));
      MB_CHECK(std::isfinite(b.confidence));
    }
  } catch (const InputError&) {
    // Bad input, reported as such.
  }
  return 0;
}

int FuzzJson(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const Calibration c = CalibrationFromJson(text, "fuzz");
    MB_CHECK(!c.balls.empty());
    const std::string written = CalibrationToJson(c);
    const Calibration back = CalibrationFromJson(written, "round trip");  // must not throw
    MB_CHECK_EQ(CalibrationToJson(back), written);
    for (const BallCalibration& b : c.balls) {
      const std::optional<Ellipse> e = OutlineEllipse(c.camera, b.ball());
      if (e) MB_CHECK(e->center_px.allFinite() && std::isfinite(e->semi_minor_px));
    }
  } catch (const InputError&) {
  }
  try {
    const synth::Scene scene = synth::SceneFromJsonText(text, "fuzz");
    synth::ValidateScene(scene);
    const std::string written = synth::SceneToJsonText(scene);
    const synth::Scene back = synth::SceneFromJsonText(written, "round trip");  // must not throw
    MB_CHECK_EQ(synth::SceneToJsonText(back), written);
    const synth::BallTruth truth = synth::ComputeBallTruth(scene, 8);
    MB_CHECK(std::isfinite(truth.eps) && truth.axis_in_cam.allFinite());
  } catch (const InputError&) {
  }
  return 0;
}

int FuzzGeometry(const std::uint8_t* data, std::size_t size) {
  Bytes in(data, size);
  const int width = static_cast<int>(in.Range(2, 8192));
  const int height = static_cast<int>(in.Range(2, 8192));
  const double f = in.LogRange(0.05, 20.0) * width;
  const double aspect = in.Bool() ? 1.0 : in.Range(0.9, 1.1);
  const double cx = in.Range(-0.5, 1.5) * width, cy = in.Range(-0.5, 1.5) * height;
  std::array<double, 5> dist{0, 0, 0, 0, 0};
  if (in.Bool()) {
    dist = {in.Range(-0.5, 0.5), in.Range(-0.2, 0.2), in.Range(-0.01, 0.01), in.Range(-0.01, 0.01),
            in.Range(-0.1, 0.1)};
  }
  if (!Camera::ValidationError(width, height, f, f * aspect, cx, cy, dist).empty()) return 0;
  const Camera camera(width, height, f, f * aspect, cx, cy, dist);
  CheckCamera(camera, in);

  // eps from the orthographic limit to the camera nearly touching the ball,
  // log-uniform so that tiny values (near-orthographic) are well covered.
  const double eps = in.Bool() ? 0.0 : in.LogRange(1e-9, MirrorBall::kMaxEps);
  // The ball in front of the camera (calibrations require axis z > 0), from
  // nearly on the optical axis to 89 degrees off it.
  Eigen::Vector3d axis = in.UnitVector();
  axis.z() = std::max(std::abs(axis.z()), 0.02);
  if (in.Bool()) axis = Eigen::Vector3d(axis.x() * 1e-3, axis.y() * 1e-3, 1.0);
  axis.normalize();
  const MirrorBall ball(axis, eps);
  CheckBall(camera, ball, in);

  // Output rotations are rotations.
  const Eigen::Matrix3d r =
      RotationFromYawPitchRoll(in.Range(-720, 720), in.Range(-720, 720), in.Range(-720, 720));
  MB_CHECK_LT((r * r.transpose() - Eigen::Matrix3d::Identity()).norm(), 1e-12);
  const Eigen::Vector3d up = in.UnitVector();
  const Eigen::Matrix3d u = RotationFromUp(up);
  MB_CHECK_LT((u * up - Eigen::Vector3d::UnitY()).norm(), 1e-12);
  return 0;
}

}  // namespace mb::fuzz
