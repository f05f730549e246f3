// The main job (pipeline/unwrap_job.h) end to end on small renders with known
// truth: photo -> (calibration) -> maps, previews, report.json.

#include "pipeline/unwrap_job.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>

#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfInputFile.h>
#include <OpenEXR/ImfStandardAttributes.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "cli_runner.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/image_io.h"
#include "mapgen/projection.h"
#include "synth/render.h"
#include "synth/scene.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// A chrome ball at 6 radii in a sky, on a dark background: linear EXR photo and its truth JSON.
struct Rendered {
  std::string photo;
  std::string truth;
};

Rendered RenderPhoto(const std::string& dir, const std::string& ext, double reflectance) {
  synth::Scene scene;
  scene.image.width_px = scene.image.height_px = 240;
  scene.camera.fx_px = scene.camera.fy_px = 600.0;
  scene.camera.cx_px = scene.camera.cy_px = 119.5;
  scene.ball.center_in_cam = Eigen::Vector3d(0.0, 0.0, 6.0);
  // A sky with a sun: texture in the ball, as in a real photo (a featureless
  // disc is ranked below textured candidates by the detector).
  scene.env.source = synth::EnvSource::kSky;
  scene.background.kind = synth::BackgroundKind::kConstant;
  scene.background.rgb = Eigen::Vector3d(0.02, 0.02, 0.02);
  scene.reflectance.model = synth::ReflectanceModel::kConstant;
  scene.reflectance.value = reflectance;
  scene.render.supersample = 2;
  const synth::RenderResult render = synth::Render(scene);
  const synth::WrittenRender written = synth::WriteRender(scene, render, dir + "/photo" + ext);
  return {written.image_paths[0], written.truth_path};
}

std::set<std::string> Files(const std::string& dir) {
  std::set<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.insert(e.path().filename().string());
  return names;
}

TEST(UnwrapJob, WithTheTrueCalibrationWritesMapsPreviewsAndReport) {
  const std::string dir = testing::FreshTempDir("unwrap_job_truth");
  const Rendered r = RenderPhoto(dir, ".exr", 1.0);
  UnwrapJobOptions o;
  o.photos = {r.photo};
  o.calib_path = r.truth;
  o.out_dir = dir + "/out";
  o.latlong_width = 128;
  o.angular_size = 64;
  o.quiet = true;
  const UnwrapJobResult result = RunUnwrapJob(o);
  EXPECT_EQ(Files(o.out_dir), (std::set<std::string>{"latlong.exr", "latlong_preview.png",
                                                     "cube.exr", "cube_preview.png", "angular.exr",
                                                     "angular_preview.png", "report.json"}));
  EXPECT_EQ(result.written.size(), 7u);
  EXPECT_EQ(result.written, UnwrapJobOutputs(o));  // what is checked before the run
  const json report = json::parse(ReadTextFile(result.report_path));
  EXPECT_EQ(report["maps"].size(), 3u);
  EXPECT_EQ(report["maps"][0]["width"], 128);
  EXPECT_EQ(report["maps"][1]["width"], 32);  // cube default: lat-long width / 4
  EXPECT_EQ(report["reflectance"]["model"], "none");
  for (const char* stage : {"read_s", "resample_s", "write_s", "total_s"}) {
    EXPECT_TRUE(report["timings"].contains(stage)) << stage;
  }
  const LoadedImage map = ReadImage(o.out_dir + "/latlong.exr");
  EXPECT_EQ(map.image.width, 128);
  EXPECT_EQ(map.image.channels, 4);
}

TEST(UnwrapJob, FitsTheBallWhenNoCalibrationIsGiven) {
  const std::string dir = testing::FreshTempDir("unwrap_job_fit");
  const Rendered r = RenderPhoto(dir, ".png", 1.0);
  UnwrapJobOptions o;
  o.photos = {r.photo};
  o.out_dir = dir + "/out";
  o.latlong_width = 64;
  o.cube = false;
  o.preview = false;
  o.quiet = true;
  o.calibrate.intrinsics.focal_px = 600.0;
  const UnwrapJobResult result = RunUnwrapJob(o);
  EXPECT_EQ(Files(o.out_dir), (std::set<std::string>{"latlong.exr", "overlay.png", "report.json"}));
  const json report = json::parse(ReadTextFile(result.report_path));
  ASSERT_TRUE(report.contains("detection"));
  // The ball's image radius: 600 tan(asin(1/6)) = 101.4 px.
  const double radius = 600.0 * std::tan(std::asin(1.0 / 6.0));
  EXPECT_NEAR(report["ball_image"]["equivalent_radius_px"].get<double>(), radius, 0.5);
  EXPECT_TRUE(report["timings"].contains("detect_and_fit_s"));
}

