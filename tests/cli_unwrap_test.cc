// `mirrorball unwrap` on bad input, as a user meets it: a clear message naming
// the file or option, the documented exit status, and nothing (partial) left
// behind. Plus the channels and the rim band rule of a good run.

#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfInputFile.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/image_io.h"
#include "pipeline/unwrap_job.h"
#include "pipeline/unwrap_stages.h"
#include "tests/cli_runner.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using ::mb::testing::FreshTempDir;
using ::mb::testing::RunMirrorball;

bool Contains(const std::string& haystack, const std::string& needle) {
  return haystack.find(needle) != std::string::npos;
}

std::vector<std::string> FilesIn(const fs::path& dir) {
  std::vector<std::string> names;
  if (!fs::is_directory(dir)) return names;
  for (const auto& entry : fs::directory_iterator(dir)) names.push_back(entry.path().filename());
  std::sort(names.begin(), names.end());
  return names;
}

std::string Slurp(const fs::path& path) {
  std::ifstream in(path);
  std::ostringstream os;
  os << in.rdbuf();
  return os.str();
}

// A small float render (photo.exr, 240 x 180: at 160 x 120 the checker's
// rings inside the ball are as likely an outline as its rim, and detection
// refuses) with its truth (photo.json), shared by the tests of this file.
class CliUnwrapTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(FreshTempDir("render"));
    const testing::RunResult r =
        RunMirrorball({"render", "--out", *dir_ + "/photo.exr", "--env-generator", "checker",
                       "--size", "240x180", "--supersample", "1", "--ball-center", "0,0,6"});
    ASSERT_EQ(r.exit_status, 0) << r.err;
  }
  static void TearDownTestSuite() { delete dir_; }
  static std::string Photo() { return *dir_ + "/photo.exr"; }
  static std::string Truth() { return *dir_ + "/photo.json"; }

  static std::string* dir_;
};
std::string* CliUnwrapTest::dir_ = nullptr;

