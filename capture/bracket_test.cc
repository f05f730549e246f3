#include "capture/bracket.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <functional>
#include <iostream>
#include <random>

#include <nlohmann/json.hpp>

#include <OpenImageIO/imageio.h>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/image_io.h"
#include "synth/render.h"
#include "synth/sensor.h"
#include "tests/scratch_dir.h"

namespace mb {
namespace {

namespace fs = std::filesystem;

// Float rounding of v = E t, then v / t and a weighted mean of a few frames.
constexpr double kFloatRel = 1e-6;
// Float sRGB encoding and decoding (std::pow in float) on top of that.
constexpr double kSrgbRoundTripRel = 2e-5;

std::string TestDir() { return ::mb::testing::FreshTempDir("bracket"); }

// Radiance, log-uniform in [lo, hi], independent per pixel and channel.
Image RandomRadiance(int w, int h, double lo, double hi, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(std::log(lo), std::log(hi));
  Image e(w, h, 3);
  for (float& v : e.pixels) v = static_cast<float>(std::exp(u(rng)));
  return e;
}

Image ExposeLinear(const Image& e, double t) {
  Image f = e;
  for (float& v : f.pixels) v = static_cast<float>(v * t);
  return f;
}

// What an sRGB camera stores (not quantised): encode(min(E t, 1)).
Image ExposeSrgb(const Image& e, double t) {
  Image f = e;
  f.encoding = Encoding::kSrgb;
  for (float& v : f.pixels) v = LinearToSrgb(std::min(static_cast<float>(v * t), 1.0f));
  return f;
}

double MaxRelError(const Image& a, const Image& truth) {
  double worst = 0.0;
  for (size_t i = 0; i < truth.pixels.size(); ++i) {
    const double err = std::abs(a.pixels[i] - truth.pixels[i]) / std::abs(truth.pixels[i]);
    worst = std::max(worst, err);
  }
  return worst;
}

bool AllFinite(const Image& image) {
  return std::all_of(image.pixels.begin(), image.pixels.end(),
                     [](float v) { return std::isfinite(v); });
}

BracketOptions NoAlign() {
  BracketOptions o;
  o.align = false;
  return o;
}

TEST(BracketTest, ResponseNamesRoundTrip) {
  for (ResponseMethod m : {ResponseMethod::kAuto, ResponseMethod::kLinear, ResponseMethod::kSrgb,
                           ResponseMethod::kDebevec, ResponseMethod::kRobertson}) {
    ResponseMethod back = ResponseMethod::kAuto;
    ASSERT_TRUE(ResponseMethodFromName(ResponseMethodName(m), &back));
    EXPECT_EQ(back, m);
  }
  ResponseMethod m;
  EXPECT_FALSE(ResponseMethodFromName("gamma", &m));
}

TEST(BracketTest, OptionsAreValidated) {
  EXPECT_EQ(BracketOptions().ValidationError(), "");
  BracketOptions o;
  o.exposures_s = {0.1, -1};
  EXPECT_NE(o.ValidationError().find("--exposures"), std::string::npos);
  o = BracketOptions();
  o.align_region = Eigen::Vector3d(10, 10, 0);
  EXPECT_NE(o.ValidationError(), "");
  o = BracketOptions();
  o.max_shift_px = 0;
  EXPECT_NE(o.ValidationError().find("max_shift_px"), std::string::npos);
  o = BracketOptions();
  o.clip_level = 0.3;
  EXPECT_NE(o.ValidationError().find("clip_level"), std::string::npos);
  o = BracketOptions();
  o.noise_floor = -1;
  EXPECT_NE(o.ValidationError().find("noise_floor"), std::string::npos);
}

// A noise-free linear bracket merges to the radiance itself, in any input
// order, with the middle exposure as the reference.
// Frames of two colour channels (R, G) are neither grey nor RGB: refused,
// naming the frame, as ReadPhoto refuses a photo of them.
TEST(BracketTest, TwoColourChannelFramesAreRefused) {
  const std::string dir = ::mb::testing::FreshTempDir("rg_bracket");
  std::vector<std::string> paths;
  for (int i = 0; i < 2; ++i) {
    WriteOptions o;
    o.format = PixelFormat::kFloat;
    o.channel_names = {"R", "G"};
    paths.push_back(dir + "/rg" + std::to_string(i) + ".exr");
    WriteImage(paths.back(), Image(8, 8, 2), o);
  }
  BracketOptions o = NoAlign();
  o.exposures_s = {0.01, 0.04};
  try {
    MergeBracket(paths, o);
    ADD_FAILURE() << "an R, G bracket was merged";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(paths[0] + ": has 2 colour channels (R, G)"),
              std::string::npos)
        << e.what();
  }
}

// An OpenEXR frame's pixels outside its data window (a render region) hold
// no data: they are no sample of the merge (as ReadPhoto masks them), and
// the stored ones are in the display window's coordinates.
TEST(BracketTest, PixelsOutsideAnExrDataWindowAreNoSamples) {
  const std::string dir = ::mb::testing::FreshTempDir("window_bracket");
  std::vector<std::string> paths;
  for (int i = 0; i < 2; ++i) {
    OIIO::ImageSpec spec(4, 4, 3, OIIO::TypeDesc::FLOAT);
    spec.x = spec.y = 2;
    spec.full_x = spec.full_y = 0;
    spec.full_width = spec.full_height = 8;
    const std::vector<float> pixels(4 * 4 * 3, 0.1f * (i + 1));
    paths.push_back(dir + "/region" + std::to_string(i) + ".exr");
    auto out = OIIO::ImageOutput::create(paths.back());
    ASSERT_TRUE(out && out->open(paths.back(), spec) &&
                out->write_image(OIIO::TypeDesc::FLOAT, pixels.data()) && out->close());
  }
  BracketOptions o = NoAlign();
  o.exposures_s = {0.01, 0.02};
  const MergedBracket m = MergeBracket(paths, o);
  ASSERT_EQ(m.radiance.width, 8);
  ASSERT_EQ(m.radiance.height, 8);
  for (int y = 0; y < 8; ++y) {
    for (int x = 0; x < 8; ++x) {
      const bool stored = x >= 2 && x < 6 && y >= 2 && y < 6;
      EXPECT_EQ(m.mask[y * 8 + x], stored ? kMaskOk : kMaskInvalid) << x << "," << y;
    }
  }
}

TEST(BracketTest, LinearFloatBracketMergesExactly) {
  const Image e = RandomRadiance(64, 48, 1e-3, 1e3, 1);
  const std::vector<double> t = {0.1, 0.001, 0.01};
  std::vector<Image> frames;
  for (double ti : t) frames.push_back(ExposeLinear(e, ti));
  const MergedBracket m = MergeFrames(frames, t, {"a", "b", "c"}, NoAlign());
  EXPECT_EQ(m.response_used, "linear (float input)");
  EXPECT_EQ(m.reference_index, 2);  // 0.01 s
  EXPECT_TRUE(m.response_curve.empty());
  EXPECT_LT(MaxRelError(m.radiance, e), kFloatRel);
  EXPECT_EQ(std::count(m.mask.begin(), m.mask.end(), kMaskOk), 64 * 48);
  ASSERT_EQ(m.frames.size(), 3u);
  EXPECT_EQ(m.frames[1].path, "b");
  EXPECT_EQ(m.frames[1].exposure_s, 0.001);
  EXPECT_EQ(m.frames[0].clipped_fraction, 0.0);

  // With alignment: identical content is found unmoved, and not resampled.
  const MergedBracket a = MergeFrames(frames, t, {}, BracketOptions());
  for (const BracketFrameInfo& f : a.frames) EXPECT_LT(f.shift_px.norm(), 0.01) << f.path;
  EXPECT_LT(MaxRelError(a.radiance, e), kFloatRel);
  EXPECT_TRUE(a.warnings.empty());
}

// Clipped samples and samples under the noise floor get no weight: making
// them wrong does not change the result, which is exact from the others.
TEST(BracketTest, WeightsIgnoreClippedAndNoiseFloorSamples) {
  const Image e = RandomRadiance(64, 48, 0.01, 100, 2);
  const std::vector<double> t = {0.005, 0.05, 0.5};
  BracketOptions o = NoAlign();
  o.response = ResponseMethod::kSrgb;
  std::vector<Image> frames;
  for (double ti : t) frames.push_back(ExposeSrgb(e, ti));
  // Dark samples of the shortest exposure made black, clipped ones already 1.
  int dark = 0, clipped = 0;
  for (float& x : frames[0].pixels) {
    if (SrgbToLinear(x) <= o.noise_floor) {
      x = 0.0f;
      ++dark;
    }
  }
  for (float x : frames[2].pixels) clipped += x >= o.clip_level ? 1 : 0;
  ASSERT_GT(dark, 64 * 48 * 3 / 10);  // the test needs plenty of both
  ASSERT_GT(clipped, 64 * 48 * 3 / 10);
  const MergedBracket m = MergeFrames(frames, t, {}, o);
  EXPECT_EQ(m.response_used, "srgb (requested)");
  EXPECT_LT(MaxRelError(m.radiance, e), kSrgbRoundTripRel);
  EXPECT_NEAR(m.frames[2].clipped_fraction, clipped / (64.0 * 48 * 3), 1e-12);
  EXPECT_NEAR(m.frames[0].dark_fraction, dark / (64.0 * 48 * 3), 1e-12);
  EXPECT_EQ(m.clipped_fraction, 0.0);
  ASSERT_EQ(m.response_curve.size(), 256u);
  EXPECT_NEAR(m.response_curve[128][1], SrgbToLinear(128 / 255.0f), 1e-6);
}

TEST(BracketTest, NonFiniteAndNegativeSamplesAreMaskedNotPropagated) {
  const int w = 40, h = 30;
  const Image e = RandomRadiance(w, h, 0.1, 10, 3);
  const std::vector<double> t = {0.01, 0.1, 1.0};
  std::vector<Image> frames;
  for (double ti : t) frames.push_back(ExposeLinear(e, ti));
  frames[1].at(3, 4, 0) = frames[1].at(3, 4, 1) = frames[1].at(3, 4, 2) = NAN;
  frames[1].at(5, 6, 1) = INFINITY;
  frames[2].at(7, 8, 2) = -0.5f;
  for (Image& f : frames) f.at(10, 10, 0) = NAN;  // no usable sample at all
  const MergedBracket m = MergeFrames(frames, t, {}, NoAlign());
  EXPECT_TRUE(AllFinite(m.radiance));
  EXPECT_EQ(m.mask[10 * w + 10], kMaskInvalid);
  EXPECT_EQ(m.radiance.at(10, 10, 0), 0.0f);
  EXPECT_EQ(std::count(m.mask.begin(), m.mask.end(), kMaskInvalid), 1);
  EXPECT_NEAR(m.invalid_fraction, 1.0 / (w * h), 1e-12);
  Image expected = e;
  expected.at(10, 10, 0) = expected.at(10, 10, 1) = expected.at(10, 10, 2) = 0.0f;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      for (int c = 0; c < 3; ++c) {
        if (x == 10 && y == 10) continue;
        EXPECT_NEAR(m.radiance.at(x, y, c), e.at(x, y, c), kFloatRel * e.at(x, y, c))
            << x << "," << y << "," << c;
      }
    }
  }
  EXPECT_NEAR(m.frames[1].invalid_fraction, 4.0 / (w * h * 3) + 1.0 / (w * h * 3), 1e-12);
}

