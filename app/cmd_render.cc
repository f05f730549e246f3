// `mirrorball render`: a synthetic photo of a mirror ball with known truth.
// The flags fill pipeline/render_job.h's options; RunRenderJob does the rest.

#include <iostream>
#include <memory>
#include <string>

#include <CLI/CLI.hpp>

#include "app/commands.h"
#include "pipeline/render_job.h"

namespace mb::app {

void AddRenderCommand(CLI::App& app) {
  CLI::App* cmd = app.add_subcommand(
      "render",
      "Render the photo a known camera takes of a mirror ball in a known environment, with a\n"
      "truth JSON beside it (the same schema as --scene, so the truth re-renders the photo).\n"
      "Flags override the fields of --scene. See synth/scene_json.h for the schema.");
  auto flags = std::make_shared<RenderJobOptions>();
  cmd->add_option("--out", flags->out,
                  "Output photo: .png, .jpg, .tif (8/16-bit, response curve), .exr, .hdr "
                  "(float, linear). A bracket writes NAME_0.ext, NAME_1.ext, ...")
      ->required();
  cmd->add_option("--scene", flags->scene, "Scene or truth JSON file to start from");
  auto* env = cmd->add_option("--env", flags->env,
                              "Lat-long environment image (OpenEXR LatLongMap convention)");
  auto* gen = cmd->add_option("--env-generator", flags->env_generator,
                              "Built-in environment: constant[:V|:R,G,B], direction "
                              "(RGB = (d + 1) / 2 in the env frame), checker, sky (with sun)");
  env->excludes(gen);
  cmd->add_option("--size", flags->size,
                  "Image size WIDTHxHEIGHT (default 512x512). Without --scene the camera is "
                  "centred with the default field of view; with --scene its fields are kept");
  auto* focal =
      cmd->add_option("--focal-px", flags->focal_px,
                      "Focal length in pixels, fx = fy (default 1000 * width / 512: 28.7 deg)");
  auto* fov = cmd->add_option("--fov-deg", flags->fov_deg, "Horizontal field of view, degrees");
  focal->excludes(fov);
  cmd->add_option("--principal", flags->principal,
                  "Principal point X,Y in pixels (default: the image centre)");
  cmd->add_option("--distortion", flags->distortion, "OpenCV distortion k1,k2,p1,p2[,k3]");
  auto* center = cmd->add_option("--ball-center", flags->ball_center,
                                 "Ball centre X,Y,Z in the camera frame (x right, y down, z "
                                 "forward; default 0,0,10)");
  cmd->add_option("--ball-radius", flags->ball_radius, "Ball radius, same unit (default 1)");
  auto* pixel = cmd->add_option("--ball-pixel", flags->ball_pixel,
                                "Place the ball's centre at pixel X,Y (with --distance-ratio)");
  center->excludes(pixel);
  cmd->add_option("--distance-ratio", flags->distance_ratio,
                  "Distance of the ball's centre in ball radii (> 1)");
  cmd->add_option("--env-rotate", flags->env_rotate,
                  "Environment rotation yaw,pitch,roll in degrees (world -> env frame, "
                  "core/frames.h)");
  cmd->add_option("--background", flags->background,
                  "What is seen around the ball: env (default), constant:V|R,G,B, or an image "
                  "FILE of the photo's size");
  cmd->add_option("--reflectance", flags->reflectance,
                  "Ball reflectance: constant:V (default 1) or fresnel:N,K (conductor)");
  auto* exposure = cmd->add_option("--exposure", flags->exposure, "Exposure time, s (default 1)");
  auto* bracket =
      cmd->add_option("--bracket", flags->bracket, "Exposure times T1,T2,... in s: one file each");
  exposure->excludes(bracket);
  cmd->add_option("--frame-offsets", flags->frame_offsets,
                  "Camera shake: DX0,DY0,DX1,DY1,... pixels, the translation of each frame's "
                  "image (rendered exactly, as a shift of the principal point)");
  cmd->add_option("--gain", flags->gain, "Sensor value per radiance * second (default 1)");
  cmd->add_option("--response", flags->response,
                  "Camera response for 8/16-bit outputs: linear, srgb (default), gamma:G, or a "
                  "table FILE (encoded values at linear i/(N-1))");
  cmd->add_option("--noise", flags->noise,
                  "Noise PHOTONS,READ_SIGMA: photo-electrons at full scale (0 = no shot noise) "
                  "and read noise sigma in units of full scale");
  cmd->add_option("--seed", flags->seed, "Noise seed (default 0)");
  cmd->add_option("--bits", flags->bits,
                  "8, 16 or 32 (float); default from the extension (.exr/.hdr 32, else 8)");
  cmd->add_option("--supersample", flags->supersample,
                  "Samples per pixel along each axis, 1 to 16 (default 4)");
  cmd->add_option("--jpeg-quality", flags->jpeg_quality, "JPEG quality 1-100 (default 95)");
  cmd->add_option("--threads", flags->threads,
                  "Worker threads, 0 = all cores (the result does not depend on it)");
  cmd->add_option("--truth", flags->truth,
                  "Truth JSON path (default: the photo's path with .json)");
  SetAction(cmd, [flags]() { std::cout << RunRenderJob(*flags); });
}

}  // namespace mb::app
