#include "synth/validate.h"

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <iomanip>
#include <limits>
#include <sstream>
#include <thread>
#include <tuple>
#include <utility>

#include <OpenImageIO/imageio.h>
#include <Eigen/Geometry>
#include <Eigen/LU>

#include "calibrate/calibration.h"
#include "core/check.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/frames.h"
#include "core/image_io.h"
#include "core/json_util.h"
#include "core/math_util.h"
#include "core/parallel.h"
#include "mb/version.h"
#include "synth/environment.h"
#include "synth/render.h"
#include "synth/scene_json.h"
#include "synth/sensor.h"

namespace mb::synth {
namespace {

namespace fs = std::filesystem;

constexpr double kFourPi = 4.0 * M_PI;
constexpr int kMaxThreads = 256;
constexpr double kMaxRimBandDeg = 45.0;
// The map's own validity channel: above this is valid (mapgen/unwrap.h writes
// 0 or 1; resampled maps have partial values on disc rims).
constexpr double kAlphaValid = 0.5;
// Sub-samples per axis for the solid angle of a disc map's pixel.
constexpr int kDiscSubsamples = 4;
// |2c - 1| below this cannot be decoded to a direction (the code of every
// unit direction has length 1): counted as 180 degrees.
constexpr double kMinCodeLength = 1e-6;
// Vertices of the polylines that outline residuals are measured against:
// 0.1 degree apart, so a chord's sagitta, (2 pi R / N)^2 / (8 R), stays below
// 2e-3 px for outlines up to 5000 px in radius.
constexpr int kOutlinePolylineVertices = 3600;
// The truth outline points (ComputeBallTruth): one per degree of azimuth.
constexpr int kTruthOutlinePoints = 360;
// Disc samples per axis for a calibration's direction error (about 3200
// samples on the disc).
constexpr int kDirectionGridSize = 64;
// A map's output_from_world must be a rotation to this tolerance (written
// with 17 digits by the pipeline; 7 typed digits pass too).
constexpr double kRotationTolerance = 1e-6;

enum PixelClass : std::uint8_t {
  kNoDirection,
  kBlindCone,
  kRimBand,
  kOutsidePhoto,
  kMapInvalid,
  kMapNonfinite,
  kCompared,
};

std::string Num(double v, int precision = 6) {
  std::ostringstream os;
  os.precision(precision);
  os << v;
  return os.str();
}

std::string Size(int w, int h) { return std::to_string(w) + " x " + std::to_string(h); }

// fn(y) for every row, on ParallelFor (core/parallel.h).
template <typename Fn>
void ParallelRows(int rows, int threads, const Fn& fn) {
  ParallelFor(rows, threads, [&](size_t begin, size_t end) {
    for (size_t y = begin; y < end; ++y) fn(static_cast<int>(y));
  });
}

bool IsRotation(const Eigen::Matrix3d& m) {
  return m.allFinite() &&
         (m * m.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() <=
             kRotationTolerance &&
         std::abs(m.determinant() - 1.0) <= kRotationTolerance;
}

double AngleRad(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

// ---------------------------------------------------------------------------
// Statistics.

// Nearest-rank quantile of sorted values: the smallest value whose count
// reaches q of the total.
size_t RankIndex(double q, size_t n) {
  const double k = std::ceil(q * static_cast<double>(n)) - 1.0;
  return static_cast<size_t>(std::clamp(k, 0.0, static_cast<double>(n - 1)));
}

// The same with weights: the smallest value whose cumulative weight reaches
// q of the total weight.
double WeightedQuantile(const std::vector<std::pair<double, double>>& sorted, double total,
                        double q) {
  const double target = q * total;
  double cumulative = 0.0;
  for (const auto& [value, weight] : sorted) {
    cumulative += weight;
    if (cumulative >= target) return value;
  }
  return sorted.back().first;
}

// (value, weight) pairs; sorted in place.
ErrorStats ComputeStats(std::vector<std::pair<double, double>>* values) {
  ErrorStats s;
  s.pixels = static_cast<std::int64_t>(values->size());
  if (values->empty()) return s;
  std::sort(values->begin(), values->end());
  const auto& v = *values;
  s.median = v[RankIndex(0.5, v.size())].first;
  s.p95 = v[RankIndex(0.95, v.size())].first;
  s.max = v.back().first;
  double total = 0.0, sum = 0.0;
  for (const auto& [value, weight] : v) {
    total += weight;
    sum += weight * value;
  }
  if (total > 0.0) {
    s.weighted_median = WeightedQuantile(v, total, 0.5);
    s.weighted_p95 = WeightedQuantile(v, total, 0.95);
    s.weighted_mean = sum / total;
  }
  return s;
}

// Sums of the integrated energy over a set of pixels (synth/validate.h), before
// the radiance scale and the ratios. A grey map's one channel is in all three
// map components, so that the luminance is the mean for both kinds of map.
struct EnergySums {
  std::int64_t pixels = 0;
  double solid_angle_sr = 0.0;
  Eigen::Vector3d truth = Eigen::Vector3d::Zero();  // radiance x sr
  Eigen::Vector3d map = Eigen::Vector3d::Zero();

  void Add(double solid_angle, const Eigen::Vector3d& truth_rgb, const Eigen::Vector3d& map_rgb) {
    ++pixels;
    solid_angle_sr += solid_angle;
    truth += solid_angle * truth_rgb;
    map += solid_angle * map_rgb;
  }
  EnergySums& operator+=(const EnergySums& o) {
    pixels += o.pixels;
    solid_angle_sr += o.solid_angle_sr;
    truth += o.truth;
    map += o.map;
    return *this;
  }
};

// The ratios; `all_truth_luminance` is E_truth[L] over every compared pixel.
EnergyStats FinishEnergy(const EnergySums& sums, bool rgb_map, double radiance_scale,
                         double all_truth_luminance) {
  EnergyStats e;
  e.pixels = sums.pixels;
  e.solid_angle_sr = sums.solid_angle_sr;
  e.truth_rgb = sums.truth;
  e.truth_luminance = sums.truth.mean();
  e.map_luminance = sums.map.mean() / radiance_scale;
  if (rgb_map) e.map_rgb = sums.map / radiance_scale;
  if (all_truth_luminance > 0.0) e.truth_energy_fraction = e.truth_luminance / all_truth_luminance;
  if (e.truth_luminance > 0.0) e.ratio = e.map_luminance / e.truth_luminance;
  for (int c = 0; c < 3; ++c) {
    if (e.truth_rgb[c] > 0.0) e.ratio_rgb[c] = e.map_rgb[c] / e.truth_rgb[c];
  }
  return e;
}

// L_b of the header: the largest truth luminance such that the pixels at or
// above it hold at least `fraction` of the truth's luminance energy. NaN
// without truth energy. `values` are (L_truth, solid angle) pairs; reordered.
double BrightThreshold(std::vector<std::pair<double, double>>* values, double fraction) {
  double total = 0.0;
  for (const auto& [l, w] : *values) total += l * w;
  if (!(total > 0.0)) return NAN;
  std::sort(values->begin(), values->end(), std::greater<>());
  const double target = fraction * total;
  double cumulative = 0.0;
  for (const auto& [l, w] : *values) {
    cumulative += l * w;
    if (cumulative >= target) return l;
  }
  return values->back().first;  // rounding: fraction 1 reaches the last pixel
}

// ---------------------------------------------------------------------------
// Projections: cube cells, pixel solid angles, footprints.

// The face (-1: none) and the face-image position of an integer pixel of a
// cube layout, as CubeProjection::DirFromPixel finds them.
struct CubePixel {
  int face = -1;
  Eigen::Vector2d in_face = Eigen::Vector2d::Zero();
};

CubePixel CubePixelAt(const CubeProjection& cube, int x, int y) {
  const int n = cube.face_size();
  const CubeLayoutInfo& info = GetCubeLayoutInfo(cube.layout());
  const int col = x / n, row = y / n;
  for (int f = 0; f < kNumCubeFaces; ++f) {
    const CubeCell& cell = info.cells[f];
    if (cell.col != col || cell.row != row) continue;
    CubePixel p;
    p.face = f;
    p.in_face = Eigen::Vector2d(x - col * n, y - row * n);
    if (cell.rotated_180) p.in_face = Eigen::Vector2d::Constant(n - 1) - p.in_face;
    return p;
  }
  return {};
}

// Solid angle of the rectangle [0, a] x [0, b] on the plane z = 1 seen from
// the origin (signed): atan(a b / sqrt(1 + a^2 + b^2)).
double CornerSolidAngle(double a, double b) {
  return std::atan2(a * b, std::sqrt(1.0 + a * a + b * b));
}

double RectangleSolidAngle(double a0, double a1, double b0, double b1) {
  return CornerSolidAngle(a1, b1) - CornerSolidAngle(a0, b1) - CornerSolidAngle(a1, b0) +
         CornerSolidAngle(a0, b0);
}

// The part [lo, hi] of a pixel's cell [p - 1/2, p + 1/2] inside [0, n - 1]:
// edge-sampled maps' border texels stand for half cells.
std::pair<double, double> ClippedCell(double p, int n) {
  return {std::max(p - 0.5, 0.0), std::min(p + 0.5, n - 1.0)};
}

// Disc coordinates of a texel-centred N x N disc map (mapgen/projection.h).
Eigen::Vector2d DiscFromPixel(double x, double y, int n) {
  return Eigen::Vector2d(2.0 * (x + 0.5) / n - 1.0, 1.0 - 2.0 * (y + 0.5) / n);
}

// Solid angle per unit disc area of the angular map: r = theta / pi, so
// dOmega = sin(theta) dtheta dphi = pi sin(pi r) dr dphi = (pi sin(pi r) / r) dA.
double AngularJacobian(double r) { return r < 1e-12 ? M_PI * M_PI : M_PI * std::sin(M_PI * r) / r; }
// The sphere map: r = sin(theta / 2), so dOmega = 4 r dr dphi = 4 dA.
constexpr double kSphereJacobian = 4.0;

// Footprint of a pixel on the sphere (output frame): the direction
// differences across the pixel along x and y; zero where they cannot be
// formed (then `iso_rad`, the square root of the pixel's solid angle, is the
// footprint).
struct Footprint {
  Eigen::Vector3d dx = Eigen::Vector3d::Zero();
  Eigen::Vector3d dy = Eigen::Vector3d::Zero();
  double iso_rad = 0.0;
};

Footprint PixelFootprint(const MapProjection& proj, const CubeProjection* cube, int x, int y,
                         const Eigen::Vector3d& dir, double solid_angle) {
  Footprint fp;
  fp.iso_rad = std::sqrt(std::max(solid_angle, 0.0));
  if (cube) {
    // In the face's own plane, which continues across the cube's edges.
    const CubePixel cp = CubePixelAt(*cube, x, y);
    if (cp.face < 0) return fp;
    const CubeFace face = static_cast<CubeFace>(cp.face);
    const int n = cube->face_size();
    auto at = [&](double ox, double oy) {
      return DirFromCubeFacePixel(face, n, cp.in_face + Eigen::Vector2d(ox, oy)).normalized();
    };
    // Orientation does not matter for a footprint; rotated cells give -dx.
    fp.dx = at(0.5, 0.0) - at(-0.5, 0.0);
    fp.dy = at(0.0, 0.5) - at(0.0, -0.5);
    return fp;
  }
  auto difference = [&](const Eigen::Vector2d& step) -> Eigen::Vector3d {
    const Eigen::Vector2d p(x, y);
    Eigen::Vector3d plus, minus;
    const bool has_plus = proj.DirFromPixel(p + step, &plus);
    const bool has_minus = proj.DirFromPixel(p - step, &minus);
    if (has_plus && has_minus) return plus - minus;
    if (has_plus) return 2.0 * (plus - dir);
    if (has_minus) return 2.0 * (dir - minus);
    return Eigen::Vector3d::Zero();
  };
  fp.dx = difference(Eigen::Vector2d(0.5, 0.0));
  fp.dy = difference(Eigen::Vector2d(0.0, 0.5));
  return fp;
}

// The environment averaged over a footprint, as the renderer filters its
// samples (synth/render.h): taps along the longer axis, each filtered over
// the shorter one. All vectors in the env frame.
Eigen::Vector3d FilteredEnv(const Environment& env, const Eigen::Vector3d& dir, Eigen::Vector3d dx,
                            Eigen::Vector3d dy, double iso_rad) {
  if (env.linear_in_direction()) return env.Lookup(dir, 0.0).cast<double>();
  dx -= dx.dot(dir) * dir;
  dy -= dy.dot(dir) * dir;
  const double lx = dx.norm(), ly = dy.norm();
  if (env.num_levels() > 0) {
    // A file: box filter over the footprint (see the header).
    const double spacing0 = M_PI / (env.level(0).height - 1);
    const int nx = std::clamp(static_cast<int>(std::ceil(lx / spacing0)), 1, kMaxTruthTapsPerAxis);
    const int ny = std::clamp(static_cast<int>(std::ceil(ly / spacing0)), 1, kMaxTruthTapsPerAxis);
    if (nx == 1 && ny == 1) {
      const double major = std::max(lx, ly);
      return env.Lookup(dir, major > 0.0 ? major : iso_rad).cast<double>();
    }
    const double tap_rad = std::max(lx / nx, ly / ny);
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (int j = 0; j < ny; ++j) {
      const double v = (j + 0.5) / ny - 0.5;
      for (int i = 0; i < nx; ++i) {
        const double u = (i + 0.5) / nx - 0.5;
        sum += env.Lookup((dir + u * dx + v * dy).normalized(), tap_rad).cast<double>();
      }
    }
    return sum / (nx * ny);
  }
  const Eigen::Vector3d& major_vec = lx >= ly ? dx : dy;
  const double major = std::max(lx, ly);
  const double minor = std::min(lx, ly);
  if (!(major > 0.0)) return env.Lookup(dir, iso_rad).cast<double>();
  const int taps = minor > 0.0
                       ? std::clamp(static_cast<int>(std::lround(major / minor)), 1, kMaxAnisotropy)
                       : kMaxAnisotropy;
  if (taps <= 1) return env.Lookup(dir, major).cast<double>();
  const double width = std::max(minor, major / taps);
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (int k = 0; k < taps; ++k) {
    const double offset = (k + 0.5) / taps - 0.5;
    sum += env.Lookup((dir + offset * major_vec).normalized(), width).cast<double>();
  }
  return sum / taps;
}

// ---------------------------------------------------------------------------
// The truth seen through a map.

struct TruthContext {
  TruthContext(const Scene& truth, const Eigen::Matrix3d& output_from_world,
               const MapValidationOptions& options)
      : camera(MakeCamera(truth)),
        ball(MirrorBall::FromCenter(truth.ball.center_in_cam, truth.ball.radius)),
        env(Environment::Create(truth.env)),
        reflectance(truth.reflectance),
        include_reflectance(options.truth_includes_reflectance),
        env_scale(truth.env.scale) {
    const Eigen::Matrix3d world_from_output = output_from_world.transpose();
    cam_from_output = WorldFromCam().transpose() * world_from_output;
    env_from_world = truth.env.rotation.EnvFromWorld();
    env_from_output = env_from_world * world_from_output;
    output_from_env = env_from_output.transpose();
    blind_rad = ball.angular_radius_rad();
    rim_rad = blind_rad + options.rim_band_deg * kDegToRad;
  }

  Camera camera;
  MirrorBall ball;
  Environment env;
  ReflectanceSpec reflectance;
  bool include_reflectance;
  double env_scale;
  Eigen::Matrix3d cam_from_output;
  Eigen::Matrix3d env_from_world;
  Eigen::Matrix3d env_from_output;
  Eigen::Matrix3d output_from_env;
  double blind_rad = 0.0;
  double rim_rad = 0.0;
};

// What the truth ball did with an output direction: the class (kBlindCone,
// kRimBand, kOutsidePhoto, or kCompared for "shown") and the factor R(theta)
// (1 without reflectance; grazing incidence in the blind cone).
struct Shown {
  PixelClass cls = kCompared;
  double gain = 1.0;
};

Shown ClassifyTruth(const TruthContext& t, const Eigen::Vector3d& dir_out) {
  const Eigen::Vector3d dir_cam = t.cam_from_output * dir_out;
  const double alpha = AngleRad(dir_cam, t.ball.axis_in_cam());
  Shown s;
  double cos_incidence = 0.0;  // grazing, the limit at the blind cone's edge
  const MirrorBall::DirView view = t.ball.ViewDirection(dir_cam);
  if (alpha < t.blind_rad || view.visibility != Visibility::kVisible) {
    s.cls = kBlindCone;
  } else {
    cos_incidence = std::cos(view.theta_rad);
    Eigen::Vector2d px;
    if (alpha < t.rim_rad) {
      s.cls = kRimBand;
    } else if (!t.camera.PixelFromRay(view.ray_in_cam, &px) || !t.camera.Contains(px)) {
      s.cls = kOutsidePhoto;
    }
  }
  s.gain = t.include_reflectance ? BallReflectance(t.reflectance, cos_incidence) : 1.0;
  return s;
}

// Truth radiance T(d_out), filtered over the pixel's footprint.
Eigen::Vector3d TruthRadiance(const TruthContext& t, const MapProjection& proj,
                              const CubeProjection* cube, int x, int y,
                              const Eigen::Vector3d& dir_out, double solid_angle, double gain) {
  const Footprint fp = PixelFootprint(proj, cube, x, y, dir_out, solid_angle);
  const Eigen::Vector3d dir_env = (t.env_from_output * dir_out).normalized();
  return gain * FilteredEnv(t.env, dir_env, t.env_from_output * fp.dx, t.env_from_output * fp.dy,
                            fp.iso_rad);
}

void CheckInputs(const Scene& truth, const Eigen::Matrix3d& output_from_world,
                 const MapValidationOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  if (!IsRotation(output_from_world)) {
    throw InputError("output_from_world is not a rotation matrix (orthonormal, determinant +1)");
  }
  ValidateScene(truth);
}

// ---------------------------------------------------------------------------
// Heat map colours: display (sRGB) values, stored linear so that an 8-bit
// write (sRGB-encoded) shows them as intended.

Eigen::Vector3f Linear(float r, float g, float b) {
  return Eigen::Vector3f(SrgbToLinear(r), SrgbToLinear(g), SrgbToLinear(b));
}

Eigen::Vector3f Ramp(double t) {
  static const float kStops[5][3] = {{0.05f, 0.05f, 0.35f},
                                     {0.0f, 0.45f, 0.95f},
                                     {0.1f, 0.85f, 0.45f},
                                     {0.98f, 0.85f, 0.1f},
                                     {0.85f, 0.1f, 0.05f}};
  if (!std::isfinite(t)) t = 1.0;
  const double f = std::clamp(t, 0.0, 1.0) * 4.0;
  const int i = std::min(static_cast<int>(f), 3);
  const float w = static_cast<float>(f - i);
  float c[3];
  for (int k = 0; k < 3; ++k) c[k] = (1.0f - w) * kStops[i][k] + w * kStops[i + 1][k];
  return Linear(c[0], c[1], c[2]);
}

// ---------------------------------------------------------------------------
// Outlines.

using Polyline = std::vector<std::optional<Eigen::Vector2d>>;

Polyline EllipsePolyline(const Ellipse& e) {
  const double angle = e.angle_deg * kDegToRad;
  const Eigen::Vector2d u(std::cos(angle), std::sin(angle));
  const Eigen::Vector2d v(-std::sin(angle), std::cos(angle));
  Polyline poly;
  poly.reserve(kOutlinePolylineVertices);
  for (int k = 0; k < kOutlinePolylineVertices; ++k) {
    const double t = 2.0 * M_PI * k / kOutlinePolylineVertices;
    poly.emplace_back(e.center_px + e.semi_major_px * std::cos(t) * u +
                      e.semi_minor_px * std::sin(t) * v);
  }
  return poly;
}

// The image of a ball's outline cone (rays at asin(eps) from the axis) under
// a camera, with its distortion; nullopt where the lens model cannot project.
Polyline ConePolyline(const Camera& camera, const MirrorBall& ball) {
  const double eps = ball.eps();
  const double cos_beta = std::sqrt((1.0 - eps) * (1.0 + eps));
  Polyline poly;
  poly.reserve(kOutlinePolylineVertices);
  for (int k = 0; k < kOutlinePolylineVertices; ++k) {
    const double phi = 2.0 * M_PI * k / kOutlinePolylineVertices;
    const Eigen::Vector3d ray = cos_beta * ball.axis_in_cam() +
                                eps * (std::cos(phi) * ball.e1() + std::sin(phi) * ball.e2());
    Eigen::Vector2d px;
    if (camera.PixelFromRay(ray, &px)) {
      poly.emplace_back(px);
    } else {
      poly.emplace_back(std::nullopt);
    }
  }
  return poly;
}

double SegmentDistance(const Eigen::Vector2d& p, const Eigen::Vector2d& a,
                       const Eigen::Vector2d& b) {
  const Eigen::Vector2d ab = b - a;
  const double len2 = ab.squaredNorm();
  const double t = len2 > 0.0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  return (a + t * ab - p).norm();
}

// RMS and max distance from the points to a closed polyline (segments only
// between consecutive projectable vertices). NaN without segments or points.
std::pair<double, double> OutlineResidual(const std::vector<std::optional<Eigen::Vector2d>>& points,
                                          const Polyline& poly) {
  std::vector<std::pair<Eigen::Vector2d, Eigen::Vector2d>> segments;
  for (size_t k = 0; k < poly.size(); ++k) {
    const auto& a = poly[k];
    const auto& b = poly[(k + 1) % poly.size()];
    if (a && b) segments.emplace_back(*a, *b);
  }
  double sum2 = 0.0, max = 0.0;
  int n = 0;
  if (segments.empty()) return {NAN, NAN};
  for (const auto& p : points) {
    if (!p) continue;
    double best = std::numeric_limits<double>::infinity();
    for (const auto& [a, b] : segments) best = std::min(best, SegmentDistance(*p, a, b));
    sum2 += best * best;
    max = std::max(max, best);
    ++n;
  }
  if (n == 0) return {NAN, NAN};
  return {std::sqrt(sum2 / n), max};
}

// ---------------------------------------------------------------------------
// Files.

// Insertion-ordered, so that reports read in the order they are built.
using json = nlohmann::ordered_json;

struct MapHeader {
  std::string projection;         // mirrorball:projection
  std::string textureformat;      // OIIO's name for OpenEXR's envmap attribute
  std::string output_from_world;  // mirrorball:output_from_world
  std::string rim_band_deg;       // mirrorball:rim_band_deg
  std::string cube_face;          // mirrorball:cube_face
  std::vector<std::string> channel_names;
};

MapHeader ReadMapHeader(const std::string& path) {
  auto in = OIIO::ImageInput::open(path);
  if (!in) throw InputError(path + ": cannot read the image header: " + OIIO::geterror());
  const OIIO::ImageSpec& spec = in->spec();
  MapHeader h;
  h.projection = std::string(spec.get_string_attribute("mirrorball:projection"));
  h.textureformat = std::string(spec.get_string_attribute("textureformat"));
  h.output_from_world = std::string(spec.get_string_attribute("mirrorball:output_from_world"));
  h.rim_band_deg = std::string(spec.get_string_attribute("mirrorball:rim_band_deg"));
  h.cube_face = std::string(spec.get_string_attribute("mirrorball:cube_face"));
  h.channel_names = spec.channelnames;
  in->close();
  return h;
}

std::vector<double> ParseNumbers(const std::string& text, const std::string& what) {
  const std::string bad = what + " '" + text + "': not a list of finite numbers";
  std::vector<double> values;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    errno = 0;
    char* end = nullptr;
    const double v = std::strtod(item.c_str(), &end);
    if (item.empty() || *end != '\0' || errno == ERANGE || !std::isfinite(v)) {
      throw InputError(bad);
    }
    values.push_back(v);
  }
  return values;
}

Eigen::Matrix3d ParseOutputFromWorld(const std::string& text, const std::string& path) {
  const std::string what = path + ": mirrorball:output_from_world";
  const std::vector<double> v = ParseNumbers(text, what);
  if (v.size() != 9) throw InputError(what + " must be 9 comma-separated numbers (row-major)");
  Eigen::Matrix3d m;
  for (int i = 0; i < 9; ++i) m(i / 3, i % 3) = v[i];
  if (!IsRotation(m)) {
    throw InputError(what + " is not a rotation matrix (orthonormal, determinant +1)");
  }
  return m;
}

// balls[0].ellipse of a `mirrorball detect` JSON (capture/detect.h).
Ellipse ReadDetection(const std::string& path, const Scene& truth) {
  const std::string text = ReadTextFile(path);
  const json root = ParseJson(text, path);
  if (!root.is_object()) throw InputError(path + ": not a JSON object");
  if (root.contains("image") && root.at("image").is_object()) {
    const json& image = root.at("image");
    if (image.contains("width") && image.contains("height")) {
      const double w = JsonNumber(image, "width", path + " image");
      const double h = JsonNumber(image, "height", path + " image");
      if (w != truth.image.width_px || h != truth.image.height_px) {
        throw InputError(path + ": the detection is for a " + Num(w) + " x " + Num(h) +
                         " photo, but the truth photo is " +
                         Size(truth.image.width_px, truth.image.height_px));
      }
    }
  }
  const json& balls = JsonField(root, "balls", path);
  if (!balls.is_array() || balls.empty()) {
    throw InputError(path + ": 'balls' must be a non-empty array (no ball was detected)");
  }
  const std::string where = path + " balls[0].ellipse";
  const json& e = JsonField(balls[0], "ellipse", path + " balls[0]");
  Ellipse out;
  out.center_px = JsonVector2(e, "center", where);
  const Eigen::Vector2d axes = JsonVector2(e, "axes", where);
  out.semi_major_px = axes[0];
  out.semi_minor_px = axes[1];
  out.angle_deg = JsonNumber(e, "angle_deg", where);
  if (!(out.semi_minor_px > 0.0) || out.semi_major_px < out.semi_minor_px) {
    throw InputError(where +
                     ": axes must be [semi_major, semi_minor] with semi_major >= "
                     "semi_minor > 0");
  }
  return out;
}

void CheckOutputPath(const std::string& path, const std::string& flag,
                     const std::vector<std::string>& inputs) {
  const fs::path p(path);
  const fs::path dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    throw OutputError(flag + " " + path + ": folder " + dir.string() +
                      (fs::exists(dir, ec) ? " is not a folder" : " does not exist"));
  }
  if (fs::is_directory(p, ec)) {
    throw OutputError(flag + " " + path + ": is a folder");
  }
  const fs::path canonical = fs::weakly_canonical(p, ec);
  const std::string overwrite = flag + " " + path + ": refusing to overwrite an input";
  for (const std::string& input : inputs) {
    if (input.empty()) continue;
    if (fs::weakly_canonical(input, ec) == canonical) throw OutputError(overwrite);
  }
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

json StatsJson(const ErrorStats& s) {
  return {{"pixels", s.pixels},
          {"median", s.median},
          {"p95", s.p95},
          {"max", s.max},
          {"weighted_median", s.weighted_median},
          {"weighted_p95", s.weighted_p95},
          {"weighted_mean", s.weighted_mean}};
}

json EnergyJson(const EnergyStats& e) {
  return {{"ratio", e.ratio},
          {"ratio_rgb", ToJson(e.ratio_rgb)},
          {"pixels", e.pixels},
          {"solid_angle_sr", e.solid_angle_sr},
          {"truth_energy_fraction", e.truth_energy_fraction},
          {"truth_luminance", e.truth_luminance},
          {"map_luminance", e.map_luminance},
          {"truth_rgb", ToJson(e.truth_rgb)},
          {"map_rgb", ToJson(e.map_rgb)}};
}

json CountJson(const DirectionCount& c) {
  return {{"pixels", c.pixels}, {"sphere_fraction", c.sphere_fraction}};
}

json EllipseJson(const Ellipse& e) {
  return {{"center_px", {e.center_px.x(), e.center_px.y()}},
          {"semi_major_px", e.semi_major_px},
          {"semi_minor_px", e.semi_minor_px},
          {"angle_deg", e.angle_deg}};
}

std::string EnvDescription(const EnvSpec& env) {
  switch (env.source) {
    case EnvSource::kFile:
      return "file " + env.file;
    case EnvSource::kConstant:
      return "constant";
    case EnvSource::kDirection:
      return "direction";
    case EnvSource::kChecker:
      return "checker";
    case EnvSource::kSky:
      return "sky";
  }
  return "";
}

std::string ReflectanceDescription(const ReflectanceSpec& r) {
  if (r.model == ReflectanceModel::kConstant) return "constant " + Num(r.value);
  return "fresnel n " + Num(r.n) + ", k " + Num(r.k);
}

}  // namespace

// ---------------------------------------------------------------------------

std::string MapValidationOptions::ValidationError() const {
  if (!(rim_band_deg >= 0.0 && rim_band_deg <= kMaxRimBandDeg)) {
    return "rim band must be in [0, 45] degrees (got " + Num(rim_band_deg) + ")";
  }
  if (alpha_channel < -1) return "alpha channel must be -1 (none) or a channel index";
  if (!(radiance_scale > 0.0) || !std::isfinite(radiance_scale)) {
    return "radiance scale must be positive (got " + Num(radiance_scale) + ")";
  }
  if (!(relative_floor_fraction > 0.0 && relative_floor_fraction <= 1.0)) {
    return "relative error floor fraction must be in (0, 1] (got " + Num(relative_floor_fraction) +
           ")";
  }
  if (!(psnr_range_stops > 0.0) || !std::isfinite(psnr_range_stops)) {
    return "PSNR range must be a positive number of stops (got " + Num(psnr_range_stops) + ")";
  }
  if (!(bright_energy_fraction > 0.0 && bright_energy_fraction <= 1.0)) {
    return "bright energy fraction must be in (0, 1] (got " + Num(bright_energy_fraction) + ")";
  }
  if (!(heatmap_max_deg > 0.0) || !std::isfinite(heatmap_max_deg)) {
    return "heat map scale must be a positive number of degrees (got " + Num(heatmap_max_deg) + ")";
  }
  if (threads < 0 || threads > kMaxThreads) {
    return "threads must be in [0, " + std::to_string(kMaxThreads) + "] (got " +
           std::to_string(threads) + ")";
  }
  return "";
}

std::vector<double> MapPixelSolidAngles(const MapProjection& proj) {
  const int w = proj.width(), h = proj.height();
  std::vector<double> weights(static_cast<size_t>(w) * h, 0.0);
  switch (proj.type()) {
    case MapType::kLatLong: {
      const double dlon = 2.0 * M_PI / (w - 1);
      const double dlat = M_PI / (h - 1);
      for (int y = 0; y < h; ++y) {
        const auto [y0, y1] = ClippedCell(y, h);
        const double band = std::sin(M_PI_2 - y0 * dlat) - std::sin(M_PI_2 - y1 * dlat);
        for (int x = 0; x < w; ++x) {
          const auto [x0, x1] = ClippedCell(x, w);
          weights[static_cast<size_t>(y) * w + x] = (x1 - x0) * dlon * band;
        }
      }
      return weights;
    }
    case MapType::kCube:
    case MapType::kCubeHorizontalCross:
    case MapType::kCubeVerticalCross: {
      const auto& cube = dynamic_cast<const CubeProjection&>(proj);
      const int n = cube.face_size();
      const double scale = 2.0 / (n - 1);
      for (int y = 0; y < h; ++y) {
        for (int x = 0; x < w; ++x) {
          const CubePixel cp = CubePixelAt(cube, x, y);
          if (cp.face < 0) continue;
          const auto [a0, a1] = ClippedCell(cp.in_face.x(), n);
          const auto [b0, b1] = ClippedCell(cp.in_face.y(), n);
          weights[static_cast<size_t>(y) * w + x] = RectangleSolidAngle(
              a0 * scale - 1.0, a1 * scale - 1.0, b0 * scale - 1.0, b1 * scale - 1.0);
        }
      }
      return weights;
    }
    case MapType::kAngular:
    case MapType::kSphere: {
      const bool angular = proj.type() == MapType::kAngular;
      const double sub_area = std::pow(2.0 / w, 2) / (kDiscSubsamples * kDiscSubsamples);
      double total = 0.0;
      for (int y = 0; y < h; ++y) {
        for (int x = 0; x < w; ++x) {
          if (DiscFromPixel(x, y, w).norm() > 1.0) continue;
          double sum = 0.0;
          for (int j = 0; j < kDiscSubsamples; ++j) {
            for (int i = 0; i < kDiscSubsamples; ++i) {
              const double r = DiscFromPixel(x + (i + 0.5) / kDiscSubsamples - 0.5,
                                             y + (j + 0.5) / kDiscSubsamples - 0.5, w)
                                   .norm();
              if (r > 1.0) continue;
              sum += (angular ? AngularJacobian(r) : kSphereJacobian) * sub_area;
            }
          }
          weights[static_cast<size_t>(y) * w + x] = sum;
          total += sum;
        }
      }
      if (total > 0.0) {
        for (double& v : weights) v *= kFourPi / total;
      }
      return weights;
    }
  }
  return weights;
}

std::unique_ptr<MapProjection> ProjectionForMap(MapType type, int w, int h) {
  auto bad = [&](const std::string& shape) {
    throw InputError("a " + MapTypeName(type) + " map must be " + shape + " (got " + Size(w, h) +
                     ")");
  };
  switch (type) {
    case MapType::kLatLong:
      if (w < 2 || h < 2) bad("at least 2 x 2 px");
      return std::make_unique<LatLongProjection>(w, h);
    case MapType::kCube:
      if (w < 2 || h != 6 * w) bad("N x 6N px (OpenEXR's cube strip), N >= 2");
      return std::make_unique<CubeProjection>(w, CubeLayout::kStrip);
    case MapType::kCubeHorizontalCross:
      if (w % 4 != 0 || w / 4 < 2 || h != 3 * (w / 4)) bad("4N x 3N px, N >= 2");
      return std::make_unique<CubeProjection>(w / 4, CubeLayout::kHorizontalCross);
    case MapType::kCubeVerticalCross:
      if (w % 3 != 0 || w / 3 < 2 || h != 4 * (w / 3)) bad("3N x 4N px, N >= 2");
      return std::make_unique<CubeProjection>(w / 3, CubeLayout::kVerticalCross);
    case MapType::kAngular:
      if (w < 2 || w != h) bad("square, at least 2 px");
      return std::make_unique<AngularProjection>(w);
    case MapType::kSphere:
      if (w < 2 || w != h) bad("square, at least 2 px");
      return std::make_unique<SphereProjection>(w);
  }
  bad("of a known projection");
  return nullptr;
}

Image TruthMap(const Scene& truth, MapType type, int width_px, int height_px,
               const Eigen::Matrix3d& output_from_world, const MapValidationOptions& options) {
  CheckInputs(truth, output_from_world, options);
  const std::unique_ptr<MapProjection> proj = ProjectionForMap(type, width_px, height_px);
  const auto* cube = dynamic_cast<const CubeProjection*>(proj.get());
  const std::vector<double> weights = MapPixelSolidAngles(*proj);
  const TruthContext t(truth, output_from_world, options);
  Image out(width_px, height_px, 4);
  ParallelRows(height_px, options.threads, [&](int y) {
    for (int x = 0; x < width_px; ++x) {
      Eigen::Vector3d dir;
      if (!proj->DirFromPixel(Eigen::Vector2d(x, y), &dir)) continue;
      const Shown s = ClassifyTruth(t, dir);
      const Eigen::Vector3d rgb =
          options.radiance_scale * TruthRadiance(t, *proj, cube, x, y, dir,
                                                 weights[static_cast<size_t>(y) * width_px + x],
                                                 s.gain);
      for (int c = 0; c < 3; ++c) out.at(x, y, c) = static_cast<float>(rgb[c]);
      out.at(x, y, 3) = s.cls == kCompared ? 1.0f : 0.0f;
    }
  });
  return out;
}

MapValidationResult ValidateMap(const Image& map, MapType type,
                                const Eigen::Matrix3d& output_from_world, const Scene& truth,
                                const MapValidationOptions& options) {
  CheckInputs(truth, output_from_world, options);
  if (map.empty()) throw InputError("the map has no pixels");
  const int alpha = options.alpha_channel;
  if (alpha >= map.channels) {
    throw InputError("alpha channel " + std::to_string(alpha) + " but the map has " +
                     std::to_string(map.channels) + " channels");
  }
  const int colour_end = alpha >= 0 ? alpha : map.channels;
  if (colour_end < 1) throw InputError("the map has no colour channel before its alpha channel");
  const int num_colour = colour_end >= 3 ? 3 : 1;

  const std::unique_ptr<MapProjection> proj = ProjectionForMap(type, map.width, map.height);
  const auto* cube = dynamic_cast<const CubeProjection*>(proj.get());
  const std::vector<double> weights = MapPixelSolidAngles(*proj);
  const TruthContext t(truth, output_from_world, options);
  const int w = map.width, h = map.height;
  const size_t n = static_cast<size_t>(w) * h;

  MapValidationResult r;
  r.type = type;
  r.width = w;
  r.height = h;
  r.blind_cone_half_angle_deg = t.blind_rad * kRadToDeg;
  r.rim_band_deg = options.rim_band_deg;
  r.psnr_range_stops = options.psnr_range_stops;

  // Per-pixel pass: class, luminances, and R(theta) * env.scale for decoding.
  std::vector<std::uint8_t> cls(n, kNoDirection);
  std::vector<std::uint8_t> valid(n, 0);  // has a direction and alpha > 0.5
  // Float: what the map holds anyway, and 12 bytes a pixel on maps of 1e7 px.
  std::vector<float> l_map(n, 0.0f), l_truth(n, 0.0f), code_gain(n, 0.0f);
  // The map's colour as RGB (a grey map's channel thrice, see EnergySums).
  auto map_rgb = [&](int x, int y) -> Eigen::Vector3d {
    if (num_colour == 1) return Eigen::Vector3d::Constant(map.at(x, y, 0));
    return Eigen::Vector3d(map.at(x, y, 0), map.at(x, y, 1), map.at(x, y, 2));
  };
  // Per row, summed in row order: the result does not depend on the threads.
  std::vector<EnergySums> row_energy(h);
  ParallelRows(h, options.threads, [&](int y) {
    for (int x = 0; x < w; ++x) {
      const size_t i = static_cast<size_t>(y) * w + x;
      Eigen::Vector3d dir;
      if (!proj->DirFromPixel(Eigen::Vector2d(x, y), &dir)) continue;
      valid[i] = alpha < 0 || map.at(x, y, alpha) > kAlphaValid;
      const Shown s = ClassifyTruth(t, dir);
      if (s.cls != kCompared) {
        cls[i] = s.cls;
        continue;
      }
      if (!valid[i]) {
        cls[i] = kMapInvalid;
        continue;
      }
      bool finite = true;
      for (int c = 0; c < num_colour; ++c) finite = finite && std::isfinite(map.at(x, y, c));
      if (!finite) {
        cls[i] = kMapNonfinite;
        continue;
      }
      cls[i] = kCompared;
      // The radiance scale is applied to the map below.
      const Eigen::Vector3d rgb = TruthRadiance(t, *proj, cube, x, y, dir, weights[i], s.gain);
      const Eigen::Vector3d m = map_rgb(x, y);
      l_truth[i] = static_cast<float>(rgb.mean());
      l_map[i] = static_cast<float>(m.mean());
      code_gain[i] = static_cast<float>(s.gain * t.env_scale);
      row_energy[y].Add(weights[i], rgb, m);
    }
  });

  // Classes and coverage.
  double total = 0.0, valid_sum = 0.0, shown_sum = 0.0, shown_valid = 0.0, unseen_valid = 0.0;
  DirectionCount* counts[] = {&r.no_direction, &r.blind_cone,    &r.rim_band, &r.outside_photo,
                              &r.map_invalid,  &r.map_nonfinite, &r.compared};
  std::vector<double> class_weight(7, 0.0);
  for (size_t i = 0; i < n; ++i) {
    const double wi = weights[i];
    total += wi;
    counts[cls[i]]->pixels += 1;
    class_weight[cls[i]] += wi;
    if (valid[i]) valid_sum += wi;
    if (cls[i] == kMapInvalid || cls[i] == kMapNonfinite || cls[i] == kCompared) {
      shown_sum += wi;
      if (valid[i]) shown_valid += wi;
    }
    if (valid[i] && (cls[i] == kBlindCone || cls[i] == kOutsidePhoto)) unseen_valid += wi;
  }
  r.total_solid_angle_sr = total;
  for (int c = 0; c < 7; ++c) counts[c]->sphere_fraction = total > 0 ? class_weight[c] / total : 0;
  r.coverage_fraction = total > 0 ? valid_sum / total : 0.0;
  r.shown_coverage_fraction = shown_sum > 0 ? shown_valid / shown_sum : NAN;
  r.claimed_unseen_fraction = total > 0 ? unseen_valid / total : 0.0;

  // Radiometric.
  std::vector<size_t> compared;
  compared.reserve(static_cast<size_t>(r.compared.pixels));
  for (size_t i = 0; i < n; ++i) {
    if (cls[i] == kCompared) compared.push_back(i);
  }
  r.radiance_scale = options.radiance_scale;
  std::vector<float> rel_error(options.make_heatmap ? n : 0, NAN);
  std::vector<float> geo_error(options.make_heatmap ? n : 0, NAN);
  if (!compared.empty()) {
    std::vector<std::pair<double, double>> vw;
    vw.reserve(compared.size());
    for (size_t i : compared) vw.emplace_back(l_truth[i], weights[i]);
    const double median_truth = ComputeStats(&vw).weighted_median;
    r.relative_error_floor = options.relative_floor_fraction * median_truth;
    if (!(r.relative_error_floor > 0.0))
      r.relative_error_floor = std::numeric_limits<double>::min();
    const double floor = r.relative_error_floor;

    vw.clear();
    for (size_t i : compared) {
      if (l_truth[i] >= floor) vw.emplace_back(double{l_map[i]} / l_truth[i], weights[i]);
    }
    r.luminance_ratio_median = ComputeStats(&vw).weighted_median;
    if (options.fit_scale && r.luminance_ratio_median > 0.0 &&
        std::isfinite(r.luminance_ratio_median)) {
      r.radiance_scale = r.luminance_ratio_median;
    }
    const double s = r.radiance_scale;

    vw.clear();
    double sum_w = 0.0, sum_sq = 0.0;
    for (size_t i : compared) {
      const double lm = l_map[i] / s;
      const double lt = l_truth[i];
      const double e = std::abs(lm - lt) / std::max(lt, floor);
      vw.emplace_back(e, weights[i]);
      if (!rel_error.empty()) rel_error[i] = static_cast<float>(e);
      const double d = std::log2(std::max(lm, floor)) - std::log2(std::max(lt, floor));
      sum_w += weights[i];
      sum_sq += weights[i] * d * d;
    }
    r.relative_error = ComputeStats(&vw);
    if (sum_w > 0.0) {
      r.log_rmse_stops = std::sqrt(sum_sq / sum_w);
      r.log_psnr_db = r.log_rmse_stops > 0.0
                          ? 20.0 * std::log10(options.psnr_range_stops / r.log_rmse_stops)
                          : std::numeric_limits<double>::infinity();
    }
  }

  // Integrated energy (the header's definition).
  EnergySums all;
  for (const EnergySums& row : row_energy) all += row;
  const double all_truth = all.truth.mean();
  r.energy = FinishEnergy(all, num_colour == 3, r.radiance_scale, all_truth);
  r.bright_energy_fraction = options.bright_energy_fraction;
  {
    std::vector<std::pair<double, double>> vw;
    vw.reserve(compared.size());
    for (size_t i : compared) vw.emplace_back(l_truth[i], weights[i]);
    r.bright_threshold_luminance = BrightThreshold(&vw, options.bright_energy_fraction);
  }
  if (!std::isnan(r.bright_threshold_luminance)) {
    // The truth's RGB is not kept per pixel (memory): computed again for B.
    const double threshold = r.bright_threshold_luminance;
    std::vector<EnergySums> row_bright(h);
    ParallelRows(h, options.threads, [&](int y) {
      for (int x = 0; x < w; ++x) {
        const size_t i = static_cast<size_t>(y) * w + x;
        if (cls[i] != kCompared || l_truth[i] < threshold) continue;
        Eigen::Vector3d dir;
        proj->DirFromPixel(Eigen::Vector2d(x, y), &dir);
        const Eigen::Vector3d rgb =
            TruthRadiance(t, *proj, cube, x, y, dir, weights[i], ClassifyTruth(t, dir).gain);
        row_bright[y].Add(weights[i], rgb, map_rgb(x, y));
      }
    });
    EnergySums bright;
    for (const EnergySums& row : row_bright) bright += row;
    r.bright_energy = FinishEnergy(bright, num_colour == 3, r.radiance_scale, all_truth);
  }

  // Geometric.
  if (truth.env.source != EnvSource::kDirection) {
    r.geometric_note =
        "the truth environment is not direction-coded (render with --env-generator direction "
        "to measure it)";
  } else if (num_colour != 3) {
    r.geometric_note = "the map has no RGB channels to decode directions from";
  } else if (!(truth.env.scale > 0.0)) {
    r.geometric_note = "the truth env.scale is 0: no direction code";
  } else if (compared.empty()) {
    r.geometric_note = "no direction was compared";
  } else {
    r.geometric_available = true;
    const Eigen::Matrix3d output_from_env = t.output_from_env;
    std::vector<std::pair<double, double>> vw;
    vw.reserve(compared.size());
    for (size_t i : compared) {
      const int x = static_cast<int>(i % w), y = static_cast<int>(i / w);
      Eigen::Vector3d dir;
      proj->DirFromPixel(Eigen::Vector2d(x, y), &dir);
      const double g = r.radiance_scale * code_gain[i];
      double error_deg = 180.0;
      if (g > 0.0) {
        const Eigen::Vector3d rgb(map.at(x, y, 0), map.at(x, y, 1), map.at(x, y, 2));
        const Eigen::Vector3d code = 2.0 * rgb / g - Eigen::Vector3d::Ones();
        if (code.norm() >= kMinCodeLength) {
          error_deg = AngleRad(output_from_env * code.normalized(), dir) * kRadToDeg;
        } else {
          ++r.undecodable_pixels;
        }
      } else {
        ++r.undecodable_pixels;
      }
      vw.emplace_back(error_deg, weights[i]);
      if (!geo_error.empty()) geo_error[i] = static_cast<float>(error_deg);
    }
    r.geometric_error_deg = ComputeStats(&vw);
  }

  if (options.make_heatmap) {
    Image heat(w, h, 3);
    const Eigen::Vector3f excluded = Linear(0.5f, 0.5f, 0.5f);
    const Eigen::Vector3f invalid = Linear(0.35f, 0.0f, 0.35f);
    for (size_t i = 0; i < n; ++i) {
      Eigen::Vector3f c = Eigen::Vector3f::Zero();
      switch (cls[i]) {
        case kNoDirection:
          break;
        case kBlindCone:
        case kRimBand:
        case kOutsidePhoto:
          c = excluded;
          break;
        case kMapInvalid:
        case kMapNonfinite:
          c = invalid;
          break;
        case kCompared:
          c = r.geometric_available
                  ? Ramp(geo_error[i] / options.heatmap_max_deg)
                  : Ramp((std::log10(std::max(rel_error[i], 1e-30f)) + 3.0) / 3.0);
          break;
      }
      for (int k = 0; k < 3; ++k) heat.pixels[i * 3 + k] = c[k];
    }
    r.heatmap = std::move(heat);
  }
  return r;
}

FitValidationResult ValidateFit(const Scene& truth, const FitEstimate& estimate,
                                double rim_band_deg) {
  if (!(rim_band_deg >= 0.0 && rim_band_deg <= kMaxRimBandDeg)) {
    throw InputError("rim band must be in [0, 45] degrees (got " + Num(rim_band_deg) + ")");
  }
  MB_CHECK(!estimate.ball || estimate.camera);
  ValidateScene(truth);
  const BallTruth bt = ComputeBallTruth(truth, kTruthOutlinePoints);
  const Camera truth_camera = MakeCamera(truth);
  const MirrorBall truth_ball(bt.axis_in_cam, bt.eps);
  FitValidationResult r;

  if (estimate.outline) {
    r.has_detection = true;
    r.detected_ellipse = *estimate.outline;
    if (bt.outline_ellipse) {
      const Ellipse& te = *bt.outline_ellipse;
      const Ellipse& de = *estimate.outline;
      r.truth_ellipse_available = true;
      r.truth_ellipse = te;
      r.center_offset_px = de.center_px - te.center_px;
      r.center_error_px = r.center_offset_px.norm();
      r.semi_major_error_px = de.semi_major_px - te.semi_major_px;
      r.semi_minor_error_px = de.semi_minor_px - te.semi_minor_px;
      if ((te.semi_major_px - te.semi_minor_px) / te.semi_major_px >= kMinEllipticityForAngle) {
        double d = std::fmod(de.angle_deg - te.angle_deg, 180.0);
        if (d > 90.0) d -= 180.0;
        if (d <= -90.0) d += 180.0;
        r.angle_error_deg = d;
      }
    }
    std::tie(r.outline_rms_px, r.outline_max_px) =
        OutlineResidual(bt.outline_points_px, EllipsePolyline(*estimate.outline));
  }

  if (estimate.camera && estimate.ball) {
    const Camera& cam = *estimate.camera;
    const MirrorBall& ball = *estimate.ball;
    if (cam.width() != truth.image.width_px || cam.height() != truth.image.height_px) {
      throw InputError("the calibration is for " + Size(cam.width(), cam.height()) +
                       " photos, but the truth photo is " +
                       Size(truth.image.width_px, truth.image.height_px));
    }
    r.has_calibration = true;
    r.axis_error_deg = AngleRad(ball.axis_in_cam(), bt.axis_in_cam) * kRadToDeg;
    r.eps_rel_error = ball.eps() / bt.eps - 1.0;
    r.focal_rel_error = cam.fx() / truth.camera.fx_px - 1.0;
    r.fy_rel_error = cam.fy() / truth.camera.fy_px - 1.0;
    r.principal_point_error_px =
        std::hypot(cam.cx() - truth.camera.cx_px, cam.cy() - truth.camera.cy_px);
    std::tie(r.calib_outline_rms_px, r.calib_outline_max_px) =
        OutlineResidual(bt.outline_points_px, ConePolyline(cam, ball));

    // Direction error over the truth ball's image, outside the rim band.
    const double rim_rad = truth_ball.angular_radius_rad() + rim_band_deg * kDegToRad;
    std::vector<std::pair<double, double>> vw;
    for (int j = 0; j < kDirectionGridSize; ++j) {
      for (int i = 0; i < kDirectionGridSize; ++i) {
        const Eigen::Vector2d q(2.0 * (i + 0.5) / kDirectionGridSize - 1.0,
                                2.0 * (j + 0.5) / kDirectionGridSize - 1.0);
        if (q.norm() >= 1.0) continue;
        const Eigen::Vector3d dir_true = truth_ball.DirFromDisc(q);
        if (AngleRad(dir_true, truth_ball.axis_in_cam()) < rim_rad) continue;
        Eigen::Vector2d px;
        if (!truth_camera.PixelFromRay(truth_ball.RayFromDisc(q), &px) ||
            !truth_camera.Contains(px)) {
          continue;
        }
        Eigen::Vector3d ray;
        if (!cam.RayFromPixel(px, &ray)) {
          ++r.direction_misses;
          continue;
        }
        const MirrorBall::RayHit hit = ball.ReflectRay(ray);
        if (!hit.hits_ball) {
          ++r.direction_misses;
          continue;
        }
        vw.emplace_back(AngleRad(hit.dir_in_cam, dir_true) * kRadToDeg, 1.0);
      }
    }
    r.direction_error_deg = ComputeStats(&vw);
  }
  return r;
}

// ---------------------------------------------------------------------------

std::string ValidateOptions::ValidationError() const {
  if (truth_path.empty())
    return "no truth given (--truth TRUTH.json, written by 'mirrorball render')";
  if (map_path.empty() && detection_path.empty() && calib_path.empty()) {
    return "nothing to validate: give --map, --detection and/or --calib";
  }
  if (!heatmap_path.empty() && map_path.empty()) return "--heatmap needs --map";
  if (!heatmap_path.empty() && heatmap_path == json_path) {
    return "--heatmap and --json must be different files";
  }
  if (!projection.empty()) {
    MapType type;
    if (!MapTypeFromName(projection, &type)) {
      return "--projection must be latlong, cube, cube_hcross, cube_vcross, angular or sphere "
             "(got '" +
             projection + "')";
    }
  }
  if (!heatmap_path.empty()) {
    const std::string ext = Lower(fs::path(heatmap_path).extension().string());
    if (ext != ".png" && ext != ".jpg" && ext != ".jpeg" && ext != ".tif" && ext != ".tiff" &&
        ext != ".exr") {
      return "--heatmap " + heatmap_path + ": unknown image type (use .png, .jpg, .tif or .exr)";
    }
  }
  return map.ValidationError();
}

std::string RunValidate(const ValidateOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);