// Files with alpha: a transparent pixel (alpha 0) holds no data, as
// ReadPhoto masks it in a single photo. Its colour gets no weight (two
// brackets that differ only there merge to the same bits), and a pixel
// transparent in every frame has no usable sample. Also a merge whose sums
// overflow float gives no infinity.
TEST(BracketTest, TransparentPixelsHoldNoDataAndNothingIsInfinite) {
  const std::string dir = TestDir();
  const int w = 40, h = 30;
  const Image e = RandomRadiance(w, h, 0.1, 10, 6);
  const std::vector<double> t = {0.01, 0.1, 1.0};
  // RGBA frames; `garbage` is the colour of the pixel transparent in frame 1.
  auto write = [&](const std::string& stem, const std::string& ext, PixelFormat format,
                   float garbage) {
    std::vector<std::string> paths;
    for (size_t i = 0; i < t.size(); ++i) {
      Image f(w, h, 4);
      for (int y = 0; y < h; ++y) {
        for (int x = 0; x < w; ++x) {
          for (int c = 0; c < 3; ++c) {
            f.at(x, y, c) = static_cast<float>(e.at(x, y, c) * t[i]);  // PNG: clipped at 1
          }
          f.at(x, y, 3) = 1.0f;
        }
      }
      if (i == 1) {
        for (int c = 0; c < 3; ++c) f.at(3, 4, c) = garbage;
        f.at(3, 4, 3) = 0.0f;
      }
      for (int c = 0; c < 4; ++c) f.at(10, 10, c) = c == 3 ? 0.0f : garbage;
      WriteOptions o;
      o.format = format;
      o.channel_names = {"R", "G", "B", "A"};
      paths.push_back(dir + "/" + stem + std::to_string(i) + ext);
      WriteImage(paths.back(), f, o);
    }
    return paths;
  };
  BracketOptions o = NoAlign();
  o.exposures_s = t;
  // Float linear frames keep the colour of a transparent pixel as written.
  const MergedBracket white = MergeBracket(write("white", ".exr", PixelFormat::kFloat, 1.0f), o);
  const MergedBracket black = MergeBracket(write("black", ".exr", PixelFormat::kFloat, 0.0f), o);
  ASSERT_EQ(white.radiance.pixels.size(), black.radiance.pixels.size());
  EXPECT_TRUE(white.radiance.pixels == black.radiance.pixels);
  for (int c = 0; c < 3; ++c) {
    // From frames 0 and 2 only: sum(v) / sum(t) = E.
    EXPECT_NEAR(white.radiance.at(3, 4, c), e.at(3, 4, c), kFloatRel * e.at(3, 4, c)) << c;
  }
  EXPECT_EQ(white.mask[4 * w + 3], kMaskOk);
  EXPECT_EQ(white.mask[10 * w + 10], kMaskInvalid);
  EXPECT_EQ(std::count(white.mask.begin(), white.mask.end(), kMaskInvalid), 1);
  // 8-bit frames: the same (their transparent pixels are not dark samples).
  const MergedBracket png = MergeBracket(write("png", ".png", PixelFormat::kUint8, 1.0f), o);
  EXPECT_EQ(png.mask[10 * w + 10], kMaskInvalid);
  EXPECT_EQ(std::count(png.mask.begin(), png.mask.end(), kMaskInvalid), 1);
  EXPECT_NEAR(png.frames[1].invalid_fraction, 2.0 / (w * h), 1e-12);
  EXPECT_NEAR(png.frames[0].invalid_fraction, 1.0 / (w * h), 1e-12);
  EXPECT_TRUE(AllFinite(png.radiance));

  // Finite float values whose merge overflows (3e38 / 0.01 s): no usable
  // value rather than infinity.
  std::vector<Image> frames;
  for (double ti : {0.01, 0.1}) frames.push_back(ExposeLinear(e, ti));
  for (Image& f : frames) f.at(5, 5, 0) = 3e38f;
  const MergedBracket huge = MergeFrames(frames, {0.01, 0.1}, {}, NoAlign());
  EXPECT_TRUE(AllFinite(huge.radiance));
  EXPECT_EQ(huge.mask[5 * w + 5], kMaskInvalid);
}

