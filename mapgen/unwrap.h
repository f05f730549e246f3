#pragma once
// Resampling a mirror-ball photo into a map (docs/algorithms.md, resampling).
//
// For each output pixel: direction in the output frame -> world -> camera
// frame (core/frames.h) -> the ball's forward map -> view ray -> photo pixel
// (core/camera.h) -> filtered sample of the photo. The forward map is the
// exact finite-distance one of core/mirror_ball.h, evaluated through its
// tabulated 1-D relation (mapgen/forward_map.h, within 1e-6 px of the Newton
// solve).
//
// Filters:
//  - nearest: the photo pixel whose centre is closest;
//  - bilinear: the fast path; sharp where the map magnifies the photo, aliased
//    where it minifies it;
//  - adaptive (default): the footprint of the output pixel in the photo is
//    the parallelogram spanned by the columns of the Jacobian J of (map pixel
//    -> photo pixel), from central differences of the mapping over the pixel
//    (at its edge midpoints x +- 1/2, y +- 1/2, one-sided where the mapping
//    stops). It is box-filtered with ceil(|J_u|) x ceil(|J_v|) stratified
//    bilinear samples (capped by max_supersample), placed with the linearised
//    mapping. The ball image is very anisotropic (tangential/radial stretch 2
//    at 90 degrees from the camera, 130 at 170 degrees), which the per-axis
//    counts follow.
//
// Channels out, in order: the photo's colour channels (1 or 3: "Y" or "R",
// "G", "B"), then "A" (validity: 1 where the ball shows the direction, 0 in
// the blind cone, outside the photo, in the rim band, or where the photo mask
// marks the whole footprint invalid), then optionally "D" (sampling density:
// photo pixels per steradian), then "clipped" when a photo mask is given and
// marks any pixel as clipped (the fraction, in [0, 1], of the footprint's
// filter weight on clipped photo pixels: the colour there is a lower bound).
// In the rim band the colour is still written (A = 0 says it is not to be
// trusted); in the blind cone and outside the photo it is 0.
//
// Photo mask (optional, for merged brackets): one value per photo pixel,
// row-major, width * height: kPhotoMaskOk (0), kPhotoMaskClipped (1: clipped
// in every exposure, the value is a lower bound; it is used, and counted in
// "clipped"), kPhotoMaskInvalid (2: no data; it gets no weight). Filters
// weigh each bilinear tap, so invalid pixels never contribute: the weights
// are renormalised over the valid taps of the footprint, and a texel whose
// footprint has no valid tap gets colour 0 and A = 0.
//
// Deterministic: every output pixel is computed on its own from the same
// inputs (values shared between neighbouring pixels, such as the mapping at a
// common pixel edge, are pure functions of their position), so the output is
// bit-identical for any thread count.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/camera.h"
#include "core/image.h"
#include "core/mirror_ball.h"
#include "mapgen/projection.h"

namespace mb {

enum class SampleFilter { kNearest, kBilinear, kAdaptive };
// How directions are found in the photo.
enum class BallMapping {
  kFiniteDistance,  // the exact forward map at the ball's real eps (default)
  kOrthographic,    // what other tools do: the outline's circle-equivalent is
                    // taken for an orthographic image of the ball seen along the
                    // optical axis (eps = 0); for comparison only
};

bool SampleFilterFromName(const std::string& name, SampleFilter* filter);
std::string SampleFilterName(SampleFilter filter);

// Photo mask values (see the header comment).
inline constexpr std::uint8_t kPhotoMaskOk = 0;
inline constexpr std::uint8_t kPhotoMaskClipped = 1;
inline constexpr std::uint8_t kPhotoMaskInvalid = 2;

// Largest map UnwrapBall makes, in pixels (a 16384 x 8192 lat-long; about
// 2 GB of float RGBA).
inline constexpr std::int64_t kMaxUnwrapMapPixels = std::int64_t{16384} * 8192;

struct UnwrapOptions {
  SampleFilter filter = SampleFilter::kAdaptive;
  BallMapping mapping = BallMapping::kFiniteDistance;
  // dir_in_output = rotation * WorldFromCam() * dir_in_cam. Default identity.
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  // Directions within this angle (degrees) of the blind cone's edge, which the
  // ball shows in its outermost ring where resolution collapses, get A = 0.
  // Default 2; 0..45.
  double rim_band_deg = 2.0;
  // Upper bound on adaptive sub-samples per axis. Default 8; 1..32.
  int max_supersample = 8;
  // Append the sampling-density channel D. Default false.
  bool density_channel = false;
  // Worker threads; 0 = all cores. Never changes the output.
  int threads = 0;
  // Optional photo mask (see the header comment): photo width * height
  // values, not owned; nullptr = every pixel ok. Default nullptr.
  const std::vector<std::uint8_t>* photo_mask = nullptr;

