#include "mapgen/unwrap.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <thread>
#include <vector>

#include "core/check.h"
#include "core/error.h"
#include "core/frames.h"
#include "core/outline.h"

namespace mb {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

enum class Status : uint8_t { kValid, kRimBand, kBlindCone, kOutsidePhoto, kNoDirection };

// Everything the per-pixel loop needs, precomputed once.
class PhotoMapper {
 public:
  PhotoMapper(const Camera& camera, const MirrorBall& ball, const UnwrapOptions& options)
      : camera_(camera),
        ball_(ball),
        mapping_(options.mapping),
        cam_from_output_(WorldFromCam().transpose() * options.rotation.transpose()),
        rim_limit_rad_(ball.angular_radius_rad() + options.rim_band_deg * kDegToRad) {
    if (mapping_ == BallMapping::kOrthographic) {
      const auto ellipse = OutlineEllipse(camera, ball);
      MB_CHECK(ellipse.has_value());
      ortho_center_px_ = ellipse->center_px;
      ortho_radius_px_ = ellipse->EquivalentRadius();
    }
  }

  // The photo position showing a direction of the output frame.
  Status PhotoPixel(const Eigen::Vector3d& dir_in_output, Eigen::Vector2d* px) const {
    const Eigen::Vector3d dir_in_cam = cam_from_output_ * dir_in_output;
    if (mapping_ == BallMapping::kOrthographic) {
      const MirrorBall::DirView view = kOrthoBall.ViewDirection(dir_in_cam);
      *px = ortho_center_px_ + ortho_radius_px_ * view.disc;
      if (!camera_.Contains(*px)) return Status::kOutsidePhoto;
      return Status::kValid;
    }
    const MirrorBall::DirView view = ball_.ViewDirection(dir_in_cam);
    if (view.visibility != Visibility::kVisible) return Status::kBlindCone;
    if (!camera_.PixelFromRay(view.ray_in_cam, px) || !camera_.Contains(*px)) {
      return Status::kOutsidePhoto;
    }
    // Angle of the direction from the blind cone's axis, vs the rim band.
    const double alpha = std::atan2(dir_in_cam.cross(ball_.axis_in_cam()).norm(),
                                    dir_in_cam.dot(ball_.axis_in_cam()));
    return alpha < rim_limit_rad_ ? Status::kRimBand : Status::kValid;
  }

 private:
  inline static const MirrorBall kOrthoBall{Eigen::Vector3d::UnitZ(), 0.0};
  const Camera& camera_;
  const MirrorBall& ball_;
  BallMapping mapping_;
  Eigen::Matrix3d cam_from_output_;
  double rim_limit_rad_;
  Eigen::Vector2d ortho_center_px_ = Eigen::Vector2d::Zero();
  double ortho_radius_px_ = 0.0;
};

// Bilinear sample of the photo at a continuous position (clamped to the
// border texels), colour channels only.
void SampleBilinear(const Image& photo, int colour, const Eigen::Vector2d& px, float* out) {
  const double x = std::clamp(px.x(), 0.0, photo.width - 1.0);
  const double y = std::clamp(px.y(), 0.0, photo.height - 1.0);
  const int x0 = std::min(static_cast<int>(x), std::max(photo.width - 2, 0));
  const int y0 = std::min(static_cast<int>(y), std::max(photo.height - 2, 0));
  const int x1 = std::min(x0 + 1, photo.width - 1);
  const int y1 = std::min(y0 + 1, photo.height - 1);
  const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
  for (int c = 0; c < colour; ++c) {
    const float p00 = photo.at(x0, y0, c), p10 = photo.at(x1, y0, c);
    const float p01 = photo.at(x0, y1, c), p11 = photo.at(x1, y1, c);
    const float top = p00 + fx * (p10 - p00);
    const float bottom = p01 + fx * (p11 - p01);
    out[c] = top + fy * (bottom - top);
  }
}

void SampleNearest(const Image& photo, int colour, const Eigen::Vector2d& px, float* out) {
  const int x = std::clamp(static_cast<int>(std::lround(px.x())), 0, photo.width - 1);
  const int y = std::clamp(static_cast<int>(std::lround(px.y())), 0, photo.height - 1);
  for (int c = 0; c < colour; ++c) out[c] = photo.at(x, y, c);
}

int ColourChannels(const Image& photo) { return photo.channels >= 3 ? 3 : 1; }

}  // namespace

