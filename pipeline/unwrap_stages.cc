#include "pipeline/unwrap_stages.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <sstream>

#include "core/check.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/frames.h"
#include "mapgen/cube_layout.h"
#include "mapgen/reflectance_correction.h"
#include "mb/version.h"

namespace mb::unwrap_stages {
namespace {

namespace fs = std::filesystem;

std::string Percent(double fraction) {
  std::ostringstream os;
  os.precision(fraction < 0.001 ? 2 : 3);
  os << 100.0 * fraction << " %";
  return os.str();
}

// Calls fn(x, y) for the pixels of a width x height photo inside the ellipse
// (its bounding box of the semi-major axis clipped to the photo).
template <typename Fn>
void ForEachPixelInEllipse(int width, int height, const Ellipse& e, const Fn& fn) {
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
      if (u * u + v * v <= 1.0) fn(x, y);
    }
  }
}

// The pixels inside the outline whose value is the file's top code (1 after
// decoding, for 8- and 16-bit files) in some colour channel.
ClippedOnBall CountTopCodeOnBall(const Image& photo, const Ellipse& e) {
  constexpr float kTop = 1.0f - 1e-6f;
  ClippedOnBall c;
  const int colour = std::min(photo.channels, 3);
  ForEachPixelInEllipse(photo.width, photo.height, e, [&](int x, int y) {
    ++c.ball_pixels;
    const float* p = photo.pixels.data() + photo.index(x, y);
    for (int k = 0; k < colour; ++k) {
      if (p[k] >= kTop) {
        ++c.pixels;
        break;
      }
    }
  });
  return c;
}

// The pixels inside the outline whose mask value is `value`.
ClippedOnBall CountMaskedOnBall(const std::vector<std::uint8_t>& mask, int width, int height,
                                const Ellipse& e, std::uint8_t value) {
  ClippedOnBall c;
  ForEachPixelInEllipse(width, height, e, [&](int x, int y) {
    ++c.ball_pixels;
    if (mask[static_cast<size_t>(y) * width + x] == value) ++c.pixels;
  });
  return c;
}

