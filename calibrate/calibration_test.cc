#include "calibrate/calibration.h"

#include <filesystem>
#include <fstream>
#include <random>
#include <tuple>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "core/error.h"
#include "tests/scratch_dir.h"

namespace mb {
namespace {

constexpr double kJsonRoundTripTol = 1e-12;  // nlohmann prints 17 digits

Calibration Sample() {
  Calibration c;
  c.camera = Camera(1920, 1080, 1500, 1500, 960, 540, {-0.1, 0.01, 0, 0, 0});
  c.intrinsics_source = "command line";
  c.model_chosen = "known intrinsics";
  c.model_reason = "given";
  BallCalibration b;
  b.axis_in_cam = Eigen::Vector3d(0.1, -0.05, 1.0).normalized();
  b.eps = 0.05;
  b.radius_mm = 25.0;
  b.rms_px = 0.31;
  b.num_edge_points = 812;
  b.num_inliers = 790;
  b.axis_sigma_deg = 0.012;
  b.eps_sigma_rel = 0.0021;
  b.predicted_direction_error_deg = 0.8;
  b.off_axis_deg = 6.5;
  c.balls.push_back(b);
  c.kept_intrinsics_direction_error_median_deg = 0.4;
  c.kept_intrinsics_direction_error_deg = 1.7;
  return c;
}

TEST(CalibrationTest, JsonRoundTrip) {
  const Calibration c = Sample();
  const Calibration back = CalibrationFromJson(CalibrationToJson(c), "test");
  EXPECT_NEAR(back.camera.fx(), 1500, kJsonRoundTripTol);
  EXPECT_NEAR(back.camera.distortion()[0], -0.1, kJsonRoundTripTol);
  ASSERT_EQ(back.balls.size(), 1u);
  EXPECT_NEAR((back.balls[0].axis_in_cam - c.balls[0].axis_in_cam).norm(), 0, kJsonRoundTripTol);
  EXPECT_NEAR(back.balls[0].eps, 0.05, kJsonRoundTripTol);
  EXPECT_EQ(back.model_chosen, "known intrinsics");
  // The fit's quality and uncertainty (unwrap --calib widens its rim band
  // with them).
  const BallCalibration& b = back.balls[0];
  EXPECT_NEAR(b.rms_px, 0.31, kJsonRoundTripTol);
  EXPECT_EQ(b.num_edge_points, 812);
  EXPECT_EQ(b.num_inliers, 790);
  EXPECT_NEAR(b.axis_sigma_deg, 0.012, kJsonRoundTripTol);
  EXPECT_NEAR(b.eps_sigma_rel, 0.0021, kJsonRoundTripTol);
  EXPECT_NEAR(b.predicted_direction_error_deg, 0.8, kJsonRoundTripTol);
  EXPECT_NEAR(b.off_axis_deg, 6.5, kJsonRoundTripTol);
  EXPECT_NEAR(back.kept_intrinsics_direction_error_median_deg, 0.4, kJsonRoundTripTol);
  EXPECT_NEAR(back.kept_intrinsics_direction_error_deg, 1.7, kJsonRoundTripTol);
}

// A written calibration reads back as itself, to the bit: normalising an
// axis that is already a unit vector changes its last bits for about a
// quarter of all axes (found by fuzz/fuzz_targets.cc).
TEST(CalibrationTest, WrittenCalibrationReadsBackAsItself) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < 200; ++i) {
    Calibration c = Sample();
    Eigen::Vector3d axis(u(rng), u(rng), 1.0 + u(rng));
    axis *= (1.0 + 1e-8 * u(rng)) / axis.norm();  // as a hand-edited file might hold
    c.balls[0].axis_in_cam = axis;
    const std::string written = CalibrationToJson(CalibrationFromJson(CalibrationToJson(c), "a"));
    ASSERT_EQ(CalibrationToJson(CalibrationFromJson(written, "b")), written) << i;
  }
}

