#include "pipeline/unwrap_job.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <sstream>

#include <unistd.h>

#include <nlohmann/json.hpp>

#include "core/diagnostics.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/frames.h"
#include "core/image_io.h"
#include "core/outline.h"
#include "core/progress.h"
#include "core/timer.h"
#include "mapgen/cube_layout.h"
#include "mapgen/projection.h"
#include "mapgen/reflectance_correction.h"
#include "mb/version.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// Largest sizes, px: every map stays within mapgen's kMaxUnwrapMapPixels
// (16384 x 8192, about 2 GB of float RGBA).
constexpr int kMaxMapSize = 16384;     // lat-long width
constexpr int kMaxCubeFace = 4096;     // cube face (the strip is 4096 x 24576)
constexpr int kMaxDiscMapSize = 8192;  // angular and sphere maps

// 0 = not asked for; the smallest map a projection can have is 2 px (a
// lat-long of width 4: its height is width / 2).
std::string SizeError(const char* option, int value, int min_px, int max_px) {
  if (value == 0 || (value >= min_px && value <= max_px)) return "";
  return std::string(option) + " must be between " + std::to_string(min_px) + " and " +
         std::to_string(max_px) + " px (got " + std::to_string(value) + ")";
}

// Fails early, before any work, if nothing can be written in the folder.
void CheckWritable(const std::string& dir) {
  const fs::path probe = fs::path(dir) / (".mirrorball_write_test_" + std::to_string(getpid()));
  bool ok;
  {
    std::ofstream out(probe);
    ok = out && (out << "x") && out.flush();
  }
  std::error_code ec;
  fs::remove(probe, ec);
  if (!ok) throw OutputError(dir + ": cannot write in the output folder");
}

// The file stems of the cube map in a layout ("faces": one file per face, in
// CubeFace order).
constexpr const char* kCubeFaceNames[6] = {"px", "nx", "py", "ny", "pz", "nz"};
std::vector<std::string> CubeStems(const std::string& layout) {
  if (layout == "strip") return {"cube"};
  if (layout == "hcross") return {"cube_hcross"};
  if (layout == "vcross") return {"cube_vcross"};
  std::vector<std::string> stems;
  for (const char* face : kCubeFaceNames) stems.push_back(std::string("cube_") + face);
  return stems;
}

}  // namespace

std::vector<std::string> UnwrapJobOutputs(const UnwrapJobOptions& o) {
  std::vector<std::string> stems;
  if (o.latlong) stems.push_back("latlong");
  if (o.cube) {
    for (const std::string& stem : CubeStems(o.cube_layout)) stems.push_back(stem);
  }
  if (o.angular_size > 0) stems.push_back("angular");
  if (o.sphere_size > 0) stems.push_back("sphere");
  const fs::path dir(o.out_dir);
  std::vector<std::string> out;
  for (const std::string& stem : stems) {
    out.push_back((dir / (stem + MapFileExtension(o.format))).string());
    if (o.preview) out.push_back((dir / (stem + "_preview.png")).string());
  }
  if (o.calib_path.empty()) out.push_back((dir / "overlay.png").string());
  out.push_back((dir / "report.json").string());
  return out;
}