bool SampleFilterFromName(const std::string& name, SampleFilter* filter) {
  if (name == "nearest") {
    *filter = SampleFilter::kNearest;
  } else if (name == "bilinear") {
    *filter = SampleFilter::kBilinear;
  } else if (name == "adaptive" || name == "ewa" || name == "aa") {
    *filter = SampleFilter::kAdaptive;
  } else {
    return false;
  }
  return true;
}

std::string SampleFilterName(SampleFilter filter) {
  switch (filter) {
    case SampleFilter::kNearest:
      return "nearest";
    case SampleFilter::kBilinear:
      return "bilinear";
    case SampleFilter::kAdaptive:
      return "adaptive";
  }
  return "?";
}

std::string UnwrapOptions::ValidationError() const {
  if (!(rim_band_deg >= 0.0 && rim_band_deg <= 45.0)) {
    return "the rim band must be between 0 and 45 degrees (got " + std::to_string(rim_band_deg) +
           ")";
  }
  if (max_supersample < 1 || max_supersample > 32) {
    return "max_supersample must be between 1 and 32 (got " + std::to_string(max_supersample) + ")";
  }
  if (threads < 0) return "threads must be >= 0";
  const double det = rotation.determinant();
  if (!(std::abs(det - 1.0) < 1e-6) ||
      !((rotation * rotation.transpose() - Eigen::Matrix3d::Identity()).norm() < 1e-6)) {
    return "the output rotation is not a rotation matrix";
  }
  return "";
}

double RimBandWidthPx(const Camera& camera, const MirrorBall& ball, double rim_band_deg) {
  // The rim band is theta in [theta_b, pi/2] where the reflected angle is
  // asin(eps) + band; on the disc that is rho in [sin(theta_b), 1].
  double theta_b;
  if (!IncidenceFromReflectionAngle(ball.angular_radius_rad() + rim_band_deg * kDegToRad,
                                    ball.eps(), &theta_b)) {
    return 0.0;
  }
  const auto ellipse = OutlineEllipse(camera, ball);
  if (!ellipse) return 0.0;
  // Radial image distance between the rays at rho = sin(theta_b) and rho = 1,
  // measured in the image of the ball's disc frame along e1.
  Eigen::Vector2d inner, outer;
  if (!camera.PixelFromRay(ball.RayFromDisc({std::sin(theta_b), 0.0}), &inner) ||
      !camera.PixelFromRay(ball.RayFromDisc({1.0, 0.0}), &outer)) {
    return 0.0;
  }
  return (outer - inner).norm();
}

