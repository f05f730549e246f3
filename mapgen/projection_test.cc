#include "mapgen/projection.h"

#include <OpenEXR/ImfEnvmap.h>
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cfloat>
#include <cmath>
#include <functional>
#include <memory>
#include <random>
#include <string>
#include <vector>

namespace mb {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Tolerances. "ulp" is the spacing of doubles near 1 (2.2e-16) unless said.
//
// Two evaluations of one direction from exact inputs (e.g. the two seam
// columns, a face centre): a few ulps through sin / cos / normalisation.
constexpr double kSameDirRad = 1e-14;  // radians
// pixel -> direction -> pixel: a position of up to 1536 px (the largest map
// here) is stored to ulp = 2.3e-13 px, and the mappings are well conditioned
// on their single-valued interior (the lat-long longitude near the poles too,
// as atan2 is scale invariant); observed up to 2.3e-13 px. 1e-11 px is 40
// such ulps, enough for 8k maps too.
constexpr double kRoundTripPx = 1e-11;  // pixels
// direction -> pixel -> direction: ~1e-15 rad of rounding per step, but the
// sphere map multiplies its radial rounding by 4 / (pi - theta) near -Z; for
// 5000 random directions the closest to -Z is ~0.03 rad away (a factor ~1e2).
// Observed up to 2.8e-14 rad.
constexpr double kRoundTripRad = 1e-13;  // radians
// Disc coordinates recomputed from a pixel position: the position's rounding
// (ulp(N) / N ~ 2e-16) times a few.
constexpr double kDiscTol = 1e-13;  // dimensionless, in units of the disc radius
// Near the poles of the disc maps (within 1e-12 .. 1e-4 rad of +-Z): a pixel
// position rounded to ulp(N) ~ N * 2.2e-16 px is an angle of 2 pi / N px^-1 times
// that, 1.4e-15 rad; 1e-14 allows 7 of them.
constexpr double kNearPoleRad = 1e-14;  // radians
// Relative accuracy of a small transverse component (near-rim directions):
// a few ulps, where the cancelling formulas lose 4 to 11 digits.
constexpr double kRelTol = 1e-14;  // relative

// OpenEXR computes in float (FLT_EPSILON = 1.19e-7). We hand it inputs that
// are exact floats, so the differences are its own roundings: float(pi),
// atan2f / sinf / cosf and divisions, each ~1 float ulp of the angle or
// position, and the float rounding of its output. Observed: 1.5 float ulps
// of pi in angle, 1 float ulp of the largest coordinate in position; 8 ulps
// leave margin and are still 1e3 times below a texel of a 2k map.
constexpr double kExrAngleRad = 8 * FLT_EPSILON * kPi;  // radians, 3e-6
// Pixel positions: 8 float ulps of the largest coordinate of the map.
double ExrTolPx(int width, int height) { return 8 * FLT_EPSILON * std::max(width, height); }

constexpr int kNumSamples = 5000;

double AngleBetween(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  // atan2 keeps full precision for tiny angles, where acos(a.b) does not.
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

Eigen::Vector3d RandomDir(std::mt19937& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::Vector3d d;
  do {
    d = Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
  } while (d.norm() < 1e-3);
  return d.normalized();
}

Eigen::Vector2d RandomPixel(const MapProjection& proj, std::mt19937& rng) {
  std::uniform_real_distribution<double> x(-0.5, proj.width() - 0.5);
  std::uniform_real_distribution<double> y(-0.5, proj.height() - 0.5);
  return {x(rng), y(rng)};
}

Eigen::Vector3d Dir(const MapProjection& proj, const Eigen::Vector2d& px) {
  Eigen::Vector3d dir = Eigen::Vector3d::Constant(std::nan(""));
  EXPECT_TRUE(proj.DirFromPixel(px, &dir)) << proj.name() << " at " << px.transpose();
  return dir;
}

Eigen::Vector3d ToDouble(const Imath::V3f& v) { return {v.x, v.y, v.z}; }
Eigen::Vector2d ToDouble(const Imath::V2f& v) { return {v.x, v.y}; }
Imath::V3f ToFloat(const Eigen::Vector3d& v) {
  return {static_cast<float>(v.x()), static_cast<float>(v.y()), static_cast<float>(v.z())};
}
Imath::V2f ToFloat(const Eigen::Vector2d& v) {
  return {static_cast<float>(v.x()), static_cast<float>(v.y())};
}
Imath::Box2i ExrDataWindow(int width, int height) {
  return Imath::Box2i(Imath::V2i(0, 0), Imath::V2i(width - 1, height - 1));
}

// Whether the pixel is where the map is single-valued: not on the lat-long
// seam or poles (nor beyond them), not on or beyond a cube face's border
// texels (duplicated on the neighbour face), not on the rim of a disc map.
bool IsSingleValued(const MapProjection& proj, const Eigen::Vector2d& px) {
  switch (proj.type()) {
    case MapType::kLatLong:
      return px.x() > 0 && px.x() < proj.width() - 1 && px.y() > 0 && px.y() < proj.height() - 1;
    case MapType::kCube:
    case MapType::kCubeHorizontalCross:
    case MapType::kCubeVerticalCross: {
      const int n = dynamic_cast<const CubeProjection&>(proj).face_size();
      const Eigen::Vector2d in_cell = px - n * ((px.array() + 0.5) / n).floor().matrix();
      return in_cell.minCoeff() > 0 && in_cell.maxCoeff() < n - 1;
    }
    case MapType::kAngular:
    case MapType::kSphere: {
      const int n = proj.width();
      const Eigen::Vector2d q(2 * (px.x() + 0.5) / n - 1, 1 - 2 * (px.y() + 0.5) / n);
      return q.norm() < 1.0;
    }
  }
  return false;
}

// ---------------------------------------------------------------------------
// Properties shared by every projection and layout.

struct ProjectionCase {
  MapType type;
  int size_px;
};

std::string CaseName(const testing::TestParamInfo<ProjectionCase>& info) {
  return MapTypeName(info.param.type) + "_" + std::to_string(info.param.size_px);
}

class ProjectionPropertyTest : public testing::TestWithParam<ProjectionCase> {
 protected:
  std::unique_ptr<MapProjection> proj_ = MakeProjection(GetParam().type, GetParam().size_px);
};

TEST_P(ProjectionPropertyTest, PixelDirPixelRoundTrip) {
  std::mt19937 rng(1);
  const MapProjection& proj = *proj_;
  int tested = 0;
  double max_error_px = 0.0;
  for (int i = 0; i < kNumSamples; ++i) {
    const Eigen::Vector2d px = RandomPixel(proj, rng);
    Eigen::Vector3d dir;
    if (!proj.DirFromPixel(px, &dir) || !IsSingleValued(proj, px)) continue;
    ASSERT_NEAR(dir.norm(), 1.0, kSameDirRad);
    max_error_px = std::max(max_error_px, (proj.PixelFromDir(dir) - px).norm());
    ++tested;
  }
  // The single-valued interior is at least an eighth of the image (N = 2
  // crosses: half the cells, a quarter of each).
  EXPECT_GT(tested, kNumSamples / 10);
  EXPECT_LT(max_error_px, kRoundTripPx);
}

TEST_P(ProjectionPropertyTest, DirPixelDirRoundTrip) {
  std::mt19937 rng(2);
  const MapProjection& proj = *proj_;
  double max_error_rad = 0.0;
  for (int i = 0; i < kNumSamples; ++i) {
    const Eigen::Vector3d dir = RandomDir(rng);
    // Any length goes in.
    const Eigen::Vector2d px = proj.PixelFromDir(dir * (i % 2 ? 7.5 : 1e-3));
    Eigen::Vector3d back;
    ASSERT_TRUE(proj.DirFromPixel(px, &back)) << dir.transpose() << " -> " << px.transpose();
    max_error_rad = std::max(max_error_rad, AngleBetween(dir, back));
  }
  EXPECT_LT(max_error_rad, kRoundTripRad);
}

TEST_P(ProjectionPropertyTest, NoDirectionOutsideTheImage) {
  const MapProjection& proj = *proj_;
  const double w = proj.width();
  const double h = proj.height();
  Eigen::Vector3d dir;
  for (const Eigen::Vector2d& px :
       {Eigen::Vector2d(-0.5001, h / 2), Eigen::Vector2d(w - 0.4999, h / 2),
        Eigen::Vector2d(w / 2, -0.5001), Eigen::Vector2d(w / 2, h - 0.4999),
        Eigen::Vector2d(std::nan(""), h / 2)}) {
    EXPECT_FALSE(proj.DirFromPixel(px, &dir)) << px.transpose();
  }
}

TEST_P(ProjectionPropertyTest, FactoryShapeAndName) {
  const int n = GetParam().size_px;
  const MapProjection& proj = *proj_;
  EXPECT_EQ(proj.type(), GetParam().type);
  MapType parsed;
  ASSERT_TRUE(MapTypeFromName(proj.name(), &parsed));
  EXPECT_EQ(parsed, GetParam().type);
  const std::pair<int, int> expected_shape = [&]() -> std::pair<int, int> {
    switch (GetParam().type) {
      case MapType::kLatLong:
        return {2 * n, n};
      case MapType::kCube:
        return {n, 6 * n};
      case MapType::kCubeHorizontalCross:
        return {4 * n, 3 * n};
      case MapType::kCubeVerticalCross:
        return {3 * n, 4 * n};
      case MapType::kAngular:
      case MapType::kSphere:
        return {n, n};
    }
    return {0, 0};
  }();
  EXPECT_EQ(proj.width(), expected_shape.first);
  EXPECT_EQ(proj.height(), expected_shape.second);
}

INSTANTIATE_TEST_SUITE_P(
    AllMaps, ProjectionPropertyTest,
    testing::Values(ProjectionCase{MapType::kLatLong, 2}, ProjectionCase{MapType::kLatLong, 33},
                    ProjectionCase{MapType::kLatLong, 500}, ProjectionCase{MapType::kCube, 2},
                    ProjectionCase{MapType::kCube, 17}, ProjectionCase{MapType::kCube, 256},
                    ProjectionCase{MapType::kCubeHorizontalCross, 2},
                    ProjectionCase{MapType::kCubeHorizontalCross, 64},
                    ProjectionCase{MapType::kCubeVerticalCross, 2},
                    ProjectionCase{MapType::kCubeVerticalCross, 64},
                    ProjectionCase{MapType::kAngular, 2}, ProjectionCase{MapType::kAngular, 31},
                    ProjectionCase{MapType::kAngular, 1024}, ProjectionCase{MapType::kSphere, 2},
                    ProjectionCase{MapType::kSphere, 31}, ProjectionCase{MapType::kSphere, 1024}),
    CaseName);

TEST(MapTypeTest, UnknownNameIsRejected) {
  MapType type = MapType::kSphere;
  EXPECT_FALSE(MapTypeFromName("equirect", &type));
  EXPECT_EQ(type, MapType::kSphere);
}

TEST(MapProjectionDeathTest, ZeroDirectionIsABug) {
  const LatLongProjection proj(16, 8);
  EXPECT_DEATH(proj.PixelFromDir(Eigen::Vector3d::Zero()), "internal check failed");
}

// ---------------------------------------------------------------------------
// Lat-long.

TEST(LatLongTest, SpotChecks) {
  const LatLongProjection proj(65, 33);  // (W - 1) / 4 = 16, (H - 1) / 2 = 16
  const double mid_y = 16;
  EXPECT_LT(AngleBetween(Dir(proj, {32, mid_y}), Eigen::Vector3d::UnitZ()), kSameDirRad);
  EXPECT_LT(AngleBetween(Dir(proj, {16, mid_y}), Eigen::Vector3d::UnitX()), kSameDirRad);
  EXPECT_LT(AngleBetween(Dir(proj, {48, mid_y}), -Eigen::Vector3d::UnitX()), kSameDirRad);
  EXPECT_LT(AngleBetween(Dir(proj, {0, mid_y}), -Eigen::Vector3d::UnitZ()), kSameDirRad);
  EXPECT_LT(AngleBetween(Dir(proj, {64, mid_y}), -Eigen::Vector3d::UnitZ()), kSameDirRad);
  EXPECT_LT(AngleBetween(Dir(proj, {32, 8}), Eigen::Vector3d(0, 1, 1).normalized()), kSameDirRad);

  EXPECT_LT((proj.PixelFromDir(Eigen::Vector3d::UnitZ()) - Eigen::Vector2d(32, 16)).norm(),
            kRoundTripPx);
  EXPECT_LT((proj.PixelFromDir(Eigen::Vector3d::UnitX()) - Eigen::Vector2d(16, 16)).norm(),
            kRoundTripPx);
  EXPECT_LT((proj.PixelFromDir(-Eigen::Vector3d::UnitX()) - Eigen::Vector2d(48, 16)).norm(),
            kRoundTripPx);
  // The poles take longitude 0 (OpenEXR's convention), i.e. the centre column.
  EXPECT_LT((proj.PixelFromDir(Eigen::Vector3d::UnitY()) - Eigen::Vector2d(32, 0)).norm(),
            kRoundTripPx);
  EXPECT_LT((proj.PixelFromDir(-Eigen::Vector3d::UnitY()) - Eigen::Vector2d(32, 32)).norm(),
            kRoundTripPx);
  // On the seam, the sign of a zero x picks the column (atan2, as OpenEXR).
  EXPECT_LT((proj.PixelFromDir({0.0, 0, -1}) - Eigen::Vector2d(0, 16)).norm(), kRoundTripPx);
  EXPECT_LT((proj.PixelFromDir({-0.0, 0, -1}) - Eigen::Vector2d(64, 16)).norm(), kRoundTripPx);
}

TEST(LatLongTest, PolesRowsAreTheYAxis) {
  const LatLongProjection proj(40, 20);
  for (double x = -0.5; x <= 39.5; x += 0.25) {
    EXPECT_LT(AngleBetween(Dir(proj, {x, 0}), Eigen::Vector3d::UnitY()), kSameDirRad) << x;
    EXPECT_LT(AngleBetween(Dir(proj, {x, 19}), -Eigen::Vector3d::UnitY()), kSameDirRad) << x;
  }
}

TEST(LatLongTest, SeamColumnsAreTheSameDirections) {
  const LatLongProjection proj(40, 20);
  for (double y = -0.5; y <= 19.5; y += 0.25) {
    EXPECT_LT(AngleBetween(Dir(proj, {0, y}), Dir(proj, {39, y})), kSameDirRad) << y;
  }
  // Half a texel beyond the seam the formula wraps onto the other side.
  for (double y = 0.5; y <= 18.5; y += 1.0) {
    EXPECT_LT(AngleBetween(Dir(proj, {-0.25, y}), Dir(proj, {38.75, y})), kSameDirRad) << y;
  }
}

TEST(LatLongTest, NeighboursAcrossTheSeamMapToBothEdges) {
  const LatLongProjection proj(1000, 500);
  const double delta_rad = 1e-3;  // either side of lon = +-pi
  const double expected_px = delta_rad / (2 * kPi) * (proj.width() - 1);
  for (double lat_rad = -1.5; lat_rad <= 1.5; lat_rad += 0.1) {
    for (const double lon_rad : {kPi - delta_rad, -kPi + delta_rad}) {
      const Eigen::Vector3d dir(std::sin(lon_rad) * std::cos(lat_rad), std::sin(lat_rad),
                                std::cos(lon_rad) * std::cos(lat_rad));
      const Eigen::Vector2d px = proj.PixelFromDir(dir);
      const double expected_x = lon_rad > 0 ? expected_px : proj.width() - 1 - expected_px;
      EXPECT_NEAR(px.x(), expected_x, kRoundTripPx) << lat_rad << " " << lon_rad;
    }
  }
}

TEST(LatLongTest, LatitudeIsAccurateNearThePoles) {
  // asin(y / |d|) would round 1e-8 rad from the pole onto the pole itself
  // (cos(1e-8) rounds to 1), an error of 1.6e-6 px here. What remains is the
  // rounding of lat / -pi + 1/2, ulp(1/2) * (H - 1) = 5.5e-14 px.
  constexpr double kPolePx = 1e-12;  // pixels
  const LatLongProjection proj(1000, 500);
  for (const double from_pole_rad : {1e-5, 1e-8, 1e-10, 1e-13}) {
    const Eigen::Vector3d dir(0, std::cos(from_pole_rad), std::sin(from_pole_rad));
    const double expected_y = from_pole_rad / kPi * (proj.height() - 1);
    EXPECT_NEAR(proj.PixelFromDir(dir).y(), expected_y, kPolePx) << from_pole_rad;
    EXPECT_NEAR(proj.PixelFromDir(dir).x(), (proj.width() - 1) / 2.0, kRoundTripPx);
  }
}

TEST(LatLongTest, MatchesOpenExrOnRandomDirections) {
  std::mt19937 rng(3);
  for (const auto& [width, height] : {std::pair{64, 32}, std::pair{1000, 500}}) {
    const LatLongProjection proj(width, height);
    const Imath::Box2i dw = ExrDataWindow(width, height);
    const double tol_px = ExrTolPx(width, height);
    int pixel_compared = 0;
    for (int i = 0; i < kNumSamples; ++i) {
      // Both sides get the same (float-exact) input, so only OpenEXR's float
      // arithmetic differs.
      const Imath::V3f dir_f = ToFloat(RandomDir(rng));
      const Eigen::Vector3d dir = ToDouble(dir_f);
      const Eigen::Vector2d px = proj.PixelFromDir(dir);
      const Eigen::Vector2d exr_px = ToDouble(Imf::LatLongMap::pixelPosition(dw, dir_f));
      // Compared as directions, since at the seam and the poles one direction
      // has several pixels and float rounding may pick another of them.
      EXPECT_LT(AngleBetween(Dir(proj, px), Dir(proj, exr_px)), kExrAngleRad) << dir.transpose();
      // And as pixels where the pixel is unique and well conditioned
      // (away from the poles, where d(lon) = d(dir) / cos(lat), and the seam).
      const double lat_rad = std::asin(dir.y() / dir.norm());
      const double lon_rad = std::atan2(dir.x(), dir.z());
      if (std::abs(lat_rad) < kPi / 3 && std::abs(lon_rad) < kPi - 0.01) {
        EXPECT_LT((px - exr_px).norm(), tol_px) << dir.transpose();
        ++pixel_compared;
      }
    }
    EXPECT_GT(pixel_compared, kNumSamples / 2);
  }
}

TEST(LatLongTest, MatchesOpenExrOnRandomPixels) {
  std::mt19937 rng(4);
  for (const auto& [width, height] : {std::pair{64, 32}, std::pair{1000, 500}}) {
    const LatLongProjection proj(width, height);
    const Imath::Box2i dw = ExrDataWindow(width, height);
    for (int i = 0; i < kNumSamples; ++i) {
      const Imath::V2f px_f = ToFloat(RandomPixel(proj, rng));
      const Eigen::Vector3d exr_dir = ToDouble(Imf::LatLongMap::direction(dw, px_f));
      EXPECT_LT(AngleBetween(Dir(proj, ToDouble(px_f)), exr_dir), kExrAngleRad)
          << ToDouble(px_f).transpose();
    }
  }
}

// ---------------------------------------------------------------------------
// Cube: faces and the strip.

const CubeFace kAllFaces[] = {CubeFace::kPosX, CubeFace::kNegX, CubeFace::kPosY,
                              CubeFace::kNegY, CubeFace::kPosZ, CubeFace::kNegZ};

Eigen::Vector3d FaceAxis(CubeFace face) {
  const int i = static_cast<int>(face);
  Eigen::Vector3d axis = Eigen::Vector3d::Zero();
  axis[i / 2] = i % 2 ? -1.0 : 1.0;
  return axis;
}

// The largest step between neighbouring texels of an edge-sampled face: the
// tangent step 2 / (N - 1) bounds the angle (d atan(a) / da <= 1).
double MaxCubeTexelAngleRad(int face_size) { return 2.0 / (face_size - 1); }

TEST(CubeTest, FaceCentresAreTheAxes) {
  for (const int n : {2, 17, 64}) {
    const double c = (n - 1) / 2.0;
    for (const CubeFace face : kAllFaces) {
      EXPECT_LT(AngleBetween(DirFromCubeFacePixel(face, n, {c, c}), FaceAxis(face)), kSameDirRad);
      CubeFace found;
      EXPECT_LT((CubeFacePixelFromDir(FaceAxis(face), n, &found) - Eigen::Vector2d(c, c)).norm(),
                kRoundTripPx);
      EXPECT_EQ(found, face);
      EXPECT_EQ(CubeFaceFromDir(FaceAxis(face)), face);
    }
    for (const CubeLayout layout :
         {CubeLayout::kStrip, CubeLayout::kHorizontalCross, CubeLayout::kVerticalCross}) {
      const CubeProjection proj(n, layout);
      for (const CubeFace face : kAllFaces) {
        const CubeCell& cell = GetCubeLayoutInfo(layout).cells[static_cast<int>(face)];
        const Eigen::Vector2d centre(cell.col * n + c, cell.row * n + c);
        EXPECT_LT(AngleBetween(Dir(proj, centre), FaceAxis(face)), kSameDirRad);
        EXPECT_LT((proj.PixelFromDir(FaceAxis(face)) - centre).norm(), kRoundTripPx);
      }
    }
  }
}

TEST(CubeTest, FaceOrientationTableOfTheHeader) {
  // Image right and image up of each face, as the header's table states.
  struct Row {
    CubeFace face;
    Eigen::Vector3d right, up;
  };
  const Eigen::Vector3d x = Eigen::Vector3d::UnitX(), y = Eigen::Vector3d::UnitY(),
                        z = Eigen::Vector3d::UnitZ();
  const Row table[] = {{CubeFace::kPosX, z, y},  {CubeFace::kNegX, -z, y}, {CubeFace::kPosY, x, z},
                       {CubeFace::kNegY, x, -z}, {CubeFace::kPosZ, -x, y}, {CubeFace::kNegZ, x, y}};
  const int n = 9;
  for (const Row& row : table) {
    const Eigen::Vector3d centre = FaceAxis(row.face);
    EXPECT_LT(AngleBetween(DirFromCubeFacePixel(row.face, n, {n - 1, 4}), centre + row.right),
              kSameDirRad);
    EXPECT_LT(AngleBetween(DirFromCubeFacePixel(row.face, n, {4, 0}), centre + row.up),
              kSameDirRad);
    // Seen from inside: right = viewing direction x up (right-handed frame).
    EXPECT_LT((centre.cross(row.up) - row.right).norm(), kSameDirRad);
  }
}

TEST(CubeTest, StripMatchesOpenExrOnEveryTexel) {
  // Exhaustive on a small face: every positionInFace texel of every face.
  const int n = 9;
  const CubeProjection proj(n);
  const Imath::Box2i dw = ExrDataWindow(n, 6 * n);
  ASSERT_EQ(Imf::CubeMap::sizeOfFace(dw), n);
  for (const CubeFace face : kAllFaces) {
    const auto exr_face = static_cast<Imf::CubeMapFace>(face);
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < n; ++j) {
        const Imath::V2f pif(i, j);
        const Eigen::Vector2d exr_px = ToDouble(Imf::CubeMap::pixelPosition(exr_face, dw, pif));
        const Eigen::Vector3d exr_dir = ToDouble(Imf::CubeMap::direction(exr_face, dw, pif));
        EXPECT_EQ(static_cast<int>(exr_px.y()) / n, static_cast<int>(face));
        EXPECT_LT(AngleBetween(Dir(proj, exr_px), exr_dir), kExrAngleRad)
            << "face " << static_cast<int>(face) << " pif " << i << " " << j;
      }
    }
  }
}

