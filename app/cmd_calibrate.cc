// mirrorball calibrate: photo -> calibration JSON (pipeline/calibrate_job.h).

#include <iostream>

#include "app/commands.h"
#include "app/common_options.h"
#include "pipeline/calibrate_job.h"

namespace mb::app {

void AddCalibrateCommand(CLI::App& app) {
  auto opt = std::make_shared<CalibrateJobOptions>();
  auto flags = std::make_shared<CalibrateFlags>();
  CLI::App* cmd =
      app.add_subcommand("calibrate", "Find and fit the ball: camera + ball -> calibration JSON");
  cmd->footer(
      "Intrinsics, in order of preference: --focal-px / --focal-mm+--sensor-mm / --fov-deg,\n"
      "--camera FILE, EXIF, else an assumed 50 mm-equivalent lens (said so in the report).\n"
      "Example:\n"
      "  mirrorball calibrate photo.jpg --focal-px 2400 --json calib.json --overlay fit.png");
  cmd->add_option("photos", opt->photos, "The photo (required)");
  cmd->add_option("--json", opt->json_path, "Write the calibration here");
  cmd->add_option("--overlay", opt->overlay_path, "Write a PNG of the fitted outline");
  AddCalibrateFlags(cmd, flags.get());
  AddReadFlags(cmd, &opt->read);
  SetAction(cmd, [=]() {
    ApplyCalibrateFlags(*flags, &opt->calibrate);
    std::cout << RunCalibrateJob(*opt);
  });
}

}  // namespace mb::app
