// Detection accuracy (and time) on renders with the environment itself
// behind the ball, as every real photo and every other renderer has it: the
// rim reflects what the photo shows beside it, so the outline has little
// contrast there, and the ball's reflection crowds edges just inside it.
//
//   build/bench/detect_env_behind [--repeat N] [--write DIR] samples/hdri/*.exr
//
// For each environment, ball radius (170 and 510 px: 480 x 360 and
// 1440 x 1080 renders, 40-degree lens, ball four radii away) and turn of the
// environment (30, 150, 270 degrees), an 8-bit render with noise, exposed
// for a median luminance of 0.18, is detected with the default options.
// Prints one row per render and the medians and percentiles of the errors
// against the true outline over the balls found (a ball whose centre is more
// than a tenth of its radius off counts as not found). The time of a render
// is the median of N detections (default 1). --write DIR saves each render
// as DIR/ENV_RADIUS_YAW.png (the 8-bit photo detected), to look at or to
// run `mirrorball detect` on.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "capture/detect.h"
#include "core/image.h"
#include "core/image_io.h"
#include "core/mirror_ball.h"
#include "core/outline.h"
#include "synth/render.h"
#include "synth/scene.h"
#include "synth/sensor.h"

namespace {

using mb::DetectBalls;
using mb::DetectResult;
using mb::Ellipse;
using mb::Image;

constexpr double kMeteredLuminance = 0.18;
constexpr double kBallDistanceRadii = 4.0;
constexpr double kLensHfovDeg = 40.0;
constexpr double kMissFraction = 0.1;  // of the radius: a centre further off is a miss

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? NAN : v[v.size() / 2];
}

double Percentile(std::vector<double> v, double p) {
  std::sort(v.begin(), v.end());
  if (v.empty()) return NAN;
  return v[std::min(v.size() - 1, static_cast<size_t>(p * v.size()))];
}

