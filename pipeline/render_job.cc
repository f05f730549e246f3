#include "pipeline/render_job.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "core/error.h"
#include "synth/render.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using synth::Scene;

// Messages name the flag and its whole value as given, e.g. "--bracket 0.1,,0.2".
[[noreturn]] void Bad(const std::string& flag, const std::string& value,
                      const std::string& problem) {
  throw InputError(flag + " " + value + ": " + problem);
}

double ParseNumber(const std::string& flag, const std::string& value, const std::string& text) {
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || end != text.c_str() + text.size() || errno == ERANGE || !std::isfinite(v)) {
    Bad(flag, value, "'" + text + "' is not a finite number");
  }
  return v;
}

double ParseNumber(const std::string& flag, const std::string& value) {
  return ParseNumber(flag, value, value);
}

long long ParseInteger(const std::string& flag, const std::string& text) {
  errno = 0;
  char* end = nullptr;
  const long long v = std::strtoll(text.c_str(), &end, 10);
  if (text.empty() || end != text.c_str() + text.size() || errno == ERANGE) {
    Bad(flag, text, "'" + text + "' is not an integer");
  }
  return v;
}

// "a,b,c" with one of the allowed counts of numbers (any count >= 1 if
// `counts` is empty). `value` is the flag's whole value, for messages.
std::vector<double> ParseList(const std::string& flag, const std::string& value,
                              const std::string& text, const std::vector<size_t>& counts) {
  std::vector<double> values;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) values.push_back(ParseNumber(flag, value, item));
  if (!text.empty() && text.back() == ',') Bad(flag, value, "trailing comma");
  bool ok = counts.empty() && !values.empty();
  std::string expected;
  for (size_t c : counts) {
    ok = ok || values.size() == c;
    expected += (expected.empty() ? "" : " or ") + std::to_string(c);
  }
  if (!ok) {
    Bad(flag, value,
        "expected " + (expected.empty() ? std::string("a list of") : expected) +
            " comma-separated numbers");
  }
  return values;
}

std::vector<double> ParseList(const std::string& flag, const std::string& value,
                              const std::vector<size_t>& counts) {
  return ParseList(flag, value, value, counts);
}

Eigen::Vector3d ParseRgb(const std::string& flag, const std::string& value,
                         const std::string& text) {
  const std::vector<double> v = ParseList(flag, value, text, {1, 3});
  return v.size() == 1 ? Eigen::Vector3d::Constant(v[0]) : Eigen::Vector3d(v[0], v[1], v[2]);
}

// "KIND" or "KIND:ARGS".
std::pair<std::string, std::string> SplitKind(const std::string& text) {
  const size_t colon = text.find(':');
  if (colon == std::string::npos) return {text, ""};
  return {text.substr(0, colon), text.substr(colon + 1)};
}

std::string Absolute(const std::string& path) {
  return fs::absolute(path).lexically_normal().string();
}

// A response table file: numbers separated by white space or commas, the
// encoded values at linear inputs i / (N - 1).
std::vector<double> ReadResponseTable(const std::string& path) {
  std::ifstream in(path);
  if (!in) {
    throw InputError("--response " + path +
                     ": not linear, srgb or gamma:G, and no such readable table file");
  }
  std::vector<double> table;
  std::string token;
  while (in >> token) {
    std::stringstream ss(token);
    std::string item;
    while (std::getline(ss, item, ',')) {
      if (!item.empty()) table.push_back(ParseNumber("--response", path, item));
    }
  }
  return table;
}

