#pragma once
// The scene of a synthetic mirror-ball photo with known truth (docs/algorithms.md, validation): a
// camera, a ball, an environment, the ball's reflectance, what is seen around the ball, and the
// sensor that turns radiance into pixels.
//
// Frames and units (docs/conventions.md; written once here for synth/):
// - Photo pixels and camera frame: OpenCV's (core/camera.h): x right, y down,
//   z forward, the centre of pixel (0, 0) at (0, 0).
// - World frame: core/frames.h, X_world = x_cam, Y_world = -y_cam,
//   Z_world = -z_cam (+Z points back at the photographer).
// - Environment frame: the frame of the environment's own lat-long file (or
//   generator). A direction in the world frame is turned into it by
//     dir_in_env = env_from_world * dir_in_world,
//     env_from_world = RotationFromYawPitchRoll(yaw, pitch, roll)  (or a matrix),
//   so a reflected ray computed in the camera frame is looked up at
//   env_from_world * WorldFromCam() * dir_in_cam. With the identity rotation
//   the environment file's centre column (+Z) is what the centre of the ball
//   shows.
// - Lengths of the ball (centre, radius) are in any one unit; only their ratio
//   matters for the image. Radiance is linear, scene-referred, RGB.
//
// The same structure is read from and written to JSON (synth/scene_json.h);
// a truth file written by WriteRender (synth/render.h) is a scene file that
// re-renders the same photo, plus derived values and the list of outputs.

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/camera.h"
#include "core/outline.h"

namespace mb::synth {

struct ImageSize {
  int width_px = 512;   // > 0, <= kMaxImageSide. Default 512.
  int height_px = 512;  // > 0, <= kMaxImageSide. Default 512.
};

// Default focal length per image width: 1000 px at the default 512 px, a
// 28.7 degree horizontal field of view. Scenes of another width read from
// JSON or built by the CLI without a focal length keep that field of view.
inline constexpr double kDefaultFocalPerWidth = 1000.0 / 512.0;

// The pinhole camera and OpenCV distortion (core/camera.h).
struct Intrinsics {
  double fx_px = 1000.0;  // focal length in pixels, > 0. Default 1000 (see above).
  double fy_px = 1000.0;  // focal length in pixels, > 0. Default 1000.
  double cx_px = 255.5;   // principal point, pixels. Default 255.5 (centre of 512 px).
  double cy_px = 255.5;   // principal point, pixels. Default 255.5.
  // OpenCV k1, k2, p1, p2, k3. Default none.
  std::array<double, 5> distortion = {0.0, 0.0, 0.0, 0.0, 0.0};
};

struct BallSpec {
  // Centre of the ball in the camera frame (x right, y down, z forward), in
  // the unit of `radius`. Default (0, 0, 10): on the optical axis at 10 radii.
  Eigen::Vector3d center_in_cam = Eigen::Vector3d(0.0, 0.0, 10.0);
  double radius = 1.0;  // > 0, same unit as center_in_cam. Default 1.
};

enum class ReflectanceModel {
  kConstant,  // the same fraction at every incidence angle
  kFresnel,   // unpolarised Fresnel reflectance of a conductor with index n + i k
};

struct ReflectanceSpec {
  ReflectanceModel model = ReflectanceModel::kConstant;  // Default constant.
  double value = 1.0;  // kConstant: fraction in [0, 1]. Default 1 (a perfect mirror).
  // kFresnel: complex refractive index n + i k (n > 0, k >= 0). Defaults:
  // chromium at about 550 nm (reflectance 0.55 at normal incidence).
  double n = 3.17;
  double k = 3.30;
};

enum class EnvSource {
  kFile,       // a lat-long image in OpenEXR's LatLongMap convention
  kConstant,   // the same radiance from every direction
  kDirection,  // radiance = 0.5 (d + 1) for the unit direction d in the env frame
  kChecker,    // lat/long checkerboard with grid lines
  kSky,        // smooth sky gradient plus a small, very bright sun
};

// kChecker: cells of `cell_deg` in latitude and longitude (cells are
// separated at multiples of cell_deg from lon = 0, lat = 0), lines of
// `line_deg` centred on the cell boundaries.
struct CheckerParams {
  double cell_deg = 10.0;  // > 0, must divide 180 exactly. Default 10.
  double line_deg = 0.5;   // in [0, cell_deg). Default 0.5 (0 = no lines).
  Eigen::Vector3d rgb_a = Eigen::Vector3d(0.8, 0.8, 0.8);      // cells with even parity
  Eigen::Vector3d rgb_b = Eigen::Vector3d(0.2, 0.2, 0.2);      // cells with odd parity
  Eigen::Vector3d line_rgb = Eigen::Vector3d(1.0, 0.1, 0.05);  // the grid lines
};

// kSky, in the environment frame (Y up): above the horizon
//   L = horizon + (zenith - horizon) * y,
// below it L = ground + (horizon - ground) * (1 + y)^8 (continuous at y = 0),
// for the unit direction's y; plus the sun, a uniform disc.
struct SkyParams {
  Eigen::Vector3d zenith_rgb = Eigen::Vector3d(0.45, 0.65, 1.2);
  Eigen::Vector3d horizon_rgb = Eigen::Vector3d(1.2, 1.15, 1.05);
  Eigen::Vector3d ground_rgb = Eigen::Vector3d(0.3, 0.27, 0.24);
  // Direction towards the sun in the env frame (any non-zero length).
  // Default 37 deg above the horizon, behind the photographer and to the
  // right (+Z, +X), so that the ball shows it with the identity rotation.
  Eigen::Vector3d sun_dir_in_env = Eigen::Vector3d(0.35, 0.6, 0.72);
  Eigen::Vector3d sun_rgb = Eigen::Vector3d(50000.0, 50000.0, 50000.0);  // radiance, >= 0
  double sun_diameter_deg = 0.53;  // angular diameter, in (0, 20]. Default 0.53 (the sun).
};

// Rotation from the world frame to the environment's own frame.
struct EnvRotation {
  // true: env_from_world = RotationFromYawPitchRoll(yaw, pitch, roll)
  // (core/frames.h). false: `matrix` is env_from_world. Default true.
  bool from_yaw_pitch_roll = true;
  double yaw_deg = 0.0;    // Default 0.
  double pitch_deg = 0.0;  // Default 0.
  double roll_deg = 0.0;   // Default 0.
  // Row-major in JSON; must be a rotation (orthonormal, det +1) to 1e-6.
  Eigen::Matrix3d matrix = Eigen::Matrix3d::Identity();

