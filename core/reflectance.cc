#include "core/reflectance.h"

#include <algorithm>
#include <cmath>
#include <complex>
#include <sstream>

namespace mb {

double ConductorFresnel(double cos_incidence, double n, double k) {
  const double cos_i = std::clamp(cos_incidence, 0.0, 1.0);
  const double sin2_i = (1.0 - cos_i) * (1.0 + cos_i);
  const std::complex<double> eta(n, k);
  // Snell's law with a complex index: cos_t = sqrt(1 - sin^2_i / eta^2).
  const std::complex<double> cos_t = std::sqrt(1.0 - sin2_i / (eta * eta));
  const std::complex<double> rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
  const std::complex<double> rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
  return 0.5 * (std::norm(rs) + std::norm(rp));
}

double Reflectance::At(double theta_rad) const {
  switch (model) {
    case Model::kNone:
      return 1.0;
    case Model::kConstant:
      return value;
    case Model::kFresnel:
      return ConductorFresnel(std::cos(theta_rad), n, k);
  }
  return 1.0;
}

std::string Reflectance::ToString() const {
  std::ostringstream os;
  os.precision(10);
  switch (model) {
    case Model::kNone:
      return "none";
    case Model::kConstant:
      os << "constant:" << value;
      break;
    case Model::kFresnel:
      os << "fresnel:" << n << "," << k;
      break;
  }
  return os.str();
}

namespace {

// Parses a finite double filling all of `text`.
bool ParseNumber(const std::string& text, double* value) {
  std::istringstream is(text);
  is >> *value;
  return !is.fail() && is.eof() && std::isfinite(*value);
}

void Fail(std::string* error, const std::string& message) {
  if (error) *error = message;
}

}  // namespace

bool Reflectance::Parse(const std::string& text, Reflectance* out, std::string* error) {
  const std::string usage = "expected none, constant:R (0 < R <= 1) or fresnel:n,k (n > 0, k >= 0)";
  Reflectance r;
  if (text == "none") {
    *out = r;
    return true;
  }
  const auto colon = text.find(':');
  const std::string kind = text.substr(0, colon);
  const std::string args = colon == std::string::npos ? "" : text.substr(colon + 1);
  if (kind == "constant") {
    r.model = Model::kConstant;
    if (!ParseNumber(args, &r.value) || !(r.value > 0.0 && r.value <= 1.0)) {
      Fail(error, "bad reflectance '" + text + "': " + usage);
      return false;
    }
  } else if (kind == "fresnel") {
    r.model = Model::kFresnel;
    const auto comma = args.find(',');
    if (comma == std::string::npos || !ParseNumber(args.substr(0, comma), &r.n) ||
        !ParseNumber(args.substr(comma + 1), &r.k) || !(r.n > 0.0) || !(r.k >= 0.0)) {
      Fail(error, "bad reflectance '" + text + "': " + usage);
      return false;
    }
  } else {
    Fail(error, "unknown reflectance '" + text + "': " + usage);
    return false;
  }
  *out = r;
  return true;
}

}  // namespace mb