// --size, then the camera: without a scene it follows the image size
// (centred, the default field of view); --focal-px, --fov-deg, --principal,
// --distortion.
void ApplyImageAndCamera(const RenderJobOptions& f, Scene* scene_out) {
  Scene& scene = *scene_out;
  if (!f.size.empty()) {
    const size_t x = f.size.find_first_of("xX");
    if (x == std::string::npos) Bad("--size", f.size, "expected WIDTHxHEIGHT, e.g. 512x512");
    scene.image.width_px = static_cast<int>(
        std::clamp<long long>(ParseInteger("--size", f.size.substr(0, x)), -1, 1LL << 30));
    scene.image.height_px = static_cast<int>(
        std::clamp<long long>(ParseInteger("--size", f.size.substr(x + 1)), -1, 1LL << 30));
    if (scene.image.width_px <= 0 || scene.image.height_px <= 0) {
      Bad("--size", f.size, "width and height must be positive");
    }
  }
  synth::Intrinsics& cam = scene.camera;
  if (f.scene.empty()) {
    // Without a scene the camera follows the image size: centred, with the
    // default field of view.
    cam.cx_px = 0.5 * (scene.image.width_px - 1);
    cam.cy_px = 0.5 * (scene.image.height_px - 1);
    cam.fx_px = cam.fy_px = synth::kDefaultFocalPerWidth * scene.image.width_px;
  }
  if (!f.focal_px.empty()) cam.fx_px = cam.fy_px = ParseNumber("--focal-px", f.focal_px);
  if (!f.fov_deg.empty()) {
    const double fov = ParseNumber("--fov-deg", f.fov_deg);
    if (!(fov > 0.0 && fov < 180.0)) Bad("--fov-deg", f.fov_deg, "must be in (0, 180) degrees");
    if (scene.image.width_px <= 0) Bad("--fov-deg", f.fov_deg, "needs a positive image width");
    cam.fx_px = cam.fy_px = synth::FocalFromHorizontalFov(scene.image.width_px, fov);
  }
  if (!f.principal.empty()) {
    const std::vector<double> p = ParseList("--principal", f.principal, {2});
    cam.cx_px = p[0];
    cam.cy_px = p[1];
  }
  if (!f.distortion.empty()) {
    std::vector<double> d = ParseList("--distortion", f.distortion, {4, 5});
    d.resize(5, 0.0);
    std::copy(d.begin(), d.end(), cam.distortion.begin());
  }
}

// --env, --env-generator, --env-rotate.
void ApplyEnvironment(const RenderJobOptions& f, Scene* scene_out) {
  Scene& scene = *scene_out;
  if (!f.env.empty()) {
    scene.env.source = synth::EnvSource::kFile;
    scene.env.file = Absolute(f.env);
  }
  if (!f.env_generator.empty()) {
    const auto [kind, args] = SplitKind(f.env_generator);
    if (kind == "constant") {
      scene.env.source = synth::EnvSource::kConstant;
      if (!args.empty())
        scene.env.constant_rgb = ParseRgb("--env-generator", f.env_generator, args);
    } else if ((kind == "direction" || kind == "checker" || kind == "sky") && args.empty()) {
      scene.env.source = kind == "direction" ? synth::EnvSource::kDirection
                         : kind == "checker" ? synth::EnvSource::kChecker
                                             : synth::EnvSource::kSky;
    } else {
      Bad("--env-generator", f.env_generator,
          "expected constant[:V or :R,G,B], direction, checker or sky (their parameters are "
          "set in a --scene file)");
    }
  }
  if (!f.env_rotate.empty()) {
    const std::vector<double> r = ParseList("--env-rotate", f.env_rotate, {3});
    scene.env.rotation = synth::EnvRotation();
    scene.env.rotation.yaw_deg = r[0];
    scene.env.rotation.pitch_deg = r[1];
    scene.env.rotation.roll_deg = r[2];
  }
}

