#pragma once
// The ball's reflectance: the fraction of the incoming radiance a chrome ball
// reflects towards the camera, as a function of the incidence angle. Maps are
// divided by it (`--reflectance`) to recover the environment's radiance
// rather than the ball's reflection of it.
//
// Models:
//   none          no correction (the default): the map holds what the ball
//                 reflects, about 0.5-0.7 of the environment for real chrome.
//   constant:R    the same fraction R in (0, 1] at every angle.
//   fresnel:n,k   unpolarised Fresnel reflectance (mean of s and p) of a
//                 conductor with complex refractive index n + i k, from air.
//                 Chromium at 550 nm is about fresnel:3.17,3.30 (0.55 at
//                 normal incidence, rising to 1 at grazing incidence).

#include <string>

namespace mb {

// Unpolarised Fresnel reflectance of a conductor with index n + i k, from
// air, at cos(incidence) in [0, 1] (clamped). n > 0, k >= 0.
double ConductorFresnel(double cos_incidence, double n, double k);

struct Reflectance {
  enum class Model { kNone, kConstant, kFresnel };
  Model model = Model::kNone;
  double value = 1.0;  // kConstant
  double n = 3.17;     // kFresnel
  double k = 3.30;     // kFresnel

  // Reflectance at an incidence angle theta (radians, [0, pi/2]); 1 for kNone.
  double At(double theta_rad) const;
  // "none", "constant:0.6", "fresnel:3.17,3.3" (round-trips with Parse).
  std::string ToString() const;
  // Parses the forms above; on failure returns false and sets *error to a
  // message naming the problem.
  static bool Parse(const std::string& text, Reflectance* out, std::string* error);
};

}  // namespace mb
