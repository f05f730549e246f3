#include "validate/map_validation.h"

#include <algorithm>
#include <array>
#include <limits>
#include <sstream>
#include <utility>

#include <Eigen/Geometry>
#include <Eigen/LU>

#include "core/check.h"
#include "core/error.h"
#include "core/frames.h"
#include "core/math_util.h"
#include "core/parallel.h"
#include "synth/environment.h"
#include "synth/sensor.h"

namespace mb {
namespace {

using namespace synth;  // NOLINT: the truth's types (Scene, Environment, BallTruth, ...)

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
  const double alpha = AngleBetweenRad(dir_cam, t.ball.axis_in_cam());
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
  if (!IsRotation(output_from_world, kRotationTolerance)) {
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

// What the passes over a map share: the map, its projection and pixel
// weights, the truth, the options.
struct MapContext {
  const Image& map;
  const MapProjection& proj;
  const CubeProjection* cube;  // when the map is a cube layout
  const std::vector<double>& weights;
  const TruthContext& t;
  const MapValidationOptions& options;
  int w, h;
  int num_colour;  // 3, or 1 for a grey map
  int alpha;       // the alpha channel, or -1

  // The map's colour as RGB (a grey map's channel thrice, see EnergySums).
  Eigen::Vector3d MapRgb(int x, int y) const {
    if (num_colour == 1) return Eigen::Vector3d::Constant(map.at(x, y, 0));
    return Eigen::Vector3d(map.at(x, y, 0), map.at(x, y, 1), map.at(x, y, 2));
  }
};

// Per pixel: its class, whether the map holds it (a direction and alpha >
// 0.5), the luminances, and R(theta) * env.scale for decoding directions.
// Floats: what the map holds anyway, and 12 bytes a pixel on maps of 1e7 px.
struct PixelPass {
  std::vector<std::uint8_t> cls;
  std::vector<std::uint8_t> valid;
  std::vector<float> l_map, l_truth, code_gain;
  std::vector<EnergySums> row_energy;  // per row, summed in row order
  std::vector<size_t> compared;        // indices of the compared pixels
};

PixelPass ClassifyPixels(const MapContext& ctx) {
  const size_t n = static_cast<size_t>(ctx.w) * ctx.h;
  const Image& map = ctx.map;
  const int w = ctx.w, h = ctx.h, alpha = ctx.alpha, num_colour = ctx.num_colour;
  const TruthContext& t = ctx.t;
  PixelPass pass;
  pass.cls.assign(n, kNoDirection);
  pass.valid.assign(n, 0);
  pass.l_map.assign(n, 0.0f);
  pass.l_truth.assign(n, 0.0f);
  pass.code_gain.assign(n, 0.0f);
  std::vector<std::uint8_t>& cls = pass.cls;
  std::vector<std::uint8_t>& valid = pass.valid;
  std::vector<float>&l_map = pass.l_map, &l_truth = pass.l_truth, &code_gain = pass.code_gain;
  pass.row_energy.resize(h);
  std::vector<EnergySums>& row_energy = pass.row_energy;
  // Per row, summed in row order: the result does not depend on the threads.
  ParallelRows(h, ctx.options.threads, [&](int y) {
    for (int x = 0; x < w; ++x) {
      const size_t i = static_cast<size_t>(y) * w + x;
      Eigen::Vector3d dir;
      if (!ctx.proj.DirFromPixel(Eigen::Vector2d(x, y), &dir)) continue;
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
      const Eigen::Vector3d rgb =
          TruthRadiance(t, ctx.proj, ctx.cube, x, y, dir, ctx.weights[i], s.gain);
      const Eigen::Vector3d m = ctx.MapRgb(x, y);
      l_truth[i] = static_cast<float>(rgb.mean());
      l_map[i] = static_cast<float>(m.mean());
      code_gain[i] = static_cast<float>(s.gain * t.env_scale);
      row_energy[y].Add(ctx.weights[i], rgb, m);
    }
  });

  for (size_t i = 0; i < n; ++i) {
    if (cls[i] == kCompared) pass.compared.push_back(i);
  }
  return pass;
}

// The classes' pixel counts and solid angles, and the coverage.
void CountClasses(const PixelPass& pass, const std::vector<double>& weights,
                  MapValidationResult* result) {
  MapValidationResult& r = *result;
  const std::vector<std::uint8_t>& cls = pass.cls;
  const std::vector<std::uint8_t>& valid = pass.valid;
  const size_t n = cls.size();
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
}

// The relative error, the luminance ratio (and the fitted scale), the
// log-radiance PSNR; per pixel the relative error for the heat map.
void Radiometric(const MapContext& ctx, const PixelPass& pass, MapValidationResult* result,
                 std::vector<float>* rel_error) {
  MapValidationResult& r = *result;
  const MapValidationOptions& options = ctx.options;
  const std::vector<double>& weights = ctx.weights;
  const std::vector<float>&l_map = pass.l_map, &l_truth = pass.l_truth;
  const std::vector<size_t>& compared = pass.compared;
  r.radiance_scale = options.radiance_scale;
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
      if (!rel_error->empty()) (*rel_error)[i] = static_cast<float>(e);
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
}

// The integrated energy over the compared directions and over the bright
// ones (the header's definition).
void Energy(const MapContext& ctx, const PixelPass& pass, MapValidationResult* result) {
  MapValidationResult& r = *result;
  const MapValidationOptions& options = ctx.options;
  const std::vector<double>& weights = ctx.weights;
  const std::vector<size_t>& compared = pass.compared;
  const std::vector<float>& l_truth = pass.l_truth;
  const int w = ctx.w, h = ctx.h, num_colour = ctx.num_colour;
  const TruthContext& t = ctx.t;
  EnergySums all;
  for (const EnergySums& row : pass.row_energy) all += row;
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
        if (pass.cls[i] != kCompared || pass.l_truth[i] < threshold) continue;
        Eigen::Vector3d dir;
        ctx.proj.DirFromPixel(Eigen::Vector2d(x, y), &dir);
        const Eigen::Vector3d rgb =
            TruthRadiance(t, ctx.proj, ctx.cube, x, y, dir, weights[i], ClassifyTruth(t, dir).gain);
        row_bright[y].Add(weights[i], rgb, ctx.MapRgb(x, y));
      }
    });
    EnergySums bright;
    for (const EnergySums& row : row_bright) bright += row;
    r.bright_energy = FinishEnergy(bright, num_colour == 3, r.radiance_scale, all_truth);
  }
}