TEST(CalibrationTest, AcceptsARenderTruthFile) {
  const std::string truth = R"({"image": {"width": 640, "height": 480},
    "camera": {"fx": 500, "fy": 500, "cx": 319.5, "cy": 239.5, "distortion": [0,0,0,0,0]},
    "ball": {"center_in_cam": [0, 0, 10], "radius": 1}})";
  const Calibration c = CalibrationFromJson(truth, "truth.json");
  ASSERT_EQ(c.balls.size(), 1u);
  EXPECT_NEAR(c.balls[0].eps, 0.1, 1e-15);
}

TEST(CalibrationTest, MalformedOrAbsurdValuesNameTheProblem) {
  auto message = [](const std::string& text) {
    try {
      CalibrationFromJson(text, "calib.json");
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message("{not json").find("not valid JSON"), std::string::npos);
  EXPECT_NE(message(R"({"image": {"width": 1e999}})").find("not valid JSON"), std::string::npos);
  EXPECT_NE(message("{}").find("needs 'image'"), std::string::npos);
  const std::string head =
      R"({"image": {"width": 640, "height": 480}, "camera": {"fx": FX, "fy": 500, "cx": 320,
          "cy": 240}, "balls": [{"axis_in_cam": [0, 0, 1], "eps": EPS}]})";
  auto with = [&](const std::string& fx, const std::string& eps) {
    std::string s = head;
    s.replace(s.find("FX"), 2, fx);
    s.replace(s.find("EPS"), 3, eps);
    return s;
  };
  EXPECT_NE(message(with("-5", "0.1")).find("focal"), std::string::npos);
  EXPECT_NE(message(with("500", "1.5")).find("eps"), std::string::npos);
  EXPECT_NE(message(with("\"abc\"", "0.1")).find("'fx' must be a number"), std::string::npos);
  EXPECT_EQ(message(with("500", "0.1")), "no error");
}

TEST(CalibrationTest, IntrinsicsPreferenceOrder) {
  IntrinsicsOptions opt;
  ExifFocal exif;
  exif.focal_35mm = 28.0;
  // EXIF 35 mm-equivalent: f = 28 / 43.27 * diagonal.
  ResolvedIntrinsics r = ResolveIntrinsics(opt, 4000, 3000, exif);
  EXPECT_TRUE(r.focal_known);
  EXPECT_NEAR(r.camera.fx(), 28.0 / 43.2666 * 5000.0, 1e-6);
  // The command line wins.
  opt.focal_px = 1234.0;
  r = ResolveIntrinsics(opt, 4000, 3000, exif);
  EXPECT_NEAR(r.camera.fx(), 1234.0, 1e-12);
  // Nothing known: assumed, and said so.
  r = ResolveIntrinsics(IntrinsicsOptions{}, 4000, 3000, ExifFocal{});
  EXPECT_FALSE(r.focal_known);
  EXPECT_NE(r.source.find("assumed"), std::string::npos);
  // Bad values.
  IntrinsicsOptions bad;
  bad.focal_mm = 50.0;  // no sensor size
  EXPECT_THROW(ResolveIntrinsics(bad, 100, 100, {}), InputError);
  bad = IntrinsicsOptions{};
  bad.principal_px = Eigen::Vector2d(1e6, 0);
  EXPECT_THROW(ResolveIntrinsics(bad, 100, 100, {}), InputError);
}

