// mirrorball calibrate: photos of one camera -> calibration JSON
// (pipeline/calibrate_job.h).

#include <iostream>

#include "app/commands.h"
#include "app/common_options.h"
#include "pipeline/calibrate_job.h"

namespace mb::app {

void AddCalibrateCommand(CLI::App& app) {
  auto opt = std::make_shared<CalibrateJobOptions>();
  auto flags = std::make_shared<CalibrateFlags>();
  CLI::App* cmd = app.add_subcommand("calibrate",
                                     "Find and fit the ball(s) and the camera -> calibration JSON");
  cmd->footer(
      "Starting intrinsics, in order of preference: --focal-px / --focal-mm+--sensor-mm /\n"
      "--fov-deg, --camera FILE, EXIF, else an assumed 50 mm-equivalent lens.\n"
      "--model auto fits only what the outlines determine (focal length, principal point,\n"
      "radial distortion) and says why in model.reason. Several photos of one camera (the\n"
      "ball at different places in the frame) share the intrinsics.\n"
      "Examples:\n"
      "  mirrorball calibrate photo.jpg --focal-px 2400 --json calib.json --overlay fit.png\n"
      "  mirrorball calibrate a.jpg b.jpg c.jpg --json rig.json");
  cmd->add_option("photos", opt->photos, "The photos (one or more, of one camera)")->required();
  cmd->add_option("--json", opt->json_path, "Write the calibration here");
  cmd->add_option("--overlay", opt->overlay_path, "Write a PNG of the fitted outline");
  cmd->add_flag("-q,--quiet", opt->quiet,
                "Accepted for symmetry with the other commands: warnings still go to stderr "
                "and the calibration to stdout");
  AddCalibrateFlags(cmd, flags.get());
  AddReadFlags(cmd, &opt->read);
  SetAction(cmd, [=]() {
    ApplyCalibrateFlags(*flags, &opt->calibrate);
    std::cout << RunCalibrateJob(*opt);
  });
}

}  // namespace mb::app
