#include "mapgen/projection.h"

#include <algorithm>
#include <cmath>

#include "core/check.h"

namespace mb {
namespace {

constexpr double kPi = 3.14159265358979323846;

// A direction must be non-zero and finite; NaN fails the comparison too.
inline void CheckDirection(const Eigen::Vector3d& dir) { MB_CHECK(dir.squaredNorm() > 0.0); }

inline bool InsideImage(const Eigen::Vector2d& px, int width, int height) {
  return px.x() >= -0.5 && px.x() <= width - 0.5 && px.y() >= -0.5 && px.y() <= height - 0.5;
}

// Texel-centred disc coordinates shared by the angular and sphere maps:
// q = (2 (x + 1/2) / N - 1, 1 - 2 (y + 1/2) / N), q.y up.
inline Eigen::Vector2d DiscFromPixel(const Eigen::Vector2d& px, int size) {
  return {2.0 * (px.x() + 0.5) / size - 1.0, 1.0 - 2.0 * (px.y() + 0.5) / size};
}
inline Eigen::Vector2d PixelFromDisc(const Eigen::Vector2d& q, int size) {
  return {0.5 * (q.x() + 1.0) * size - 0.5, 0.5 * (1.0 - q.y()) * size - 0.5};
}

// The face-image formulas of the header, before normalisation.
inline Eigen::Vector3d CubeFaceVector(CubeFace face, double a, double b) {
  switch (face) {
    case CubeFace::kPosX:
      return {1.0, -b, a};
    case CubeFace::kNegX:
      return {-1.0, -b, -a};
    case CubeFace::kPosY:
      return {a, 1.0, -b};
    case CubeFace::kNegY:
      return {a, -1.0, b};
    case CubeFace::kPosZ:
      return {-a, -b, 1.0};
    case CubeFace::kNegZ:
      return {a, -b, -1.0};
  }
  MB_CHECK(false);  // not a CubeFace
  return {};
}

// The inverse of CubeFaceVector on the face the direction lies on: (a, b) in
// [-1, 1]^2. Face selection and its ties follow Imf::CubeMap::faceAndPixelPosition.
inline Eigen::Vector2d CubeFaceCoords(const Eigen::Vector3d& d, CubeFace* face) {
  const double ax = std::abs(d.x());
  const double ay = std::abs(d.y());
  const double az = std::abs(d.z());
  if (ax >= ay && ax >= az) {
    if (d.x() > 0.0) {
      *face = CubeFace::kPosX;
      return {d.z() / ax, -d.y() / ax};
    }
    *face = CubeFace::kNegX;
    return {-d.z() / ax, -d.y() / ax};
  }
  if (ay >= az) {
    if (d.y() > 0.0) {
      *face = CubeFace::kPosY;
      return {d.x() / ay, -d.z() / ay};
    }
    *face = CubeFace::kNegY;
    return {d.x() / ay, d.z() / ay};
  }
  if (d.z() > 0.0) {
    *face = CubeFace::kPosZ;
    return {-d.x() / az, -d.y() / az};
  }
  *face = CubeFace::kNegZ;
  return {d.x() / az, -d.y() / az};
}

CubeLayoutInfo MakeLayoutInfo(int cols, int rows,
                              const std::array<CubeCell, kNumCubeFaces>& cells) {
  CubeLayoutInfo info;
  info.cols = cols;
  info.rows = rows;
  info.cells = cells;
  return info;
}

}  // namespace

std::unique_ptr<MapProjection> MakeProjection(MapType type, int size_px) {
  MB_CHECK_GE(size_px, 2);
  switch (type) {
    case MapType::kLatLong:
      return std::make_unique<LatLongProjection>(2 * size_px, size_px);
    case MapType::kCube:
      return std::make_unique<CubeProjection>(size_px, CubeLayout::kStrip);
    case MapType::kCubeHorizontalCross:
      return std::make_unique<CubeProjection>(size_px, CubeLayout::kHorizontalCross);
    case MapType::kCubeVerticalCross:
      return std::make_unique<CubeProjection>(size_px, CubeLayout::kVerticalCross);
    case MapType::kAngular:
      return std::make_unique<AngularProjection>(size_px);
    case MapType::kSphere:
      return std::make_unique<SphereProjection>(size_px);
  }
  MB_CHECK(false);  // not a MapType
  return nullptr;
}

// ---------------------------------------------------------------------------
// Lat-long.

LatLongProjection::LatLongProjection(int width_px, int height_px)
    : width_(width_px), height_(height_px) {
  MB_CHECK_GE(width_px, 2);
  MB_CHECK_GE(height_px, 2);
}

bool LatLongProjection::DirFromPixel(const Eigen::Vector2d& px,
                                     Eigen::Vector3d* dir_in_world) const {
  if (!InsideImage(px, width_, height_)) return false;
  const double lon_rad = -2.0 * kPi * (px.x() / (width_ - 1) - 0.5);
  const double lat_rad = -kPi * (px.y() / (height_ - 1) - 0.5);
  const double cos_lat = std::cos(lat_rad);
  *dir_in_world << std::sin(lon_rad) * cos_lat, std::sin(lat_rad), std::cos(lon_rad) * cos_lat;
  return true;
}

Eigen::Vector2d LatLongProjection::PixelFromDir(const Eigen::Vector3d& dir_in_world) const {
  CheckDirection(dir_in_world);
  const double x = dir_in_world.x();
  const double y = dir_in_world.y();
  const double z = dir_in_world.z();
  // atan2 is accurate at every latitude, where asin(y) loses half the digits
  // near the poles (OpenEXR switches to acos for that reason).
  const double lat_rad = std::atan2(y, std::hypot(x, z));
  // OpenEXR's pole convention; atan2(+-0, -0) alone would give +-pi.
  const double lon_rad = (x == 0.0 && z == 0.0) ? 0.0 : std::atan2(x, z);
  return {(lon_rad / (-2.0 * kPi) + 0.5) * (width_ - 1), (lat_rad / -kPi + 0.5) * (height_ - 1)};
}

// ---------------------------------------------------------------------------
// Cube faces.

CubeFace CubeFaceFromDir(const Eigen::Vector3d& dir_in_world) {
  CheckDirection(dir_in_world);
  CubeFace face;
  CubeFaceCoords(dir_in_world, &face);
  return face;
}

Eigen::Vector2d CubeFacePixelFromDir(const Eigen::Vector3d& dir_in_world, int face_size_px,
                                     CubeFace* face) {
  CheckDirection(dir_in_world);
  MB_CHECK_GE(face_size_px, 2);
  const double half = 0.5 * (face_size_px - 1);
  return (CubeFaceCoords(dir_in_world, face).array() + 1.0) * half;
}

Eigen::Vector3d DirFromCubeFacePixel(CubeFace face, int face_size_px,
                                     const Eigen::Vector2d& px_in_face) {
  MB_CHECK_GE(face_size_px, 2);
  const double scale = 2.0 / (face_size_px - 1);
  return CubeFaceVector(face, px_in_face.x() * scale - 1.0, px_in_face.y() * scale - 1.0)
      .normalized();
}

const CubeLayoutInfo& GetCubeLayoutInfo(CubeLayout layout) {
  // Cells in CubeFace order: +X, -X, +Y, -Y, +Z, -Z (world faces). The
  // crosses are cmft's, of the GL faces (world -Z is GL +Z, in the centre);
  // see the header.
  static const CubeLayoutInfo kStrip = MakeLayoutInfo(
      1, 6,
      {{{0, 0, false}, {0, 1, false}, {0, 2, false}, {0, 3, false}, {0, 4, false}, {0, 5, false}}});
  static const CubeLayoutInfo kHorizontalCross = MakeLayoutInfo(
      4, 3,
      {{{2, 1, false}, {0, 1, false}, {1, 0, false}, {1, 2, false}, {3, 1, false}, {1, 1, false}}});
  static const CubeLayoutInfo kVerticalCross = MakeLayoutInfo(
      3, 4,
      {{{2, 1, false}, {0, 1, false}, {1, 0, false}, {1, 2, false}, {1, 3, true}, {1, 1, false}}});
  switch (layout) {
    case CubeLayout::kStrip:
      return kStrip;
    case CubeLayout::kHorizontalCross:
      return kHorizontalCross;
    case CubeLayout::kVerticalCross:
      return kVerticalCross;
  }
  MB_CHECK(false);  // not a CubeLayout
  return kStrip;
}

// ---------------------------------------------------------------------------
// Cube layouts.

CubeProjection::CubeProjection(int face_size_px, CubeLayout layout)
    : face_size_(face_size_px), layout_(layout), info_(GetCubeLayoutInfo(layout)) {
  MB_CHECK_GE(face_size_px, 2);
  MB_CHECK_LE(info_.cols * info_.rows, static_cast<int>(face_in_cell_.size()));
  face_in_cell_.fill(-1);
  for (int face = 0; face < kNumCubeFaces; ++face) {
    const CubeCell& cell = info_.cells[face];
    face_in_cell_[cell.row * info_.cols + cell.col] = face;
  }
}

MapType CubeProjection::type() const {
  switch (layout_) {
    case CubeLayout::kStrip:
      return MapType::kCube;
    case CubeLayout::kHorizontalCross:
      return MapType::kCubeHorizontalCross;
    case CubeLayout::kVerticalCross:
      return MapType::kCubeVerticalCross;
  }
  MB_CHECK(false);  // not a CubeLayout
  return MapType::kCube;
}

Eigen::Vector2i CubeProjection::CellAt(const Eigen::Vector2d& px) const {
  // Cell boundaries lie half-way between texel centres.
  return {std::clamp(static_cast<int>(std::floor((px.x() + 0.5) / face_size_)), 0, info_.cols - 1),
          std::clamp(static_cast<int>(std::floor((px.y() + 0.5) / face_size_)), 0, info_.rows - 1)};
}

Eigen::Vector3d CubeProjection::DirOnFace(int face, const Eigen::Vector2i& cell,
                                          const Eigen::Vector2d& px) const {
  Eigen::Vector2d px_in_face = px - Eigen::Vector2d(cell.x() * face_size_, cell.y() * face_size_);
  if (info_.cells[face].rotated_180) {
    px_in_face = Eigen::Vector2d::Constant(face_size_ - 1) - px_in_face;
  }
  return DirFromCubeFacePixel(static_cast<CubeFace>(face), face_size_, px_in_face);
}

bool CubeProjection::DirFromPixel(const Eigen::Vector2d& px, Eigen::Vector3d* dir_in_world) const {
  if (!InsideImage(px, width(), height())) return false;
  const Eigen::Vector2i cell = CellAt(px);
  const int face = FaceInCell(cell);
  if (face < 0) return false;
  *dir_in_world = DirOnFace(face, cell, px);
  return true;
}

bool CubeProjection::DirFromPixelOnPieceOf(const Eigen::Vector2d& px,
                                           const Eigen::Vector2d& texel_px,
                                           Eigen::Vector3d* dir_in_world) const {
  if (!InsideImage(texel_px, width(), height())) return false;
  const Eigen::Vector2i cell = CellAt(texel_px);
  const int face = FaceInCell(cell);
  if (face < 0) return false;
  *dir_in_world = DirOnFace(face, cell, px);
  return true;
}

Eigen::Vector2d CubeProjection::PixelFromDir(const Eigen::Vector3d& dir_in_world) const {
  CheckDirection(dir_in_world);
  CubeFace face;
  const Eigen::Vector2d coords = CubeFaceCoords(dir_in_world, &face);
  const CubeCell& cell = info_.cells[static_cast<int>(face)];
  const double half = 0.5 * (face_size_ - 1);
  Eigen::Vector2d px_in_face = (coords.array() + 1.0) * half;
  if (cell.rotated_180) px_in_face = Eigen::Vector2d::Constant(face_size_ - 1) - px_in_face;
  return px_in_face + Eigen::Vector2d(cell.col * face_size_, cell.row * face_size_);
}

// ---------------------------------------------------------------------------
// Angular map.

AngularProjection::AngularProjection(int size_px) : size_(size_px) { MB_CHECK_GE(size_px, 1); }

bool AngularProjection::DirFromPixel(const Eigen::Vector2d& px,
                                     Eigen::Vector3d* dir_in_world) const {
  const Eigen::Vector2d q = DiscFromPixel(px, size_);
  const double rho = std::hypot(q.x(), q.y());
  if (!(rho <= 1.0)) return false;
  if (rho == 0.0) {
    *dir_in_world = Eigen::Vector3d::UnitZ();
    return true;
  }
  // theta = pi rho. In the outer half use pi - theta = pi (1 - rho), exact
  // for rho in [1/2, 1] (Sterbenz), so that directions near -Z keep their
  // small transverse components to full relative precision.
  double sin_theta, cos_theta;
  if (rho <= 0.5) {
    sin_theta = std::sin(kPi * rho);
    cos_theta = std::cos(kPi * rho);
  } else {
    const double from_rim = kPi * (1.0 - rho);
    sin_theta = std::sin(from_rim);
    cos_theta = -std::cos(from_rim);
  }
  const double transverse = sin_theta / rho;
  *dir_in_world << transverse * q.x(), transverse * q.y(), cos_theta;
  return true;
}

Eigen::Vector2d AngularProjection::PixelFromDir(const Eigen::Vector3d& dir_in_world) const {
  CheckDirection(dir_in_world);
  const double h = std::hypot(dir_in_world.x(), dir_in_world.y());
  if (h == 0.0) {
    // +Z is the centre; -Z is the whole rim, of which we return (1, 0).
    return PixelFromDisc(Eigen::Vector2d(dir_in_world.z() > 0.0 ? 0.0 : 1.0, 0.0), size_);
  }
  // atan2, not acos(d.z): acos loses half the digits near both poles.
  const double theta_rad = std::atan2(h, dir_in_world.z());
  const double scale = theta_rad / (kPi * h);
  return PixelFromDisc(Eigen::Vector2d(scale * dir_in_world.x(), scale * dir_in_world.y()), size_);
}

// ---------------------------------------------------------------------------
// Sphere map.

SphereProjection::SphereProjection(int size_px) : size_(size_px) { MB_CHECK_GE(size_px, 1); }

bool SphereProjection::DirFromPixel(const Eigen::Vector2d& px,
                                    Eigen::Vector3d* dir_in_world) const {
  const Eigen::Vector2d n_xy = DiscFromPixel(px, size_);
  const double rho = std::hypot(n_xy.x(), n_xy.y());
  if (!(rho <= 1.0)) return false;
  // n_z^2 = 1 - rho^2, factored so that it keeps its relative precision at
  // the rim, where the reflected direction is nearly -Z.
  const double n_z_sq = (1.0 - rho) * (1.0 + rho);
  const double n_z = std::sqrt(n_z_sq);
  // r = v - 2 (v.n) n with v = (0, 0, -1): v.n = -n_z.
  *dir_in_world << 2.0 * n_z * n_xy.x(), 2.0 * n_z * n_xy.y(), 2.0 * n_z_sq - 1.0;
  return true;
}

Eigen::Vector2d SphereProjection::PixelFromDir(const Eigen::Vector3d& dir_in_world) const {
  CheckDirection(dir_in_world);
  // The normal bisects the reflected direction r and the direction back to the
  // camera, +Z: n ~ r / |r| + (0, 0, 1) ~ (r.x, r.y, r.z + |r|), which is
  // GL_SPHERE_MAP's m for unit r. r.z + |r| cancels near -Z, so there it is
  // computed as (r.x^2 + r.y^2) / (|r| - r.z).
  const double x = dir_in_world.x();
  const double y = dir_in_world.y();
  const double z = dir_in_world.z();
  const double len = dir_in_world.norm();
  const double h = std::hypot(x, y);
  const double z_plus_len = z >= 0.0 ? z + len : h * h / (len - z);
  const double m = std::hypot(h, z_plus_len);
  if (m == 0.0) {
    // Exactly -Z: the whole rim, of which we return (1, 0).
    return PixelFromDisc(Eigen::Vector2d(1.0, 0.0), size_);
  }
  return PixelFromDisc(Eigen::Vector2d(x / m, y / m), size_);
}

}  // namespace mb
