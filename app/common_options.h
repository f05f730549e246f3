#pragma once
// Flags shared by several commands: intrinsics (calibrate, unwrap) and the
// detection hints. Each Add* binds flags to raw storage; the matching Apply*
// turns them into the library's options after a clean parse.

#include <limits>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "core/image_io.h"
#include "pipeline/calibrate_job.h"

namespace mb::app {

struct CalibrateFlags {
  double focal_px = 0, focal_mm = 0, sensor_mm = 0, fov_deg = 0, ball_radius_mm = 0;
  std::vector<double> principal, distortion, hint;
  std::vector<int> region;  // --region X,Y,W,H
  // --min-confidence; NaN = not given (DetectOptions' default).
  double min_confidence = std::numeric_limits<double>::quiet_NaN();
  bool min_confidence_given = false;
  std::string camera_file;
  std::string model = "auto";
  int max_balls = 4;
};

// Adds --focal-px, --focal-mm, --sensor-mm, --fov-deg, --principal,
// --distortion, --camera, --model, --hint, --region, --min-confidence,
// --ball-radius-mm.
void AddCalibrateFlags(CLI::App* cmd, CalibrateFlags* flags);
// Throws InputError for values that make no sense.
void ApplyCalibrateFlags(const CalibrateFlags& flags, CalibrateOptions* options);

// Exposure times "T1,T2,..." in seconds, each a number or a fraction
// ("0.004", "1/250"). Throws InputError naming --exposures and the item.
std::vector<double> ParseExposures(const std::string& text);

// Adds --max-megapixels (ReadOptions::max_megapixels) for commands that read
// photos or maps; ReadImage rejects values <= 0.
void AddReadFlags(CLI::App* cmd, ReadOptions* options);

}  // namespace mb::app
