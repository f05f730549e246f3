#include "synth/scene_json.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "core/error.h"
#include "tests/scratch_dir.h"

namespace mb::synth {
namespace {

namespace fs = std::filesystem;

// A scene with every field away from its default.
Scene FullScene() {
  Scene s;
  s.image.width_px = 320;
  s.image.height_px = 240;
  s.camera.fx_px = 412.5;
  s.camera.fy_px = 413.25;
  s.camera.cx_px = 161.0;
  s.camera.cy_px = 118.5;
  s.camera.distortion = {-0.1, 0.02, 0.001, -0.002, 0.003};
  s.ball.center_in_cam = Eigen::Vector3d(0.3, -0.2, 7.5);
  s.ball.radius = 0.5;
  s.reflectance.model = ReflectanceModel::kFresnel;
  s.reflectance.n = 2.5;
  s.reflectance.k = 3.1;
  s.env.source = EnvSource::kSky;
  s.env.scale = 0.5;
  s.env.sky.sun_dir_in_env = Eigen::Vector3d(0.1, 0.9, -0.2);
  s.env.sky.sun_rgb = Eigen::Vector3d(40000, 38000, 35000);
  s.env.sky.sun_diameter_deg = 1.0;
  s.env.rotation.yaw_deg = 12.0;
  s.env.rotation.pitch_deg = -3.0;
  s.env.rotation.roll_deg = 1.5;
  s.background.kind = BackgroundKind::kConstant;
  s.background.rgb = Eigen::Vector3d(0.1, 0.2, 0.3);
  s.sensor.exposure_times_s = {0.001, 0.004, 0.016};
  s.sensor.gain = 2.0;
  s.sensor.response.kind = ResponseKind::kGamma;
  s.sensor.response.gamma = 1.8;
  s.sensor.noise.photons_at_full_scale = 20000;
  s.sensor.noise.read_sigma = 0.001;
  s.sensor.seed = 18446744073709551557ULL;  // needs all 64 bits
  s.sensor.bits = 16;
  s.sensor.jpeg_quality = 80;
  s.sensor.frame_offsets_px = {Eigen::Vector2d(0.25, -1.5), Eigen::Vector2d(0, 0),
                               Eigen::Vector2d(-2, 3.125)};
  s.render.supersample = 3;
  return s;
}

TEST(SceneJsonTest, RoundTripIsExact) {
  const Json j = SceneToJson(FullScene());
  EXPECT_EQ(SceneToJson(SceneFromJson(j, "test")), j);
  // Through text too (17 significant digits survive).
  const std::string text = SceneToJsonText(FullScene());
  EXPECT_EQ(SceneToJsonText(SceneFromJsonText(text, "test")), text);
  EXPECT_EQ(SceneFromJson(j, "test").sensor.seed, 18446744073709551557ULL);
}

TEST(SceneJsonTest, RoundTripOfOtherVariants) {
  Scene s = FullScene();
  s.env.source = EnvSource::kChecker;
  s.env.rotation.from_yaw_pitch_roll = false;
  s.env.rotation.matrix = Eigen::Matrix3d::Identity();
  s.env.rotation.matrix << 0, 0, 1, 0, 1, 0, -1, 0, 0;
  s.sensor.response.kind = ResponseKind::kTable;
  s.sensor.response.table = {0.0, 0.3, 0.55, 0.8, 1.0};
  s.background.kind = BackgroundKind::kImage;
  s.background.file = "/data/backdrop.exr";
  s.reflectance.model = ReflectanceModel::kConstant;
  s.reflectance.value = 0.6;
  const Json j = SceneToJson(s);
  const Scene back = SceneFromJson(j, "test");
  EXPECT_EQ(SceneToJson(back), j);
  EXPECT_FALSE(back.env.rotation.from_yaw_pitch_roll);
  EXPECT_EQ(back.env.rotation.matrix, s.env.rotation.matrix);

  s.env.source = EnvSource::kFile;
  s.env.file = "/data/studio.exr";
  s.camera.distortion = {0, 0, 0, 0, 0};
  const Json jf = SceneToJson(s);
  EXPECT_EQ(SceneToJson(SceneFromJson(jf, "test")), jf);
  EXPECT_TRUE(jf["ball"]["outline_ellipse"].is_object());
  EXPECT_EQ(jf["ball"]["outline_points_px"].size(), 360u);
  EXPECT_EQ(jf["env"]["file"], "/data/studio.exr");
}

TEST(SceneJsonTest, DefaultsAndAlternativeForms) {
  // An almost empty file: defaults, principal point at the image centre.
  Scene s = SceneFromJsonText(R"({"image": {"width": 640, "height": 480}})", "t");
  EXPECT_EQ(s.camera.cx_px, 319.5);
  EXPECT_EQ(s.camera.cy_px, 239.5);
  EXPECT_EQ(s.camera.fx_px, 1250.0);  // the default 28.7 deg field of view
  EXPECT_EQ(s.camera.fy_px, 1250.0);
  EXPECT_EQ(s.env.source, EnvSource::kConstant);
  // A field of view instead of a focal length; fy defaults to fx.
  s = SceneFromJsonText(R"({"image": {"width": 200, "height": 100},
                            "camera": {"hfov_deg": 90}})",
                        "t");
  EXPECT_NEAR(s.camera.fx_px, 100.0, 1e-12);
  EXPECT_EQ(s.camera.fy_px, s.camera.fx_px);
  // The ball placed by the pixel of its centre and its distance.
  s = SceneFromJsonText(R"({"image": {"width": 200, "height": 100},
                            "camera": {"fx": 150, "distortion": [-0.1, 0, 0, 0]},
                            "ball": {"center_px": [150, 30], "distance_over_radius": 12,
                                     "radius": 0.25}})",
                        "t");
  EXPECT_NEAR(s.ball.center_in_cam.norm(), 3.0, 1e-12);
  const BallTruth t = ComputeBallTruth(s, 0);
  ASSERT_TRUE(t.center_px.has_value());
  EXPECT_NEAR(t.center_px->x(), 150.0, 1e-9);
  EXPECT_NEAR(t.center_px->y(), 30.0, 1e-9);
  // Grey colours as one number.
  s = SceneFromJsonText(R"({"env": {"generator": "constant", "value": 0.25}})", "t");
  EXPECT_EQ(s.env.constant_rgb, Eigen::Vector3d::Constant(0.25));
}