  // Empty if usable, otherwise what is wrong.
  std::string ValidationError() const;
};

// What the map covers, as fractions of the sphere of directions (solid angle,
// estimated over the output pixels).
struct UnwrapStats {
  double valid_fraction = 0.0;             // A = 1
  double blind_cone_fraction = 0.0;        // hidden behind the ball
  double outside_photo_fraction = 0.0;     // the ball's image leaves the frame there
  double rim_band_fraction = 0.0;          // masked as the rim band
  double masked_fraction = 0.0;            // the photo mask leaves no valid tap (A = 0)
  double clipped_fraction = 0.0;           // valid (A = 1) with a clipped share > 0
  double rim_band_px = 0.0;                // width of the rim band on the photo, px
  double max_supersample_used = 0.0;       // largest per-axis count used
  std::vector<std::string> channel_names;  // of the map, in order (header comment)
};

// The rim band's width on the photo in pixels (along the outline's normal, at
// the outline's circle-equivalent radius), for a band of rim_band_deg.
double RimBandWidthPx(const Camera& camera, const MirrorBall& ball, double rim_band_deg);

// The rim band from the fit's uncertainty (what `unwrap` uses). The band is
// the widest of three:
//  - floor_deg (the user's --rim-band-deg, default 2);
//  - the outermost floor_px pixels of the ball's image (RimBandWidthPx), whose
//    photo pixels mix the ball with what lies around it (the anti-aliased
//    edge), and which bilinear taps reach into;
//  - the directions whose predicted error exceeds max_error_deg (default
//    0.25, the p95 misregistration target of the resampler; the first
//    incidence theta, scanned from the centre outwards in steps of 0.045
//    degrees, where it does). The predicted error at incidence theta is
//    the root sum of squares of the largest change of the reflected
//    direction of a fixed view ray at theta when eps moves by +-eps_sigma_rel
//    (relative) and when the axis moves by axis_sigma_deg towards, away from
//    or across the ray's meridian (core's exact backward map at the moved
//    parameters; a ray that misses the moved ball is in the band). Near the
//    rim the error grows as 2 sigma_eps tan(theta) and 2 sigma_axis /
//    (eps cos(theta)) (docs/conventions.md, mirror geometry: the rim is ill-conditioned).
// The band is capped at 45 degrees (the option's limit), which a fit whose
// predicted error exceeds the threshold even at the ball's centre reaches;
// RimBandChoice::reason says so.
struct RimBandRule {
  double floor_deg = 2.0;       // degrees, in [0, 45]
  double floor_px = 1.0;        // photo pixels along the outline's normal, >= 0
  double max_error_deg = 0.25;  // degrees, > 0
};
struct RimBandChoice {
  double band_deg = 0.0;          // the band used, degrees beyond the blind cone (<= 45)
  double band_px = 0.0;           // its width on the photo (RimBandWidthPx)
  double floor_px_deg = 0.0;      // the floor_px part, degrees
  double uncertainty_deg = 0.0;   // the uncertainty part, degrees (0 without sigmas)
  double center_error_deg = 0.0;  // predicted error at the ball's centre
  std::string reason;             // which part decided, in words
};
RimBandChoice RimBandFromFit(const Camera& camera, const MirrorBall& ball, double axis_sigma_deg,
                             double eps_sigma_rel, const RimBandRule& rule = {});

// Throws InputError for an empty photo, bad options, a map larger than
// kMaxUnwrapMapPixels, a photo mask of the wrong size or with values > 2;
// CHECKs that the photo has the camera's size (callers validate calibrations
// against photos first).
Image UnwrapBall(const Image& photo_linear, const Camera& camera, const MirrorBall& ball,
                 const MapProjection& target, const UnwrapOptions& options,
                 UnwrapStats* stats = nullptr);

}  // namespace mb
