#pragma once
// Map projections: world direction <-> map pixel, for every map mirrorball
// writes (docs/conventions.md). This header owns these conventions; every other
// module refers to them here.
//
// World frame (of all maps): right-handed, Y up, fixed to the camera
// (core/frames.h): the camera looks along -Z, +Z points back at the
// photographer (what the centre of the ball shows), +X is to the right in the
// photo. A user rotation is not part of a projection: callers rotate
// directions before PixelFromDir and after DirFromPixel.
//
// Directions: Eigen::Vector3d in the world frame. Inputs may have any non-zero
// finite length (a zero or NaN direction is a bug and fails an MB_CHECK);
// outputs are unit vectors.
//
// Pixels: continuous coordinates, x right, y down, the centre of pixel (x, y)
// at (x, y), so pixel (x, y) covers [x - 0.5, x + 0.5] x [y - 0.5, y + 0.5] and
// a W x H image covers [-0.5, W - 0.5] x [-0.5, H - 0.5]. This is OpenEXR's
// convention (ImfEnvmap.h) with the data window (0, 0) - (W - 1, H - 1), and
// the photo's (OpenCV's) convention. DirFromPixel returns false outside that
// rectangle and wherever the map holds no direction (outside the disc of the
// angular and sphere maps, the empty cells of a cube cross).
//
// Two ways of anchoring the sphere of directions to pixels occur:
//  - edge-sampled (lat-long, cube): the first and last texel centres lie
//    exactly on the map's boundary (the seam, the poles, the cube edges), as in
//    OpenEXR. Those texels are duplicated: the first and last lat-long columns
//    hold the same directions, a whole lat-long top (bottom) row is +Y (-Y),
//    and the border texels of two cube faces that share an edge are equal;
//  - texel-centred (angular, sphere): the image square [-0.5, N - 0.5]^2 is the
//    disc's bounding square, so the rim touches the image border.
//
// ---------------------------------------------------------------------------
// Lat-long (equirectangular), W x H, exactly OpenEXR's LatLongMap:
//     lon = -2 pi (x / (W - 1) - 1/2),   lat = -pi (y / (H - 1) - 1/2),
//     dir = (sin(lon) cos(lat), sin(lat), cos(lon) cos(lat)).
// Longitude is measured from +Z towards +X (about +Y), latitude from the XZ
// plane towards +Y. So: the centre column x = (W - 1)/2 is lon 0 (+Z at the
// centre of the map), x = (W - 1)/4 is +X, x = 3 (W - 1)/4 is -X, the top row
// y = 0 is +Y, the bottom row y = H - 1 is -Y, and both the first column
// (lon = +pi) and the last (lon = -pi) are the seam at -Z. Looking at the map
// one sees the world as from inside: turning right (+Z -> -X) moves right.
// PixelFromDir on the seam returns x = 0 for a direction with x_world >= +0
// and x = W - 1 for x_world = -0 (atan2's sign of zero, as OpenEXR); at the
// poles (x_world = z_world = 0) it returns longitude 0, x = (W - 1)/2, as
// OpenEXR does. Latitude is atan2(y, hypot(x, z)), accurate at the poles (the
// double-precision form of OpenEXR's acos / asin switch). W = 2H is the usual
// shape; any W, H >= 2 work. Beyond the image rectangle the formula would
// wrap over the seam and the poles; DirFromPixel returns false there.
//
// ---------------------------------------------------------------------------
// Cube, face size N (>= 2). Face texels are edge-sampled as in OpenEXR: in a
// face image, pixel (x, y), x, y in [0, N - 1], has face coordinates
//     a = 2 x / (N - 1) - 1   (right),   b = 2 y / (N - 1) - 1   (down),
// both in [-1, 1], and looks along (normalised)
//     +X: ( 1, -b,  a)     -X: (-1, -b, -a)
//     +Y: ( a,  1, -b)     -Y: ( a, -1,  b)
//     +Z: (-a, -b,  1)     -Z: ( a, -b, -1)
// i.e. (seen from inside the cube, never mirrored):
//     face   image right   image up
//      +X        +Z           +Y
//      -X        -Z           +Y
//      +Y        +X           +Z
//      -Y        +X           -Z
//      +Z        -X           +Y
//      -Z        +X           +Y
// This is the orientation drawn in ImfEnvmap.h (checked corner by corner
// against Imf::CubeMap in projection_test.cc). A direction belongs to the face
// of its largest |component|, ties broken as OpenEXR does (X before Y before
// Z); a direction exactly on an edge therefore has one pixel per face sharing
// the edge, PixelFromDir returns the tie-break's. OpenEXR's own
// "positionInFace" is a per-face transposed / flipped version of the face
// image pixel used here; Imf::CubeMap::pixelPosition(face, dw, pif) minus
// (0, N * face) is our face image pixel.
//
// The GL cube frame. OpenGL's cube map (GL 4.6 section 8.13, table 8.19: the
// face of the major axis, s = (sc / |ma| + 1) / 2, t = (tc / |ma| + 1) / 2,
// t = 0 the face image's first row), which Vulkan, D3D, KTX, DDS, Unity,
// three.js and cmft share, is left-handed seen from inside. Its frame is the
// world frame with Z negated:
//     d_gl = (x_world, y_world, -z_world),
// +Y up and +X right as in the photo, GL +Z the camera's viewing direction
// (world -Z). With it each GL face image is a strip face image unchanged: GL
// +X, -X, +Y, -Y are the world's, GL +Z is world -Z and GL -Z is world +Z
// (mapgen/cube_layout.h names them; docs/conventions.md says how tools load
// them).
//
// Cube layouts (CubeLayout) place the same face images in one picture. Cells
// are N x N; (col, row) counts cells from the top left:
//
//   strip, N x 6N (OpenEXR's CubeMap; the "cube" envmap attribute): faces
//   +X, -X, +Y, -Y, +Z, -Z from top to bottom, each in the face orientation
//   above. Six separate faces are these face images, one per file, named
//   by their GL face.
//
//   The crosses are cmft's (and Unity's horizontal cross), of the GL faces;
//   in world faces, with GL's names in brackets:
//
//   horizontal cross, 4N x 3N:              vertical cross, 3N x 4N:
//              +------+                                +------+
//              |+Y    |                                |+Y    |
//       +------+------+------+------+           +------+------+------+
//       |-X    |-Z    |+X    |+Z    |           |-X    |-Z    |+X    |
//       |      |(GL+Z)|      |(GL-Z)|           |      |(GL+Z)|      |
//       +------+------+------+------+           +------+------+------+
//              |-Y    |                                |-Y    |
//              +------+                                +------+
//                                                      |+Z*   |
//                                                      |(GL-Z)|
//                                                      +------+
//   * = the face image rotated by 180 degrees (cmft flips the vertical
//   cross's GL -Z in x and y); all others as in the strip.
//
// The cross is the cube unfolded around GL +Z, the direction the camera
// looked in (the blind cone behind the ball; the ball's centre, world +Z, is
// the right-most cell). Seen from inside it is continuous across every
// internal edge: -X's right edge is -Z's left edge, and so on along the row,
// +Y's bottom edge is -Z's top edge and -Y's top edge its bottom edge; the
// vertical cross's +Z, turned, meets -Y's bottom edge and shows the world
// upside down, as every vertical cross does. projection_test.cc checks
// continuity across each internal edge; tests/cube_tools_test.cc reads the
// crosses and the faces as cmft, GL and three.js do. As in the strip, the two
// texel columns (rows) either side of an internal edge both lie on the cube
// edge and hold the same directions.
//
// ---------------------------------------------------------------------------
// Angular map (Debevec's light probe), N x N, texel-centred:
//     u = 2 (x + 1/2) / N - 1,   v = 1 - 2 (y + 1/2) / N   (v up),
// and for a unit direction d at angle theta = atan2(hypot(d.x, d.y), d.z) from
// +Z:  (u, v) = (theta / pi) (d.x, d.y) / hypot(d.x, d.y),
// the same as docs/conventions.md's r = acos(d.z) / (pi hypot(d.x, d.y)), (u, v) = r d.
// The radius is linear in the angle from +Z (equal-angle): the centre is +Z,
// radius 1/2 is the plane Z = 0 (+X at (1/2, 0), +Y at (0, 1/2)), and the
// whole rim circle |(u, v)| = 1 is -Z. The closed disc |(u, v)| <= 1 is valid.
// PixelFromDir(-Z) returns the rim point (u, v) = (1, 0), i.e. pixel
// (N - 1/2, N/2 - 1/2).
//
// ---------------------------------------------------------------------------
// Sphere map (corrected, orthographic), N x N, texel-centred: the image an
// ideal orthographic camera looking along -Z sees of a unit mirror ball. With
//     s = (x + 1/2) / N,   t = 1 - (y + 1/2) / N   (t up),
// the ball's normal there is n = (2s - 1, 2t - 1, sqrt(1 - (2s-1)^2 - (2t-1)^2))
// and the pixel shows the view ray (0, 0, -1) reflected about n:
// r = v - 2 (v.n) n. Equivalently (OpenGL's GL_SPHERE_MAP) for unit r:
//     m = 2 sqrt(r.x^2 + r.y^2 + (r.z + 1)^2),  s = r.x / m + 1/2,
//     t = r.y / m + 1/2.
// The centre is +Z, (2s-1, 2t-1) = (sin 45 deg, 0) is +X, and the whole rim
// circle is -Z; the closed disc |(2s - 1, 2t - 1)| <= 1 is valid. Resolution
// collapses towards the rim (the radius goes as sin(theta / 2)).
// PixelFromDir(-Z) returns the rim point (2s - 1, 2t - 1) = (1, 0).
// Computed without cancellation near the rim: 1 - rho^2 as (1 - rho)(1 + rho)
// and r.z + 1 as (r.x^2 + r.y^2) / (1 - r.z) when r.z < 0.

