#pragma once
// `mirrorball validate`: compares what the pipeline produced (a map, a
// detection, a calibration) with the truth of a synthetic render, and
// writes the report (validate/map_validation.h, validate/fit_validation.h).

#include <string>

#include "core/image_io.h"
#include "validate/map_validation.h"

namespace mb {

struct ValidateOptions {
  std::string truth_path;  // the render's truth JSON (required)
  std::string map_path;    // a recovered map (EXR, HDR, ...); optional
  // Projection name (mapgen/projection.h MapTypeName). Empty: from the map's
  // `mirrorball:projection` attribute, else OpenEXR's envmap attribute
  // (latlong, or cube for the strip). Given: overrides the metadata.
  std::string projection;
  std::string detection_path;  // `mirrorball detect` JSON; optional
  std::string calib_path;      // calibration JSON (calibrate/calibration.h); optional
  std::string json_path;       // write the report here; empty: not written
  std::string heatmap_path;    // write the heat map here (needs map_path); PNG, JPEG, TIFF, EXR
  double max_megapixels = kDefaultMaxMegapixels;  // the map's pixel limit (ReadOptions)
  // rim band, scale, floor, ...; alpha_channel is taken from the map file's
  // channel named "A" (none: -1) and make_heatmap from heatmap_path.
  MapValidationOptions map;

  std::string ValidationError() const;
};

// Reads every input and checks it before anything is written (InputError
// naming the file and the problem: missing or unreadable files, a truth that
// does not parse or validate, a map without a known projection, a detection
// or calibration for another image size), computes, writes the heat map
// (mb::WriteImage) and the JSON report (mb::WriteTextFileAtomic) and returns
// the JSON text.
std::string RunValidate(const ValidateOptions& options);

// A short human-readable table of a RunValidate report.
std::string ValidationTableFromJson(const std::string& json_text);

}  // namespace mb
