#pragma once
// Validating a map against the truth of a synthetic render (synth/scene.h,
// the truth JSON written by synth/render.h; docs/algorithms.md, validation).
//
// A map pixel (x, y) of projection P (mapgen/projection.h) shows the
// direction d_out = P.DirFromPixel(x, y) in the map's output frame. With the
// map's output_from_world M (the `mirrorball:output_from_world` attribute,
// row-major, dir_in_output = M dir_in_world; identity if absent):
//     d_world = M^T d_out,   d_cam = WorldFromCam()^T d_world   (core/frames.h),
//     d_env   = env_from_world d_world                          (synth/scene.h).
// Truth radiance (linear RGB):
//     T(d_out) = R(theta) * Env(d_env, footprint)
// where Env is synth::Environment::Lookup filtered over the pixel's footprint
// (below), theta the incidence angle at which the truth ball shows d_world
// (MirrorBall::ViewDirection of the truth axis and eps), R the truth
// reflectance (synth::BallReflectance: constant or Fresnel). R is left out
// when `truth_includes_reflectance` is false (maps corrected for it).
//
// Footprint: the pixel's footprint on the sphere is the pair of direction
// differences across the pixel, d(x + 1/2, y) - d(x - 1/2, y) and
// d(x, y + 1/2) - d(x, y - 1/2) (cube faces: in the face's own plane, across
// cube edges; one-sided where the map ends, e.g. at a disc's rim).
// Environment files: the truth is the mean radiance over the footprint, a box
// filter over the parallelogram (what an energy-preserving map texel holds):
// n_x x n_y taps on a regular grid, n = ceil(side / the file's latitude
// spacing) per side (at most kMaxTruthTapsPerAxis), each a Lookup with the tap
// spacing as its footprint (bilinear at the finest level while the tap
// spacing is below the file's). A single Lookup at the footprint's size would
// not do: its mip-trilinear filter has about three times the variance of the
// box (the level's own box plus the bilinear tent), which made the truth of
// coarse maps blurrier than the maps. Generators are filtered as the renderer
// filters its samples (synth/render.h): round(major / minor) taps (at most
// synth::kMaxAnisotropy) along the longer axis, each a square footprint of the
// shorter side (closed forms that are box-like, synth/environment.h);
// generators linear in the direction (constant, direction) are point-sampled
// (filtering does not change them).
//
// Each map pixel falls in exactly one class, the first that applies:
//   no direction   the map holds none there (outside a disc, an empty cross cell)
//   blind cone     angle(d_cam, truth axis) < asin(eps)
//   rim band       angle(d_cam, truth axis) < asin(eps) + rim_band_deg
//   outside photo  the truth ball shows d_cam at a photo position outside the
//                  truth frame (Camera::Contains), or not at all (lens model)
//   map invalid    the map's alpha channel <= 0.5 (when it has one)
//   map non-finite a colour value is NaN or infinite
//   compared       everything else: the directions the ball really showed
//                  that the map claims to hold.
// The blind cone, rim band and outside-photo masks use the truth geometry
// (core's MirrorBall forward map and Camera at the truth values), not the
// pipeline's fit.
//
// Weights: every pixel has the solid angle it stands for, computed from the
// projection (MapPixelSolidAngles), so statistics are over the sphere of
// directions, not over pixels. "Weighted" statistics use these weights;
// "per pixel" statistics count pixels. Quantiles are nearest-rank: the
// smallest value whose cumulative weight (or count) reaches q of the total.
//
// Coverage = (solid angle of pixels with a direction and alpha > 0.5) / 4 pi
// (of the whole sphere, whatever the truth says). Blind cone etc. are
// reported as fractions of the sphere and pixel counts.
//
// Radiometric error, over compared pixels, on the channel-averaged luminance
// L = (R + G + B) / 3 (a grey map: its one colour channel):
//     e = |L_map / s - L_truth| / max(L_truth, floor)
//     floor = relative_floor_fraction * (weighted median of L_truth over the
//             compared pixels)
// with s = radiance_scale (or, with fit_scale, the weighted median of
// L_map / L_truth over compared pixels whose L_truth >= floor). Reported:
// weighted median, p95 and mean of e, per-pixel median, p95, max, and the
// weighted median of L_map / L_truth (before s: an exposure mismatch shows
// here). Log-radiance PSNR:
//     l = log2(max(L, floor)),   RMSE = sqrt(weighted mean of (l_map/s - l_truth)^2)
//     PSNR = 20 log10(psnr_range_stops / RMSE)  dB
// (range in stops: 16 by default, about the range of an outdoor HDR map with
// the sun; PSNR 40 dB is an RMS error of 0.16 stops, 60 dB of 0.016 stops).
//
// Integrated energy, over the compared pixels C (the directions every
// statistic here is over), with w the pixel solid angles (sr):
//     E_map[c] = sum_C w map_c / s,   E_truth[c] = sum_C w T_c   (radiance x sr)
// per colour channel c and for L; energy ratio = E_map / E_truth (1: no energy
// lost or added; a grey map has the luminance ratio only). The bright
// directions B are the compared pixels with L_truth >= L_b, where L_b is the
// largest truth luminance such that the pixels at or above it hold at least
// bright_energy_fraction of E_truth[L] (ties all in: a constant truth puts
// every pixel in B). The ratio over B shows a sun the map lost, clipped or
// spread: the total over C dilutes it to the sun's share of the energy, and
// the median ratio does not see it. Pixels count whole (alpha > 0.5, as
// everywhere here), not weighted by alpha: colour is not premultiplied (unwrap
// writes alpha 0 or 1; a resampled disc map's rim texel holds the mean over
// its part inside the disc, whose solid angle its weight already is), so an
// alpha weight would count that part twice.
//
// Geometric error, for a truth environment of generator "direction" (radiance
// 0.5 (d_env + 1) * env.scale, synth/scene.h; the env rotation is applied
// before the coding, so the code is in the env frame): over compared pixels,
//     c = rgb_map / (s * R(theta) * env.scale)   (R left out as above)
//     d_env' = normalize(2 c - 1),   d_out' = M env_from_world^T d_env'
//     error = angle(d_out', d_out) in degrees
// Reported per pixel (median, p95, max) and weighted (median, p95, mean).
// A pixel whose 2c - 1 is (nearly) zero cannot be decoded: it counts as 180
// degrees and is counted in `undecodable_pixels`.
//
// Heat map (optional): an RGB image of the map's size, linear values of a
// false-colour scale (dark blue, blue, green, yellow, red) for compared
// pixels: the geometric error from 0 to heatmap_max_deg when available,
// otherwise log10 of the relative error from -3 (0.1 %) to 0 (100 %);
// mid grey for pixels excluded by the truth (blind cone, rim band, outside
// photo), dark magenta for map invalid / non-finite, black where the map holds
// no direction.
//