void ExpectJsonError(const std::string& text, const std::string& needle) {
  try {
    SceneFromJsonText(text, "scene.json");
    ADD_FAILURE() << "accepted: " << text;
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos)
        << "message: " << e.what() << "\nexpected: " << needle;
  }
}

TEST(SceneJsonTest, RejectsUnknownFieldsAndWrongTypes) {
  ExpectJsonError(R"({"camera": {"fxx": 100}})", "scene.json: camera.fxx: unknown field");
  ExpectJsonError(R"({"camera": {"fx": "100"}})", "camera.fx: must be a number (got string)");
  ExpectJsonError(R"({"image": {"width": 100.5}})", "image.width: must be an integer");
  ExpectJsonError(R"({"ball": {"center_in_cam": [1, 2]}})", "ball.center_in_cam: must have 3");
  ExpectJsonError(R"({"env": {"generator": "plasma"}})", "env.generator: must be");
  ExpectJsonError(R"({"env": {"generator": "sky", "cell_deg": 10}})", "env.cell_deg: unknown");
  ExpectJsonError(R"({"env": {"file": "a.exr", "generator": "sky"}})", "not both");
  ExpectJsonError(R"({"sensor": {"seed": -1}})", "sensor.seed: must be a non-negative integer");
  ExpectJsonError(R"({"sensor": {"response": {"type": "log"}}})", "sensor.response.type");
  ExpectJsonError(R"({"sensor": {"frame_offsets_px": [[1, 2, 3]]}})",
                  "sensor.frame_offsets_px[0]: must have 2 numbers");
  ExpectJsonError(R"({"sensor": {"frame_offsets_px": 3}})", "sensor.frame_offsets_px: must be");
  ExpectJsonError(R"({"format": "something-else"})", "format: must be");
  ExpectJsonError(R"({"version": 2})", "version: this program reads version 1");
  ExpectJsonError(R"({"camera": {"fx": 100,)", "scene.json: not valid JSON");
  // A number too large for a double is not a parse error to nlohmann::json
  // but out_of_range (found by fuzz/fuzz_targets.cc: it escaped as a crash).
  ExpectJsonError(R"({"camera": {"fx": 2e811954}})", "scene.json: not valid JSON");
  ExpectJsonError(R"([1, 2])", "must be an object");
}

TEST(SceneJsonTest, RejectsDerivedValuesThatDisagree) {
  Json j = SceneToJson(FullScene());
  j["ball"]["center_in_cam"][2] = 8.0;  // edited without the derived fields
  try {
    SceneFromJson(j, "truth.json");
    ADD_FAILURE() << "accepted a stale eps";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("truth.json: ball.eps"), std::string::npos) << e.what();
  }
  Json k = SceneToJson(FullScene());
  k["env"]["rotation"]["yaw_deg"] = 13.0;
  EXPECT_THROW(SceneFromJson(k, "t"), InputError);
}

TEST(SceneJsonTest, ReadSceneFileResolvesRelativePaths) {
  const fs::path dir = ::mb::testing::FreshTempDir("scene_file");
  fs::create_directories(dir / "sub");
  {
    std::ofstream out(dir / "sub" / "scene.json");
    out << R"({"env": {"file": "../env/studio.exr"}})";
  }
  const Scene s = ReadSceneFile((dir / "sub" / "scene.json").string());
  EXPECT_EQ(s.env.file, (dir / "env" / "studio.exr").lexically_normal().string());
  try {
    ReadSceneFile((dir / "missing.json").string());
    ADD_FAILURE();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("missing.json: no such file"), std::string::npos);
  }
}

}  // namespace
}  // namespace mb::synth
