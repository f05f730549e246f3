// Speed of writing the maps (core/map_io.h): a 4096 x 2048 RGBA half
// lat-long, per OpenEXR compression, and its 8-bit PNG preview. This is
// `unwrap`'s "write" stage; for a 16-megapixel photo it writes a map this size
// and a 1232 px cube (about the same number of pixels) and both previews.
//
// The map is the bundled courtyard environment (samples/hdri, 1024 x 512)
// enlarged bilinearly, with 2 % multiplicative noise: a map resampled from a
// photo carries the photo's noise, and noise is what the compressors spend
// their time (and bytes) on; an enlarged map alone would be unrealistically
// smooth. Alpha is 1 (the coverage of a real map is 1 nearly everywhere).
//
// "none" (no compression) is the baseline: the cost of converting to half and
// writing the bytes, run in the same process. The counter `mb` is the file's
// size in megabytes. BM_EncodeSrgb8 compares the previews' 8-bit sRGB
// encoding, table against formula.
//
//   build/bench/bench_write --benchmark_repetitions=5 \
//       --benchmark_report_aggregates_only=true

#include <benchmark/benchmark.h>

#include <cmath>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "core/image.h"
#include "core/image_io.h"
#include "core/map_io.h"
#include "mapgen/projection.h"

namespace mb {
namespace {

namespace fs = std::filesystem;

constexpr int kMapWidth = 4096;
constexpr int kMapHeight = 2048;
constexpr float kNoise = 0.02f;

const Image& Map() {
  static const Image map = [] {
    const Image env = ReadImage(std::string(MB_SOURCE_DIR) + "/samples/hdri/courtyard.exr").image;
    Image out(kMapWidth, kMapHeight, 4);
    std::mt19937 rng(7);
    std::normal_distribution<float> noise(1.0f, kNoise);
    for (int y = 0; y < kMapHeight; ++y) {
      const double sy = (y + 0.5) * env.height / kMapHeight - 0.5;
      const int y0 = std::clamp(static_cast<int>(std::floor(sy)), 0, env.height - 1);
      const int y1 = std::min(y0 + 1, env.height - 1);
      const float fy = static_cast<float>(std::clamp(sy - y0, 0.0, 1.0));
      for (int x = 0; x < kMapWidth; ++x) {
        const double sx = (x + 0.5) * env.width / kMapWidth - 0.5;
        const int x0 = std::clamp(static_cast<int>(std::floor(sx)), 0, env.width - 1);
        const int x1 = std::min(x0 + 1, env.width - 1);
        const float fx = static_cast<float>(std::clamp(sx - x0, 0.0, 1.0));
        for (int c = 0; c < 3; ++c) {
          const float top = env.at(x0, y0, c) * (1 - fx) + env.at(x1, y0, c) * fx;
          const float bottom = env.at(x0, y1, c) * (1 - fx) + env.at(x1, y1, c) * fx;
          out.at(x, y, c) = (top * (1 - fy) + bottom * fy) * noise(rng);
        }
        out.at(x, y, 3) = 1.0f;
      }
    }
    return out;
  }();
  return map;
}

std::string OutPath(const std::string& name) {
  return (fs::temp_directory_path() / ("mb_bench_write_" + name)).string();
}

void BM_WriteMap(benchmark::State& state, const std::string& compression) {
  const Image& map = Map();
  MapWriteOptions options;
  options.compression = compression;
  const std::string path = OutPath(compression + ".exr");
  for (auto _ : state) WriteMap(path, map, MapType::kLatLong, options);
  state.SetItemsProcessed(state.iterations() * kMapWidth * kMapHeight);
  state.counters["mb"] = static_cast<double>(fs::file_size(path)) / 1e6;
  fs::remove(path);
}
BENCHMARK_CAPTURE(BM_WriteMap, none, std::string("none"))
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_WriteMap, zip, std::string("zip"))
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_WriteMap, piz, std::string("piz"))
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_WriteMap, zips, std::string("zips"))
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_WritePreview(benchmark::State& state) {
  const Image& map = Map();
  const std::string path = OutPath("preview.png");
  for (auto _ : state) WritePreview(path, map, 0.0);
  state.SetItemsProcessed(state.iterations() * kMapWidth * kMapHeight);
  state.counters["mb"] = static_cast<double>(fs::file_size(path)) / 1e6;
  fs::remove(path);
}
BENCHMARK(BM_WritePreview)->Unit(benchmark::kMillisecond)->UseRealTime();

// The 8-bit sRGB encoding alone, over the map's colour values: the formula
// (a pow per value) against the table-driven encoder the previews use.
void BM_EncodeSrgb8(benchmark::State& state, bool table) {
  const Image& map = Map();
  const Srgb8Encoder& encoder = Srgb8Encoder::Get();
  std::vector<std::uint8_t> codes(map.pixels.size());
  for (auto _ : state) {
    for (size_t i = 0; i < map.pixels.size(); ++i) {
      codes[i] = table ? encoder(map.pixels[i]) : LinearToSrgb8Direct(map.pixels[i]);
    }
    benchmark::DoNotOptimize(codes.data());
  }
  state.SetItemsProcessed(state.iterations() * map.pixels.size());
}
BENCHMARK_CAPTURE(BM_EncodeSrgb8, formula, false)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_EncodeSrgb8, table, true)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace mb

BENCHMARK_MAIN();