// A sun clipped in every exposure: flagged, with the darkest frame's value
// (a lower bound); its neighbours, whose samples near it are not trusted,
// still get their own unclipped value.
TEST(BracketTest, PixelsClippedInEveryFrameAreFlaggedWithALowerBound) {
  const int w = 48, h = 32;
  Image e(w, h, 3);
  for (float& v : e.pixels) v = 0.5f;
  for (int y = 10; y < 15; ++y) {
    for (int x = 20; x < 25; ++x) {
      for (int c = 0; c < 3; ++c) e.at(x, y, c) = 1e4f;
    }
  }
  const std::vector<double> t = {0.01, 0.1, 1.0};
  std::vector<Image> frames;
  for (double ti : t) frames.push_back(ExposeSrgb(e, ti));
  BracketOptions o = NoAlign();
  o.response = ResponseMethod::kSrgb;
  const MergedBracket m = MergeFrames(frames, t, {}, o);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const bool sun = x >= 20 && x < 25 && y >= 10 && y < 15;
      EXPECT_EQ(m.mask[y * w + x], sun ? kMaskClipped : kMaskOk) << x << "," << y;
      const double expected = sun ? 1.0 / t[0] : 0.5;
      EXPECT_NEAR(m.radiance.at(x, y, 1), expected, kSrgbRoundTripRel * expected) << x << "," << y;
    }
  }
  EXPECT_NEAR(m.clipped_fraction, 25.0 / (w * h), 1e-12);
}

