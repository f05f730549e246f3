#pragma once
// The stages of the main job (pipeline/unwrap_job.h RunUnwrapJob), each a
// function from typed inputs to a typed result, in the order they run:
//
//   ReadUnwrapInput    photo or bracket   -> UnwrapInput        linear pixels, metadata
//   CalibrateUnwrap    + --calib or a fit -> UnwrapCalibration  camera, ball, outline
//   CountClippedOnBall                    -> ClippedOnBall      (warns)
//   BuildPhotoMasks    repair, bracket, --mask, --mask-camera -> PhotoMasks
//   PlanMaps           sizes, rim band, headers, previews     -> MapPlan
//   MapWriter          per projection: resample, correct, write -> UnwrapReport::Map
//   WriteOverlay, BuildUnwrapReport                            -> overlay.png, report.json
//
// Everything that can be wrong with the inputs is found by the first four,
// before anything is written. Outputs are written inside one
// OutputTransaction (core/file_util.h): the caller's, or the job's own, so a
// job that fails half-way leaves none of its files.
//
// For pipeline/ only.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "calibrate/calibration.h"
#include "capture/bracket.h"
#include "core/diagnostics.h"
#include "core/image_io.h"
#include "core/map_io.h"
#include "core/mirror_ball.h"
#include "core/outline.h"
#include "core/progress.h"
#include "core/timer.h"
#include "mapgen/projection.h"
#include "mapgen/unwrap.h"
#include "pipeline/calibrate_job.h"
#include "pipeline/unwrap_job.h"
#include "pipeline/unwrap_report.h"

namespace mb::unwrap_stages {

// Largest sizes, px: every map stays within mapgen's kMaxUnwrapMapPixels
// (16384 x 8192, about 2 GB of float RGBA).
inline constexpr int kMaxMapSize = 16384;     // lat-long width
inline constexpr int kMaxCubeFace = 4096;     // cube face (the strip is 4096 x 24576)
inline constexpr int kMaxDiscMapSize = 8192;  // angular and sphere maps

// The cube face size when none is given: lat-long width / 4 rounded by
// `rule` (UnwrapJobOptions::cube_round): "even", the nearest even size (ties
// up), or "pow2", the nearest power of two in ratio (256 for 309); then
// clamped to [16, kMaxCubeFace].
int DefaultCubeFaceSize(int latlong_width, const std::string& rule);

// The stems of the cube map's files in a layout ("faces": one per face, in
// GL order and named by GL face: cube_px, cube_nx, ..., mapgen/cube_layout.h).
std::vector<std::string> CubeStems(const std::string& layout);

// What every stage shares: the options, where messages go, the progress bar
// and the stage times.
struct JobContext {
  JobContext(const UnwrapJobOptions& job_options, int num_steps);

  const UnwrapJobOptions& options;
  Diagnostics& diagnostics;
  Progress progress;
  int steps_done = 0;
  StageTimes times;
  Stopwatch total;