mb::synth::Scene MakeScene(const std::string& env, int scale, double yaw_deg) {
  mb::synth::Scene s;
  s.image.width_px = 480 * scale;
  s.image.height_px = 360 * scale;
  const double f = mb::synth::FocalFromHorizontalFov(s.image.width_px, kLensHfovDeg);
  s.camera.fx_px = s.camera.fy_px = f;
  s.camera.cx_px = (s.image.width_px - 1) / 2.0;
  s.camera.cy_px = (s.image.height_px - 1) / 2.0;
  s.ball.radius = 1.0;
  s.ball.center_in_cam = mb::synth::BallCenterFromPixel(
      s, Eigen::Vector2d(240.3 * scale, 180.6 * scale), kBallDistanceRadii, 1.0);
  s.reflectance.model = mb::synth::ReflectanceModel::kFresnel;
  s.env.source = mb::synth::EnvSource::kFile;
  s.env.file = env;
  s.env.rotation.yaw_deg = yaw_deg;
  s.background.kind = mb::synth::BackgroundKind::kEnv;
  s.sensor.gain = 1.0;
  s.sensor.noise.photons_at_full_scale = 2000.0;
  s.sensor.noise.read_sigma = 0.002;
  s.sensor.seed = 1;
  s.sensor.bits = 8;
  s.render.supersample = 2;
  // Metering on a quarter-size preview.
  mb::synth::Scene meter = s;
  meter.image.width_px = 240;
  meter.image.height_px = 180;
  meter.camera.fx_px = meter.camera.fy_px = f * 240.0 / s.image.width_px;
  meter.camera.cx_px = 119.5;
  meter.camera.cy_px = 89.5;
  meter.render.supersample = 1;
  meter.sensor.exposure_times_s = {1.0};
  mb::synth::RenderOptions ro;
  ro.threads = 2;
  const Image preview = mb::synth::Render(meter, ro).linear_frames[0];
  std::vector<double> luma;
  for (size_t i = 0; i + 2 < preview.pixels.size(); i += 3) {
    luma.push_back(0.2126 * preview.pixels[i] + 0.7152 * preview.pixels[i + 1] +
                   0.0722 * preview.pixels[i + 2]);
  }
  s.sensor.exposure_times_s = {kMeteredLuminance / std::max(Median(luma), 1e-9)};
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  int repeat = 1;
  std::string write_dir;
  std::vector<std::string> envs;
  for (int a = 1; a < argc; ++a) {
    const std::string arg = argv[a];
    if (arg == "--repeat" && a + 1 < argc) {
      repeat = std::max(1, std::atoi(argv[++a]));
    } else if (arg == "--write" && a + 1 < argc) {
      write_dir = argv[++a];
    } else {
      envs.push_back(arg);
    }
  }
  if (envs.empty()) {
    std::fprintf(stderr, "usage: %s [--repeat N] [--write DIR] ENV.exr [ENV.exr ...]\n", argv[0]);
    return 2;
  }
  std::vector<double> center_err, axes_err, center_z, radius_z, times;
  int renders = 0;
  std::printf("%-28s %6s %5s %10s %10s %10s %9s %8s %9s\n", "environment", "radius", "yaw",
              "centre_px", "axes_px", "confidence", "sigma_px", "visible", "detect_ms");
  for (const std::string& env : envs) {
    const std::string name = env.substr(env.find_last_of('/') + 1);
    for (int scale : {1, 3}) {
      for (double yaw : {30.0, 150.0, 270.0}) {
        const mb::synth::Scene s = MakeScene(env, scale, yaw);
        const std::optional<Ellipse> truth = mb::OutlineEllipse(
            mb::synth::MakeCamera(s), mb::MirrorBall::FromCenter(s.ball.center_in_cam, 1.0));
        mb::synth::RenderOptions ro;
        ro.threads = 2;
        const mb::synth::RenderResult rr = mb::synth::Render(s, ro);
        Image photo = mb::synth::EncodeFrame(rr.linear_frames[0], s.sensor.response, 8);
        for (float& v : photo.pixels) v = mb::SrgbToLinear(v);
        photo.encoding = mb::Encoding::kLinear;
        if (!write_dir.empty()) {
          mb::WriteOptions wo;
          wo.format = mb::PixelFormat::kUint8;
          const std::string stem = name.substr(0, name.find_last_of('.'));
          mb::WriteImage(write_dir + "/" + stem + "_" +
                             std::to_string(static_cast<int>(std::lround(170.0 * scale))) + "_" +
                             std::to_string(static_cast<int>(yaw)) + ".png",
                         photo, wo);
        }
        DetectResult r;
        std::vector<double> runs;
        for (int k = 0; k < repeat; ++k) {
          const auto t0 = std::chrono::steady_clock::now();
          r = DetectBalls(photo);
          runs.push_back(
              std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0)
                  .count());
        }
        const double ms = Median(runs);
        ++renders;
        times.push_back(ms);
        const bool found = truth && !r.balls.empty() &&
                           (r.balls[0].ellipse.center_px - truth->center_px).norm() <
                               kMissFraction * truth->semi_minor_px;
        if (!found) {
          std::printf("%-28s %6.0f %5.0f %10s %10s %10s %9s %8s %9.0f\n", name.c_str(),
                      truth ? truth->semi_minor_px : 0.0, yaw, "missed", "-", "-", "-", "-", ms);
          continue;
        }
        const Ellipse& e = r.balls[0].ellipse;
        const double dc = (e.center_px - truth->center_px).norm();
        const double da = std::max(std::abs(e.semi_major_px - truth->semi_major_px),
                                   std::abs(e.semi_minor_px - truth->semi_minor_px));
        center_err.push_back(dc);
        axes_err.push_back(da);
        const double sigma = r.balls[0].center_sigma_px;
        center_z.push_back(dc / std::max(sigma, 1e-12));
        radius_z.push_back(std::abs(e.EquivalentRadius() - truth->EquivalentRadius()) /
                           std::max(r.balls[0].radius_sigma_px, 1e-12));
        std::printf("%-28s %6.0f %5.0f %10.3f %10.3f %10.2f %9.3f %8.2f %9.0f\n", name.c_str(),
                    truth->semi_minor_px, yaw, dc, da, r.balls[0].confidence, sigma,
                    r.balls[0].visible_fraction, ms);
      }
    }
  }
  std::printf("\nfound %zu of %d; over the balls found (px):\n", center_err.size(), renders);
  std::printf("%-8s %8s %8s %8s %8s\n", "", "median", "p75", "p90", "max");
  std::printf("%-8s %8.2f %8.2f %8.2f %8.2f\n", "centre", Median(center_err),
              Percentile(center_err, 0.75), Percentile(center_err, 0.9),
              Percentile(center_err, 1.0));
  std::printf("%-8s %8.2f %8.2f %8.2f %8.2f\n", "axes", Median(axes_err),
              Percentile(axes_err, 0.75), Percentile(axes_err, 0.9), Percentile(axes_err, 1.0));
  // The errors in units of the reported one-sigma uncertainties (for
  // Gaussian errors: the centre's, a 2-D error, has median 1.18 and 99 % under
  // 3.03; the radius's median 0.67 and 99.7 % under 3).
  auto within3 = [](const std::vector<double>& z) {
    return std::count_if(z.begin(), z.end(), [](double v) { return v <= 3.0; });
  };
  std::printf("centre error / center_sigma_px: median %.2f, %td of %zu within 3\n",
              Median(center_z), within3(center_z), center_z.size());
  std::printf("radius error / radius_sigma_px: median %.2f, %td of %zu within 3\n",
              Median(radius_z), within3(radius_z), radius_z.size());
  std::printf("detect time: median %.0f ms\n", Median(times));
  return 0;
}
