#pragma once
// The `unwrap` command's map and calibration flags, shared by `mirrorball
// unwrap` and by the per-capture options of a batch manifest
// (pipeline/batch.h), so that both accept exactly the same names, values and
// checks. AddUnwrapFlags binds the flags to raw storage; ApplyUnwrapFlags
// turns them into the job's options after a clean parse.
//
// Not included (each caller owns them): the photos, --calib, --out,
// --threads and --quiet.

#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "app/common_options.h"
#include "pipeline/unwrap_job.h"

namespace mb::app {

struct UnwrapFlags {
  UnwrapJobOptions job;  // fields with a direct flag are bound here
  std::vector<double> rotate, up;
  std::string filter = "adaptive";
  std::string mapping = "exact";
  std::string format = "exr";
  std::string reflectance = "none";
  std::string response = "auto";
  std::string exposures;  // T1,T2,... (ParseExposures)
  bool no_align = false;
  bool no_preview = false, no_latlong = false, no_cube = false;
  CalibrateFlags calibrate;
};

void AddUnwrapFlags(CLI::App* cmd, UnwrapFlags* flags);

// Throws InputError naming the flag for values that make no sense. The
// photos, calibration and output folder are copied from flags.job.
UnwrapJobOptions ApplyUnwrapFlags(const UnwrapFlags& flags);

// The same flags given as arguments ("--latlong=512", "--no-preview"), e.g.
// a manifest's per-capture options. Throws InputError with CLI11's message
// for an unknown flag or a value of the wrong type.
UnwrapJobOptions ParseUnwrapFlags(const std::vector<std::string>& args);

}  // namespace mb::app
