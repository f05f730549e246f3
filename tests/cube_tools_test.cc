// The cube maps read the way the tools that load them read them. An
// environment whose texels encode their own direction is converted to every
// cube layout, the files are read back, and directions are looked up with
// readers written here from the tools' own definitions, independent of
// mapgen/: the OpenGL cube-map face selection (GL 4.6 spec, section 8.13,
// table 8.19: major axis, sc, tc, ma), which GL, Vulkan, D3D, KTX, DDS, Unity,
// three.js and cmft share; cmft's cross arrangements; OpenEXR's CubeMap for
// the strip. The frame of the GL cube is the one docs/conventions.md gives:
// d_gl = (x, y, -z) of the world direction.

#include <cmath>
#include <iostream>
#include <string>
#include <vector>

#include <OpenEXR/ImfEnvmap.h>
#include <gtest/gtest.h>
#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/image_io.h"
#include "core/map_io.h"
#include "pipeline/convert_job.h"
#include "pipeline/unwrap_job.h"
#include "synth/render.h"
#include "synth/scene.h"
#include "tests/scratch_dir.h"

namespace mb {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr int kEnvWidth = 1024;  // the direction-coded lat-long, 1024 x 512
constexpr int kFace = 64;        // cube face size of the maps under test

// A tool's nearest texel is within half a texel of the lookup (1/N in face
// coordinates [-1, 1], per axis); our edge-sampled texel centres sit up to a
// further 1/N from the texel-centred ones GL assumes; on a face the angle
// changes by at most 1 rad per unit of face coordinate. Both axes: sqrt(2).
const double kNearestTexelTolRad = 2.0 * std::sqrt(2.0) / kFace;
// The source is sampled every 2 pi / 1024 rad; resampling it interpolates the
// direction code, which errs by well under two of its texels.
constexpr double kSourceTolRad = 2.0 * 2.0 * kPi / kEnvWidth;
const double kLookupTolRad = kNearestTexelTolRad + kSourceTolRad;

// OpenEXR's LatLongMap direction of texel (x, y) (docs/conventions.md).
Eigen::Vector3d LatLongDir(int x, int y, int w, int h) {
  const double lon = -2.0 * kPi * (static_cast<double>(x) / (w - 1) - 0.5);
  const double lat = -kPi * (static_cast<double>(y) / (h - 1) - 0.5);
  return {std::sin(lon) * std::cos(lat), std::sin(lat), std::cos(lon) * std::cos(lat)};
}

// RGB = (d + 1) / 2 (non-negative: convert clamps negative input to 0).
std::string WriteDirectionCodedEnv(const std::string& dir) {
  Image env(kEnvWidth, kEnvWidth / 2, 3);
  for (int y = 0; y < env.height; ++y) {
    for (int x = 0; x < env.width; ++x) {
      const Eigen::Vector3d d = LatLongDir(x, y, env.width, env.height);
      for (int c = 0; c < 3; ++c) env.at(x, y, c) = static_cast<float>(0.5 * (d[c] + 1.0));
    }
  }
  const std::string path = dir + "/directions.exr";
  MapWriteOptions write;
  write.format = MapFileFormat::kExrFloat;
  WriteMap(path, env, MapType::kLatLong, write);
  return path;
}

// Runs `convert` to one cube layout; returns the output folder.
std::string ConvertTo(const std::string& env, const std::string& dir, const std::string& layout) {
  ConvertOptions opt;
  opt.input_path = env;
  opt.out_dir = dir + "/" + layout;
  opt.cube_size = kFace;
  opt.cube_layout = layout;
  opt.format = MapFileFormat::kExrFloat;
  RunConvert(opt);
  return opt.out_dir;
}

Eigen::Vector3d Decode(const Image& img, int x, int y) {
  const Eigen::Vector3d code(img.at(x, y, 0), img.at(x, y, 1), img.at(x, y, 2));
  return (2.0 * code - Eigen::Vector3d::Ones()).normalized();
}

double AngleRad(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

// ---------------------------------------------------------------------------
// The OpenGL cube-map lookup, from the spec's table: the face
// (GL_TEXTURE_CUBE_MAP_POSITIVE_X + face) and (s, t) in [0, 1]; t = 0 is the
// face image's first row (uploaded top row first, no flip).
struct GlLookup {
  int face = 0;
  double s = 0.0;
  double t = 0.0;
};

GlLookup GlCubeLookup(const Eigen::Vector3d& r) {
  const double ax = std::abs(r.x()), ay = std::abs(r.y()), az = std::abs(r.z());
  int face;
  double sc, tc, ma;
  if (ax >= ay && ax >= az) {
    ma = ax;
    face = r.x() > 0 ? 0 : 1;
    sc = r.x() > 0 ? -r.z() : r.z();
    tc = -r.y();
  } else if (ay >= az) {
    ma = ay;
    face = r.y() > 0 ? 2 : 3;
    sc = r.x();
    tc = r.y() > 0 ? r.z() : -r.z();
  } else {
    ma = az;
    face = r.z() > 0 ? 4 : 5;
    sc = r.z() > 0 ? r.x() : -r.x();
    tc = -r.y();
  }
  return {face, 0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0)};
}

// The nearest texel (GL_NEAREST, texel-centred) of an N x N face.
Eigen::Vector2i NearestTexel(const GlLookup& l, int n) {
  const auto texel = [n](double u) { return std::clamp(static_cast<int>(u * n), 0, n - 1); };
  return {texel(l.s), texel(l.t)};
}

// The documented frames: GL, Vulkan, KTX, DDS, Unity (left-handed, +Z
// forward) look up d_gl = (x, y, -z).
Eigen::Vector3d GlFromWorld(const Eigen::Vector3d& d) { return {d.x(), d.y(), -d.z()}; }
// three.js (right-handed like the world): scene.backgroundRotation /
// environmentRotation y = pi, then its CubeTexture flip of x (flipEnvMap).
Eigen::Vector3d ThreeJsLookupDir(const Eigen::Vector3d& d) {
  const Eigen::Vector3d rotated(-d.x(), d.y(), -d.z());  // Ry(pi) d
  return {-rotated.x(), rotated.y(), rotated.z()};
}

// Well spread test directions (a Fibonacci sphere), none on a cube edge.
std::vector<Eigen::Vector3d> TestDirections() {
  std::vector<Eigen::Vector3d> dirs;
  const int count = 2000;
  const double golden = kPi * (3.0 - std::sqrt(5.0));
  for (int i = 0; i < count; ++i) {
    const double y = 1.0 - 2.0 * (i + 0.5) / count;
    const double r = std::sqrt(1.0 - y * y);
    dirs.emplace_back(r * std::cos(golden * i), y, r * std::sin(golden * i));
  }
  return dirs;
}

struct LookupErrors {
  double max_rad = 0.0;
  double mean_rad = 0.0;
};

// Looks every test direction up with `read` (the direction stored where the
// tool reads `d`) and measures how far it is from `d`.
template <typename Read>
LookupErrors MeasureLookups(const Read& read) {
  LookupErrors e;
  const std::vector<Eigen::Vector3d> dirs = TestDirections();
  for (const Eigen::Vector3d& d : dirs) {
    const double angle = AngleRad(read(d), d);
    e.max_rad = std::max(e.max_rad, angle);
    e.mean_rad += angle / dirs.size();
  }
  return e;
}

class CubeToolsTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(testing::FreshTempDir("cube_tools"));
    env_ = new std::string(WriteDirectionCodedEnv(*dir_));
  }
  static void TearDownTestSuite() {
    delete dir_;
    delete env_;
  }
  static std::string* dir_;
  static std::string* env_;
};
std::string* CubeToolsTest::dir_ = nullptr;
std::string* CubeToolsTest::env_ = nullptr;