#include <cmath>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/image.h"
#include "core/map_io.h"
#include "mapgen/projection.h"
#include "synth/scene.h"
#include "validate/error_stats.h"

namespace mb {

// Taps per footprint side of the truth's box filter over environment files.
inline constexpr int kMaxTruthTapsPerAxis = 16;

struct MapValidationOptions {
  // Directions within this angle (degrees) of the truth blind cone are not
  // compared: the ball shows them in its outermost ring where resolution
  // collapses (docs/conventions.md, mirror geometry). In [0, 45]. Default 3.
  double rim_band_deg = 3.0;
  // Index of the map's validity (alpha) channel, or -1 for none (every
  // direction the map holds is valid). RunValidate sets it from the channel
  // named "A". Default -1.
  int alpha_channel = -1;
  // The map is expected to hold radiance_scale * truth radiance (e.g. the
  // exposure time times gain of one unmerged frame). > 0. Default 1.
  double radiance_scale = 1.0;
  // Replace radiance_scale by the weighted median of L_map / L_truth (for maps
  // whose absolute exposure is unknown). Default false.
  bool fit_scale = false;
  // Whether the truth includes the ball's reflectance (true: what a map
  // resampled from the photo holds; false: a map corrected for it). Default true.
  bool truth_includes_reflectance = true;
  // Floor of the relative error's denominator, as a fraction of the median
  // truth luminance. In (0, 1]. Default 0.01.
  double relative_floor_fraction = 0.01;
  // The range in the log-radiance PSNR, in stops (log2 units). > 0. Default 16.
  double psnr_range_stops = 16.0;
  // Produce MapValidationResult::heatmap. Default false.
  bool make_heatmap = false;
  // The bright directions of the energy ratio hold at least this fraction of
  // the truth's energy over the compared directions. In (0, 1]. Default 0.01.
  double bright_energy_fraction = 0.01;
  // Top of the heat map's scale for the geometric error, degrees. > 0. Default 5.
  double heatmap_max_deg = 5.0;
  // Worker threads for the per-pixel pass; 0: hardware concurrency. In
  // [0, 256]. Does not change the result. Default 0.
  int threads = 0;