// A crop (as Lightroom records it) of a 4000 x 3000 frame: the left half
// and the bottom two thirds. The lens belongs to the frame: the focal length
// in pixels is the frame's, and the principal point is the frame's centre,
// (1999.5, 1499.5) in frame pixels, i.e. (1999.5, 499.5) in the crop's.
TEST(CalibrationTest, ACroppedPhotoHasTheIntrinsicsOfItsFrame) {
  constexpr double kTolPx = 1e-9;
  ExifFocal exif;
  exif.focal_35mm = 28.0;
  const ResolvedIntrinsics frame = ResolveIntrinsics({}, 4000, 3000, exif);
  exif.crop = FrameCrop{0.0, 1.0 / 3.0, 0.5, 1.0, 0.0};
  const ResolvedIntrinsics crop = ResolveIntrinsics({}, 2000, 2000, exif);
  EXPECT_NEAR(crop.camera.fx(), frame.camera.fx(), kTolPx);
  EXPECT_NEAR(crop.camera.cx(), 1999.5, kTolPx);
  EXPECT_NEAR(crop.camera.cy(), 1499.5 - 1000.0, kTolPx);
  EXPECT_TRUE(crop.principal_at_frame_centre);
  EXPECT_NE(crop.source.find("crop"), std::string::npos) << crop.source;
  // The same for the assumed focal length and for --focal-mm with --sensor-mm
  // (the sensor's width is the frame's).
  IntrinsicsOptions mm;
  mm.focal_mm = 35.0;
  mm.sensor_width_mm = 36.0;
  EXPECT_NEAR(ResolveIntrinsics(mm, 2000, 2000, exif).camera.fx(),
              ResolveIntrinsics(mm, 4000, 3000, {}).camera.fx(), kTolPx);
  ExifFocal assumed;
  assumed.crop = exif.crop;
  EXPECT_NEAR(ResolveIntrinsics({}, 2000, 2000, assumed).camera.fx(),
              ResolveIntrinsics({}, 4000, 3000, {}).camera.fx(), kTolPx);
  // A given principal point wins.
  IntrinsicsOptions given;
  given.principal_px = Eigen::Vector2d(900.0, 1100.0);
  const ResolvedIntrinsics g = ResolveIntrinsics(given, 2000, 2000, exif);
  EXPECT_EQ(g.camera.cx(), 900.0);
  EXPECT_FALSE(g.principal_at_frame_centre);
  // A rotated crop is taken as it is, and said to be approximate.
  exif.crop->angle_deg = 2.0;
  const ResolvedIntrinsics rotated = ResolveIntrinsics({}, 2000, 2000, exif);
  EXPECT_NEAR(rotated.camera.cx(), 999.5, kTolPx);
  EXPECT_NE(rotated.source.find("approximate"), std::string::npos) << rotated.source;
}

bool HasWarning(const ResolvedIntrinsics& r, const std::string& part) {
  for (const std::string& w : r.warnings) {
    if (w.find(part) != std::string::npos) return true;
  }
  return false;
}

// A Canon G11 (no FocalLengthIn35mmFilm): FocalLength 6.1 mm and
// FocalPlaneXResolution 3648 px / 0.2929 inch (7.44 mm): f = 6.1 * 490.3 px.
constexpr double kG11PxPerMm = 3648.0 / 7.44;
constexpr double kG11FocalMm = 6.1;

TEST(CalibrationTest, FocalPlaneResolutionGivesTheFocalLengthOfACanonCompact) {
  ExifFocal exif;
  exif.focal_mm = kG11FocalMm;
  exif.focal_plane_px_per_mm = kG11PxPerMm;
  exif.recorded_width = 3648;
  exif.recorded_height = 2736;
  ResolvedIntrinsics r = ResolveIntrinsics({}, 3648, 2736, exif);
  EXPECT_TRUE(r.focal_known);
  EXPECT_EQ(r.focal_source, FocalSource::kExif);
  EXPECT_NEAR(r.camera.fx(), kG11FocalMm * kG11PxPerMm, 1e-9);
  EXPECT_NE(r.source.find("focal plane resolution"), std::string::npos) << r.source;
  EXPECT_TRUE(r.warnings.empty());
  // Resized to half: the density is halved with it.
  r = ResolveIntrinsics({}, 1824, 1368, exif);
  EXPECT_NEAR(r.camera.fx(), 0.5 * kG11FocalMm * kG11PxPerMm, 1e-9);
  // Cropped by hand to the ball: the pixels are the sensor's, f is unchanged.
  r = ResolveIntrinsics({}, 382, 381, exif);
  EXPECT_NEAR(r.camera.fx(), kG11FocalMm * kG11PxPerMm, 1e-9);
}

