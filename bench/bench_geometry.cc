// ns per direction of the ball's forward and backward maps, and of the camera
// model, with and without distortion. Run: build/bench/bench_geometry
// (medians over repetitions: --benchmark_repetitions=5
//  --benchmark_report_aggregates_only=true).

#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include "core/camera.h"
#include "core/mirror_ball.h"

namespace mb {
namespace {

constexpr int kBatch = 4096;

std::vector<Eigen::Vector3d> RandomDirections(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<Eigen::Vector3d> dirs(n);
  for (auto& d : dirs) d = Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
  return dirs;
}

void BM_BallForwardMap(benchmark::State& state) {
  const double eps = 1.0 / static_cast<double>(state.range(0));
  const MirrorBall ball(Eigen::Vector3d(0.1, 0.05, 1.0), eps);
  const auto dirs = RandomDirections(kBatch, 1);
  for (auto _ : state) {
    for (const auto& d : dirs) benchmark::DoNotOptimize(ball.ViewDirection(d));
  }
  state.SetItemsProcessed(state.iterations() * kBatch);
}
BENCHMARK(BM_BallForwardMap)->Arg(2)->Arg(10)->Arg(100)->Arg(1000000);

void BM_BallBackwardMap(benchmark::State& state) {
  const MirrorBall ball(Eigen::Vector3d(0.1, 0.05, 1.0), 0.1);
  std::vector<Eigen::Vector3d> rays;
  for (const auto& d : RandomDirections(kBatch, 2)) {
    const auto view = ball.ViewDirection(d);
    if (view.visibility == Visibility::kVisible) rays.push_back(view.ray_in_cam);
  }
  for (auto _ : state) {
    for (const auto& r : rays) benchmark::DoNotOptimize(ball.ReflectRay(r));
  }
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(rays.size()));
}
BENCHMARK(BM_BallBackwardMap);

void BM_CameraProject(benchmark::State& state) {
  const bool distorted = state.range(0) != 0;
  const Camera cam(4000, 3000, 3000, 3000, 2000, 1500,
                   distorted ? std::array<double, 5>{-0.1, 0.02, 0.001, 0.001, 0}
                             : std::array<double, 5>{0, 0, 0, 0, 0});
  auto dirs = RandomDirections(kBatch, 3);
  for (auto& d : dirs) d.z() = std::abs(d.z()) + 1.0;
  Eigen::Vector2d px;
  for (auto _ : state) {
    for (const auto& d : dirs) benchmark::DoNotOptimize(cam.PixelFromRay(d, &px));
  }
  state.SetItemsProcessed(state.iterations() * kBatch);
}
BENCHMARK(BM_CameraProject)->Arg(0)->Arg(1);

void BM_CameraUnproject(benchmark::State& state) {
  const bool distorted = state.range(0) != 0;
  const Camera cam(4000, 3000, 3000, 3000, 2000, 1500,
                   distorted ? std::array<double, 5>{-0.1, 0.02, 0.001, 0.001, 0}
                             : std::array<double, 5>{0, 0, 0, 0, 0});
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> ux(0, 3999), uy(0, 2999);
  std::vector<Eigen::Vector2d> pixels(kBatch);
  for (auto& p : pixels) p = Eigen::Vector2d(ux(rng), uy(rng));
  Eigen::Vector3d ray;
  for (auto _ : state) {
    for (const auto& p : pixels) benchmark::DoNotOptimize(cam.RayFromPixel(p, &ray));
  }
  state.SetItemsProcessed(state.iterations() * kBatch);
}
BENCHMARK(BM_CameraUnproject)->Arg(0)->Arg(1);

}  // namespace
}  // namespace mb

BENCHMARK_MAIN();