// Six files named by their GL face, loaded as GL_TEXTURE_CUBE_MAP_POSITIVE_X
// + i (glTexImage2D per face, top row first), by Unity as a cubemap's faces
// and by three.js's CubeTextureLoader in the order px, nx, py, ny, pz, nz.
TEST_F(CubeToolsTest, FacesLoadAsAGlCubeMapByTheirNames) {
  const std::string out = ConvertTo(*env_, *dir_, "faces");
  const char* const names[6] = {"px", "nx", "py", "ny", "pz", "nz"};
  std::vector<Image> faces;
  for (const char* name : names) {
    faces.push_back(ReadImage(out + "/cube_" + name + ".exr").image);
    ASSERT_EQ(faces.back().width, kFace);
    ASSERT_EQ(faces.back().height, kFace);
  }
  const auto read_gl = [&](const Eigen::Vector3d& lookup_dir) {
    const GlLookup l = GlCubeLookup(lookup_dir);
    const Eigen::Vector2i texel = NearestTexel(l, kFace);
    return Decode(faces[l.face], texel.x(), texel.y());
  };
  const LookupErrors gl =
      MeasureLookups([&](const Eigen::Vector3d& d) { return read_gl(GlFromWorld(d)); });
  EXPECT_LT(gl.max_rad, kLookupTolRad) << "GL / Unity: mean " << gl.mean_rad << " rad";
  const LookupErrors three =
      MeasureLookups([&](const Eigen::Vector3d& d) { return read_gl(ThreeJsLookupDir(d)); });
  EXPECT_LT(three.max_rad, kLookupTolRad) << "three.js: mean " << three.mean_rad << " rad";
}

