#include "mapgen/unwrap.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <optional>
#include <sstream>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#endif

#include "core/check.h"
#include "core/error.h"
#include "core/frames.h"
#include "core/math_util.h"
#include "core/outline.h"
#include "core/parallel.h"
#include "mapgen/forward_map.h"

namespace mb {
namespace {

constexpr double kPi = 3.14159265358979323846;  // as mapgen/projection.cc

// Per-pixel classes; the first five are accumulated by solid angle.
enum class Status : uint8_t { kValid, kRimBand, kBlindCone, kOutsidePhoto, kMasked, kNoDirection };
constexpr int kNumCounted = 5;

bool HasPhotoPosition(Status s) { return s == Status::kValid || s == Status::kRimBand; }

// Direction in the output frame -> photo position, precomputed once.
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
    } else {
      table_.emplace(camera, ball);
    }
  }

  Status PhotoPixel(const Eigen::Vector3d& dir_in_output, Eigen::Vector2d* px) const {
    const Eigen::Vector3d dir_in_cam = cam_from_output_ * dir_in_output;
    if (mapping_ == BallMapping::kOrthographic) {
      const MirrorBall::DirView view = kOrthoBall.ViewDirection(dir_in_cam);
      *px = ortho_center_px_ + ortho_radius_px_ * view.disc;
      return camera_.Contains(*px) ? Status::kValid : Status::kOutsidePhoto;
    }
    double alpha;
    if (!table_->PhotoPixel(dir_in_cam, px, &alpha)) {
      return alpha < ball_.angular_radius_rad() ? Status::kBlindCone : Status::kOutsidePhoto;
    }
    if (!camera_.Contains(*px)) return Status::kOutsidePhoto;
    return alpha < rim_limit_rad_ ? Status::kRimBand : Status::kValid;
  }

 private:
  inline static const MirrorBall kOrthoBall{Eigen::Vector3d::UnitZ(), 0.0};
  const Camera& camera_;
  const MirrorBall& ball_;
  BallMapping mapping_;
  Eigen::Matrix3d cam_from_output_;
  double rim_limit_rad_;
  std::optional<ForwardMapTable> table_;
  Eigen::Vector2d ortho_center_px_ = Eigen::Vector2d::Zero();
  double ortho_radius_px_ = 0.0;
};

// Directions of the map at positions (x0 + i, y), for x0 and y on the
// half-pixel lattice. For a lat-long the trigonometry is separable and
// tabulated once per column and row (the same expressions as
// LatLongProjection::DirFromPixel, so the same bits); other projections are
// asked pixel by pixel.
class DirectionSource {
 public:
  explicit DirectionSource(const MapProjection& target) : target_(target) {
    const auto* latlong = dynamic_cast<const LatLongProjection*>(&target);
    if (!latlong) return;
    latlong_ = true;
    const int w = target.width(), h = target.height();
    // Index k of the half-pixel lattice is the position k / 2 - 1/2.
    col_sin_.resize(2 * w + 1);
    col_cos_.resize(2 * w + 1);
    for (int k = 0; k <= 2 * w; ++k) {
      const double x = 0.5 * k - 0.5;
      const double lon_rad = -2.0 * kPi * (x / (w - 1) - 0.5);
      col_sin_[k] = std::sin(lon_rad);
      col_cos_[k] = std::cos(lon_rad);
    }
    row_sin_.resize(2 * h + 1);
    row_cos_.resize(2 * h + 1);
    for (int k = 0; k <= 2 * h; ++k) {
      const double y = 0.5 * k - 0.5;
      const double lat_rad = -kPi * (y / (h - 1) - 0.5);
      row_sin_[k] = std::sin(lat_rad);
      row_cos_[k] = std::cos(lat_rad);
    }
  }

  bool latlong() const { return latlong_; }

  // has[i] = false where the map holds no direction.
  void Row(double x0, double y, int n, Eigen::Vector3d* dirs, std::uint8_t* has) const {
    if (latlong_) {
      const int ky = static_cast<int>(std::lround(2.0 * y + 1.0));
      const int kx0 = static_cast<int>(std::lround(2.0 * x0 + 1.0));
      const double sin_lat = row_sin_[ky], cos_lat = row_cos_[ky];
      for (int i = 0; i < n; ++i) {
        const int kx = kx0 + 2 * i;
        dirs[i] = Eigen::Vector3d(col_sin_[kx] * cos_lat, sin_lat, col_cos_[kx] * cos_lat);
        has[i] = 1;
      }
      return;
    }
    for (int i = 0; i < n; ++i) has[i] = target_.DirFromPixel({x0 + i, y}, &dirs[i]) ? 1 : 0;
  }

