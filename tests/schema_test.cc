// The file formats against their JSON Schemas in docs/formats/: report.json
// (pipeline/unwrap_report.h; with calibration.schema.json and
// bracket.schema.json), both ways (what the type writes is what the schema
// says); the reports of real runs; a render's truth file and the bundled one
// (scene.schema.json); the example manifest (manifest_line.schema.json).

#include "pipeline/unwrap_report.h"

#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "capture/bracket.h"
#include "core/json_util.h"
#include "pipeline/unwrap_job.h"
#include "synth/render.h"
#include "tests/json_schema.h"
#include "tests/scratch_dir.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

const char* const kSchemaDir = MB_SOURCE_DIR "/docs/formats";

json ReadJson(const std::string& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return json::parse(text.str());
}

std::string Join(const std::vector<std::string>& lines) {
  std::string all;
  for (const std::string& l : lines) all += l + "\n";
  return all;
}

Ellipse SomeEllipse() {
  Ellipse e;
  e.center_px = Eigen::Vector2d(320.5, 240.25);
  e.semi_major_px = 101.0;
  e.semi_minor_px = 100.0;
  e.angle_deg = 12.0;
  return e;
}

// A report with every optional part filled in.
UnwrapReport FullReport() {
  UnwrapReport r;
  r.tool = "mirrorball test";
  r.photo.file = "IMG_1.jpg";
  r.photo.width = 640;
  r.photo.height = 480;
  r.photo.format = "jpeg";
  r.photo.bits_per_sample = 8;
  r.photo.capture_time = "2026:01:02 03:04:05";
  r.photo.capture_utc_offset_s = 3600.0;
  r.photo.note = "the reference frame of the bracket; the maps come from the merge";

  MergedBracket merged;
  merged.radiance = Image(640, 480, 3);
  BracketFrameInfo frame;
  frame.path = "IMG_1.jpg";
  frame.exposure_s = 0.01;
  merged.frames = {frame, frame};
  merged.response_curve.push_back({0.0, 0.0, 0.0});
  merged.exposure_disagreement_stops = {0.01};
  merged.warnings = {"a warning"};
  r.bracket = merged.ToJson();

  Calibration& c = r.calibration;
  c.camera = Camera(640, 480, 600, 600, 319.5, 239.5);
  c.intrinsics_source = "EXIF";
  c.fx_sigma_px = c.cx_sigma_px = c.cy_sigma_px = c.k1_sigma = c.k2_sigma = 0.1;
  c.fitted_intrinsics = {"focal", "principal", "k1", "k2"};
  c.model_chosen = "focal+principal+k1+k2";
  c.model_steps.push_back({"focal", "focal", true, "accepted"});
  BallCalibration ball;
  ball.photo = "IMG_1.jpg";
  ball.axis_in_cam = Eigen::Vector3d(0.1, 0.0, 1.0).normalized();
  ball.eps = 0.1;
  ball.radius_mm = 25.0;
  c.balls.push_back(ball);
  r.calibration_file = "fitted from the photo";
  c.scaled = SizeScaling{"camera.yaml", 1280, 960, 640, 480, 0.5, 0.5};

  r.detection = UnwrapReport::Detection{SomeEllipse(), 0.2, 1.0, 0.9, 100, 3};
  r.occlusions.camera_direction_in_output = Eigen::Vector3d(0, 0, 1);
  r.occlusions.camera_latlong_px = Eigen::Vector2d(10, 20);
  r.occlusions.outline_hidden_deg = std::vector<std::pair<double, double>>{{10.0, 30.0}};
  r.previews = UnwrapReport::Previews{-6.6, true};
  r.ball_image.equivalent_radius_px = 100.5;
  r.ball_image.ellipse = SomeEllipse();
  r.resampling.rim.reason = "the floor";
  r.reflectance.model = "none";
  UnwrapReport::Map map;
  map.file = "latlong.exr";
  map.projection = "latlong";
  map.width = 256;
  map.height = 128;
  r.maps.push_back(map);
  r.timings_s = {{"read", 0.1}, {"resample", 0.2}};
  r.total_s = 0.3;
  return r;
}

TEST(ReportSchemaTest, TheFullReportConformsAndWritesEveryFieldOfTheSchema) {
  testing::SchemaChecker schema(kSchemaDir);
  const json j = FullReport().ToJson();
  EXPECT_EQ(Join(schema.Check(j, "report.schema.json")), "");
  // Every field the schema declares is written by some report: the schema
  // names nothing the type does not have.
  EXPECT_EQ(Join(schema.Unwritten(j, "report.schema.json")), "");
}

