// mirrorball validate: compare a recovered map, a detection or a calibration
// with the truth of a synthetic render (pipeline/validate_job.h).

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <iostream>
#include <memory>
#include <string>

#include "app/commands.h"
#include "core/error.h"
#include "pipeline/validate_job.h"

namespace mb::app {

void AddValidateCommand(CLI::App& app) {
  auto opt = std::make_shared<ValidateOptions>();
  auto scale = std::make_shared<std::string>("1");
  auto reflectance_corrected = std::make_shared<bool>(false);
  auto quiet = std::make_shared<bool>(false);
  CLI::App* cmd = app.add_subcommand(
      "validate",
      "Compare what the pipeline produced with a render's truth: a map's radiometric and\n"
      "geometric error and coverage, a detection's outline error, a calibration's axis,\n"
      "eps and focal length error. Prints a table; --json writes the full report.");
  cmd->footer(
      "Map conventions come from the map's metadata (mirrorball:projection, the OpenEXR\n"
      "envmap attribute, mirrorball:output_from_world) unless --projection is given.\n"
      "The geometric error needs a truth rendered with --env-generator direction.\n"
      "Definitions of every number: docs/commands/validate.md. Example:\n"
      "  mirrorball validate --truth photo.json --map maps/latlong.exr --json val.json");
  cmd->add_option("--truth", opt->truth_path,
                  "Truth JSON written by 'mirrorball render' (required)");
  cmd->add_option("--map", opt->map_path, "Recovered map: lat-long, cube, angular or sphere map");
  cmd->add_option("--projection", opt->projection,
                  "latlong, cube, cube_hcross, cube_vcross, angular or sphere (overrides the "
                  "map's metadata)");
  cmd->add_option("--detection", opt->detection_path, "Detection JSON from 'mirrorball detect'");
  cmd->add_option("--calib", opt->calib_path, "Calibration JSON from 'mirrorball calibrate'");
  cmd->add_option("--rim-band-deg", opt->map.rim_band_deg,
                  "Directions this close to the blind cone are not compared (default 3)");
  cmd->add_option("--radiance-scale", *scale,
                  "The map holds this times the truth radiance (default 1), or 'fit' for the\n"
                  "median ratio");
  cmd->add_flag("--reflectance-corrected", *reflectance_corrected,
                "The map was corrected for the ball's reflectance (truth without it)");
  cmd->add_option("--json", opt->json_path, "Write the report as JSON to this file");
  cmd->add_option("--heatmap", opt->heatmap_path,
                  "Write an error heat map in the map's projection (.png, .jpg, .tif, .exr)");
  cmd->add_option("--threads", opt->map.threads, "Worker threads (0 = all cores)");
  cmd->add_option("--max-megapixels", opt->max_megapixels,
                  "Refuse maps larger than this, before reading their pixels (default " +
                      std::to_string(static_cast<int>(kDefaultMaxMegapixels)) + ")");
  cmd->add_flag("-q,--quiet", *quiet, "No table on stdout");
  SetAction(cmd, [=]() {
    if (*scale == "fit") {
      opt->map.fit_scale = true;
    } else {
      errno = 0;
      char* end = nullptr;
      const double v = std::strtod(scale->c_str(), &end);
      if (scale->empty() || *end != '\0' || errno == ERANGE || !std::isfinite(v) || !(v > 0)) {
        throw InputError("--radiance-scale must be a positive number or 'fit' (got '" + *scale +
                         "')");
      }
      opt->map.radiance_scale = v;
    }
    opt->map.truth_includes_reflectance = !*reflectance_corrected;
    const std::string report = RunValidate(*opt);
    if (!*quiet) {
      std::cout << ValidationTableFromJson(report);
      if (!opt->heatmap_path.empty()) std::cout << "wrote " << opt->heatmap_path << "\n";
      if (!opt->json_path.empty()) std::cout << "wrote " << opt->json_path << "\n";
    }
  });
}

}  // namespace mb::app