// cmft's crosses (image.cpp, imageCrossFromCubemap), which Unity's
// "6 Frames Layout" import shares for the horizontal cross: GL faces in the
// cells below, as they are, except the vertical cross's -Z, flipped in x and
// y (turned by 180 degrees).
//        +Y                 +Y
//     -X +Z +X -Z        -X +Z +X
//        -Y                 -Y
//                           -Z
struct CrossCell {
  int col, row;
  bool flipped;
};
constexpr CrossCell kCmftHCross[6] = {{2, 1, false}, {0, 1, false}, {1, 0, false},
                                      {1, 2, false}, {1, 1, false}, {3, 1, false}};
constexpr CrossCell kCmftVCross[6] = {{2, 1, false}, {0, 1, false}, {1, 0, false},
                                      {1, 2, false}, {1, 1, false}, {1, 3, true}};

void ExpectCrossReadsAsCmft(const Image& cross, const CrossCell (&cells)[6]) {
  const auto read = [&](const Eigen::Vector3d& d) {
    const GlLookup l = GlCubeLookup(GlFromWorld(d));
    Eigen::Vector2i texel = NearestTexel(l, kFace);
    const CrossCell& cell = cells[l.face];
    if (cell.flipped) texel = Eigen::Vector2i::Constant(kFace - 1) - texel;
    return Decode(cross, cell.col * kFace + texel.x(), cell.row * kFace + texel.y());
  };
  const LookupErrors e = MeasureLookups(read);
  EXPECT_LT(e.max_rad, kLookupTolRad) << "mean " << e.mean_rad << " rad";
}

TEST_F(CubeToolsTest, HorizontalCrossIsCmftsHCross) {
  const Image cross = ReadImage(ConvertTo(*env_, *dir_, "hcross") + "/cube_hcross.exr").image;
  ASSERT_EQ(cross.width, 4 * kFace);
  ASSERT_EQ(cross.height, 3 * kFace);
  ExpectCrossReadsAsCmft(cross, kCmftHCross);
}

TEST_F(CubeToolsTest, VerticalCrossIsCmftsVCross) {
  const Image cross = ReadImage(ConvertTo(*env_, *dir_, "vcross") + "/cube_vcross.exr").image;
  ASSERT_EQ(cross.width, 3 * kFace);
  ASSERT_EQ(cross.height, 4 * kFace);
  ExpectCrossReadsAsCmft(cross, kCmftVCross);
}

// The strip is OpenEXR's: read with Imf::CubeMap, in the world frame itself.
TEST_F(CubeToolsTest, StripReadsAsOpenExrsCubeMap) {
  const Image strip = ReadImage(ConvertTo(*env_, *dir_, "strip") + "/cube.exr").image;
  ASSERT_EQ(strip.width, kFace);
  ASSERT_EQ(strip.height, 6 * kFace);
  const Imath::Box2i data_window(Imath::V2i(0, 0), Imath::V2i(kFace - 1, 6 * kFace - 1));
  const auto read = [&](const Eigen::Vector3d& d) {
    Imf::CubeMapFace face;
    Imath::V2f pif;
    Imf::CubeMap::faceAndPixelPosition(Imath::V3f(d.x(), d.y(), d.z()), data_window, face, pif);
    const Imath::V2f px = Imf::CubeMap::pixelPosition(face, data_window, pif);
    return Decode(strip, static_cast<int>(std::lround(px.x)), static_cast<int>(std::lround(px.y)));
  };
  const LookupErrors e = MeasureLookups(read);
  // Edge-sampled like the strip: only the rounding to the nearest texel.
  EXPECT_LT(e.max_rad, kLookupTolRad) << "mean " << e.mean_rad << " rad";
}

