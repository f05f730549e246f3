// `mirrorball calibrate` as a user runs it: bad input (a clear message naming
// the file or option, a non-zero exit, nothing written), several photos of
// one camera, and `unwrap --calib` finding each photo's ball.

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/image_io.h"
#include "pipeline/calibrate_job.h"
#include "synth/render.h"
#include "synth/scene.h"
#include "tests/cli_runner.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using ::mb::testing::FreshTempDir;
using ::mb::testing::RunMirrorball;
using nlohmann::json;

bool Contains(const std::string& haystack, const std::string& needle) {
  return haystack.find(needle) != std::string::npos;
}

// A small render of a ball whose centre is imaged at (x, y): 320 x 240,
// f = 400 px, 6 radii away (image radius ~68 px). Rendered in the test's own
// process (the binary's start-up is what the commands below cost).
std::string RenderBall(const std::string& dir, const std::string& name, double x, double y,
                       int width = 320) {
  synth::Scene scene;
  scene.image.width_px = width;
  scene.image.height_px = 240;
  scene.camera.fx_px = scene.camera.fy_px = 400.0;
  scene.camera.cx_px = 0.5 * (width - 1);
  scene.camera.cy_px = 119.5;
  scene.ball.radius = 1.0;
  scene.ball.center_in_cam = synth::BallCenterFromPixel(scene, {x, y}, 6.0, 1.0);
  scene.env.source = synth::EnvSource::kSky;
  scene.background.kind = synth::BackgroundKind::kConstant;
  scene.background.rgb = Eigen::Vector3d(0.05, 0.05, 0.05);
  scene.sensor.bits = 32;
  scene.render.supersample = 2;
  const std::string path = dir + "/" + name;
  synth::WriteRender(scene, synth::Render(scene), path);
  return path;
}

json ReadJson(const std::string& path) {
  std::ifstream in(path);
  return json::parse(in);
}