TEST(CubeTest, StripMatchesOpenExrOnRandomDirections) {
  std::mt19937 rng(5);
  for (const int n : {17, 256}) {
    const CubeProjection proj(n);
    const Imath::Box2i dw = ExrDataWindow(n, 6 * n);
    const double tol_px = ExrTolPx(n, 6 * n);
    for (int i = 0; i < kNumSamples; ++i) {
      // A float-exact input: both sides then compare the same |components|,
      // so even the face choice must agree exactly.
      const Imath::V3f dir_f = ToFloat(RandomDir(rng));
      const Eigen::Vector3d dir = ToDouble(dir_f);
      Imf::CubeMapFace exr_face;
      Imath::V2f pif;
      Imf::CubeMap::faceAndPixelPosition(dir_f, dw, exr_face, pif);
      const Eigen::Vector2d exr_px = ToDouble(Imf::CubeMap::pixelPosition(exr_face, dw, pif));
      ASSERT_EQ(static_cast<int>(CubeFaceFromDir(dir)), static_cast<int>(exr_face))
          << dir.transpose();
      EXPECT_LT((proj.PixelFromDir(dir) - exr_px).norm(), tol_px) << dir.transpose();
    }
  }
}

TEST(CubeTest, TiesOnEdgesAndCornersPickOpenExrsFace) {
  // Random directions never tie; the 26 directions with components in
  // {-1, 0, 1} are face centres, edge midpoints and corners, all exact floats.
  const int n = 17;
  const CubeProjection proj(n);
  const Imath::Box2i dw = ExrDataWindow(n, 6 * n);
  for (int i = 0; i < 27; ++i) {
    const Eigen::Vector3d dir(i % 3 - 1, i / 3 % 3 - 1, i / 9 - 1);
    if (dir.isZero()) continue;
    Imf::CubeMapFace exr_face;
    Imath::V2f pif;
    Imf::CubeMap::faceAndPixelPosition(ToFloat(dir), dw, exr_face, pif);
    EXPECT_EQ(static_cast<int>(CubeFaceFromDir(dir)), static_cast<int>(exr_face))
        << dir.transpose();
    const Eigen::Vector2d exr_px = ToDouble(Imf::CubeMap::pixelPosition(exr_face, dw, pif));
    EXPECT_LT((proj.PixelFromDir(dir) - exr_px).norm(), kRoundTripPx) << dir.transpose();
  }
}