  // Moves the progress bar to the next step, named `what`.
  void Step(const std::string& what);
  // A warning unless the job is quiet.
  void Warn(const std::string& text);
};

struct UnwrapInput {
  // The photo; for a bracket, the merged radiance (on the reference frame's
  // grid) with the reference frame's metadata.
  LoadedImage photo;
  std::optional<MergedBracket> merged;
  // The file the calibration is matched to: the photo, or the bracket's
  // reference frame.
  std::string photo_path;
  bool is_bracket() const { return merged.has_value(); }
};
UnwrapInput ReadUnwrapInput(JobContext& ctx);

struct UnwrapCalibration {
  Calibration calibration;
  std::optional<PhotoCalibration> fitted;  // when found and fitted in the photo
  BallCalibration ball_calibration;        // the ball for this photo
  MirrorBall ball{Eigen::Vector3d::UnitZ(), 0.0};
  std::optional<Ellipse> outline;  // the ball's outline in the photo, when it is an ellipse
  double radius_px = 0.0;          // its circle-equivalent radius (else half the width)
};
// --calib, or detection and fit (pipeline/calibrate_job.h CalibratePhoto);
// throws InputError for a calibration of another photo size.
UnwrapCalibration CalibrateUnwrap(JobContext& ctx, const UnwrapInput& input);

struct ClippedOnBall {
  std::int64_t pixels = 0;       // with a colour channel at the top code
  std::int64_t ball_pixels = 0;  // inside the outline
  double Fraction() const { return ball_pixels > 0 ? double(pixels) / ball_pixels : 0.0; }
};
// One 8- or 16-bit photo: pixels of the ball at the file's top code. A
// bracket: pixels of the ball clipped in every frame (the merge's mask).
// Warns when there are any: the light there is lower in the maps than in the
// scene.
ClippedOnBall CountClippedOnBall(JobContext& ctx, const UnwrapInput& input,
                                 const UnwrapCalibration& cal);

struct PhotoMasks {
  // Per photo pixel (row-major) kPhotoMaskOk, kPhotoMaskClipped or
  // kPhotoMaskInvalid (mapgen/unwrap.h); empty when nothing is masked.
  std::vector<std::uint8_t> mask;
  std::int64_t user_masked_pixels = 0;    // by --mask
  std::int64_t camera_masked_pixels = 0;  // by --mask-camera
};
// Pixels without data (repair, bracket), the user's mask (throws InputError
// for a mask of another size), and the camera's cone.
PhotoMasks BuildPhotoMasks(JobContext& ctx, const UnwrapInput& input, const UnwrapCalibration& cal);

struct MapPlan {
  int latlong_width = 0;
  int cube_size = 0;
  UnwrapOptions unwrap;  // the job's, with the rim band chosen and the photo mask
  RimBandChoice rim;
  MapWriteOptions write;  // format and the header attributes of every map
  MirrorBall mapping_ball{Eigen::Vector3d::UnitZ(), 0.0};  // of the reflectance correction
  double preview_stops = 0;                                // exposure of the previews
};
// `masks` must outlive the plan (plan.unwrap.photo_mask points into it).
MapPlan PlanMaps(const JobContext& ctx, const UnwrapInput& input, const UnwrapCalibration& cal,
                 const PhotoMasks& masks);

// Resamples each projection, corrects the reflectance and writes the map and
// its preview; keeps what the report says of each.
class MapWriter {
 public:
  MapWriter(JobContext& ctx, const UnwrapInput& input, const UnwrapCalibration& cal, MapPlan& plan);
  // Every map the options ask for, in the order of UnwrapJobOutputs.
  void WriteAll();

  const std::vector<std::string>& written() const { return written_; }
  const std::vector<UnwrapReport::Map>& maps() const { return maps_; }
  std::int64_t masked_map_pixels() const { return masked_map_pixels_; }

 private:
  Image Resample(const MapProjection& projection, UnwrapStats* stats);
  void Write(const std::string& stem, const Image& map, MapType type, const UnwrapStats& stats);
  void WriteCube();

  JobContext& ctx_;
  const UnwrapInput& input_;
  const UnwrapCalibration& cal_;
  MapPlan& plan_;
  std::vector<std::string> inputs_abs_;  // canonical paths of the inputs
  std::vector<std::string> written_;
  std::vector<UnwrapReport::Map> maps_;
  std::int64_t masked_map_pixels_ = 0;
};

// overlay.png: the fitted outline and its edge points on the photo.
std::string WriteOverlay(JobContext& ctx, const UnwrapInput& input, const DetectedBall& ball);

struct ReportInputs {
  const UnwrapInput& input;
  const UnwrapCalibration& cal;
  const ClippedOnBall& clipped;
  const PhotoMasks& masks;
  const MapPlan& plan;
  const MapWriter& maps;
};
UnwrapReport BuildUnwrapReport(const JobContext& ctx, const ReportInputs& in);

// Where the outline was not seen: gaps of at least 10 degrees between the
// azimuths of the edge points the fit used, [from, to] in degrees around
// the ellipse centre (0 = +x, increasing towards +y, clockwise on screen).
std::vector<std::pair<double, double>> HiddenOutlineSectors(const DetectedBall& ball);

}  // namespace mb::unwrap_stages