// --ball-radius, --ball-center, --ball-pixel with --distance-ratio, or
// --distance-ratio alone (along the current axis).
void ApplyBall(const RenderJobOptions& f, Scene* scene_out) {
  Scene& scene = *scene_out;
  if (!f.ball_radius.empty()) scene.ball.radius = ParseNumber("--ball-radius", f.ball_radius);
  if (!f.ball_center.empty()) {
    const std::vector<double> c = ParseList("--ball-center", f.ball_center, {3});
    scene.ball.center_in_cam = Eigen::Vector3d(c[0], c[1], c[2]);
  }
  if (!f.ball_pixel.empty()) {
    if (f.distance_ratio.empty()) {
      Bad("--ball-pixel", f.ball_pixel, "needs --distance-ratio D (distance / radius)");
    }
    const std::vector<double> p = ParseList("--ball-pixel", f.ball_pixel, {2});
    scene.ball.center_in_cam = synth::BallCenterFromPixel(
        scene, Eigen::Vector2d(p[0], p[1]), ParseNumber("--distance-ratio", f.distance_ratio),
        scene.ball.radius);
  } else if (!f.distance_ratio.empty()) {
    // Alone: move the ball along its current axis to that distance.
    const double ratio = ParseNumber("--distance-ratio", f.distance_ratio);
    if (!(ratio > 1.0)) Bad("--distance-ratio", f.distance_ratio, "must be above 1");
    const double norm = scene.ball.center_in_cam.norm();
    if (!(norm > 0.0)) Bad("--distance-ratio", f.distance_ratio, "the ball centre is at 0");
    scene.ball.center_in_cam *= ratio * scene.ball.radius / norm;
  }
}

// --background, --reflectance.
void ApplyBackgroundAndReflectance(const RenderJobOptions& f, Scene* scene_out) {
  Scene& scene = *scene_out;
  if (!f.background.empty()) {
    const auto [kind, args] = SplitKind(f.background);
    if (f.background == "env") {
      scene.background.kind = synth::BackgroundKind::kEnv;
    } else if (kind == "constant") {
      scene.background.kind = synth::BackgroundKind::kConstant;
      scene.background.rgb = ParseRgb("--background", f.background, args);
    } else {
      scene.background.kind = synth::BackgroundKind::kImage;
      scene.background.file = Absolute(f.background);
    }
  }
  if (!f.reflectance.empty()) {
    const auto [kind, args] = SplitKind(f.reflectance);
    if (kind == "constant") {
      scene.reflectance.model = synth::ReflectanceModel::kConstant;
      scene.reflectance.value = ParseList("--reflectance", f.reflectance, args, {1})[0];
    } else if (kind == "fresnel") {
      const std::vector<double> nk = ParseList("--reflectance", f.reflectance, args, {2});
      scene.reflectance.model = synth::ReflectanceModel::kFresnel;
      scene.reflectance.n = nk[0];
      scene.reflectance.k = nk[1];
    } else {
      Bad("--reflectance", f.reflectance, "expected constant:V or fresnel:N,K");
    }
  }
}