namespace {

// Refuses, before any work, a run that would write over one of its inputs
// (a mask painted on the last run's overlay.png, a calibration kept as the
// output folder's report.json).
void CheckOutputsAreNotInputs(const UnwrapJobOptions& o) {
  std::vector<std::pair<std::string, std::string>> inputs;  // (path, option)
  for (const std::string& p : o.photos) inputs.emplace_back(p, "a photo");
  if (!o.calib_path.empty()) inputs.emplace_back(o.calib_path, "--calib");
  if (!o.mask_path.empty()) inputs.emplace_back(o.mask_path, "--mask");
  std::error_code ec;
  for (const std::string& out : UnwrapJobOutputs(o)) {
    if (!fs::exists(out, ec)) continue;
    for (const auto& [in, what] : inputs) {
      if (fs::equivalent(out, in, ec)) {
        throw OutputError(out + ": refusing to overwrite an input of this command (" + what + " " +
                          in + "); choose another --out or move the input");
      }
    }
  }
}

json StatsJson(const UnwrapStats& s) {
  return {{"valid_fraction", s.valid_fraction},
          {"rim_band_fraction", s.rim_band_fraction},
          {"blind_cone_fraction", s.blind_cone_fraction},
          {"outside_photo_fraction", s.outside_photo_fraction},
          {"masked_fraction", s.masked_fraction},
          {"clipped_fraction", s.clipped_fraction},
          {"rim_band_px", s.rim_band_px},
          {"max_supersample_used", s.max_supersample_used}};
}

struct ClippedOnBall {
  std::int64_t pixels = 0;       // with a colour channel at the top code
  std::int64_t ball_pixels = 0;  // inside the outline
  double Fraction() const { return ball_pixels > 0 ? double(pixels) / ball_pixels : 0.0; }
};

// The pixels inside the outline whose value is the file's top code (1 after
// decoding, for 8- and 16-bit files) in some colour channel.
ClippedOnBall CountClippedOnBall(const Image& photo, const Ellipse& e) {
  constexpr float kTop = 1.0f - 1e-6f;
  ClippedOnBall c;
  const double a = e.semi_major_px, b = e.semi_minor_px;
  const double t = e.angle_deg * M_PI / 180.0;
  const double ct = std::cos(t), st = std::sin(t);
  const int x0 = std::max(0, static_cast<int>(std::floor(e.center_px.x() - a)));
  const int x1 = std::min(photo.width - 1, static_cast<int>(std::ceil(e.center_px.x() + a)));
  const int y0 = std::max(0, static_cast<int>(std::floor(e.center_px.y() - a)));
  const int y1 = std::min(photo.height - 1, static_cast<int>(std::ceil(e.center_px.y() + a)));
  const int colour = std::min(photo.channels, 3);
  for (int y = y0; y <= y1; ++y) {
    for (int x = x0; x <= x1; ++x) {
      const double dx = x - e.center_px.x(), dy = y - e.center_px.y();
      const double u = (ct * dx + st * dy) / a, v = (-st * dx + ct * dy) / b;
      if (u * u + v * v > 1.0) continue;
      ++c.ball_pixels;
      const float* p = photo.pixels.data() + photo.index(x, y);
      for (int k = 0; k < colour; ++k) {
        if (p[k] >= kTop) {
          ++c.pixels;
          break;
        }
      }
    }
  }
  return c;
}

// The pixels inside the outline whose mask value is `value`.
ClippedOnBall CountMaskedOnBall(const std::vector<std::uint8_t>& mask, int width, int height,
                                const Ellipse& e, std::uint8_t value) {
  ClippedOnBall c;
  const double a = e.semi_major_px, b = e.semi_minor_px;
  const double t = e.angle_deg * M_PI / 180.0;
  const double ct = std::cos(t), st = std::sin(t);
  const int x0 = std::max(0, static_cast<int>(std::floor(e.center_px.x() - a)));
  const int x1 = std::min(width - 1, static_cast<int>(std::ceil(e.center_px.x() + a)));
  const int y0 = std::max(0, static_cast<int>(std::floor(e.center_px.y() - a)));
  const int y1 = std::min(height - 1, static_cast<int>(std::ceil(e.center_px.y() + a)));
  for (int y = y0; y <= y1; ++y) {
    for (int x = x0; x <= x1; ++x) {
      const double dx = x - e.center_px.x(), dy = y - e.center_px.y();
      const double u = (ct * dx + st * dy) / a, v = (-st * dx + ct * dy) / b;
      if (u * u + v * v > 1.0) continue;
      ++c.ball_pixels;
      if (mask[static_cast<size_t>(y) * width + x] == value) ++c.pixels;
    }
  }
  return c;
}

std::string ShortestExposureName(const MergedBracket& m) {
  const auto it = std::min_element(m.frames.begin(), m.frames.end(),
                                   [](const BracketFrameInfo& a, const BracketFrameInfo& b) {
                                     return a.exposure_s < b.exposure_s;
                                   });
  return it == m.frames.end() ? "" : it->path;
}

std::string Percent(double fraction) {
  std::ostringstream os;
  os.precision(fraction < 0.001 ? 2 : 3);
  os << 100.0 * fraction << " %";
  return os.str();
}

// How one photo is read: `--response linear` / `srgb` say how an 8- or
// 16-bit file is encoded (auto: as its metadata says).
ReadOptions SinglePhotoReadOptions(const UnwrapJobOptions& options) {
  ReadOptions read = options.read;
  if (options.bracket.response == ResponseMethod::kLinear) {
    read.integer_encoding = IntegerEncoding::kLinear;
  } else if (options.bracket.response == ResponseMethod::kSrgb) {
    read.integer_encoding = IntegerEncoding::kSrgb;
  }
  return read;
}

// Merges the bracket, aligned on the ball: the hint when given, else the ball
// found in the reference frame (the middle exposure), else the whole frame.
// The reference frame's metadata (EXIF focal length) goes to *metadata.
MergedBracket MergeBracketOnBall(const UnwrapJobOptions& options, ImageMetadata* metadata,
                                 StageTimes* times) {
  BracketOptions bracket = options.bracket;
  bracket.max_megapixels = options.read.max_megapixels;
  Clock::time_point t = Clock::now();
  // The reference frame is the middle exposure (as in MergeBracket); a time
  // missing here is reported by MergeBracket.
  std::vector<std::pair<double, int>> by_time;
  for (size_t i = 0; i < options.photos.size(); ++i) {
    double time_s = 0.0;
    if (!bracket.exposures_s.empty()) {
      time_s = bracket.exposures_s[i];
    } else {
      int w = 0, h = 0, c = 0;
      time_s = ReadImageMetadata(options.photos[i], &w, &h, &c).exposure_time_s.value_or(0.0);
    }
    by_time.emplace_back(time_s, static_cast<int>(i));
  }
  std::sort(by_time.begin(), by_time.end());
  const int reference = by_time[by_time.size() / 2].second;
  const auto& hint = options.calibrate.detect.hint;
  if (bracket.align && !bracket.align_region && hint) {
    bracket.align_region =
        Eigen::Vector3d(hint->center_px.x(), hint->center_px.y(), 1.1 * hint->radius_px);
  }
  const LoadedImage ref = ReadPhoto(options.photos[reference], options.read);
  *metadata = ref.metadata;
  times->Add("read", t);
  if (bracket.align && !bracket.align_region) {
    t = Clock::now();
    DetectOptions detect = options.calibrate.detect;
    detect.max_balls = 1;
    const DetectResult found = DetectBalls(ref.image, detect);
    if (!found.balls.empty()) {
      const DetectedBall& b = found.balls[0];
      bracket.align_region = Eigen::Vector3d(b.ellipse.center_px.x(), b.ellipse.center_px.y(),
                                             1.1 * b.ellipse.semi_major_px);
    }
    times->Add("align_detect", t);
  }
  t = Clock::now();
  MergedBracket merged = MergeBracket(options.photos, bracket);
  times->Add("merge", t);
  return merged;
}

}  // namespace

