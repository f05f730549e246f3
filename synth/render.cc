#include "synth/render.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include "core/check.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/frames.h"
#include "core/image_io.h"
#include "core/parallel.h"
#include "mb/version.h"
#include "synth/environment.h"
#include "synth/scene_json.h"
#include "synth/sensor.h"

namespace mb::synth {
namespace {

namespace fs = std::filesystem;

constexpr int kMaxThreads = 256;

// One primary sample: where its ray goes in the environment frame.
struct Sample {
  Eigen::Vector3d dir_in_env = Eigen::Vector3d::Zero();  // reflected (hit) or view ray (miss)
  double cos_incidence = 0.0;                            // valid when hit
  bool valid = false;  // false: the lens model has no ray for this position
  bool hit = false;
};

// The ray-sphere intersection and mirror reflection, in the camera frame.
class Tracer {
 public:
  Tracer(const Scene& scene, const Camera& camera)
      : camera_(camera),
        center_in_cam_(scene.ball.center_in_cam),
        radius_(scene.ball.radius),
        env_from_cam_(scene.env.rotation.EnvFromWorld() * WorldFromCam()) {
    const double distance = center_in_cam_.norm();
    // |C|^2 - r^2 without cancellation when the camera is close to the ball.
    power_ = (distance - radius_) * (distance + radius_);
  }

  Sample Trace(double x_px, double y_px) const {
    Sample s;
    Eigen::Vector3d u;
    if (!camera_.RayFromPixel(Eigen::Vector2d(x_px, y_px), &u)) return s;
    s.valid = true;
    const double along = u.dot(center_in_cam_);
    // Distance from the ball's centre to the ray's line: the stable form of
    // the discriminant is r^2 - |C x u|^2 = (r - s)(r + s).
    const double miss_distance = u.cross(center_in_cam_).norm();
    if (along > 0.0 && miss_distance < radius_) {
      const double half_chord = std::sqrt((radius_ - miss_distance) * (radius_ + miss_distance));
      // Near root; the product of the roots is |C|^2 - r^2.
      const double t = power_ / (along + half_chord);
      const Eigen::Vector3d normal = (t * u - center_in_cam_) / radius_;
      const double cos_i = std::clamp(-u.dot(normal), 0.0, 1.0);
      const Eigen::Vector3d reflected = u + 2.0 * cos_i * normal;
      s.hit = true;
      s.cos_incidence = cos_i;
      s.dir_in_env = (env_from_cam_ * reflected).normalized();
    } else {
      s.dir_in_env = env_from_cam_ * u;
    }
    return s;
  }

 private:
  const Camera& camera_;
  Eigen::Vector3d center_in_cam_;
  double radius_;
  double power_;
  Eigen::Matrix3d env_from_cam_;
};

// Renders pixel row y into the radiance and coverage images.
class RowRenderer {
 public:
  RowRenderer(const Scene& scene, const Camera& camera, const Environment& env,
              const Image* background_image)
      : scene_(scene),
        tracer_(scene, camera),
        env_(env),
        background_image_(background_image),
        s_(scene.render.supersample),
        cols_(scene.image.width_px * s_ + 2),
        grid_(static_cast<size_t>(cols_) * (s_ + 2)) {}

  void Render(int y, Image* radiance, Image* coverage) {
    const int w = scene_.image.width_px;
    const double step = 1.0 / s_;
    // Sample (i, j), i in [-1, W S], j in [-1, S]: the pixel's S x S grid
    // plus one ring of neighbours for the footprints.
    for (int j = -1; j <= s_; ++j) {
      const double py = y - 0.5 + (j + 0.5) * step;
      for (int i = -1; i <= w * s_; ++i) {
        At(i, j) = tracer_.Trace(-0.5 + (i + 0.5) * step, py);
      }
    }
    const bool env_background = scene_.background.kind == BackgroundKind::kEnv;
    for (int x = 0; x < w; ++x) {
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      int hits = 0;
      for (int j = 0; j < s_; ++j) {
        for (int i = x * s_; i < (x + 1) * s_; ++i) {
          const Sample& s = At(i, j);
          if (!s.valid || (!s.hit && !env_background)) continue;
          const Eigen::Vector3d value =
              env_.LookupFootprint(s.dir_in_env, Difference(At(i - 1, j), At(i + 1, j), s),
                                   Difference(At(i, j - 1), At(i, j + 1), s));
          if (s.hit) {
            ++hits;
            sum += BallReflectance(scene_.reflectance, s.cos_incidence) * value;
          } else {
            sum += value;
          }
        }
      }
      const int n = s_ * s_;
      if (!env_background) sum += (n - hits) * Background(x, y);
      for (int c = 0; c < 3; ++c) radiance->at(x, y, c) = static_cast<float>(sum[c] / n);
      coverage->at(x, y) = static_cast<float>(static_cast<double>(hits) / n);
    }
  }

