// `mirrorball merge` as a user runs it: a bracket merged to an HDR image with
// its mask and report, and bad brackets refused with a message naming the
// file, a non-zero status and no output.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "core/error.h"
#include "core/image_io.h"
#include "tests/cli_runner.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using ::mb::testing::FreshTempDir;
using ::mb::testing::RunMirrorball;

bool Contains(const std::string& haystack, const std::string& needle) {
  return haystack.find(needle) != std::string::npos;
}

// A smooth radiance pattern from 0.05 to 20 (RGB slightly different).
double Radiance(int x, int y, int c) {
  return std::exp(-3.0 + 6.0 * x / 63.0) * (0.8 + 0.1 * c) * (1.0 + 0.3 * std::sin(0.2 * y));
}

// The photo an sRGB camera takes of it at exposure t (8-bit, clipped), with
// the time in the EXIF block when `exif`.
void WritePhoto(const std::string& path, double t, bool exif, int width = 64, int height = 48) {
  Image img(width, height, 3, Encoding::kSrgb);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      for (int c = 0; c < 3; ++c) {
        const float v = static_cast<float>(std::min(1.0, Radiance(x, y, c) * t));
        img.at(x, y, c) = std::round(LinearToSrgb(v) * 255.0f) / 255.0f;
      }
    }
  }
  WriteOptions o;
  o.format = PixelFormat::kUint8;
  if (exif) {
    o.exposure_time_s = t;
    o.float_attributes["Exif:FocalLength"] = 6.8f;
    o.int_attributes["Exif:FocalLengthIn35mmFilm"] = 24;
    o.attributes["Make"] = "TestCam";
  }
  WriteImage(path, img, o);
}

std::vector<std::string> Bracket(const std::string& dir, bool exif) {
  std::vector<std::string> paths;
  const double times[3] = {1.0 / 64, 1.0 / 8, 1.0};
  for (int i = 0; i < 3; ++i) {
    // TIFF keeps the EXIF exposure time and is lossless.
    paths.push_back(dir + "/photo_" + std::to_string(i) + ".tif");
    WritePhoto(paths.back(), times[i], exif);
  }
  return paths;
}

std::vector<std::string> Args(std::vector<std::string> photos,
                              const std::vector<std::string>& rest) {
  std::vector<std::string> args = {"merge"};
  args.insert(args.end(), photos.begin(), photos.end());
  args.insert(args.end(), rest.begin(), rest.end());
  return args;
}

ReadOptions Raw() {
  ReadOptions o;
  o.to_linear = false;
  return o;
}

size_t FileCount(const std::string& dir) {
  return static_cast<size_t>(std::distance(fs::directory_iterator(dir), {}));
}

TEST(CliMergeTest, MergesABracketAndWritesTheHdrMaskAndReport) {
  // 8-bit quantisation of the darkest usable codes, after the weighted mean.
  constexpr double kMaxRel = 0.03;
  const std::string dir = FreshTempDir("merge_ok");
  const std::vector<std::string> photos = Bracket(dir, true);
  const auto r =
      RunMirrorball(Args(photos, {"--out", dir + "/hdr.exr", "--response", "srgb", "--mask",
                                  dir + "/mask.png", "--json", dir + "/merge.json"}));
  ASSERT_EQ(r.exit_status, 0) << r.err;
  EXPECT_TRUE(Contains(r.out, "wrote " + dir + "/hdr.exr")) << r.out;
  const LoadedImage hdr = ReadImage(dir + "/hdr.exr");
  ASSERT_EQ(hdr.image.width, 64);
  double worst = 0.0;
  for (int y = 0; y < 48; ++y) {
    for (int x = 0; x < 64; ++x) {
      for (int c = 0; c < 3; ++c) {
        const double truth = Radiance(x, y, c);
        worst = std::max(worst, std::abs(hdr.image.at(x, y, c) - truth) / truth);
      }
    }
  }
  EXPECT_LT(worst, kMaxRel);
  const LoadedImage mask = ReadImage(dir + "/mask.png", Raw());
  EXPECT_EQ(mask.image.channels, 1);
  EXPECT_TRUE(std::all_of(mask.image.pixels.begin(), mask.image.pixels.end(),
                          [](float v) { return v == 0.0f; }));
  std::ifstream json(dir + "/merge.json");
  std::stringstream text;
  text << json.rdbuf();
  EXPECT_TRUE(Contains(text.str(), "\"response_used\": \"srgb (requested)\"")) << text.str();
  EXPECT_TRUE(Contains(text.str(), "\"exposure_source\": \"exif\""));
  // The camera's EXIF goes on to the HDR file, for unwrap's focal length.
  ASSERT_TRUE(hdr.metadata.focal_length_mm && hdr.metadata.focal_length_35mm);
  EXPECT_FLOAT_EQ(*hdr.metadata.focal_length_mm, 6.8f);
  EXPECT_FLOAT_EQ(*hdr.metadata.focal_length_35mm, 24.0f);
  EXPECT_EQ(hdr.metadata.camera_make, "TestCam");
}

