// The bundled samples (samples/) do what their READMEs say: each real photo
// unwraps with its ball found, and the rendered bracket merges, aligns and
// unwraps to its truth.

#include <cmath>
#include <fstream>
#include <sstream>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/image_io.h"
#include "tests/cli_runner.h"

namespace mb {
namespace {

using ::mb::testing::FreshTempDir;
using ::mb::testing::RunMirrorball;
using nlohmann::json;

const std::string kSamples = std::string(MB_TEST_DATA_DIR) + "/../../samples";

json ReadJson(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return json::parse(ss.str());
}

class SamplePhotoTest : public ::testing::TestWithParam<const char*> {};

TEST_P(SamplePhotoTest, UnwrapsWithTheBallFound) {
  const std::string name = GetParam();
  const std::string out = FreshTempDir(std::string("sample_") + name);
  const auto r = RunMirrorball({"unwrap", kSamples + "/photos/" + name + ".jpg", "--out", out,
                                "--quiet", "--latlong", "512", "--no-preview"});
  ASSERT_EQ(r.exit_status, kExitOk) << r.err;
  const json report = ReadJson(out + "/report.json");
  // The ball nearly fills these frames (samples/photos/README.md; the
  // detection itself is checked against hand annotations in
  // capture/detect_test.cc): a large outline, most of it visible.
  const json& ball = report["detection"];
  ASSERT_TRUE(ball.is_object()) << report.dump(1).substr(0, 2000);
  EXPECT_GT(ball["ellipse"]["axes"][1].get<double>(), 300.0) << name;
  // Most of the outline: the frame edge and the stand hide some (measured:
  // tokyo 0.75, lamp 0.81, room 0.89).
  EXPECT_GT(ball["visible_fraction"].get<double>(), 0.5) << name;
}

INSTANTIATE_TEST_SUITE_P(Photos, SamplePhotoTest, ::testing::Values("tokyo", "room", "lamp"));

// The bracket's frames are moved by known offsets (samples/bracket/README.md):
// the alignment recovers them relative to the middle frame. ECC on a
// 113 px ball in noisy JPEGs: a tenth of a pixel.
constexpr double kShiftTolPx = 0.1;
// Median relative radiance error of the lat-long against the truth: the
// issue-7 target for rendered brackets (tests/unwrap_job_test.cc holds the
// target test on a larger ball). Measured here: 6.5 % on the default
// 282 px wide map of this 113 px ball, whose texels are box means of 8-bit
// JPEG pixels; the guard is that value with a margin, so that a broken merge
// (a wrong response, unaligned frames: 15 % and more) fails.
constexpr double kSampleMedianRelTol = 0.08;

TEST(SampleBracketTest, MergesAlignsAndUnwrapsToItsTruth) {
  const std::string out = FreshTempDir("sample_bracket");
  std::vector<std::string> args = {"unwrap"};
  for (int i = 0; i < 5; ++i) {
    args.push_back(kSamples + "/bracket/courtyard_" + std::to_string(i) + ".jpg");
  }
  for (const std::string& a : {std::string("--out"), out, std::string("--quiet"),
                               std::string("--no-preview"), std::string("--no-cube")}) {
    args.push_back(a);
  }
  const auto r = RunMirrorball(args);
  ASSERT_EQ(r.exit_status, kExitOk) << r.err;
  const json report = ReadJson(out + "/report.json");
  const json truth = ReadJson(kSamples + "/bracket/courtyard.json");
  const json& frames = report["bracket"]["frames"];
  ASSERT_EQ(frames.size(), 5u);
  // Its exposure times are right: no warning about them.
  for (const json& w : report["bracket"]["warnings"]) {
    EXPECT_EQ(w.get<std::string>().find("exposure times"), std::string::npos) << w;
  }
  const json& offsets = truth["sensor"]["frame_offsets_px"];
  ASSERT_EQ(offsets.size(), 5u) << truth["sensor"].dump();
  for (int i = 0; i < 5; ++i) {
    for (int c = 0; c < 2; ++c) {
      const double expected = offsets[i][c].get<double>() - offsets[2][c].get<double>();
      EXPECT_NEAR(frames[i]["shift_px"][c].get<double>(), expected, kShiftTolPx) << "frame " << i;
    }
  }
  const auto v = RunMirrorball({"validate", "--truth", kSamples + "/bracket/courtyard.json",
                                "--map", out + "/latlong.exr", "--json", out + "/v.json", "-q"});
  ASSERT_EQ(v.exit_status, kExitOk) << v.err;
  const json val = ReadJson(out + "/v.json");
  // Solid-angle weighted, as `validate` prints it.
  const double median = val["map"]["radiometric"]["relative_error"]["weighted_median"];
  RecordProperty("weighted_median_relative_error", std::to_string(median));
  EXPECT_LE(median, kSampleMedianRelTol);
}

// The sun is clipped in every frame of the sample bracket: unwrap says so
// once, of the ball's pixels (the maps are made of them), not also of the
// whole frame as `merge` does.
TEST(SampleBracketTest, ClippingInEveryFrameIsSaidOnce) {
  const std::string out = FreshTempDir("sample_bracket_warnings");
  std::vector<std::string> args = {"unwrap"};
  for (int i = 0; i < 5; ++i) {
    args.push_back(kSamples + "/bracket/courtyard_" + std::to_string(i) + ".jpg");
  }
  for (const std::string& a :
       {std::string("--out"), out, std::string("--no-preview"), std::string("--no-cube")}) {
    args.push_back(a);
  }
  const auto r = RunMirrorball(args);
  ASSERT_EQ(r.exit_status, kExitOk) << r.err;
  size_t said = 0;
  for (size_t at = r.err.find("clipped in every frame"); at != std::string::npos;
       at = r.err.find("clipped in every frame", at + 1)) {
    ++said;
  }
  EXPECT_EQ(said, 1u) << r.err;
  EXPECT_NE(r.err.find("pixels of the ball"), std::string::npos) << r.err;
}

// The bracket with real shutter times (1/4096 s to 1/16 s, the EXIF times /
// 256): its maps are in sensor value per second, 256 times the EXIF run's.
// The previews start from the reference frame's exposure and look like that
// photo (at 0 stops they were white: mean code 254 of 255).
TEST(SampleBracketTest, PreviewsLookLikeTheReferencePhoto) {
  const std::string out = FreshTempDir("sample_bracket_preview");
  std::vector<std::string> args = {"unwrap"};
  for (int i = 0; i < 5; ++i) {
    args.push_back(kSamples + "/bracket/courtyard_" + std::to_string(i) + ".jpg");
  }
  for (const std::string& a :
       {std::string("--out"), out, std::string("--quiet"), std::string("--no-cube"),
        std::string("--latlong"), std::string("128"), std::string("--exposures"),
        std::string("1/4096,1/1024,1/256,1/64,1/16")}) {
    args.push_back(a);
  }
  const auto r = RunMirrorball(args);
  ASSERT_EQ(r.exit_status, kExitOk) << r.err;
  const json report = ReadJson(out + "/report.json");
  EXPECT_NEAR(report["previews"]["exposure_stops"].get<double>(), -8.0, 1e-9);
  // The preview's mean code, against the reference frame's (the photo it
  // should look like; the map shows the ball's part of it, so only roughly).
  auto mean_code = [](const std::string& path) {
    ReadOptions raw;
    raw.to_linear = false;
    const Image img = ReadImage(path, raw).image;
    double sum = 0.0;
    for (float v : img.pixels) sum += v;
    return 255.0 * sum / img.pixels.size();
  };
  const double preview = mean_code(out + "/latlong_preview.png");
  const double photo = mean_code(kSamples + "/bracket/courtyard_2.jpg");
  EXPECT_GT(preview, 0.5 * photo);
  EXPECT_LT(preview, std::min(2.0 * photo, 200.0));
}

}  // namespace
}  // namespace mb