TEST(CubeTest, StripMatchesOpenExrOnRandomPixels) {
  std::mt19937 rng(6);
  for (const int n : {17, 256}) {
    const CubeProjection proj(n);
    const Imath::Box2i dw = ExrDataWindow(n, 6 * n);
    // Positions in face on a 1/16 grid, so that OpenEXR's float pixel
    // position is exact and only its direction() rounds.
    std::uniform_int_distribution<int> sixteenths(0, 16 * (n - 1));
    std::uniform_int_distribution<int> face_index(0, kNumCubeFaces - 1);
    for (int i = 0; i < kNumSamples; ++i) {
      const auto exr_face = static_cast<Imf::CubeMapFace>(face_index(rng));
      const Imath::V2f pif(sixteenths(rng) / 16.0f, sixteenths(rng) / 16.0f);
      const Eigen::Vector2d exr_px = ToDouble(Imf::CubeMap::pixelPosition(exr_face, dw, pif));
      const Eigen::Vector3d exr_dir = ToDouble(Imf::CubeMap::direction(exr_face, dw, pif));
      EXPECT_LT(AngleBetween(Dir(proj, exr_px), exr_dir), kExrAngleRad) << exr_px.transpose();
    }
  }
}

// Every border texel of every face lies on a cube edge, so it must have a twin
// with the same direction on each other face sharing that edge (one for an edge
// texel, two for a corner), and the texels next to the twins, one step into
// each face, are within two texel angles of each other (one step either side
// of the edge).
TEST(CubeTest, StripIsContinuousAcrossEveryCubeEdge) {
  for (const int n : {2, 5, 16}) {
    struct BorderTexel {
      int face;
      Eigen::Vector2i px_in_face;
      Eigen::Vector3d dir, inward_dir;
    };
    std::vector<BorderTexel> border;
    for (const CubeFace face : kAllFaces) {
      for (int y = 0; y < n; ++y) {
        for (int x = 0; x < n; ++x) {
          if (x != 0 && y != 0 && x != n - 1 && y != n - 1) continue;
          const Eigen::Vector2i px(x, y);
          // One step towards the face centre (diagonally at corners).
          const Eigen::Vector2i inward(x == 0       ? 1
                                       : x == n - 1 ? n - 2
                                                    : x,
                                       y == 0       ? 1
                                       : y == n - 1 ? n - 2
                                                    : y);
          border.push_back({static_cast<int>(face), px,
                            DirFromCubeFacePixel(face, n, px.cast<double>()),
                            DirFromCubeFacePixel(face, n, inward.cast<double>())});
        }
      }
    }
    ASSERT_EQ(border.size(), 6u * 4 * (n - 1));
    for (const BorderTexel& a : border) {
      const bool corner = (a.px_in_face.x() == 0 || a.px_in_face.x() == n - 1) &&
                          (a.px_in_face.y() == 0 || a.px_in_face.y() == n - 1);
      int twins = 0;
      for (const BorderTexel& b : border) {
        if (b.face == a.face || AngleBetween(a.dir, b.dir) > kSameDirRad) continue;
        ++twins;
        if (n > 2 && !corner) {
          EXPECT_LT(AngleBetween(a.inward_dir, b.inward_dir),
                    2 * MaxCubeTexelAngleRad(n) + kSameDirRad);
          EXPECT_GT(AngleBetween(a.inward_dir, b.inward_dir), kSameDirRad);  // not folded
        }
      }
      EXPECT_EQ(twins, corner ? 2 : 1)
          << "n " << n << " face " << a.face << " texel " << a.px_in_face.transpose();
    }
  }
}