TEST(CliMergeTest, ASunClippedInEveryFrameIsInTheMask) {
  const std::string dir = FreshTempDir("merge_sun");
  std::vector<std::string> photos = Bracket(dir, true);
  // Every photo saturates at the right edge: the brightest pixels (20) reach
  // 1 at 1/20 s, so make all frames long enough.
  for (int i = 0; i < 3; ++i) WritePhoto(photos[i], 0.1 * (i + 1), true);
  const auto r = RunMirrorball(Args(photos, {"--out", dir + "/hdr.exr", "--response", "srgb",
                                             "--mask", dir + "/mask.png", "--no-align"}));
  ASSERT_EQ(r.exit_status, 0) << r.err;
  const LoadedImage mask = ReadImage(dir + "/mask.png", Raw());
  const LoadedImage hdr = ReadImage(dir + "/hdr.exr");
  int clipped = 0;
  for (int y = 0; y < 48; ++y) {
    for (int x = 0; x < 64; ++x) {
      const bool saturated_everywhere = Radiance(x, y, 0) * 0.1 >= 0.955;
      const float m = mask.image.at(x, y) * 255.0f;
      if (saturated_everywhere) {
        EXPECT_EQ(m, 255.0f) << x << "," << y;
        // A lower bound: the darkest frame's clipped value.
        // (1 % for 8-bit quantisation near the clipping level.)
        EXPECT_LE(hdr.image.at(x, y, 0), Radiance(x, y, 0) * 1.01);
        ++clipped;
      }
    }
  }
  EXPECT_GT(clipped, 0);
  // Said, as a single photo's clipped pixels are.
  EXPECT_NE(r.err.find("clipped in every frame"), std::string::npos) << r.err;
}

TEST(CliMergeTest, MixedSizesAreRefusedNamingTheFile) {
  const std::string dir = FreshTempDir("merge_sizes");
  WritePhoto(dir + "/a.jpg", 0.01, true);
  WritePhoto(dir + "/b.jpg", 0.1, true, 64, 40);
  const auto r = RunMirrorball({"merge", dir + "/a.jpg", dir + "/b.jpg", "--out", dir + "/o.exr"});
  EXPECT_EQ(r.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(r.err, dir + "/b.jpg: is 64 x 40")) << r.err;
  EXPECT_TRUE(Contains(r.err, "same size")) << r.err;
  EXPECT_FALSE(fs::exists(dir + "/o.exr"));
  EXPECT_EQ(FileCount(dir), 2u);  // no temporary left either
}

// An exposure time that is there but no time (OIIO 2.4 itself writes
// 1/16384 s as the rational 1/0 into a JPEG's EXIF) is said to be invalid,
// not missing.
TEST(CliMergeTest, AnInvalidExposureTimeIsNamedAsSuch) {
  const std::string dir = FreshTempDir("merge_badexif");
  std::vector<std::string> photos = Bracket(dir, true);
  for (const float bad : {std::numeric_limits<float>::infinity(), 0.0f}) {
    const LoadedImage frame = ReadImage(photos[1], Raw());
    WriteOptions o;
    o.format = PixelFormat::kUint8;
    o.float_attributes["ExposureTime"] = bad;
    WriteImage(photos[1], frame.image, o);
    const auto r = RunMirrorball(Args(photos, {"--out", dir + "/o.exr"}));
    EXPECT_EQ(r.exit_status, kExitUsage);
    EXPECT_TRUE(Contains(r.err, photos[1] + ": its exposure time in the metadata")) << r.err;
    // (TIFF stores a rational: infinity comes back as 0 s.)
    EXPECT_TRUE(Contains(r.err, "not a positive number of seconds")) << r.err;
    EXPECT_TRUE(Contains(r.err, "--exposures")) << r.err;
    EXPECT_FALSE(fs::exists(dir + "/o.exr"));
  }
}