std::string ShortestExposureName(const MergedBracket& m) {
  const auto it = std::min_element(m.frames.begin(), m.frames.end(),
                                   [](const BracketFrameInfo& a, const BracketFrameInfo& b) {
                                     return a.exposure_s < b.exposure_s;
                                   });
  return it == m.frames.end() ? "" : it->path;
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

// The bracket's reference frame: the middle exposure (as in MergeBracket); a
// time missing here is reported by MergeBracket.
int ReferenceFrame(const UnwrapJobOptions& options, const BracketOptions& bracket) {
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
  return by_time[by_time.size() / 2].second;
}

// How far `unwrap` searches for a frame's shift, as a fraction of the
// frame's long side (at least BracketOptions' default, 16 px): hand-held
// brackets move by tens of pixels between frames (issue 27), which `merge`'s
// default of 16 px leaves unaligned.
constexpr double kHandHeldShiftFraction = 0.1;

// Merges the bracket, aligned on the ball: the hint when given, else the ball
// found in the reference frame (the middle exposure), else the whole frame.
// The reference frame's metadata (EXIF focal length) goes to *metadata.
MergedBracket MergeBracketOnBall(const UnwrapJobOptions& options, ImageMetadata* metadata,
                                 StageTimes* times) {
  BracketOptions bracket = options.bracket;
  bracket.max_megapixels = options.read.max_megapixels;
  bracket.threads = options.unwrap.threads;
  Clock::time_point t = Clock::now();
  const int reference = ReferenceFrame(options, bracket);
  const auto& hint = options.calibrate.detect.hint;
  if (bracket.align && !bracket.align_region && hint) {
    bracket.align_region =
        Eigen::Vector3d(hint->center_px.x(), hint->center_px.y(), 1.1 * hint->radius_px);
  }
  const LoadedImage ref = ReadPhoto(options.photos[reference], options.read);
  *metadata = ref.metadata;
  times->Add("read", t);
  // A hand-held bracket moves further than `merge`'s default search; unwrap
  // has no --max-shift, so it searches what hand-held frames need.
  if (bracket.max_shift_px == BracketOptions{}.max_shift_px) {
    bracket.max_shift_px = std::max(
        bracket.max_shift_px, kHandHeldShiftFraction * std::max(ref.image.width, ref.image.height));
  }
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

// Marks photo pixel i invalid; true if it was not invalid before.
bool MaskPixel(size_t num_pixels, size_t i, std::vector<std::uint8_t>* mask) {
  if (mask->empty()) mask->assign(num_pixels, kPhotoMaskOk);
  const bool was_ok = (*mask)[i] != kPhotoMaskInvalid;
  (*mask)[i] = kPhotoMaskInvalid;
  return was_ok;
}

// The user's mask (the stand, the photographer, anything not wanted): photo
// pixels where its first channel is above half.
std::int64_t ApplyUserMask(const UnwrapJobOptions& options, const UnwrapInput& input,
                           std::vector<std::uint8_t>* mask) {
  const Image& photo = input.photo.image;
  const LoadedImage m = ReadImage(options.mask_path, options.read);
  if (m.image.width != photo.width || m.image.height != photo.height) {
    throw InputError(options.mask_path + ": the mask is " + std::to_string(m.image.width) + " x " +
                     std::to_string(m.image.height) + ", but " + input.photo_path + " is " +
                     std::to_string(photo.width) + " x " + std::to_string(photo.height));
  }
  const size_t n = static_cast<size_t>(photo.width) * photo.height;
  std::int64_t masked = 0;
  for (int y = 0; y < m.image.height; ++y) {
    for (int x = 0; x < m.image.width; ++x) {
      if (m.image.at(x, y, 0) > 0.5f) {
        masked += MaskPixel(n, static_cast<size_t>(y) * m.image.width + x, mask);
      }
    }
  }
  return masked;
}

// The camera and the photographer: the photo pixels whose reflection lies
// within mask_camera_deg of the direction back to the camera. They sit
// around the ball's image centre, inside the image of the incidence angle
// theta = mask_camera_deg / 2 (alpha = 2 theta - beta, beta >= 0) plus a
// margin; only that box is visited.
std::int64_t ApplyCameraMask(double mask_camera_deg, const UnwrapInput& input,
                             const UnwrapCalibration& cal, std::vector<std::uint8_t>* mask) {
  const Image& photo = input.photo.image;
  const Camera& camera = cal.calibration.camera;
  const MirrorBall& ball = cal.ball;
  const Eigen::Vector3d to_camera_in_cam = -ball.axis_in_cam();
  const double cos_limit = std::cos(mask_camera_deg * M_PI / 180.0);
  const double reach_px =
      cal.radius_px * std::min(1.0, std::sin(0.5 * mask_camera_deg * M_PI / 180.0 +
                                             ball.angular_radius_rad())) +
      2.0;
  Eigen::Vector2d centre_px;
  if (!camera.PixelFromRay(ball.axis_in_cam(), &centre_px)) centre_px = cal.outline->center_px;
  const int x0 = std::max(0, static_cast<int>(std::floor(centre_px.x() - reach_px)));
  const int x1 = std::min(photo.width - 1, static_cast<int>(std::ceil(centre_px.x() + reach_px)));
  const int y0 = std::max(0, static_cast<int>(std::floor(centre_px.y() - reach_px)));
  const int y1 = std::min(photo.height - 1, static_cast<int>(std::ceil(centre_px.y() + reach_px)));
  const size_t n = static_cast<size_t>(photo.width) * photo.height;
  std::int64_t masked = 0;
  for (int y = y0; y <= y1; ++y) {
    for (int x = x0; x <= x1; ++x) {
      Eigen::Vector3d ray;
      if (!camera.RayFromPixel(Eigen::Vector2d(x, y), &ray)) continue;
      const MirrorBall::RayHit hit = ball.ReflectRay(ray);
      if (!hit.hits_ball || hit.dir_in_cam.dot(to_camera_in_cam) < cos_limit) continue;
      masked += MaskPixel(n, static_cast<size_t>(y) * photo.width + x, mask);
    }
  }
  return masked;
}

// The header attributes every map carries: how it was made, from what.
void AddMapAttributes(const UnwrapJobOptions& options, const UnwrapInput& input,
                      const UnwrapCalibration& cal, const UnwrapOptions& unwrap,
                      MapWriteOptions* write) {
  const Camera& camera = cal.calibration.camera;
  std::ostringstream os;
  os.precision(17);
  const auto& a = cal.ball_calibration.axis_in_cam;
  os << a.x() << "," << a.y() << "," << a.z();
  write->attributes["mirrorball:ball_axis_in_cam"] = os.str();
  os.str("");
  os << cal.ball_calibration.eps;
  write->attributes["mirrorball:ball_eps"] = os.str();
  os.str("");
  const auto d = camera.distortion();
  os << camera.fx() << "," << camera.fy() << "," << camera.cx() << "," << camera.cy() << "," << d[0]
     << "," << d[1] << "," << d[2] << "," << d[3] << "," << d[4];
  write->attributes["mirrorball:camera_fx_fy_cx_cy_k1_k2_p1_p2_k3"] = os.str();
  os.str("");
  // The output frame: dir_in_output = output_from_world * dir_in_world.
  const Eigen::Matrix3d& r = unwrap.rotation;
  for (int i = 0; i < 9; ++i) os << (i ? "," : "") << r(i / 3, i % 3);
  write->attributes["mirrorball:output_from_world"] = os.str();
  os.str("");
  os << unwrap.rim_band_deg;
  write->attributes["mirrorball:rim_band_deg"] = os.str();
  write->attributes["mirrorball:model"] = cal.calibration.model_chosen;
  write->attributes["mirrorball:filter"] = SampleFilterName(options.unwrap.filter);
  write->attributes["mirrorball:mapping"] = BallMappingName(options.unwrap.mapping);
  std::string sources;
  for (const std::string& p : options.photos) {
    sources += (sources.empty() ? "" : ",") + fs::path(p).filename().string();
  }
  write->attributes["mirrorball:source_photo"] = sources;
  write->attributes["mirrorball:reflectance"] = options.reflectance.ToString();
  // When the photo (a bracket's reference frame) was taken: OpenEXR's
  // capDate and utcOffset (UTC minus local time). Without it OIIO writes the
  // time of writing.
  const ImageMetadata& meta = input.photo.metadata;
  if (!meta.capture_time.empty()) {
    write->attributes["DateTime"] = meta.capture_time;
    if (meta.capture_utc_offset_s) {
      write->float_attributes["utcOffset"] = static_cast<float>(-*meta.capture_utc_offset_s);
    }
  }
}

}  // namespace

int DefaultCubeFaceSize(int latlong_width, const std::string& rule) {
  const double quarter = latlong_width / 4.0;
  // Even: faces split in halves (mip levels, half-size previews); a power of
  // two: what GPU tools and mip chains prefer.
  const long size = rule == "pow2" ? 1L << std::max(0L, std::lround(std::log2(quarter)))
                                   : 2 * std::lround(quarter / 2.0);
  return static_cast<int>(std::clamp<long>(size, 16, kMaxCubeFace));
}

std::vector<std::string> CubeStems(const std::string& layout) {
  if (layout == "strip") return {"cube"};
  if (layout == "hcross") return {"cube_hcross"};
  if (layout == "vcross") return {"cube_vcross"};
  std::vector<std::string> stems;
  for (const char* face : kGlCubeFaceNames) stems.push_back(std::string("cube_") + face);
  return stems;
}

JobContext::JobContext(const UnwrapJobOptions& job_options, int num_steps)
    : options(job_options),
      diagnostics(DiagnosticsOrDefault(job_options.diagnostics)),
      progress("unwrap", num_steps, StderrIsTerminal() && !job_options.quiet) {}

void JobContext::Step(const std::string& what) { progress.Step(steps_done++, what); }

// Warnings print whatever --quiet says (it drops the progress bar and the
// summary only): a warning is about the result.
void JobContext::Warn(const std::string& text) { diagnostics.Warn(text); }

UnwrapInput ReadUnwrapInput(JobContext& ctx) {
  const UnwrapJobOptions& options = ctx.options;
  UnwrapInput in;
  if (options.photos.size() == 1) {
    const std::string& path = options.photos[0];
    ctx.Step("reading " + fs::path(path).filename().string());
    const Clock::time_point t = Clock::now();
    in.photo = ReadPhoto(path, SinglePhotoReadOptions(options));
    ctx.times.Add("read", t);
    if (in.photo.metadata.is_float_file && options.bracket.response == ResponseMethod::kSrgb) {
      throw InputError(path +
                       ": --response srgb: the file holds floating-point values, which are "
                       "linear (give --response linear or leave it out)");
    }
    const std::string repaired = in.photo.repair.Summary(path);
    if (!repaired.empty()) ctx.diagnostics.Warn(repaired);
    in.photo_path = path;
  } else {
    ctx.Step("merging " + std::to_string(options.photos.size()) + " exposures");
    in.merged = MergeBracketOnBall(options, &in.photo.metadata, &ctx.times);
    in.photo.image = in.merged->radiance;
    for (const std::string& w : in.merged->warnings) {
      // Said of the ball's pixels, which the maps are made of
      // (CountClippedOnBall).
      if (w != in.merged->clipped_warning) ctx.Warn(w);
    }
    in.photo_path = options.photos[in.merged->reference_index];
  }
  if (const std::string icc = IccProfileNote(in.photo_path, in.photo.metadata); !icc.empty()) {
    ctx.Warn(icc);
  }
  return in;
}

UnwrapCalibration CalibrateUnwrap(JobContext& ctx, const UnwrapInput& input) {
  const UnwrapJobOptions& options = ctx.options;
  const Image& photo = input.photo.image;
  UnwrapCalibration cal;
  ctx.Step(options.calib_path.empty() ? "finding and fitting the ball" : "reading the calibration");
  const std::string& calib_name =
      options.calib_path.empty() ? input.photo_path : options.calib_path;
  if (!options.calib_path.empty()) {
    // One made for another size of the same picture is scaled to the photo.
    cal.calibration = CalibrationForPhotoSize(ReadCalibrationFile(options.calib_path), photo.width,
                                              photo.height, calib_name, input.photo_path);
    for (const std::string& w : cal.calibration.warnings) ctx.Warn(w);
    if (cal.calibration.scaled) ctx.Warn(cal.calibration.scaled->Note());
  } else {
    const Clock::time_point t = Clock::now();
    const ExifFocal exif = ExifFocalOf(input.photo.metadata);
    cal.fitted = CalibratePhoto(photo, input.is_bracket() ? "the merged bracket" : input.photo_path,
                                exif, options.calibrate);
    // The calibration's warnings are these (the intrinsics'): said once.
    for (const std::string& w : cal.fitted->warnings) ctx.Warn(input.photo_path + ": " + w);
    cal.calibration = cal.fitted->calibration;
    ctx.times.Add("detect_and_fit", t);
    const std::string assumed =
        AssumedFocalWarning(input.photo_path, cal.calibration, options.calibrate);
    if (!assumed.empty()) ctx.Warn(assumed);
  }
  const Camera& camera = cal.calibration.camera;
  // A fit is made at the photo's size.
  MB_CHECK_EQ(camera.width(), photo.width);
  MB_CHECK_EQ(camera.height(), photo.height);
  cal.ball_calibration = BallForPhoto(cal.calibration, input.photo_path, calib_name);
  cal.ball = cal.ball_calibration.ball();
  cal.outline = OutlineEllipse(camera, cal.ball);
  cal.radius_px = cal.outline ? cal.outline->EquivalentRadius() : 0.5 * photo.width;
  if (options.unwrap.mapping == BallMapping::kOrthographic && !cal.outline) {
    throw InputError("the orthographic mapping needs a ball whose outline is an ellipse");
  }
  return cal;
}

ClippedOnBall CountClippedOnBall(JobContext& ctx, const UnwrapInput& input,
                                 const UnwrapCalibration& cal) {
  ClippedOnBall clipped;
  if (!cal.outline) return clipped;
  const Image& photo = input.photo.image;
  if (!input.is_bracket() && !input.photo.metadata.is_float_file) {
    clipped = CountTopCodeOnBall(photo, *cal.outline);
    if (clipped.pixels > 0) {
      ctx.Warn(input.photo_path + ": " + std::to_string(clipped.pixels) + " pixels of the ball (" +
               Percent(clipped.Fraction()) +
               ") are at the file's maximum (clipped): the light there, a sun or a lamp, is "
               "lower in the maps than in the scene; a bracket of exposures records it");
    }
  } else if (input.is_bracket()) {
    // Clipped in every frame, the shortest included: lower bounds, as a
    // single photo's clipped pixels are.
    clipped = CountMaskedOnBall(input.merged->mask, photo.width, photo.height, *cal.outline,
                                kMaskClipped);
    if (clipped.pixels > 0) {
      ctx.Warn(std::to_string(clipped.pixels) + " pixels of the ball (" +
               Percent(clipped.Fraction()) +
               ") are clipped in every frame of the bracket, the shortest exposure (" +
               ShortestExposureName(*input.merged) +
               ") included: the light there, a sun or a lamp, is lower in the maps than in the "
               "scene; a shorter exposure records it");
    }
  }
  return clipped;
}

PhotoMasks BuildPhotoMasks(JobContext& ctx, const UnwrapInput& input,
                           const UnwrapCalibration& cal) {
  const UnwrapJobOptions& options = ctx.options;
  PhotoMasks masks;
  // Pixels that hold no data (NaN, Inf, transparent: core/image_io.h
  // PhotoRepair) get no weight in the maps.
  const Image& invalid = input.photo.repair.invalid_mask;
  if (!invalid.empty()) {
    masks.mask.assign(static_cast<size_t>(invalid.width) * invalid.height, kPhotoMaskOk);
    for (int y = 0; y < invalid.height; ++y) {
      for (int x = 0; x < invalid.width; ++x) {
        if (invalid.at(x, y, 0) > 0.0f) {
          masks.mask[static_cast<size_t>(y) * invalid.width + x] = kPhotoMaskInvalid;
        }
      }
    }
  }
  // A bracket: clipped in every exposure (a lower bound), or no usable sample.
  if (input.is_bracket()) masks.mask = input.merged->mask;
  if (!options.mask_path.empty())
    masks.user_masked_pixels = ApplyUserMask(options, input, &masks.mask);
  if (options.mask_camera_deg > 0.0 && cal.outline) {
    masks.camera_masked_pixels = ApplyCameraMask(options.mask_camera_deg, input, cal, &masks.mask);
  }
  return masks;
}

MapPlan PlanMaps(const JobContext& ctx, const UnwrapInput& input, const UnwrapCalibration& cal,
                 const PhotoMasks& masks) {
  const UnwrapJobOptions& options = ctx.options;
  MapPlan plan;
  plan.latlong_width = options.latlong_width;
  if (plan.latlong_width == 0) {
    plan.latlong_width = 2 * static_cast<int>(std::lround(1.25 * cal.radius_px));
    plan.latlong_width = std::clamp(plan.latlong_width, 64, kMaxMapSize);
  }
  plan.cube_size = options.cube_size ? options.cube_size
                                     : DefaultCubeFaceSize(plan.latlong_width, options.cube_round);
  plan.unwrap = options.unwrap;
  if (!masks.mask.empty()) plan.unwrap.photo_mask = &masks.mask;
  // The rim band: at least --rim-band-deg, widened to the ball's outermost
  // pixel and to where the fit's uncertainty predicts errors above 0.25 deg
  // (mapgen/unwrap.h RimBandFromFit).
  plan.rim.band_deg = plan.unwrap.rim_band_deg;
  plan.rim.reason = "the orthographic mapping has no rim band";
  if (plan.unwrap.mapping == BallMapping::kFiniteDistance) {
    RimBandRule rule;
    rule.floor_deg = plan.unwrap.rim_band_deg;
    plan.rim = RimBandFromFit(cal.calibration.camera, cal.ball, cal.ball_calibration.axis_sigma_deg,
                              cal.ball_calibration.eps_sigma_rel, rule);
    plan.unwrap.rim_band_deg = plan.rim.band_deg;
  }
  plan.write.format = options.format;
  plan.write.compression = options.compression;
  AddMapAttributes(options, input, cal, plan.unwrap, &plan.write);
  // The ball whose incidence angles the reflectance correction uses: the
  // mapping's own (eps = 0 for the orthographic mapping).
  plan.mapping_ball = options.unwrap.mapping == BallMapping::kFiniteDistance
                          ? cal.ball
                          : MirrorBall(cal.ball.axis_in_cam(), 0.0);
  // A bracket's maps are in linear sensor value per second: at its reference
  // frame's exposure, previews look like that photo (--preview-exposure
  // adds to it); any real shutter time would leave them white at 0 stops.
  plan.preview_stops = options.preview_exposure;
  if (input.is_bracket()) {
    const double exposure = input.merged->frames[input.merged->reference_index].exposure_s;
    if (exposure > 0.0 && std::isfinite(exposure)) plan.preview_stops += std::log2(exposure);
  }
  return plan;
}

MapWriter::MapWriter(JobContext& ctx, const UnwrapInput& input, const UnwrapCalibration& cal,
                     MapPlan& plan)
    : ctx_(ctx), input_(input), cal_(cal), plan_(plan) {
  std::error_code ec;
  for (const std::string& p : ctx.options.photos) {
    inputs_abs_.push_back(fs::weakly_canonical(p, ec).string());
  }
  if (!ctx.options.mask_path.empty()) {
    inputs_abs_.push_back(fs::weakly_canonical(ctx.options.mask_path, ec).string());
  }
}

void MapWriter::WriteAll() {
  const UnwrapJobOptions& options = ctx_.options;
  if (options.latlong) {
    UnwrapStats stats;
    const LatLongProjection proj(plan_.latlong_width, plan_.latlong_width / 2);
    const Image map = Resample(proj, &stats);
    Write("latlong", map, MapType::kLatLong, stats);
  }
  if (options.cube) WriteCube();
  if (options.angular_size > 0) {
    UnwrapStats stats;
    const AngularProjection proj(options.angular_size);
    Write("angular", Resample(proj, &stats), MapType::kAngular, stats);
  }
  if (options.sphere_size > 0) {
    UnwrapStats stats;
    const SphereProjection proj(options.sphere_size);
    Write("sphere", Resample(proj, &stats), MapType::kSphere, stats);
  }
}

Image MapWriter::Resample(const MapProjection& proj, UnwrapStats* stats) {
  ctx_.Step(proj.name() + " map");
  Clock::time_point t = Clock::now();
  Image map =
      UnwrapBall(input_.photo.image, cal_.calibration.camera, cal_.ball, proj, plan_.unwrap, stats);
  masked_map_pixels_ +=
      static_cast<std::int64_t>(std::llround(stats->masked_fraction * map.width * map.height));
  ctx_.times.Add("resample", t);
  const Reflectance& reflectance = ctx_.options.reflectance;
  if (reflectance.model != Reflectance::Model::kNone) {
    t = Clock::now();
    CorrectReflectance(proj, plan_.unwrap.rotation, plan_.mapping_ball, reflectance, &map);
    ctx_.times.Add("reflectance", t);
  }
  return map;
}

void MapWriter::WriteCube() {
  const std::string& layout = ctx_.options.cube_layout;
  UnwrapStats stats;
  const CubeProjection strip_proj(plan_.cube_size, CubeLayout::kStrip);
  const Image strip = Resample(strip_proj, &stats);
  const std::vector<std::string> stems = CubeStems(layout);
  if (layout == "strip") {
    Write(stems[0], strip, MapType::kCube, stats);
  } else if (layout == "hcross") {
    Write(stems[0], ConvertCubeLayout(strip, CubeLayout::kStrip, CubeLayout::kHorizontalCross),
          MapType::kCubeHorizontalCross, stats);
  } else if (layout == "vcross") {
    Write(stems[0], ConvertCubeLayout(strip, CubeLayout::kStrip, CubeLayout::kVerticalCross),
          MapType::kCubeVerticalCross, stats);
  } else {
    const auto faces = GlCubeFacesFromStrip(strip);
    for (int f = 0; f < kNumGlCubeFaces; ++f) {
      plan_.write.attributes["mirrorball:cube_face"] = kGlCubeFaceNames[f];
      Write(stems[f], faces[f], MapType::kCube, stats);
    }
    plan_.write.attributes.erase("mirrorball:cube_face");
  }
}

void MapWriter::Write(const std::string& stem, const Image& map, MapType type,
                      const UnwrapStats& stats) {
  const UnwrapJobOptions& options = ctx_.options;
  const Clock::time_point t = Clock::now();
  const fs::path path = fs::path(options.out_dir) / (stem + MapFileExtension(options.format));
  std::error_code ec;
  const std::string path_abs = fs::weakly_canonical(path, ec).string();
  if (std::find(inputs_abs_.begin(), inputs_abs_.end(), path_abs) != inputs_abs_.end()) {
    throw OutputError(path.string() + ": refusing to overwrite the input");
  }
  MapWriteOptions& write = plan_.write;
  write.channel_names = stats.channel_names;
  // The density D (photo pixels per steradian, often above 1e5) is stored as
  // float in a half map; the other channels are clamped to kHalfMax.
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
    if (clamped > 0) {
      std::ostringstream os;
      os << path.string() << ": " << clamped << " values above " << kHalfMax
         << " (the largest half float) are stored as that: give --format exr-float to keep them";
      ctx_.Warn(os.str());
    }
  }
  WriteMap(path.string(), map, type, write);
  written_.push_back(path.string());
  if (options.preview) {
    const fs::path preview = fs::path(options.out_dir) / (stem + "_preview.png");
    WritePreview(preview.string(), map, plan_.preview_stops);
    written_.push_back(preview.string());
  }
  ctx_.times.Add("write", t);
  UnwrapReport::Map record;
  record.file = path.filename().string();
  record.projection = MapTypeName(type);
  record.width = map.width;
  record.height = map.height;
  record.coverage = stats;
  record.values_clamped_to_half_max = clamped;
  maps_.push_back(record);
}