 private:
  const MapProjection& target_;
  bool latlong_ = false;
  std::vector<double> col_sin_, col_cos_, row_sin_, row_cos_;
};

// One row of mapping samples at positions (x0 + i, y).
struct SampleRow {
  std::vector<Eigen::Vector3d> dir;
  std::vector<std::uint8_t> has_dir;
  std::vector<Eigen::Vector2d> px;
  std::vector<Status> status;

  void Fill(const DirectionSource& dirs, const PhotoMapper& mapper, double x0, double y, int n,
            bool map) {
    dir.resize(n);
    has_dir.resize(n);
    px.resize(n);
    status.assign(n, Status::kNoDirection);
    dirs.Row(x0, y, n, dir.data(), has_dir.data());
    if (!map) return;
    for (int i = 0; i < n; ++i) {
      if (has_dir[i]) status[i] = mapper.PhotoPixel(dir[i], &px[i]);
    }
  }
};

// Bilinear sample of the photo at a continuous position (clamped to the
// border texels), colour channels only.
inline void SampleBilinear(const Image& photo, int colour, const Eigen::Vector2d& px, float* out) {
  const double x = std::fmin(std::fmax(px.x(), 0.0), photo.width - 1.0);  // NaN -> 0
  const double y = std::fmin(std::fmax(px.y(), 0.0), photo.height - 1.0);
  const int x0 = std::min(static_cast<int>(x), std::max(photo.width - 2, 0));
  const int y0 = std::min(static_cast<int>(y), std::max(photo.height - 2, 0));
  const int dx = x0 + 1 < photo.width ? photo.channels : 0;
  const size_t dy = y0 + 1 < photo.height ? static_cast<size_t>(photo.width) * photo.channels : 0;
  const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
  const float* p = photo.pixels.data() + photo.index(x0, y0);
  for (int c = 0; c < colour; ++c) {
    const float p00 = p[c], p10 = p[c + dx];
    const float p01 = p[c + dy], p11 = p[c + dy + dx];
    const float top = p00 + fx * (p10 - p00);
    const float bottom = p01 + fx * (p11 - p01);
    out[c] = top + fy * (bottom - top);
  }
}

inline void SampleNearest(const Image& photo, int colour, const Eigen::Vector2d& px, float* out) {
  const int x = std::clamp(static_cast<int>(std::lround(px.x())), 0, photo.width - 1);
  const int y = std::clamp(static_cast<int>(std::lround(px.y())), 0, photo.height - 1);
  const float* p = photo.pixels.data() + photo.index(x, y);
  for (int c = 0; c < colour; ++c) out[c] = p[c];
}

// Weighted sums over the valid taps of a footprint (photo mask given).
struct MaskedSum {
  float colour[3] = {0.0f, 0.0f, 0.0f};
  float valid = 0.0f;    // total weight of valid (ok or clipped) taps
  float clipped = 0.0f;  // weight of clipped taps
};

inline void AddTap(const Image& photo, const std::uint8_t* mask, int colour, int x, int y,
                   float weight, MaskedSum* sum) {
  if (weight <= 0.0f) return;
  const size_t i = static_cast<size_t>(y) * photo.width + x;
  const std::uint8_t m = mask[i];
  if (m == kPhotoMaskInvalid) return;
  const float* p = photo.pixels.data() + i * photo.channels;
  for (int c = 0; c < colour; ++c) sum->colour[c] += weight * p[c];
  sum->valid += weight;
  if (m == kPhotoMaskClipped) sum->clipped += weight;
}

inline void AccumulateBilinearMasked(const Image& photo, const std::uint8_t* mask, int colour,
                                     const Eigen::Vector2d& px, MaskedSum* sum) {
  const double x = std::fmin(std::fmax(px.x(), 0.0), photo.width - 1.0);  // NaN -> 0
  const double y = std::fmin(std::fmax(px.y(), 0.0), photo.height - 1.0);
  const int x0 = std::min(static_cast<int>(x), std::max(photo.width - 2, 0));
  const int y0 = std::min(static_cast<int>(y), std::max(photo.height - 2, 0));
  const int x1 = std::min(x0 + 1, photo.width - 1);
  const int y1 = std::min(y0 + 1, photo.height - 1);
  const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
  AddTap(photo, mask, colour, x0, y0, (1.0f - fx) * (1.0f - fy), sum);
  AddTap(photo, mask, colour, x1, y0, fx * (1.0f - fy), sum);
  AddTap(photo, mask, colour, x0, y1, (1.0f - fx) * fy, sum);
  AddTap(photo, mask, colour, x1, y1, fx * fy, sum);
}