// The median over valid texels (alpha 1) of a / b, colour channels.
double MedianRatio(const Image& a, const Image& b) {
  std::vector<double> ratios;
  for (int y = 0; y < a.height; ++y)
    for (int x = 0; x < a.width; ++x) {
      if (a.at(x, y, 3) < 1.0f || b.at(x, y, 3) < 1.0f) continue;
      for (int c = 0; c < 3; ++c) {
        if (b.at(x, y, c) > 1e-3f) ratios.push_back(a.at(x, y, c) / b.at(x, y, c));
      }
    }
  if (ratios.empty()) return 0.0;
  std::nth_element(ratios.begin(), ratios.begin() + ratios.size() / 2, ratios.end());
  return ratios[ratios.size() / 2];
}

// A linear 16-bit TIFF, as a raw converter writes it (often with no tag that
// says linear: here it is even tagged sRGB), gives the EXR's maps with
// --response linear; read as sRGB it would be darker.
TEST(UnwrapJob, ResponseSaysHowOnePhotoIsEncoded) {
  const std::string dir = testing::FreshTempDir("unwrap_job_response");
  const Rendered r = RenderPhoto(dir, ".exr", 0.5);
  Image codes = ReadImage(r.photo).image;
  for (float& v : codes.pixels) v = std::min(v, 1.0f);
  codes.encoding = Encoding::kSrgb;  // written as is: code = value * 65535
  WriteOptions tiff;
  tiff.format = PixelFormat::kUint16;
  WriteImage(dir + "/linear16.tif", codes, tiff);

  auto unwrap = [&](const std::string& photo, const std::string& out, ResponseMethod response) {
    UnwrapJobOptions o;
    o.photos = {photo};
    o.calib_path = r.truth;
    o.out_dir = dir + "/" + out;
    o.latlong_width = 64;
    o.cube = false;
    o.preview = false;
    o.quiet = true;
    o.bracket.response = response;
    const UnwrapJobResult result = RunUnwrapJob(o);
    const json report = json::parse(ReadTextFile(result.report_path));
    return std::make_pair(ReadImage(o.out_dir + "/latlong.exr").image,
                          report["photo"]["decoded_from_srgb"].get<bool>());
  };
  const auto [exr, exr_decoded] = unwrap(r.photo, "exr", ResponseMethod::kAuto);
  const auto [linear, linear_decoded] =
      unwrap(dir + "/linear16.tif", "linear", ResponseMethod::kLinear);
  const auto [tagged, tagged_decoded] =
      unwrap(dir + "/linear16.tif", "auto", ResponseMethod::kAuto);
  EXPECT_FALSE(exr_decoded);
  EXPECT_FALSE(linear_decoded);
  EXPECT_TRUE(tagged_decoded);
  // 16-bit codes: the same maps to a few codes in 65535.
  constexpr double kSixteenBitRatioTol = 1e-3;
  EXPECT_NEAR(MedianRatio(linear, exr), 1.0, kSixteenBitRatioTol);
  EXPECT_LT(MedianRatio(tagged, exr), 0.8);

  // What one photo cannot use is refused, not ignored.
  UnwrapJobOptions o;
  o.photos = {r.photo};
  o.out_dir = dir + "/refused";
  o.bracket.exposures_s = {0.01};
  EXPECT_NE(o.ValidationError().find("--exposures"), std::string::npos) << o.ValidationError();
  o.bracket.exposures_s.clear();
  o.bracket.response = ResponseMethod::kDebevec;
  EXPECT_NE(o.ValidationError().find("--response debevec"), std::string::npos);
  o.bracket.response = ResponseMethod::kSrgb;
  o.calib_path = r.truth;
  o.quiet = true;
  try {
    RunUnwrapJob(o);
    ADD_FAILURE() << "--response srgb on an EXR was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("--response srgb"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(o.out_dir));
}

// An 8-bit photo with the sun clipped: the clipped pixels of the ball are
// counted (and warned about); the float render has none. The density D is
// stored as float in the half map (its values exceed the half range on
// large balls), the other channels as half.
TEST(UnwrapJob, ClippedBallPixelsAreCountedAndTheDensityIsStoredAsFloat) {
  const std::string dir = testing::FreshTempDir("unwrap_job_clipped");
  const Rendered png = RenderPhoto(dir, ".png", 1.0);
  const Rendered exr = RenderPhoto(dir, ".exr", 1.0);
  auto run = [&](const Rendered& r, const std::string& out) {
    UnwrapJobOptions o;
    o.photos = {r.photo};
    o.calib_path = r.truth;
    o.out_dir = dir + "/" + out;
    o.latlong_width = 64;
    o.cube = false;
    o.preview = false;
    o.quiet = true;
    o.unwrap.density_channel = true;
    const UnwrapJobResult result = RunUnwrapJob(o);
    return json::parse(ReadTextFile(result.report_path));
  };
  const json from_png = run(png, "png");
  const json from_exr = run(exr, "exr");
  // The rendered photo's pixels at code 255 inside the ball, counted here.
  const LoadedImage photo = ReadPhoto(png.photo);
  const double radius = 600.0 * std::tan(std::asin(1.0 / 6.0));
  std::int64_t expected = 0;
  for (int y = 0; y < photo.image.height; ++y)
    for (int x = 0; x < photo.image.width; ++x) {
      if (std::hypot(x - 119.5, y - 119.5) > radius) continue;
      bool top = false;
      for (int c = 0; c < 3; ++c) top = top || photo.image.at(x, y, c) >= 1.0f;
      expected += top ? 1 : 0;
    }
  ASSERT_GT(expected, 0) << "the render's sun should be clipped in 8 bits";
  // Pixels whose centre is within a pixel of the outline may count or not.
  const double rim_pixels = 2.0 * M_PI * radius;
  EXPECT_NEAR(from_png["photo"]["clipped_on_ball"]["pixels"].get<double>(), expected, rim_pixels);
  EXPECT_GT(from_png["photo"]["clipped_on_ball"]["pixels"].get<int>(), 0);
  EXPECT_EQ(from_exr["photo"]["clipped_on_ball"]["pixels"].get<int>(), 0);

  Imf::InputFile map((dir + "/exr/latlong.exr").c_str());
  const Imf::ChannelList& channels = map.header().channels();
  ASSERT_NE(channels.findChannel("D"), nullptr);
  EXPECT_EQ(channels.findChannel("D")->type, Imf::FLOAT);
  EXPECT_EQ(channels.findChannel("R")->type, Imf::HALF);
  EXPECT_EQ(from_exr["maps"][0]["values_clamped_to_half_max"].get<int>(), 0);
}

// The maps say when the photo was taken (OpenEXR capDate and utcOffset, UTC
// minus local time), from the photo's EXIF DateTimeOriginal, not when they
// were written; report.json says it too.
TEST(UnwrapJob, MapsCarryThePhotosCaptureTime) {
  const std::string dir = testing::FreshTempDir("unwrap_job_capdate");
  const Rendered r = RenderPhoto(dir, ".exr", 1.0);
  const LoadedImage rendered = ReadImage(r.photo);
  WriteOptions dated;
  dated.format = PixelFormat::kFloat;
  dated.attributes["Exif:DateTimeOriginal"] = "2022:06:26 14:17:32.131551+09:00";
  const std::string photo = dir + "/dated.exr";
  WriteImage(photo, rendered.image, dated);
  auto run = [&](const std::string& path, const std::string& out) {
    UnwrapJobOptions o;
    o.photos = {path};
    o.calib_path = r.truth;
    o.out_dir = dir + "/" + out;
    o.latlong_width = 64;
    o.cube = false;
    o.preview = false;
    o.quiet = true;
    return json::parse(ReadTextFile(RunUnwrapJob(o).report_path));
  };
  const json with = run(photo, "dated");
  EXPECT_EQ(with["photo"]["capture_time"], "2022:06:26 14:17:32");
  EXPECT_EQ(with["photo"]["capture_utc_offset_s"], 32400.0);
  Imf::InputFile map((dir + "/dated/latlong.exr").c_str());
  const auto* cap = map.header().findTypedAttribute<Imf::StringAttribute>("capDate");
  ASSERT_NE(cap, nullptr);
  EXPECT_EQ(cap->value(), "2022:06:26 14:17:32");
  const auto* utc = map.header().findTypedAttribute<Imf::FloatAttribute>("utcOffset");
  ASSERT_NE(utc, nullptr);
  EXPECT_EQ(utc->value(), -32400.0f);

  const json without = run(r.photo, "undated");
  EXPECT_TRUE(without["photo"]["capture_time"].is_null());
  EXPECT_TRUE(without["photo"]["capture_utc_offset_s"].is_null());
}

TEST(UnwrapJob, ReflectanceIsDividedOut) {
  // A ball of reflectance 0.5: the corrected map is twice the uncorrected one.
  const std::string dir = testing::FreshTempDir("unwrap_job_reflectance");
  const Rendered r = RenderPhoto(dir, ".exr", 0.5);
  UnwrapJobOptions o;
  o.photos = {r.photo};
  o.calib_path = r.truth;
  o.latlong_width = 64;
  o.cube = false;
  o.preview = false;
  o.quiet = true;
  o.format = MapFileFormat::kExrFloat;
  o.out_dir = dir + "/plain";
  RunUnwrapJob(o);
  o.out_dir = dir + "/corrected";
  ASSERT_TRUE(Reflectance::Parse("constant:0.5", &o.reflectance, nullptr));
  const UnwrapJobResult result = RunUnwrapJob(o);
  const Image plain = ReadImage(dir + "/plain/latlong.exr").image;
  const Image corrected = ReadImage(dir + "/corrected/latlong.exr").image;
  int compared = 0;
  for (int y = 0; y < plain.height; ++y) {
    for (int x = 0; x < plain.width; ++x) {
      if (plain.at(x, y, 3) == 0.0f) continue;
      for (int c = 0; c < 3; ++c) {
        EXPECT_NEAR(corrected.at(x, y, c), 2.0f * plain.at(x, y, c), 1e-5f) << x << "," << y;
        ++compared;
      }
    }
  }
  EXPECT_GT(compared, 1000);
  const json report = json::parse(ReadTextFile(result.report_path));
  EXPECT_EQ(report["reflectance"]["model"], "constant:0.5");
}

TEST(UnwrapJob, BadInputsWriteNothing) {
  const std::string dir = testing::FreshTempDir("unwrap_job_bad");
  const Rendered r = RenderPhoto(dir, ".exr", 1.0);
  UnwrapJobOptions o;
  o.photos = {r.photo};
  o.calib_path = dir + "/missing.json";
  o.out_dir = dir + "/out";
  o.quiet = true;
  EXPECT_THROW(RunUnwrapJob(o), InputError);
  EXPECT_FALSE(fs::exists(o.out_dir));
  o.calib_path = r.truth;
  o.latlong_width = 63;  // odd
  EXPECT_THROW(RunUnwrapJob(o), InputError);
  EXPECT_FALSE(fs::exists(o.out_dir));
  o.latlong_width = 64;
  o.preview_exposure = std::nan("");  // would give black previews
  EXPECT_NE(o.ValidationError().find("--preview-exposure"), std::string::npos);
  EXPECT_THROW(RunUnwrapJob(o), InputError);
  EXPECT_FALSE(fs::exists(o.out_dir));
}

// The largest difference of the colour and alpha channels of two maps.
double MaxDifference(const Image& a, const Image& b) {
  EXPECT_EQ(a.width, b.width);
  EXPECT_EQ(a.height, b.height);
  double most = 0.0;
  for (int y = 0; y < std::min(a.height, b.height); ++y)
    for (int x = 0; x < std::min(a.width, b.width); ++x)
      for (int c = 0; c < 4; ++c)
        most = std::max(most, double(std::abs(a.at(x, y, c) - b.at(x, y, c))));
  return most;
}

// A calibration (--calib) or camera file (--camera, ROS camera_info) made
// at 2x or 3x the photo's size, of the same picture, gives the map of the
// one made at the photo's size, with a warning and report.json's
// calibration.scaled_from.
TEST(UnwrapJob, ACalibrationMadeAtAnotherResolutionIsScaled) {
  // The scaled intrinsics equal the photo's to rounding (1e-13 px): the map's
  // values (about 1, float32) differ by a few float ulps at most.
  constexpr double kScaledMapTol = 1e-5;
  const std::string dir = testing::FreshTempDir("unwrap_job_scaled");
  const Rendered r = RenderPhoto(dir, ".exr", 1.0);
  const auto run = [&](const std::string& name, const std::string& calib,
                       const std::string& camera) {
    UnwrapJobOptions o;
    o.photos = {r.photo};
    o.calib_path = calib;
    o.calibrate.intrinsics.camera_file = camera;
    o.out_dir = dir + "/" + name;
    o.latlong_width = 128;
    o.cube = false;
    o.preview = false;
    o.quiet = true;
    const UnwrapJobResult result = RunUnwrapJob(o);
    return std::pair{ReadImage(o.out_dir + "/latlong.exr").image,
                     json::parse(ReadTextFile(result.report_path))};
  };
  const auto [truth_map, truth_report] = run("truth", r.truth, "");
  EXPECT_FALSE(truth_report["calibration"].contains("scaled_from"));
  // The photo: 240 x 240, fx 600, c 119.5; at s times: fx 600 s, c 120 s - 1/2.
  for (const int s : {2, 3}) {
    json calib = json::parse(ReadTextFile(r.truth));
    calib["image"] = {{"width", 240 * s}, {"height", 240 * s}};
    calib["camera"]["fx"] = calib["camera"]["fy"] = 600.0 * s;
    calib["camera"]["cx"] = calib["camera"]["cy"] = 120.0 * s - 0.5;
    const std::string path = dir + "/calib" + std::to_string(s) + "x.json";
    std::ofstream(path) << calib.dump();
    const auto [map, report] = run("calib" + std::to_string(s), path, "");
    EXPECT_LE(MaxDifference(map, truth_map), kScaledMapTol) << s;
    ASSERT_TRUE(report["calibration"].contains("scaled_from")) << s;
    EXPECT_EQ(report["calibration"]["scaled_from"]["width"], 240 * s);
    EXPECT_NEAR(report["calibration"]["scaled_from"]["scale"][0].get<double>(), 1.0 / s, 1e-15);
    EXPECT_EQ(report["calibration"]["image"]["width"], 240);
  }
  // Fitted from a ROS camera_info file of the same camera, at 1x and 2x.
  const auto ros = [&](int s) {
    const std::string path = dir + "/camera" + std::to_string(s) + "x.yaml";
    const double f = 600.0 * s, c = 120.0 * s - 0.5;
    std::ofstream(path) << "image_width: " << 240 * s << "\nimage_height: " << 240 * s
                        << "\ncamera_name: cam\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: ["
                        << f << ", 0, " << c << ", 0, " << f << ", " << c
                        << ", 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n"
                           "  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]\n";
    return path;
  };
  const auto [fit_map, fit_report] = run("fit1", "", ros(1));
  EXPECT_FALSE(fit_report["calibration"].contains("scaled_from"));
  const auto [fit2_map, fit2_report] = run("fit2", "", ros(2));
  EXPECT_LE(MaxDifference(fit2_map, fit_map), kScaledMapTol);
  ASSERT_TRUE(fit2_report["calibration"].contains("scaled_from"));
  EXPECT_EQ(fit2_report["calibration"]["scaled_from"]["file"], dir + "/camera2x.yaml");
}

TEST(UnwrapJob, WithACalibrationTheHintIsRefusedExceptForABracket) {
  UnwrapJobOptions o;
  o.photos = {"a.jpg"};
  o.calib_path = "rig.json";
  o.out_dir = "maps";
  CircleHint hint;
  hint.center_px = Eigen::Vector2d(100, 100);
  hint.radius_px = 50;
  o.calibrate.detect.hint = hint;
  EXPECT_NE(o.ValidationError().find("--calib gives the camera and the ball; --hint"),
            std::string::npos)
      << o.ValidationError();
  o.photos = {"a.jpg", "b.jpg"};  // the frames are aligned on the hint's disc
  EXPECT_EQ(o.ValidationError().find("--calib gives"), std::string::npos) << o.ValidationError();
}

TEST(UnwrapJobCli, BadReflectanceIsAUsageErrorNamingTheOption) {
  const std::string dir = testing::FreshTempDir("unwrap_job_cli");
  const Rendered r = RenderPhoto(dir, ".exr", 1.0);
  const auto run = testing::RunMirrorball({"unwrap", r.photo, "--calib", r.truth, "--out",
                                           dir + "/out", "--reflectance", "constant:2"});
  EXPECT_EQ(run.exit_status, kExitUsage);
  EXPECT_NE(run.err.find("--reflectance"), std::string::npos) << run.err;
  EXPECT_FALSE(fs::exists(dir + "/out"));
}

TEST(UnwrapJobCli, SummaryLineNamesTheStages) {
  const std::string dir = testing::FreshTempDir("unwrap_job_summary");
  const Rendered r = RenderPhoto(dir, ".exr", 1.0);
  const auto run = testing::RunMirrorball({"unwrap", r.photo, "--calib", r.truth, "--out",
                                           dir + "/out", "--latlong", "64", "--no-preview"});
  ASSERT_EQ(run.exit_status, 0) << run.err;
  // On stdout, as every command's "wrote" lines (the lat-long and the report).
  EXPECT_NE(run.out.find("wrote " + dir + "/out/latlong.exr\n"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("wrote " + dir + "/out/report.json\n"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("resample"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("total"), std::string::npos) << run.out;
  // Not a terminal: no progress bar (no carriage returns).
  EXPECT_EQ(run.err.find('\r'), std::string::npos) << run.err;
  const auto quiet = testing::RunMirrorball({"unwrap", r.photo, "--calib", r.truth, "--out",
                                             dir + "/out2", "--latlong", "64", "--quiet"});
  ASSERT_EQ(quiet.exit_status, 0) << quiet.err;
  EXPECT_EQ(quiet.err, "");
  EXPECT_EQ(quiet.out, "");
}

// The target of issue 7 at the level of the map, through the whole main job
// (detect, fit, merge, unwrap): a rendered 5-exposure 8-bit JPEG bracket of a
// real HDR environment with a sun (clipped in all but the darkest frame), sRGB
// response, noise, and the camera moving by up to 3 px between frames.
// Nothing is given but the photos and the focal length, which a camera writes
// into EXIF (the renderer does not) and a centred ball cannot determine
// (calibrate/camera_fit_test.cc); with the default assumed focal length this
// render comes out 12 % off. capture/bracket_test.cc checks the merged photo
// against the truth (and the sun's energy); this checks the lat-long.
// Median relative radiance error over valid directions (issue 7: 3 %).
constexpr double kBracketLatLongMedianRelTarget = 0.03;

TEST(UnwrapJobCli, RenderedJpegBracketUnwrapsToTheTruth) {
  const std::string dir = testing::FreshTempDir("unwrap_job_bracket");
  synth::Scene s;
  s.image = {720, 720};
  s.camera.fx_px = s.camera.fy_px = 3000;
  s.camera.cx_px = s.camera.cy_px = 359.5;
  s.ball.center_in_cam = Eigen::Vector3d(0.04, -0.03, 10.0);  // about 300 px in radius
  s.env.source = synth::EnvSource::kFile;
  s.env.file = std::string(MB_TEST_DATA_DIR) + "/hdri/sunrise.exr";
  // A grey backdrop, mid-grey in the middle frame (behind the ball, the
  // environment itself would make the outline invisible).
  s.background.kind = synth::BackgroundKind::kConstant;
  s.background.rgb = Eigen::Vector3d(30, 30, 30);
  s.sensor.exposure_times_s = {1.0 / 16384, 1.0 / 2048, 1.0 / 256, 1.0 / 32, 1.0 / 4};  // 3 EV
  s.sensor.frame_offsets_px = {{-1.4, 0.8}, {0.9, -1.1}, {0, 0}, {2.2, 1.3}, {0.6, -2.9}};
  s.sensor.noise.photons_at_full_scale = 20000;
  s.sensor.noise.read_sigma = 0.0005;
  s.sensor.seed = 11;
  s.sensor.jpeg_quality = 95;
  s.render.supersample = 2;
  const synth::RenderResult r = synth::Render(s);
  const synth::WrittenRender written = synth::WriteRender(s, r, dir + "/bracket.jpg");
  ASSERT_EQ(written.image_paths.size(), 5u);

  std::vector<std::string> args = {"unwrap"};
  for (const std::string& p : written.image_paths) args.push_back(p);
  for (const std::string& a :
       {std::string("--out"), dir + "/out", std::string("--quiet"), std::string("--no-preview"),
        std::string("--no-cube"), std::string("--focal-px"), std::string("3000")}) {
    args.push_back(a);
  }
  const auto run = testing::RunMirrorball(args);
  ASSERT_EQ(run.exit_status, kExitOk) << run.err;
  const auto v =
      testing::RunMirrorball({"validate", "--truth", written.truth_path, "--map",
                              dir + "/out/latlong.exr", "--json", dir + "/v.json", "-q"});
  ASSERT_EQ(v.exit_status, kExitOk) << v.err;
  std::ifstream in(dir + "/v.json");
  const json val = json::parse(in);
  const json& rel = val["map"]["radiometric"]["relative_error"];
  const double median = rel["weighted_median"];
  std::cout << "rendered JPEG bracket, whole main job, lat-long: median relative error " << median
            << ", p95 " << rel["weighted_p95"].get<double>() << "\n";
  RecordProperty("weighted_median_relative_error", std::to_string(median));
  EXPECT_LT(median, kBracketLatLongMedianRelTarget);
}

// A hand-held bracket: the frames move by 40 px, more than `merge`'s
// default search (16 px). `unwrap` has no --max-shift and must align them
// itself: every frame aligned to its true offset, and the map as right as a
// tripod's. Then the same frames cropped by hand to different sizes around
// the ball (course material ships brackets so): aligned on the ball too.
constexpr double kHandHeldShiftTolPx = 0.3;  // JPEG frames; the tripod test gets 0.1
// Below capture/bracket's warning (a quarter stop).
constexpr double kExposureAgreementStops = 0.25;
TEST(UnwrapJobCli, HandHeldBracketShiftedByFortyPixelsIsAligned) {
  const std::string dir = testing::FreshTempDir("unwrap_job_handheld");
  synth::Scene s;
  s.image = {480, 480};
  s.camera.fx_px = s.camera.fy_px = 1500;
  s.camera.cx_px = s.camera.cy_px = 239.5;
  s.ball.center_in_cam = Eigen::Vector3d(0.02, -0.01, 10.0);  // about 150 px in radius
  s.env.source = synth::EnvSource::kFile;
  s.env.file = std::string(MB_TEST_DATA_DIR) + "/hdri/sunrise.exr";
  s.background.kind = synth::BackgroundKind::kConstant;
  s.background.rgb = Eigen::Vector3d(30, 30, 30);
  // 3 EV apart; the reference is the second (the lower middle). Without a
  // frame that shows only the sun: how that one aligns is
  // capture/bracket_test.cc's.
  s.sensor.exposure_times_s = {1.0 / 2048, 1.0 / 256, 1.0 / 32, 1.0 / 4};
  // 40 px between the reference and its neighbours; the brightest moves a
  // little more from its neighbour.
  s.sensor.frame_offsets_px = {{-40.0, 3.5}, {0, 0}, {24.3, -32.0}, {20.0, -28.0}};
  s.sensor.noise.photons_at_full_scale = 20000;
  s.sensor.noise.read_sigma = 0.0005;
  s.sensor.seed = 12;
  s.sensor.jpeg_quality = 95;
  s.render.supersample = 2;
  const synth::RenderResult r = synth::Render(s);
  const synth::WrittenRender written = synth::WriteRender(s, r, dir + "/bracket.jpg");
  ASSERT_EQ(written.image_paths.size(), 4u);

  auto unwrap = [&](const std::vector<std::string>& photos, const std::string& out,
                    const std::vector<std::string>& more = {}) {
    std::vector<std::string> args = {"unwrap"};
    args.insert(args.end(), photos.begin(), photos.end());
    args.insert(args.end(), more.begin(), more.end());
    // The frames are aligned on the ball's disc (the hint's: the truth's
    // outline, centre (242.5, 238.0), radius 150.8 px, rounded). The
    // detector under rework (issue 27, part 1) finds this outline but scores
    // it 0.13 to 0.24, below the default 0.35, hence --min-confidence.
    for (const std::string& a :
         {std::string("--out"), out, std::string("--quiet"), std::string("--no-preview"),
          std::string("--no-cube"), std::string("--focal-px"), std::string("1500"),
          std::string("--hint"), std::string("243,238,150"), std::string("--min-confidence"),
          std::string("0.1")}) {
      args.push_back(a);
    }
    return testing::RunMirrorball(args);
  };
  auto check = [&](const std::string& out, const std::vector<Eigen::Vector2d>& shifts) {
    std::ifstream in(out + "/report.json");
    const json report = json::parse(in);
    const json& frames = report["bracket"]["frames"];
    ASSERT_EQ(frames.size(), 4u);
    for (int i : {0, 2, 3}) {
      EXPECT_TRUE(frames[i]["aligned"].get<bool>()) << i;
      EXPECT_NEAR(frames[i]["shift_px"][0].get<double>(), shifts[i].x(), kHandHeldShiftTolPx) << i;
      EXPECT_NEAR(frames[i]["shift_px"][1].get<double>(), shifts[i].y(), kHandHeldShiftTolPx) << i;
    }
    // The exposure check compares aligned pixels: the times agree with them.
    for (const json& stops : report["bracket"]["exposure_disagreement_stops"]) {
      ASSERT_TRUE(stops.is_number()) << stops;
      EXPECT_LT(std::abs(stops.get<double>()), kExposureAgreementStops) << stops;
    }
    const auto v = testing::RunMirrorball({"validate", "--truth", written.truth_path, "--map",
                                           out + "/latlong.exr", "--json", out + "/v.json", "-q"});
    ASSERT_EQ(v.exit_status, kExitOk) << v.err;
    std::ifstream vin(out + "/v.json");
    const double median =
        json::parse(vin)["map"]["radiometric"]["relative_error"]["weighted_median"];
    std::cout << out << ": lat-long median relative error " << median << "\n";
    EXPECT_LT(median, kBracketLatLongMedianRelTarget);
  };
  const auto run = unwrap(written.image_paths, dir + "/out");
  ASSERT_EQ(run.exit_status, kExitOk) << run.err;
  EXPECT_EQ(run.err.find("not aligned"), std::string::npos) << run.err;
  check(dir + "/out", s.sensor.frame_offsets_px);

  // Cropped by hand: the frames but the reference lose a few rows and
  // columns at the top left and bottom right (the reference, the middle
  // exposure, keeps its size, so the truth still applies to the maps).
  struct Crop {
    int x, y, width, height;
  };
  const std::vector<Crop> crops = {
      {3, 1, 475, 477}, {0, 0, 480, 480}, {0, 2, 478, 476}, {2, 4, 477, 474}};
  std::vector<std::string> cropped;
  std::vector<Eigen::Vector2d> shifts;
  for (int i = 0; i < 4; ++i) {
    LoadedImage frame = ReadImage(written.image_paths[i]);
    const Crop c = crops[i];
    Image cut(c.width, c.height, frame.image.channels);
    cut.encoding = frame.image.encoding;
    for (int y = 0; y < c.height; ++y) {
      for (int x = 0; x < c.width; ++x) {
        for (int k = 0; k < cut.channels; ++k) {
          cut.at(x, y, k) = frame.image.at(c.x + x, c.y + y, k);
        }
      }
    }
    const std::string path = dir + "/cut" + std::to_string(i) + ".png";
    WriteOptions wo;
    wo.format = PixelFormat::kUint8;
    WriteImage(path, cut, wo);
    cropped.push_back(path);
    // Placed centred on the 480 x 480 grid, then moved by the offset.
    const Eigen::Vector2d placed((480 - c.width) / 2, (480 - c.height) / 2);
    shifts.push_back(s.sensor.frame_offsets_px[i] + placed - Eigen::Vector2d(c.x, c.y));
  }
  // (PNG has no EXIF exposure time.)
  const auto cut_run = unwrap(cropped, dir + "/cut_out", {"--exposures", "1/2048,1/256,1/32,1/4"});
  ASSERT_EQ(cut_run.exit_status, kExitOk) << cut_run.err;
  check(dir + "/cut_out", shifts);
  std::ifstream in(dir + "/cut_out/report.json");
  const json report = json::parse(in);
  int size_notes = 0;
  for (const json& w : report["bracket"]["warnings"]) {
    size_notes += w.get<std::string>().find("placed centred on the reference") != std::string::npos;
  }
  EXPECT_EQ(size_notes, 3);
}

// The camera and the photographer, and what the user paints out: masked
// directions get alpha 0, the rest of the map is untouched, and the report
// says where the camera direction is.
constexpr double kMaskCameraDeg = 15.0;
// Unmasked texels through the masked sampler (mapgen/unwrap.cc): the same
// value to float round-off, then stored as half (a relative step of 2^-11).
constexpr float kMaskedPathTol = 1e-3f;

TEST(UnwrapJob, CameraConeAndUserMaskGetAlphaZero) {
  const std::string dir = testing::FreshTempDir("unwrap_job_masks");
  const Rendered r = RenderPhoto(dir, ".exr", 1.0);
  UnwrapJobOptions o;
  o.photos = {r.photo};
  o.calib_path = r.truth;
  o.latlong_width = 256;
  o.cube = false;
  o.preview = false;
  o.quiet = true;
  o.out_dir = dir + "/plain";
  RunUnwrapJob(o);
  o.out_dir = dir + "/camera";
  o.mask_camera_deg = kMaskCameraDeg;
  const UnwrapJobResult with_camera = RunUnwrapJob(o);
  const Image plain = ReadImage(dir + "/plain/latlong.exr").image;
  const Image camera = ReadImage(dir + "/camera/latlong.exr").image;
  const json report = json::parse(ReadTextFile(with_camera.report_path));
  const json& cam = report["occlusions"]["camera"];
  EXPECT_GT(cam["photo_pixels_masked"].get<int>(), 0);
  const Eigen::Vector3d to_camera(cam["direction_in_output"][0], cam["direction_in_output"][1],
                                  cam["direction_in_output"][2]);
  // The ball is on the optical axis and the camera looks along -Z (docs/conventions.md): the ball
  // sees the camera towards +Z.
  EXPECT_NEAR((to_camera - Eigen::Vector3d(0, 0, 1)).norm(), 0.0, 1e-9);
  const LatLongProjection proj(256, 128);
  int inside = 0, outside = 0;
  for (int y = 0; y < 128; ++y) {
    for (int x = 0; x < 256; ++x) {
      Eigen::Vector3d d;
      ASSERT_TRUE(proj.DirFromPixel(Eigen::Vector2d(x, y), &d));
      const double deg = std::acos(std::clamp(d.dot(to_camera), -1.0, 1.0)) * 180.0 / M_PI;
      if (deg < kMaskCameraDeg - 2.0) {  // a texel's footprint inside the cone
        EXPECT_GT(plain.at(x, y, 3), 0.99f) << x << "," << y;
        EXPECT_EQ(camera.at(x, y, 3), 0.0f) << x << "," << y;
        ++inside;
      } else if (deg > kMaskCameraDeg + 2.0) {
        EXPECT_EQ(camera.at(x, y, 3), plain.at(x, y, 3)) << x << "," << y;
        EXPECT_NEAR(camera.at(x, y, 0), plain.at(x, y, 0), kMaskedPathTol * plain.at(x, y, 0))
            << x << "," << y;
        ++outside;
      }
    }
  }
  EXPECT_GT(inside, 100);
  EXPECT_GT(outside, 10000);

  // A user mask over the left half of the photo.
  const LoadedImage photo = ReadImage(r.photo);
  Image mask(photo.image.width, photo.image.height, 1);
  for (int y = 0; y < mask.height; ++y) {
    for (int x = 0; x < mask.width / 2; ++x) mask.at(x, y) = 1.0f;
  }
  WriteOptions png;
  png.format = PixelFormat::kUint8;
  WriteImage(dir + "/mask.png", mask, png);
  o.mask_camera_deg = 0.0;
  o.mask_path = dir + "/mask.png";
  o.out_dir = dir + "/user";
  const UnwrapJobResult with_mask = RunUnwrapJob(o);
  const Image user = ReadImage(dir + "/user/latlong.exr").image;
  const json user_report = json::parse(ReadTextFile(with_mask.report_path));
  EXPECT_EQ(user_report["occlusions"]["user_mask"]["photo_pixels_masked"].get<int>(),
            mask.width / 2 * mask.height);
  int valid_plain = 0, valid_user = 0;
  for (int y = 0; y < 128; ++y) {
    for (int x = 0; x < 256; ++x) {
      valid_plain += plain.at(x, y, 3) > 0.0f;
      valid_user += user.at(x, y, 3) > 0.0f;
      if (user.at(x, y, 3) > 0.0f) {
        EXPECT_NEAR(user.at(x, y, 1), plain.at(x, y, 1), kMaskedPathTol * plain.at(x, y, 1));
      }
    }
  }
  // Half the ball's image: about half the directions it sees.
  EXPECT_GT(valid_user, valid_plain / 3);
  EXPECT_LT(valid_user, 2 * valid_plain / 3);

  // A mask of another size: named, nothing written.
  Image small(10, 10, 1);
  WriteImage(dir + "/small.png", small, png);
  o.mask_path = dir + "/small.png";
  o.out_dir = dir + "/bad";
  try {
    RunUnwrapJob(o);
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("small.png: the mask is 10 x 10"), std::string::npos)
        << e.what();
  }
  EXPECT_FALSE(fs::exists(o.out_dir));
}

}  // namespace
}  // namespace mb
