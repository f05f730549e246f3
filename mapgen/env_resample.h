#pragma once
// Resampling a lat-long environment (OpenEXR convention, see
// mapgen/projection.h) into any other map: the `mirrorball convert` command,
// and the reference maps the validator compares against.
//
// Each output pixel averages k x k stratified sub-samples of its own square,
// with k chosen per pixel from the ratio of the output pixel's angular size to
// the source texel's (so downsampling does not alias and upsampling costs one
// bilinear lookup per pixel). Sub-samples where the output map holds no
// direction (outside a disc, empty cross cells) contribute nothing; the alpha
// channel is the fraction that had one (1 inside, 0 outside, partial on the
// rim of a disc).

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/image.h"
#include "mapgen/projection.h"

namespace mb {

struct EnvResampleOptions {
  // Active rotation of the environment: dir_in_output = rotation *
  // dir_in_source (core/frames.h). Default identity.
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  // Upper bound on sub-samples per axis and pixel. Default 6; 1..16.
  int max_supersample = 6;
  // Worker threads; 0 = hardware concurrency. The output does not depend on it.
  int threads = 0;
};

// Bilinear lookup in a lat-long image (wrapping across the seam, clamped at
// the poles), `channels` values written to *out (at most 4 channels used).
void SampleLatLongBilinear(const Image& latlong, const Eigen::Vector3d& dir_in_map, float* out);

// Returns an image of target's size with the source's colour channels (up to 3;
// a single channel is kept single) plus alpha. Throws InputError for a source
// that is not a usable lat-long (smaller than 2 x 2).
Image ResampleLatLong(const Image& latlong, const MapProjection& target,
                      const EnvResampleOptions& options = {});

}  // namespace mb