// A smooth, textured radiance pattern sampled exactly at shifted positions:
// the alignment finds the sub-pixel shifts, and the merge of the resampled
// frames matches the reference frame.
TEST(BracketTest, AlignmentFindsSubPixelShifts) {
  constexpr double kShiftTolerancePx = 0.05;
  // Bilinear resampling of a pattern with features a few pixels wide.
  constexpr double kResampledMedianRel = 0.01;
  const int w = 160, h = 120;
  auto radiance = [](double x, double y) {
    return std::exp(1.5 * std::sin(0.21 * x + 0.4) * std::cos(0.17 * y) +
                    0.8 * std::sin(0.07 * (x + 2 * y)) + 0.4 * std::cos(0.5 * x - 0.3 * y));
  };
  const std::vector<double> t = {0.02, 0.1, 0.5};
  const std::vector<Eigen::Vector2d> shift = {{1.35, -0.8}, {0, 0}, {-2.6, 1.15}};
  std::vector<Image> frames;
  for (size_t i = 0; i < t.size(); ++i) {
    Image f(w, h, 3);
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        // The content at x in the reference is at x + shift here.
        const double v = radiance(x - shift[i].x(), y - shift[i].y()) * t[i];
        for (int c = 0; c < 3; ++c) f.at(x, y, c) = static_cast<float>(v * (0.8 + 0.2 * c));
      }
    }
    frames.push_back(f);
  }
  const MergedBracket m = MergeFrames(frames, t, {}, BracketOptions());
  EXPECT_EQ(m.reference_index, 1);
  for (size_t i = 0; i < t.size(); ++i) {
    EXPECT_NEAR(m.frames[i].shift_px.x(), shift[i].x(), kShiftTolerancePx) << i;
    EXPECT_NEAR(m.frames[i].shift_px.y(), shift[i].y(), kShiftTolerancePx) << i;
    EXPECT_EQ(m.frames[i].aligned, i != 1);
  }
  std::vector<double> rel;
  for (int y = 4; y < h - 4; ++y) {
    for (int x = 4; x < w - 4; ++x) {
      const double truth = radiance(x, y) * 0.8;
      rel.push_back(std::abs(m.radiance.at(x, y, 0) - truth) / truth);
    }
  }
  std::nth_element(rel.begin(), rel.begin() + rel.size() / 2, rel.end());
  EXPECT_LT(rel[rel.size() / 2], kResampledMedianRel);
  // Pixels that some frame does not cover are still merged from the others.
  EXPECT_EQ(std::count(m.mask.begin(), m.mask.end(), kMaskInvalid), 0);
}

// Frames cut by hand to slightly different sizes (as course material ships
// brackets: 382 x 381, 380 x 377, ...), each from its own place: they are
// placed centred on the reference frame's grid and the alignment finds the
// rest of each offset; the merge matches the reference.
TEST(BracketTest, FramesCroppedToDifferentSizesAreAligned) {
  constexpr double kShiftTolerancePx = 0.05;
  constexpr double kResampledMedianRel = 0.01;
  auto radiance = [](double x, double y) {
    return std::exp(1.5 * std::sin(0.21 * x + 0.4) * std::cos(0.17 * y) +
                    0.8 * std::sin(0.07 * (x + 2 * y)) + 0.4 * std::cos(0.5 * x - 0.3 * y));
  };
  const std::vector<double> t = {0.02, 0.1, 0.5};
  // Size and where the crop starts in the scene (the reference at 0, 0).
  const std::vector<std::pair<int, int>> size = {{157, 118}, {160, 120}, {163, 121}};
  // Chosen so that the shifts left after centring are those of
  // AlignmentFindsSubPixelShifts (the same pattern shifted by (-2, 3) px
  // without any crop aligns to 0.076 px: that is the alignment's, not the
  // crop's).
  const std::vector<Eigen::Vector2d> origin = {{-0.35, 1.8}, {0, 0}, {1.6, -1.15}};
  std::vector<Image> frames;
  std::vector<Eigen::Vector2d> expected;
  for (size_t i = 0; i < t.size(); ++i) {
    Image f(size[i].first, size[i].second, 3);
    for (int y = 0; y < f.height; ++y) {
      for (int x = 0; x < f.width; ++x) {
        const double v = radiance(x + origin[i].x(), y + origin[i].y()) * t[i];
        for (int c = 0; c < 3; ++c) f.at(x, y, c) = static_cast<float>(v * (0.8 + 0.2 * c));
      }
    }
    frames.push_back(f);
    // Placed with its first pixel at ((160 - w) / 2, (120 - h) / 2), rounded
    // towards 0: the scene point at x of the reference is then at
    // x + that - origin.
    const Eigen::Vector2d placed((160 - f.width) / 2, (120 - f.height) / 2);
    expected.push_back(placed - origin[i]);
  }
  const MergedBracket m = MergeFrames(frames, t, {"a", "b", "c"}, BracketOptions());
  EXPECT_EQ(m.reference_index, 1);
  EXPECT_EQ(m.radiance.width, 160);
  EXPECT_EQ(m.radiance.height, 120);
  for (size_t i = 0; i < t.size(); ++i) {
    EXPECT_TRUE(m.frames[i].aligned || i == 1) << i;
    EXPECT_NEAR(m.frames[i].shift_px.x(), expected[i].x(), kShiftTolerancePx) << i;
    EXPECT_NEAR(m.frames[i].shift_px.y(), expected[i].y(), kShiftTolerancePx) << i;
  }
  // Said, naming the frames and the sizes.
  int size_notes = 0;
  for (const std::string& w : m.warnings) {
    size_notes += w.find("placed centred on the reference") != std::string::npos;
  }
  EXPECT_EQ(size_notes, 2);
  std::vector<double> rel;
  for (int y = 4; y < 116; ++y) {
    for (int x = 4; x < 156; ++x) {
      const double truth = radiance(x, y) * 0.8;
      rel.push_back(std::abs(m.radiance.at(x, y, 0) - truth) / truth);
    }
  }
  std::nth_element(rel.begin(), rel.begin() + rel.size() / 2, rel.end());
  EXPECT_LT(rel[rel.size() / 2], kResampledMedianRel);
  EXPECT_EQ(std::count(m.mask.begin(), m.mask.end(), kMaskInvalid), 0);
}