std::string WriteOverlay(JobContext& ctx, const UnwrapInput& input, const DetectedBall& ball) {
  const Clock::time_point t = Clock::now();
  const fs::path overlay = fs::path(ctx.options.out_dir) / "overlay.png";
  DetectResult one;
  one.image_width = input.photo.image.width;
  one.image_height = input.photo.image.height;
  one.balls.push_back(ball);
  WritePreview(overlay.string(), DrawDetectOverlay(input.photo.image, one), 0.0);
  ctx.times.Add("overlay", t);
  return overlay.string();
}

std::vector<std::pair<double, double>> HiddenOutlineSectors(const DetectedBall& d) {
  constexpr double kMinGapDeg = 10.0;
  std::vector<double> az;
  for (const Eigen::Vector2d& p : d.edge_points_px) {
    const Eigen::Vector2d v = p - d.ellipse.center_px;
    double a = std::atan2(v.y(), v.x()) * 180.0 / M_PI;
    if (a < 0) a += 360.0;
    az.push_back(a);
  }
  std::vector<std::pair<double, double>> sectors;
  if (az.empty()) return sectors;
  std::sort(az.begin(), az.end());
  for (size_t i = 0; i < az.size(); ++i) {
    const double from = az[i];
    const double to = i + 1 < az.size() ? az[i + 1] : az[0] + 360.0;
    if (to - from >= kMinGapDeg) sectors.emplace_back(from, to >= 360.0 ? to - 360.0 : to);
  }
  return sectors;
}