int ColourChannels(const Image& photo) { return photo.channels >= 3 ? 3 : 1; }

// A zeroed image. Large maps are tens of megabytes: allocated with 4 KB pages
// each page fault costs more than resampling the pixels on it (measured on a
// virtual machine: 33 MB took 100 ms of page faults), so on Linux the buffer is
// advised for transparent huge pages before it is touched.
Image ZeroImage(int width, int height, int channels) {
  Image image;
  image.width = width;
  image.height = height;
  image.channels = channels;
  image.encoding = Encoding::kLinear;
  const size_t n = static_cast<size_t>(width) * height * channels;
  image.pixels.reserve(n);
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  constexpr uintptr_t kPage = 4096;
  const auto begin = reinterpret_cast<uintptr_t>(image.pixels.data());
  const uintptr_t first = (begin + kPage - 1) & ~(kPage - 1);
  const uintptr_t last = (begin + n * sizeof(float)) & ~(kPage - 1);
  // Advice only: failure (no THP support) changes nothing but the speed.
  if (last > first) madvise(reinterpret_cast<void*>(first), last - first, MADV_HUGEPAGE);
#endif
  image.pixels.resize(n, 0.0f);
  return image;
}

// Blur every bilinear sample of the photo carries, as 12 x its variance in
// px^2 (12 x the variance of a box of width w is w^2): the photo pixel's own
// box (1/12: the sensor integrates over the pixel) and the bilinear tent
// (1/6). The adaptive filter's box over the footprint is shrunk by it, so that
// the total filter has the second moment of a box over the texel's footprint,
// the mean radiance the texel stands for; below sqrt(3) px a single bilinear
// sample is already as wide.
constexpr double kSampleBlurVariance12 = 12.0 * (1.0 / 12.0 + 1.0 / 6.0);

// The photo rows a sample at the centre of pixel x will read, fetched ahead:
// consecutive map pixels jump between photo rows tens of kilobytes apart, and
// their positions are known a row in advance.
constexpr int kPrefetchDistance = 8;  // map pixels
inline void PrefetchPhoto(const Image& photo, const SampleRow& row, int x) {
#if defined(__GNUC__)
  if (x >= static_cast<int>(row.status.size()) || !HasPhotoPosition(row.status[x])) return;
  if (photo.height < 2) return;
  const int px = std::clamp(static_cast<int>(row.px[x].x()), 0, photo.width - 1);
  const int py = std::clamp(static_cast<int>(row.px[x].y()), 0, photo.height - 2);
  const float* p = photo.pixels.data() + photo.index(px, py);
  __builtin_prefetch(p);
  __builtin_prefetch(p + static_cast<size_t>(photo.width) * photo.channels);
#else
  (void)photo;
  (void)row;
  (void)x;
#endif
}

// Rows per block handed to a worker: consecutive rows share the mapping at
// their common edge.
constexpr int kRowsPerBlock = 16;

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
  // Named as the command line names them (unwrap, batch).
  if (!(rim_band_deg >= 0.0 && rim_band_deg <= 45.0)) {
    std::ostringstream os;
    os << "--rim-band-deg must be between 0 and 45 degrees (got " << rim_band_deg << ")";
    return os.str();
  }
  if (max_supersample < 1 || max_supersample > 32) {
    return "max_supersample must be between 1 and 32 (got " + std::to_string(max_supersample) + ")";
  }
  if (threads < 0) return "--threads must be >= 0 (got " + std::to_string(threads) + ")";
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