// ---------------------------------------------------------------------------
// `unwrap` writes its cubes with the same code; checked once end to end on a
// render of a direction-coded environment, unwrapped with its true
// calibration (texels with A = 0, the blind cone and the rim band, skipped).

constexpr int kUnwrapFace = 32;
// The maps' own direction error for a 240 px render with its truth (a ball of
// 100 px radius, about 0.5 deg per photo pixel at its centre), away from the
// rim band: within 1 deg. On top, the nearest-texel error of 32 px faces as
// above; both far below a wrong face (45 deg or more).
constexpr double kUnwrapMapTolRad = 0.02;
const double kUnwrapTolRad = 2.0 * std::sqrt(2.0) / kUnwrapFace + kUnwrapMapTolRad;

std::string UnwrapDirectionRender(const std::string& dir, const std::string& layout) {
  synth::Scene scene;
  scene.image.width_px = scene.image.height_px = 240;
  scene.camera.fx_px = scene.camera.fy_px = 600.0;
  scene.camera.cx_px = scene.camera.cy_px = 119.5;
  scene.ball.center_in_cam = Eigen::Vector3d(0.0, 0.0, 6.0);
  scene.env.source = synth::EnvSource::kDirection;
  scene.render.supersample = 2;
  const synth::WrittenRender written =
      synth::WriteRender(scene, synth::Render(scene), dir + "/photo_" + layout + ".exr");
  UnwrapJobOptions o;
  o.photos = {written.image_paths[0]};
  o.calib_path = written.truth_path;
  o.out_dir = dir + "/unwrap_" + layout;
  o.latlong = false;
  o.cube_size = kUnwrapFace;
  o.cube_layout = layout;
  o.format = MapFileFormat::kExrFloat;
  o.preview = false;
  o.quiet = true;
  RunUnwrapJob(o);
  return o.out_dir;
}

// Looks the test directions up in texel (face, x, y) terms with `texel_of`,
// skipping texels without data; returns the largest error and the count.
template <typename TexelOf>
std::pair<double, int> MeasureValidLookups(const TexelOf& texel_of) {
  double max_rad = 0.0;
  int valid = 0;
  for (const Eigen::Vector3d& d : TestDirections()) {
    const auto [img, x, y] = texel_of(d);
    if (!(img->at(x, y, 3) > 0.0f)) continue;
    max_rad = std::max(max_rad, AngleRad(Decode(*img, x, y), d));
    ++valid;
  }
  return {max_rad, valid};
}

TEST_F(CubeToolsTest, UnwrapFacesAndCrossLoadAsGlAndCmftDo) {
  const std::string faces_dir = UnwrapDirectionRender(*dir_, "faces");
  const char* const names[6] = {"px", "nx", "py", "ny", "pz", "nz"};
  std::vector<Image> faces;
  for (const char* name : names)
    faces.push_back(ReadImage(faces_dir + "/cube_" + name + ".exr").image);
  const auto [faces_max, faces_valid] = MeasureValidLookups([&](const Eigen::Vector3d& d) {
    const GlLookup l = GlCubeLookup(GlFromWorld(d));
    const Eigen::Vector2i t = NearestTexel(l, kUnwrapFace);
    return std::tuple{&faces[l.face], t.x(), t.y()};
  });
  EXPECT_GT(faces_valid, 1000);  // most of the sphere has data
  EXPECT_LT(faces_max, kUnwrapTolRad);

  const Image cross = ReadImage(UnwrapDirectionRender(*dir_, "hcross") + "/cube_hcross.exr").image;
  const auto [cross_max, cross_valid] = MeasureValidLookups([&](const Eigen::Vector3d& d) {
    const GlLookup l = GlCubeLookup(GlFromWorld(d));
    const Eigen::Vector2i t = NearestTexel(l, kUnwrapFace);
    const CrossCell& cell = kCmftHCross[l.face];
    return std::tuple{&cross, cell.col * kUnwrapFace + t.x(), cell.row * kUnwrapFace + t.y()};
  });
  EXPECT_EQ(cross_valid, faces_valid);
  EXPECT_LT(cross_max, kUnwrapTolRad);
  std::cout << "unwrap: largest lookup error " << std::max(faces_max, cross_max) << " rad over "
            << faces_valid << " directions with data\n";
}

}  // namespace
}  // namespace mb
