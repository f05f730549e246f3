#pragma once
// `mirrorball convert`: a lat-long environment (OpenEXR convention) to any of
// the other maps, rotated if asked. Also how the test suite makes reference
// maps from a known environment.

#include <Eigen/Core>
#include <string>
#include <vector>

#include "core/diagnostics.h"
#include "core/image_io.h"
#include "core/map_io.h"

namespace mb {

struct ConvertOptions {
  std::string input_path;             // a lat-long EXR / HDR (any size >= 2 x 2)
  std::string out_dir;                // created if missing
  int latlong_width = 0;              // output lat-long width in px (height = width / 2); 0 = none
  int cube_size = 0;                  // cube face size in px; 0 = none
  std::string cube_layout = "strip";  // strip | hcross | vcross | faces
  int angular_size = 0;               // angular map side in px; 0 = none
  int sphere_size = 0;                // sphere map side in px; 0 = none
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();  // dir_out = R * dir_in
  MapFileFormat format = MapFileFormat::kExrHalf;
  std::string compression = kDefaultExrCompression;  // OpenEXR (core/image_io.h)
  bool preview = false;                              // also write an sRGB PNG of each map
  double preview_exposure = 0;                       // stops, for previews
  int threads = 0;                                   // 0 = all cores
  // The input's pixel limit. Its pixels are read as a photo (ReadPhoto: RGB,
  // NaN / infinite / transparent pixels masked: alpha 0 in every map that
  // samples them, negative values clamped to 0).
  ReadOptions read;
  // Where warnings go (core/diagnostics.h); nullptr: stderr.
  Diagnostics* diagnostics = nullptr;

  // Empty if usable, otherwise what is wrong (naming the option).
  std::string ValidationError() const;
};

struct ConvertResult {
  std::vector<std::string> written;  // paths, in the order written
};

// Throws InputError for bad options or input, and OutputError for outputs
// that cannot be written. Never overwrites the input.
ConvertResult RunConvert(const ConvertOptions& options);

}  // namespace mb