// --exposure or --bracket, --frame-offsets, --gain, --response, --noise,
// --seed, --bits, --jpeg-quality, --supersample.
void ApplySensor(const RenderJobOptions& f, Scene* scene_out) {
  Scene& scene = *scene_out;
  synth::SensorSpec& sensor = scene.sensor;
  if (!f.exposure.empty()) sensor.exposure_times_s = {ParseNumber("--exposure", f.exposure)};
  if (!f.bracket.empty()) sensor.exposure_times_s = ParseList("--bracket", f.bracket, {});
  if (!f.frame_offsets.empty()) {
    const std::vector<double> d = ParseList("--frame-offsets", f.frame_offsets, {});
    if (d.size() != 2 * sensor.exposure_times_s.size()) {
      Bad("--frame-offsets", f.frame_offsets,
          "expected DX,DY per exposure (" + std::to_string(2 * sensor.exposure_times_s.size()) +
              " numbers for " + std::to_string(sensor.exposure_times_s.size()) + " exposures)");
    }
    sensor.frame_offsets_px.clear();
    for (size_t i = 0; i < d.size(); i += 2) sensor.frame_offsets_px.emplace_back(d[i], d[i + 1]);
  }
  if (!f.gain.empty()) sensor.gain = ParseNumber("--gain", f.gain);
  if (!f.response.empty()) {
    const auto [kind, args] = SplitKind(f.response);
    synth::ResponseSpec r;
    if (f.response == "linear") {
      r.kind = synth::ResponseKind::kLinear;
    } else if (f.response == "srgb") {
      r.kind = synth::ResponseKind::kSrgb;
    } else if (kind == "gamma") {
      r.kind = synth::ResponseKind::kGamma;
      r.gamma = ParseList("--response", f.response, args, {1})[0];
    } else {
      r.kind = synth::ResponseKind::kTable;
      r.table = ReadResponseTable(f.response);
    }
    sensor.response = r;
  }
  if (!f.noise.empty()) {
    const std::vector<double> n = ParseList("--noise", f.noise, {2});
    sensor.noise.photons_at_full_scale = n[0];
    sensor.noise.read_sigma = n[1];
  }
  if (!f.seed.empty()) {
    if (f.seed.find_first_not_of("0123456789") != std::string::npos || f.seed.size() > 19) {
      Bad("--seed", f.seed, "expected a non-negative integer below 10^19");
    }
    sensor.seed = std::stoull(f.seed);
  }
  if (!f.bits.empty()) {
    const long long bits = ParseInteger("--bits", f.bits);
    if (bits != 8 && bits != 16 && bits != 32) Bad("--bits", f.bits, "must be 8, 16 or 32");
    sensor.bits = static_cast<int>(bits);
  }
  if (!f.jpeg_quality.empty()) {
    sensor.jpeg_quality = static_cast<int>(
        std::clamp<long long>(ParseInteger("--jpeg-quality", f.jpeg_quality), -1, 1000));
  }
  if (!f.supersample.empty()) {
    scene.render.supersample = static_cast<int>(
        std::clamp<long long>(ParseInteger("--supersample", f.supersample), -1, 1000));
  }
}

}  // namespace

synth::Scene SceneFromRenderOptions(const RenderJobOptions& f) {
  Scene scene;
  if (!f.scene.empty()) scene = synth::ReadSceneFile(f.scene);
  ApplyImageAndCamera(f, &scene);
  ApplyEnvironment(f, &scene);
  ApplyBall(f, &scene);
  ApplyBackgroundAndReflectance(f, &scene);
  ApplySensor(f, &scene);
  return scene;
}

std::string RunRenderJob(const RenderJobOptions& flags) {
  const Scene scene = SceneFromRenderOptions(flags);
  synth::ValidateScene(scene);
  synth::WriteRenderOptions write_options;
  write_options.truth_path = flags.truth;
  if (!flags.scene.empty()) write_options.protected_inputs.push_back(flags.scene);
  // Every output check before the (possibly long) render, so that bad input
  // fails fast and nothing is written.
  synth::PlanOutputs(scene, flags.out, write_options);

  synth::RenderOptions options;
  options.threads = flags.threads;
  const synth::RenderResult result = synth::Render(scene, options);
  const synth::WrittenRender written = synth::WriteRender(scene, result, flags.out, write_options);

  const synth::BallTruth truth = synth::ComputeBallTruth(scene, 0);
  std::ostringstream out;
  out << "render: " << scene.image.width_px << " x " << scene.image.height_px << ", ball eps "
      << truth.eps << " (distance / radius " << truth.distance_over_radius << ")";
  if (truth.outline_ellipse) {
    out << ", outline " << truth.outline_ellipse->semi_major_px << " x "
        << truth.outline_ellipse->semi_minor_px << " px";
  }
  out << ", " << scene.render.supersample << "x" << scene.render.supersample
      << " samples per pixel, " << result.stats.seconds << " s on " << result.stats.threads
      << " thread(s)\n";
  const int bits = written.truth_scene.sensor.bits;
  for (size_t i = 0; i < written.image_paths.size(); ++i) {
    out << "wrote " << written.image_paths[i] << " (exposure " << scene.sensor.exposure_times_s[i]
        << " s, " << (bits == 32 ? std::string("float, linear") : std::to_string(bits) + "-bit")
        << ")\n";
  }
  out << "wrote " << written.truth_path << " (truth)\n";
  return out.str();
}

}  // namespace mb