// A crop of 1e-7 of the frame's width (CropLeft 0.5, CropRight 0.5000001)
// would make an 860 px photo an 8.6e9 px frame and fx 2.9e10 px: not a
// real crop, ignored with a warning that says so, the photo taken as the
// whole frame (as without a crop), with or without a focal length given.
TEST(CalibrationTest, ADegenerateXmpCropIsIgnoredWithAWarning) {
  ExifFocal exif;
  exif.focal_35mm = 28.0;
  const ResolvedIntrinsics whole = ResolveIntrinsics({}, 860, 640, exif);
  exif.crop = FrameCrop{0.5, 0.0, 0.5000001, 1.0, 0.0};
  const ResolvedIntrinsics r = ResolveIntrinsics({}, 860, 640, exif);
  EXPECT_EQ(r.camera.fx(), whole.camera.fx());
  EXPECT_EQ(r.camera.cx(), whole.camera.cx());
  EXPECT_EQ(r.camera.cy(), whole.camera.cy());
  EXPECT_FALSE(r.principal_at_frame_centre);
  EXPECT_TRUE(HasWarning(r, "not a real crop (under 1 % of the frame's width or height), ignored"))
      << r.source;
  EXPECT_TRUE(HasWarning(r, "CropLeft 0.5, CropRight 0.5000001")) << r.source;
  EXPECT_TRUE(HasWarning(r, "8.6e+09 x 640 px")) << r.source;
  IntrinsicsOptions given;
  given.focal_px = 1000.0;
  const ResolvedIntrinsics focal = ResolveIntrinsics(given, 860, 640, exif);
  EXPECT_EQ(focal.camera.cx(), whole.camera.cx());
  EXPECT_TRUE(HasWarning(focal, "not a real crop")) << focal.source;
  // A small crop that is one (2 % of the width) is used.
  exif.crop = FrameCrop{0.5, 0.0, 0.52, 1.0, 0.0};
  EXPECT_TRUE(ResolveIntrinsics({}, 860, 640, exif).principal_at_frame_centre);
}

// The issue's case: a 35 mm-equivalent of 33 mm on a 380 px crop gives
// fx = 33 / 43.27 * 538 = 410 px, where the camera's is about 3000.
TEST(CalibrationTest, A35mmEquivalentOnACropWithoutXmpIsNotUsed) {
  ExifFocal exif;
  exif.focal_35mm = 33.0;
  exif.focal_mm = 7.0;
  // The recorded picture size says it is a crop (not a resize: the aspect
  // differs): unknown, with a warning.
  exif.recorded_width = 4000;
  exif.recorded_height = 3000;
  ResolvedIntrinsics r = ResolveIntrinsics({}, 380, 381, exif);
  EXPECT_FALSE(r.focal_known);
  EXPECT_TRUE(HasWarning(r, "a crop without XMP crop tags")) << r.source;
  // A uniform resize keeps it (the 35 mm-equivalent scales with the diagonal).
  r = ResolveIntrinsics({}, 1000, 750, exif);
  EXPECT_TRUE(r.focal_known);
  EXPECT_NEAR(r.camera.fx(), 33.0 / 43.2666 * 1250.0, 1e-9);
  EXPECT_TRUE(r.warnings.empty());
  // The turned picture (EXIF records the stored size) is the same picture.
  r = ResolveIntrinsics({}, 3000, 4000, exif);
  EXPECT_TRUE(r.focal_known);
  EXPECT_TRUE(r.warnings.empty());
  // With the focal plane resolution the crop's focal length is known.
  exif.focal_plane_px_per_mm = 4000.0 / 7.6;
  r = ResolveIntrinsics({}, 380, 381, exif);
  EXPECT_TRUE(r.focal_known);
  EXPECT_NEAR(r.camera.fx(), 7.0 * 4000.0 / 7.6, 1e-9);
  EXPECT_TRUE(HasWarning(r, "FocalPlaneXResolution instead"));
  // No recorded size: the pixel pitch the two focal lengths imply (sensor
  // diagonal 43.27 * 7 / 33 = 9.2 mm over 538 px: 17 um) is no camera's.
  exif = ExifFocal{};
  exif.focal_35mm = 33.0;
  exif.focal_mm = 7.0;
  r = ResolveIntrinsics({}, 380, 381, exif);
  EXPECT_FALSE(r.focal_known);
  EXPECT_TRUE(HasWarning(r, "a crop or a downscaled copy")) << r.source;
  // The whole picture (1.8 um pixels) is fine.
  r = ResolveIntrinsics({}, 4000, 3000, exif);
  EXPECT_TRUE(r.focal_known);
  EXPECT_TRUE(r.warnings.empty());
  // A focal length on the command line: EXIF is not looked at, nor warned about.
  IntrinsicsOptions given;
  given.focal_px = 3000.0;
  r = ResolveIntrinsics(given, 380, 381, exif);
  EXPECT_EQ(r.camera.fx(), 3000.0);
  EXPECT_TRUE(r.warnings.empty());
}