  // Every input is read and checked before anything is written.
  Scene truth = ReadSceneFile(options.truth_path);
  try {
    ValidateScene(truth);
  } catch (const InputError& e) {
    throw InputError(options.truth_path + ": " + e.what());
  }
  const std::vector<std::string> inputs = {options.truth_path,     options.map_path,
                                           options.detection_path, options.calib_path,
                                           truth.env.file,         truth.background.file};
  if (!options.json_path.empty()) CheckOutputPath(options.json_path, "--json", inputs);
  if (!options.heatmap_path.empty()) CheckOutputPath(options.heatmap_path, "--heatmap", inputs);

  Image map;
  MapType type = MapType::kLatLong;
  std::string projection_source;
  Eigen::Matrix3d output_from_world = Eigen::Matrix3d::Identity();
  std::string alpha_name;
  MapHeader header;
  MapValidationOptions map_options = options.map;
  if (!options.map_path.empty()) {
    const std::string& path = options.map_path;
    ReadOptions read;
    read.max_megapixels = options.max_megapixels;
    map = ReadImage(path, read).image;  // missing, unreadable, damaged: InputError
    header = ReadMapHeader(path);
    if (!options.projection.empty()) {
      MapTypeFromName(options.projection, &type);
      projection_source = "--projection";
      if (!header.projection.empty() && header.projection != options.projection) {
        projection_source += " (the file says " + header.projection + ")";
      }
    } else if (!header.projection.empty()) {
      if (!MapTypeFromName(header.projection, &type)) {
        throw InputError(path + ": unknown mirrorball:projection '" + header.projection +
                         "'; give --projection");
      }
      projection_source = "mirrorball:projection";
    } else if (header.textureformat == "LatLong Environment") {
      type = MapType::kLatLong;
      projection_source = "envmap (latlong)";
    } else if (header.textureformat == "CubeFace Environment") {
      type = MapType::kCube;
      projection_source = "envmap (cube)";
    } else {
      throw InputError(path +
                       ": no known projection (the file has no mirrorball:projection or OpenEXR "
                       "envmap attribute); give --projection latlong, cube, cube_hcross, "
                       "cube_vcross, angular or sphere");
    }
    if (type == MapType::kCube && !header.cube_face.empty() && map.width == map.height) {
      throw InputError(path + ": a single cube face (mirrorball:cube_face " + header.cube_face +
                       ") cannot be validated on its own; validate the strip or a cross");
    }
    try {
      ProjectionForMap(type, map.width, map.height);  // the size check, naming the file
    } catch (const InputError& e) {
      throw InputError(path + ": " + e.what());
    }
    if (!header.output_from_world.empty()) {
      output_from_world = ParseOutputFromWorld(header.output_from_world, path);
    }
    map_options.alpha_channel = -1;
    for (int c = static_cast<int>(header.channel_names.size()) - 1; c >= 0; --c) {
      if (header.channel_names[c] == "A" && c < map.channels) {
        map_options.alpha_channel = c;
        alpha_name = "A";
        break;
      }
    }
    if (map_options.alpha_channel == 0) {
      throw InputError(path + ": the map has no colour channel before its alpha channel A");
    }
    map_options.make_heatmap = !options.heatmap_path.empty();
  }

