// mirrorball unwrap: photo (+ calibration) -> maps, previews, report
// (pipeline/unwrap_job.h).

#include "app/commands.h"
#include "app/common_options.h"
#include "core/error.h"
#include "core/frames.h"
#include "pipeline/unwrap_job.h"

namespace mb::app {

void AddUnwrapCommand(CLI::App& app) {
  auto opt = std::make_shared<UnwrapJobOptions>();
  auto rotate = std::make_shared<std::vector<double>>();
  auto up = std::make_shared<std::vector<double>>();
  auto filter = std::make_shared<std::string>("adaptive");
  auto mapping = std::make_shared<std::string>("exact");
  auto format = std::make_shared<std::string>("exr");
  auto no_preview = std::make_shared<bool>(false);
  auto no_latlong = std::make_shared<bool>(false);
  auto no_cube = std::make_shared<bool>(false);
  auto calib_flags = std::make_shared<CalibrateFlags>();
  CLI::App* cmd = app.add_subcommand(
      "unwrap", "Mirror-ball photo -> calibrated maps, previews and report.json");
  cmd->footer(
      "Writes lat-long and cube maps by default (OpenEXR conventions, envmap attribute set),\n"
      "each with an alpha channel (0: blind cone, outside the photo, rim band).\n"
      "Example:\n"
      "  mirrorball unwrap photo.exr --calib calib.json --out maps --angular 1024");
  cmd->add_option("photos", opt->photos, "The photo (linear EXR/HDR, or 8/16-bit sRGB) (required)");
  cmd->add_option("--calib", opt->calib_path,
                  "Calibration JSON ('mirrorball calibrate', or a render's truth); without it "
                  "the ball is found and fitted in the photo");
  AddCalibrateFlags(cmd, calib_flags.get());
  cmd->add_option("--out", opt->out_dir, "Output folder (created if missing) (required)");
  cmd->add_option("--latlong", opt->latlong_width,
                  "Lat-long width in px (default 2.5 x the ball's radius in px)");
  cmd->add_option("--cube", opt->cube_size, "Cube face size in px (default lat-long width / 4)");
  cmd->add_option("--cube-layout", opt->cube_layout, "strip (default), hcross, vcross or faces");
  cmd->add_option("--angular", opt->angular_size, "Also write an angular map of this size (px)");
  cmd->add_option("--spheremap", opt->sphere_size,
                  "Also write an orthographic sphere map of this size (px)");
  cmd->add_flag("--no-latlong", *no_latlong, "Do not write the lat-long map");
  cmd->add_flag("--no-cube", *no_cube, "Do not write the cube map");
  cmd->add_option("--filter", *filter, "nearest, bilinear or adaptive (default; alias ewa)");
  cmd->add_option("--mapping", *mapping,
                  "exact (finite distance, default) or orthographic (other tools' assumption, "
                  "for comparison)");
  cmd->add_option("--rotate", *rotate, "Rotate the output: yaw,pitch,roll in degrees")
      ->delimiter(',')
      ->expected(3);
  cmd->add_option("--up", *up, "World vector (output frame) that becomes +Y: X,Y,Z")
      ->delimiter(',')
      ->expected(3);
  cmd->add_option("--rim-band-deg", opt->unwrap.rim_band_deg,
                  "Directions this close to the blind cone get alpha 0: at least this (default 2), "
                  "widened to the ball's outermost pixel and the fit's uncertainty");
  cmd->add_flag("--density", opt->unwrap.density_channel,
                "Add a channel D: photo pixels per steradian");
  cmd->add_option("--format", *format, "exr (half, default), exr-float or hdr");
  cmd->add_flag("--no-preview", *no_preview, "Do not write sRGB PNG previews");
  cmd->add_option("--preview-exposure", opt->preview_exposure, "Preview exposure in stops");
  cmd->add_option("--threads", opt->unwrap.threads, "Worker threads (0 = all cores)");
  cmd->add_flag("--quiet", opt->quiet, "Print nothing but errors");
  SetAction(cmd, [=]() {
    // 0 means "the default" to the job; given on the command line it is a mistake.
    for (const char* name : {"--latlong", "--cube", "--angular", "--spheremap"}) {
      const CLI::Option* size = cmd->get_option(name);
      if (size->count() > 0 && size->as<int>() == 0) {
        throw InputError(std::string(name) + " must be at least 2 px (got 0)");
      }
    }
    if (!SampleFilterFromName(*filter, &opt->unwrap.filter)) {
      throw InputError("--filter must be nearest, bilinear or adaptive (got '" + *filter + "')");
    }
    if (*mapping == "exact") {
      opt->unwrap.mapping = BallMapping::kFiniteDistance;
    } else if (*mapping == "orthographic") {
      opt->unwrap.mapping = BallMapping::kOrthographic;
    } else {
      throw InputError("--mapping must be exact or orthographic (got '" + *mapping + "')");
    }
    if (!MapFileFormatFromName(*format, &opt->format)) {
      throw InputError("--format must be exr, exr-float or hdr (got '" + *format + "')");
    }
    Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
    if (!up->empty()) {
      const Eigen::Vector3d v((*up)[0], (*up)[1], (*up)[2]);
      if (!(v.norm() > 0) || !v.allFinite()) throw InputError("--up must be a non-zero vector");
      rotation = RotationFromUp(v);
    }
    if (!rotate->empty()) {
      rotation = RotationFromYawPitchRoll((*rotate)[0], (*rotate)[1], (*rotate)[2]) * rotation;
    }
    opt->unwrap.rotation = rotation;
    opt->preview = !*no_preview;
    opt->latlong = !*no_latlong;
    opt->cube = !*no_cube;
    ApplyCalibrateFlags(*calib_flags, &opt->calibrate);
    RunUnwrapJob(*opt);
  });
}

}  // namespace mb::app
