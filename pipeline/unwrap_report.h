#pragma once
// report.json of the main job (`mirrorball unwrap`), as a type.
//
// ToJson() is the only writer of report.json; docs/formats/report.schema.json
// is its JSON Schema, and tests/report_schema_test.cc checks the one against
// the other (every field the type writes is in the schema with its type, and
// every field the schema requires is written). Angles are in degrees,
// positions in photo pixels (docs/conventions.md), times in seconds.

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "calibrate/calibration.h"
#include "core/outline.h"
#include "mapgen/unwrap.h"

namespace mb {

// {"center": [x, y], "axes": [semi_major, semi_minor], "angle_deg": a}.
nlohmann::json EllipseToJson(const Ellipse& ellipse);
// "finite-distance" or "orthographic".
std::string BallMappingName(BallMapping mapping);

struct UnwrapReport {
  std::string tool;  // "mirrorball <version>"

  // The photo the maps come from (a bracket: its reference frame).
  struct Photo {
    std::string file;
    int width = 0, height = 0;
    std::string format;  // OpenImageIO's name, e.g. "jpeg"
    int bits_per_sample = 0;
    bool decoded_from_srgb = false;
    int exif_orientation = 1;
    std::string icc_profile;
    std::optional<std::string> capture_time;  // EXIF "YYYY:MM:DD hh:mm:ss", local
    std::optional<double> capture_utc_offset_s;
    std::int64_t clipped_pixels = 0;  // of the ball, at the file's top code
    double clipped_fraction = 0.0;    // of the ball's pixels
    // What the reader repaired (core/image_io.h PhotoRepair) and what it cost.
    std::int64_t nonfinite_pixels_masked = 0;
    std::int64_t transparent_pixels_masked = 0;
    std::int64_t outside_data_window_pixels_masked = 0;  // OpenEXR display window
    std::int64_t negative_values_clamped = 0;
    std::int64_t map_pixels_masked = 0;  // over every map
    std::string channels_note;
    std::string note;  // a bracket: what the photo is; empty otherwise
  } photo;

  // MergedBracket::ToJson (capture/bracket.h) of a bracket.
  std::optional<nlohmann::json> bracket;

  Calibration calibration;
  std::string calibration_file;  // the --calib file, or "fitted from the photo"

  // The ball that was found and fitted (not with --calib).
  struct Detection {
    Ellipse ellipse;
    double rms_px = 0.0;
    double visible_fraction = 0.0;
    double confidence = 0.0;
    std::size_t edge_points_used = 0;
    std::size_t edge_points_rejected = 0;
  };
  std::optional<Detection> detection;

  // What the ball shows that is not the environment.
  struct Occlusions {
    Eigen::Vector3d camera_direction_in_output = Eigen::Vector3d::Zero();
    double camera_masked_within_deg = 0.0;
    std::int64_t camera_photo_pixels_masked = 0;
    std::optional<Eigen::Vector2d> camera_latlong_px;  // with a lat-long map
    std::string user_mask_file;
    std::int64_t user_mask_photo_pixels_masked = 0;
    // Where the outline was not seen, [from, to] azimuths (deg; with a fit).
    std::optional<std::vector<std::pair<double, double>>> outline_hidden_deg;
  } occlusions;

  struct Previews {
    double exposure_stops = 0.0;
    bool from_bracket = false;  // the exposure includes the reference frame's
  };
  std::optional<Previews> previews;

  struct BallImage {
    double equivalent_radius_px = 0.0;
    std::optional<Ellipse> ellipse;
  } ball_image;

  struct Resampling {
    SampleFilter filter = SampleFilter::kAdaptive;
    BallMapping mapping = BallMapping::kFiniteDistance;
    double rim_band_deg = 0.0;
    double rim_band_px = 0.0;
    double rim_band_floor_deg = 0.0;  // the --rim-band-deg asked for
    RimBandChoice rim;                // how the band was chosen
    double blind_cone_half_angle_deg = 0.0;
  } resampling;

  struct ReflectanceCorrection {
    std::string model;  // Reflectance::ToString()
    bool corrected = false;
  } reflectance;

  struct Map {
    std::string file;        // file name in the output folder
    std::string projection;  // MapTypeName
    int width = 0, height = 0;
    UnwrapStats coverage;
    std::int64_t values_clamped_to_half_max = 0;
  };
  std::vector<Map> maps;

  std::vector<std::pair<std::string, double>> timings_s;  // stage, seconds
  double total_s = 0.0;

  nlohmann::json ToJson() const;
};

}  // namespace mb
