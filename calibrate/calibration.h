#pragma once
// A calibration: the camera and the fitted balls of one photo (or of a rig
// shot), as `mirrorball calibrate` writes it and `unwrap` reads it.
//
// JSON schema (all angles in degrees unless the name says otherwise; frames as
// in core/camera.h and core/frames.h):
//   {
//     "tool": "mirrorball 0.1.0",
//     "image": {"width": W, "height": H},
//     "camera": {"fx": .., "fy": .., "cx": .., "cy": ..,
//                "distortion": [k1, k2, p1, p2, k3],
//                "source": "command line" | "camera file F" | "EXIF ..." | "assumed ...",
//                "focal_known": true | false},
//     "model": {"chosen": "...", "reason": "..."},
//     "balls": [{"axis_in_cam": [x, y, z], "eps": r / D, "distance_over_radius": D / r,
//                "center_in_cam": [x, y, z]   (only with a metric radius),
//                "radius_mm": r               (only when given),
//                "rms_px": .., "num_edge_points": n, "num_inliers": m,
//                "uncertainty": {"axis_deg": .., "eps_rel": ..,
//                                "predicted_direction_error_deg": ..}}]
//   }
// A render's truth JSON (synth/) is accepted too: its "ball" with
// "center_in_cam" and "radius" becomes the single ball.

#include <array>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/camera.h"
#include "core/mirror_ball.h"

namespace mb {

struct BallCalibration {
  Eigen::Vector3d axis_in_cam = Eigen::Vector3d::UnitZ();
  double eps = 0.0;
  std::optional<double> radius_mm;  // metric radius when the user gave one
  double rms_px = 0.0;
  int num_edge_points = 0;
  int num_inliers = 0;
  double axis_sigma_deg = 0.0;
  double eps_sigma_rel = 0.0;
  double predicted_direction_error_deg = 0.0;

  MirrorBall ball() const { return MirrorBall(axis_in_cam, eps); }
};

struct Calibration {
  Camera camera;
  std::string intrinsics_source;
  bool focal_known = true;
  std::string model_chosen;
  std::string model_reason;
  std::vector<BallCalibration> balls;
};

std::string CalibrationToJson(const Calibration& calibration);
// Throws InputError naming the file and the field for anything malformed or
// absurd (non-positive focal length, eps outside (0, 1), a non-unit axis...).
Calibration CalibrationFromJson(const std::string& json_text, const std::string& source_name);
Calibration ReadCalibrationFile(const std::string& path);

// Where the intrinsics come from, in order of preference: the command line,
// an OpenCV calibration file, EXIF, an assumption (reported as such).
struct IntrinsicsOptions {
  std::optional<double> focal_px;                   // --focal-px, px
  std::optional<double> focal_mm;                   // --focal-mm, needs sensor_width_mm
  std::optional<double> sensor_width_mm;            // --sensor-mm, sensor width
  std::optional<double> fov_deg;                    // --fov-deg, horizontal field of view
  std::optional<Eigen::Vector2d> principal_px;      // --principal X,Y
  std::optional<std::array<double, 5>> distortion;  // --distortion k1,k2,p1,p2,k3
  std::string camera_file;  // --camera: cv::FileStorage YAML/XML from calibrateCamera
  // Used when nothing else gives a focal length: the 35 mm-equivalent focal
  // length assumed, mm. Default 50 (a normal lens).
  double assumed_focal_35mm = 50.0;

  std::string ValidationError() const;
};

struct ExifFocal {
  std::optional<double> focal_mm;
  std::optional<double> focal_35mm;
};

struct ResolvedIntrinsics {
  Camera camera;
  std::string source;  // in words, for the report
  bool focal_known = false;
};

// Throws InputError for an unreadable camera file, a camera file for another
// image size, or values that make no sense.
ResolvedIntrinsics ResolveIntrinsics(const IntrinsicsOptions& options, int width_px, int height_px,
                                     const ExifFocal& exif);

}  // namespace mb
