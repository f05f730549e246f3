// Cross-check with an independent tool: OpenEXR's own `exrenvmap` (Debian
// package openexr) turns a lat-long into a cube map; ours must match it.

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iostream>

#include <gtest/gtest.h>

#include "core/image_io.h"
#include "pipeline/convert_job.h"
#include "tests/cli_runner.h"

namespace mb {
namespace {

// The target for the cube made here against exrenvmap's.
constexpr double kMinPsnrDb = 40.0;

TEST(ExrEnvmapTest, OurCubeMatchesOpenExrsConversion) {
  if (std::system("command -v exrenvmap > /dev/null 2>&1") != 0) {
    GTEST_SKIP() << "exrenvmap (Debian package openexr) is not installed";
  }
  const std::string dir = testing::FreshTempDir("exrenvmap");
  const std::string env = std::string(MB_TEST_DATA_DIR) + "/hdri/studio.exr";
  const std::string theirs = dir + "/theirs.exr";
  const std::string cmd = "exrenvmap -c -w 64 '" + env + "' '" + theirs + "' > /dev/null 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;

  ConvertOptions opt;
  opt.input_path = env;
  opt.out_dir = dir;
  opt.cube_size = 64;
  opt.format = MapFileFormat::kExrFloat;
  RunConvert(opt);
  const Image ours = ReadImage(dir + "/cube.exr").image;
  const Image ref = ReadImage(theirs).image;
  ASSERT_EQ(ours.width, ref.width);
  ASSERT_EQ(ours.height, ref.height);

  // PSNR against the reference's 99.9th-percentile luminance as the peak
  // (an HDR map's maximum is a lamp; clamped at the peak on both sides).
  std::vector<float> lum;
  for (int y = 0; y < ref.height; ++y)
    for (int x = 0; x < ref.width; ++x) lum.push_back(ref.at(x, y, 1));
  std::sort(lum.begin(), lum.end());
  const double peak = lum[static_cast<size_t>(0.999 * (lum.size() - 1))];
  double sum_sq = 0.0;
  int n = 0;
  for (int y = 0; y < ref.height; ++y)
    for (int x = 0; x < ref.width; ++x)
      for (int c = 0; c < 3; ++c) {
        const double a = std::min<double>(ours.at(x, y, c), peak);
        const double b = std::min<double>(ref.at(x, y, c), peak);
        sum_sq += (a - b) * (a - b);
        ++n;
      }
  const double psnr = 10.0 * std::log10(peak * peak / (sum_sq / n));
  std::cout << "cube vs exrenvmap: PSNR " << psnr << " dB (peak " << peak << ")\n";
  EXPECT_GE(psnr, kMinPsnrDb);
}

}  // namespace
}  // namespace mb