TEST_F(CliUnwrapTest, CalibrationForAnotherPhotoSizeIsRejectedBeforeAnythingIsWritten) {
  // The truth of the render, edited to be a calibration for 200 x 100 photos.
  const std::string tmp = FreshTempDir("other");
  nlohmann::json truth = nlohmann::json::parse(Slurp(Truth()));
  truth["image"]["width"] = 200;
  truth["image"]["height"] = 100;
  const std::string calib = tmp + "/other.json";
  std::ofstream(calib) << truth.dump(2);
  const std::string out = tmp + "/maps";
  const testing::RunResult r =
      RunMirrorball({"unwrap", Photo(), "--calib", calib, "--out", out, "--quiet"});
  EXPECT_EQ(r.exit_status, kExitUsage) << r.err;
  EXPECT_TRUE(Contains(r.err, "other.json")) << r.err;
  EXPECT_TRUE(Contains(r.err, "200 x 100")) << r.err;
  EXPECT_TRUE(Contains(r.err, "240 x 180")) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(CliUnwrapTest, SizesOfZeroOrAboveTheLimitsAreRejected) {
  const std::string tmp = FreshTempDir("sizes");
  const std::string out = tmp + "/maps";
  // On the command line (each run costs a process start: two cases here, the
  // limits of every option in-process below).
  for (const auto& [option, value, message] :
       {std::tuple<std::string, std::string, std::string>{
            "--spheremap", "0", "--spheremap must be at least 2 px (got 0)"},
        {"--cube", "4097", "--cube must be between 2 and 4096 px (got 4097)"}}) {
    const testing::RunResult r =
        RunMirrorball({"unwrap", Photo(), "--calib", Truth(), "--out", out, option, value});
    EXPECT_EQ(r.exit_status, kExitUsage) << option << " " << value << ": " << r.err;
    EXPECT_TRUE(Contains(r.err, message)) << r.err;
    EXPECT_FALSE(fs::exists(out)) << option << " " << value;
  }
  // The job's own checks (0 means "the default" there).
  UnwrapJobOptions job;
  job.photos = {Photo()};
  job.calib_path = Truth();
  job.out_dir = out;
  EXPECT_EQ(job.ValidationError(), "");
  const std::vector<std::pair<int UnwrapJobOptions::*, std::pair<int, std::string>>> cases = {
      {&UnwrapJobOptions::latlong_width, {1, "--latlong must be between 4 and 16384 px (got 1)"}},
      // Width 2 would be a lat-long 1 px high (the projection needs 2).
      {&UnwrapJobOptions::latlong_width, {2, "--latlong must be between 4 and 16384 px (got 2)"}},
      {&UnwrapJobOptions::latlong_width, {-8, "--latlong must be between 4 and 16384 px (got -8)"}},
      {&UnwrapJobOptions::latlong_width,
       {16386, "--latlong must be between 4 and 16384 px (got 16386)"}},
      {&UnwrapJobOptions::cube_size, {4098, "--cube must be between 2 and 4096 px (got 4098)"}},
      {&UnwrapJobOptions::angular_size,
       {8193, "--angular must be between 2 and 8192 px (got 8193)"}},
      {&UnwrapJobOptions::sphere_size,
       {100000, "--spheremap must be between 2 and 8192 px (got 100000)"}},
  };
  for (const auto& [field, c] : cases) {
    UnwrapJobOptions bad = job;
    bad.*field = c.first;
    EXPECT_EQ(bad.ValidationError(), c.second);
  }
  // The largest and the smallest sizes (lat-long width, cube face, disc maps).
  for (const auto& [latlong, cube, disc] :
       {std::tuple<int, int, int>{16384, 4096, 8192}, {4, 2, 2}}) {
    UnwrapJobOptions good = job;
    good.latlong_width = latlong;
    good.cube_size = cube;
    good.angular_size = good.sphere_size = disc;
    EXPECT_EQ(good.ValidationError(), "") << latlong;
  }
}

// The default cube face is lat-long width / 4 made even (it was 309 px for a
// 1236 px lat-long), or the nearest power of two with --cube-round pow2.
TEST_F(CliUnwrapTest, DefaultCubeFaceIsEvenOrAPowerOfTwo) {
  const std::string tmp = FreshTempDir("cube_round");
  const auto cube_width = [&](const std::vector<std::string>& extra) {
    std::vector<std::string> args = {"unwrap",       Photo(),       "--calib",   Truth(),
                                     "--out",        tmp + "/maps", "--latlong", "1236",
                                     "--no-preview", "--quiet"};
    args.insert(args.end(), extra.begin(), extra.end());
    const testing::RunResult r = RunMirrorball(args);
    EXPECT_EQ(r.exit_status, 0) << r.err;
    int w = 0, h = 0, c = 0;
    ReadImageMetadata(tmp + "/maps/cube.exr", &w, &h, &c);
    EXPECT_EQ(h, 6 * w);
    return w;
  };
  EXPECT_EQ(cube_width({}), 310);
  EXPECT_EQ(cube_width({"--cube-round", "pow2"}), 256);
  // Bad values are usage errors naming the flag, before anything is written.
  for (const auto& [args, message] : std::vector<std::pair<std::vector<std::string>, std::string>>{
           {{"--cube-round", "odd"}, "--cube-round must be even or pow2 (got 'odd')"},
           {{"--cube", "100", "--cube-round", "pow2"},
            "--cube-round rounds the default cube face size; with --cube 100 it would be "
            "ignored"}}) {
    std::vector<std::string> run = {"unwrap", Photo(), "--calib", Truth(), "--out", tmp + "/bad"};
    run.insert(run.end(), args.begin(), args.end());
    const testing::RunResult r = RunMirrorball(run);
    EXPECT_EQ(r.exit_status, kExitUsage) << r.err;
    EXPECT_TRUE(Contains(r.err, message)) << r.err;
    EXPECT_FALSE(fs::exists(tmp + "/bad"));
  }
  // Every lat-long width the job can choose: even faces, or powers of two
  // within sqrt(2) of width / 4, inside the face limits.
  for (int w = 64; w <= 16384; w += 2) {
    const int even = unwrap_stages::DefaultCubeFaceSize(w, "even");
    const int pow2 = unwrap_stages::DefaultCubeFaceSize(w, "pow2");
    ASSERT_EQ(even % 2, 0) << w;
    ASSERT_EQ(pow2 & (pow2 - 1), 0) << w;
    ASSERT_LE(std::abs(even - w / 4.0), 1.0) << w;
    ASSERT_LE(std::abs(std::log2(pow2 / (w / 4.0))), 0.5 + 1e-12) << w;
  }
  EXPECT_EQ(unwrap_stages::DefaultCubeFaceSize(40, "even"), 16);  // the smallest default face
}

// `detect`'s --region and --min-confidence (which the no-ball message
// suggests) work for `unwrap` too; values that make no sense are usage
// errors naming the flag, before anything is written.
TEST_F(CliUnwrapTest, RegionAndMinConfidenceAreCheckedAndUsed) {
  const std::string tmp = FreshTempDir("region");
  const std::string out = tmp + "/maps";
  for (const auto& [option, value, message] :
       {std::tuple<std::string, std::string, std::string>{
            "--min-confidence", "nan", "--min-confidence: 'nan' is not a finite number"},
        {"--min-confidence", "1.5", "--min-confidence must be a number from 0 to 1 (got 1.5)"},
        {"--min-confidence", "-0.1", "--min-confidence must be a number from 0 to 1 (got -0.1)"},
        {"--region", "10,10,0,20", "--region X,Y,W,H: the width and height must be > 0 px"},
        {"--region", "10,10,20", "--region"},
        {"--region", "500,500,20,20", "region does not overlap the photo"}}) {
    const testing::RunResult r =
        RunMirrorball({"unwrap", Photo(), "--out", out, "--quiet", option, value});
    EXPECT_EQ(r.exit_status, kExitUsage) << option << " " << value << ": " << r.err;
    EXPECT_TRUE(Contains(r.err, message)) << option << " " << value << ": " << r.err;
    EXPECT_FALSE(fs::exists(out)) << option << " " << value;
  }
  // With --calib there is nothing to detect in one photo: refused, not ignored.
  testing::RunResult r = RunMirrorball(
      {"unwrap", Photo(), "--calib", Truth(), "--out", out, "--region", "0,0,80,60", "--quiet"});
  EXPECT_EQ(r.exit_status, kExitUsage) << r.err;
  EXPECT_TRUE(Contains(r.err, "--region is for finding and fitting")) << r.err;
  // Used: a region around the ball finds it, one in a corner finds nothing
  // (exit 3), and no ball reaches a confidence of 1.
  r = RunMirrorball(
      {"unwrap", Photo(), "--out", out, "--quiet", "--no-cube", "--region", "100,70,40,40"});
  EXPECT_EQ(r.exit_status, kExitOk) << r.err;
  EXPECT_TRUE(fs::exists(out + "/latlong.exr"));
  for (const std::vector<std::string>& detect :
       {std::vector<std::string>{"--region", "0,0,12,12"},
        std::vector<std::string>{"--min-confidence", "1"}}) {
    std::vector<std::string> args = {"unwrap", Photo(), "--out", tmp + "/none", "--quiet"};
    args.insert(args.end(), detect.begin(), detect.end());
    r = RunMirrorball(args);
    EXPECT_EQ(r.exit_status, kExitNoBall) << detect[0] << ": " << r.err;
    EXPECT_TRUE(Contains(r.err, "no mirror ball found")) << r.err;
    EXPECT_FALSE(fs::exists(tmp + "/none")) << detect[0];
  }
}

// EXIF focal lengths that cannot be right for the photo are said to be
// unknown, with a warning, and not used (calibrate/calibration.h
// CheckExifFocal): a camera's 65535 mm, and 33 mm-equivalent with 7 mm on a
// 240 x 180 px picture (32 um pixels: a crop or a downscaled copy).
TEST_F(CliUnwrapTest, ExifFocalLengthsThatCannotBeRightAreWarnedAboutAndNotUsed) {
  const std::string tmp = FreshTempDir("exif");
  const LoadedImage photo = ReadImage(Photo());
  struct Case {
    std::map<std::string, float> floats;
    std::map<std::string, int> ints;
    std::string warning;
  };
  const std::vector<Case> cases = {
      {{}, {{"Exif:FocalLengthIn35mmFilm", 65535}}, "FocalLengthIn35mmFilm is 65535 mm"},
      {{{"Exif:FocalLength", 7.0f}},
       {{"Exif:FocalLengthIn35mmFilm", 33}},
       "it is a crop or a downscaled copy"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    // An EXR carries the tags as attributes (as `merge` writes them), and
    // keeps the render's pixels.
    const std::string tagged = tmp + "/photo" + std::to_string(i) + ".exr";
    WriteOptions wo;
    wo.format = PixelFormat::kFloat;
    wo.float_attributes = cases[i].floats;
    wo.int_attributes = cases[i].ints;
    WriteImage(tagged, photo.image, wo);
    const std::string out = tmp + "/maps" + std::to_string(i);
    const testing::RunResult r =
        RunMirrorball({"unwrap", tagged, "--out", out, "--no-cube", "--no-preview"});
    ASSERT_EQ(r.exit_status, kExitOk) << r.err;
    EXPECT_TRUE(Contains(r.err, "warning: " + tagged + ": ")) << r.err;
    EXPECT_TRUE(Contains(r.err, cases[i].warning)) << r.err;
    const nlohmann::json report = nlohmann::json::parse(Slurp(out + "/report.json"));
    const std::string source = report["calibration"]["camera"]["source"];
    EXPECT_FALSE(Contains(source, "EXIF (")) << source;
  }
}

TEST_F(CliUnwrapTest, OutputFolderThatCannotBeMadeOrWritten) {
  const std::string tmp = FreshTempDir("unwritable");
  // A file where the folder should be.
  const std::string file = tmp + "/not_a_folder";
  std::ofstream(file) << "x";
  {
    const testing::RunResult r =
        RunMirrorball({"unwrap", Photo(), "--calib", Truth(), "--out", file, "--quiet"});
    EXPECT_EQ(r.exit_status, kExitOutputError) << r.err;
    EXPECT_TRUE(Contains(r.err, file + ": cannot create the output folder")) << r.err;
  }
  EXPECT_EQ(Slurp(file), "x");
  // An existing folder nobody can write in (even root): /proc.
  if (fs::is_directory("/proc")) {
    const testing::RunResult r =
        RunMirrorball({"unwrap", Photo(), "--calib", Truth(), "--out", "/proc", "--quiet"});
    EXPECT_EQ(r.exit_status, kExitOutputError) << r.err;
    EXPECT_TRUE(Contains(r.err, "/proc: cannot write in the output folder")) << r.err;
  }
}

TEST_F(CliUnwrapTest, AFailureAfterTheFirstMapLeavesNothingPartial) {
  // The disk fills up once the lat-long is written: it must go again, and
  // the folder keep only what was there before.
  const std::string tmp = FreshTempDir("partial");
  const std::vector<std::string> args = {"unwrap", Photo(),        "--calib",
                                         Truth(),  "--no-preview", "--out"};
  std::vector<std::string> whole = args;
  whole.push_back(tmp + "/whole");
  const testing::RunResult ok = RunMirrorball(whole);
  ASSERT_EQ(ok.exit_status, 0) << ok.err;
  const fs::path out = fs::path(tmp) / "maps";
  fs::create_directories(out);
  std::ofstream(out / "notes.txt") << "mine";
  std::vector<std::string> partial = args;
  partial.push_back(out.string());
  testing::RunOptions fills_up;
  fills_up.env = {"MB_TEST_FAIL_WRITE_AFTER_BYTES=" +
                  std::to_string(fs::file_size(tmp + "/whole/latlong.exr") + 10)};
  const testing::RunResult r = RunMirrorball(partial, fills_up);
  EXPECT_EQ(r.exit_status, kExitOutputError) << r.err;
  // The cube failed (the lat-long, written first, fitted): its temporary went too.
  EXPECT_TRUE(Contains(r.err, "cube")) << "the lat-long should have been written first: " << r.err;
  EXPECT_TRUE(Contains(r.err, "nothing was written")) << r.err;
  EXPECT_EQ(FilesIn(out), std::vector<std::string>{"notes.txt"});
  EXPECT_EQ(Slurp((out / "notes.txt").string()), "mine");
}

TEST_F(CliUnwrapTest, RadianceHdrOutputSaysWhatItLeavesOut) {
  const std::string out = FreshTempDir("hdr") + "/maps";
  const testing::RunResult r =
      RunMirrorball({"unwrap", Photo(), "--calib", Truth(), "--out", out, "--format", "hdr",
                     "--no-cube", "--no-preview", "--quiet"});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  EXPECT_TRUE(fs::is_regular_file(out + "/latlong.hdr"));
  EXPECT_TRUE(Contains(r.err, "warning: --format hdr: Radiance HDR holds RGB only")) << r.err;
}

TEST_F(CliUnwrapTest, ChannelsAreNamedAndTheRimBandRuleIsReported) {
  const std::string tmp = FreshTempDir("good");
  const std::string out = tmp + "/maps";
  const testing::RunResult r = RunMirrorball({"unwrap", Photo(), "--calib", Truth(), "--out", out,
                                              "--density", "--no-cube", "--no-preview", "--quiet"});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  EXPECT_EQ(FilesIn(out), (std::vector<std::string>{"latlong.exr", "report.json"}));
  Imf::InputFile file((out + "/latlong.exr").c_str());
  std::vector<std::string> names;
  for (auto it = file.header().channels().begin(); it != file.header().channels().end(); ++it)
    names.push_back(it.name());
  // OpenEXR lists channels alphabetically.
  EXPECT_EQ(names, (std::vector<std::string>{"A", "B", "D", "G", "R"}));

  const nlohmann::json report = nlohmann::json::parse(Slurp(out + "/report.json"));
  const nlohmann::json& rim = report["resampling"];
  // A render's truth has no uncertainty: the band is the wider of the 2 deg
  // floor and the ball's outermost pixel.
  EXPECT_EQ(rim["rim_band_rule"]["floor_deg"].get<double>(), 2.0);
  EXPECT_EQ(rim["rim_band_rule"]["uncertainty_deg"].get<double>(), 0.0);
  const double band = rim["rim_band_deg"].get<double>();
  EXPECT_EQ(band, std::max(2.0, rim["rim_band_rule"]["outermost_pixel_deg"].get<double>()));
  EXPECT_GE(rim["rim_band_px"].get<double>(), 1.0 - 1e-6);
}

}  // namespace
}  // namespace mb
