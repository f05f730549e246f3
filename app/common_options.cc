#include "app/common_options.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <sstream>

#include "core/error.h"

namespace mb::app {

void AddCalibrateFlags(CLI::App* cmd, CalibrateFlags* f) {
  cmd->add_option("--focal-px", f->focal_px, "Focal length in pixels");
  cmd->add_option("--focal-mm", f->focal_mm, "Focal length in mm (needs --sensor-mm)");
  cmd->add_option("--sensor-mm", f->sensor_mm, "Sensor width in mm");
  cmd->add_option("--fov-deg", f->fov_deg, "Horizontal field of view in degrees");
  cmd->add_option("--principal", f->principal, "Principal point X,Y in pixels")
      ->delimiter(',')
      ->expected(2);
  cmd->add_option("--distortion", f->distortion, "OpenCV distortion k1,k2,p1,p2,k3")
      ->delimiter(',')
      ->expected(5);
  cmd->add_option("--camera", f->camera_file,
                  "OpenCV calibration file (YAML/XML from calibrateCamera)");
  cmd->add_option("--model", f->model,
                  "Intrinsics to fit: auto (what the data determine, default), fixed, focal, "
                  "focal+principal, full (focal+principal+k1)");
  cmd->add_option("--hint", f->hint, "Approximate ball centre and radius X,Y,R in pixels")
      ->delimiter(',')
      ->expected(3);
  cmd->add_option("--region", f->region,
                  "Search only for balls centred in this rectangle: X,Y,W,H in photo pixels")
      ->delimiter(',')
      ->expected(4);
  cmd->add_option("--min-confidence", f->min_confidence,
                  "Drop balls below this detection confidence, 0..1 (default 0.35)")
      ->each([f](const std::string&) { f->min_confidence_given = true; });
  cmd->add_option("--ball-radius-mm", f->ball_radius_mm,
                  "Ball radius in mm (turns the fitted eps into a distance)");
}

namespace {

// Empty when `text` is a finite number (as strtod reads it), else why not.
std::string FiniteNumberError(const std::string& text) {
  if (text.empty()) return "an empty value is not a number";
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (end == text.c_str()) return {};  // not a number at all: CLI11's conversion reports it
  if (!std::isfinite(v)) return "'" + text + "' is not a finite number";
  return {};
}

}  // namespace

void RefuseEmptyAndNonFiniteValues(CLI::App* app) {
  for (CLI::Option* opt : app->get_options()) {
    if (opt->get_type_size() == 0) continue;  // a flag, no value
    const std::string type = opt->get_type_name();
    const bool numeric =
        type.find("FLOAT") != std::string::npos || type.find("INT") != std::string::npos;
    opt->check(CLI::Validator(
        [numeric](std::string& value) -> std::string {
          if (value.empty()) return "an empty value is not allowed (leave the option out instead)";
          return numeric ? FiniteNumberError(value) : std::string();
        },
        "", "given"));
  }
  for (CLI::App* sub : app->get_subcommands({})) RefuseEmptyAndNonFiniteValues(sub);
}

void AddReadFlags(CLI::App* cmd, ReadOptions* options) {
  cmd->add_option("--max-megapixels", options->max_megapixels,
                  "Refuse images larger than this, before reading their pixels (default " +
                      std::to_string(static_cast<int>(kDefaultMaxMegapixels)) + ")");
}

namespace {

// --region and --min-confidence, checked here so that the message names the
// flag (DetectOptions::ValidationError names the field).
void ApplyDetectFlags(const CalibrateFlags& f, DetectOptions* detect) {
  if (!f.region.empty()) {
    if (f.region[2] <= 0 || f.region[3] <= 0) {
      throw InputError("--region X,Y,W,H: the width and height must be > 0 px (got " +
                       std::to_string(f.region[2]) + " x " + std::to_string(f.region[3]) + ")");
    }
    detect->region = PixelRegion{f.region[0], f.region[1], f.region[2], f.region[3]};
  }
  if (f.min_confidence_given) {
    if (!(f.min_confidence >= 0.0 && f.min_confidence <= 1.0)) {
      std::ostringstream os;
      os << "--min-confidence must be a number from 0 to 1 (got " << f.min_confidence << ")";
      throw InputError(os.str());
    }
    detect->min_confidence = f.min_confidence;
  }
}

}  // namespace

void ApplyCalibrateFlags(const CalibrateFlags& f, CalibrateOptions* o) {
  // A flag given is a value the user wants: 0 is not "the default".
  auto given = [](double v, const char* name) {
    if (std::isnan(v)) return false;
    if (!(v > 0)) {
      std::ostringstream os;
      os << name << " must be positive (got " << v << ")";
      throw InputError(os.str());
    }
    return true;
  };
  if (given(f.focal_px, "--focal-px")) o->intrinsics.focal_px = f.focal_px;
  if (given(f.focal_mm, "--focal-mm")) o->intrinsics.focal_mm = f.focal_mm;
  if (given(f.sensor_mm, "--sensor-mm")) o->intrinsics.sensor_width_mm = f.sensor_mm;
  if (given(f.fov_deg, "--fov-deg")) o->intrinsics.fov_deg = f.fov_deg;
  if (given(f.ball_radius_mm, "--ball-radius-mm")) o->ball_radius_mm = f.ball_radius_mm;
  if (!f.principal.empty()) {
    o->intrinsics.principal_px = Eigen::Vector2d(f.principal[0], f.principal[1]);
  }
  if (!f.distortion.empty()) {
    o->intrinsics.distortion = std::array<double, 5>{
        f.distortion[0], f.distortion[1], f.distortion[2], f.distortion[3], f.distortion[4]};
  }
  o->intrinsics.camera_file = f.camera_file;
  const std::optional<ModelChoice> model = ParseModelChoice(f.model);
  if (!model) {
    throw InputError("--model must be auto, fixed, focal, focal+principal or full (got '" +
                     f.model + "')");
  }
  o->model = *model;
  if (!f.hint.empty()) {
    if (!(f.hint[2] > 0)) throw InputError("--hint radius must be positive");
    CircleHint hint;
    hint.center_px = Eigen::Vector2d(f.hint[0], f.hint[1]);
    hint.radius_px = f.hint[2];
    o->detect.hint = hint;
  }
  ApplyDetectFlags(f, &o->detect);
}

namespace {

// A time in seconds: "0.004" or "1/250".
double ParseSeconds(const std::string& all, const std::string& item) {
  const size_t slash = item.find('/');
  auto number = [&](const std::string& text) {
    errno = 0;
    char* end = nullptr;
    const double v = std::strtod(text.c_str(), &end);
    if (text.empty() || end != text.c_str() + text.size() || errno == ERANGE || !std::isfinite(v)) {
      throw InputError("--exposures " + all + ": '" + item +
                       "' is not a time in seconds (e.g. 0.004 or 1/250)");
    }
    return v;
  };
  const double v = slash == std::string::npos
                       ? number(item)
                       : number(item.substr(0, slash)) / number(item.substr(slash + 1));
  if (!(v > 0.0) || !std::isfinite(v)) {
    throw InputError("--exposures " + all + ": '" + item + "' is not a positive time");
  }
  return v;
}

}  // namespace

std::vector<double> ParseExposures(const std::string& text) {
  std::vector<double> times;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) times.push_back(ParseSeconds(text, item));
  if (times.empty() || text.back() == ',') {
    throw InputError("--exposures " + text + ": expected T1,T2,... in seconds");
  }
  return times;
}

}  // namespace mb::app