// ---------------------------------------------------------------------------
// Cube crosses: continuity of the picture across every internal edge.

struct ContinuityReport {
  double max_step_rad = 0.0;         // between 4-neighbour texels of one face
  double max_across_edge_rad = 0.0;  // between 4-neighbour texels of two faces
  int pairs_across_edges = 0;
};

// Walks all pairs of 4-neighbour texels of a cols x rows grid of N x N cells
// for which `dir_at` gives a direction.
ContinuityReport WalkNeighbours(int cols, int rows, int n,
                                const std::function<bool(int, int, Eigen::Vector3d*)>& dir_at) {
  ContinuityReport report;
  for (int y = 0; y < rows * n; ++y) {
    for (int x = 0; x < cols * n; ++x) {
      Eigen::Vector3d here;
      if (!dir_at(x, y, &here)) continue;
      for (const Eigen::Vector2i& step : {Eigen::Vector2i(1, 0), Eigen::Vector2i(0, 1)}) {
        const int x2 = x + step.x(), y2 = y + step.y();
        Eigen::Vector3d there;
        if (x2 >= cols * n || y2 >= rows * n || !dir_at(x2, y2, &there)) continue;
        const double angle = AngleBetween(here, there);
        if (x / n != x2 / n || y / n != y2 / n) {
          report.max_across_edge_rad = std::max(report.max_across_edge_rad, angle);
          ++report.pairs_across_edges;
        } else {
          report.max_step_rad = std::max(report.max_step_rad, angle);
        }
      }
    }
  }
  return report;
}

