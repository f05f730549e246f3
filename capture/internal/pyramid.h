#pragma once
// The detector's luminance pyramid (capture/detect.h, stage 1); internal.
//
// One pass over the photo averages it into F x F blocks (the "fine" level,
// long side <= kFineMaxSide whatever the photo's size), halved down to the
// coarse level (long side <= DetectOptions::coarse_size_px). The levels are
// sRGB-encoded luminance (linear photos scaled so that `white` is 1):
// perceptual values make voting and verification equally sensitive in
// shadows and highlights. Only the passes on the photo's own pixels use
// linear luminance (detect_edges.h PhotoLuma).

#include <vector>

#include "capture/detect_edges.h"
#include "core/image.h"
#include "core/outline.h"

namespace mb::detect_internal {

// The fine level's long side (px): every photo of a scene, whatever its
// resolution, is searched on about the same levels.
inline constexpr int kFineMaxSide = 1024;

// The structure tensor of a level: smoothed squared gradients gx^2, gx gy,
// gy^2 (encoded units per px, squared), row-major.
struct StructureTensor {
  int w = 0, h = 0;
  std::vector<float> xx, xy, yy;
  // The energy of the gradients along the unit direction (ux, uy) and
  // across it, bilinearly at (x, y) (level px, inside the level).
  void Energies(double x, double y, double ux, double uy, double* along, double* across) const;
};

struct Pyramid {
  std::vector<LumaPlane> levels;  // finest (block factor F) first, coarsest last
  std::vector<double> noise;      // per level, of its encoded values
  // Per level, its texture channel: log local gradient energy (see
  // pyramid.cc TextureChannel), on which a rim without a brightness step
  // (a perfect mirror before what it reflects) is still an edge.
  std::vector<LumaPlane> texture;
  std::vector<StructureTensor> structure;  // per level
  double white = 1.0;                      // linear luminance encoded as 1
  double photo_noise = 0.0;                // of the photo's linear luminance
  float clip_value = 0.0f;                 // channel value of clipped pixels (0: none, HDR)
};

// Levels until the long side is <= coarse_size_px (or the short side would
// drop below 24 px), with each level's noise (at least a half float's
// rounding at white). photo_noise and clip_value are left for the caller.
Pyramid BuildPyramid(const Image& photo, int coarse_size_px, int threads);

// The value at which the photo's channels clip: the largest value found on a
// sparse grid if at least 1e-3 of the samples sit at it, else 0 (a linear
// HDR photo).
float ClipValue(const Image& photo);

// The coarsest level on which a ball of photo_radius has at least `radius`
// level px (the finest if none); its index in *index.
const LumaPlane& LevelForRadius(const Pyramid& pyr, double photo_radius, double radius, int* index);

// An ellipse in a level's coordinates (photo = F level + (F-1)/2), and back;
// a null plane is the photo itself.
Ellipse ToLevel(const Ellipse& e, const LumaPlane* plane);
Ellipse ToPhoto(const Ellipse& e, const LumaPlane* plane);

// A circle as an Ellipse.
Ellipse CircleEllipse(const Eigen::Vector2d& center, double radius);

}  // namespace mb::detect_internal