#include <Eigen/Core>
#include <array>
#include <memory>
#include <string>

#include "core/map_io.h"

namespace mb {

class MapProjection {
 public:
  virtual ~MapProjection() = default;

  virtual MapType type() const = 0;
  std::string name() const { return MapTypeName(type()); }
  virtual int width() const = 0;   // pixels
  virtual int height() const = 0;  // pixels

  // The direction shown at a (continuous) pixel position, or false where the
  // map holds none (see the header comment); *dir_in_world is then untouched.
  virtual bool DirFromPixel(const Eigen::Vector2d& px, Eigen::Vector3d* dir_in_world) const = 0;
  // The pixel position showing a direction. Where one direction has several
  // positions (seam, poles, rim, cube edges) returns the one documented above.
  virtual Eigen::Vector2d PixelFromDir(const Eigen::Vector3d& dir_in_world) const = 0;

  // Maps made of square pieces laid side by side on a grid (the faces of a
  // cube layout), where the direction jumps from one pixel to the next
  // across a piece's edge: the pieces' size in pixels, 0 for a map of one
  // piece. The edge between texels k N - 1 and k N belongs to the piece of
  // texel k N. Differences over a texel (its footprint, its solid angle) must
  // stay on the texel's piece: DirFromPixelOnPieceOf gives the direction at
  // `px` on the piece holding the texel centre `texel_px`, continued beyond
  // its edge (a cube face's plane); false where there is no such piece.
  virtual int PieceSizePx() const { return 0; }
  virtual bool DirFromPixelOnPieceOf(const Eigen::Vector2d& px, const Eigen::Vector2d& /*texel_px*/,
                                     Eigen::Vector3d* dir_in_world) const {
    return DirFromPixel(px, dir_in_world);
  }
};

// size_px: the height of a lat-long map (its width is 2 * size_px), the face
// size N of a cube layout, or the side N of an angular or sphere map. CHECKs
// size_px >= 2 (callers validate user options first).
std::unique_ptr<MapProjection> MakeProjection(MapType type, int size_px);

class LatLongProjection final : public MapProjection {
 public:
  LatLongProjection(int width_px, int height_px);  // CHECKs both >= 2