TEST(CubeCrossTest, ContinuousAcrossEveryInternalEdge) {
  for (const CubeLayout layout : {CubeLayout::kHorizontalCross, CubeLayout::kVerticalCross}) {
    for (const int n : {2, 7, 32}) {
      const CubeProjection proj(n, layout);
      const CubeLayoutInfo& info = GetCubeLayoutInfo(layout);
      const ContinuityReport report =
          WalkNeighbours(info.cols, info.rows, n, [&](int x, int y, Eigen::Vector3d* dir) {
            return proj.DirFromPixel(Eigen::Vector2d(x, y), dir);
          });
      // Each cross has 5 internal edges of N texel pairs each.
      EXPECT_EQ(report.pairs_across_edges, 5 * n) << proj.name() << " " << n;
      // Texels either side of an internal edge both lie on the cube edge.
      EXPECT_LT(report.max_across_edge_rad, kSameDirRad) << proj.name() << " " << n;
      EXPECT_LT(report.max_step_rad, MaxCubeTexelAngleRad(n) + kSameDirRad);
    }
  }
}

TEST(CubeCrossTest, TurnedYFacesWouldBeDiscontinuous) {
  // The cross with +Y / -Y turned by 180 degrees (as the crosses centred on
  // world +Z had them): the check above must reject it, or it proves nothing.
  const int n = 8;
  CubeLayoutInfo info = GetCubeLayoutInfo(CubeLayout::kHorizontalCross);
  for (const CubeFace face : {CubeFace::kPosY, CubeFace::kNegY}) {
    info.cells[static_cast<int>(face)].rotated_180 =
        !info.cells[static_cast<int>(face)].rotated_180;
  }
  const auto dir_at = [&](int x, int y, Eigen::Vector3d* dir) {
    for (const CubeFace face : kAllFaces) {
      const CubeCell& cell = info.cells[static_cast<int>(face)];
      if (x / n != cell.col || y / n != cell.row) continue;
      Eigen::Vector2d in_face(x - cell.col * n, y - cell.row * n);
      if (cell.rotated_180) in_face = Eigen::Vector2d::Constant(n - 1) - in_face;
      *dir = DirFromCubeFacePixel(face, n, in_face);
      return true;
    }
    return false;
  };
  const ContinuityReport report = WalkNeighbours(info.cols, info.rows, n, dir_at);
  EXPECT_GT(report.max_across_edge_rad, 1.0);
}