Image UnwrapBall(const Image& photo, const Camera& camera, const MirrorBall& ball,
                 const MapProjection& target, const UnwrapOptions& options, UnwrapStats* stats) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  if (photo.empty()) throw InputError("the photo has no pixels");
  MB_CHECK_EQ(photo.width, camera.width());
  MB_CHECK_EQ(photo.height, camera.height());
  const int colour = ColourChannels(photo);
  const int alpha_channel = colour;
  const int channels = colour + 1 + (options.density_channel ? 1 : 0);
  Image out(target.width(), target.height(), channels, Encoding::kLinear);
  const PhotoMapper mapper(camera, ball, options);

  // Per-row accumulators (solid angle by status), summed in row order at the
  // end so that the statistics are deterministic too.
  std::vector<std::array<double, 5>> row_solid_angle(out.height);
  std::vector<int> row_max_k(out.height, 0);

  auto do_row = [&](int y) {
    std::array<double, 5> solid{};
    int max_k = 0;
    std::vector<float> sample(colour), sum(colour);
    for (int x = 0; x < out.width; ++x) {
      float* o = &out.pixels[out.index(x, y)];
      const Eigen::Vector2d map_px(x, y);
      Eigen::Vector3d dir;
      if (!target.DirFromPixel(map_px, &dir)) continue;  // all zero
      Eigen::Vector2d photo_px;
      const Status status = mapper.PhotoPixel(dir, &photo_px);

      // Central differences over one output pixel, for the footprint (photo
      // px per map px) and the pixel's solid angle.
      Eigen::Vector2d j_cols[2] = {Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero()};
      Eigen::Vector3d d_cols[2] = {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
      const bool need_jacobian =
          options.filter == SampleFilter::kAdaptive || options.density_channel;
      for (int axis = 0; axis < 2; ++axis) {
        const Eigen::Vector2d step = axis == 0 ? Eigen::Vector2d(0.5, 0) : Eigen::Vector2d(0, 0.5);
        Eigen::Vector3d dir_a, dir_b;
        const bool has_a = target.DirFromPixel(map_px + step, &dir_a);
        const bool has_b = target.DirFromPixel(map_px - step, &dir_b);
        if (!has_a && !has_b) continue;
        const Eigen::Vector3d da = has_a ? dir_a : dir;
        const Eigen::Vector3d db = has_b ? dir_b : dir;
        const double scale = (has_a && has_b) ? 1.0 : 2.0;
        d_cols[axis] = scale * (da - db);
        if (!need_jacobian || (status != Status::kValid && status != Status::kRimBand)) continue;
        Eigen::Vector2d pa = photo_px, pb = photo_px;
        const Status sa = has_a ? mapper.PhotoPixel(da, &pa) : Status::kNoDirection;
        const Status sb = has_b ? mapper.PhotoPixel(db, &pb) : Status::kNoDirection;
        const bool ok_a = sa == Status::kValid || sa == Status::kRimBand;
        const bool ok_b = sb == Status::kValid || sb == Status::kRimBand;
        if (ok_a && ok_b) {
          j_cols[axis] = pa - pb;
        } else if (ok_a) {
          j_cols[axis] = 2.0 * (pa - photo_px);
        } else if (ok_b) {
          j_cols[axis] = 2.0 * (photo_px - pb);
        }
      }
      const double pixel_solid_angle = d_cols[0].cross(d_cols[1]).norm();
      solid[static_cast<int>(status)] += pixel_solid_angle;
      if (status != Status::kValid && status != Status::kRimBand) continue;

      switch (options.filter) {
        case SampleFilter::kNearest:
          SampleNearest(photo, colour, photo_px, o);
          break;
        case SampleFilter::kBilinear:
          SampleBilinear(photo, colour, photo_px, o);
          break;
        case SampleFilter::kAdaptive: {
          const int ku =
              std::clamp(static_cast<int>(std::ceil(j_cols[0].norm())), 1, options.max_supersample);
          const int kv =
              std::clamp(static_cast<int>(std::ceil(j_cols[1].norm())), 1, options.max_supersample);
          max_k = std::max({max_k, ku, kv});
          if (ku == 1 && kv == 1) {
            SampleBilinear(photo, colour, photo_px, o);
            break;
          }
          std::fill(sum.begin(), sum.end(), 0.0f);
          for (int j = 0; j < kv; ++j) {
            const double v = (j + 0.5) / kv - 0.5;
            for (int i = 0; i < ku; ++i) {
              const double u = (i + 0.5) / ku - 0.5;
              SampleBilinear(photo, colour, photo_px + u * j_cols[0] + v * j_cols[1],
                             sample.data());
              for (int c = 0; c < colour; ++c) sum[c] += sample[c];
            }
          }
          const float inv = 1.0f / static_cast<float>(ku * kv);
          for (int c = 0; c < colour; ++c) o[c] = sum[c] * inv;
          break;
        }
      }
      o[alpha_channel] = status == Status::kValid ? 1.0f : 0.0f;
      if (options.density_channel) {
        const double photo_area =
            std::abs(j_cols[0].x() * j_cols[1].y() - j_cols[0].y() * j_cols[1].x());
        o[alpha_channel + 1] =
            pixel_solid_angle > 0 ? static_cast<float>(photo_area / pixel_solid_angle) : 0.0f;
      }
    }
    row_solid_angle[y] = solid;
    row_max_k[y] = max_k;
  };

  int threads =
      options.threads > 0 ? options.threads : static_cast<int>(std::thread::hardware_concurrency());
  threads = std::clamp(threads, 1, 64);
  std::atomic<int> next_row{0};
  auto worker = [&]() {
    for (int y = next_row++; y < out.height; y = next_row++) do_row(y);
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(worker);
  worker();
  for (auto& th : pool) th.join();

  if (stats) {
    std::array<double, 5> total{};
    for (const auto& row : row_solid_angle)
      for (int i = 0; i < 5; ++i) total[i] += row[i];
    const double sphere = total[0] + total[1] + total[2] + total[3];
    *stats = UnwrapStats{};
    if (sphere > 0) {
      stats->valid_fraction = total[static_cast<int>(Status::kValid)] / sphere;
      stats->rim_band_fraction = total[static_cast<int>(Status::kRimBand)] / sphere;
      stats->blind_cone_fraction = total[static_cast<int>(Status::kBlindCone)] / sphere;
      stats->outside_photo_fraction = total[static_cast<int>(Status::kOutsidePhoto)] / sphere;
    }
    stats->max_supersample_used = *std::max_element(row_max_k.begin(), row_max_k.end());
    stats->rim_band_px = options.mapping == BallMapping::kFiniteDistance
                             ? RimBandWidthPx(camera, ball, options.rim_band_deg)
                             : 0.0;
  }
  return out;
}

}  // namespace mb