  // Empty if usable, otherwise what is wrong (with the option's name).
  std::string ValidationError() const;
};

// The solid-angle integral of radiance over a set of pixels (see the header
// comment). Ratios are NaN where they cannot be formed (no truth energy, or
// the colour channels of a grey map, whose map_rgb is NaN too).
struct EnergyStats {
  std::int64_t pixels = 0;
  double solid_angle_sr = 0.0;
  Eigen::Vector3d truth_rgb = Eigen::Vector3d::Zero();       // radiance x sr
  Eigen::Vector3d map_rgb = Eigen::Vector3d::Constant(NAN);  // after s
  double truth_luminance = 0.0;                              // radiance x sr
  double map_luminance = NAN;                                // after s
  // Of the truth's luminance energy over all compared pixels.
  double truth_energy_fraction = NAN;
  Eigen::Vector3d ratio_rgb = Eigen::Vector3d::Constant(NAN);  // map / truth
  double ratio = NAN;                                          // luminance
};

struct MapValidationResult {
  MapType type = MapType::kLatLong;
  int width = 0;
  int height = 0;
  double total_solid_angle_sr = 0.0;  // sum of the pixel weights (4 pi)

  // Coverage: fraction of the sphere with a direction and alpha > 0.5.
  double coverage_fraction = 0.0;
  // Of the directions the ball really showed (not blind cone, rim band,
  // outside photo), the fraction (by solid angle) the map holds as valid.
  double shown_coverage_fraction = 0.0;
  // Fraction of the sphere the map claims valid although the truth ball did
  // not show it (blind cone or outside the photo; not the rim band).
  double claimed_unseen_fraction = 0.0;

  // The classes (see the header comment), each pixel in the first that applies.
  DirectionCount no_direction;
  DirectionCount blind_cone;
  DirectionCount rim_band;
  DirectionCount outside_photo;
  DirectionCount map_invalid;
  DirectionCount map_nonfinite;
  DirectionCount compared;
  double blind_cone_half_angle_deg = 0.0;  // asin(eps) of the truth
  double rim_band_deg = 0.0;

  // Radiometric.
  double radiance_scale = 1.0;          // s used
  double luminance_ratio_median = NAN;  // weighted median of L_map / L_truth, before s
  double relative_error_floor = 0.0;    // luminance (truth units)
  ErrorStats relative_error;            // fraction (0.01 = 1 %)
  double log_rmse_stops = NAN;
  double log_psnr_db = NAN;  // +inf for identical maps
  double psnr_range_stops = 0.0;
  EnergyStats energy;                       // over the compared pixels
  EnergyStats bright_energy;                // over the bright directions
  double bright_energy_fraction = 0.0;      // the option used
  double bright_threshold_luminance = NAN;  // L_b, truth units

  // Geometric (direction-coded truth only).
  bool geometric_available = false;
  std::string geometric_note;  // why not, when not available
  ErrorStats geometric_error_deg;
  std::int64_t undecodable_pixels = 0;

  Image heatmap;  // when options.make_heatmap
};

// The solid angle (sr) each pixel of the projection stands for; 0 where the
// map holds no direction. Lat-long and cube: the exact solid angle of the
// pixel's cell clipped to the map's parameter domain (edge-sampled texels on
// the seam, poles and cube edges get their half or quarter cells), so the sum
// is 4 pi to rounding. Angular and sphere maps: the projection's Jacobian
// (pi sin(pi r) / r and 4 per unit disc area) integrated over the part of the
// pixel inside the disc with 4 x 4 sub-samples, for pixels whose centre is in
// the disc, then scaled to sum to 4 pi.
std::vector<double> MapPixelSolidAngles(const MapProjection& projection);

// The projection of a map of this type and size. Throws InputError when the
// size does not fit the type (a cube strip must be N x 6N, a cross 4N x 3N or
// 3N x 4N, angular and sphere maps square, everything at least 2 px a side).
std::unique_ptr<MapProjection> ProjectionForMap(MapType type, int width_px, int height_px);

// The truth as a map: RGB truth radiance T(d_out) (times radiance_scale) at
// every pixel with a direction, plus A = 1 where the truth ball really showed
// the direction (not blind cone, rim band or outside the photo), else 0.
// Throws InputError like ValidateMap.
Image TruthMap(const synth::Scene& truth, MapType type, int width_px, int height_px,
               const Eigen::Matrix3d& output_from_world, const MapValidationOptions& options);

// Compares a map (linear radiance; colour in channels 0..2, or 0 for grey)
// with the truth. Throws InputError for bad options, a truth that does not
// validate (ValidateScene) or whose environment file cannot be read, a map
// whose size does not fit `type`, a map without colour channels, or an
// output_from_world that is not a rotation.
MapValidationResult ValidateMap(const Image& map, MapType type,
                                const Eigen::Matrix3d& output_from_world, const synth::Scene& truth,
                                const MapValidationOptions& options);

// What a fit produced: the outline of a detection and/or the camera and ball
}  // namespace mb
