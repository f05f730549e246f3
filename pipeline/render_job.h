#pragma once
// `mirrorball render`: a synthetic photo of a mirror ball with known truth
// (synth/render.h). The scene is the defaults, then the --scene file, then
// each option overriding its field. Options are the text the command line
// gives, so that every message names the flag and its whole value
// ("--bracket 0.1,,0.2: '' is not a finite number").

#include <string>

#include "synth/scene.h"

namespace mb {

struct RenderJobOptions {
  std::string out;    // the photo (a bracket: NAME_0.ext, NAME_1.ext, ...)
  std::string scene;  // a scene or truth JSON to start from; empty: the defaults
  std::string env;
  std::string env_generator;
  std::string size;
  std::string focal_px;
  std::string fov_deg;
  std::string principal;
  std::string distortion;
  std::string ball_center;
  std::string ball_radius;
  std::string ball_pixel;
  std::string distance_ratio;
  std::string env_rotate;
  std::string background;
  std::string reflectance;
  std::string exposure;
  std::string bracket;
  std::string frame_offsets;
  std::string gain;
  std::string response;
  std::string noise;
  std::string seed;
  std::string bits;
  std::string supersample;
  std::string jpeg_quality;
  std::string truth;
  int threads = 0;  // 0: all cores; the result does not depend on it
};

// The scene the options describe. Throws InputError naming the flag.
synth::Scene SceneFromRenderOptions(const RenderJobOptions& options);

// Validates the scene, checks every output before rendering, renders and
// writes the photo(s) and the truth JSON; returns the summary for the user
// (a few lines: the ball, the time, the files written).
std::string RunRenderJob(const RenderJobOptions& options);

}  // namespace mb