// Where the outline was not seen (the stand, the frame edge, an occluder):
// the gaps of at least kMinGapDeg between the azimuths of the edge points
// used by the fit, as [from, to] in degrees around the ellipse centre (0 =
// +x, increasing towards +y, i.e. clockwise on screen).
json HiddenOutlineSectors(const DetectedBall& d) {
  constexpr double kMinGapDeg = 10.0;
  std::vector<double> az;
  for (const Eigen::Vector2d& p : d.edge_points_px) {
    const Eigen::Vector2d v = p - d.ellipse.center_px;
    double a = std::atan2(v.y(), v.x()) * 180.0 / M_PI;
    if (a < 0) a += 360.0;
    az.push_back(a);
  }
  json sectors = json::array();
  if (az.empty()) return sectors;
  std::sort(az.begin(), az.end());
  for (size_t i = 0; i < az.size(); ++i) {
    const double from = az[i];
    const double to = i + 1 < az.size() ? az[i + 1] : az[0] + 360.0;
    if (to - from >= kMinGapDeg) sectors.push_back({from, to >= 360.0 ? to - 360.0 : to});
  }
  return sectors;
}

std::string UnwrapJobOptions::ValidationError() const {
  if (photos.empty()) return "no photo given";
  if (!bracket.exposures_s.empty() && bracket.exposures_s.size() != photos.size()) {
    return "--exposures gives " + std::to_string(bracket.exposures_s.size()) +
           " exposure times for " + std::to_string(photos.size()) + " photos";
  }
  if (photos.size() > 1) {
    const std::string e = bracket.ValidationError();
    if (!e.empty()) return e;
  } else {
    // One photo is no bracket: what would change the result must not be
    // silently ignored (--response linear / srgb say how it is encoded).
    if (!bracket.exposures_s.empty()) {
      return "--exposures is for a bracket (several photos); one photo's maps are in its own "
             "linear units";
    }
    if (bracket.response == ResponseMethod::kDebevec ||
        bracket.response == ResponseMethod::kRobertson) {
      return "--response " + ResponseMethodName(bracket.response) +
             " recovers a camera curve from a bracket (several photos); for one photo give "
             "--response linear or srgb";
    }
  }
  if (calib_path.empty()) {
    const std::string e = calibrate.ValidationError();
    if (!e.empty()) return e;
  } else {
    // The calibration gives the camera and the ball: options for finding
    // and fitting them would be silently ignored.
    const IntrinsicsOptions& in = calibrate.intrinsics;
    std::vector<std::string> unused;
    if (in.focal_px) unused.push_back("--focal-px");
    if (in.focal_mm) unused.push_back("--focal-mm");
    if (in.sensor_width_mm) unused.push_back("--sensor-mm");
    if (in.fov_deg) unused.push_back("--fov-deg");
    if (in.principal_px) unused.push_back("--principal");
    if (in.distortion) unused.push_back("--distortion");
    if (!in.camera_file.empty()) unused.push_back("--camera");
    if (calibrate.model != ModelChoice::kAuto) unused.push_back("--model");
    // (A bracket's frames are aligned on the hint's disc: used then.)
    if (calibrate.detect.hint && photos.size() == 1) unused.push_back("--hint");
    if (calibrate.ball_radius_mm) unused.push_back("--ball-radius-mm");
    if (!unused.empty()) {
      std::string names;
      for (const std::string& n : unused) names += (names.empty() ? "" : ", ") + n;
      return "--calib gives the camera and the ball; " + names +
             (unused.size() == 1 ? " is" : " are") +
             " for finding and fitting them and would be ignored (calibrate again with " +
             (unused.size() == 1 ? "it" : "them") + ", or leave out --calib)";
    }
  }
  if (out_dir.empty()) return "no output folder given (--out)";
  for (const std::string& e : {SizeError("--latlong", latlong_width, 4, kMaxMapSize),
                               SizeError("--cube", cube_size, 2, kMaxCubeFace),
                               SizeError("--angular", angular_size, 2, kMaxDiscMapSize),
                               SizeError("--spheremap", sphere_size, 2, kMaxDiscMapSize)}) {
    if (!e.empty()) return e;
  }
  if (latlong_width % 2 != 0) return "--latlong width must be even (the height is width / 2)";
  if (cube_layout != "strip" && cube_layout != "hcross" && cube_layout != "vcross" &&
      cube_layout != "faces") {
    return "--cube-layout must be strip, hcross, vcross or faces (got '" + cube_layout + "')";
  }
  if (!latlong && !cube && angular_size == 0 && sphere_size == 0) return "no map requested";
  if (!std::isfinite(preview_exposure)) return "--preview-exposure must be a number of stops";
  if (const std::string e = ExrCompressionError("--compression", compression); !e.empty()) return e;
  if (!(mask_camera_deg >= 0.0 && mask_camera_deg <= 90.0)) {
    return "--mask-camera must be an angle in degrees from 0 to 90";
  }
  return unwrap.ValidationError();
}