namespace {

double AngleBetween(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

// Predicted direction error (radians) of the view ray at incidence theta (in
// the meridian of e1), or infinity when a moved ball misses the ray.
double PredictedErrorRad(const MirrorBall& ball, double theta, double axis_sigma_rad,
                         double eps_sigma_rel) {
  const Eigen::Vector3d ray = ball.RayFromDisc({std::sin(theta), 0.0});
  const MirrorBall::RayHit nominal = ball.ReflectRay(ray);
  if (!nominal.hits_ball) return INFINITY;
  auto change = [&](const MirrorBall& moved) {
    const MirrorBall::RayHit hit = moved.ReflectRay(ray);
    return hit.hits_ball ? AngleBetween(hit.dir_in_cam, nominal.dir_in_cam) : INFINITY;
  };
  double eps_change = 0.0;
  if (eps_sigma_rel > 0.0) {
    for (double sign : {-1.0, 1.0}) {
      const double eps =
          std::clamp(ball.eps() * (1.0 + sign * eps_sigma_rel), 0.0, MirrorBall::kMaxEps);
      eps_change = std::max(eps_change, change(MirrorBall(ball.axis_in_cam(), eps)));
    }
  }
  double axis_change = 0.0;
  if (axis_sigma_rad > 0.0) {
    const double s = std::tan(axis_sigma_rad);
    for (const Eigen::Vector3d& t : {ball.e1(), Eigen::Vector3d(-ball.e1()), ball.e2()}) {
      axis_change = std::max(
          axis_change, change(MirrorBall((ball.axis_in_cam() + s * t).normalized(), ball.eps())));
    }
  }
  return std::hypot(eps_change, axis_change);
}

// The band (degrees beyond the blind cone) of a rim at incidence theta_b.
double BandDegFromIncidence(const MirrorBall& ball, double theta_b) {
  return (ReflectionAngleFromIncidence(theta_b, ball.eps()) - ball.angular_radius_rad()) /
         kDegToRad;
}

}  // namespace

RimBandChoice RimBandFromFit(const Camera& camera, const MirrorBall& ball, double axis_sigma_deg,
                             double eps_sigma_rel, const RimBandRule& rule) {
  MB_CHECK(rule.floor_deg >= 0.0 && rule.floor_deg <= 45.0);
  MB_CHECK(rule.floor_px >= 0.0);
  MB_CHECK(rule.max_error_deg > 0.0);
  constexpr double kMaxBandDeg = 45.0;
  RimBandChoice choice;
  // floor_px: RimBandWidthPx grows monotonically with the band; bisect.
  if (rule.floor_px > 0.0) {
    double lo = 0.0, hi = kMaxBandDeg;
    if (RimBandWidthPx(camera, ball, hi) <= rule.floor_px) {
      lo = hi;
    } else {
      for (int i = 0; i < 60; ++i) {
        const double mid = 0.5 * (lo + hi);
        (RimBandWidthPx(camera, ball, mid) < rule.floor_px ? lo : hi) = mid;
      }
    }
    choice.floor_px_deg = hi;
  }
  // Uncertainty: scan theta from the centre outwards for the first incidence
  // where the predicted error exceeds the threshold.
  const double axis_sigma_rad = std::max(axis_sigma_deg, 0.0) * kDegToRad;
  const double eps_sigma = std::max(eps_sigma_rel, 0.0);
  if (axis_sigma_rad > 0.0 || eps_sigma > 0.0) {
    choice.center_error_deg = PredictedErrorRad(ball, 0.0, axis_sigma_rad, eps_sigma) / kDegToRad;
    const double threshold_rad = rule.max_error_deg * kDegToRad;
    constexpr int kSteps = 2000;
    double theta_b = M_PI_2;
    for (int i = 0; i <= kSteps; ++i) {
      const double theta = M_PI_2 * i / kSteps;
      if (PredictedErrorRad(ball, theta, axis_sigma_rad, eps_sigma) > threshold_rad) {
        theta_b = theta;
        break;
      }
    }
    choice.uncertainty_deg = std::min(BandDegFromIncidence(ball, theta_b), kMaxBandDeg);
  }
  choice.band_deg = rule.floor_deg;
  choice.reason = "the floor (--rim-band-deg)";
  if (choice.floor_px_deg > choice.band_deg) {
    choice.band_deg = choice.floor_px_deg;
    std::ostringstream os;
    os << "the outermost " << rule.floor_px << " px of the ball's image";
    choice.reason = os.str();
  }
  if (choice.uncertainty_deg > choice.band_deg) {
    choice.band_deg = choice.uncertainty_deg;
    std::ostringstream os;
    os << "the fit's uncertainty (predicted direction error above " << rule.max_error_deg << " deg";
    if (choice.center_error_deg > rule.max_error_deg) os << " even at the ball's centre";
    os << ")";
    choice.reason = os.str();
  }
  choice.band_deg = std::min(choice.band_deg, kMaxBandDeg);
  choice.band_px = RimBandWidthPx(camera, ball, choice.band_deg);
  return choice;
}

namespace {

// Samples of one map row y: centres (x, y), vertical edges (x - 1/2, y) for
// x in [0, W], and horizontal edges (x, y -+ 1/2) above and below.
struct Rows {
  SampleRow centre, vertical, above, below;
};

// A pixel edge's sample for the differences over texel (x, y): the shared
// one of a row, except where the edge lies on another piece of the map (a
// cube face's last row or column, whose outer edge belongs to the next
// cell): there the texel's own face is continued beyond its edge.
struct EdgeSample {
  bool has_dir = false;
  const Eigen::Vector3d* dir = nullptr;  // the shared sample's, or own_dir
  const Eigen::Vector2d* px = nullptr;   // likewise; set where status has a position
  Status status = Status::kNoDirection;
  Eigen::Vector3d own_dir;
  Eigen::Vector2d own_px;
};

struct EdgeSampler {
  const MapProjection& target;
  const PhotoMapper& mapper;
  bool need_jacobian;
  int piece;  // the map's piece size (cube faces), 0 for one piece