  Eigen::Matrix3d EnvFromWorld() const;
};

struct EnvSpec {
  EnvSource source = EnvSource::kConstant;  // Default constant.
  std::string file;    // kFile: the lat-long image (EXR, HDR, ...). Required for kFile.
  double scale = 1.0;  // multiplies the radiance of every source, >= 0. Default 1.
  Eigen::Vector3d constant_rgb = Eigen::Vector3d(1.0, 1.0, 1.0);  // kConstant radiance
  CheckerParams checker;
  SkyParams sky;
  EnvRotation rotation;
};

enum class BackgroundKind {
  kEnv,       // the environment itself, seen directly along each view ray
  kConstant,  // a constant radiance
  kImage,     // a given linear image of exactly the photo's size
};

struct BackgroundSpec {
  BackgroundKind kind = BackgroundKind::kEnv;            // Default: the environment.
  Eigen::Vector3d rgb = Eigen::Vector3d(0.0, 0.0, 0.0);  // kConstant radiance, >= 0
  std::string file;  // kImage: read linear (sRGB-decoded if it is an 8/16-bit file)
};

enum class ResponseKind {
  kLinear,  // encoded = linear
  kSrgb,    // IEC 61966-2-1 (core/image.h LinearToSrgb)
  kGamma,   // encoded = linear^(1 / gamma)
  kTable,   // piecewise linear through table[i] at linear = i / (N - 1)
};

// The camera response curve: sensor value in [0, 1] (after clipping) to the
// encoded value in [0, 1] that is quantised. Applied to 8- and 16-bit
// outputs only; float outputs are linear.
struct ResponseSpec {
  ResponseKind kind = ResponseKind::kSrgb;  // Default sRGB.
  double gamma = 2.2;                       // kGamma: > 0. Default 2.2.
  std::vector<double> table;                // kTable: >= 2 values in [0, 1], non-decreasing
};

// Noise in the linear sensor value v = radiance * exposure_time * gain, where
// v = 1 is full scale (the clipping point of integer outputs):
//   v_noisy = Poisson(v * photons_at_full_scale) / photons_at_full_scale
//             + Normal(0, read_sigma).
struct NoiseSpec {
  // Photo-electrons at full scale, >= 0; 0 turns shot noise off. Default 0.
  double photons_at_full_scale = 0.0;
  // Standard deviation of the read noise in units of full scale, >= 0.
  // Default 0 (off).
  double read_sigma = 0.0;
};

struct SensorSpec {
  // One photo per exposure time (seconds, > 0); more than one is a bracket.
  // Default {1}.
  std::vector<double> exposure_times_s = {1.0};
  double gain = 1.0;  // sensor value per (radiance * second), > 0. Default 1.
  ResponseSpec response;
  NoiseSpec noise;
  // Seed of the noise. The noise of a sample depends only on (seed, frame,
  // pixel, channel), so it is the same for any thread count. Default 0.
  std::uint64_t seed = 0;
  // 8 or 16 (integer, clipped at 1, response curve, quantised) or 32 (float,
  // linear, unclipped). 0: chosen from the output file's extension by
  // WriteRender (.exr, .hdr: 32; others: 8). Default 0.
  int bits = 0;
  int jpeg_quality = 95;  // JPEG outputs only, in [1, 100]. Default 95.
  // Camera shake of a hand-held bracket: a translation of each frame's image,
  // [dx, dy] pixels per exposure time. Frame i is rendered with the principal
  // point moved by frame_offsets_px[i], so whatever the scene's camera images
  // at pixel p, frame i images at p + frame_offsets_px[i], exactly (with or
  // without distortion); SceneOfFrame gives that frame's camera and truth.
  // Empty (default): no offsets. Otherwise one per exposure time, each
  // component finite and at most kMaxFrameOffsetPx in magnitude; not with an
  // image background (it is fixed to the pixel grid and would not move).
  std::vector<Eigen::Vector2d> frame_offsets_px;
};

struct RenderSettings {
  // Samples per pixel along each axis (a regular S x S grid, box filter).
  // In [1, 16]. Default 4. Part of the scene, not of the run options, so that
  // a truth file re-renders the same image.
  int supersample = 4;
};

struct Scene {
  ImageSize image;
  Intrinsics camera;
  BallSpec ball;
  ReflectanceSpec reflectance;
  EnvSpec env;
  BackgroundSpec background;
  SensorSpec sensor;
  RenderSettings render;
};

inline constexpr int kMaxImageSide = 32768;           // pixels
inline constexpr double kMaxImageMegapixels = 256.0;  // width * height / 1e6
inline constexpr int kMaxSupersample = 16;
inline constexpr int kMaxExposures = 64;
inline constexpr double kMaxFrameOffsetPx = 1000.0;  // per component of sensor.frame_offsets_px

// Throws InputError naming the field (as in the JSON: "ball.center_in_cam")
// and the problem: nonsensical intrinsics or sizes, a ball behind the camera,
// reaching behind it, or enclosing it, a ball completely outside the frame,
// bad generator, reflectance or sensor parameters. Does not open files
// (Render does, before anything is written).
void ValidateScene(const Scene& scene);

// Empty when ComputeBallTruth can use the ball (whatever the camera), else
// "ball.center_in_cam: <problem>" (or ball.radius): a centre or
// radius that is not finite, the camera inside the ball or touching it, a
// ball behind the camera or reaching behind it, one absurdly far
// (radius / distance below MirrorBall::kMinInputEps, or a distance that
// overflows).
std::string BallGeometryError(const BallSpec& ball);

// The camera of the scene. ValidateScene first (a bad camera is a CHECK here).
Camera MakeCamera(const Scene& scene);

// The offset of frame `frame_index` (zero without sensor.frame_offsets_px).
Eigen::Vector2d FrameOffsetPx(const SensorSpec& sensor, int frame_index);

// The single-exposure scene of one frame of a bracket: the principal point
// moved by the frame's offset, that frame's exposure time, no offsets. Its
// camera and ComputeBallTruth are the frame's truth. (Its noise differs from
// the bracket's frame: the noise depends on the frame index.)
Scene SceneOfFrame(const Scene& scene, int frame_index);

// Focal length in pixels for a horizontal field of view (degrees, in (0, 180)).
double FocalFromHorizontalFov(int width_px, double hfov_deg);

// The centre of a ball whose centre is imaged at `center_px` (with the
// camera's distortion) at `distance_over_radius` radii from the camera.
// Throws InputError when the pixel cannot be unprojected or the ratio is not
// above 1.
Eigen::Vector3d BallCenterFromPixel(const Scene& scene, const Eigen::Vector2d& center_px,
                                    double distance_over_radius, double radius);

// What the ball looks like, derived from the scene (written to the truth file).
struct BallTruth {
  double eps = 0.0;                                        // r / |C| = sin(angular radius)
  double distance_over_radius = 0.0;                       // |C| / r
  double angular_radius_deg = 0.0;                         // asin(eps)
  Eigen::Vector3d axis_in_cam = Eigen::Vector3d::UnitZ();  // C / |C|
  // The image of the ball's centre (with distortion); not the ellipse centre.
  std::optional<Eigen::Vector2d> center_px;
  // The outline ellipse (core/outline.h); nullopt when the camera has
  // distortion (the outline is then not an ellipse) or it is unbounded.
  std::optional<Ellipse> outline_ellipse;
  // Projected outline points (with distortion), at azimuths phi_k = 360 k / N
  // deg about the axis, phi = 0 towards +x_cam, increasing towards +y_cam;
  // nullopt where the lens model cannot project the point.
  std::vector<std::optional<Eigen::Vector2d>> outline_points_px;
};

// Requires a ball in front of the camera with the camera outside it
// (ValidateScene's geometry checks); CHECKs otherwise.
BallTruth ComputeBallTruth(const Scene& scene, int num_outline_points = 360);

// JSON text in the schema of synth/scene_json.h, for callers that do not use
// nlohmann::json. `source_name` names the text in messages (a file name).
// Relative file paths are kept as they are.
Scene SceneFromJsonText(const std::string& text, const std::string& source_name);
std::string SceneToJsonText(const Scene& scene);  // pretty-printed, 2 spaces

// Reads a scene (or truth) file. Relative paths inside it (env.file,
// background.file) are taken relative to the file's folder. Throws
// InputError naming the file and field.
Scene ReadSceneFile(const std::string& path);

}  // namespace mb::synth
