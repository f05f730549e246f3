#pragma once
// From radiance to pixel values: exposure, noise, clipping, response curve,
// quantisation (synth/scene.h SensorSpec), and the ball's reflectance.
//
// The chain, per channel of each pixel of each frame (exposure time t):
//   v       = radiance * t * gain                 (1 = full scale)
//   v_noisy = Poisson(v * P) / P + Normal(0, read_sigma)   (P = photons_at_full_scale)
//   float output:   v_noisy, unclipped, linear
//   8/16-bit:       round(response(clamp(v_noisy, 0, 1)) * (2^bits - 1)) / (2^bits - 1)
//
// The noise is counter-based: the random numbers of a sample are a hash of
// (seed, frame, pixel index, channel, draw), so a frame is identical for any
// number of threads and any order of evaluation.

#include <cstdint>

#include "core/image.h"
#include "synth/scene.h"

namespace mb::synth {

// Unpolarised Fresnel reflectance (mean of s and p) of a conductor with
// complex refractive index n + i k, from air, at incidence cos_incidence in
// [0, 1].
double ConductorFresnel(double cos_incidence, double n, double k);

// The reflectance of the ball at an incidence angle.
double BallReflectance(const ReflectanceSpec& spec, double cos_incidence);

// The response curve on [0, 1] (input clamped to [0, 1]).
double ApplyResponse(const ResponseSpec& response, double linear);

// Sensor values of a frame from a radiance image: v = radiance * t * gain plus
// noise (frame_index selects the noise). Linear, unclipped.
Image ExposeFrame(const Image& radiance, const SensorSpec& sensor, int frame_index);

// The pixel values written for `bits` (8, 16: clipped, response, quantised,
// encoding kSrgb meaning "display-encoded values in [0, 1]"; 32: the frame
// unchanged, linear).
Image EncodeFrame(const Image& linear_frame, const ResponseSpec& response, int bits);

// The counter-based generator (exposed for the tests of its statistics): a
// uniform number in (0, 1), a standard normal, and a Poisson variate, each a
// pure function of its arguments.
double NoiseUniform(std::uint64_t seed, std::uint64_t frame, std::uint64_t sample,
                    std::uint64_t draw);
// A Poisson variate with the given mean (>= 0), exact below 64, a rounded
// Gaussian above (relative error of the variance well under 1 %).
double NoisePoisson(double mean, std::uint64_t seed, std::uint64_t frame, std::uint64_t sample);
double NoiseNormal(std::uint64_t seed, std::uint64_t frame, std::uint64_t sample,
                   std::uint64_t draw);

}  // namespace mb::synth