TEST(CubeCrossTest, EmptyCellsHaveNoDirection) {
  const int n = 8;
  for (const CubeLayout layout : {CubeLayout::kHorizontalCross, CubeLayout::kVerticalCross}) {
    const CubeProjection proj(n, layout);
    const CubeLayoutInfo& info = GetCubeLayoutInfo(layout);
    int empty_cells = 0;
    for (int row = 0; row < info.rows; ++row) {
      for (int col = 0; col < info.cols; ++col) {
        const bool has_face =
            std::any_of(info.cells.begin(), info.cells.end(),
                        [&](const CubeCell& cell) { return cell.col == col && cell.row == row; });
        Eigen::Vector3d dir;
        for (const Eigen::Vector2d& offset :
             {Eigen::Vector2d(-0.4, -0.4), Eigen::Vector2d(3.5, 3.5), Eigen::Vector2d(7.4, 7.4)}) {
          const Eigen::Vector2d px = Eigen::Vector2d(col * n, row * n) + offset;
          EXPECT_EQ(proj.DirFromPixel(px, &dir), has_face) << px.transpose();
        }
        empty_cells += has_face ? 0 : 1;
      }
    }
    EXPECT_EQ(empty_cells, 6);
  }
}

// The half-texel steps of a texel's footprint (mapgen/unwrap.cc) stay on its
// face: on the texel's own piece the direction half a texel away is close;
// DirFromPixel there may be on another face of the layout (the strip's +X
// last row and -X first row hold directions 90 degrees apart).
TEST(CubeTest, AFaceContinuesBeyondItsEdgeOnItsOwnPlane) {
  const int n = 8;
  for (const CubeLayout layout :
       {CubeLayout::kStrip, CubeLayout::kHorizontalCross, CubeLayout::kVerticalCross}) {
    const CubeProjection proj(n, layout);
    ASSERT_EQ(proj.PieceSizePx(), n);
    // The header's rule: only a +x or +y step from a piece's last column or
    // row lands on another piece (not at the image's outer edge).
    auto other_piece_rule = [&](const Eigen::Vector2d& step, int x, int y) {
      if (step.x() > 0) return (x + 1) % n == 0 && x + 1 < proj.width();
      if (step.y() > 0) return (y + 1) % n == 0 && y + 1 < proj.height();
      return false;
    };
    double max_step_rad = 0.0, max_jump_rad = 0.0;
    int other_piece = 0;
    for (int y = 0; y < proj.height(); ++y) {
      for (int x = 0; x < proj.width(); ++x) {
        const Eigen::Vector2d texel(x, y);
        Eigen::Vector3d centre;
        if (!proj.DirFromPixel(texel, &centre)) {
          Eigen::Vector3d unused;
          EXPECT_FALSE(proj.DirFromPixelOnPieceOf(texel, texel, &unused));
          continue;
        }
        for (const Eigen::Vector2d& step : {Eigen::Vector2d(0.5, 0), Eigen::Vector2d(-0.5, 0),
                                            Eigen::Vector2d(0, 0.5), Eigen::Vector2d(0, -0.5)}) {
          const Eigen::Vector2d edge = texel + step;
          Eigen::Vector3d on_piece, shared;
          ASSERT_TRUE(proj.DirFromPixelOnPieceOf(edge, texel, &on_piece));
          max_step_rad = std::max(max_step_rad, std::acos(std::min(1.0, on_piece.dot(centre))));
          if (!other_piece_rule(step, x, y)) {
            ASSERT_TRUE(proj.DirFromPixel(edge, &shared));
            EXPECT_LT((shared - on_piece).norm(), kSameDirRad) << edge.transpose();
          } else {
            ++other_piece;
            if (proj.DirFromPixel(edge, &shared)) {
              max_jump_rad = std::max(max_jump_rad, std::acos(std::min(1.0, shared.dot(centre))));
            }
          }
        }
      }
    }
    SCOPED_TRACE(proj.name());
    // Half a texel at most (the texel angle is largest at a face centre).
    EXPECT_LT(max_step_rad, 0.5 * MaxCubeTexelAngleRad(n) + kSameDirRad);
    EXPECT_GT(other_piece, 0);
    if (layout == CubeLayout::kStrip) {
      EXPECT_GT(max_jump_rad, 1.0);
    }
  }
}

