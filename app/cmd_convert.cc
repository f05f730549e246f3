// mirrorball convert: lat-long environment -> other maps (pipeline/convert_job.h).

#include <iostream>

#include "app/commands.h"
#include "app/common_options.h"
#include "core/error.h"
#include "core/frames.h"
#include "pipeline/convert_job.h"

namespace mb::app {

void AddConvertCommand(CLI::App& app) {
  auto opt = std::make_shared<ConvertOptions>();
  auto rotate = std::make_shared<std::vector<double>>();
  auto format = std::make_shared<std::string>("exr");
  auto quiet = std::make_shared<bool>(false);
  CLI::App* cmd =
      app.add_subcommand("convert", "Lat-long environment -> cube, angular, sphere or lat-long");
  cmd->footer(
      "The input is read in OpenEXR's lat-long convention. Example:\n"
      "  mirrorball convert env.exr --out maps --cube 256 --angular 512 --preview");
  cmd->add_option("input", opt->input_path, "Lat-long environment (EXR, HDR, ...) (required)");
  cmd->add_option("--out", opt->out_dir, "Output folder, created if missing (required)");
  cmd->add_option("--latlong", opt->latlong_width, "Write a lat-long map of this width (px)");
  cmd->add_option("--cube", opt->cube_size, "Write a cube map with this face size (px)");
  cmd->add_option("--cube-layout", opt->cube_layout,
                  "strip (OpenEXR N x 6N, default), hcross, vcross or faces");
  cmd->add_option("--angular", opt->angular_size, "Write an angular (light probe) map (px)");
  cmd->add_option("--spheremap", opt->sphere_size, "Write an orthographic sphere map (px)");
  cmd->add_option("--rotate", *rotate, "Rotate the environment: yaw,pitch,roll in degrees")
      ->delimiter(',')
      ->expected(3);
  cmd->add_option("--format", *format, "exr (half, default), exr-float or hdr");
  cmd->add_option("--compression", opt->compression, kExrCompressionHelp);
  cmd->add_flag("--preview", opt->preview, "Also write an sRGB PNG preview of each map");
  cmd->add_option("--preview-exposure", opt->preview_exposure, "Preview exposure in stops");
  cmd->add_option("--threads", opt->threads, "Worker threads (0 = all cores)");
  cmd->add_flag("-q,--quiet", *quiet, "No list of the files written on stdout");
  AddReadFlags(cmd, &opt->read);
  SetAction(cmd, [opt, rotate, format, quiet]() {
    if (!rotate->empty()) {
      opt->rotation = RotationFromYawPitchRoll((*rotate)[0], (*rotate)[1], (*rotate)[2]);
    }
    if (!MapFileFormatFromName(*format, &opt->format)) {
      throw InputError("--format must be exr, exr-float or hdr (got '" + *format + "')");
    }
    const ConvertResult result = RunConvert(*opt);
    if (*quiet) return;
    for (const std::string& path : result.written) std::cout << "wrote " << path << "\n";
  });
}

}  // namespace mb::app
