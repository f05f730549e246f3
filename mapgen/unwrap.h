#pragma once
// Resampling a mirror-ball photo into a map (DESIGN.md section 5).
//
// For each output pixel: direction in the output frame -> world -> camera
// frame (core/frames.h) -> the ball's forward map (core/mirror_ball.h) -> view
// ray -> photo pixel (core/camera.h) -> filtered sample of the photo.
//
// Filters:
//  - nearest: the photo pixel whose centre is closest;
//  - bilinear: the fast path; sharp where the map magnifies the photo, aliased
//    where it minifies it;
//  - adaptive (default): the footprint of the output pixel in the photo is
//    the parallelogram spanned by the columns of the Jacobian J of (map pixel
//    -> photo pixel), from central differences of the exact mapping. It is
//    box-filtered with ceil(|J_u|) x ceil(|J_v|) stratified bilinear samples
//    (capped by max_supersample), placed with the linearised mapping. The ball
//    image is very anisotropic (tangential/radial stretch 2 at 90 degrees from
//    the camera, 130 at 170 degrees), which the per-axis counts follow.
//
// Channels out: the photo's colour channels (1 or 3), then A (validity: 1
// where the ball shows the direction, 0 in the blind cone, outside the photo,
// in the rim band, or under the mask), then optionally D (sampling density:
// photo pixels per steradian). In the rim band the colour is still written
// (A = 0 says it is not to be trusted); in the blind cone and outside the
// photo it is 0.
//
// Deterministic: every output pixel is computed on its own from the same
// inputs, so the output is bit-identical for any thread count.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>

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

  // Empty if usable, otherwise what is wrong.
  std::string ValidationError() const;
};

// What the map covers, as fractions of the sphere of directions (solid angle,
// estimated over the output pixels).
struct UnwrapStats {
  double valid_fraction = 0.0;          // A = 1
  double blind_cone_fraction = 0.0;     // hidden behind the ball
  double outside_photo_fraction = 0.0;  // the ball's image leaves the frame there
  double rim_band_fraction = 0.0;       // masked as the rim band
  double rim_band_px = 0.0;             // width of the rim band on the photo, px
  double max_supersample_used = 0.0;    // largest per-axis count used
};

// The rim band's width on the photo in pixels (along the outline's normal, at
// the outline's circle-equivalent radius), for a band of rim_band_deg.
double RimBandWidthPx(const Camera& camera, const MirrorBall& ball, double rim_band_deg);

// Throws InputError for an empty photo or bad options; CHECKs that the photo
// has the camera's size (callers validate calibrations against photos first).
Image UnwrapBall(const Image& photo_linear, const Camera& camera, const MirrorBall& ball,
                 const MapProjection& target, const UnwrapOptions& options,
                 UnwrapStats* stats = nullptr);

}  // namespace mb
