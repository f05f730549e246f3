#pragma once
// A calibration: the camera and the fitted balls of one photo, or of several
// photos of one camera that share its intrinsics (one ball per photo), as
// `mirrorball calibrate` writes it and `unwrap` reads it.
//
// JSON schema (all angles in degrees unless the name says otherwise; frames as
// in core/camera.h and core/frames.h; fields marked * are reports, not read
// back):
//   {
//     "tool": "mirrorball 0.1.0",
//     "image": {"width": W, "height": H},
//     "camera": {"fx": .., "fy": .., "cx": .., "cy": ..,
//                "distortion": [k1, k2, p1, p2, k3],
//                "source": "command line" | "camera file F" | "EXIF ..." | "assumed ...",
//                "focal_known": true | false,
//                "fitted": ["focal", "principal", "k1", "k2"]   (those fitted),
//                "uncertainty": {"fx_px", "fy_px", "cx_px", "cy_px", "k1", "k2"}
//                               (one sigma, fitted ones only)},
//     "model": {"chosen": "fixed" | "focal" | "focal+principal" | "focal+principal+k1" | ...,
//               "reason": "...", "forced": bool*,
//               "kept_intrinsics_direction_error_deg": {"median": .., "max": ..}*,
//               "steps": [{"model", "adds", "accepted", "verdict"}]*},
//     "balls": [{"photo": "IMG_0001.jpg"  (file name of the photo; optional),
//                "axis_in_cam": [x, y, z], "eps": r / D, "distance_over_radius": D / r,
//                "off_axis_deg": ..*,
//                "center_in_cam": [x, y, z]   (only with a metric radius),
//                "radius_mm": r               (only when given),
//                "rms_px": .., "num_edge_points": n, "num_inliers": m,
//                "uncertainty": {"axis_deg": .., "eps_rel": ..,
//                                "predicted_direction_error_deg": ..}}]
//   }
// A render's truth JSON (synth/) is accepted too: its "ball" with
// "center_in_cam" and "radius" becomes the single ball.
//
// Which ball a photo uses (BallForPhoto): the only ball of a one-ball
// calibration, whatever its photo name (so a rig calibrated on one photo
// serves a whole shoot); in a calibration of several photos, the ball whose
// "photo" has the same file name (the last path component, compared exactly)
// as the photo being unwrapped.

#include <array>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "core/camera.h"
#include "core/image_io.h"
#include "core/mirror_ball.h"

namespace mb {

struct BallCalibration {
  std::string photo;  // the photo's path or file name; may be empty
  Eigen::Vector3d axis_in_cam = Eigen::Vector3d::UnitZ();
  double eps = 0.0;
  std::optional<double> radius_mm;  // metric radius when the user gave one
  double rms_px = 0.0;
  int num_edge_points = 0;
  int num_inliers = 0;
  double axis_sigma_deg = 0.0;
  double eps_sigma_rel = 0.0;
  double predicted_direction_error_deg = 0.0;
  double off_axis_deg = 0.0;  // angle of the axis from the optical axis