TEST(BracketTest, BadBracketsAreRefusedNamingTheFrame) {
  const Image e = RandomRadiance(16, 12, 0.1, 10, 4);
  const std::vector<double> t = {0.01, 0.1};
  auto expect_error = [](const std::function<void()>& f, const std::string& needle) {
    try {
      f();
      ADD_FAILURE() << "no error; expected one containing '" << needle << "'";
    } catch (const InputError& err) {
      EXPECT_NE(std::string(err.what()).find(needle), std::string::npos) << err.what();
    }
  };
  const std::vector<Image> good = {ExposeLinear(e, t[0]), ExposeLinear(e, t[1])};
  expect_error(
      [&] {
        MergeFrames({good[0], RandomRadiance(16, 16, 0.1, 10, 5)}, t, {"a.exr", "b.exr"}, {});
      },
      "b.exr: is 16 x 16 but a.exr is 16 x 12 (the frames of a bracket must have the same size");
  expect_error(
      [&] {
        MergeFrames({good[0], ExposeSrgb(e, 0.1)}, t, {"a", "b"}, {});
      },
      "b: is 32-bit display-encoded but a is 32-bit linear");
  expect_error(
      [&] {
        MergeFrames(good, {0.1, 0.1}, {"a", "b"}, {});
      },
      "b: has the same exposure time");
  expect_error([&] { MergeFrames(good, {0.1}, {}, {}); }, "1 exposure times for 2 frames");
  BracketOptions debevec;
  debevec.response = ResponseMethod::kDebevec;
  expect_error([&] { MergeFrames(good, t, {"a", "b"}, debevec); }, "a: is float linear data");
  expect_error([&] { MergeFrames({ExposeSrgb(e, 0.1)}, {0.1}, {"a"}, debevec); },
               "at least 2 exposures");
  // Every frame clipped (all codes 1) or black.
  Image white = ExposeSrgb(e, 100.0), black = ExposeSrgb(e, 1e-6);
  expect_error(
      [&] {
        MergeFrames({white, black}, {100.0, 1e-6}, {"w", "k"}, {});
      },
      "no frame of the bracket has usable pixels");
}

// The merge of a rendered sky bracket whose sun is clipped in every frame:
// exactly the pixels clipped in the darkest frame are flagged, with a lower
// bound; the rest is right.
TEST(BracketTest, RenderedSunClippedEverywhereIsFlagged) {
  synth::Scene s;
  s.image = {160, 160};
  s.camera.fx_px = s.camera.fy_px = 560;
  s.camera.cx_px = s.camera.cy_px = 79.5;
  s.env.source = synth::EnvSource::kSky;
  s.env.sky.sun_diameter_deg = 5.0;  // a few pixels on the ball
  s.render.supersample = 2;
  s.sensor.exposure_times_s = {1.0 / 64, 1.0 / 16, 1.0 / 4};
  const synth::RenderResult r = synth::Render(s);
  std::vector<Image> frames;
  for (const Image& f : r.linear_frames) {
    frames.push_back(synth::EncodeFrame(f, s.sensor.response, 8));
  }
  BracketOptions o = NoAlign();
  o.response = ResponseMethod::kSrgb;
  const MergedBracket m = MergeFrames(frames, s.sensor.exposure_times_s, {}, o);
  const double t0 = s.sensor.exposure_times_s[0];
  // 8-bit clipping starts at code 250 (o.clip_level), linear 0.955.
  const double clip_linear = SrgbToLinear(static_cast<float>(o.clip_level - 0.5 / 255));
  int flagged = 0;
  for (int y = 0; y < 160; ++y) {
    for (int x = 0; x < 160; ++x) {
      const double truth_g = r.radiance.at(x, y, 1);
      const bool flag = m.mask[y * 160 + x] == kMaskClipped;
      if (truth_g * t0 >= 1.0) {
        EXPECT_TRUE(flag) << x << "," << y;
      }
      if (flag) {
        ++flagged;
        EXPECT_GE(truth_g * t0, clip_linear * 0.99) << x << "," << y;
        EXPECT_LE(m.radiance.at(x, y, 1), truth_g * 1.01) << "a lower bound";
        EXPECT_NEAR(m.radiance.at(x, y, 1), 1.0 / t0, 0.01 / t0);
      }
    }
  }
  EXPECT_GT(flagged, 4);
  EXPECT_NEAR(m.clipped_fraction, flagged / (160.0 * 160.0), 1e-12);

  // The same frames with the response recovered from them (2 EV steps, no
  // noise): close to the sRGB curve it was made with, over the codes the
  // merge weights most. The scene has almost no pixels of codes 160 to 240
  // (the samples stop near 150): there the curve is the sRGB shape continued
  // from the last code seen (FinishCurve), not Debevec's log-linear
  // extension (which read code 224 as 1.49 times its value here).
  constexpr double kRecoveredCurveRel = 0.05;
  // (auto takes the exact sRGB decoding here: it fits as well.)
  BracketOptions recover = NoAlign();
  recover.response = ResponseMethod::kDebevec;
  const MergedBracket d = MergeFrames(frames, s.sensor.exposure_times_s, {}, recover);
  ASSERT_EQ(d.response_used, "debevec (recovered, shaped like srgb)");
  double worst = 0.0;
  for (int z = 32; z <= 224; ++z) {
    const double srgb = SrgbToLinear(z / 255.0f);
    for (int c = 0; c < 3; ++c) {
      worst = std::max(worst, std::abs(d.response_curve[z][c] / srgb - 1.0));
    }
  }
  std::cout << "recovered response (sky, 2 EV): worst relative error over codes 32..224 " << worst
            << "\n";
  EXPECT_LT(worst, kRecoveredCurveRel);
}

// ---------------------------------------------------------------------------
// The target of issue 7: a rendered 5-exposure, 8-bit JPEG bracket of a real
// HDR environment with a sun, sRGB response, noise, and a camera that moves
// by up to 3 px between frames, merged with the recovered response.

