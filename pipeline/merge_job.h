#pragma once
// `mirrorball merge`: the photos of one exposure bracket to one linear HDR
// image (capture/bracket.h), with its validity mask and a JSON report.
//
// Outputs:
// - `out_path` (.exr or .hdr): linear RGB radiance (value = linear sensor
//   value / exposure time, capture/bracket.h), float, on the reference
//   frame's pixel grid; the EXR header records the response used, the
//   reference frame and the tool version (mirrorball:*).
// - `mask_path` (optional, 8-bit single-channel PNG): 0 where the value is
//   good, 255 where the pixel is clipped in every frame (its value is a lower
//   bound), 128 where no frame has a usable sample (value 0).
// - `json_path` (optional): MergedBracket::ToJson plus the output paths.
// All or nothing (see RunMergeJob). No output may be one of the photos (status 4), and
// no two outputs may be the same file.

#include <string>
#include <vector>

#include "capture/bracket.h"
#include "core/image_io.h"

namespace mb {

struct MergeJobOptions {
  std::vector<std::string> photos;                   // the bracket, any order (required, >= 1)
  std::string out_path;                              // .exr or .hdr (required)
  std::string mask_path;                             // .png; empty = none
  std::string json_path;                             // empty = none
  std::string compression = kDefaultExrCompression;  // of an .exr (core/image_io.h)
  BracketOptions bracket;

  // Empty when valid; else what is wrong, naming the option (the options
  // only: no file is looked at but to tell whether two outputs are the same).
  std::string ValidationError() const;
  // Empty unless an output is (a link to) one of the photos.
  std::string OverwriteError() const;
};

// Mask values in the PNG (see above).
inline constexpr int kMaskPngOk = 0;
inline constexpr int kMaskPngClipped = 255;
inline constexpr int kMaskPngInvalid = 128;

// Validates the options (InputError, kExitUsage), refuses an output that is
// one of the photos and checks the output folders (kExitOutputError: missing,
// not a folder, not writable), merges (InputError naming the photo for bad
// input, kExitUsage) and writes the outputs (kExitOutputError), each to a
// temporary file renamed when complete (core/image_io.h WriteImage,
// core/file_util.h). Inside an OutputTransaction (the CLI runs every command
// in one) the outputs appear together only when the whole job succeeded, and
// a photo read cannot be overwritten even through a hard link. Returns the
// merge.
MergedBracket RunMergeJob(const MergeJobOptions& options);

}  // namespace mb
