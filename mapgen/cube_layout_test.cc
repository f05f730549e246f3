#include "mapgen/cube_layout.h"

#include <gtest/gtest.h>

#include "core/error.h"
#include "mapgen/projection.h"

namespace mb {
namespace {

// A unit direction stored as float: each component rounds by half a float ulp.
constexpr float kFloatDirTol = 1e-7f;  // per component

constexpr CubeLayout kAllLayouts[] = {CubeLayout::kStrip, CubeLayout::kHorizontalCross,
                                      CubeLayout::kVerticalCross};

// Each texel holds the direction the strip projection gives it.
Image DirectionCodedStrip(int n) {
  const CubeProjection proj(n, CubeLayout::kStrip);
  Image strip(n, 6 * n, 3);
  for (int y = 0; y < strip.height; ++y) {
    for (int x = 0; x < strip.width; ++x) {
      Eigen::Vector3d dir;
      EXPECT_TRUE(proj.DirFromPixel(Eigen::Vector2d(x, y), &dir));
      for (int c = 0; c < 3; ++c) strip.at(x, y, c) = static_cast<float>(dir[c]);
    }
  }
  return strip;
}

TEST(CubeLayoutTest, PastedFacesShowTheLayoutProjectionsDirections) {
  for (const int n : {2, 5, 16}) {
    const Image strip = DirectionCodedStrip(n);
    for (const CubeLayout layout : kAllLayouts) {
      const Image cube = ConvertCubeLayout(strip, CubeLayout::kStrip, layout);
      const CubeProjection proj(n, layout);
      ASSERT_EQ(cube.width, proj.width());
      ASSERT_EQ(cube.height, proj.height());
      for (int y = 0; y < cube.height; ++y) {
        for (int x = 0; x < cube.width; ++x) {
          Eigen::Vector3d dir = Eigen::Vector3d::Zero();  // empty cells are 0
          proj.DirFromPixel(Eigen::Vector2d(x, y), &dir);
          for (int c = 0; c < 3; ++c) {
            EXPECT_NEAR(cube.at(x, y, c), dir[c], kFloatDirTol)
                << proj.name() << " n " << n << " texel " << x << " " << y;
          }
        }
      }
    }
  }
}

TEST(CubeLayoutTest, ConversionsAreLossless) {
  const Image strip = DirectionCodedStrip(8);
  const Image h_cross = ConvertCubeLayout(strip, CubeLayout::kStrip, CubeLayout::kHorizontalCross);
  const Image v_cross =
      ConvertCubeLayout(h_cross, CubeLayout::kHorizontalCross, CubeLayout::kVerticalCross);
  const Image back = ConvertCubeLayout(v_cross, CubeLayout::kVerticalCross, CubeLayout::kStrip);
  EXPECT_EQ(back.width, strip.width);
  EXPECT_EQ(back.height, strip.height);
  EXPECT_EQ(back.pixels, strip.pixels);
}

TEST(CubeLayoutTest, IndexMappingsAreInverse) {
  const int n = 6;
  for (const CubeLayout layout : kAllLayouts) {
    const CubeLayoutInfo& info = GetCubeLayoutInfo(layout);
    int face_texels = 0;
    for (int y = 0; y < info.rows * n; ++y) {
      for (int x = 0; x < info.cols * n; ++x) {
        Eigen::Vector2i strip_texel;
        if (!StripTexelFromLayoutTexel(layout, n, {x, y}, &strip_texel)) continue;
        ++face_texels;
        EXPECT_EQ(LayoutTexelFromStripTexel(layout, n, strip_texel), Eigen::Vector2i(x, y));
      }
    }
    EXPECT_EQ(face_texels, 6 * n * n);
    Eigen::Vector2i unused;
    EXPECT_FALSE(StripTexelFromLayoutTexel(layout, n, {-1, 0}, &unused));
    EXPECT_FALSE(StripTexelFromLayoutTexel(layout, n, {0, info.rows * n}, &unused));
  }
}

TEST(CubeLayoutTest, SeparateFacesAreTheStripFacesInGlOrder) {
  const int n = 7;
  const Image strip = DirectionCodedStrip(n);
  const auto faces = GlCubeFacesFromStrip(strip);
  for (int gl_face = 0; gl_face < kNumGlCubeFaces; ++gl_face) {
    ASSERT_EQ(faces[gl_face].width, n);
    ASSERT_EQ(faces[gl_face].height, n);
    for (int y = 0; y < n; ++y) {
      for (int x = 0; x < n; ++x) {
        const Eigen::Vector3d dir =
            DirFromCubeFacePixel(WorldFaceOfGlFace(gl_face), n, Eigen::Vector2d(x, y));
        for (int c = 0; c < 3; ++c) EXPECT_NEAR(faces[gl_face].at(x, y, c), dir[c], kFloatDirTol);
      }
    }
  }
  EXPECT_EQ(CubeStripFromGlFaces(faces).pixels, strip.pixels);
}

// The OpenGL spec's cube-map table (GL 4.6, table 8.19): for each face, the
// major axis and the axes of sc and tc, with s = (sc / |ma| + 1) / 2 to the
// right and t = (tc / |ma| + 1) / 2 down the face image. In the GL frame
// d_gl = (x, y, -z), the face image of GL face i at face coordinates (a, b)
// must look along major + a sc_axis + b tc_axis.
TEST(CubeLayoutTest, GlFacesFollowTheGlFaceTable) {
  struct GlFaceAxes {
    Eigen::Vector3d major, sc, tc;
  };
  const Eigen::Vector3d x = Eigen::Vector3d::UnitX(), y = Eigen::Vector3d::UnitY(),
                        z = Eigen::Vector3d::UnitZ();
  const GlFaceAxes table[kNumGlCubeFaces] = {{x, -z, -y}, {-x, z, -y}, {y, x, z},
                                             {-y, x, -z}, {z, x, -y},  {-z, -x, -y}};
  // Directions from face coordinates, in double: a few ulps.
  constexpr double kTableTol = 1e-12;
  const int n = 9;
  for (int gl_face = 0; gl_face < kNumGlCubeFaces; ++gl_face) {
    for (const Eigen::Vector2d& px :
         {Eigen::Vector2d(0, 0), Eigen::Vector2d(8, 0), Eigen::Vector2d(2, 7),
          Eigen::Vector2d(4, 4), Eigen::Vector2d(8, 8)}) {
      const Eigen::Vector2d ab = px * 2.0 / (n - 1) - Eigen::Vector2d::Ones();
      const GlFaceAxes& t = table[gl_face];
      const Eigen::Vector3d gl_dir = (t.major + ab.x() * t.sc + ab.y() * t.tc).normalized();
      const Eigen::Vector3d world = DirFromCubeFacePixel(WorldFaceOfGlFace(gl_face), n, px);
      const Eigen::Vector3d world_in_gl(world.x(), world.y(), -world.z());
      EXPECT_LT((world_in_gl - gl_dir).norm(), kTableTol)
          << kGlCubeFaceNames[gl_face] << " at " << px.transpose();
    }
  }
}

TEST(CubeLayoutTest, WrongShapesAreInputErrors) {
  EXPECT_THROW(
      ConvertCubeLayout(Image(10, 10, 3), CubeLayout::kStrip, CubeLayout::kHorizontalCross),
      InputError);
  EXPECT_THROW(
      ConvertCubeLayout(Image(40, 40, 3), CubeLayout::kHorizontalCross, CubeLayout::kStrip),
      InputError);
  EXPECT_EQ(CubeFaceSizeOfImage(CubeLayout::kVerticalCross, 30, 40), 10);
  std::array<Image, kNumGlCubeFaces> faces;
  for (auto& face : faces) face = Image(4, 4, 3);
  faces[3] = Image(4, 4, 1);
  EXPECT_THROW(CubeStripFromGlFaces(faces), InputError);
}

}  // namespace
}  // namespace mb
