#include "mapgen/cube_layout.h"

#include <algorithm>
#include <sstream>

#include "core/check.h"
#include "core/error.h"

namespace mb {
namespace {

const char* LayoutName(CubeLayout layout) {
  switch (layout) {
    case CubeLayout::kStrip:
      return "cube strip";
    case CubeLayout::kHorizontalCross:
      return "horizontal cube cross";
    case CubeLayout::kVerticalCross:
      return "vertical cube cross";
  }
  return "cube layout";
}

// The face image texel, turned as the cell turns it (180 degrees maps
// texels to texels, so this stays an index mapping).
inline Eigen::Vector2i TurnInCell(const CubeCell& cell, int face_size,
                                  const Eigen::Vector2i& texel_in_face) {
  if (!cell.rotated_180) return texel_in_face;
  return Eigen::Vector2i::Constant(face_size - 1) - texel_in_face;
}

}  // namespace

bool StripTexelFromLayoutTexel(CubeLayout layout, int face_size_px, const Eigen::Vector2i& texel,
                               Eigen::Vector2i* strip_texel) {
  MB_CHECK_GE(face_size_px, 1);
  const CubeLayoutInfo& info = GetCubeLayoutInfo(layout);
  if (texel.x() < 0 || texel.y() < 0 || texel.x() >= info.cols * face_size_px ||
      texel.y() >= info.rows * face_size_px) {
    return false;
  }
  const int col = texel.x() / face_size_px;
  const int row = texel.y() / face_size_px;
  for (int face = 0; face < kNumCubeFaces; ++face) {
    const CubeCell& cell = info.cells[face];
    if (cell.col != col || cell.row != row) continue;
    const Eigen::Vector2i in_cell = texel - Eigen::Vector2i(col, row) * face_size_px;
    *strip_texel =
        TurnInCell(cell, face_size_px, in_cell) + Eigen::Vector2i(0, face * face_size_px);
    return true;
  }
  return false;
}

Eigen::Vector2i LayoutTexelFromStripTexel(CubeLayout layout, int face_size_px,
                                          const Eigen::Vector2i& strip_texel) {
  MB_CHECK_GE(face_size_px, 1);
  MB_CHECK_GE(strip_texel.x(), 0);
  MB_CHECK_LT(strip_texel.x(), face_size_px);
  MB_CHECK_GE(strip_texel.y(), 0);
  MB_CHECK_LT(strip_texel.y(), kNumCubeFaces * face_size_px);
  const int face = strip_texel.y() / face_size_px;
  const CubeCell& cell = GetCubeLayoutInfo(layout).cells[face];
  const Eigen::Vector2i in_face = strip_texel - Eigen::Vector2i(0, face * face_size_px);
  return TurnInCell(cell, face_size_px, in_face) +
         Eigen::Vector2i(cell.col, cell.row) * face_size_px;
}

int CubeFaceSizeOfImage(CubeLayout layout, int width_px, int height_px) {
  const CubeLayoutInfo& info = GetCubeLayoutInfo(layout);
  const int face_size = width_px / info.cols;
  if (face_size < 1 || face_size * info.cols != width_px || face_size * info.rows != height_px) {
    std::ostringstream os;
    os << "a " << LayoutName(layout) << " must be " << info.cols << "N x " << info.rows
       << "N pixels (width x height) for a face size N >= 1, but the image is " << width_px << " x "
       << height_px;
    throw InputError(os.str());
  }
  return face_size;
}

Image ConvertCubeLayout(const Image& cube, CubeLayout from, CubeLayout to) {
  const int n = CubeFaceSizeOfImage(from, cube.width, cube.height);
  const CubeLayoutInfo& to_info = GetCubeLayoutInfo(to);
  Image out(to_info.cols * n, to_info.rows * n, cube.channels, cube.encoding);
  for (int y = 0; y < out.height; ++y) {
    for (int x = 0; x < out.width; ++x) {
      Eigen::Vector2i strip_texel;
      if (!StripTexelFromLayoutTexel(to, n, {x, y}, &strip_texel)) continue;  // empty cell: 0
      // Every face texel of `from` sits somewhere in the strip, so go through it.
      const Eigen::Vector2i src = LayoutTexelFromStripTexel(from, n, strip_texel);
      std::copy_n(cube.pixels.data() + cube.index(src.x(), src.y()), cube.channels, &out.at(x, y));
    }
  }
  return out;
}

CubeFace WorldFaceOfGlFace(int gl_face) {
  MB_CHECK_GE(gl_face, 0);
  MB_CHECK_LT(gl_face, kNumGlCubeFaces);
  // d_gl = (x, y, -z): the X and Y faces keep their names, +Z and -Z swap.
  static constexpr CubeFace kWorldFace[kNumGlCubeFaces] = {CubeFace::kPosX, CubeFace::kNegX,
                                                           CubeFace::kPosY, CubeFace::kNegY,
                                                           CubeFace::kNegZ, CubeFace::kPosZ};
  return kWorldFace[gl_face];
}

std::array<Image, kNumGlCubeFaces> GlCubeFacesFromStrip(const Image& strip) {
  const int n = CubeFaceSizeOfImage(CubeLayout::kStrip, strip.width, strip.height);
  std::array<Image, kNumGlCubeFaces> faces;
  const size_t face_values = static_cast<size_t>(n) * n * strip.channels;
  for (int gl_face = 0; gl_face < kNumGlCubeFaces; ++gl_face) {
    const int strip_face = static_cast<int>(WorldFaceOfGlFace(gl_face));
    faces[gl_face] = Image(n, n, strip.channels, strip.encoding);
    // Faces are consecutive blocks of rows in the strip.
    std::copy_n(strip.row(strip_face * n), face_values, faces[gl_face].pixels.data());
  }
  return faces;
}

Image CubeStripFromGlFaces(const std::array<Image, kNumGlCubeFaces>& gl_faces) {
  const Image& first = gl_faces[0];
  for (int face = 0; face < kNumGlCubeFaces; ++face) {
    const Image& f = gl_faces[face];
    if (f.width != first.width || f.height != first.width || f.width < 1 ||
        f.channels != first.channels || f.encoding != first.encoding) {
      std::ostringstream os;
      os << "cube faces must be square images of equal size, channels and encoding; face "
         << kGlCubeFaceNames[face] << " is " << f.width << " x " << f.height << " with "
         << f.channels << " channels, face px is " << first.width << " x " << first.height
         << " with " << first.channels << " channels";
      throw InputError(os.str());
    }
  }
  const int n = first.width;
  Image strip(n, kNumCubeFaces * n, first.channels, first.encoding);
  for (int gl_face = 0; gl_face < kNumGlCubeFaces; ++gl_face) {
    const int strip_face = static_cast<int>(WorldFaceOfGlFace(gl_face));
    std::copy(gl_faces[gl_face].pixels.begin(), gl_faces[gl_face].pixels.end(),
              strip.row(strip_face * n));
  }
  return strip;
}

}  // namespace mb
