// Speed of ball detection on a 24-megapixel photo (6000 x 4000, linear RGB
// float, as ReadImage returns it): a textured ball of radius 1200 px on a
// shaded, noisy background. Not a test: see capture/detect_test.cc.
//
// The counters report the median stage times of the runs (ms), in order:
// pyramid (the one pass over the photo), candidates (circle voting), coarse
// (consensus outlines and passes on the candidates' levels), fine (finer
// levels and the photo's pixels for the best candidates), rank; and, across
// coarse and fine, edges (profiles) and fit (robust ellipse fits), summed
// over threads.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include <benchmark/benchmark.h>

#include "capture/detect.h"

namespace {

float Hash01(uint64_t i) {
  i ^= i >> 33;
  i *= 0xff51afd7ed558ccdULL;
  i ^= i >> 33;
  i *= 0xc4ceb9fe1a85ec53ULL;
  i ^= i >> 33;
  return static_cast<float>(i >> 40) / static_cast<float>(1 << 24);
}

const mb::Image& Photo24Mp() {
  static const mb::Image photo = [] {
    constexpr int kW = 6000, kH = 4000;
    constexpr double kCx = 3210.3, kCy = 1890.7, kR = 1200.0;
    mb::Image img(kW, kH, 3, mb::Encoding::kLinear);
    for (int y = 0; y < kH; ++y) {
      for (int x = 0; x < kW; ++x) {
        const double d = std::hypot(x - kCx, y - kCy);
        const double cover = std::clamp(kR - d + 0.5, 0.0, 1.0);
        const double inside = 0.45 + 0.35 * std::sin(0.02 * x) * std::cos(0.017 * y);
        const double outside = 0.12 + 0.08 * y / kH;
        const double v = cover * inside + (1.0 - cover) * outside;
        for (int c = 0; c < 3; ++c) {
          const uint64_t k = (static_cast<uint64_t>(y) * kW + x) * 3 + c;
          img.at(x, y, c) = static_cast<float>(v + 0.01 * (Hash01(k) - 0.5));
        }
      }
    }
    return img;
  }();
  return photo;
}

void BM_DetectBalls24Mp(benchmark::State& state) {
  const mb::Image& photo = Photo24Mp();
  mb::DetectOptions options;
  options.threads = static_cast<int>(state.range(0));
  std::vector<mb::DetectTimings> runs;
  for (auto _ : state) {
    const mb::DetectResult r = mb::DetectBalls(photo, options);
    benchmark::DoNotOptimize(r.balls.size());
    runs.push_back(r.timings);
  }
  auto median = [&](double mb::DetectTimings::*field) {
    std::vector<double> v;
    for (const mb::DetectTimings& t : runs) v.push_back(t.*field);
    std::sort(v.begin(), v.end());
    return v.empty() ? 0.0 : v[v.size() / 2];
  };
  state.counters["pyramid_ms"] = median(&mb::DetectTimings::pyramid_ms);
  state.counters["candidates_ms"] = median(&mb::DetectTimings::candidates_ms);
  state.counters["coarse_ms"] = median(&mb::DetectTimings::coarse_ms);
  state.counters["fine_ms"] = median(&mb::DetectTimings::fine_ms);
  state.counters["edges_ms"] = median(&mb::DetectTimings::edges_ms);
  state.counters["fit_ms"] = median(&mb::DetectTimings::fit_ms);
  state.counters["rank_ms"] = median(&mb::DetectTimings::rank_ms);
  state.counters["total_ms"] = median(&mb::DetectTimings::total_ms);
}
// CPU time is that of the whole process (all threads): on a shared machine
// it is the steadier figure, real time the one the target is about.
BENCHMARK(BM_DetectBalls24Mp)
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->MeasureProcessCPUTime()
    ->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
