#include "synth/sensor.h"

#include <algorithm>
#include <cmath>

#include "core/check.h"
#include "core/reflectance.h"

namespace mb::synth {
namespace {

// Below this mean the Poisson variate is drawn exactly by inversion (one
// uniform, at most a few hundred steps); above it the Gaussian approximation
// N(mean, mean), rounded, is indistinguishable for a sensor model.
constexpr double kPoissonExactBelow = 64.0;

// SplitMix64's finaliser (Steele, Lea, Flood 2014): a bijective 64-bit mix
// with full avalanche, enough to turn counters into independent-looking bits.
std::uint64_t Mix(std::uint64_t z) {
  z += 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

std::uint64_t Key(std::uint64_t seed, std::uint64_t frame, std::uint64_t sample,
                  std::uint64_t draw) {
  return Mix(Mix(Mix(Mix(seed) ^ frame) ^ sample) ^ draw);
}

}  // namespace

double ConductorFresnel(double cos_incidence, double n, double k) {
  return mb::ConductorFresnel(cos_incidence, n, k);
}

double BallReflectance(const ReflectanceSpec& spec, double cos_incidence) {
  if (spec.model == ReflectanceModel::kConstant) return spec.value;
  return ConductorFresnel(cos_incidence, spec.n, spec.k);
}

double ApplyResponse(const ResponseSpec& response, double linear) {
  const double v = std::isfinite(linear) ? std::clamp(linear, 0.0, 1.0) : 0.0;
  switch (response.kind) {
    case ResponseKind::kLinear:
      return v;
    case ResponseKind::kSrgb:
      return LinearToSrgb(static_cast<float>(v));
    case ResponseKind::kGamma:
      return std::pow(v, 1.0 / response.gamma);
    case ResponseKind::kTable: {
      const std::vector<double>& t = response.table;
      MB_CHECK_GE(t.size(), 2u);
      const double pos = v * (t.size() - 1);
      const size_t i = std::min(static_cast<size_t>(pos), t.size() - 2);
      const double f = pos - i;
      return (1.0 - f) * t[i] + f * t[i + 1];
    }
  }
  return v;
}

double NoiseUniform(std::uint64_t seed, std::uint64_t frame, std::uint64_t sample,
                    std::uint64_t draw) {
  // 53 random bits, offset by half a step: strictly inside (0, 1).
  return (static_cast<double>(Key(seed, frame, sample, draw) >> 11) + 0.5) * 0x1.0p-53;
}

double NoiseNormal(std::uint64_t seed, std::uint64_t frame, std::uint64_t sample,
                   std::uint64_t draw) {
  // Box-Muller on two uniforms of their own.
  const double u1 = NoiseUniform(seed, frame, sample, 2 * draw);
  const double u2 = NoiseUniform(seed, frame, sample, 2 * draw + 1);
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

double NoisePoisson(double mean, std::uint64_t seed, std::uint64_t frame, std::uint64_t sample) {
  if (!(mean > 0.0)) return 0.0;
  if (mean >= kPoissonExactBelow) {
    const double z = NoiseNormal(seed, frame, sample, 0);
    return std::max(0.0, std::round(mean + std::sqrt(mean) * z));
  }
  const double u = NoiseUniform(seed, frame, sample, 0);
  double p = std::exp(-mean);
  double cdf = p;
  int k = 0;
  while (u > cdf && k < 1000) {
    ++k;
    p *= mean / k;
    cdf += p;
  }
  return k;
}

Image ExposeFrame(const Image& radiance, const SensorSpec& sensor, int frame_index) {
  MB_CHECK_GE(frame_index, 0);
  MB_CHECK_LT(frame_index, static_cast<int>(sensor.exposure_times_s.size()));
  const double scale = sensor.exposure_times_s[frame_index] * sensor.gain;
  const double photons = sensor.noise.photons_at_full_scale;
  const double read_sigma = sensor.noise.read_sigma;
  Image out(radiance.width, radiance.height, radiance.channels, Encoding::kLinear);
  const std::uint64_t frame = static_cast<std::uint64_t>(frame_index);
  for (size_t i = 0; i < radiance.pixels.size(); ++i) {
    double v = radiance.pixels[i] * scale;
    if (photons > 0.0) v = NoisePoisson(v * photons, sensor.seed, frame, i) / photons;
    // Draw 1 (uniforms 2 and 3): independent of the shot noise's draw 0.
    if (read_sigma > 0.0) v += read_sigma * NoiseNormal(sensor.seed, frame, i, 1);
    out.pixels[i] = static_cast<float>(v);
  }
  return out;
}

Image EncodeFrame(const Image& linear_frame, const ResponseSpec& response, int bits) {
  MB_CHECK(bits == 8 || bits == 16 || bits == 32);
  if (bits == 32) return linear_frame;
  const double max_code = bits == 8 ? 255.0 : 65535.0;
  Image out(linear_frame.width, linear_frame.height, linear_frame.channels, Encoding::kSrgb);
  for (size_t i = 0; i < linear_frame.pixels.size(); ++i) {
    const double encoded = ApplyResponse(response, linear_frame.pixels[i]);
    out.pixels[i] = static_cast<float>(std::round(encoded * max_code) / max_code);
  }
  return out;
}

}  // namespace mb::synth
