#pragma once
// Cutting and pasting cube faces between layouts: the strip (OpenEXR's N x 6N
// CubeMap), the two crosses (cmft's) and six separate face images (named and
// ordered as OpenGL's cube-map faces). These are pure
// index mappings, texel to texel, with no resampling; the layouts and face
// orientations are defined in mapgen/projection.h. Texels of the empty cells
// of a cross are set to 0.

#include <Eigen/Core>
#include <array>

#include "core/image.h"
#include "mapgen/projection.h"

namespace mb {

// The strip texel that holds the same face texel as `texel` of `layout`, or
// false for a texel in an empty cell or outside the layout.
bool StripTexelFromLayoutTexel(CubeLayout layout, int face_size_px, const Eigen::Vector2i& texel,
                               Eigen::Vector2i* strip_texel);
// The inverse: where a strip texel goes in `layout`. CHECKs that it is inside
// the strip.
Eigen::Vector2i LayoutTexelFromStripTexel(CubeLayout layout, int face_size_px,
                                          const Eigen::Vector2i& strip_texel);

// The face size of an image in `layout`; throws InputError naming the
// expected shape if the image does not have it (a cube read from a file).
int CubeFaceSizeOfImage(CubeLayout layout, int width_px, int height_px);

// The same cube in another layout (channels and encoding kept). Throws
// InputError if `cube` does not have the shape of layout `from`.
Image ConvertCubeLayout(const Image& cube, CubeLayout from, CubeLayout to);

// OpenGL cube-map faces, GL_TEXTURE_CUBE_MAP_POSITIVE_X + i (also the layer
// order of Vulkan, D3D, KTX and DDS), in the GL cube frame d_gl = (x, y, -z)
// of mapgen/projection.h: GL face i is the strip face image of
// WorldFaceOfGlFace(i) as it is (GL +Z is world -Z, GL -Z is world +Z).
constexpr int kNumGlCubeFaces = 6;
// The faces' file-name suffixes, in GL order (cube_px ... cube_nz).
inline constexpr const char* kGlCubeFaceNames[kNumGlCubeFaces] = {"px", "nx", "py",
                                                                  "ny", "pz", "nz"};
CubeFace WorldFaceOfGlFace(int gl_face);

// Six separate N x N face images in GL order, and back. Throw InputError on a
// wrong shape, or faces of unequal size, channels or encoding.
std::array<Image, kNumGlCubeFaces> GlCubeFacesFromStrip(const Image& strip);
Image CubeStripFromGlFaces(const std::array<Image, kNumGlCubeFaces>& gl_faces);

}  // namespace mb