TEST(CliCalibrateTest, AnIntrinsicsFileThatDoesNotParseIsRejected) {
  const std::string dir = FreshTempDir("t");
  const std::string photo = RenderBall(dir, "photo.exr", 160, 120);
  const std::string camera = dir + "/camera.yml";
  std::ofstream(camera) << "%YAML:1.0\n: : broken [\n";
  const std::string out = dir + "/calib.json";
  const auto r = RunMirrorball({"calibrate", photo, "--camera", camera, "--json", out});
  EXPECT_EQ(r.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(r.err, "camera.yml")) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST(CliCalibrateTest, AMissingCameraFileIsNamedInOneMessage) {
  const std::string dir = FreshTempDir("t");
  const std::string photo = RenderBall(dir, "photo.exr", 160, 120);
  const std::string out = dir + "/calib.json";
  const auto r =
      RunMirrorball({"calibrate", photo, "--camera", dir + "/missing.yml", "--json", out});
  EXPECT_EQ(r.exit_status, kExitUsage);
  EXPECT_EQ(r.err, "mirrorball: error: " + dir +
                       "/missing.yml: cannot open the camera file: "
                       "no such file\n");  // and nothing from OpenCV
  EXPECT_FALSE(fs::exists(out));
}

TEST(CliCalibrateTest, ACameraFileWithANegativeFocalLengthNamesTheFile) {
  const std::string dir = FreshTempDir("t");
  const std::string photo = RenderBall(dir, "photo.exr", 160, 120);
  const std::string camera = dir + "/camera.yml";
  std::ofstream(camera)
      << "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n"
         "   dt: d\n   data: [ -400., 0., 160., 0., -400., 120., 0., 0., 1. ]\n";
  const std::string out = dir + "/calib.json";
  const auto r = RunMirrorball({"calibrate", photo, "--camera", camera, "--json", out});
  EXPECT_EQ(r.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(r.err, "camera.yml")) << r.err;
  EXPECT_TRUE(Contains(r.err, "focal")) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST(CliCalibrateTest, ANegativeFocalLengthIsRejected) {
  const std::string dir = FreshTempDir("t");
  const std::string photo = RenderBall(dir, "photo.exr", 160, 120);
  const std::string out = dir + "/calib.json";
  const auto r = RunMirrorball({"calibrate", photo, "--focal-px", "-400", "--json", out});
  EXPECT_EQ(r.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(r.err, "--focal-px")) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST(CliCalibrateTest, APrincipalPointFarOutsideTheImageIsRejected) {
  const std::string dir = FreshTempDir("t");
  const std::string photo = RenderBall(dir, "photo.exr", 160, 120);
  const std::string out = dir + "/calib.json";
  const auto r = RunMirrorball({"calibrate", photo, "--principal", "5000,120", "--json", out});
  EXPECT_EQ(r.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(r.err, "--principal")) << r.err;
  EXPECT_TRUE(Contains(r.err, "far outside")) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST(CliCalibrateTest, APhotoWithoutABallIsRejectedByName) {
  const std::string dir = FreshTempDir("t");
  const std::string with_ball = RenderBall(dir, "ball.exr", 160, 120);
  Image empty(320, 240, 3);
  for (int y = 0; y < empty.height; ++y) {
    for (int x = 0; x < empty.width; ++x) {
      for (int c = 0; c < 3; ++c) empty.at(x, y, c) = 0.2f + 0.001f * x;
    }
  }
  const std::string no_ball = dir + "/wall.exr";
  WriteImage(no_ball, empty);
  const std::string out = dir + "/calib.json";
  const auto r = RunMirrorball({"calibrate", with_ball, no_ball, "--json", out});
  EXPECT_EQ(r.exit_status, kExitNoBall);
  EXPECT_TRUE(Contains(r.err, "wall.exr")) << r.err;
  EXPECT_TRUE(Contains(r.err, "no mirror ball")) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST(CliCalibrateTest, PhotosOfDifferentSizesAreRejected) {
  const std::string dir = FreshTempDir("t");
  const std::string a = RenderBall(dir, "a.exr", 160, 120);
  const std::string b = RenderBall(dir, "b.exr", 150, 120, 300);
  const std::string out = dir + "/calib.json";
  const auto r = RunMirrorball({"calibrate", a, b, "--json", out});
  EXPECT_EQ(r.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(r.err, "b.exr")) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST(CliCalibrateTest, AnUnknownModelIsAUsageError) {
  const std::string dir = FreshTempDir("t");
  const std::string photo = RenderBall(dir, "photo.exr", 160, 120);
  const auto r = RunMirrorball({"calibrate", photo, "--model", "everything"});
  EXPECT_EQ(r.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(r.err, "--model")) << r.err;
}

TEST(CliCalibrateTest, SeveralPhotosShareTheCamera) {
  const std::string dir = FreshTempDir("t");
  const std::string a = RenderBall(dir, "left.exr", 90, 80);
  const std::string b = RenderBall(dir, "right.exr", 240, 150);
  const std::string rig = dir + "/rig.json";
  const auto r = RunMirrorball({"calibrate", a, b, "--focal-px", "400", "--json", rig});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  const json calib = ReadJson(rig);
  ASSERT_EQ(calib["balls"].size(), 2u);
  EXPECT_EQ(calib["balls"][0]["photo"], a);
  EXPECT_EQ(calib["balls"][1]["photo"], b);
  EXPECT_EQ(calib["model"]["chosen"], "fixed");  // the focal length was given
  EXPECT_FALSE(calib["model"]["reason"].get<std::string>().empty());
  for (const char* field : {"fx", "fy", "cx", "cy", "distortion", "uncertainty", "fitted"}) {
    EXPECT_TRUE(calib["camera"].contains(field)) << field;
  }
  // Each ball in its own photo: the right one is to the right.
  EXPECT_LT(calib["balls"][0]["axis_in_cam"][0].get<double>(),
            calib["balls"][1]["axis_in_cam"][0].get<double>());
  // The same calibration is printed.
  EXPECT_EQ(json::parse(r.out), calib);
}

// A focal length nobody gave, that EXIF does not hold and the outlines cannot
// tell is assumed: calibrate says so on stderr, as unwrap does (-q too: it
// drops the summary, never a warning).
TEST(CliCalibrateTest, AnAssumedFocalLengthIsWarnedAbout) {
  const std::string dir = FreshTempDir("t");
  // Centred: the outline is a circle whatever the focal length.
  const std::string a = RenderBall(dir, "centre.exr", 159.5, 119.5);
  const auto assumed = RunMirrorball({"calibrate", a});
  ASSERT_EQ(assumed.exit_status, 0) << assumed.err;
  const json calib = json::parse(assumed.out);
  ASSERT_FALSE(calib["camera"]["focal_known"].get<bool>()) << assumed.out;
  EXPECT_TRUE(Contains(assumed.err, "warning: " + a + ": the focal length is not known"))
      << assumed.err;
  EXPECT_TRUE(Contains(assumed.err, "mm-equivalent lens")) << assumed.err;
  const auto quiet = RunMirrorball({"calibrate", a, "-q"});
  ASSERT_EQ(quiet.exit_status, 0) << quiet.err;
  EXPECT_TRUE(Contains(quiet.err, "warning: " + a + ": the focal length is not known"))
      << quiet.err;
  EXPECT_EQ(json::parse(quiet.out), calib);
  const auto given = RunMirrorball({"calibrate", a, "--focal-px", "400"});
  ASSERT_EQ(given.exit_status, 0) << given.err;
  EXPECT_FALSE(Contains(given.err, "warning")) << given.err;
}

TEST(CliCalibrateTest, UnwrapFindsEachPhotosBallInACalibrationOfSeveralPhotos) {
  const std::string dir = FreshTempDir("t");
  CalibrateJobOptions job;
  job.photos = {RenderBall(dir, "left.exr", 90, 80), RenderBall(dir, "right.exr", 240, 150)};
  job.calibrate.intrinsics.focal_px = 400.0;
  job.json_path = dir + "/rig.json";
  RunCalibrateJob(job);

  // unwrap --calib picks the ball of its photo by file name.
  const std::string maps = dir + "/maps";
  const auto u = RunMirrorball({"unwrap", job.photos[1], "--calib", job.json_path, "--out", maps,
                                "--latlong", "64", "--no-cube", "--no-preview"});
  ASSERT_EQ(u.exit_status, 0) << u.err;
  const json report = ReadJson(maps + "/report.json");
  const auto centre = report["ball_image"]["ellipse"]["center"];
  EXPECT_NEAR(centre[0].get<double>(), 240.0, 5.0);
  EXPECT_NEAR(centre[1].get<double>(), 150.0, 5.0);

  // A photo the calibration does not hold is refused, naming the calibration.
  const std::string other = RenderBall(dir, "other.exr", 160, 120);
  const auto bad = RunMirrorball({"unwrap", other, "--calib", job.json_path, "--out",
                                  dir + "/maps2", "--latlong", "64", "--no-cube", "--no-preview"});
  EXPECT_EQ(bad.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(bad.err, "rig.json")) << bad.err;
  EXPECT_TRUE(Contains(bad.err, "by file name")) << bad.err;
  EXPECT_FALSE(fs::exists(dir + "/maps2/report.json"));
}

TEST(CliCalibrateTest, ASingleCalibrationServesAnyPhotoOfTheShoot) {
  // A one-ball calibration (also an older file without photo names) is used
  // for every photo of the same size.
  const std::string dir = FreshTempDir("t");
  CalibrateJobOptions job;
  job.photos = {RenderBall(dir, "a.exr", 160, 120)};
  job.calibrate.intrinsics.focal_px = 400.0;
  job.json_path = dir + "/calib.json";
  RunCalibrateJob(job);
  const std::string calib = job.json_path;
  const std::string b = RenderBall(dir, "b.exr", 160, 120);
  const auto u = RunMirrorball({"unwrap", b, "--calib", calib, "--out", dir + "/maps", "--latlong",
                                "64", "--no-cube", "--no-preview"});
  EXPECT_EQ(u.exit_status, 0) << u.err;
}

// unwrap --calib with calibrate's file makes the maps that unwrap makes when
// it fits the ball itself: the same rim band, whose width comes from the
// fit's uncertainty (which the file carries), and the same fit in the report.
TEST(CliCalibrateTest, UnwrapWithACalibrationFileHasTheRimBandOfItsFit) {
  const std::string dir = FreshTempDir("calib_rim");
  const std::string photo = RenderBall(dir, "a.exr", 200, 130);
  const auto c =
      RunMirrorball({"calibrate", photo, "--focal-px", "400", "--json", dir + "/calib.json"});
  ASSERT_EQ(c.exit_status, 0) << c.err;
  const std::vector<std::string> common = {"--latlong", "64", "--no-cube", "--no-preview", "-q"};
  std::vector<std::string> fit = {"unwrap", photo, "--focal-px", "400", "--out", dir + "/fit"};
  std::vector<std::string> file = {"unwrap", photo,        "--calib", dir + "/calib.json",
                                   "--out",  dir + "/file"};
  fit.insert(fit.end(), common.begin(), common.end());
  file.insert(file.end(), common.begin(), common.end());
  ASSERT_EQ(RunMirrorball(fit).exit_status, 0);
  const auto u = RunMirrorball(file);
  ASSERT_EQ(u.exit_status, 0) << u.err;
  const json a = ReadJson(dir + "/fit/report.json");
  const json b = ReadJson(dir + "/file/report.json");
  const json& rule_a = a["resampling"]["rim_band_rule"];
  const json& rule_b = b["resampling"]["rim_band_rule"];
  EXPECT_GT(rule_a["uncertainty_deg"].get<double>(), 0.0);
  EXPECT_NEAR(rule_b["uncertainty_deg"].get<double>(), rule_a["uncertainty_deg"].get<double>(),
              1e-9);
  EXPECT_NEAR(b["resampling"]["rim_band_deg"].get<double>(),
              a["resampling"]["rim_band_deg"].get<double>(), 1e-9);
  const json& ball_a = a["calibration"]["balls"][0];
  const json& ball_b = b["calibration"]["balls"][0];
  EXPECT_EQ(ball_b["num_inliers"], ball_a["num_inliers"]);
  EXPECT_NEAR(ball_b["uncertainty"]["axis_deg"].get<double>(),
              ball_a["uncertainty"]["axis_deg"].get<double>(), 1e-12);
}

}  // namespace
}  // namespace mb
