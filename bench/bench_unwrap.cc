// Speed of the resampler (mapgen/unwrap.h): a 24-megapixel photo (6000 x
// 4000) of a ball to a 2048 x 1024 lat-long, per filter and thread count.
//
// The targets (median on 2 cores): bilinear <= 100 ms, adaptive (the
// anti-aliased quality default) <= 1 s. items_per_second is output pixels per
// second (2.1 Mpixel per iteration, from the wall-clock time); "Time" is
// wall-clock, "CPU" the CPU time of all threads together. On a loaded machine
// the wall-clock time grows with the load; CPU / threads is what an idle
// machine would take (when the threads scale).
//
// The photo is synthetic and made in memory (a smooth gradient with a fine
// ripple, cheap to compute): the resampler's cost does not depend on what the
// pixels hold, only on the geometry, which is that of a real shot: a 50 mm
// lens on a full-frame sensor (f = 8333 px), the ball slightly off the
// optical axis, its image radius 820 px (D/r = 10), the size for which
// `unwrap` picks a 2048 px lat-long by default (2.5 x the radius), or 1900 px
// (the ball fills the frame's height: the most supersampling).
//
//   build/bench/bench_unwrap --benchmark_repetitions=5
//   (add --benchmark_report_aggregates_only=true for medians only)

#include <benchmark/benchmark.h>

#include <cmath>

#include "core/camera.h"
#include "core/image.h"
#include "core/mirror_ball.h"
#include "mapgen/projection.h"
#include "mapgen/unwrap.h"

namespace mb {
namespace {

constexpr int kPhotoWidth = 6000;
constexpr int kPhotoHeight = 4000;
constexpr double kFocalPx = 8333.0;
constexpr int kMapWidth = 2048;

const Image& Photo() {
  static const Image photo = [] {
    Image img(kPhotoWidth, kPhotoHeight, 3);
    for (int y = 0; y < img.height; ++y) {
      float* row = img.row(y);
      const float gy = static_cast<float>(y) / img.height;
      for (int x = 0; x < img.width; ++x) {
        const float gx = static_cast<float>(x) / img.width;
        // A ripple of period 8 px in x (so that minified regions alias
        // without the filter), cheap: a triangle wave.
        const float ripple = static_cast<float>(std::abs((x % 8) - 4)) * 0.05f;
        row[3 * x + 0] = gx + ripple;
        row[3 * x + 1] = gy;
        row[3 * x + 2] = 0.5f * (gx + gy);
      }
    }
    return img;
  }();
  return photo;
}

const Camera& BenchCamera() {
  static const Camera camera(kPhotoWidth, kPhotoHeight, kFocalPx, kFocalPx, 0.5 * (kPhotoWidth - 1),
                             0.5 * (kPhotoHeight - 1));
  return camera;
}

// A ball of about the given image radius (px), a little off axis: on axis
// the image radius is f tan(asin(eps)), so eps = sin(atan(R / f)) (D/r = 10.2
// at 820 px, 4.5 at 1900 px).
MirrorBall BenchBall(double image_radius_px) {
  const double eps = std::sin(std::atan(image_radius_px / kFocalPx));
  return MirrorBall(Eigen::Vector3d(0.03, -0.02, 1.0), eps);
}

void BM_UnwrapLatLong(benchmark::State& state, SampleFilter filter) {
  const double radius_px = static_cast<double>(state.range(0));
  const int threads = static_cast<int>(state.range(1));
  const Image& photo = Photo();
  const MirrorBall ball = BenchBall(radius_px);
  const LatLongProjection latlong(kMapWidth, kMapWidth / 2);
  UnwrapOptions options;
  options.filter = filter;
  options.threads = threads;
  UnwrapStats stats;
  for (auto _ : state) {
    Image map = UnwrapBall(photo, BenchCamera(), ball, latlong, options, &stats);
    benchmark::DoNotOptimize(map.pixels.data());
  }
  state.SetItemsProcessed(state.iterations() * latlong.width() * latlong.height());
  state.counters["max_k"] = stats.max_supersample_used;
}

// The floor under every filter: allocating and zeroing the output image
// (page faults included), which UnwrapBall does once per map.
void BM_AllocateMap(benchmark::State& state) {
  for (auto _ : state) {
    Image map(kMapWidth, kMapWidth / 2, 4);
    benchmark::DoNotOptimize(map.pixels.data());
  }
  state.SetItemsProcessed(state.iterations() * kMapWidth * (kMapWidth / 2));
}
BENCHMARK(BM_AllocateMap)->Unit(benchmark::kMillisecond)->UseRealTime();

void Args(benchmark::internal::Benchmark* b) {
  b->ArgNames({"radius_px", "threads"});
  for (int radius : {820, 1900})
    for (int threads : {1, 2}) b->Args({radius, threads});
  // Wall-clock time, and the CPU time of all threads (the process's).
  b->Unit(benchmark::kMillisecond)->UseRealTime()->MeasureProcessCPUTime();
}

BENCHMARK_CAPTURE(BM_UnwrapLatLong, nearest, SampleFilter::kNearest)->Apply(Args);
BENCHMARK_CAPTURE(BM_UnwrapLatLong, bilinear, SampleFilter::kBilinear)->Apply(Args);
BENCHMARK_CAPTURE(BM_UnwrapLatLong, adaptive, SampleFilter::kAdaptive)->Apply(Args);

}  // namespace
}  // namespace mb

BENCHMARK_MAIN();
