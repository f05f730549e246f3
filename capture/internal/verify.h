#pragma once
// Is this outline a mirror ball? The physical evidence around a candidate
// outline (capture/detect.h, stage "verification"); internal.
//
// Near its rim a mirror ball reflects the directions just behind it, which
// the photo shows just outside the outline: the reflection there is the
// surroundings compressed radially without bound (at depth u inside a rim of
// radius r the reflected ray is deflected by about 2 sqrt(2 u / r)) but not
// tangentially (the azimuth about the ball is kept). So, whatever the
// brightness step at the outline:
//  - just inside the outline the image is concentric: its edges run along
//    the outline (radial gradients), far more than outside it;
//  - its variation along the outline follows the surroundings' just outside,
//    at the same azimuths;
//  - inside, the ball shows detail (the whole environment in one disc);
//  - nothing that is itself a closed outline encloses it closely.
// A circle of texture, a reflection inside the ball (a ring lamp, the
// boundary of a reflected wall), a plain disc (an orange, a grey ball, a
// lamp) each lack some of these. The measures are made on the pyramid level
// where the outline has about kVerifyLevelRadius px of radius, in encoded
// luminance, so that they do not depend on the photo's size or exposure.

#include <vector>

#include "capture/internal/pyramid.h"
#include "core/outline.h"

namespace mb::detect_internal {

inline constexpr double kVerifyLevelRadius = 64.0;
// The bands measured reach this fraction of the radius inside and outside.
inline constexpr double kVerifyReach = 0.3;

// Samples of a level along the outline's normals: values(j, k) at point j
// (even in arc length, about one level px apart) and offset t_k = k0 + k px
// along the outward normal. NaN outside the frame.
struct PolarSamples {
  int num_normals = 0;
  int num_offsets = 0;
  int first_offset = 0;       // t of column 0 (level px, <= 0)
  double radius_px = 0.0;     // the outline's equivalent radius (level px)
  double arc_step_px = 0.0;   // spacing of the normals along the outline (level px)
  double noise = 0.0;         // the level's noise
  std::vector<float> values;  // row-major, num_normals x num_offsets
  float at(int j, int k) const { return values[static_cast<size_t>(j) * num_offsets + k]; }
  int column(int t) const { return t - first_offset; }
};

// Samples from -inner_frac to +outer_frac of the radius (level px, at least
// 3 px each side).
PolarSamples SamplePolar(const LumaPlane& plane, double noise, const Ellipse& level_ellipse,
                         double inner_frac, double outer_frac);

struct OutlineEvidence {
  double in_frame = 0.0;  // fraction of the normals whose outline point is in the frame
  // Radial over tangential gradient energy (log, noise removed) in a band
  // just inside the outline and one just outside: a mirror ball's rim is
  // concentric inside (large) and the background isotropic (about 0).
  double concentric_in = 0.0;
  double concentric_out = 0.0;
  // Pearson correlation, over the outline, of the mean just inside and the
  // mean just outside at the same azimuth, after removing the slow trend
  // (the lowest harmonics): the rim shows what lies beside it. In [-1, 1].
  double agreement = 0.0;
  // Median |outside - inside| across the outline over the band's typical
  // gradient: the rim's step, where it has one.
  double step = 0.0;
  // Gradient energy (encoded units^2 per px^2, noise removed) inside over
  // outside: the ball shows the whole environment in one disc.
  double detail_ratio = 0.0;
  // Tangential gradient energy just inside over just outside (log): the
  // rim averages what it reflects radially, so fine texture beside the
  // ball is smoothed inside it (negative); a sharp ball before a blurred
  // background gives the opposite sign.
  double texture_change = 0.0;
  // Fractions of the in-frame normals with a radial edge (a local maximum
  // of the radial difference, above the noise) within 1.5 level px of the
  // outline; the largest such fraction for a concentric curve outside it
  // (3 px to kFarBand of the radius beyond) and inside it; and the median
  // over all offsets (what texture gives by chance).
  // The rim reflects what lies just behind the ball, which the photo shows
  // around it: per sector of the outline, the mean linear luminance just
  // inside it against the mean over a ring outside, as rho * outside with
  // one gain rho (the ball's reflectance near grazing, fitted) and the ring
  // that fits best (the reflection there averages the surroundings over a
  // range that grows with depth). rim_mismatch: the median |log| misfit
  // over the sectors; rim_spread: the median |log| deviation of the
  // outside sectors from their median (how much there was to match).
  double rim_mismatch = 0.0;
  double rim_spread = 0.0;
  double rim_gain = 0.0;
  // Tangential gradient energy (noise removed) over the band outside the
  // outline, as log(1 + energy / floor), floor the level's flat gradient
  // squared, in the sector at the 3/4 quantile of 24 (a stand or an object
  // in a few sectors does not count): 0 for featureless surroundings (a
  // plain wall, whatever edge concentric with the outline it holds: the
  // ball's rim beyond the edge of the wall's reflection), a few for any
  // texture.
  double surround_texture = 0.0;
  // The median |log| deviation, over sectors of the outline, of the mean
  // linear luminance over that band from their median: how much the
  // surroundings' brightness changes around the outline (0 for a plain wall,
  // about 0.1 for a sky's gradient). Sector means average out the noise.
  double surround_spread = 0.0;
  double support = 0.0;
  double outer_support = 0.0;
  double inner_support = 0.0;
  double chance_support = 0.0;
  int num_normals = 0;
};

OutlineEvidence MeasureOutline(const Pyramid& pyr, const Ellipse& photo_ellipse);

}  // namespace mb::detect_internal

namespace mb::detect_internal {

// The photo's colour in and around an outline (linear RGB, sparse samples):
// a mirror shows its surroundings, so its colours and its range of
// brightness are theirs; an orange, a lamp, a painted disc are of one hue.
struct ColourEvidence {
  double saturation_in = 0.0;   // mean (max - min) / max of the channels inside
  double saturation_out = 0.0;  // the same over a ring outside (1.1 to 1.6 radii)
  double range_in = 0.0;        // log10(p95 / p5) of the luminance inside
  double range_out = 0.0;       // ... outside
  // Spread of the chromaticity (r, g) / (r + g + b) (RMS distance from
  // its mean): a mirror's colours are its surroundings', a painted or
  // diffuse disc's are one hue.
  double chroma_spread_in = 0.0;
  double chroma_spread_out = 0.0;
};
ColourEvidence MeasureColour(const Image& photo, const Ellipse& photo_ellipse);

}  // namespace mb::detect_internal
