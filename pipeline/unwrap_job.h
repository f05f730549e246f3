#pragma once
// The main job: from a mirror-ball photo to calibrated maps, a report and
// previews in one call (`mirrorball unwrap`). It strings the modules together:
// read the photo (capture/), take the calibration (a file from `calibrate` or
// a render's truth, or fit one: calibrate/), resample (mapgen/), write.

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "calibrate/calibration.h"
#include "capture/bracket.h"
#include "core/diagnostics.h"
#include "core/image_io.h"
#include "core/map_io.h"
#include "core/reflectance.h"
#include "mapgen/unwrap.h"
#include "pipeline/calibrate_job.h"

namespace mb {

struct UnwrapJobOptions {
  // One photo, or the photos of one exposure bracket (merged to linear HDR
  // first: capture/bracket.h; the maps are on the reference frame's grid).
  std::vector<std::string> photos;
  // How a bracket is merged (exposure times, response, alignment). The
  // frames are aligned on the ball: options.calibrate.detect.hint when given,
  // else the ball found in the reference frame.
  BracketOptions bracket;
  // Calibration JSON (from `calibrate`, or a render's truth). Empty: detect
  // and fit the ball in the photo itself, with `calibrate`'s options.
  std::string calib_path;
  CalibrateOptions calibrate;
  std::string out_dir;  // created if missing, with any missing folders above it
  // Map sizes in px; 0 = default / none. Lat-long default: 2.5 x the ball's
  // image radius (even, in [64, 16384]); cube default: lat-long width / 4,
  // rounded by cube_round.
  int latlong_width = 0;
  int cube_size = 0;
  // How the default cube face size is rounded: "even" (the nearest even
  // size) or "pow2" (the nearest power of two); only without cube_size
  // (pipeline/unwrap_stages.h DefaultCubeFaceSize).
  std::string cube_round = "even";
  std::string cube_layout = "strip";  // strip | hcross | vcross | faces
  int angular_size = 0;               // 0 = none
  int sphere_size = 0;                // 0 = none
  bool latlong = true;                // write a lat-long
  bool cube = true;                   // write a cube map
  UnwrapOptions unwrap;               // filter, mapping, rotation, rim band, threads
  // The ball's reflectance, divided out of every map (core/reflectance.h).
  // Default none: the maps hold what the ball reflects.
  Reflectance reflectance;
  MapFileFormat format = MapFileFormat::kExrHalf;
  std::string compression = kDefaultExrCompression;  // OpenEXR (core/image_io.h)
  bool preview = true;                               // sRGB PNG previews of each map
  double preview_exposure = 0.0;                     // stops
  // No progress bar (drawn on stderr only when it is a terminal) and no
  // summary line; errors still reach the caller as exceptions.
  bool quiet = false;
  // Where warnings and notes go (core/diagnostics.h); nullptr: stderr.
  Diagnostics* diagnostics = nullptr;
  // What the ball reflects that is not the environment: the camera and the
  // photographer (around the direction back to the camera), the stand.
  // - `mask_path`: an image the size of the photo (a bracket: of its frames),
  //   painted by the user; photo pixels where its first channel is above
  //   half get no weight in the maps (alpha 0 where a map samples them).
  // - `mask_camera_deg`: directions within this angle of the direction from
  //   the ball back to the camera get alpha 0 (0 = none). The report always
  //   says where that direction is in each map.
  std::string mask_path;
  double mask_camera_deg = 0.0;
  // The photo's pixel limit. NaN / infinite / transparent photo pixels are
  // masked (alpha 0 wherever a map samples them; core/image_io.h ReadPhoto).
  ReadOptions read;

  std::string ValidationError() const;
};

struct UnwrapJobResult {
  std::vector<std::string> written;  // in the order written; report.json last
  std::string report_path;
  // "N files in DIR (read 0.07 s, ..., total 1.2 s)": the CLI prints it on
  // stdout after the "wrote" lines, as every command does.
  std::string summary;
};

// Throws InputError for bad options or inputs (nothing is written then) and
// for outputs that cannot be written (nothing partial is left).
UnwrapJobResult RunUnwrapJob(const UnwrapJobOptions& options);

// The files a run with these options writes (paths in out_dir, in the order
// they are written). A run that would write over one of its inputs (a photo,
// --calib or --mask) is refused before any work.
std::vector<std::string> UnwrapJobOutputs(const UnwrapJobOptions& options);

}  // namespace mb