TEST(ReportSchemaTest, AReportWithoutTheOptionalPartsConforms) {
  UnwrapReport r = FullReport();
  r.bracket.reset();
  r.detection.reset();
  r.previews.reset();
  r.ball_image.ellipse.reset();
  r.occlusions.camera_latlong_px.reset();
  r.occlusions.outline_hidden_deg.reset();
  r.photo.capture_time.reset();
  r.photo.capture_utc_offset_s.reset();
  r.photo.note.clear();
  r.calibration.scaled.reset();
  testing::SchemaChecker schema(kSchemaDir);
  EXPECT_EQ(Join(schema.Check(r.ToJson(), "report.schema.json")), "");
  // ... and the optional parts are what it leaves out.
  const std::string unwritten = Join(schema.Unwritten(r.ToJson(), "report.schema.json"));
  for (const char* part :
       {"/bracket\n", "/detection\n", "/previews\n", "/ball_image/ellipse\n",
        "/occlusions/outline_hidden_deg\n", "/photo/note\n", "/calibration/scaled_from\n"}) {
    EXPECT_NE(unwritten.find(part), std::string::npos) << part << " in\n" << unwritten;
  }
}

// The checker itself: it finds what a wrong report gets wrong.
TEST(ReportSchemaTest, TheCheckerNamesWhatIsWrong) {
  testing::SchemaChecker schema(kSchemaDir);
  json j = FullReport().ToJson();
  j["maps"][0]["projection"] = "mercator";
  j["photo"].erase("width");
  j["resampling"]["surprise"] = 1;
  j["detection"]["visible_fraction"] = 1.5;
  const std::string problems = Join(schema.Check(j, "report.schema.json"));
  EXPECT_NE(problems.find("/maps/0/projection: \"mercator\" is not one of"), std::string::npos)
      << problems;
  EXPECT_NE(problems.find("/photo: missing \"width\""), std::string::npos) << problems;
  EXPECT_NE(problems.find("/resampling: unknown field \"surprise\""), std::string::npos)
      << problems;
  EXPECT_NE(problems.find("/detection/visible_fraction: 1.5 > maximum 1"), std::string::npos)
      << problems;
}

// The reports of real runs (a photo, found and fitted; a bracket) conform.
TEST(ReportSchemaTest, ReportsOfRealRunsConform) {
  const std::string dir = testing::FreshTempDir("report_schema");
  UnwrapJobOptions photo;
  photo.photos = {MB_TEST_DATA_DIR "/photos/tokyo.jpg"};
  photo.out_dir = dir + "/photo";
  photo.latlong_width = 128;
  photo.cube = false;
  photo.quiet = true;
  UnwrapJobOptions bracket = photo;
  bracket.photos.clear();
  for (int i = 0; i < 5; ++i) {
    bracket.photos.push_back(MB_SOURCE_DIR "/samples/bracket/courtyard_" + std::to_string(i) +
                             ".jpg");
  }
  bracket.out_dir = dir + "/bracket";
  testing::SchemaChecker schema(kSchemaDir);
  for (const UnwrapJobOptions& o : {photo, bracket}) {
    const UnwrapJobResult result = RunUnwrapJob(o);
    std::ifstream in(result.report_path);
    std::stringstream text;
    text << in.rdbuf();
    EXPECT_EQ(Join(schema.Check(json::parse(text.str()), "report.schema.json")), "") << o.out_dir;
  }
}

// A truth file as the renderer writes it, and the bundled one, are scenes.
TEST(SceneSchemaTest, TruthFilesConform) {
  const std::string dir = testing::FreshTempDir("scene_schema");
  synth::Scene scene;
  scene.image.width_px = scene.image.height_px = 64;
  scene.camera.fx_px = scene.camera.fy_px = 160.0;
  scene.camera.cx_px = scene.camera.cy_px = 31.5;
  scene.ball.center_in_cam = Eigen::Vector3d(0.5, 0.0, 8.0);
  scene.env.source = synth::EnvSource::kSky;
  scene.sensor.exposure_times_s = {0.5, 2.0};
  scene.render.supersample = 1;
  const synth::WrittenRender written =
      synth::WriteRender(scene, synth::Render(scene), dir + "/photo.png");
  testing::SchemaChecker schema(kSchemaDir);
  for (const std::string& path :
       {written.truth_path, std::string(MB_SOURCE_DIR "/samples/bracket/courtyard.json")}) {
    EXPECT_EQ(Join(schema.Check(ReadJson(path), "scene.schema.json")), "") << path;
  }
}

TEST(ManifestSchemaTest, TheExampleManifestConforms) {
  std::ifstream in(MB_SOURCE_DIR "/docs/batch/captures.jsonl");
  testing::SchemaChecker schema(kSchemaDir);
  int lines = 0;
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] == '#') continue;
    EXPECT_EQ(Join(schema.Check(json::parse(line), "manifest_line.schema.json")), "") << line;
    ++lines;
  }
  EXPECT_GT(lines, 0);
}

}  // namespace
}  // namespace mb