// Median over unclipped pixels and channels (issue 7: 3 %).
constexpr double kMedianRelTarget = 0.03;
// Energy of the sun, unclipped in the darkest frame only (issue 7: 10 %).
constexpr double kSunEnergyRelTarget = 0.10;
constexpr double kShiftTargetPx = 0.1;
// A frame that shows only a two-pixel sun: its position is all there is to
// align it by (measured 0.22 px).
constexpr double kSunOnlyShiftTolerancePx = 0.3;

TEST(BracketTest, RenderedJpegBracketMergesToTheTruth) {
  const std::string dir = TestDir();
  synth::Scene s;
  s.image = {320, 320};
  s.camera.fx_px = s.camera.fy_px = 1100;
  s.camera.cx_px = s.camera.cy_px = 159.5;
  s.ball.center_in_cam = Eigen::Vector3d(0.0, 0.0, 10.0);  // about 110 px in radius
  s.env.source = synth::EnvSource::kFile;
  s.env.file = std::string(MB_TEST_DATA_DIR) + "/hdri/sunrise.exr";
  s.sensor.exposure_times_s = {1.0 / 16384, 1.0 / 2048, 1.0 / 256, 1.0 / 32, 1.0 / 4};  // 3 EV
  s.sensor.frame_offsets_px = {{-1.4, 0.8}, {0.9, -1.1}, {0, 0}, {2.2, 1.3}, {0.6, -1.2}};
  s.sensor.noise.photons_at_full_scale = 20000;
  s.sensor.noise.read_sigma = 0.0005;
  s.sensor.seed = 7;
  s.sensor.jpeg_quality = 95;
  s.render.supersample = 2;
  const synth::RenderResult r = synth::Render(s);
  const synth::WrittenRender written = synth::WriteRender(s, r, dir + "/bracket.jpg");
  const Image& truth = r.radiance;  // frame 2, the reference, has no offset

  // The sun: unclipped in the darkest frame only.
  double peak = 0.0;
  for (float v : truth.pixels) peak = std::max(peak, static_cast<double>(v));
  const std::vector<double>& t = s.sensor.exposure_times_s;
  ASSERT_LT(peak * t[0], 0.9);
  ASSERT_GT(peak * t[1], 2.0);

  const synth::BallTruth ball = synth::ComputeBallTruth(s, 0);
  BracketOptions o;
  o.align_region =
      Eigen::Vector3d(ball.outline_ellipse->center_px.x(), ball.outline_ellipse->center_px.y(),
                      ball.outline_ellipse->semi_major_px);
  const MergedBracket m = MergeBracket(written.image_paths, o);
  EXPECT_EQ(m.response_used, "debevec (recovered, shaped like srgb)");
  EXPECT_EQ(m.reference_index, 2);
  ASSERT_EQ(m.frames.size(), 5u);
  double worst_shift = 0.0, sun_frame_shift = 0.0;
  for (int i = 0; i < 5; ++i) {
    EXPECT_EQ(m.frames[i].exposure_source, "exif");
    EXPECT_NEAR(m.frames[i].exposure_s, t[i], 1e-6 * t[i]);
    EXPECT_EQ(m.frames[i].aligned, i != 2);
    const Eigen::Vector2d err = m.frames[i].shift_px - s.sensor.frame_offsets_px[i];
    // The darkest frame shows nothing but the sun, two pixels: its shift
    // rests on them alone (and is flagged as weak).
    if (i == 2) continue;  // the reference
    if (i == 0) {
      EXPECT_LT(m.frames[i].align_pixels, 50);
      sun_frame_shift = err.cwiseAbs().maxCoeff();
    } else {
      EXPECT_GE(m.frames[i].align_pixels, 50) << i;
      worst_shift = std::max(worst_shift, err.cwiseAbs().maxCoeff());
    }
  }
  EXPECT_LT(worst_shift, kShiftTargetPx);
  EXPECT_LT(sun_frame_shift, kSunOnlyShiftTolerancePx);
  EXPECT_EQ(m.warnings.size(), 1u);  // the weak alignment of the sun-only frame

  std::vector<double> rel;
  // The sun: what the darkest frame shows, and 2 px around it (resampling
  // spreads a two-pixel sun; the energy is what must be kept).
  const double sun_threshold = 0.02 / t[0];
  cv::Mat sun = cv::Mat::zeros(320, 320, CV_8U);
  for (int y = 0; y < 320; ++y) {
    for (int x = 0; x < 320; ++x) {
      for (int c = 0; c < 3; ++c) {
        if (truth.at(x, y, c) > sun_threshold) sun.at<std::uint8_t>(y, x) = 255;
      }
    }
  }
  ASSERT_GT(cv::countNonZero(sun), 0);
  cv::dilate(sun, sun, cv::getStructuringElement(cv::MORPH_RECT, {5, 5}));
  // Energy as luminance (Rec. 709 weights): JPEG keeps luma at full
  // resolution but shares chroma between 2 x 2 pixels, so the colour of a
  // two-pixel sun is not recoverable from a JPEG (its blue comes out ~+25 %);
  // per channel it is printed below.
  const double kLuma[3] = {0.2126, 0.7152, 0.0722};
  double sun_truth = 0.0, sun_merged = 0.0;
  Eigen::Vector3d sun_truth_rgb = Eigen::Vector3d::Zero(), sun_merged_rgb = Eigen::Vector3d::Zero();
  for (int y = 0; y < 320; ++y) {
    for (int x = 0; x < 320; ++x) {
      if (m.mask[y * 320 + x] != kMaskOk) continue;
      for (int c = 0; c < 3; ++c) {
        const double tv = truth.at(x, y, c), mv = m.radiance.at(x, y, c);
        if (tv > 1e-3) rel.push_back(std::abs(mv - tv) / tv);
        if (sun.at<std::uint8_t>(y, x)) {
          sun_truth += kLuma[c] * tv;
          sun_merged += kLuma[c] * mv;
          sun_truth_rgb[c] += tv;
          sun_merged_rgb[c] += mv;
        }
      }
    }
  }
  ASSERT_GT(rel.size(), 320u * 320u * 2);
  std::sort(rel.begin(), rel.end());
  const double median = rel[rel.size() / 2], p90 = rel[rel.size() * 9 / 10];
  const double sun_rel = std::abs(sun_merged - sun_truth) / sun_truth;
  std::cout << "rendered JPEG bracket: median relative error " << median << ", p90 " << p90
            << ", sun energy error " << sun_rel << ", worst shift error " << worst_shift
            << " px (sun-only frame " << sun_frame_shift << " px), merge " << m.seconds
            << " s; sun energy per channel (merged / truth - 1): "
            << (sun_merged_rgb.cwiseQuotient(sun_truth_rgb).array() - 1).transpose() << "\n";
  EXPECT_LT(median, kMedianRelTarget);
  EXPECT_LT(sun_rel, kSunEnergyRelTarget);
  EXPECT_GT(sun_truth, 0.0);
  EXPECT_EQ(m.clipped_fraction, 0.0);  // nothing is clipped in every frame
  // The report has everything but the pixels.
  const nlohmann::json j = m.ToJson();
  EXPECT_EQ(j["frames"].size(), 5u);
  EXPECT_EQ(j["response_curve"].size(), 256u);
  EXPECT_EQ(j["response_used"], m.response_used);
  EXPECT_EQ(j["response_check"]["looks_like"], "srgb");
}