namespace {

UnwrapReport::Photo PhotoReport(const UnwrapJobOptions& options, const UnwrapInput& input,
                                const ClippedOnBall& clipped, std::int64_t masked_map_pixels) {
  const LoadedImage& photo = input.photo;
  UnwrapReport::Photo p;
  p.file = input.photo_path;
  p.width = photo.image.width;
  p.height = photo.image.height;
  p.format = photo.metadata.file_format;
  p.bits_per_sample = photo.metadata.bits_per_sample;
  p.decoded_from_srgb =
      !input.is_bracket() && IsSrgbEncoded(photo.metadata, SinglePhotoReadOptions(options));
  p.exif_orientation = photo.metadata.orientation;
  p.icc_profile = photo.metadata.icc_profile;
  if (!photo.metadata.capture_time.empty()) p.capture_time = photo.metadata.capture_time;
  p.capture_utc_offset_s = photo.metadata.capture_utc_offset_s;
  p.clipped_pixels = clipped.pixels;
  p.clipped_fraction = clipped.Fraction();
  p.nonfinite_pixels_masked = photo.repair.nonfinite_pixels;
  p.transparent_pixels_masked = photo.repair.transparent_pixels;
  p.outside_data_window_pixels_masked = photo.repair.outside_data_window_pixels;
  p.negative_values_clamped = photo.repair.negative_values;
  p.map_pixels_masked = masked_map_pixels;
  p.channels_note = photo.repair.channels_note;
  if (input.is_bracket())
    p.note = "the reference frame of the bracket; the maps come from the merge";
  return p;
}

UnwrapReport::Detection DetectionReport(const DetectedBall& d) {
  UnwrapReport::Detection r;
  r.ellipse = d.ellipse;
  r.rms_px = d.rms_px;
  r.visible_fraction = d.visible_fraction;
  r.confidence = d.confidence;
  r.edge_points_used = d.edge_points_px.size();
  r.edge_points_rejected = d.rejected_points_px.size();
  return r;
}

UnwrapReport::Occlusions OcclusionsReport(const UnwrapJobOptions& options,
                                          const UnwrapCalibration& cal, const PhotoMasks& masks,
                                          const MapPlan& plan) {
  UnwrapReport::Occlusions o;
  const Eigen::Vector3d to_camera_in_cam = -cal.ball.axis_in_cam();
  o.camera_direction_in_output = plan.unwrap.rotation * WorldFromCam() * to_camera_in_cam;
  o.camera_masked_within_deg = options.mask_camera_deg;
  o.camera_photo_pixels_masked = masks.camera_masked_pixels;
  if (options.latlong) {
    const LatLongProjection proj(plan.latlong_width, plan.latlong_width / 2);
    o.camera_latlong_px = proj.PixelFromDir(o.camera_direction_in_output);
  }
  o.user_mask_file = options.mask_path;
  o.user_mask_photo_pixels_masked = masks.user_masked_pixels;
  if (cal.fitted) o.outline_hidden_deg = HiddenOutlineSectors(cal.fitted->detection);
  return o;
}

UnwrapReport::Resampling ResamplingReport(const UnwrapJobOptions& options,
                                          const UnwrapCalibration& cal, const MapPlan& plan) {
  UnwrapReport::Resampling r;
  r.filter = options.unwrap.filter;
  r.mapping = options.unwrap.mapping;
  r.rim_band_deg = plan.unwrap.rim_band_deg;
  r.rim_band_px = RimBandWidthPx(cal.calibration.camera, cal.ball, plan.unwrap.rim_band_deg);
  r.rim_band_floor_deg = options.unwrap.rim_band_deg;
  r.rim = plan.rim;
  r.blind_cone_half_angle_deg = cal.ball.angular_radius_rad() * 180.0 / M_PI;
  return r;
}

}  // namespace

