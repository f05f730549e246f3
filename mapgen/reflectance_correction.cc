#include "mapgen/reflectance_correction.h"

#include <algorithm>
#include <vector>

#include "core/check.h"
#include "core/frames.h"
#include "core/parallel.h"

namespace mb {

void CorrectReflectance(const MapProjection& projection, const Eigen::Matrix3d& output_from_world,
                        const MirrorBall& ball, const Reflectance& reflectance, Image* map) {
  MB_CHECK_EQ(map->width, projection.width());
  MB_CHECK_EQ(map->height, projection.height());
  MB_CHECK_GE(map->channels, 4);
  if (reflectance.model == Reflectance::Model::kNone) return;
  const Eigen::Matrix3d cam_from_output =
      WorldFromCam().transpose() * output_from_world.transpose();
  // Rows are independent: the result does not depend on the threads.
  auto rows = [&](size_t y_begin, size_t y_end) {
    for (int y = static_cast<int>(y_begin); y < static_cast<int>(y_end); ++y) {
      for (int x = 0; x < map->width; ++x) {
        if (!(map->at(x, y, 3) > 0.0f)) continue;
        Eigen::Vector3d dir;
        if (!projection.DirFromPixel(Eigen::Vector2d(x, y), &dir)) continue;
        const MirrorBall::DirView view = ball.ViewDirection(cam_from_output * dir);
        // In the blind cone the texel holds what the nearest visible direction
        // showed; its incidence is grazing there, where every model tends to 1.
        const double r = view.visibility == Visibility::kVisible ? reflectance.At(view.theta_rad)
                                                                 : reflectance.At(M_PI / 2);
        const float scale = static_cast<float>(1.0 / r);
        for (int c = 0; c < 3; ++c) map->at(x, y, c) *= scale;
      }
    }
  };
  ParallelFor(map->height, /*threads=*/0, rows, /*grain=*/16);
}

}  // namespace mb
