#include "capture/image_io.h"

#include <filesystem>
#include <fstream>

#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfInputFile.h>
#include <OpenEXR/ImfStandardAttributes.h>
#include <gtest/gtest.h>

#include "core/error.h"

namespace mb {
namespace {

namespace fs = std::filesystem;

// Half floats carry 11 significant bits: relative error up to 2^-11.
constexpr double kHalfRelTol = 1.0 / 2048;
// 8-bit sRGB quantisation: half a code value at the steepest point of the
// curve is below 1/255 in linear units.
constexpr double kByteLinearTol = 1.0 / 255;

class ImageIoTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) /
           ("mb_image_io_" +
            std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string Path(const std::string& name) const { return (dir_ / name).string(); }
  size_t FileCount() const {
    return static_cast<size_t>(std::distance(fs::directory_iterator(dir_), {}));
  }
  fs::path dir_;
};

Image Gradient(int w, int h, int c) {
  Image img(w, h, c);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int k = 0; k < c; ++k) img.at(x, y, k) = 0.01f * (x + 3 * y + 7 * k) + 0.001f;
  return img;
}

TEST_F(ImageIoTest, FloatExrRoundTripIsExact) {
  const Image img = Gradient(17, 9, 3);
  WriteOptions opt;
  opt.format = PixelFormat::kFloat;
  WriteImage(Path("a.exr"), img, opt);
  const LoadedImage back = ReadImage(Path("a.exr"));
  ASSERT_EQ(back.image.width, 17);
  ASSERT_EQ(back.image.channels, 3);
  EXPECT_EQ(back.image.encoding, Encoding::kLinear);
  EXPECT_EQ(back.image.pixels, img.pixels);
}

TEST_F(ImageIoTest, HalfExrKeepsElevenBits) {
  const Image img = Gradient(8, 8, 3);
  WriteImage(Path("h.exr"), img);
  const LoadedImage back = ReadImage(Path("h.exr"));
  for (size_t i = 0; i < img.pixels.size(); ++i) {
    EXPECT_NEAR(back.image.pixels[i], img.pixels[i], img.pixels[i] * kHalfRelTol);
  }
}

TEST_F(ImageIoTest, EnvmapAttributeIsTheRealOpenExrAttribute) {
  WriteOptions opt;
  opt.envmap = EnvmapKind::kLatLong;
  opt.attributes["mirrorball:note"] = "test";
  WriteImage(Path("ll.exr"), Gradient(16, 8, 3), opt);
  Imf::InputFile ll(Path("ll.exr").c_str());
  ASSERT_TRUE(Imf::hasEnvmap(ll.header()));
  EXPECT_EQ(Imf::envmap(ll.header()), Imf::ENVMAP_LATLONG);

  opt.envmap = EnvmapKind::kCube;
  WriteImage(Path("cube.exr"), Gradient(4, 24, 3), opt);
  Imf::InputFile cube(Path("cube.exr").c_str());
  ASSERT_TRUE(Imf::hasEnvmap(cube.header()));
  EXPECT_EQ(Imf::envmap(cube.header()), Imf::ENVMAP_CUBE);
}

TEST_F(ImageIoTest, PngPreviewIsSrgbAndDecodesBack) {
  Image img(4, 1, 3);
  const float values[4] = {0.0f, 0.05f, 0.2f, 0.8f};
  for (int x = 0; x < 4; ++x)
    for (int c = 0; c < 3; ++c) img.at(x, 0, c) = values[x];
  WriteOptions opt;
  opt.format = PixelFormat::kUint8;
  WriteImage(Path("p.png"), img, opt);
  const LoadedImage back = ReadImage(Path("p.png"));
  EXPECT_EQ(back.metadata.bits_per_sample, 8);
  for (int x = 0; x < 4; ++x) EXPECT_NEAR(back.image.at(x, 0, 1), values[x], kByteLinearTol);
  ReadOptions raw;
  raw.to_linear = false;
  const LoadedImage encoded = ReadImage(Path("p.png"), raw);
  EXPECT_EQ(encoded.image.encoding, Encoding::kSrgb);
  EXPECT_NEAR(encoded.image.at(3, 0, 0), LinearToSrgb(0.8f), 1.0 / 255);
}

TEST_F(ImageIoTest, MissingEmptyAndTruncatedFilesNameTheFile) {
  auto expect_error = [](const std::string& path, const std::string& what) {
    try {
      ReadImage(path);
      ADD_FAILURE() << "no error for " << path;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
      EXPECT_EQ(e.exit_status(), kExitUsage);
    }
  };
  expect_error(Path("missing.exr"), "no such file");
  std::ofstream(Path("empty.png")).close();
  expect_error(Path("empty.png"), "empty");
  std::ofstream(Path("text.jpg")) << "this is not a picture\n";
  expect_error(Path("text.jpg"), "cannot read");
  // A truncated EXR: the first half of a valid file.
  WriteImage(Path("whole.exr"), Gradient(64, 64, 3));
  std::ifstream whole(Path("whole.exr"), std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(whole)), {});
  std::ofstream(Path("cut.exr"), std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  try {
    ReadImage(Path("cut.exr"));
    ADD_FAILURE() << "no error for a truncated file";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("cut.exr"), std::string::npos);
  }
}

TEST_F(ImageIoTest, PixelLimitIsEnforcedBeforeReading) {
  WriteImage(Path("big.exr"), Gradient(200, 100, 3));
  ReadOptions opt;
  opt.max_megapixels = 0.01;
  EXPECT_THROW(ReadImage(Path("big.exr"), opt), InputError);
}

TEST_F(ImageIoTest, FailedWriteLeavesNothingBehind) {
  EXPECT_THROW(WriteImage(Path("no/such/folder/x.exr"), Gradient(4, 4, 3)), InputError);
  EXPECT_THROW(WriteImage(Path("x.unknownext"), Gradient(4, 4, 3)), InputError);
  EXPECT_EQ(FileCount(), 0u);
  WriteImage(Path("ok.exr"), Gradient(4, 4, 3));
  EXPECT_EQ(FileCount(), 1u);  // no temporary left next to it
}

TEST_F(ImageIoTest, ExposureTimeRoundTrips) {
  WriteOptions opt;
  opt.exposure_time_s = 1.0 / 125;
  WriteImage(Path("e.exr"), Gradient(4, 4, 3), opt);
  const LoadedImage back = ReadImage(Path("e.exr"));
  ASSERT_TRUE(back.metadata.exposure_time_s.has_value());
  EXPECT_NEAR(*back.metadata.exposure_time_s, 1.0 / 125, 1e-7);
}

// JPEG EXIF stores a rational: short brackets (1 / 2^k s, which OIIO 2.4
// alone writes as 1/0) and times that are not 1 / n come back to float
// precision.
TEST_F(ImageIoTest, JpegExposureTimeRoundTripsAsAnExactRational) {
  for (const double t : {1.0 / 16384, 1.0 / 8000, 1e-4, 0.3, 1.0 / 3, 2.5, 30.0}) {
    WriteOptions opt;
    opt.format = PixelFormat::kUint8;
    opt.exposure_time_s = t;
    WriteImage(Path("e.jpg"), Gradient(8, 8, 3), opt);
    const LoadedImage back = ReadImage(Path("e.jpg"));
    ASSERT_TRUE(back.metadata.exposure_time_s.has_value()) << t;
    EXPECT_NEAR(*back.metadata.exposure_time_s, t, 1e-6 * t);
  }
}

}  // namespace
}  // namespace mb