UnwrapReport BuildUnwrapReport(const JobContext& ctx, const ReportInputs& in) {
  const UnwrapJobOptions& options = ctx.options;
  UnwrapReport report;
  report.tool = std::string("mirrorball ") + kVersion;
  report.photo = PhotoReport(options, in.input, in.clipped, in.maps.masked_map_pixels());
  if (in.input.is_bracket()) report.bracket = in.input.merged->ToJson();
  report.calibration = in.cal.calibration;
  report.calibration_file =
      options.calib_path.empty() ? "fitted from the photo" : options.calib_path;
  if (in.cal.fitted) report.detection = DetectionReport(in.cal.fitted->detection);
  report.occlusions = OcclusionsReport(options, in.cal, in.masks, in.plan);
  if (options.preview) {
    report.previews = UnwrapReport::Previews{in.plan.preview_stops, in.input.is_bracket()};
  }
  report.ball_image.equivalent_radius_px = in.cal.radius_px;
  report.ball_image.ellipse = in.cal.outline;
  report.resampling = ResamplingReport(options, in.cal, in.plan);
  report.reflectance.model = options.reflectance.ToString();
  report.reflectance.corrected = options.reflectance.model != Reflectance::Model::kNone;
  report.maps = in.maps.maps();
  report.timings_s = ctx.times.stages();
  report.total_s = ctx.total.Seconds();
  return report;
}

}  // namespace mb::unwrap_stages