// ---------------------------------------------------------------------------
// The response under `auto` (and what the bracket says about its exposure
// times), on rendered brackets of a ball reflecting the courtyard HDRI with
// a sun clipped in every frame: the review's 640 x 480 repro, at half size.

synth::Scene CourtyardBracket(synth::ResponseKind response) {
  synth::Scene s;
  s.image = {320, 240};
  s.camera.fx_px = s.camera.fy_px = 450;
  s.camera.cx_px = 159.5;
  s.camera.cy_px = 119.5;
  s.ball.center_in_cam = Eigen::Vector3d(0.0, 0.0, 8.0);  // about 56 px in radius
  s.env.source = synth::EnvSource::kFile;
  s.env.file = std::string(MB_TEST_DATA_DIR) + "/hdri/courtyard.exr";
  s.background.kind = synth::BackgroundKind::kConstant;
  s.background.rgb = Eigen::Vector3d::Constant(0.25);
  s.sensor.exposure_times_s = {1.0 / 16, 1.0 / 4, 1.0, 4.0, 16.0};
  s.sensor.response.kind = response;
  s.sensor.noise.photons_at_full_scale = 20000;
  s.sensor.noise.read_sigma = 0.002;
  s.sensor.seed = 3;
  s.render.supersample = 2;
  return s;
}

struct BallEnergy {
  Eigen::Vector3d ratio = Eigen::Vector3d::Zero();  // merged / truth per channel, over the ball
  double median_rel = 0.0;  // over unclipped ball pixels and channels with truth > 0.02
};

BallEnergy CompareOnBall(const synth::Scene& s, const Image& truth, const MergedBracket& m) {
  const synth::BallTruth ball = synth::ComputeBallTruth(s, 0);
  const Ellipse& e = *ball.outline_ellipse;
  Eigen::Vector3d sum_m = Eigen::Vector3d::Zero(), sum_t = Eigen::Vector3d::Zero();
  std::vector<double> rel;
  for (int y = 0; y < truth.height; ++y) {
    for (int x = 0; x < truth.width; ++x) {
      const Eigen::Vector2d d = Eigen::Vector2d(x, y) - e.center_px;
      if (d.norm() > e.semi_minor_px - 2) continue;
      for (int c = 0; c < 3; ++c) {
        const double tv = truth.at(x, y, c), mv = m.radiance.at(x, y, c);
        sum_m[c] += mv;
        sum_t[c] += tv;
        if (m.mask[y * truth.width + x] == kMaskOk && tv > 0.02) {
          rel.push_back(std::abs(mv - tv) / tv);
        }
      }
    }
  }
  BallEnergy out;
  out.ratio = sum_m.cwiseQuotient(sum_t);
  std::sort(rel.begin(), rel.end());
  out.median_rel = rel.empty() ? 1.0 : rel[rel.size() / 2];
  return out;
}

bool HasWarning(const MergedBracket& m, const std::string& text) {
  return std::any_of(m.warnings.begin(), m.warnings.end(),
                     [&](const std::string& w) { return w.find(text) != std::string::npos; });
}

// Energy on the ball with the sRGB decoding (the bracket's own): the sun is
// clipped in every frame (its light is lost), so red is below 1. Measured:
// 0.94, 1.00, 1.00; the old recovered curve under auto read 1.14, 1.13,
// 1.39, its clipped pixels up to 4.6 times the bound.
constexpr double kSrgbEnergyLo = 0.85, kSrgbEnergyHi = 1.02;
// Median relative error over unclipped ball pixels: 1.4 % (sRGB decoding).
constexpr double kSrgbMedianRel = 0.03;
// A value clipped in every frame is a lower bound: at most the top code's
// value (1, full scale) over the shortest exposure (float rounding).
constexpr double kClippedBoundRel = 1e-5;
// Under auto the recovered curve is used: OpenCV's Debevec solve weighs
// clipped samples, which pulls the codes below the clip level up, so its
// clipped pixels still exceed the bound (measured 1.83 times; 4.6 before the
// curve's top was bounded) and blue gains energy (1.05, 1.28 in G, B;
// before: 1.13, 1.39). Left open: it needs a solve that gives clipped
// samples no weight.
constexpr double kAutoClippedOverBoundMax = 2.0;