  FitEstimate estimate;
  if (!options.detection_path.empty()) {
    estimate.outline = ReadDetection(options.detection_path, truth);
  }
  if (!options.calib_path.empty()) {
    const Calibration calib = ReadCalibrationFile(options.calib_path);
    if (calib.camera.width() != truth.image.width_px ||
        calib.camera.height() != truth.image.height_px) {
      throw InputError(options.calib_path + ": the calibration is for " +
                       Size(calib.camera.width(), calib.camera.height()) +
                       " photos, but the truth photo is " +
                       Size(truth.image.width_px, truth.image.height_px));
    }
    estimate.camera = calib.camera;
    // In a calibration of several photos, the ball of the truth's photo (its
    // first output, by file name, as unwrap picks it).
    std::string photo = options.truth_path;
    const json truth_json = json::parse(ReadTextFile(options.truth_path), nullptr, false);
    if (truth_json.is_object() && truth_json.contains("outputs") &&
        truth_json["outputs"].is_array() && !truth_json["outputs"].empty() &&
        truth_json["outputs"][0].is_object() && truth_json["outputs"][0].contains("file") &&
        truth_json["outputs"][0]["file"].is_string()) {
      photo = truth_json["outputs"][0]["file"].get<std::string>();
    }
    estimate.ball = BallForPhoto(calib, photo, options.calib_path).ball();
  }