  MirrorBall ball() const { return MirrorBall(axis_in_cam, eps); }
};

// A calibration or camera file made for another size of the same picture (a
// uniformly resized copy: IsResizedCopy), scaled to the photo (ScaleCamera).
struct SizeScaling {
  std::string file;                     // the file that was scaled
  int from_width = 0, from_height = 0;  // the size it was made for, px
  int to_width = 0, to_height = 0;      // the photo's size, px
  double scale_x = 1.0, scale_y = 1.0;  // photo px per file px: to / from
  // One line for a warning: what was scaled, from and to what.
  std::string Note() const;
};

// One model tried by the model selection (calibrate/model_selection.h).
struct ModelStep {
  std::string model;  // e.g. "focal+principal"
  std::string adds;   // "focal", "principal", "k1", "k2"
  bool accepted = false;
  std::string verdict;
};

struct Calibration {
  Camera camera;
  std::string intrinsics_source;
  bool focal_known = true;
  // One-sigma uncertainty of fitted intrinsics (0: not fitted): fx (px),
  // cx, cy (px), k1, k2; fy's is fx's times fy / fx.
  double fx_sigma_px = 0.0, cx_sigma_px = 0.0, cy_sigma_px = 0.0, k1_sigma = 0.0, k2_sigma = 0.0;
  std::vector<std::string> fitted_intrinsics;  // "focal", "principal", "k1", "k2"
  std::string model_chosen;
  std::string model_reason;
  bool model_forced = false;
  double kept_intrinsics_direction_error_deg = 0.0;         // largest
  double kept_intrinsics_direction_error_median_deg = 0.0;  // median over the ball
  std::vector<ModelStep> model_steps;
  std::vector<BallCalibration> balls;
  // Unusual intrinsics (CheckPlausibility in core/camera.h) of a calibration
  // file or of the intrinsics given, for the caller to pass on; not written.
  std::vector<std::string> warnings;
  // Set when the camera (of the --calib file, or the --camera file the fit
  // started from) was made for another size and scaled to the photo; not
  // written by ToJson (report.json has it as calibration.scaled_from).
  std::optional<SizeScaling> scaled;
};

// Whether a width x height photo is a uniformly resized copy of a
// from_width x from_height picture: the two sides' scales agree within a
// pixel of rounding (|sx / sy - 1| <= 1 / min(w, h) + 1 / min(from_w, from_h);
// a 6000 x 4000 picture gives 3000 x 2000 and 1499 x 1000, not 1498 x 1000).
// The same orientation only: a turned photo is not a resized copy.
bool IsResizedCopy(int from_width, int from_height, int width, int height);

// `camera` for a copy of its picture resized to width x height: per axis,
// with s = new size / old size, f' = f s and c' = (c + 1/2) s - 1/2 (pixel
// centres at integers, the picture spanning [-1/2, size - 1/2];
// docs/conventions.md); the distortion, in normalised coordinates, is
// unchanged.
Camera ScaleCamera(const Camera& camera, int width, int height);

// The calibration for a width x height photo (`photo_name`): `calibration`
// itself at its own size; scaled (ScaleCamera, the pixel uncertainties and
// rms_px too; `scaled` set) for a resized copy (IsResizedCopy); otherwise
// throws InputError naming `calibration_name`, both sizes and why.
Calibration CalibrationForPhotoSize(const Calibration& calibration, int width, int height,
                                    const std::string& calibration_name,
                                    const std::string& photo_name);

// The ball for a photo (see the rule above). Throws InputError naming
// `calibration_name` and the photos it holds when none or several match.
const BallCalibration& BallForPhoto(const Calibration& calibration, const std::string& photo_path,
                                    const std::string& calibration_name);

// One ball of "balls" (above), written and read back; BallFromJson throws
// InputError naming `where` and the field.
nlohmann::json ToJson(const BallCalibration& ball);
BallCalibration BallFromJson(const nlohmann::json& json, const std::string& where);

// The JSON above (docs/formats/calibration.schema.json); CalibrationToJson is
// its text, as `calibrate` writes it.
nlohmann::json ToJson(const Calibration& calibration);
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
  // --camera: an OpenCV (cv::FileStorage YAML or XML from calibrateCamera) or
  // ROS camera_info YAML file (calibrate/camera_file.h)
  std::string camera_file;
  // Used when nothing else gives a focal length: the 35 mm-equivalent focal
  // length assumed, mm. Default 50 (a normal lens).
  double assumed_focal_35mm = 50.0;

  std::string ValidationError() const;
};

struct ExifFocal {
  std::optional<double> focal_mm;
  std::optional<double> focal_35mm;
  // The photo is this crop of the camera's frame (core/image_io.h
  // ImageMetadata::crop): the focal length's conversion to pixels (35 mm
  // equivalent, --focal-mm with --sensor-mm) uses the whole frame, and the
  // principal point is the frame's centre, unless given.
  std::optional<FrameCrop> crop;
  // The picture size the camera wrote (EXIF PixelXDimension x
  // PixelYDimension) and the sensor's pixels per mm at that size (EXIF
  // FocalPlaneXResolution): core/image_io.h ImageMetadata.
  std::optional<int> recorded_width, recorded_height;
  std::optional<double> focal_plane_px_per_mm;
};