TEST(BracketTest, ClippedPixelsStayAtTheirBound) {
  const std::string dir = TestDir();
  const synth::Scene s = CourtyardBracket(synth::ResponseKind::kSrgb);
  const synth::RenderResult r = synth::Render(s);
  const synth::WrittenRender written = synth::WriteRender(s, r, dir + "/b.png");
  const double t0 = s.sensor.exposure_times_s[0];
  for (const ResponseMethod method : {ResponseMethod::kSrgb, ResponseMethod::kAuto}) {
    BracketOptions o = NoAlign();
    o.response = method;
    const MergedBracket m = MergeBracket(written.image_paths, o);
    int clipped = 0;
    double worst = 0.0;
    for (int y = 0; y < m.radiance.height; ++y) {
      for (int x = 0; x < m.radiance.width; ++x) {
        if (m.mask[y * m.radiance.width + x] != kMaskClipped) continue;
        ++clipped;
        for (int c = 0; c < 3; ++c) worst = std::max(worst, m.radiance.at(x, y, c) * t0);
      }
    }
    const BallEnergy energy = CompareOnBall(s, r.radiance, m);
    std::cout << "courtyard 8-bit sRGB bracket: " << m.response_used << "; " << clipped
              << " pixels clipped in every frame, their largest value " << worst
              << " x 1/t0; energy on the ball " << energy.ratio.transpose() << ", median error "
              << energy.median_rel << "\n";
    ASSERT_GT(clipped, 0);
    // The sun clipped in every frame is said, and the times (right) are not.
    EXPECT_TRUE(HasWarning(m, "clipped in every frame")) << ::testing::PrintToString(m.warnings);
    EXPECT_FALSE(HasWarning(m, "exposure time")) << ::testing::PrintToString(m.warnings);
    for (double stops : m.exposure_disagreement_stops) {
      if (std::isfinite(stops)) {  // NaN: too few pixels in common
        EXPECT_LT(std::abs(stops), 0.1);
      }
    }
    if (method == ResponseMethod::kAuto) {
      EXPECT_LE(worst, kAutoClippedOverBoundMax);
      continue;
    }
    EXPECT_LE(worst, 1.0 + kClippedBoundRel);
    for (int c = 0; c < 3; ++c) {
      EXPECT_GT(energy.ratio[c], kSrgbEnergyLo) << c;
      EXPECT_LT(energy.ratio[c], kSrgbEnergyHi) << c;
    }
    EXPECT_LT(energy.median_rel, kSrgbMedianRel);
  }
}

// A 16-bit linear bracket whose files say sRGB (as a raw converter's TIFF
// without a colour-space tag is read): the old auto read it 2.3 times too
// dark (0.44). Measured with the fix: 0.95, 1.01, 1.02 (red loses the
// clipped sun, as under --response linear).
constexpr double kLinearEnergyLo = 0.90, kLinearEnergyHi = 1.04;

TEST(BracketTest, AutoResponseReadsAnUntaggedLinearBracketAsLinear) {
  const std::string dir = TestDir();
  synth::Scene s = CourtyardBracket(synth::ResponseKind::kLinear);
  const synth::RenderResult r = synth::Render(s);
  std::vector<std::string> paths;
  for (size_t i = 0; i < r.linear_frames.size(); ++i) {
    WriteOptions wo;
    wo.format = PixelFormat::kUint16;
    wo.exposure_time_s = s.sensor.exposure_times_s[i];  // tagged sRGB, as WriteImage does
    paths.push_back(dir + "/lin_" + std::to_string(i) + ".tif");
    WriteImage(paths.back(), synth::EncodeFrame(r.linear_frames[i], s.sensor.response, 16), wo);
  }
  const MergedBracket m = MergeBracket(paths, NoAlign());
  const BallEnergy energy = CompareOnBall(s, r.radiance, m);
  std::cout << "courtyard 16-bit linear bracket tagged sRGB, auto: " << m.response_used
            << "; energy on the ball " << energy.ratio.transpose() << ", median error "
            << energy.median_rel << "\n";
  for (int c = 0; c < 3; ++c) {
    EXPECT_GT(energy.ratio[c], kLinearEnergyLo) << c;
    EXPECT_LT(energy.ratio[c], kLinearEnergyHi) << c;
  }
  EXPECT_TRUE(HasWarning(m, "own response is linear")) << ::testing::PrintToString(m.warnings);
}

// Exposure times that contradict the pixels: swapped (the longest stated
// time on the darkest photo) is refused naming the photos; one frame a stop
// off is warned about (a quarter stop is the tolerance; bracket.cc).
TEST(BracketTest, ExposureTimesThatContradictThePixelsAreCaught) {
  const std::string dir = TestDir();
  const synth::Scene s = CourtyardBracket(synth::ResponseKind::kSrgb);
  const synth::RenderResult r = synth::Render(s);
  const synth::WrittenRender written = synth::WriteRender(s, r, dir + "/b.png");
  BracketOptions swapped = NoAlign();
  swapped.exposures_s = {16, 0.25, 1, 4, 0.0625};
  try {
    MergeBracket(written.image_paths, swapped);
    ADD_FAILURE() << "swapped exposure times were accepted";
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("contradict"), std::string::npos) << what;
    EXPECT_NE(what.find("b_1.png"), std::string::npos) << what;  // darker than b_4.png
  }
  BracketOptions stop_off = NoAlign();
  stop_off.exposures_s = {0.0625, 0.25, 2, 4, 16};  // the middle frame was 1 s
  const MergedBracket m = MergeBracket(written.image_paths, stop_off);
  std::cout << "one frame a stop off: disagreement (stops)";
  for (double v : m.exposure_disagreement_stops) std::cout << " " << v;
  std::cout << "\n";
  EXPECT_TRUE(HasWarning(m, "check the exposure times")) << ::testing::PrintToString(m.warnings);
}

}  // namespace
}  // namespace mb