TEST(CalibrationTest, ImplausibleExifFocalLengthsAreUnknown) {
  ExifFocal unknown;
  unknown.focal_35mm = 0.0;  // EXIF's "unknown": no warning
  EXPECT_FALSE(ResolveIntrinsics({}, 4000, 3000, unknown).focal_known);
  EXPECT_TRUE(ResolveIntrinsics({}, 4000, 3000, unknown).warnings.empty());
  for (const double focal_35mm : {1.0, 65535.0}) {
    ExifFocal exif;
    exif.focal_35mm = focal_35mm;
    const ResolvedIntrinsics r = ResolveIntrinsics({}, 4000, 3000, exif);
    EXPECT_FALSE(r.focal_known) << focal_35mm;
    EXPECT_EQ(r.focal_source, FocalSource::kAssumed) << focal_35mm;
    EXPECT_TRUE(HasWarning(r, "FocalLengthIn35mmFilm")) << focal_35mm;
  }
  // The limits themselves are lenses.
  for (const double focal_35mm : {kMinFocal35mm, kMaxFocal35mm}) {
    ExifFocal exif;
    exif.focal_35mm = focal_35mm;
    EXPECT_TRUE(ResolveIntrinsics({}, 4000, 3000, exif).focal_known) << focal_35mm;
  }
  // A pixel pitch no sensor has (100 um): not used for the focal length.
  ExifFocal pitch;
  pitch.focal_mm = 6.1;
  pitch.focal_plane_px_per_mm = 10.0;
  const ResolvedIntrinsics r = ResolveIntrinsics({}, 4000, 3000, pitch);
  EXPECT_FALSE(r.focal_known);
  EXPECT_TRUE(HasWarning(r, "FocalPlaneXResolution"));
}

