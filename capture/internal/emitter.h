#pragma once
// Is a found outline a light (a lamp, the sun) rather than a mirror ball?
// Internal to the detector (capture/detect.h).
//
// A mirror reflects its surroundings, and near its rim it reflects what is
// just around it; so the darker part of a ball is never far brighter than
// the brighter part of its surroundings. A lamp is: every pixel of its disc
// outshines its surroundings. The test compares the 10th percentile of the
// linear luminance inside the outline (to 0.9 of its radius) with the 90th
// percentile of a ring around it (1.2 to 1.6 radii), where the photo has one.

#include "capture/detect.h"
#include "core/image.h"

namespace mb::detect_internal {

// A disc whose 10th percentile is this many times the ring's 90th is a light.
// Of 221 true balls (POV-Ray sets, our renders, the real photos) the median
// is 0.08, the 99th percentile 1.1 and the largest 3.5 (a mirror before a
// black backdrop reflecting a bright room); the two lamps of a lat-long HDRI
// that were taken for balls are at 70 (docs/detect.md).
constexpr double kEmitterContrast = 8.0;

// p10(disc) / p90(ring) of the linear luminance, as above; 0 when the ring
// has fewer than 16 pixels inside the photo or is black (nothing to compare).
double EmitterContrast(const Image& photo, const Ellipse& outline);

// True when EmitterContrast(photo, outline) > kEmitterContrast.
bool LooksLikeALight(const Image& photo, const Ellipse& outline);

}  // namespace mb::detect_internal
