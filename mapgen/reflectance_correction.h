#pragma once
// Divides a map by the ball's reflectance (core/reflectance.h), so that it
// holds the environment's radiance rather than the ball's reflection of it.
//
// The incidence angle of each texel's direction is that of the ball's forward
// map (core/mirror_ball.h MirrorBall::ViewDirection), so it is exact for the
// finite-distance mapping; for the orthographic mapping pass the eps = 0 ball
// (MirrorBall(axis, 0)) so that the angle matches the mapping that was used.
// Only the colour channels (0, 1, 2) of texels with alpha > 0 change.

#include <Eigen/Core>

#include "core/image.h"
#include "core/mirror_ball.h"
#include "core/reflectance.h"
#include "mapgen/projection.h"

namespace mb {

// `map` is a map of `projection` with colour in channels 0-2 and alpha in
// channel 3; output_from_world is the map's rotation (UnwrapOptions::rotation).
void CorrectReflectance(const MapProjection& projection, const Eigen::Matrix3d& output_from_world,
                        const MirrorBall& ball, const Reflectance& reflectance, Image* map);

}  // namespace mb
