// Speed of merging a 5-frame, 24-megapixel (6000 x 4000) 8-bit JPEG bracket
// (capture/bracket.h MergeBracket, from the files): 3 EV steps, a textured
// ball of radius 1200 px with a small bright sun, camera shake of up to 2.5
// px between frames. Not a test: see capture/bracket_test.cc.
//
// Runs: aligned on the ball's disc (what unwrap does after detection),
// aligned on the whole frame, and not aligned. The counters are the median
// stage times of the runs (ms): read (decode and convert the files), align,
// response (Debevec recovery), merge (resample and combine); and the largest
// shift error (px) against the known shake.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>

#include "capture/bracket.h"
#include "core/image_io.h"

namespace {

namespace fs = std::filesystem;

constexpr int kW = 6000, kH = 4000;
constexpr double kCx = 3210.3, kCy = 1890.7, kR = 1200.0;
const double kTimes[5] = {1.0 / 4096, 1.0 / 512, 1.0 / 64, 1.0 / 8, 1.0};
const double kShift[5][2] = {{-1.4, 0.8}, {0.9, -1.1}, {0, 0}, {2.2, 1.3}, {0.6, -1.2}};

float Hash01(uint64_t i) {
  i ^= i >> 33;
  i *= 0xff51afd7ed558ccdULL;
  i ^= i >> 33;
  i *= 0xc4ceb9fe1a85ec53ULL;
  i ^= i >> 33;
  return static_cast<float>(i >> 40) / static_cast<float>(1 << 24);
}

// Radiance at a (continuous) position: a ball with a textured reflection of
// 0.02 to 50 and a sun of 3000, on a dim background.
double Radiance(double x, double y, int c) {
  const double d = std::hypot(x - kCx, y - kCy);
  const double cover = std::clamp(kR - d + 0.5, 0.0, 1.0);
  const double inside = std::exp(2.0 * std::sin(0.011 * x) * std::cos(0.013 * y) +
                                 1.5 * std::sin(0.003 * (x + y)) - 0.5) *
                        (0.9 + 0.1 * c);
  const double sun = 3000.0 * std::exp(-(std::pow(x - 3500, 2) + std::pow(y - 1500, 2)) / 18.0);
  const double outside = 0.05 + 0.05 * y / kH;
  return cover * (inside + sun) + (1.0 - cover) * outside;
}

const std::vector<std::string>& BracketFiles() {
  static const std::vector<std::string> files = [] {
    const fs::path dir = fs::temp_directory_path() / "mb_bench_bracket";
    fs::create_directories(dir);
    std::vector<std::string> paths;
    for (int i = 0; i < 5; ++i) {
      const std::string path = (dir / ("frame_" + std::to_string(i) + ".jpg")).string();
      paths.push_back(path);
      if (fs::exists(path)) continue;
      mb::Image img(kW, kH, 3, mb::Encoding::kSrgb);
      for (int y = 0; y < kH; ++y) {
        for (int x = 0; x < kW; ++x) {
          for (int c = 0; c < 3; ++c) {
            const uint64_t k = ((static_cast<uint64_t>(i) * kH + y) * kW + x) * 3 + c;
            const double v = Radiance(x - kShift[i][0], y - kShift[i][1], c) * kTimes[i] *
                             (1.0 + 0.02 * (Hash01(k) - 0.5));
            img.at(x, y, c) = mb::LinearToSrgb(static_cast<float>(std::min(v, 1.0)));
          }
        }
      }
      mb::WriteOptions o;
      o.format = mb::PixelFormat::kUint8;
      o.exposure_time_s = kTimes[i];
      mb::WriteImage(path, img, o);
    }
    return paths;
  }();
  return files;
}

template <typename T>
double Median(std::vector<T> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : static_cast<double>(v[v.size() / 2]);
}

void Run(benchmark::State& state, const mb::BracketOptions& options) {
  const std::vector<std::string>& files = BracketFiles();
  std::vector<double> read, align, response, merge;
  double worst_shift = 0.0;
  for (auto _ : state) {
    const mb::MergedBracket m = mb::MergeBracket(files, options);
    benchmark::DoNotOptimize(m.radiance.pixels.data());
    read.push_back(1e3 * m.timings.read_s);
    align.push_back(1e3 * m.timings.align_s);
    response.push_back(1e3 * m.timings.response_s);
    merge.push_back(1e3 * m.timings.merge_s);
    for (int i = 0; i < 5; ++i) {
      worst_shift = std::max({worst_shift, std::abs(m.frames[i].shift_px.x() - kShift[i][0]),
                              std::abs(m.frames[i].shift_px.y() - kShift[i][1])});
    }
  }
  state.counters["read_ms"] = Median(read);
  state.counters["align_ms"] = Median(align);
  state.counters["response_ms"] = Median(response);
  state.counters["merge_ms"] = Median(merge);
  if (options.align) state.counters["worst_shift_err_px"] = worst_shift;
}

void BM_MergeBracket24MpAlignOnBall(benchmark::State& state) {
  mb::BracketOptions o;
  o.align_region = Eigen::Vector3d(kCx, kCy, kR);
  Run(state, o);
}

void BM_MergeBracket24MpAlignOnFrame(benchmark::State& state) { Run(state, mb::BracketOptions()); }

void BM_MergeBracket24MpNoAlign(benchmark::State& state) {
  mb::BracketOptions o;
  o.align = false;
  Run(state, o);
}

}  // namespace

BENCHMARK(BM_MergeBracket24MpAlignOnBall)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK(BM_MergeBracket24MpAlignOnFrame)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK(BM_MergeBracket24MpNoAlign)->Unit(benchmark::kMillisecond)->Iterations(3);

BENCHMARK_MAIN();