  // Compute (the truth's environment file is read here: still before writing).
  const BallTruth bt = ComputeBallTruth(truth, 0);
  json report;
  report["tool"] = std::string("mirrorball ") + kVersion + " validate";
  report["truth"] = {{"file", options.truth_path},
                     {"eps", bt.eps},
                     {"distance_over_radius", bt.distance_over_radius},
                     {"blind_cone_half_angle_deg", bt.angular_radius_deg},
                     {"env", EnvDescription(truth.env)},
                     {"reflectance", ReflectanceDescription(truth.reflectance)}};
  MapValidationResult mr;
  if (!options.map_path.empty()) {
    try {
      mr = ValidateMap(map, type, output_from_world, truth, map_options);
    } catch (const InputError& e) {
      throw InputError(options.map_path + ": " + e.what());
    }
    json m;
    m["file"] = options.map_path;
    m["projection"] = MapTypeName(type);
    m["projection_source"] = projection_source;
    m["width"] = map.width;
    m["height"] = map.height;
    m["channels"] = map.channels;
    m["alpha_channel"] = alpha_name.empty() ? json(nullptr) : json(alpha_name);
    json mat = json::array();
    for (int i = 0; i < 9; ++i) mat.push_back(output_from_world(i / 3, i % 3));
    m["output_from_world"] = mat;
    m["output_from_world_source"] = header.output_from_world.empty()
                                        ? "identity (no attribute)"
                                        : "mirrorball:output_from_world";
    m["rim_band_deg"] = mr.rim_band_deg;
    // The rim band the map itself masked (its alpha), as written by unwrap.
    char* end = nullptr;
    const double map_rim = std::strtod(header.rim_band_deg.c_str(), &end);
    m["map_rim_band_deg"] = !header.rim_band_deg.empty() && *end == '\0' && std::isfinite(map_rim)
                                ? json(map_rim)
                                : json(nullptr);
    m["total_solid_angle_sr"] = mr.total_solid_angle_sr;
    m["coverage"] = {{"valid_fraction", mr.coverage_fraction},
                     {"shown_valid_fraction", mr.shown_coverage_fraction},
                     {"claimed_unseen_fraction", mr.claimed_unseen_fraction}};
    m["directions"] = {{"no_direction", CountJson(mr.no_direction)},
                       {"blind_cone", CountJson(mr.blind_cone)},
                       {"rim_band", CountJson(mr.rim_band)},
                       {"outside_photo", CountJson(mr.outside_photo)},
                       {"map_invalid", CountJson(mr.map_invalid)},
                       {"map_nonfinite", CountJson(mr.map_nonfinite)},
                       {"compared", CountJson(mr.compared)}};
    m["radiometric"] = {{"radiance_scale", mr.radiance_scale},
                        {"scale_fitted", map_options.fit_scale},
                        {"truth_includes_reflectance", map_options.truth_includes_reflectance},
                        {"luminance_ratio_median", mr.luminance_ratio_median},
                        {"relative_error_floor", mr.relative_error_floor},
                        {"relative_error", StatsJson(mr.relative_error)},
                        {"log_rmse_stops", mr.log_rmse_stops},
                        {"log_psnr_db", mr.log_psnr_db},
                        {"psnr_range_stops", mr.psnr_range_stops},
                        {"energy", EnergyJson(mr.energy)}};
    json bright = EnergyJson(mr.bright_energy);
    bright["min_energy_fraction"] = mr.bright_energy_fraction;
    bright["threshold_luminance"] = mr.bright_threshold_luminance;
    m["radiometric"]["bright_energy"] = bright;
    json g = {{"available", mr.geometric_available}};
    if (mr.geometric_available) {
      g["error_deg"] = StatsJson(mr.geometric_error_deg);
      g["undecodable_pixels"] = mr.undecodable_pixels;
    } else {
      g["note"] = mr.geometric_note;
    }
    m["geometric"] = g;
    if (!options.heatmap_path.empty()) {
      m["heatmap"] = {
          {"file", options.heatmap_path},
          {"quantity", mr.geometric_available ? "geometric_error_deg" : "relative_error"},
          {"scale", mr.geometric_available
                        ? "0 to " + Num(map_options.heatmap_max_deg) + " deg, dark blue to red"
                        : "log10 from 0.001 to 1, dark blue to red"},
          {"legend",
           "grey: blind cone, rim band or outside the photo; dark magenta: map "
           "invalid or non-finite; black: no direction"}};
    }
    report["map"] = m;
  }

