#pragma once
// The environment a synthetic ball reflects: a lat-long image or a generator,
// looked up by direction in the environment's own frame (synth/scene.h) with a
// filter that matches the footprint of the ray.
//
// Lat-long convention: OpenEXR's LatLongMap exactly (docs/conventions.md),
// implemented here on purpose instead of reusing mapgen/ (the renderer must
// be independent of the pipeline it validates). For pixel (px, py) of a W x H
// image, centre of pixel (0, 0) at (0, 0):
//     lon = -2 pi (px / (W - 1) - 1/2),   lat = -pi (py / (H - 1) - 1/2),
//     dir = (sin(lon) cos(lat), sin(lat), cos(lon) cos(lat)).
// Columns 0 and W - 1 are both the seam at -Z (edge-sampled), rows 0 and
// H - 1 are the poles. Lookups wrap in longitude and clamp in latitude.
//
// Filtering (files): a mip pyramid of lat-long levels, each about half the
// previous size, each texel the solid-angle weighted mean of the finer texels
// under its cell (so every level has the same mean radiance over the sphere).
// Lookup(dir, footprint) picks the level whose latitude spacing equals the
// footprint (trilinear between two levels, bilinear within one) and, where
// the meridians converge near the poles, averages up to kMaxLongitudeTaps
// bilinear taps along the footprint's longitude extent.
//
// Generators are evaluated analytically, filtered over a square footprint:
// constant and direction are linear in the direction (a symmetric footprint
// averages to the value at its centre, so they are point-sampled), the
// checker is box-filtered separably in latitude and longitude (the integral
// of a square wave is a triangle wave), the sky gradient is smooth and the
// sun's disc is convolved with a Gaussian filter of sigma 0.6 footprints
// (closed forms that keep its energy exactly; samples spaced by their
// footprint then see all of it, to 0.3 %, whatever the resolution).

#include <memory>
#include <vector>

#include <Eigen/Core>

#include "core/image.h"
#include "synth/scene.h"

namespace mb::synth {

// Continuous lat-long pixel position of a direction (any non-zero length) and
// back, in the convention above.
Eigen::Vector2d LatLongPixelFromDir(const Eigen::Vector3d& dir, int width_px, int height_px);
Eigen::Vector3d DirFromLatLongPixel(const Eigen::Vector2d& pixel, int width_px, int height_px);

// Environment taps per footprint (LookupFootprint), at most.
inline constexpr int kMaxAnisotropy = 32;

class Environment {
 public:
  static constexpr int kMaxLongitudeTaps = 8;

  // Loads the file of a kFile spec (throws InputError naming env.file and the
  // problem: missing, unreadable, not a lat-long shape, non-finite pixels).
  // The spec must pass ValidateScene's env checks.
  static Environment Create(const EnvSpec& spec);
  // A file environment from an image already in memory (linear RGB or grey).
  static Environment FromLatLongImage(const Image& image, double scale = 1.0);

  // Radiance (linear RGB) from dir_in_env (unit), averaged over a square
  // footprint whose side is `footprint_rad` radians (0: a point sample).
  Eigen::Vector3f Lookup(const Eigen::Vector3d& dir_in_env, double footprint_rad) const;

  // The average over a sample's footprint: the parallelogram spanned by dx
  // and dy (the changes of direction to the neighbouring samples, any frame
  // as long as it is the environment's) around dir (unit). Up to
  // kMaxAnisotropy taps along the longer side, each filtered over the
  // shorter one; a single Lookup when the footprint is nearly square. This
  // is what the renderer uses per sample (synth/render.h).
  Eigen::Vector3d LookupFootprint(const Eigen::Vector3d& dir_in_env, Eigen::Vector3d dx,
                                  Eigen::Vector3d dy) const;

  // True for generators whose radiance is linear in the direction (constant,
  // direction): filtering does not change them, callers may point-sample.
  bool linear_in_direction() const;

  // The environment as a W x H lat-long image in the convention above, each
  // texel filtered over its own latitude spacing (for validators and
  // previews). For a file environment of the same size, the file itself
  // (times scale).
  Image BakeLatLong(int width_px, int height_px) const;

  int num_levels() const { return levels_ ? static_cast<int>(levels_->size()) : 0; }
  const Image& level(int i) const { return (*levels_)[i]; }

 private:
  Eigen::Vector3f LookupFile(const Eigen::Vector3d& dir, double footprint_rad) const;
  Eigen::Vector3f LookupLevel(int level, double lon, double lat, double cos_lat,
                              double footprint_rad) const;
  Eigen::Vector3f LookupChecker(const Eigen::Vector3d& dir, double footprint_rad) const;
  Eigen::Vector3f LookupSky(const Eigen::Vector3d& dir, double footprint_rad) const;

  EnvSpec spec_;
  Eigen::Vector3d sun_dir_ = Eigen::Vector3d::UnitY();  // unit
  std::shared_ptr<const std::vector<Image>> levels_;    // files: RGB mip levels
};

}  // namespace mb::synth