  // Only a texel's +x and +y edges can lie on another piece: texel k N - 1's
  // edge at k N - 1/2 belongs to the piece of texel k N (not at the image's
  // outer edge, which belongs to the outermost piece).
  bool Crosses(int t, int size) const { return piece > 0 && (t + 1) % piece == 0 && t + 1 < size; }

  void Sample(const SampleRow& row, int i, bool other_piece, double ex, double ey, int x, int y,
              EdgeSample* e) const {
    if (other_piece) {
      e->has_dir = target.DirFromPixelOnPieceOf({ex, ey}, Eigen::Vector2d(x, y), &e->own_dir);
      e->dir = &e->own_dir;
      e->px = &e->own_px;
      if (e->has_dir && need_jacobian) e->status = mapper.PhotoPixel(e->own_dir, &e->own_px);
      return;
    }
    e->has_dir = row.has_dir[i];
    if (!e->has_dir) return;
    e->dir = &row.dir[i];
    e->status = row.status[i];
    if (HasPhotoPosition(e->status)) e->px = &row.px[i];
  }

  // Central differences over texel (x, y) of a width x height map, along x
  // and y: of the direction (d_cols, for the texel's solid angle) and, where
  // the texel has a photo position, of the photo position (j_cols, the
  // footprint in photo px per map px); one-sided, doubled, where an edge has
  // no direction.
  void Differences(const Rows& r, int x, int y, int width, int height, const Eigen::Vector3d& dir,
                   Status status, const Eigen::Vector2d& photo_px, Eigen::Vector2d j_cols[2],
                   Eigen::Vector3d d_cols[2]) const {
    for (int axis = 0; axis < 2; ++axis) {
      const SampleRow& plus = axis == 0 ? r.vertical : r.below;
      const SampleRow& minus = axis == 0 ? r.vertical : r.above;
      const int ia = axis == 0 ? x + 1 : x, ib = x;
      const bool plus_crosses = axis == 0 ? Crosses(x, width) : Crosses(y, height);
      EdgeSample a, b;
      Sample(plus, ia, plus_crosses, axis == 0 ? x + 0.5 : x, axis == 0 ? y : y + 0.5, x, y, &a);
      Sample(minus, ib, false, axis == 0 ? x - 0.5 : x, axis == 0 ? y : y - 0.5, x, y, &b);
      if (!a.has_dir && !b.has_dir) continue;
      const Eigen::Vector3d& da = a.has_dir ? *a.dir : dir;
      const Eigen::Vector3d& db = b.has_dir ? *b.dir : dir;
      const double scale = (a.has_dir && b.has_dir) ? 1.0 : 2.0;
      d_cols[axis] = scale * (da - db);
      if (!need_jacobian || !HasPhotoPosition(status)) continue;
      const bool ok_a = a.has_dir && HasPhotoPosition(a.status);
      const bool ok_b = b.has_dir && HasPhotoPosition(b.status);
      if (ok_a && ok_b) {
        j_cols[axis] = *a.px - *b.px;
      } else if (ok_a) {
        j_cols[axis] = 2.0 * (*a.px - photo_px);
      } else if (ok_b) {
        j_cols[axis] = 2.0 * (photo_px - *b.px);
      }
    }
  }
};

// The box sampled along each footprint axis, shrunk so that with the blur
// already in the samples it has the footprint's second moment, and the
// sub-samples along each (at most max_supersample).
void FootprintBox(const Eigen::Vector2d j_cols[2], int max_supersample, Eigen::Vector2d box[2],
                  int* ku, int* kv) {
  for (int axis = 0; axis < 2; ++axis) {
    const double length = j_cols[axis].norm();
    const double shrunk = std::sqrt(std::max(length * length - kSampleBlurVariance12, 0.0));
    if (length > 0.0) box[axis] = (shrunk / length) * j_cols[axis];
  }
  *ku = std::clamp(static_cast<int>(std::ceil(box[0].norm())), 1, max_supersample);
  *kv = std::clamp(static_cast<int>(std::ceil(box[1].norm())), 1, max_supersample);
}

// The fractions of the sphere by status, from the rows' solid angles summed
// in row order (deterministic), and the largest supersampling.
UnwrapStats FinishStats(const std::vector<std::array<double, kNumCounted + 1>>& row_solid_angle,
                        const std::vector<int>& row_max_k) {
  std::array<double, kNumCounted + 1> total{};
  for (const auto& row : row_solid_angle)
    for (int i = 0; i <= kNumCounted; ++i) total[i] += row[i];
  double sphere = 0.0;
  for (int i = 0; i < kNumCounted; ++i) sphere += total[i];
  UnwrapStats stats;
  if (sphere > 0) {
    stats.valid_fraction = total[static_cast<int>(Status::kValid)] / sphere;
    stats.rim_band_fraction = total[static_cast<int>(Status::kRimBand)] / sphere;
    stats.blind_cone_fraction = total[static_cast<int>(Status::kBlindCone)] / sphere;
    stats.outside_photo_fraction = total[static_cast<int>(Status::kOutsidePhoto)] / sphere;
    stats.masked_fraction = total[static_cast<int>(Status::kMasked)] / sphere;
    stats.clipped_fraction = total[kNumCounted] / sphere;
  }
  stats.max_supersample_used = *std::max_element(row_max_k.begin(), row_max_k.end());
  return stats;
}

// Checks the photo mask against the photo; the mask (or null) and whether
// any pixel is clipped (then the maps get a `clipped` channel).
const std::uint8_t* CheckedPhotoMask(const Image& photo, const UnwrapOptions& options,
                                     bool* any_clipped) {
  *any_clipped = false;
  if (!options.photo_mask) return nullptr;
  const std::vector<std::uint8_t>& m = *options.photo_mask;
  const size_t expected = static_cast<size_t>(photo.width) * photo.height;
  if (m.size() != expected) {
    throw InputError("the photo mask has " + std::to_string(m.size()) + " values, the photo " +
                     std::to_string(photo.width) + " x " + std::to_string(photo.height) +
                     " pixels");
  }
  const std::uint8_t max_value = *std::max_element(m.begin(), m.end());
  if (max_value > kPhotoMaskInvalid) {
    throw InputError("the photo mask holds " + std::to_string(max_value) +
                     " (0 ok, 1 clipped, 2 invalid)");
  }
  *any_clipped = std::find(m.begin(), m.end(), kPhotoMaskClipped) != m.end();
  return m.data();
}

// The channels of a map: colour (3, or 1 for a grey photo), alpha, and on
// request the density D and the clipped share (-1 when absent).
struct MapChannels {
  int colour = 3;
  int alpha = 3;
  int density = -1;
  int clipped = -1;
  int count = 4;
  MapChannels(const Image& photo, bool density_channel, bool any_clipped)
      : colour(ColourChannels(photo)),
        alpha(colour),
        density(density_channel ? colour + 1 : -1),
        clipped(any_clipped ? colour + 1 + (density_channel ? 1 : 0) : -1),
        count(colour + 1 + (density_channel ? 1 : 0) + (any_clipped ? 1 : 0)) {}
  std::vector<std::string> Names() const {
    std::vector<std::string> names =
        colour == 3 ? std::vector<std::string>{"R", "G", "B"} : std::vector<std::string>{"Y"};
    names.push_back("A");
    if (density >= 0) names.push_back("D");
    if (clipped >= 0) names.push_back("clipped");
    return names;
  }
};

// The filtered sample of the photo at `photo_px` into o[0..colour): nearest,
// bilinear, or the mean of ku x kv bilinear taps over the footprint box;
// with a mask, only its valid taps count (no valid tap: *status becomes
// kMasked, colour 0). Returns the clipped share of the taps.
float SampleFootprint(const Image& photo, const std::uint8_t* mask, int colour, SampleFilter filter,
                      const Eigen::Vector2d& photo_px, const Eigen::Vector2d box[2], int ku, int kv,
                      float* o, Status* status_io) {
  Status& status = *status_io;
  float sample[3], sum[3];
  float clipped_share = 0.0f;
  if (!mask) {
    if (filter == SampleFilter::kNearest) {
      SampleNearest(photo, colour, photo_px, o);
    } else if (ku == 1 && kv == 1) {
      SampleBilinear(photo, colour, photo_px, o);
    } else {
      std::fill(sum, sum + colour, 0.0f);
      for (int j = 0; j < kv; ++j) {
        const double v = (j + 0.5) / kv - 0.5;
        const Eigen::Vector2d row_px = photo_px + v * box[1];
        for (int i = 0; i < ku; ++i) {
          const double u = (i + 0.5) / ku - 0.5;
          SampleBilinear(photo, colour, row_px + u * box[0], sample);
          for (int c = 0; c < colour; ++c) sum[c] += sample[c];
        }
      }
      const float inv = 1.0f / static_cast<float>(ku * kv);
      for (int c = 0; c < colour; ++c) o[c] = sum[c] * inv;
    }
  } else {
    MaskedSum acc;
    if (filter == SampleFilter::kNearest) {
      const int px = std::clamp(static_cast<int>(std::lround(photo_px.x())), 0, photo.width - 1);
      const int py = std::clamp(static_cast<int>(std::lround(photo_px.y())), 0, photo.height - 1);
      AddTap(photo, mask, colour, px, py, 1.0f, &acc);
    } else {
      for (int j = 0; j < kv; ++j) {
        const double v = (j + 0.5) / kv - 0.5;
        const Eigen::Vector2d row_px = photo_px + v * box[1];
        for (int i = 0; i < ku; ++i) {
          const double u = (i + 0.5) / ku - 0.5;
          // A single sample sits at the centre (u = v = 0): the bilinear
          // path of the unmasked filters.
          AccumulateBilinearMasked(photo, mask, colour, row_px + u * box[0], &acc);
        }
      }
    }
    if (acc.valid > 0.0f) {
      const float inv = 1.0f / acc.valid;
      for (int c = 0; c < colour; ++c) o[c] = acc.colour[c] * inv;
      clipped_share = acc.clipped * inv;
    } else if (status == Status::kValid) {
      status = Status::kMasked;  // colour stays 0
    }
  }
  return clipped_share;
}

}  // namespace

Image UnwrapBall(const Image& photo, const Camera& camera, const MirrorBall& ball,
                 const MapProjection& target, const UnwrapOptions& options, UnwrapStats* stats) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  if (photo.empty()) throw InputError("the photo has no pixels");
  if (static_cast<std::int64_t>(target.width()) * target.height() > kMaxUnwrapMapPixels) {
    throw InputError("a " + std::to_string(target.width()) + " x " +
                     std::to_string(target.height()) + " map is larger than the limit of " +
                     std::to_string(kMaxUnwrapMapPixels) + " pixels");
  }
  MB_CHECK_EQ(photo.width, camera.width());
  MB_CHECK_EQ(photo.height, camera.height());
  bool any_clipped = false;
  const std::uint8_t* mask = CheckedPhotoMask(photo, options, &any_clipped);
  const MapChannels ch(photo, options.density_channel, any_clipped);
  const int colour = ch.colour;
  Image out = ZeroImage(target.width(), target.height(), ch.count);
  const PhotoMapper mapper(camera, ball, options);
  const DirectionSource dirs(target);
  const int width = out.width;
  const bool need_jacobian = options.filter == SampleFilter::kAdaptive || options.density_channel;