UnwrapJobResult RunUnwrapJob(const UnwrapJobOptions& options) {
  const Clock::time_point start = Clock::now();
  Diagnostics& diag = DiagnosticsOrDefault(options.diagnostics);
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  CheckOutputsAreNotInputs(options);
  if (options.format == MapFileFormat::kHdr) {
    diag.Warn(
        "--format hdr: Radiance HDR holds RGB only; the maps' alpha (where the ball shows a "
        "direction), the other channels and the mirrorball:* header are left out (validate "
        "needs --projection)");
  }
  const bool is_bracket = options.photos.size() > 1;
  const int map_count = (options.latlong ? 1 : 0) + (options.cube ? 1 : 0) +
                        (options.angular_size > 0 ? 1 : 0) + (options.sphere_size > 0 ? 1 : 0);
  Progress progress("unwrap", 2 + map_count, StderrIsTerminal() && !options.quiet);
  int steps_done = 0;
  StageTimes times;

  // Everything that can be wrong with the inputs is checked before anything
  // is written.
  Clock::time_point t = Clock::now();
  LoadedImage photo;
  std::optional<MergedBracket> merged;
  if (!is_bracket) {
    progress.Step(steps_done, "reading " + fs::path(options.photos[0]).filename().string());
    photo = ReadPhoto(options.photos[0], SinglePhotoReadOptions(options));
    times.Add("read", t);
    if (photo.metadata.is_float_file && options.bracket.response == ResponseMethod::kSrgb) {
      throw InputError(options.photos[0] +
                       ": --response srgb: the file holds floating-point values, which are "
                       "linear (give --response linear or leave it out)");
    }
    const std::string repaired = photo.repair.Summary(options.photos[0]);
    if (!repaired.empty()) diag.Warn(repaired);
  } else {
    progress.Step(steps_done, "merging " + std::to_string(options.photos.size()) + " exposures");
    merged = MergeBracketOnBall(options, &photo.metadata, &times);
    photo.image = merged->radiance;
    if (!options.quiet) {
      for (const std::string& w : merged->warnings) {
        // Said below of the ball's pixels, which the maps are made of.
        if (w == merged->clipped_warning) continue;
        diag.Warn(w);
      }
    }
  }
  // The photo the calibration is matched to: the single photo, or the
  // bracket's reference frame (the merge is on its pixel grid).
  const std::string& photo_path =
      is_bracket ? options.photos[merged->reference_index] : options.photos[0];
  if (const std::string icc = IccProfileNote(photo_path, photo.metadata);
      !icc.empty() && !options.quiet) {
    diag.Warn(icc);
  }
  ++steps_done;
  Calibration calib;
  std::optional<PhotoCalibration> fitted;
  progress.Step(steps_done, options.calib_path.empty() ? "finding and fitting the ball"
                                                       : "reading the calibration");
  if (!options.calib_path.empty()) {
    calib = ReadCalibrationFile(options.calib_path);
  } else {
    t = Clock::now();
    ExifFocal exif;
    exif.focal_mm = photo.metadata.focal_length_mm;
    exif.focal_35mm = photo.metadata.focal_length_35mm;
    exif.crop = photo.metadata.crop;
    fitted = CalibratePhoto(photo.image, is_bracket ? "the merged bracket" : photo_path, exif,
                            options.calibrate);
    calib = fitted->calibration;
    times.Add("detect_and_fit", t);
    const std::string assumed = AssumedFocalWarning(photo_path, calib, options.calibrate);
    if (!options.quiet && !assumed.empty()) diag.Warn(assumed);
  }
  ++steps_done;
  if (calib.camera.width() != photo.image.width || calib.camera.height() != photo.image.height) {
    throw InputError((options.calib_path.empty() ? photo_path : options.calib_path) +
                     ": the calibration is for " + std::to_string(calib.camera.width()) + " x " +
                     std::to_string(calib.camera.height()) + " photos, but " + photo_path + " is " +
                     std::to_string(photo.image.width) + " x " +
                     std::to_string(photo.image.height));
  }
  const BallCalibration& ball_calib =
      BallForPhoto(calib, photo_path, options.calib_path.empty() ? photo_path : options.calib_path);
  const MirrorBall ball = ball_calib.ball();
  const auto ellipse = OutlineEllipse(calib.camera, ball);
  const double radius_px = ellipse ? ellipse->EquivalentRadius() : 0.5 * photo.image.width;
  if (options.unwrap.mapping == BallMapping::kOrthographic && !ellipse) {
    throw InputError("the orthographic mapping needs a ball whose outline is an ellipse");
  }
  // One 8- or 16-bit photo: pixels of the ball at the file's top code are
  // clipped, and the light there (the sun, lamps) is lower in the maps than in
  // the scene. Said, so that nobody relights with a sun that lost its energy.
  ClippedOnBall clipped;
  if (!is_bracket && !photo.metadata.is_float_file && ellipse) {
    clipped = CountClippedOnBall(photo.image, *ellipse);
    if (clipped.pixels > 0 && !options.quiet) {
      diag.Warn(photo_path + ": " + std::to_string(clipped.pixels) + " pixels of the ball (" +
                Percent(clipped.Fraction()) +
                ") are at the file's maximum (clipped): the light there, a sun or a lamp, is "
                "lower in the maps than in the scene; a bracket of exposures records it");
    }
  }
  // A bracket: pixels of the ball clipped in every frame, the shortest
  // included (the merge's mask), are lower bounds, as a single photo's
  // clipped pixels are.
  if (is_bracket && ellipse) {
    clipped = CountMaskedOnBall(merged->mask, photo.image.width, photo.image.height, *ellipse,
                                kMaskClipped);
    if (clipped.pixels > 0 && !options.quiet) {
      diag.Warn(std::to_string(clipped.pixels) + " pixels of the ball (" +
                Percent(clipped.Fraction()) +
                ") are clipped in every frame of the bracket, the shortest exposure (" +
                ShortestExposureName(*merged) +
                ") included: the light there, a sun or a lamp, is lower in the maps than in the "
                "scene; a shorter exposure records it");
    }
  }

  int latlong_width = options.latlong_width;
  if (latlong_width == 0) {
    latlong_width = 2 * static_cast<int>(std::lround(1.25 * radius_px));
    latlong_width = std::clamp(latlong_width, 64, kMaxMapSize);
  }
  const int cube_size =
      options.cube_size ? options.cube_size : std::clamp(latlong_width / 4, 16, kMaxCubeFace);

  // The rim band: at least --rim-band-deg, widened to the ball's outermost
  // pixel and to where the fit's uncertainty predicts errors above 0.25 deg
  // (mapgen/unwrap.h RimBandFromFit).
  UnwrapOptions unwrap = options.unwrap;
  // Pixels that hold no data (NaN, Inf, transparent: core/image_io.h
  // PhotoRepair) get no weight in the maps (mapgen/unwrap.h photo mask).
  std::vector<std::uint8_t> photo_mask;
  if (!photo.repair.invalid_mask.empty()) {
    const Image& m = photo.repair.invalid_mask;
    photo_mask.assign(static_cast<size_t>(m.width) * m.height, kPhotoMaskOk);
    for (int y = 0; y < m.height; ++y) {
      for (int x = 0; x < m.width; ++x) {
        if (m.at(x, y, 0) > 0.0f)
          photo_mask[static_cast<size_t>(y) * m.width + x] = kPhotoMaskInvalid;
      }
    }
    unwrap.photo_mask = &photo_mask;
  }
  if (merged) {  // clipped in every exposure (a lower bound), or no usable sample
    photo_mask = merged->mask;
    unwrap.photo_mask = &photo_mask;
  }
  const size_t num_photo_pixels = static_cast<size_t>(photo.image.width) * photo.image.height;
  auto mask_pixel = [&](size_t i) {
    if (photo_mask.empty()) photo_mask.assign(num_photo_pixels, kPhotoMaskOk);
    const bool was_ok = photo_mask[i] != kPhotoMaskInvalid;
    photo_mask[i] = kPhotoMaskInvalid;
    unwrap.photo_mask = &photo_mask;
    return was_ok;
  };
  // The user's mask (the stand, the photographer, anything not wanted).
  std::int64_t user_masked_pixels = 0;
  if (!options.mask_path.empty()) {
    const LoadedImage m = ReadImage(options.mask_path, options.read);
    if (m.image.width != photo.image.width || m.image.height != photo.image.height) {
      throw InputError(options.mask_path + ": the mask is " + std::to_string(m.image.width) +
                       " x " + std::to_string(m.image.height) + ", but " + photo_path + " is " +
                       std::to_string(photo.image.width) + " x " +
                       std::to_string(photo.image.height));
    }
    for (int y = 0; y < m.image.height; ++y) {
      for (int x = 0; x < m.image.width; ++x) {
        const float v = m.image.at(x, y, 0);
        if (v > 0.5f) user_masked_pixels += mask_pixel(static_cast<size_t>(y) * m.image.width + x);
      }
    }
  }
  // The camera and the photographer: the photo pixels whose reflection lies
  // within mask_camera_deg of the direction back to the camera. They sit
  // around the ball's image centre, inside the image of the incidence angle
  // theta = mask_camera_deg / 2 (alpha = 2 theta - beta, beta >= 0) plus a
  // margin; only that box is visited.
  std::int64_t camera_masked_pixels = 0;
  const Eigen::Vector3d to_camera_in_cam = -ball.axis_in_cam();
  if (options.mask_camera_deg > 0.0 && ellipse) {
    const double cos_limit = std::cos(options.mask_camera_deg * M_PI / 180.0);
    const double reach_px =
        radius_px * std::min(1.0, std::sin(0.5 * options.mask_camera_deg * M_PI / 180.0 +
                                           ball.angular_radius_rad())) +
        2.0;
    Eigen::Vector2d centre_px;
    if (!calib.camera.PixelFromRay(ball.axis_in_cam(), &centre_px)) centre_px = ellipse->center_px;
    const int x0 = std::max(0, static_cast<int>(std::floor(centre_px.x() - reach_px)));
    const int x1 =
        std::min(photo.image.width - 1, static_cast<int>(std::ceil(centre_px.x() + reach_px)));
    const int y0 = std::max(0, static_cast<int>(std::floor(centre_px.y() - reach_px)));
    const int y1 =
        std::min(photo.image.height - 1, static_cast<int>(std::ceil(centre_px.y() + reach_px)));
    for (int y = y0; y <= y1; ++y) {
      for (int x = x0; x <= x1; ++x) {
        Eigen::Vector3d ray;
        if (!calib.camera.RayFromPixel(Eigen::Vector2d(x, y), &ray)) continue;
        const MirrorBall::RayHit hit = ball.ReflectRay(ray);
        if (!hit.hits_ball || hit.dir_in_cam.dot(to_camera_in_cam) < cos_limit) continue;
        camera_masked_pixels += mask_pixel(static_cast<size_t>(y) * photo.image.width + x);
      }
    }
  }
  RimBandChoice rim;
  rim.band_deg = unwrap.rim_band_deg;
  rim.reason = "the orthographic mapping has no rim band";
  if (unwrap.mapping == BallMapping::kFiniteDistance) {
    RimBandRule rule;
    rule.floor_deg = unwrap.rim_band_deg;
    rim = RimBandFromFit(calib.camera, ball, ball_calib.axis_sigma_deg, ball_calib.eps_sigma_rel,
                         rule);
    unwrap.rim_band_deg = rim.band_deg;
  }

  std::error_code ec;
  // Missing folders are made; if the run fails they are removed again (by
  // the transaction the CLI runs it in, else by `cleanup` below).
  const std::vector<std::string> made_folders = MakeOutputFolder(options.out_dir);
  CheckWritable(options.out_dir);
  std::vector<fs::path> inputs_abs;
  for (const std::string& p : options.photos) inputs_abs.push_back(fs::weakly_canonical(p, ec));
  if (!options.mask_path.empty()) inputs_abs.push_back(fs::weakly_canonical(options.mask_path, ec));

  MapWriteOptions write;
  write.format = options.format;
  write.compression = options.compression;
  {
    std::ostringstream os;
    os.precision(17);
    const auto& a = ball_calib.axis_in_cam;
    os << a.x() << "," << a.y() << "," << a.z();
    write.attributes["mirrorball:ball_axis_in_cam"] = os.str();
    os.str("");
    os << ball_calib.eps;
    write.attributes["mirrorball:ball_eps"] = os.str();
    os.str("");
    const auto d = calib.camera.distortion();
    os << calib.camera.fx() << "," << calib.camera.fy() << "," << calib.camera.cx() << ","
       << calib.camera.cy() << "," << d[0] << "," << d[1] << "," << d[2] << "," << d[3] << ","
       << d[4];
    write.attributes["mirrorball:camera_fx_fy_cx_cy_k1_k2_p1_p2_k3"] = os.str();
    os.str("");
    // The output frame: dir_in_output = output_from_world * dir_in_world.
    const Eigen::Matrix3d& r = unwrap.rotation;
    for (int i = 0; i < 9; ++i) os << (i ? "," : "") << r(i / 3, i % 3);
    write.attributes["mirrorball:output_from_world"] = os.str();
    os.str("");
    os << unwrap.rim_band_deg;
    write.attributes["mirrorball:rim_band_deg"] = os.str();
  }
  write.attributes["mirrorball:model"] = calib.model_chosen;
  write.attributes["mirrorball:filter"] = SampleFilterName(options.unwrap.filter);
  write.attributes["mirrorball:mapping"] =
      options.unwrap.mapping == BallMapping::kFiniteDistance ? "finite-distance" : "orthographic";
  {
    std::string sources;
    for (const std::string& p : options.photos) {
      sources += (sources.empty() ? "" : ",") + fs::path(p).filename().string();
    }
    write.attributes["mirrorball:source_photo"] = sources;
  }
  write.attributes["mirrorball:reflectance"] = options.reflectance.ToString();
  // When the photo (a bracket's reference frame) was taken: OpenEXR's
  // capDate and utcOffset (UTC minus local time). Without it OIIO writes the
  // time of writing.
  if (!photo.metadata.capture_time.empty()) {
    write.attributes["DateTime"] = photo.metadata.capture_time;
    if (photo.metadata.capture_utc_offset_s) {
      write.float_attributes["utcOffset"] =
          static_cast<float>(-*photo.metadata.capture_utc_offset_s);
    }
  }
  // The ball whose incidence angles the reflectance correction uses: the
  // mapping's own (eps = 0 for the orthographic mapping).
  const MirrorBall mapping_ball = options.unwrap.mapping == BallMapping::kFiniteDistance
                                      ? ball
                                      : MirrorBall(ball.axis_in_cam(), 0.0);
  const std::string ext = MapFileExtension(options.format);

  // A bracket's maps are in linear sensor value per second: at its reference
  // frame's exposure, previews look like that photo (--preview-exposure
  // adds to it); any real shutter time would leave them white at 0 stops.
  double preview_stops = options.preview_exposure;
  if (merged) {
    const double exposure = merged->frames[merged->reference_index].exposure_s;
    if (exposure > 0.0 && std::isfinite(exposure)) preview_stops += std::log2(exposure);
  }

  UnwrapJobResult result;
  // Nothing partial: if anything below throws, the files written so far go.
  // Inside a transaction they are only staged (a previous run's files of the
  // same names are still in place) and the transaction removes them and the
  // folders made; without one they were renamed into place and go here.
  struct RemoveOnFailure {
    const std::vector<std::string>& files;
    const std::vector<std::string>& folders;  // made by this run, outermost first
    bool done = false;
    ~RemoveOnFailure() {
      if (done || InOutputTransaction()) return;
      std::error_code ignored;
      for (const std::string& f : files) fs::remove(f, ignored);
      for (auto it = folders.rbegin(); it != folders.rend(); ++it) fs::remove(*it, ignored);
    }
  } cleanup{result.written, made_folders};
  json maps = json::array();
  std::int64_t masked_map_pixels = 0;
  auto emit = [&](const std::string& stem, const Image& map, MapType type,
                  const UnwrapStats& stats) {
    t = Clock::now();
    const fs::path path = fs::path(options.out_dir) / (stem + ext);
    const fs::path path_abs = fs::weakly_canonical(path, ec);
    if (std::find(inputs_abs.begin(), inputs_abs.end(), path_abs) != inputs_abs.end()) {
      throw OutputError(path.string() + ": refusing to overwrite the input");
    }
    write.channel_names = stats.channel_names;
    // The density D (photo pixels per steradian, often above 1e5) is stored
    // as float in a half map; the other channels are clamped to kHalfMax.
    write.float_channels.clear();
    std::vector<bool> stored_half(map.channels, true);
    for (int c = 0; c < map.channels && c < static_cast<int>(stats.channel_names.size()); ++c) {
      if (stats.channel_names[c] == "D") {
        write.float_channels.push_back("D");
        stored_half[c] = false;
      }
    }
    std::int64_t clamped = 0;
    if (options.format == MapFileFormat::kExrHalf) {
      for (size_t i = 0; i < map.pixels.size(); ++i) {
        clamped += stored_half[i % map.channels] && map.pixels[i] > kHalfMax ? 1 : 0;
      }
      if (clamped > 0 && !options.quiet) {
        std::ostringstream os;
        os << path.string() << ": " << clamped << " values above " << kHalfMax
           << " (the largest half float) are stored as that: give --format exr-float to keep "
              "them";
        diag.Warn(os.str());
      }
    }
    WriteMap(path.string(), map, type, write);
    result.written.push_back(path.string());
    if (options.preview) {
      const fs::path preview = fs::path(options.out_dir) / (stem + "_preview.png");
      WritePreview(preview.string(), map, preview_stops);
      result.written.push_back(preview.string());
    }
    times.Add("write", t);
    maps.push_back({{"file", path.filename().string()},
                    {"projection", MapTypeName(type)},
                    {"width", map.width},
                    {"height", map.height},
                    {"coverage", StatsJson(stats)},
                    {"values_clamped_to_half_max", clamped}});
    if (!options.quiet && !progress.enabled()) diag.Note("wrote " + path.string());
  };
  auto unwrap_to = [&](const MapProjection& proj, UnwrapStats* stats) {
    progress.Step(steps_done++, proj.name() + " map");
    t = Clock::now();
    Image map = UnwrapBall(photo.image, calib.camera, ball, proj, unwrap, stats);
    masked_map_pixels +=
        static_cast<std::int64_t>(std::llround(stats->masked_fraction * map.width * map.height));
    times.Add("resample", t);
    if (options.reflectance.model != Reflectance::Model::kNone) {
      t = Clock::now();
      CorrectReflectance(proj, unwrap.rotation, mapping_ball, options.reflectance, &map);
      times.Add("reflectance", t);
    }
    return map;
  };

  UnwrapStats latlong_stats;
  if (options.latlong) {
    const LatLongProjection proj(latlong_width, latlong_width / 2);
    const Image map = unwrap_to(proj, &latlong_stats);
    emit("latlong", map, MapType::kLatLong, latlong_stats);
  }
  if (options.cube) {
    UnwrapStats stats;
    const CubeProjection strip_proj(cube_size, CubeLayout::kStrip);
    const Image strip = unwrap_to(strip_proj, &stats);
    const std::vector<std::string> stems = CubeStems(options.cube_layout);
    if (options.cube_layout == "strip") {
      emit(stems[0], strip, MapType::kCube, stats);
    } else if (options.cube_layout == "hcross") {
      emit(stems[0], ConvertCubeLayout(strip, CubeLayout::kStrip, CubeLayout::kHorizontalCross),
           MapType::kCubeHorizontalCross, stats);
    } else if (options.cube_layout == "vcross") {
      emit(stems[0], ConvertCubeLayout(strip, CubeLayout::kStrip, CubeLayout::kVerticalCross),
           MapType::kCubeVerticalCross, stats);
    } else {
      const auto faces = CubeFacesFromStrip(strip);
      for (int f = 0; f < 6; ++f) {
        write.attributes["mirrorball:cube_face"] = kCubeFaceNames[f];
        emit(stems[f], faces[f], MapType::kCube, stats);
      }
      write.attributes.erase("mirrorball:cube_face");
    }
  }
  if (options.angular_size > 0) {
    UnwrapStats stats;
    const AngularProjection proj(options.angular_size);
    emit("angular", unwrap_to(proj, &stats), MapType::kAngular, stats);
  }
  if (options.sphere_size > 0) {
    UnwrapStats stats;
    const SphereProjection proj(options.sphere_size);
    emit("sphere", unwrap_to(proj, &stats), MapType::kSphere, stats);
  }

  json report;
  report["tool"] = std::string("mirrorball ") + kVersion;
  report["photo"] = {
      {"file", photo_path},
      {"width", photo.image.width},
      {"height", photo.image.height},
      {"format", photo.metadata.file_format},
      {"bits_per_sample", photo.metadata.bits_per_sample},
      {"decoded_from_srgb",
       !is_bracket && IsSrgbEncoded(photo.metadata, SinglePhotoReadOptions(options))},
      {"exif_orientation", photo.metadata.orientation},
      {"icc_profile", photo.metadata.icc_profile},
      {"capture_time",
       photo.metadata.capture_time.empty() ? json(nullptr) : json(photo.metadata.capture_time)},
      {"capture_utc_offset_s", photo.metadata.capture_utc_offset_s
                                   ? json(*photo.metadata.capture_utc_offset_s)
                                   : json(nullptr)},
      {"clipped_on_ball", {{"pixels", clipped.pixels}, {"fraction", clipped.Fraction()}}},
      {"repair",
       {{"nonfinite_pixels_masked", photo.repair.nonfinite_pixels},
        {"transparent_pixels_masked", photo.repair.transparent_pixels},
        {"negative_values_clamped", photo.repair.negative_values},
        {"map_pixels_masked", masked_map_pixels},
        {"channels", photo.repair.channels_note}}}};
  if (merged) {
    report["photo"]["note"] = "the reference frame of the bracket; the maps come from the merge";
    report["bracket"] = merged->ToJson();
  }
  report["calibration"] = json::parse(CalibrationToJson(calib));
  report["calibration"]["file"] =
      options.calib_path.empty() ? "fitted from the photo" : options.calib_path;
  if (fitted) {
    const DetectedBall& d = fitted->detection;
    report["detection"] = {{"ellipse",
                            {{"center", {d.ellipse.center_px.x(), d.ellipse.center_px.y()}},
                             {"axes", {d.ellipse.semi_major_px, d.ellipse.semi_minor_px}},
                             {"angle_deg", d.ellipse.angle_deg}}},
                           {"rms_px", d.rms_px},
                           {"visible_fraction", d.visible_fraction},
                           {"confidence", d.confidence},
                           {"edge_points_used", d.edge_points_px.size()},
                           {"edge_points_rejected", d.rejected_points_px.size()}};
    t = Clock::now();
    const fs::path overlay = fs::path(options.out_dir) / "overlay.png";
    DetectResult one;
    one.image_width = photo.image.width;
    one.image_height = photo.image.height;
    one.balls.push_back(d);
    WritePreview(overlay.string(), DrawDetectOverlay(photo.image, one), 0.0);
    result.written.push_back(overlay.string());
    times.Add("overlay", t);
  }
  {
    // What the ball shows that is not the environment.
    const Eigen::Vector3d to_camera_out = unwrap.rotation * WorldFromCam() * to_camera_in_cam;
    json camera = {
        {"direction_in_output", {to_camera_out.x(), to_camera_out.y(), to_camera_out.z()}},
        {"note", "the camera and the photographer appear around this direction"},
        {"masked_within_deg", options.mask_camera_deg},
        {"photo_pixels_masked", camera_masked_pixels}};
    if (options.latlong) {
      const LatLongProjection proj(latlong_width, latlong_width / 2);
      const Eigen::Vector2d px = proj.PixelFromDir(to_camera_out);
      camera["latlong_px"] = {px.x(), px.y()};
    }
    json occlusions = {
        {"camera", camera},
        {"user_mask", {{"file", options.mask_path}, {"photo_pixels_masked", user_masked_pixels}}}};
    if (fitted) {
      occlusions["outline_hidden_deg"] = HiddenOutlineSectors(fitted->detection);
      occlusions["outline_note"] =
          "azimuths (0 = +x, towards +y) around the ball's centre where its outline was not "
          "seen: the frame edge, the stand or an occluder; a stand shows in the ball next to "
          "where it hides the outline (mask it with --mask)";
    }
    report["occlusions"] = occlusions;
  }
  if (options.preview) {
    report["previews"] = {
        {"exposure_stops", preview_stops},
        {"note", merged ? "the bracket's reference exposure (log2 of its time in s) plus "
                          "--preview-exposure: the previews look like that photo"
                        : "--preview-exposure"}};
  }
  report["ball_image"] = {{"equivalent_radius_px", radius_px}};
  if (ellipse) {
    report["ball_image"]["ellipse"] = {{"center", {ellipse->center_px.x(), ellipse->center_px.y()}},
                                       {"axes", {ellipse->semi_major_px, ellipse->semi_minor_px}},
                                       {"angle_deg", ellipse->angle_deg}};
  }
  report["resampling"] = {
      {"filter", SampleFilterName(options.unwrap.filter)},
      {"mapping",
       options.unwrap.mapping == BallMapping::kFiniteDistance ? "finite-distance" : "orthographic"},
      {"rim_band_deg", unwrap.rim_band_deg},
      {"rim_band_px", RimBandWidthPx(calib.camera, ball, unwrap.rim_band_deg)},
      {"rim_band_rule",
       {{"floor_deg", options.unwrap.rim_band_deg},
        {"outermost_pixel_deg", rim.floor_px_deg},
        {"uncertainty_deg", rim.uncertainty_deg},
        {"predicted_error_at_center_deg", rim.center_error_deg},
        {"decided_by", rim.reason}}},
      {"blind_cone_half_angle_deg", ball.angular_radius_rad() * 180.0 / M_PI}};
  report["reflectance"] = {
      {"model", options.reflectance.ToString()},
      {"note", options.reflectance.model == Reflectance::Model::kNone
                   ? "not corrected: the maps hold what the ball reflects (real chrome reflects "
                     "about 0.5-0.7 of the light; use --reflectance to divide it out)"
                   : "divided out of the maps at each texel's incidence angle"}};
  report["maps"] = maps;
  json timings = json::object();
  for (const auto& [name, seconds] : times.stages()) timings[name + "_s"] = seconds;
  timings["total_s"] = SecondsSince(start);
  report["timings"] = timings;
  result.report_path = (fs::path(options.out_dir) / "report.json").string();
  WriteTextFileAtomic(result.report_path, report.dump(2) + "\n");
  result.written.push_back(result.report_path);
  cleanup.done = true;
  progress.Finish();
  if (!options.quiet) {
    std::ostringstream os;
    os << "mirrorball: " << result.written.size() << " files in " << options.out_dir << " ("
       << times.Summary() << ", total " << std::setprecision(3) << SecondsSince(start) << " s)";
    diag.Note(os.str());
  }
  return result;
}

}  // namespace mb