// The focal-length fields of a photo's metadata.
ExifFocal ExifFocalOf(const ImageMetadata& metadata);

// What of `exif` can be trusted for a photo of width x height px, and
// warnings (one line each) for what cannot:
// - values no lens or sensor has: a 35 mm-equivalent focal length outside
//   [kMinFocal35mm, kMaxFocal35mm] (1 mm and 65535 mm are written by
//   cameras that do not know it), a focal length outside (0, 2000] mm, a
//   pixel pitch (1 / focal_plane_px_per_mm) outside [0.5, 20] um;
// - a photo that is not the picture the camera wrote, when its XMP does not
//   say it was cropped: a size that is not the recorded size scaled
//   uniformly (a crop: the 35 mm-equivalent focal length is relative to the
//   whole picture, so it is dropped; the focal plane resolution, a pixel
//   density, still holds), or, without a recorded size, a 35 mm-equivalent
//   focal length that gives pixels larger than kMaxPixelPitchMm (a crop or a
//   downscaled copy: both are dropped). A uniformly resized photo keeps its
//   35 mm-equivalent focal length; the focal plane resolution is scaled.
struct CheckedExifFocal {
  ExifFocal exif;
  std::vector<std::string> warnings;
};
inline constexpr double kMinFocal35mm = 4.0;
inline constexpr double kMaxFocal35mm = 2400.0;
// The largest pixel of any digital camera is about 12 um (Nikon D1: 11.8 um).
inline constexpr double kMaxPixelPitchMm = 0.015;
CheckedExifFocal CheckExifFocal(const ExifFocal& exif, int width_px, int height_px);

enum class FocalSource {
  kCommandLine,  // --focal-px, --focal-mm with --sensor-mm, --fov-deg
  kCameraFile,   // --camera
  kExif,         // EXIF: the 35 mm-equivalent focal length, or the focal length and the
                 // focal plane resolution
  kAssumed,      // IntrinsicsOptions::assumed_focal_35mm
};

struct ResolvedIntrinsics {
  Camera camera;
  std::string source;        // in words, for the report
  bool focal_known = false;  // true unless assumed
  FocalSource focal_source = FocalSource::kAssumed;
  // The 35 mm-equivalent focal length used (EXIF or assumed), mm.
  std::optional<double> focal_35mm;
  bool principal_given = false;  // --principal or the camera file
  // Not given, and the photo is a crop (ExifFocal::crop): the principal point
  // is the centre of the camera's frame, not of the photo.
  bool principal_at_frame_centre = false;
  bool distortion_given = false;  // --distortion or the camera file
  // Warnings for the caller to pass on (Diagnostics::Warn), one line each:
  // what EXIF said that was not used, and why (CheckExifFocal), when the
  // focal length would have come from EXIF; unusual values given
  // (CheckPlausibility); a camera file scaled to the photo (SizeScaling::Note);
  // an XMP crop under 1 % of the frame's width or height, which is no real
  // crop: ignored (the photo is the whole frame).
  std::vector<std::string> warnings;
  // The camera file was made for another size of the same picture and scaled.
  std::optional<SizeScaling> scaled;
};

// Throws InputError for an unreadable camera file, a camera file for another
// aspect ratio (one for another size of the same picture is scaled:
// IsResizedCopy, ScaleCamera), or values that make no sense; given intrinsics (the command
// line, a camera file; not EXIF) must also be plausible (CheckPlausibility in
// core/camera.h: an impossible one is refused, an unusual one warned about).
ResolvedIntrinsics ResolveIntrinsics(const IntrinsicsOptions& options, int width_px, int height_px,
                                     const ExifFocal& exif);

}  // namespace mb