  // Per-row accumulators (solid angle by status), summed in row order at the
  // end so that the statistics are deterministic too.
  std::vector<std::array<double, kNumCounted + 1>> row_solid_angle(out.height);
  std::vector<int> row_max_k(out.height, 0);

  // Samples of one row y: centres (x, y), vertical edges (x - 1/2, y) for x in
  // [0, W], and horizontal edges (x, y -+ 1/2) above and below.
  // A lat-long texel's solid angle depends on its row only (the map is
  // symmetric about +Y): computed once per row, at x = 0, with the formula of
  // the general case below. Then the pixel edges are needed only for the
  // footprint.
  const bool latlong = dirs.latlong();
  const bool need_edges = need_jacobian || !latlong;
  auto latlong_row_solid_angle = [&](int y) {
    Eigen::Vector3d h[2], v[2];
    std::uint8_t has[2];
    dirs.Row(-0.5, y, 2, h, has);
    dirs.Row(0.0, y - 0.5, 1, &v[0], has);
    dirs.Row(0.0, y + 0.5, 1, &v[1], has);
    return (h[1] - h[0]).cross(v[1] - v[0]).norm();
  };

  const EdgeSampler edges{target, mapper, need_jacobian, target.PieceSizePx()};
  auto do_row = [&](int y, Rows& r, bool above_ready) {
    r.centre.Fill(dirs, mapper, 0.0, y, width, true);
    if (need_edges) {
      r.vertical.Fill(dirs, mapper, -0.5, y, width + 1, need_jacobian);
      if (!above_ready) r.above.Fill(dirs, mapper, 0.0, y - 0.5, width, need_jacobian);
      r.below.Fill(dirs, mapper, 0.0, y + 0.5, width, need_jacobian);
    }
    const double latlong_solid_angle = latlong ? latlong_row_solid_angle(y) : 0.0;

    std::array<double, kNumCounted + 1> solid{};
    int max_k = 0;
    for (int x = 0; x < width; ++x) {
      PrefetchPhoto(photo, r.centre, x + kPrefetchDistance);
      if (!r.centre.has_dir[x]) continue;  // all zero
      float* o = &out.pixels[out.index(x, y)];
      const Eigen::Vector3d& dir = r.centre.dir[x];
      const Eigen::Vector2d& photo_px = r.centre.px[x];
      Status status = r.centre.status[x];

      // Central differences over the pixel, for the footprint (photo px per
      // map px) and the pixel's solid angle.
      Eigen::Vector2d j_cols[2] = {Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero()};
      Eigen::Vector3d d_cols[2] = {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
      if (need_edges)
        edges.Differences(r, x, y, width, out.height, dir, status, photo_px, j_cols, d_cols);
      const double pixel_solid_angle =
          latlong ? latlong_solid_angle : d_cols[0].cross(d_cols[1]).norm();
      if (!HasPhotoPosition(status)) {
        solid[static_cast<int>(status)] += pixel_solid_angle;
        continue;
      }

      int ku = 1, kv = 1;
      Eigen::Vector2d box[2] = {Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero()};
      if (options.filter == SampleFilter::kAdaptive) {
        FootprintBox(j_cols, options.max_supersample, box, &ku, &kv);
        max_k = std::max({max_k, ku, kv});
      }
      const float clipped_share =
          SampleFootprint(photo, mask, colour, options.filter, photo_px, box, ku, kv, o, &status);
      solid[static_cast<int>(status)] += pixel_solid_angle;
      if (status == Status::kValid && clipped_share > 0.0f) {
        solid[kNumCounted] += pixel_solid_angle;
      }
      o[ch.alpha] = status == Status::kValid ? 1.0f : 0.0f;
      if (ch.density >= 0) {
        const double photo_area =
            std::abs(j_cols[0].x() * j_cols[1].y() - j_cols[0].y() * j_cols[1].x());
        o[ch.density] =
            pixel_solid_angle > 0 ? static_cast<float>(photo_area / pixel_solid_angle) : 0.0f;
      }
      if (ch.clipped >= 0) o[ch.clipped] = clipped_share;
    }
    row_solid_angle[y] = solid;
    row_max_k[y] = max_k;
    // The edge below this row is the edge above the next one.
    if (need_edges) std::swap(r.above, r.below);
  };

  // Each row's values and statistics are its own: the map is the same at
  // any thread count.
  ParallelFor(
      out.height, std::min(ResolveThreads(options.threads), 64),
      [&](size_t begin, size_t end) {
        Rows rows;
        for (size_t y = begin; y < end; ++y) do_row(static_cast<int>(y), rows, y > begin);
      },
      kRowsPerBlock);

  if (stats) {
    *stats = FinishStats(row_solid_angle, row_max_k);
    stats->rim_band_px = options.mapping == BallMapping::kFiniteDistance
                             ? RimBandWidthPx(camera, ball, options.rim_band_deg)
                             : 0.0;
    stats->channel_names = ch.Names();
  }
  return out;
}

}  // namespace mb