  MapType type() const override { return MapType::kLatLong; }
  int width() const override { return width_; }
  int height() const override { return height_; }
  bool DirFromPixel(const Eigen::Vector2d& px, Eigen::Vector3d* dir_in_world) const override;
  Eigen::Vector2d PixelFromDir(const Eigen::Vector3d& dir_in_world) const override;

 private:
  int width_;
  int height_;
};

// ---------------------------------------------------------------------------
// Cube faces and layouts.

// The values are OpenEXR's CubeMapFace values and the faces' strip rows.
enum class CubeFace : int { kPosX = 0, kNegX, kPosY, kNegY, kPosZ, kNegZ };
constexpr int kNumCubeFaces = 6;

// The face a direction lies on: the largest |component|, ties as OpenEXR.
CubeFace CubeFaceFromDir(const Eigen::Vector3d& dir_in_world);
// The face a direction lies on and its position in that face's N x N image.
Eigen::Vector2d CubeFacePixelFromDir(const Eigen::Vector3d& dir_in_world, int face_size_px,
                                     CubeFace* face);
// The direction at a position of a face image (any position: beyond
// [0, N - 1] it extrapolates the face plane, which is still a direction).
Eigen::Vector3d DirFromCubeFacePixel(CubeFace face, int face_size_px,
                                     const Eigen::Vector2d& px_in_face);

enum class CubeLayout { kStrip, kHorizontalCross, kVerticalCross };

// Where a face sits in a layout: cell (col, row), in units of N pixels.
struct CubeCell {
  int col = 0;
  int row = 0;
  bool rotated_180 = false;  // the face image turned by 180 degrees
};
struct CubeLayoutInfo {
  int cols = 0;  // layout size in cells
  int rows = 0;
  std::array<CubeCell, kNumCubeFaces> cells;  // indexed by CubeFace
};
const CubeLayoutInfo& GetCubeLayoutInfo(CubeLayout layout);

// Any of the three layouts, as a projection of the whole picture.
class CubeProjection final : public MapProjection {
 public:
  explicit CubeProjection(int face_size_px, CubeLayout layout = CubeLayout::kStrip);

