#include "calibrate/camera_file.h"

#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "core/error.h"
#include "tests/scratch_dir.h"

namespace mb {
namespace {

constexpr double kExact = 1e-12;  // decimal values read back

// What ROS's `cameracalibrator` writes (ost.yaml), spacing and "0." included.
const char* const kRosCameraInfo = R"(image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [ 645.46837,    0.     ,  321.81743,
            0.     ,  646.68432,  238.65346,
            0.     ,    0.     ,    1.     ]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.207953, 0.082562, 0.000493, 0.000849, 0.000000]
rectification_matrix:
  rows: 3
  cols: 3
  data: [ 1.,  0.,  0.,
          0.,  1.,  0.,
          0.,  0.,  1.]
projection_matrix:
  rows: 3
  cols: 4
  data: [ 546.32001,    0.     ,  322.9539 ,    0.     ,
            0.     ,  601.32373,  238.32286,    0.     ,
            0.     ,    0.     ,    1.     ,    0.     ]
)";

std::string Write(const std::string& dir, const std::string& name, const std::string& text) {
  const std::string path = dir + "/" + name;
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

// The text with `from` replaced by `to` (once; it must be there).
std::string Edit(const std::string& text, const std::string& from, const std::string& to) {
  const size_t at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  return at == std::string::npos ? text : text.substr(0, at) + to + text.substr(at + from.size());
}

// The message of the InputError that reading `text` throws ("" if none).
std::string ErrorOf(const std::string& dir, const std::string& text) {
  const std::string path = Write(dir, "bad.yaml", text);
  try {
    ReadCameraFile(path);
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_EQ(what.rfind(path + ": ", 0), 0u) << "names the file: " << what;
    EXPECT_EQ(what.find("OpenCV("), std::string::npos) << "a raw OpenCV message: " << what;
    EXPECT_EQ(e.exit_status(), 2);
    return what;
  }
  return "";
}

TEST(CameraFileTest, ReadsARosCameraInfoFile) {
  const std::string dir = ::mb::testing::FreshTempDir("ros");
  const CameraFile f = ReadCameraFile(Write(dir, "ost.yaml", kRosCameraInfo));
  EXPECT_EQ(f.format, "ROS camera_info");
  EXPECT_EQ(f.camera_name, "narrow_stereo");
  EXPECT_EQ(f.width, 640);
  EXPECT_EQ(f.height, 480);
  // K, not the projection matrix P (which is for rectified images).
  EXPECT_NEAR(f.fx, 645.46837, kExact);
  EXPECT_NEAR(f.fy, 646.68432, kExact);
  EXPECT_NEAR(f.cx, 321.81743, kExact);
  EXPECT_NEAR(f.cy, 238.65346, kExact);
  const std::array<double, 5> d{-0.207953, 0.082562, 0.000493, 0.000849, 0.0};
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(f.distortion[i], d[i], kExact) << i;
}

TEST(CameraFileTest, RationalPolynomialIsReadOnlyWhenItIsPlumbBob) {
  const std::string dir = ::mb::testing::FreshTempDir("ros_rational");
  std::string text = Edit(kRosCameraInfo, "plumb_bob", "rational_polynomial");
  text = Edit(text, "cols: 5\n  data: [-0.207953, 0.082562, 0.000493, 0.000849, 0.000000]",
              "cols: 8\n  data: [-0.207953, 0.082562, 0.000493, 0.000849, 0, 0, 0, 0]");
  EXPECT_NEAR(ReadCameraFile(Write(dir, "r.yaml", text)).distortion[0], -0.207953, kExact);
  const std::string k4 = Edit(text, "0, 0, 0, 0]", "0, 0.01, 0, 0]");
  EXPECT_NE(ErrorOf(dir, k4).find("rational_polynomial with k4, k5, k6 not all 0"),
            std::string::npos);
}

TEST(CameraFileTest, RefusesWhatTheCameraModelCannotHoldInPlainWords) {
  const std::string dir = ::mb::testing::FreshTempDir("ros_bad");
  const std::string ros = kRosCameraInfo;
  const struct {
    std::string text;
    std::string message;
  } cases[] = {
      {"", "the camera file is empty"},
      {"\n  \n", "the camera file is empty"},
      {"camera_matrix: [1, 2\nimage_width: 3\n", "not valid YAML (line"},
      {"just some text\n", "not a camera file"},
      {"image_width: 640\n", "not a camera file"},
      {Edit(ros, "plumb_bob", "equidistant"), "equidistant (a fisheye model) is not supported"},
      {Edit(ros, "plumb_bob", "kannala"), "distortion_model 'kannala' is not supported"},
      {Edit(ros, "645.46837,", "645.46837, 0,"), "camera_matrix is 3 x 3 but its data has 10"},
      {Edit(ros, "645.46837,", "fx,"), "camera_matrix.data[0] must be a finite number (got 'fx')"},
      {Edit(ros, "645.46837,", ".nan,"), "camera_matrix.data[0] must be a finite number"},
      {Edit(ros, "645.46837,    0.  ", "645.46837,    2.  "), "has a skew (2)"},
      {Edit(ros, "0.     ,    1.     ]", "0.     ,    0.     ]"), "must be [fx, 0, cx; 0, fy, cy"},
      {Edit(ros, "camera_matrix:\n  rows: 3\n  cols: 3\n  data: ", "camera_matrix: "),
       "'camera_matrix' must be a map with rows, cols and a list 'data'"},
      {Edit(ros, "image_width: 640", "image_width: 640.5"), "whole numbers of pixels"},
      {Edit(ros, "image_height: 480\n", ""), "image_height is missing"},
      {Edit(ros, "camera_name: narrow_stereo", "camera_name: a\nimage_width: 12"),
       "the key 'image_width' is given twice"},
      {Edit(ros, "cols: 5\n", "cols: 6\n"), "distortion_coefficients is 1 x 6 but its data has 5"},
      {"%YAML:1.0\n: : broken [\n", "cannot parse the OpenCV calibration file: line 2: Invalid"},
      {"%YAML:1.0\ncamera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [1]\n",
       "a matrix whose data does not match its rows and cols"},
      {"%YAML:1.0\nimage_width: 640\n", "no 3x3 'camera_matrix'"},
      {"<?xml version=\"1.0\"?>\n<opencv_storage><camera_matrix>", "cannot parse the OpenCV"},
  };
  for (const auto& c : cases) {
    EXPECT_NE(ErrorOf(dir, c.text).find(c.message), std::string::npos)
        << "expected '" << c.message << "' for:\n"
        << c.text;
  }
}

TEST(CameraFileTest, ReadsOpenCvFilesAndRefusesTermsPastTheFifth) {
  const std::string dir = ::mb::testing::FreshTempDir("opencv_terms");
  const std::string path = dir + "/camera.yml";
  const auto write = [&](const cv::Mat& d) {
    cv::FileStorage fs(path, cv::FileStorage::WRITE);
    fs << "image_width" << 640 << "image_height" << 480;
    fs << "camera_matrix" << (cv::Mat_<double>(3, 3) << 700, 0, 321, 0, 702, 241, 0, 0, 1);
    fs << "distortion_coefficients" << d;
  };
  write((cv::Mat_<double>(1, 8) << -0.2, 0.05, 0.001, 0.002, 0.01, 0, 0, 0));
  const CameraFile f = ReadCameraFile(path);
  EXPECT_EQ(f.format, "OpenCV");
  EXPECT_EQ(f.width, 640);
  EXPECT_NEAR(f.distortion[4], 0.01, kExact);
  // k4 of the rational model: no longer dropped without a word.
  write((cv::Mat_<double>(1, 8) << -0.2, 0.05, 0.001, 0.002, 0.01, 0.3, 0, 0));
  try {
    ReadCameraFile(path);
    ADD_FAILURE();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("distortion coefficient 6 of 8 is 0.3"), std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace mb
