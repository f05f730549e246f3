// Speed of the map projections: ns per direction for DirFromPixel and
// PixelFromDir of each map type, over a fixed batch of 4096 inputs (so the
// loop is the projection, not the random number generator).
//
// items_per_second is directions per second; time per iteration / 4096 is
// the cost of one direction.

#include <benchmark/benchmark.h>

#include <memory>
#include <random>
#include <vector>

#include "mapgen/projection.h"

namespace mb {
namespace {

constexpr int kBatch = 4096;

// Map sizes typical of outputs: a 2k lat-long, 512 px cube faces, 1k discs.
std::unique_ptr<MapProjection> MakeBenchProjection(MapType type) {
  switch (type) {
    case MapType::kLatLong:
      return MakeProjection(type, 1024);
    case MapType::kCube:
    case MapType::kCubeHorizontalCross:
    case MapType::kCubeVerticalCross:
      return MakeProjection(type, 512);
    case MapType::kAngular:
    case MapType::kSphere:
      return MakeProjection(type, 1024);
  }
  return nullptr;
}

std::vector<Eigen::Vector3d> RandomDirs() {
  std::mt19937 rng(12345);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::vector<Eigen::Vector3d> dirs(kBatch);
  for (Eigen::Vector3d& d : dirs) d = Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
  return dirs;
}

void BM_PixelFromDir(benchmark::State& state, MapType type) {
  const auto proj = MakeBenchProjection(type);
  const std::vector<Eigen::Vector3d> dirs = RandomDirs();
  for (auto _ : state) {
    for (const Eigen::Vector3d& dir : dirs) benchmark::DoNotOptimize(proj->PixelFromDir(dir));
  }
  state.SetItemsProcessed(state.iterations() * kBatch);
}

void BM_DirFromPixel(benchmark::State& state, MapType type) {
  const auto proj = MakeBenchProjection(type);
  // Pixels that hold a direction (the disc, the faces of a cross), so that
  // the early exit for empty pixels does not flatter the numbers.
  std::vector<Eigen::Vector2d> pixels;
  for (const Eigen::Vector3d& dir : RandomDirs()) pixels.push_back(proj->PixelFromDir(dir));
  Eigen::Vector3d dir;
  for (auto _ : state) {
    for (const Eigen::Vector2d& px : pixels) {
      benchmark::DoNotOptimize(proj->DirFromPixel(px, &dir));
      benchmark::DoNotOptimize(dir);
    }
  }
  state.SetItemsProcessed(state.iterations() * kBatch);
}

BENCHMARK_CAPTURE(BM_DirFromPixel, latlong, MapType::kLatLong);
BENCHMARK_CAPTURE(BM_PixelFromDir, latlong, MapType::kLatLong);
BENCHMARK_CAPTURE(BM_DirFromPixel, cube, MapType::kCube);
BENCHMARK_CAPTURE(BM_PixelFromDir, cube, MapType::kCube);
BENCHMARK_CAPTURE(BM_DirFromPixel, cube_hcross, MapType::kCubeHorizontalCross);
BENCHMARK_CAPTURE(BM_PixelFromDir, cube_hcross, MapType::kCubeHorizontalCross);
BENCHMARK_CAPTURE(BM_DirFromPixel, cube_vcross, MapType::kCubeVerticalCross);
BENCHMARK_CAPTURE(BM_PixelFromDir, cube_vcross, MapType::kCubeVerticalCross);
BENCHMARK_CAPTURE(BM_DirFromPixel, angular, MapType::kAngular);
BENCHMARK_CAPTURE(BM_PixelFromDir, angular, MapType::kAngular);
BENCHMARK_CAPTURE(BM_DirFromPixel, sphere, MapType::kSphere);
BENCHMARK_CAPTURE(BM_PixelFromDir, sphere, MapType::kSphere);

}  // namespace
}  // namespace mb

BENCHMARK_MAIN();