  MapType type() const override;
  int width() const override { return info_.cols * face_size_; }
  int height() const override { return info_.rows * face_size_; }
  int face_size() const { return face_size_; }
  CubeLayout layout() const { return layout_; }
  bool DirFromPixel(const Eigen::Vector2d& px, Eigen::Vector3d* dir_in_world) const override;
  Eigen::Vector2d PixelFromDir(const Eigen::Vector3d& dir_in_world) const override;
  int PieceSizePx() const override { return face_size_; }
  bool DirFromPixelOnPieceOf(const Eigen::Vector2d& px, const Eigen::Vector2d& texel_px,
                             Eigen::Vector3d* dir_in_world) const override;

 private:
  // The layout cell holding a position (the image's outer boundary belongs to
  // the outermost cells), and the face in it (-1 for an empty cell).
  Eigen::Vector2i CellAt(const Eigen::Vector2d& px) const;
  int FaceInCell(const Eigen::Vector2i& cell) const {
    return face_in_cell_[cell.y() * info_.cols + cell.x()];
  }
  // The direction at `px` on the plane of the face in `cell` (any position).
  Eigen::Vector3d DirOnFace(int face, const Eigen::Vector2i& cell, const Eigen::Vector2d& px) const;

  int face_size_;
  CubeLayout layout_;
  CubeLayoutInfo info_;
  // The face in each cell (row-major), -1 for an empty cell.
  std::array<int, 12> face_in_cell_;
};

// ---------------------------------------------------------------------------
// Disc maps.

class AngularProjection final : public MapProjection {
 public:
  explicit AngularProjection(int size_px);  // CHECKs size_px >= 1

  MapType type() const override { return MapType::kAngular; }
  int width() const override { return size_; }
  int height() const override { return size_; }
  bool DirFromPixel(const Eigen::Vector2d& px, Eigen::Vector3d* dir_in_world) const override;
  Eigen::Vector2d PixelFromDir(const Eigen::Vector3d& dir_in_world) const override;

 private:
  int size_;
};

class SphereProjection final : public MapProjection {
 public:
  explicit SphereProjection(int size_px);  // CHECKs size_px >= 1

  MapType type() const override { return MapType::kSphere; }
  int width() const override { return size_; }
  int height() const override { return size_; }
  bool DirFromPixel(const Eigen::Vector2d& px, Eigen::Vector3d* dir_in_world) const override;
  Eigen::Vector2d PixelFromDir(const Eigen::Vector3d& dir_in_world) const override;

 private:
  int size_;
};

}  // namespace mb
