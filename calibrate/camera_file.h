#pragma once
// The intrinsics of a camera file (`--camera FILE`), in either of two formats,
// told apart by the file's first bytes:
//
// - OpenCV's cv::FileStorage (YAML beginning "%YAML", or XML), as
//   cv::calibrateCamera's sample writes it: camera_matrix (or K),
//   distortion_coefficients (or D), and optionally image_width, image_height.
// - Any other text is read as plain YAML: a ROS camera_info file
//   (camera_calibration_parsers, as `cameracalibrator` writes it):
//     image_width: 640
//     image_height: 480
//     camera_name: narrow_stereo
//     camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
//     distortion_model: plumb_bob
//     distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}
//     rectification_matrix: ...    (ignored: for rectified images)
//     projection_matrix: ...       (ignored: for rectified images)
//   plumb_bob is OpenCV's k1, k2, p1, p2, k3, the camera model's own
//   (core/camera.h); rational_polynomial (k1, k2, p1, p2, k3, k4, k5, k6) is
//   accepted when k4 = k5 = k6 = 0, where it is plumb_bob; other models
//   (equidistant, the fisheye model) are refused. K and D describe the raw
//   (unrectified) image, which a photo is. OpenCV's JSON FileStorage is YAML
//   too and reads the same way.
//
// Either way the camera matrix must be [fx 0 cx; 0 fy cy; 0 0 1] (no skew:
// the camera model has none) and every distortion coefficient past the
// fifth must be 0.

#include <array>
#include <optional>
#include <string>

namespace mb {

struct CameraFile {
  std::string format;                // "OpenCV" or "ROS camera_info"
  std::string camera_name;           // ROS camera_name; may be empty
  std::optional<int> width, height;  // the image size it was made for, px
  double fx = 0, fy = 0, cx = 0, cy = 0;
  std::array<double, 5> distortion{0, 0, 0, 0, 0};  // k1, k2, p1, p2, k3
};

// Throws InputError naming the file and what is wrong with it (never an
// OpenCV or YAML library's exception text alone).
CameraFile ReadCameraFile(const std::string& path);

}  // namespace mb