 private:
  Sample& At(int i, int j) {
    return grid_[static_cast<size_t>(j + 1) * cols_ + static_cast<size_t>(i + 1)];
  }

  // Central difference of the directions of two neighbours (one-sided when
  // one of them has no ray): the change of direction across one sample.
  static Eigen::Vector3d Difference(const Sample& before, const Sample& after, const Sample& self) {
    if (before.valid && after.valid) return 0.5 * (after.dir_in_env - before.dir_in_env);
    if (after.valid) return after.dir_in_env - self.dir_in_env;
    if (before.valid) return self.dir_in_env - before.dir_in_env;
    return Eigen::Vector3d::Zero();
  }

  Eigen::Vector3d Background(int x, int y) const {
    if (scene_.background.kind == BackgroundKind::kConstant) return scene_.background.rgb;
    const Image& b = *background_image_;
    return Eigen::Vector3d(b.at(x, y, 0), b.at(x, y, 1), b.at(x, y, 2));
  }

  const Scene& scene_;
  Tracer tracer_;
  const Environment& env_;
  const Image* background_image_;
  int s_;
  int cols_;
  std::vector<Sample> grid_;
};

Image LoadBackground(const Scene& scene) {
  const std::string& path = scene.background.file;
  LoadedImage loaded;
  try {
    loaded = ReadImage(path);
  } catch (const InputError& e) {
    throw InputError(std::string("background.file: ") + e.what());
  }
  const Image& img = loaded.image;
  if (img.width != scene.image.width_px || img.height != scene.image.height_px) {
    throw InputError("background.file: " + path + ": is " + std::to_string(img.width) + " x " +
                     std::to_string(img.height) + ", the photo is " +
                     std::to_string(scene.image.width_px) + " x " +
                     std::to_string(scene.image.height_px) + " (they must be equal)");
  }
  Image rgb(img.width, img.height, 3);
  for (int y = 0; y < img.height; ++y) {
    for (int x = 0; x < img.width; ++x) {
      for (int c = 0; c < 3; ++c) {
        const float v = img.at(x, y, img.channels >= 3 ? c : 0);
        if (!std::isfinite(v)) {
          throw InputError("background.file: " + path + ": has non-finite pixel values");
        }
        rgb.at(x, y, c) = std::max(v, 0.0f);
      }
    }
  }
  return rgb;
}

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

// Same file? (Both may not exist yet.)
bool SamePath(const std::string& a, const std::string& b) {
  std::error_code ec;
  const fs::path pa = fs::weakly_canonical(fs::absolute(a), ec);
  const fs::path pb = fs::weakly_canonical(fs::absolute(b), ec);
  return pa == pb;
}

std::string AbsolutePath(const std::string& p) {
  if (p.empty()) return p;
  return fs::absolute(p).lexically_normal().string();
}

const char* ResponseName(ResponseKind kind) {
  switch (kind) {
    case ResponseKind::kLinear:
      return "linear";
    case ResponseKind::kSrgb:
      return "srgb";
    case ResponseKind::kGamma:
      return "gamma";
    case ResponseKind::kTable:
      return "table";
  }
  return "";
}

// Renders the radiance and coverage of `scene` seen by `camera` (the scene's
// camera, or a frame's shifted copy) on `threads` threads.
void RenderRadiance(const Scene& scene, const Camera& camera, const Environment& env,
                    const Image& background, int threads, Image* radiance, Image* coverage) {
  const int w = scene.image.width_px, h = scene.image.height_px;
  *radiance = Image(w, h, 3, Encoding::kLinear);
  *coverage = Image(w, h, 1, Encoding::kLinear);
  // Each row is rendered on its own: the photo is the same at any thread
  // count.
  ParallelFor(
      h, threads,
      [&](size_t begin, size_t end) {
        RowRenderer row(scene, camera, env, &background);
        for (size_t y = begin; y < end; ++y) row.Render(static_cast<int>(y), radiance, coverage);
      },
      /*grain=*/4);
}

}  // namespace

RenderResult Render(const Scene& scene, const RenderOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  if (options.threads < 0 || options.threads > kMaxThreads) {
    throw InputError("threads: must be in [0, " + std::to_string(kMaxThreads) + "] (got " +
                     std::to_string(options.threads) + ")");
  }
  ValidateScene(scene);
  const Environment env = Environment::Create(scene.env);
  Image background;
  if (scene.background.kind == BackgroundKind::kImage) background = LoadBackground(scene);

  const int w = scene.image.width_px, h = scene.image.height_px;
  RenderResult result;
  int threads = options.threads;
  threads = std::min(ResolveThreads(threads), h);
  RenderRadiance(scene, MakeCamera(scene), env, background, threads, &result.radiance,
                 &result.coverage);
  int renders = 1;

  const std::vector<Eigen::Vector2d>& offsets = scene.sensor.frame_offsets_px;
  for (size_t i = 0; i < offsets.size(); ++i) {
    // Frames with the same offset share one render (a zero offset is `radiance`).
    size_t same = i;
    for (size_t k = 0; k < i; ++k) {
      if (offsets[k] == offsets[i]) {
        same = k;
        break;
      }
    }
    if (offsets[i].isZero()) {
      result.frame_radiance.push_back(result.radiance);
    } else if (same < i) {
      result.frame_radiance.push_back(result.frame_radiance[same]);
    } else {
      const Scene frame_scene = SceneOfFrame(scene, static_cast<int>(i));
      Image radiance, coverage;
      RenderRadiance(frame_scene, MakeCamera(frame_scene), env, background, threads, &radiance,
                     &coverage);
      result.frame_radiance.push_back(std::move(radiance));
      ++renders;
    }
  }

  for (size_t i = 0; i < scene.sensor.exposure_times_s.size(); ++i) {
    const Image& radiance = offsets.empty() ? result.radiance : result.frame_radiance[i];
    result.linear_frames.push_back(ExposeFrame(radiance, scene.sensor, static_cast<int>(i)));
  }
  double area = 0.0;
  for (float c : result.coverage.pixels) area += c;
  result.stats.ball_area_px = area;
  result.stats.threads = threads;
  result.stats.samples = static_cast<std::int64_t>(renders) * w * h * scene.render.supersample *
                         scene.render.supersample;
  result.stats.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

OutputPlan PlanOutputs(const Scene& scene, const std::string& out_path,
                       const WriteRenderOptions& options) {
  if (out_path.empty()) throw InputError("out: no output path given");
  const fs::path out(out_path);
  const std::string ext = Lower(out.extension().string());
  int default_bits = 0;
  std::vector<int> allowed;
  if (ext == ".exr" || ext == ".hdr") {
    default_bits = 32;
    allowed = {32};
  } else if (ext == ".jpg" || ext == ".jpeg") {
    default_bits = 8;
    allowed = {8};
  } else if (ext == ".png") {
    default_bits = 8;
    allowed = {8, 16};
  } else if (ext == ".tif" || ext == ".tiff") {
    default_bits = 8;
    allowed = {8, 16, 32};
  } else {
    throw InputError(out_path + ": unknown image extension '" + out.extension().string() +
                     "' (use .png, .jpg, .tif, .exr or .hdr)");
  }
  OutputPlan plan;
  plan.bits = scene.sensor.bits == 0 ? default_bits : scene.sensor.bits;
  if (std::find(allowed.begin(), allowed.end(), plan.bits) == allowed.end()) {
    std::string list;
    for (int b : allowed) list += (list.empty() ? "" : " or ") + std::to_string(b);
    throw InputError(out_path + ": a " + ext.substr(1) + " file cannot hold " +
                     std::to_string(plan.bits) + "-bit pixels (sensor.bits / --bits must be " +
                     list + ")");
  }
  const size_t n = scene.sensor.exposure_times_s.size();
  if (n == 1) {
    plan.image_paths.push_back(out_path);
  } else {
    for (size_t i = 0; i < n; ++i) {
      const fs::path p = out.parent_path() /
                         (out.stem().string() + "_" + std::to_string(i) + out.extension().string());
      plan.image_paths.push_back(p.string());
    }
  }
  plan.truth_path = options.truth_path.empty() ? fs::path(out).replace_extension(".json").string()
                                               : options.truth_path;
  std::error_code ec;
  std::vector<std::string> all = plan.image_paths;
  all.push_back(plan.truth_path);
  // Folder missing, not a folder, not writable; the path a folder or an input.
  for (const std::string& p : all) CheckOutputPath(p);
  for (size_t i = 0; i < all.size(); ++i) {
    for (size_t k = i + 1; k < all.size(); ++k) {
      if (SamePath(all[i], all[k])) {
        throw InputError(all[i] + ": is both an image and the truth file; give --truth");
      }
    }
  }
  std::vector<std::string> inputs = options.protected_inputs;
  if (scene.env.source == EnvSource::kFile) inputs.push_back(scene.env.file);
  if (scene.background.kind == BackgroundKind::kImage) inputs.push_back(scene.background.file);
  for (const std::string& p : all) {
    for (const std::string& in : inputs) {
      if (!in.empty() && SamePath(p, in)) {
        throw OutputError(p + ": would overwrite an input file; choose another output name");
      }
    }
  }
  return plan;
}

std::string TruthJsonText(const Scene& truth_scene, const OutputPlan& plan) {
  Json j = SceneToJson(truth_scene);
  j["generated_by"] = std::string("mirrorball ") + kVersion + " render";
  const fs::path truth_dir = fs::absolute(plan.truth_path).lexically_normal().parent_path();
  Json outputs = Json::array();
  for (size_t i = 0; i < plan.image_paths.size(); ++i) {
    const fs::path image = fs::absolute(plan.image_paths[i]).lexically_normal();
    Json o = Json::object();
    o["file"] = image.lexically_relative(truth_dir).string();
    o["exposure_time_s"] = truth_scene.sensor.exposure_times_s[i];
    o["bits"] = plan.bits;
    o["encoding"] = plan.bits == 32 ? "linear" : ResponseName(truth_scene.sensor.response.kind);
    if (!truth_scene.sensor.frame_offsets_px.empty()) {
      // The frame's own truth: where its camera's principal point and the
      // image of the ball's centre are.
      const Scene frame = SceneOfFrame(truth_scene, static_cast<int>(i));
      const Eigen::Vector2d d = truth_scene.sensor.frame_offsets_px[i];
      o["offset_px"] = Json::array({d.x(), d.y()});
      o["principal_px"] = Json::array({frame.camera.cx_px, frame.camera.cy_px});
      const BallTruth truth = ComputeBallTruth(frame, 0);
      o["ball_center_px"] =
          truth.center_px ? Json::array({truth.center_px->x(), truth.center_px->y()}) : Json();
    }
    outputs.push_back(o);
  }
  j["outputs"] = outputs;
  return FormatJson(j);
}

WrittenRender WriteRender(const Scene& scene, const RenderResult& result,
                          const std::string& out_path, const WriteRenderOptions& options) {
  const OutputPlan plan = PlanOutputs(scene, out_path, options);
  MB_CHECK_EQ(result.linear_frames.size(), scene.sensor.exposure_times_s.size());
  WrittenRender written;
  written.truth_scene = scene;
  written.truth_scene.sensor.bits = plan.bits;
  written.truth_scene.env.file = AbsolutePath(scene.env.file);
  written.truth_scene.background.file = AbsolutePath(scene.background.file);
  const std::string truth_text = TruthJsonText(written.truth_scene, plan);
  const std::string truth_name = fs::path(plan.truth_path).filename().string();

  for (size_t i = 0; i < plan.image_paths.size(); ++i) {
    const Image encoded = EncodeFrame(result.linear_frames[i], scene.sensor.response, plan.bits);
    WriteOptions wo;
    wo.format = plan.bits == 8    ? PixelFormat::kUint8
                : plan.bits == 16 ? PixelFormat::kUint16
                                  : PixelFormat::kFloat;
    const double exposure_s = scene.sensor.exposure_times_s[i];
    wo.attributes["mirrorball:version"] = kVersion;
    wo.attributes["mirrorball:truth"] = truth_name;
    // Tag what is written: a linear response's 8/16-bit codes are linear
    // (WriteImage tags integer files sRGB otherwise, and mirrorball read its
    // own linear render as sRGB). Gamma and table responses keep the sRGB
    // tag, as a camera's JPEG does whatever its tone curve.
    if (plan.bits != 32 && scene.sensor.response.kind == ResponseKind::kLinear) {
      wo.attributes["oiio:ColorSpace"] = "Linear";
      wo.int_attributes["Exif:ColorSpace"] = 65535;  // uncalibrated: not sRGB
    }
    const std::string ext = Lower(fs::path(plan.image_paths[i]).extension().string());
    if (ext == ".png") {
      // OIIO's PNG writer keeps only string attributes (as text chunks), so
      // the float ExposureTime of WriteOptions would be lost; as a string of
      // 17 digits it survives and reads back through ReadImage.
      std::ostringstream os;
      os.precision(17);
      os << exposure_s;
      wo.attributes["ExposureTime"] = os.str();
    } else {
      wo.exposure_time_s = exposure_s;
    }
    if (ext == ".jpg" || ext == ".jpeg") {
      wo.attributes["Compression"] = "jpeg:" + std::to_string(scene.sensor.jpeg_quality);
    }
    WriteImage(plan.image_paths[i], encoded, wo);
    written.image_paths.push_back(plan.image_paths[i]);
  }
  WriteTextFileAtomic(plan.truth_path, truth_text);
  written.truth_path = plan.truth_path;
  return written;
}

}  // namespace mb::synth