TEST(CubeCrossTest, CentreRowIsThePanoramaAroundY) {
  // Along the middle row of the horizontal cross one turns right (as seen from
  // inside): -X, -Z, +X, +Z at the cell centres (GL's -X, +Z, +X, -Z).
  const int n = 9;
  const CubeProjection proj(n, CubeLayout::kHorizontalCross);
  const Eigen::Vector3d expected[] = {-Eigen::Vector3d::UnitX(), -Eigen::Vector3d::UnitZ(),
                                      Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitZ()};
  for (int col = 0; col < 4; ++col) {
    EXPECT_LT(AngleBetween(Dir(proj, {col * n + 4.0, n + 4.0}), expected[col]), kSameDirRad);
  }
  // Up in the centre column is +Y above -Z, down is -Y.
  EXPECT_LT(AngleBetween(Dir(proj, {n + 4.0, 4.0}), Eigen::Vector3d::UnitY()), kSameDirRad);
  EXPECT_LT(AngleBetween(Dir(proj, {n + 4.0, 2 * n + 4.0}), -Eigen::Vector3d::UnitY()),
            kSameDirRad);
}

// ---------------------------------------------------------------------------
// Angular map.

TEST(AngularTest, SpotChecks) {
  for (const int n : {31, 64}) {
    const AngularProjection proj(n);
    const auto pixel_at = [n](double u, double v) {
      return Eigen::Vector2d((u + 1) * n / 2 - 0.5, (1 - v) * n / 2 - 0.5);
    };
    const std::pair<Eigen::Vector2d, Eigen::Vector3d> checks[] = {
        {pixel_at(0, 0), Eigen::Vector3d::UnitZ()},
        {pixel_at(0.5, 0), Eigen::Vector3d::UnitX()},
        {pixel_at(-0.5, 0), -Eigen::Vector3d::UnitX()},
        {pixel_at(0, 0.5), Eigen::Vector3d::UnitY()},
        {pixel_at(0, -0.5), -Eigen::Vector3d::UnitY()},
        {pixel_at(0.25, 0), Eigen::Vector3d(1, 0, 1).normalized()},
    };
    for (const auto& [px, dir] : checks) {
      EXPECT_LT((proj.PixelFromDir(dir) - px).norm(), kRoundTripPx) << dir.transpose();
      EXPECT_LT(AngleBetween(Dir(proj, px), dir), kSameDirRad) << dir.transpose();
    }
    // The rim is -Z all round; PixelFromDir(-Z) returns (u, v) = (1, 0).
    EXPECT_LT((proj.PixelFromDir(-Eigen::Vector3d::UnitZ()) - pixel_at(1, 0)).norm(), kRoundTripPx);
    for (const Eigen::Vector2d& rim :
         {pixel_at(1, 0), pixel_at(-1, 0), pixel_at(0, 1), pixel_at(0, -1)}) {
      EXPECT_LT(AngleBetween(Dir(proj, rim), -Eigen::Vector3d::UnitZ()), kSameDirRad);
    }
    Eigen::Vector3d dir;
    EXPECT_FALSE(proj.DirFromPixel(pixel_at(0.75, 0.75), &dir));  // a corner of the square
  }
}

TEST(AngularTest, RadiusIsLinearInTheAngleFromPlusZ) {
  std::mt19937 rng(7);
  const int n = 512;
  const AngularProjection proj(n);
  for (int i = 0; i < kNumSamples; ++i) {
    const Eigen::Vector3d dir = RandomDir(rng);
    const Eigen::Vector2d px = proj.PixelFromDir(dir);
    const Eigen::Vector2d q(2 * (px.x() + 0.5) / n - 1, 1 - 2 * (px.y() + 0.5) / n);
    EXPECT_NEAR(q.norm(), AngleBetween(dir, Eigen::Vector3d::UnitZ()) / kPi, kDiscTol);
    // The azimuth is the direction's own.
    const Eigen::Vector2d azimuth = dir.head<2>().normalized();
    EXPECT_LT((q.normalized() - azimuth).norm(), kDiscTol / q.norm()) << dir.transpose();
  }
}

TEST(AngularTest, PreciseNearBothPoles) {
  // acos(d.z) would lose these angles entirely (cos(1e-8) rounds to 1).
  const AngularProjection proj(256);
  for (const double angle_rad : {1e-12, 1e-8, 1e-4}) {
    for (const double sign : {1.0, -1.0}) {
      const Eigen::Vector3d dir(std::sin(angle_rad), 0.0, sign * std::cos(angle_rad));
      EXPECT_LT(AngleBetween(Dir(proj, proj.PixelFromDir(dir)), dir), kNearPoleRad)
          << angle_rad << " " << sign;
    }
  }
}

TEST(AngularTest, NearRimDirectionsKeepTheirTransverseComponent) {
  // At u = 1 - 2^-40 the direction is 2.9e-12 rad from -Z; sin(pi u) would
  // only have 4 digits of it.
  const int n = 256;
  const AngularProjection proj(n);
  const double from_rim = std::ldexp(1.0, -40);
  const Eigen::Vector2d px((2 - from_rim) * n / 2 - 0.5, n / 2.0 - 0.5);  // exact in double
  const Eigen::Vector3d dir = Dir(proj, px);
  const double expected_x = std::sin(kPi * from_rim);
  EXPECT_NEAR(dir.x(), expected_x, kRelTol * expected_x);
  EXPECT_EQ(dir.y(), 0.0);
}

// ---------------------------------------------------------------------------
// Sphere map.

// GL_SPHERE_MAP (OpenGL 1.x spec, section 2.10.4) for a unit reflected r.
Eigen::Vector2d GlSphereMapST(const Eigen::Vector3d& r) {
  const double m = 2 * std::sqrt(r.x() * r.x() + r.y() * r.y() + (r.z() + 1) * (r.z() + 1));
  return {r.x() / m + 0.5, r.y() / m + 0.5};
}

