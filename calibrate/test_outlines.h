#pragma once
// Synthetic outlines with known truth for the calibrate/ tests: edge pixels
// of a ball's outline projected with a camera (and its distortion), with
// Gaussian noise across the outline.

#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/Core>

#include "core/camera.h"
#include "core/mirror_ball.h"

namespace mb::testing_outlines {

inline constexpr double kRadToDeg = 180.0 / M_PI;

// Edge pixels of a ball's outline over an arc (deg, from azimuth 0 about the
// axis), projected with the camera's distortion, with Gaussian noise (px)
// across the projected outline.
inline std::vector<Eigen::Vector2d> OutlinePixels(const Camera& cam, const MirrorBall& ball, int n,
                                                  double arc_deg, double noise_px, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_px);
  const double gamma = std::asin(ball.eps());
  auto ray_at = [&](double phi, double angle) {
    return Eigen::Vector3d(std::cos(angle) * ball.axis_in_cam() +
                           std::sin(angle) *
                               (std::cos(phi) * ball.e1() + std::sin(phi) * ball.e2()));
  };
  std::vector<Eigen::Vector2d> out;
  for (int i = 0; i < n; ++i) {
    const double phi = arc_deg / kRadToDeg * (i + 0.5) / n;
    Eigen::Vector2d px, outward;
    EXPECT_TRUE(cam.PixelFromRay(ray_at(phi, gamma), &px));
    EXPECT_TRUE(cam.PixelFromRay(ray_at(phi, gamma * 1.001), &outward));
    out.push_back(px + noise(rng) * (outward - px).normalized());
  }
  return out;
}

// A ball at `off_axis_deg` from the optical axis, towards azimuth `toward_deg`
// in the image (0 = +x, 90 = +y).
inline MirrorBall BallAt(double off_axis_deg, double toward_deg, double eps) {
  const double t = off_axis_deg / kRadToDeg, p = toward_deg / kRadToDeg;
  return MirrorBall(
      Eigen::Vector3d(std::sin(t) * std::cos(p), std::sin(t) * std::sin(p), std::cos(t)), eps);
}

}  // namespace mb::testing_outlines
