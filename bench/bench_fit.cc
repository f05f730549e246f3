// Speed of the outline fits (calibrate/): one ball with fixed intrinsics
// (the target: <= 20 ms median), one ball with the focal length
// fitted, the automatic model choice for one ball and for three photos with
// distortion. Edge points as the detector gives them on a 24 MP photo: about
// one per pixel of perimeter, at most 2000 (DetectOptions::max_normals), with
// 0.15 px of noise. Not a test: see calibrate/*_test.cc.
//
//   build/bench/bench_fit --benchmark_repetitions=5 --benchmark_report_aggregates_only=true

#include <cmath>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include "calibrate/camera_fit.h"
#include "calibrate/cone_fit.h"
#include "calibrate/model_selection.h"

namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

mb::MirrorBall BallAt(double off_axis_deg, double toward_deg, double eps) {
  const double t = off_axis_deg / kRadToDeg, p = toward_deg / kRadToDeg;
  return mb::MirrorBall(
      Eigen::Vector3d(std::sin(t) * std::cos(p), std::sin(t) * std::sin(p), std::cos(t)), eps);
}

std::vector<Eigen::Vector2d> Outline(const mb::Camera& cam, const mb::MirrorBall& ball, int n,
                                     unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.15);
  const double gamma = std::asin(ball.eps());
  std::vector<Eigen::Vector2d> out;
  for (int i = 0; i < n; ++i) {
    const double phi = 2.0 * M_PI * (i + 0.5) / n;
    auto ray = [&](double angle) {
      return Eigen::Vector3d(std::cos(angle) * ball.axis_in_cam() +
                             std::sin(angle) *
                                 (std::cos(phi) * ball.e1() + std::sin(phi) * ball.e2()));
    };
    Eigen::Vector2d p, q;
    cam.PixelFromRay(ray(gamma), &p);
    cam.PixelFromRay(ray(gamma * 1.001), &q);
    out.push_back(p + noise(rng) * (q - p).normalized());
  }
  return out;
}

// A 24 MP camera (6000 x 4000, 35 mm-equivalent 35 mm) and a ball of radius
// ~500 px 20 degrees off axis: 2000 edge points.
const mb::Camera kCamera(6000, 4000, 5000, 5000, 2999.5, 1999.5);

void BM_FitOneBallFixedIntrinsics(benchmark::State& state) {
  const auto edges = Outline(kCamera, BallAt(20.0, 30.0, 0.1), 2000, 1);
  for (auto _ : state) {
    const mb::ConeFitResult fit = mb::FitOutlineCone(kCamera, edges);
    benchmark::DoNotOptimize(fit.eps);
    if (!fit.converged) state.SkipWithError("did not converge");
  }
}
BENCHMARK(BM_FitOneBallFixedIntrinsics)->Unit(benchmark::kMillisecond);

void BM_FitOneBallAndFocal(benchmark::State& state) {
  const auto edges = Outline(kCamera, BallAt(20.0, 30.0, 0.1), 2000, 1);
  const mb::Camera start(6000, 4000, 5500, 5500, 2999.5, 1999.5);  // 10 % off
  const mb::CameraFitResult fixed = mb::FitCameraAndBalls(start, {}, {edges}, {});
  mb::FreeIntrinsics free;
  free.focal = true;
  for (auto _ : state) {
    const mb::CameraFitResult fit =
        mb::FitCameraAndBalls(start, free, {edges}, {fixed.balls[0].cone});
    benchmark::DoNotOptimize(fit.camera.fx());
    if (!fit.converged) state.SkipWithError("did not converge");
  }
}
BENCHMARK(BM_FitOneBallAndFocal)->Unit(benchmark::kMillisecond);

void BM_ChooseModelOneBall(benchmark::State& state) {
  const auto edges = Outline(kCamera, BallAt(20.0, 30.0, 0.1), 2000, 1);
  mb::IntrinsicsPrior prior;
  prior.camera = mb::Camera(6000, 4000, 5500, 5500, 2999.5, 1999.5);
  prior.focal_sigma_rel = 0.5;
  for (auto _ : state) {
    const mb::ModelSelectionResult r = mb::SelectCameraModel(prior, {edges});
    benchmark::DoNotOptimize(r.fit.camera.fx());
    if (!r.ok) state.SkipWithError("failed");
  }
}
BENCHMARK(BM_ChooseModelOneBall)->Unit(benchmark::kMillisecond);

void BM_ChooseModelThreePhotosWithDistortion(benchmark::State& state) {
  const mb::Camera truth(6000, 4000, 3000, 3000, 3010.0, 1990.0, {-0.1, 0, 0, 0, 0});
  const std::vector<std::vector<Eigen::Vector2d>> edges = {
      Outline(truth, BallAt(1.0, 0.0, 0.1), 2000, 1),
      Outline(truth, BallAt(25.0, 30.0, 0.1), 2000, 2),
      Outline(truth, BallAt(40.0, 210.0, 0.1), 2000, 3)};
  mb::IntrinsicsPrior prior;
  prior.camera = mb::Camera(6000, 4000, 3300, 3300, 2999.5, 1999.5);
  prior.focal_sigma_rel = 0.5;
  for (auto _ : state) {
    const mb::ModelSelectionResult r = mb::SelectCameraModel(prior, edges);
    benchmark::DoNotOptimize(r.fit.camera.fx());
    if (!r.ok) state.SkipWithError("failed");
  }
}
BENCHMARK(BM_ChooseModelThreePhotosWithDistortion)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
