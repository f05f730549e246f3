#pragma once
// Flags shared by several commands: intrinsics (calibrate, unwrap) and the
// detection hints. Each Add* binds flags to raw storage; the matching Apply*
// turns them into the library's options after a clean parse.

#include <cmath>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "core/image_io.h"
#include "pipeline/calibrate_job.h"

namespace mb::app {

struct CalibrateFlags {
  // NaN: not given (a given value is finite: RefuseEmptyAndNonFiniteValues).
  double focal_px = NAN, focal_mm = NAN, sensor_mm = NAN, fov_deg = NAN, ball_radius_mm = NAN;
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

// Adds to every option of `app` and of its subcommands (call it after all
// are added) a check that refuses an empty value (`--latlong ''`, which CLI11
// would read as 0, i.e. "the default") and, for numeric options, a value that
// is not a finite number (nan, inf, 1e400), each element of a list included.
// A value given is then never mistaken for one not given.
void RefuseEmptyAndNonFiniteValues(CLI::App* app);

// Adds --max-megapixels (ReadOptions::max_megapixels) for commands that read
// photos or maps; ReadImage rejects values <= 0.
void AddReadFlags(CLI::App* cmd, ReadOptions* options);

}  // namespace mb::app