  if (estimate.outline || estimate.camera) {
    const FitValidationResult fr = ValidateFit(truth, estimate, map_options.rim_band_deg);
    if (fr.has_detection) {
      json d;
      d["file"] = options.detection_path;
      d["truth_ellipse"] =
          fr.truth_ellipse_available ? EllipseJson(fr.truth_ellipse) : json(nullptr);
      d["detected_ellipse"] = EllipseJson(fr.detected_ellipse);
      d["center_error_px"] = fr.center_error_px;
      d["center_offset_px"] = {fr.center_offset_px.x(), fr.center_offset_px.y()};
      d["semi_major_error_px"] = fr.semi_major_error_px;
      d["semi_minor_error_px"] = fr.semi_minor_error_px;
      d["angle_error_deg"] = fr.angle_error_deg;
      d["outline_rms_px"] = fr.outline_rms_px;
      d["outline_max_px"] = fr.outline_max_px;
      if (!fr.truth_ellipse_available) {
        d["note"] =
            "the truth camera has lens distortion: its outline is not an ellipse; only "
            "the outline residual is compared";
      }
      report["detection"] = d;
    }
    if (fr.has_calibration) {
      report["calibration"] = {{"file", options.calib_path},
                               {"axis_error_deg", fr.axis_error_deg},
                               {"eps_rel_error", fr.eps_rel_error},
                               {"focal_rel_error", fr.focal_rel_error},
                               {"fy_rel_error", fr.fy_rel_error},
                               {"principal_point_error_px", fr.principal_point_error_px},
                               {"outline_rms_px", fr.calib_outline_rms_px},
                               {"outline_max_px", fr.calib_outline_max_px},
                               {"direction_error_deg", StatsJson(fr.direction_error_deg)},
                               {"direction_misses", fr.direction_misses}};
    }
  }
  report["definitions"] = {
      {"relative_error",
       "|L_map / s - L_truth| / max(L_truth, floor), L = mean of R, G, B; floor = " +
           Num(map_options.relative_floor_fraction) +
           " x the median truth luminance; weighted = by solid angle"},
      {"log_psnr_db", "20 log10(range / RMSE of log2 luminance), range " +
                          Num(map_options.psnr_range_stops) + " stops"},
      {"geometric_error_deg",
       "angle between the direction decoded from the map's RGB "
       "(normalize(2 rgb - 1) in the env frame) and the pixel's own"},
      {"energy",
       "solid-angle integral of radiance (per channel and L) over the compared directions, map / "
       "s over truth; bright_energy: the same over the compared directions whose truth L is at "
       "least threshold_luminance, the brightest ones holding min_energy_fraction of the truth's "
       "energy"},
      {"coverage", "solid-angle fraction of the sphere with alpha > 0.5"},
      {"directions", "each map pixel in the first class that applies, in the order listed"}};