TEST(CalibrationTest, ReadsAnOpenCvCalibrationFile) {
  const std::string path = ::mb::testing::FreshTempDir("opencv") + "/camera.yml";
  {
    cv::FileStorage fs(path, cv::FileStorage::WRITE);
    fs << "image_width" << 640 << "image_height" << 480;
    fs << "camera_matrix" << (cv::Mat_<double>(3, 3) << 700, 0, 321, 0, 702, 241, 0, 0, 1);
    fs << "distortion_coefficients" << (cv::Mat_<double>(1, 5) << -0.2, 0.05, 0.001, 0.002, 0);
  }
  IntrinsicsOptions opt;
  opt.camera_file = path;
  const ResolvedIntrinsics r = ResolveIntrinsics(opt, 640, 480, {});
  EXPECT_NEAR(r.camera.fy(), 702, 1e-12);
  EXPECT_NEAR(r.camera.cx(), 321, 1e-12);
  EXPECT_NEAR(r.camera.distortion()[3], 0.002, 1e-15);
  // Calibrated for another size of the same picture: scaled, and said.
  const ResolvedIntrinsics twice = ResolveIntrinsics(opt, 1280, 960, {});
  EXPECT_NEAR(twice.camera.fy(), 1404, 1e-12);
  EXPECT_NEAR(twice.camera.cx(), 642.5, 1e-12);  // (321 + 1/2) 2 - 1/2
  EXPECT_NEAR(twice.camera.distortion()[3], 0.002, 1e-15);
  ASSERT_TRUE(twice.scaled);
  EXPECT_EQ(twice.scaled->from_width, 640);
  EXPECT_TRUE(HasWarning(twice, "made for 640 x 480 photos; scaled"));
  // Another aspect ratio, or turned: refused, with both sizes in the message.
  for (const auto& [w, h, why] : {std::tuple{1280, 720, "another aspect ratio"},
                                  std::tuple{480, 640, "turned by 90 degrees"}}) {
    try {
      ResolveIntrinsics(opt, w, h, {});
      ADD_FAILURE();
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("calibrated for 640 x 480"), std::string::npos);
      EXPECT_NE(std::string(e.what()).find(why), std::string::npos) << e.what();
    }
  }
  std::ofstream(path) << "%YAML:1.0\n: : broken [\n";
  EXPECT_THROW(ResolveIntrinsics(opt, 640, 480, {}), InputError);
  std::filesystem::remove(path);
}

TEST(CalibrationTest, ReadsARosCameraInfoFileAndScalesIt) {
  const std::string path = ::mb::testing::FreshTempDir("ros_intrinsics") + "/ost.yaml";
  std::ofstream(path) << "image_width: 1280\nimage_height: 960\ncamera_name: cam\n"
                         "camera_matrix: {rows: 3, cols: 3, data: [1400, 0, 641.5, 0, 1402, "
                         "481.5, 0, 0, 1]}\ndistortion_model: plumb_bob\n"
                         "distortion_coefficients: {rows: 1, cols: 5, data: [-0.1, 0.01, 0, 0, "
                         "0]}\n";
  IntrinsicsOptions opt;
  opt.camera_file = path;
  const ResolvedIntrinsics same = ResolveIntrinsics(opt, 1280, 960, {});
  EXPECT_EQ(same.focal_source, FocalSource::kCameraFile);
  EXPECT_NE(same.source.find("ROS camera_info"), std::string::npos) << same.source;
  EXPECT_NEAR(same.camera.fx(), 1400, 1e-12);
  EXPECT_FALSE(same.scaled);
  const ResolvedIntrinsics half = ResolveIntrinsics(opt, 640, 480, {});
  EXPECT_NEAR(half.camera.fx(), 700, 1e-12);
  EXPECT_NEAR(half.camera.fy(), 701, 1e-12);
  EXPECT_NEAR(half.camera.cx(), 320.5, 1e-12);  // (641.5 + 1/2) / 2 - 1/2
  EXPECT_NEAR(half.camera.cy(), 240.5, 1e-12);
  EXPECT_NEAR(half.camera.distortion()[0], -0.1, 1e-15);
  ASSERT_TRUE(half.scaled);
  EXPECT_EQ(half.scaled->scale_x, 0.5);
}