Eigen::Vector2d SphereST(const Eigen::Vector2d& px, int n) {
  return {(px.x() + 0.5) / n, 1 - (px.y() + 0.5) / n};
}

TEST(SphereTest, MatchesGlSphereMapOnRandomDirections) {
  std::mt19937 rng(8);
  for (const int n : {31, 1024}) {
    const SphereProjection proj(n);
    for (int i = 0; i < kNumSamples; ++i) {
      const Eigen::Vector3d dir = RandomDir(rng);
      EXPECT_LT((SphereST(proj.PixelFromDir(dir), n) - GlSphereMapST(dir)).norm(), kDiscTol)
          << dir.transpose();
    }
  }
}

TEST(SphereTest, DirFromPixelIsTheMirrorReflectionAndMatchesGl) {
  std::mt19937 rng(9);
  const Eigen::Vector3d view(0, 0, -1);  // orthographic camera looking along -Z
  for (const int n : {31, 1024}) {
    const SphereProjection proj(n);
    int tested = 0;
    for (int i = 0; i < kNumSamples; ++i) {
      const Eigen::Vector2d px = RandomPixel(proj, rng);
      Eigen::Vector3d r;
      if (!proj.DirFromPixel(px, &r)) continue;
      ++tested;
      const Eigen::Vector2d st = SphereST(px, n);
      const Eigen::Vector2d n_xy = 2 * st.array() - 1;
      const Eigen::Vector3d normal(n_xy.x(), n_xy.y(), std::sqrt(1 - n_xy.squaredNorm()));
      const Eigen::Vector3d reflected = view - 2 * view.dot(normal) * normal;
      EXPECT_LT(AngleBetween(r, reflected), kRoundTripRad) << px.transpose();
      EXPECT_LT((GlSphereMapST(r) - st).norm(), kDiscTol) << px.transpose();
    }
    EXPECT_GT(tested, kNumSamples / 2);
  }
}

TEST(SphereTest, SpotChecks) {
  const int n = 64;
  const SphereProjection proj(n);
  const auto pixel_at = [n](double nx, double ny) {
    return Eigen::Vector2d((nx + 1) * n / 2 - 0.5, (1 - ny) * n / 2 - 0.5);
  };
  const double s45 = std::sqrt(0.5);
  const std::pair<Eigen::Vector2d, Eigen::Vector3d> checks[] = {
      {pixel_at(0, 0), Eigen::Vector3d::UnitZ()},  // the ball centre reflects back
      {pixel_at(s45, 0), Eigen::Vector3d::UnitX()}, {pixel_at(-s45, 0), -Eigen::Vector3d::UnitX()},
      {pixel_at(0, s45), Eigen::Vector3d::UnitY()}, {pixel_at(0, -s45), -Eigen::Vector3d::UnitY()},
  };
  for (const auto& [px, dir] : checks) {
    EXPECT_LT((proj.PixelFromDir(dir) - px).norm(), kRoundTripPx) << dir.transpose();
    EXPECT_LT(AngleBetween(Dir(proj, px), dir), kSameDirRad) << dir.transpose();
  }
  EXPECT_LT((proj.PixelFromDir(-Eigen::Vector3d::UnitZ()) - pixel_at(1, 0)).norm(), kRoundTripPx);
  for (const Eigen::Vector2d& rim :
       {pixel_at(1, 0), pixel_at(-1, 0), pixel_at(0, 1), pixel_at(0, -1)}) {
    EXPECT_LT(AngleBetween(Dir(proj, rim), -Eigen::Vector3d::UnitZ()), kSameDirRad);
  }
  Eigen::Vector3d dir;
  EXPECT_FALSE(proj.DirFromPixel(pixel_at(0.75, 0.75), &dir));
}

TEST(SphereTest, StableNearTheRim) {
  const int n = 256;
  const SphereProjection proj(n);
  // At n_x = 1 - 2^-40, n_z^2 = 2^-39 - 2^-80 exactly; 1 - n_x^2 in double
  // would lose the 2^-80 (a relative 1e-12).
  const double from_rim = std::ldexp(1.0, -40);
  const Eigen::Vector2d px((2 - from_rim) * n / 2 - 0.5, n / 2.0 - 0.5);  // exact in double
  const Eigen::Vector3d dir = Dir(proj, px);
  const double n_z = std::sqrt(from_rim * (2 - from_rim));
  const double expected_x = 2 * n_z * (1 - from_rim);
  EXPECT_NEAR(dir.x(), expected_x, kRelTol * expected_x);
  EXPECT_EQ(dir.y(), 0.0);
  // The inverse, through the non-cancelling r.z + 1.
  EXPECT_NEAR(proj.PixelFromDir(dir).x(), px.x(), kRoundTripPx);
  // Pixels ever closer to the rim round-trip.
  for (int k = 3; k <= 15; k += 3) {
    const Eigen::Vector2d near_rim_px((2 - std::pow(10.0, -k)) * n / 2 - 0.5, n / 2.0 - 0.5);
    Eigen::Vector3d near_rim_dir;
    if (!proj.DirFromPixel(near_rim_px, &near_rim_dir)) continue;  // just outside the disc
    EXPECT_LT((proj.PixelFromDir(near_rim_dir) - near_rim_px).norm(), kRoundTripPx) << k;
  }
}

TEST(SphereTest, NearMinusZDirectionsAreCompressedOntoTheRim) {
  // The radius goes as sin(theta / 2), so a pixel position's rounding
  // (~ulp(N) / N = 2.2e-16 of the radius) becomes 4 / (pi - theta) times
  // larger in angle near -Z: at 1e-4 rad from -Z, ~1e-11 rad.
  const SphereProjection proj(256);
  constexpr double kAtTenToMinusFourRad = 1e-10;  // radians, 10x the estimate
  const double from_minus_z_rad = 1e-4;
  const Eigen::Vector3d dir(std::sin(from_minus_z_rad), 0, -std::cos(from_minus_z_rad));
  EXPECT_LT(AngleBetween(Dir(proj, proj.PixelFromDir(dir)), dir), kAtTenToMinusFourRad);
}

}  // namespace
}  // namespace mb
