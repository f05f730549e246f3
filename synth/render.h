#pragma once
// The renderer of synthetic mirror-ball photos with known truth (docs/algorithms.md, validation):
// the photo a known camera takes of a known ball in a known environment, and the truth file that
// describes it.
//
// Independence: the renderer traces its own rays and must never use the
// pipeline's geometry or resamplers (MirrorBall's forward and backward maps,
// mapgen/), or a comparison with the pipeline would prove nothing. It uses
// only Camera::RayFromPixel (pinhole + OpenCV distortion, tested against
// OpenCV) and the fixed frames of core/frames.h. Per sample:
//   u      = camera.RayFromPixel(p)                            (camera frame, unit)
//   hit    : |C x u| < r and u.C > 0; the near root of |t u - C| = r is
//            t = (|C|^2 - r^2) / (u.C + sqrt(r^2 - |C x u|^2)), both factors
//            without cancellation ((|C| - r)(|C| + r) and (r - s)(r + s));
//   n      = (t u - C) / r,   cos_i = -u.n,   refl = u - 2 (u.n) n;
//   value  = reflectance(cos_i) * env(env_from_world * world_from_cam * refl)
//   miss   : the background (the environment along u, a constant, or an image).
// A missed ray is given the direction u for footprint purposes: at the rim
// the reflection of a grazing ray is u itself, so directions are continuous
// across the outline.
//
// Anti-aliasing and filtering: S x S samples per pixel on a regular grid (box
// filter; the scene's render.supersample). Each sample's footprint in the
// environment is the pair of central differences of the directions of its
// neighbouring samples (the grid extends one sample beyond each pixel); the
// environment is sampled with up to kMaxAnisotropy taps along the longer axis
// of that footprint, each filtered over the shorter one
// (Environment::LookupFootprint in synth/environment.h).
// Near the rim one pixel covers a huge solid angle, which this integrates
// instead of aliasing.
//
// Determinism: rows are independent and the noise is counter-based
// (synth/sensor.h), so the result is bit-identical for any thread count.

#include <cstdint>
#include <string>
#include <vector>

#include "core/image.h"
#include "synth/environment.h"  // kMaxAnisotropy
#include "synth/scene.h"

namespace mb::synth {

struct RenderOptions {
  // Worker threads (rows are shared out); 0: std::thread::hardware_concurrency().
  // In [0, 256]. Default 0. Does not change the result.
  int threads = 0;
};

struct RenderStats {
  double seconds = 0.0;       // wall-clock time of Render
  int threads = 0;            // threads used
  std::int64_t samples = 0;   // primary samples shaded (W * H * S^2 per distinct offset)
  double ball_area_px = 0.0;  // sum of coverage: the ball's area in pixels
};

struct RenderResult {
  // Linear radiance arriving at each pixel (before exposure), box-filtered
  // over the pixel, RGB. Noise-free.
  Image radiance;
  // Fraction of each pixel's samples that hit the ball (1 channel, in [0, 1]).
  Image coverage;
  // With sensor.frame_offsets_px: one per exposure time, the radiance of
  // that frame (rendered by the camera of SceneOfFrame, so shifted by the
  // frame's offset); what its linear frame was exposed from. Empty without
  // offsets (every frame is `radiance`, which is always the scene's own,
  // unshifted camera).
  std::vector<Image> frame_radiance;
  // One per exposure time: the frame's radiance * t * gain plus noise
  // (ExposeFrame), linear and unclipped. What WriteRender encodes and writes.
  std::vector<Image> linear_frames;
  RenderStats stats;
};

// Validates the scene, loads the environment and background, renders. Throws
// InputError (naming the field and file) for bad scenes and unreadable files;
// writes nothing.
RenderResult Render(const Scene& scene, const RenderOptions& options = {});

struct WriteRenderOptions {
  // Where the truth JSON goes. Default (empty): the photo's path with the
  // extension replaced by .json (for a bracket: the name without the _i
  // suffix).
  std::string truth_path;
  // Files that must not be overwritten, e.g. the scene file that was read
  // (env.file and background.file are always protected).
  std::vector<std::string> protected_inputs;
};

// Where WriteRender will write, decided and checked before anything is
// written.
struct OutputPlan {
  // One per exposure: out_path itself for one exposure; for a bracket of N,
  // out_path with "_0" ... "_<N-1>" inserted before the extension
  // (photo.png -> photo_0.png, photo_1.png, ...).
  std::vector<std::string> image_paths;
  std::string truth_path;
  // Bits of the pixel values: sensor.bits, or from the extension when 0
  // (.exr, .hdr: 32; .png, .jpg, .jpeg, .tif, .tiff: 8).
  int bits = 8;
};

// Throws InputError naming the problem: unknown extension, bits the format
// cannot hold (.exr/.hdr need 32, .jpg needs 8, .png 8 or 16), a missing
// output folder, an output that would overwrite an input or another output.
OutputPlan PlanOutputs(const Scene& scene, const std::string& out_path,
                       const WriteRenderOptions& options = {});

struct WrittenRender {
  std::vector<std::string> image_paths;
  std::string truth_path;
  // The scene as written to the truth file: bits resolved, file paths
  // absolute. Rendering it gives the same images.
  Scene truth_scene;
};

// Encodes each frame (EncodeFrame), writes it with its exposure time in the
// metadata (EXIF ExposureTime / EXR expTime) and then the truth JSON: the
// scene in synth/scene_json.h's schema, with derived values and
//   "generated_by": "mirrorball <version> render",
//   "outputs": [{ "file" (relative to the truth file's folder),
//                 "exposure_time_s", "bits", "encoding" ("linear" for float
//                 outputs, else the response type), and with frame offsets
//                 "offset_px", "principal_px" (the frame's principal point)
//                 and "ball_center_px" (the image of the ball's centre in
//                 that frame) }].
// Every check happens before the first byte is written (PlanOutputs); each
// file is written to a temporary name and renamed.
WrittenRender WriteRender(const Scene& scene, const RenderResult& result,
                          const std::string& out_path, const WriteRenderOptions& options = {});

// The truth JSON text WriteRender writes (for a given plan).
std::string TruthJsonText(const Scene& truth_scene, const OutputPlan& plan);

}  // namespace mb::synth