// "The same aspect ratio" is a pixel of rounding: 6000 x 4000 resized.
TEST(CalibrationTest, AResizedCopyIsTheSameAspectRatioWithinAPixel) {
  EXPECT_TRUE(IsResizedCopy(6000, 4000, 6000, 4000));
  EXPECT_TRUE(IsResizedCopy(6000, 4000, 3000, 2000));
  EXPECT_TRUE(IsResizedCopy(6000, 4000, 1500, 1000));
  EXPECT_TRUE(IsResizedCopy(6000, 4000, 1499, 1000));  // 1499.6 x 999.6 rounded down
  EXPECT_TRUE(IsResizedCopy(6000, 4000, 1501, 1000));
  EXPECT_TRUE(IsResizedCopy(1500, 1000, 6000, 4000));  // enlarged
  EXPECT_FALSE(IsResizedCopy(6000, 4000, 1498, 1000));
  EXPECT_FALSE(IsResizedCopy(6000, 4000, 1500, 1002));
  EXPECT_FALSE(IsResizedCopy(6000, 4000, 4000, 4000));  // a crop
  EXPECT_FALSE(IsResizedCopy(6000, 4000, 2000, 3000));  // turned
  EXPECT_FALSE(IsResizedCopy(0, 4000, 2000, 3000));
}

// A ray goes through corresponding points of the picture and of its resized
// copy: the same fraction of the frame, which spans [-1/2, size - 1/2].
TEST(CalibrationTest, AScaledCameraSeesTheSameRaysAtCorrespondingPixels) {
  constexpr double kRayTol = 1e-9;  // undistortion by Newton's method
  const Camera big(6000, 4000, 4800, 4810, 3010.5, 1990.25, {-0.12, 0.03, 0.001, -0.0005, 0.002});
  for (const auto& [w, h] : {std::pair{3000, 2000}, std::pair{1499, 1000}}) {
    const Camera small = ScaleCamera(big, w, h);
    EXPECT_EQ(small.width(), w);
    for (const Eigen::Vector2d& p :
         {Eigen::Vector2d(0, 0), Eigen::Vector2d(5999, 3999), Eigen::Vector2d(1234.5, 3210)}) {
      const Eigen::Vector2d q((p.x() + 0.5) * w / 6000.0 - 0.5, (p.y() + 0.5) * h / 4000.0 - 0.5);
      Eigen::Vector3d a, b;
      ASSERT_TRUE(big.RayFromPixel(p, &a));
      ASSERT_TRUE(small.RayFromPixel(q, &b));
      EXPECT_LT((a - b).norm(), kRayTol) << w << " " << p.transpose();
    }
  }
}

TEST(CalibrationTest, ACalibrationForAnotherSizeIsScaledOrRefused) {
  Calibration c = Sample();  // 1920 x 1080
  c.fx_sigma_px = 2.0;
  c.cy_sigma_px = 1.0;
  EXPECT_FALSE(CalibrationForPhotoSize(c, 1920, 1080, "c.json", "p.jpg").scaled);
  const Calibration half = CalibrationForPhotoSize(c, 960, 540, "c.json", "p.jpg");
  ASSERT_TRUE(half.scaled);
  EXPECT_EQ(half.scaled->file, "c.json");
  EXPECT_EQ(half.camera.width(), 960);
  EXPECT_NEAR(half.camera.fx(), 750, 1e-12);
  EXPECT_NEAR(half.camera.cx(), 479.75, 1e-12);  // (960 + 1/2) / 2 - 1/2
  EXPECT_NEAR(half.fx_sigma_px, 1.0, 1e-12);
  EXPECT_NEAR(half.cy_sigma_px, 0.5, 1e-12);
  EXPECT_NEAR(half.balls[0].rms_px, 0.155, 1e-12);
  EXPECT_EQ(half.balls[0].axis_in_cam, c.balls[0].axis_in_cam);  // camera frame
  EXPECT_EQ(half.balls[0].eps, c.balls[0].eps);
  EXPECT_NE(half.scaled->Note().find("c.json: made for 1920 x 1080 photos; scaled to this 960 x "
                                     "540 one"),
            std::string::npos)
      << half.scaled->Note();
  try {
    CalibrationForPhotoSize(c, 1440, 1080, "c.json", "p.jpg");
    ADD_FAILURE();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("c.json: the calibration is for 1920 x 1080 photos, but "
                                         "p.jpg is 1440 x 1080: another aspect ratio"),
              std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace mb
