// mirrorball unwrap: photo (+ calibration) -> maps, previews, report
// (pipeline/unwrap_job.h). The map and calibration flags live in
// app/unwrap_flags.h, shared with the batch manifest's options.

#include <iostream>

#include "app/commands.h"
#include "app/unwrap_flags.h"
#include "pipeline/unwrap_job.h"

namespace mb::app {

void AddUnwrapCommand(CLI::App& app) {
  auto flags = std::make_shared<UnwrapFlags>();
  UnwrapJobOptions* opt = &flags->job;
  CLI::App* cmd = app.add_subcommand(
      "unwrap", "Mirror-ball photo -> calibrated maps, previews and report.json");
  cmd->footer(
      "Writes lat-long and cube maps by default (OpenEXR conventions, envmap attribute set),\n"
      "each with an alpha channel (0: blind cone, outside the photo, rim band).\n"
      "Example:\n"
      "  mirrorball unwrap photo.exr --calib calib.json --out maps --angular 1024");
  cmd->add_option("photos", opt->photos,
                  "The photo (linear EXR/HDR, or 8/16-bit sRGB), or the photos of one exposure "
                  "bracket, merged to HDR first (required)");
  cmd->add_option("--calib", opt->calib_path,
                  "Calibration JSON ('mirrorball calibrate', or a render's truth); without it "
                  "the ball is found and fitted in the photo");
  cmd->add_option("--out", opt->out_dir, "Output folder (created if missing) (required)");
  AddUnwrapFlags(cmd, flags.get());
  cmd->add_option("--threads", opt->unwrap.threads, "Worker threads (0 = all cores)");
  cmd->add_flag("-q,--quiet", opt->quiet,
                "No progress bar (drawn only on a terminal) and no summary line");
  AddReadFlags(cmd, &opt->read);
  SetAction(cmd, [=]() {
    const UnwrapJobOptions options = ApplyUnwrapFlags(*flags);
    const UnwrapJobResult result = RunUnwrapJob(options);
    if (options.quiet) return;
    for (const std::string& path : result.written) std::cout << "wrote " << path << "\n";
    std::cout << "mirrorball: " << result.summary << "\n";
  });
}

}  // namespace mb::app