TEST(CliMergeTest, MissingExposureTimesNeedExposures) {
  const std::string dir = FreshTempDir("merge_noexif");
  const std::vector<std::string> photos = Bracket(dir, false);
  const auto r = RunMirrorball(Args(photos, {"--out", dir + "/o.exr"}));
  EXPECT_EQ(r.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(r.err, photos[0] + ": has no exposure time")) << r.err;
  EXPECT_TRUE(Contains(r.err, "--exposures")) << r.err;
  EXPECT_FALSE(fs::exists(dir + "/o.exr"));
  // The wrong number of times, then the right ones (as fractions too).
  const auto few = RunMirrorball(Args(photos, {"--out", dir + "/o.exr", "--exposures", "1/64"}));
  EXPECT_EQ(few.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(few.err, "1 exposure times for 3 photos")) << few.err;
  const auto ok = RunMirrorball(
      Args(photos, {"--out", dir + "/o.exr", "--exposures", "1/64,0.125,1", "--response", "srgb"}));
  EXPECT_EQ(ok.exit_status, 0) << ok.err;
  EXPECT_TRUE(fs::exists(dir + "/o.exr"));
}

TEST(CliMergeTest, RefusesToOverwriteAnInput) {
  const std::string dir = FreshTempDir("merge_overwrite");
  std::vector<std::string> photos;
  for (int i = 0; i < 2; ++i) {
    photos.push_back(dir + "/f" + std::to_string(i) + ".exr");
    Image img(8, 8, 3);
    for (float& v : img.pixels) v = 0.5f * (i + 1);
    WriteOptions o;
    o.exposure_time_s = 0.1 * (i + 1);
    WriteImage(photos.back(), img, o);
  }
  // Status 4 (an output that would overwrite an input), as for every command
  // (docs/commands/README.md, exit statuses).
  const auto before = fs::last_write_time(photos[1]);
  const auto r = RunMirrorball(Args(photos, {"--out", photos[1]}));
  EXPECT_EQ(r.exit_status, kExitOutputError);
  EXPECT_TRUE(Contains(r.err, photos[1] + ": refusing to overwrite an input")) << r.err;
  EXPECT_EQ(fs::last_write_time(photos[1]), before);
  const auto json = RunMirrorball(Args(photos, {"--out", dir + "/o.exr", "--json", photos[0]}));
  EXPECT_EQ(json.exit_status, kExitOutputError);
  EXPECT_TRUE(Contains(json.err, photos[0] + ": refusing to overwrite an input")) << json.err;
  EXPECT_FALSE(fs::exists(dir + "/o.exr"));
  // Through a symbolic link too.
  fs::create_symlink(photos[0], dir + "/link.exr");
  const auto link = RunMirrorball(Args(photos, {"--out", dir + "/link.exr"}));
  EXPECT_EQ(link.exit_status, kExitOutputError) << link.err;
  EXPECT_TRUE(fs::is_symlink(dir + "/link.exr"));
  EXPECT_EQ(FileCount(dir), 3u);  // the photos and the link: no output, no temporary
}

TEST(CliMergeTest, AMissingOrBrokenFileIsNamed) {
  const std::string dir = FreshTempDir("merge_missing");
  WritePhoto(dir + "/a.jpg", 0.01, true);
  const auto r =
      RunMirrorball({"merge", dir + "/a.jpg", dir + "/nothing.jpg", "--out", dir + "/o.exr"});
  EXPECT_EQ(r.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(r.err, dir + "/nothing.jpg: no such file")) << r.err;
  EXPECT_FALSE(fs::exists(dir + "/o.exr"));
  {
    std::ofstream broken(dir + "/broken.jpg", std::ios::binary);
    broken << "\xFF\xD8 not really a JPEG";
  }
  const auto b =
      RunMirrorball({"merge", dir + "/a.jpg", dir + "/broken.jpg", "--out", dir + "/o.exr"});
  EXPECT_EQ(b.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(b.err, dir + "/broken.jpg")) << b.err;
  EXPECT_FALSE(fs::exists(dir + "/o.exr"));
}

TEST(CliMergeTest, BadOptionsAndOutputs) {
  const std::string dir = FreshTempDir("merge_options");
  const std::vector<std::string> photos = Bracket(dir, true);
  const auto response = RunMirrorball(Args(photos, {"--out", dir + "/o.exr", "--response", "log"}));
  EXPECT_EQ(response.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(response.err, "--response")) << response.err;
  const auto png = RunMirrorball(Args(photos, {"--out", dir + "/o.png"}));
  EXPECT_EQ(png.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(png.err, ".exr or .hdr")) << png.err;
  const auto folder = RunMirrorball(Args(photos, {"--out", dir + "/no/such/o.exr"}));
  EXPECT_EQ(folder.exit_status, kExitOutputError);
  EXPECT_TRUE(Contains(folder.err, "does not exist")) << folder.err;
  EXPECT_EQ(FileCount(dir), 3u);
}

}  // namespace
}  // namespace mb