  std::string text = report.dump(2) + "\n";
  if (!options.heatmap_path.empty()) {
    WriteOptions wo;
    const std::string ext = Lower(fs::path(options.heatmap_path).extension().string());
    wo.format = ext == ".exr" ? PixelFormat::kHalf : PixelFormat::kUint8;
    WriteImage(options.heatmap_path, mr.heatmap, wo);
  }
  if (!options.json_path.empty()) WriteTextFileAtomic(options.json_path, text);
  return text;
}

std::string ValidationTableFromJson(const std::string& json_text) {
  const json r = json::parse(json_text);
  std::ostringstream os;
  auto num = [](const json& v, double factor, int precision, const char* unit) {
    if (!v.is_number()) return std::string("n/a");
    std::ostringstream s;
    s << std::fixed << std::setprecision(precision) << v.get<double>() * factor << unit;
    return s.str();
  };
  auto pct = [&](const json& v) { return num(v, 100.0, 2, " %"); };
  auto row = [&](const std::string& label, const std::string& value) {
    os << "  " << std::left << std::setw(26) << label << value << "\n";
  };
  const json& t = r.at("truth");
  os << "truth " << t.at("file").get<std::string>() << ": eps " << num(t.at("eps"), 1, 5, "")
     << ", blind cone " << num(t.at("blind_cone_half_angle_deg"), 1, 2, " deg") << ", env "
     << t.at("env").get<std::string>() << "\n";
  if (r.contains("map")) {
    const json& m = r.at("map");
    os << "map " << m.at("file").get<std::string>() << " (" << m.at("projection").get<std::string>()
       << " " << m.at("width") << " x " << m.at("height") << ", from "
       << m.at("projection_source").get<std::string>() << ")\n";
    const json& d = m.at("directions");
    row("coverage (alpha > 0.5)", pct(m.at("coverage").at("valid_fraction")) + " of the sphere");
    row("compared", pct(d.at("compared").at("sphere_fraction")) + " (blind cone " +
                        pct(d.at("blind_cone").at("sphere_fraction")) + ", rim band " +
                        pct(d.at("rim_band").at("sphere_fraction")) + ", outside photo " +
                        pct(d.at("outside_photo").at("sphere_fraction")) + ", map invalid " +
                        pct(d.at("map_invalid").at("sphere_fraction")) + ")");
    const json& rad = m.at("radiometric");
    const json& e = rad.at("relative_error");
    row("relative error", "median " + pct(e.at("weighted_median")) + ", p95 " +
                              pct(e.at("weighted_p95")) + ", mean " + pct(e.at("weighted_mean")));
    const bool identical =
        rad.at("log_rmse_stops").is_number() && rad.at("log_rmse_stops").get<double>() == 0.0;
    row("log PSNR", (identical ? std::string("inf") : num(rad.at("log_psnr_db"), 1, 1, " dB")) +
                        " (RMSE " + num(rad.at("log_rmse_stops"), 1, 4, " stops") + ", range " +
                        num(rad.at("psnr_range_stops"), 1, 0, " stops") + ")");
    row("luminance ratio",
        num(rad.at("luminance_ratio_median"), 1, 4, "") + " (map / truth, median)");
    const json& en = rad.at("energy");
    const json& rgb = en.at("ratio_rgb");
    const std::string channels = rgb.at(0).is_number() ? "R " + num(rgb.at(0), 1, 4, "") + ", G " +
                                                             num(rgb.at(1), 1, 4, "") + ", B " +
                                                             num(rgb.at(2), 1, 4, "") + "; "
                                                       : std::string();
    row("energy ratio", num(en.at("ratio"), 1, 4, "") + " (" + channels +
                            "map / s / truth, integrated over the compared)");
    const json& b = rad.at("bright_energy");
    row("bright energy ratio",
        num(b.at("ratio"), 1, 4, "") + " (the brightest " +
            num(b.at("solid_angle_sr").get<double>() / (4.0 * M_PI), 100.0, 4, " %") +
            " of the sphere, " + pct(b.at("truth_energy_fraction")) + " of the truth energy)");
    const json& g = m.at("geometric");
    if (g.at("available").get<bool>()) {
      const json& ge = g.at("error_deg");
      row("geometric error", "median " + num(ge.at("median"), 1, 3, " deg") + ", p95 " +
                                 num(ge.at("p95"), 1, 3, " deg") + ", max " +
                                 num(ge.at("max"), 1, 3, " deg") + " (weighted median " +
                                 num(ge.at("weighted_median"), 1, 3, " deg") + ")");
    } else {
      row("geometric error", "n/a: " + g.at("note").get<std::string>());
    }
  }
  if (r.contains("detection")) {
    const json& d = r.at("detection");
    os << "detection " << d.at("file").get<std::string>() << "\n";
    row("centre error", num(d.at("center_error_px"), 1, 3, " px"));
    row("semi-axes error", num(d.at("semi_major_error_px"), 1, 3, " px") + " / " +
                               num(d.at("semi_minor_error_px"), 1, 3, " px"));
    row("angle error", num(d.at("angle_error_deg"), 1, 3, " deg"));
    row("outline residual", "rms " + num(d.at("outline_rms_px"), 1, 3, " px") + ", max " +
                                num(d.at("outline_max_px"), 1, 3, " px"));
  }
  if (r.contains("calibration")) {
    const json& c = r.at("calibration");
    os << "calibration " << c.at("file").get<std::string>() << "\n";
    row("axis error", num(c.at("axis_error_deg"), 1, 4, " deg"));
    row("eps error", pct(c.at("eps_rel_error")));
    row("focal error", pct(c.at("focal_rel_error")));
    row("outline residual", "rms " + num(c.at("outline_rms_px"), 1, 3, " px"));
    const json& de = c.at("direction_error_deg");
    row("direction error", "median " + num(de.at("median"), 1, 4, " deg") + ", p95 " +
                               num(de.at("p95"), 1, 4, " deg") + ", max " +
                               num(de.at("max"), 1, 4, " deg"));
  }
  return os.str();
}

}  // namespace mb::synth