// The geometric error of a direction-coded truth, or why there is none; per
// pixel the error for the heat map.
void Geometric(const MapContext& ctx, const PixelPass& pass, const synth::Scene& truth,
               MapValidationResult* result, std::vector<float>* geo_error) {
  MapValidationResult& r = *result;
  const Image& map = ctx.map;
  const std::vector<size_t>& compared = pass.compared;
  const int w = ctx.w, num_colour = ctx.num_colour;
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
    const Eigen::Matrix3d output_from_env = ctx.t.output_from_env;
    std::vector<std::pair<double, double>> vw;
    vw.reserve(compared.size());
    for (size_t i : compared) {
      const int x = static_cast<int>(i % w), y = static_cast<int>(i / w);
      Eigen::Vector3d dir;
      ctx.proj.DirFromPixel(Eigen::Vector2d(x, y), &dir);
      const double g = r.radiance_scale * pass.code_gain[i];
      double error_deg = 180.0;
      if (g > 0.0) {
        const Eigen::Vector3d rgb(map.at(x, y, 0), map.at(x, y, 1), map.at(x, y, 2));
        const Eigen::Vector3d code = 2.0 * rgb / g - Eigen::Vector3d::Ones();
        if (code.norm() >= kMinCodeLength) {
          error_deg = AngleBetweenRad(output_from_env * code.normalized(), dir) * kRadToDeg;
        } else {
          ++r.undecodable_pixels;
        }
      } else {
        ++r.undecodable_pixels;
      }
      vw.emplace_back(error_deg, ctx.weights[i]);
      if (!geo_error->empty()) (*geo_error)[i] = static_cast<float>(error_deg);
    }
    r.geometric_error_deg = ComputeStats(&vw);
  }
}

// The false-colour heat map (map_validation.h).
Image Heatmap(const PixelPass& pass, const MapValidationResult& r,
              const MapValidationOptions& options, const std::vector<float>& rel_error,
              const std::vector<float>& geo_error, int w, int h) {
  const std::vector<std::uint8_t>& cls = pass.cls;
  const size_t n = cls.size();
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
        c = r.geometric_available ? Ramp(geo_error[i] / options.heatmap_max_deg)
                                  : Ramp((std::log10(std::max(rel_error[i], 1e-30f)) + 3.0) / 3.0);
        break;
    }
    for (int k = 0; k < 3; ++k) heat.pixels[i * 3 + k] = c[k];
  }
  return heat;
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
  const MapContext ctx{map, *proj, cube, weights, t, options, w, h, num_colour, alpha};

  MapValidationResult r;
  r.type = type;
  r.width = w;
  r.height = h;
  r.blind_cone_half_angle_deg = t.blind_rad * kRadToDeg;
  r.rim_band_deg = options.rim_band_deg;
  r.psnr_range_stops = options.psnr_range_stops;

  const PixelPass pass = ClassifyPixels(ctx);
  CountClasses(pass, weights, &r);
  std::vector<float> rel_error(options.make_heatmap ? n : 0, NAN);
  std::vector<float> geo_error(options.make_heatmap ? n : 0, NAN);
  Radiometric(ctx, pass, &r, &rel_error);
  Energy(ctx, pass, &r);
  Geometric(ctx, pass, truth, &r, &geo_error);
  if (options.make_heatmap) r.heatmap = Heatmap(pass, r, options, rel_error, geo_error, w, h);
  return r;
}

}  // namespace mb
