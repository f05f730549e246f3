#include "app/unwrap_flags.h"

#include <algorithm>

#include "core/error.h"
#include "core/frames.h"

namespace mb::app {

namespace {

// 0 means "the default" to the job; given as a flag's value it is a mistake.
CLI::Validator NotZeroPx(const std::string& name) {
  return CLI::Validator(
      [name](std::string& value) -> std::string {
        try {
          if (std::stoi(value) == 0) return name + " must be at least 2 px (got 0)";
        } catch (const std::exception&) {
          // Not a number: CLI11's own conversion reports it.
        }
        return {};
      },
      "", "not 0");
}

}  // namespace

void AddUnwrapFlags(CLI::App* cmd, UnwrapFlags* f) {
  UnwrapJobOptions* opt = &f->job;
  AddCalibrateFlags(cmd, &f->calibrate);
  cmd->add_option("--latlong", opt->latlong_width,
                  "Lat-long width in px (default 2.5 x the ball's radius in px)")
      ->check(NotZeroPx("--latlong"));
  cmd->add_option("--cube", opt->cube_size,
                  "Cube face size in px (default lat-long width / 4, rounded by --cube-round)")
      ->check(NotZeroPx("--cube"));
  cmd->add_option("--cube-round", opt->cube_round,
                  "Round the default cube face size to even (default: the nearest even size) or "
                  "pow2 (the nearest power of two)");
  cmd->add_option("--cube-layout", opt->cube_layout, "strip (default), hcross, vcross or faces");
  cmd->add_option("--angular", opt->angular_size, "Also write an angular map of this size (px)")
      ->check(NotZeroPx("--angular"));
  cmd->add_option("--spheremap", opt->sphere_size,
                  "Also write an orthographic sphere map of this size (px)")
      ->check(NotZeroPx("--spheremap"));
  cmd->add_flag("--no-latlong", f->no_latlong, "Do not write the lat-long map");
  cmd->add_flag("--no-cube", f->no_cube, "Do not write the cube map");
  cmd->add_option("--filter", f->filter, "nearest, bilinear or adaptive (default; alias ewa)");
  cmd->add_option("--mapping", f->mapping,
                  "exact (finite distance, default) or orthographic (other tools' assumption, "
                  "for comparison)");
  cmd->add_option("--rotate", f->rotate, "Rotate the output: yaw,pitch,roll in degrees")
      ->delimiter(',')
      ->expected(3);
  cmd->add_option("--up", f->up, "World vector (output frame) that becomes +Y: X,Y,Z")
      ->delimiter(',')
      ->expected(3);
  cmd->add_option("--rim-band-deg", opt->unwrap.rim_band_deg,
                  "Directions this close to the blind cone get alpha 0: at least this (default 2), "
                  "widened to the ball's outermost pixel and the fit's uncertainty");
  cmd->add_option("--reflectance", f->reflectance,
                  "Divide the ball's reflectance out of the maps: none (default), constant:R "
                  "or fresnel:n,k (chrome at 550 nm: fresnel:3.17,3.3)");
  cmd->add_option("--exposures", f->exposures,
                  "Bracket: exposure times T1,T2,... in seconds (0.004 or 1/250), one per photo "
                  "in order (default: EXIF)");
  cmd->add_option("--response", f->response,
                  "Bracket: auto (default: linear for float files, else recovered with "
                  "Debevec-Malik), linear, srgb, debevec or robertson");
  cmd->add_flag("--no-align", f->no_align, "Bracket: do not align the frames (tripod)");
  cmd->add_option("--mask", opt->mask_path,
                  "Image the size of the photo: where it is white (above half), photo pixels "
                  "get no weight in the maps (paint out the stand, the photographer)");
  cmd->add_option("--mask-camera", opt->mask_camera_deg,
                  "Give alpha 0 to directions within this many degrees of the direction back to "
                  "the camera (the camera and the photographer; default 0 = none)");
  cmd->add_flag("--density", opt->unwrap.density_channel,
                "Add a channel D: photo pixels per steradian");
  cmd->add_option("--format", f->format, "exr (half, default), exr-float or hdr");
  cmd->add_option("--compression", opt->compression, kExrCompressionHelp);
  cmd->add_flag("--no-preview", f->no_preview, "Do not write sRGB PNG previews");
  cmd->add_option("--preview-exposure", opt->preview_exposure, "Preview exposure in stops");
}

UnwrapJobOptions ApplyUnwrapFlags(const UnwrapFlags& f) {
  UnwrapJobOptions opt = f.job;
  std::string reflectance_error;
  if (!Reflectance::Parse(f.reflectance, &opt.reflectance, &reflectance_error)) {
    throw InputError("--reflectance: " + reflectance_error);
  }
  if (!ResponseMethodFromName(f.response, &opt.bracket.response)) {
    throw InputError("--response must be auto, linear, srgb, debevec or robertson (got '" +
                     f.response + "')");
  }
  opt.bracket.align = !f.no_align;
  if (!f.exposures.empty()) opt.bracket.exposures_s = ParseExposures(f.exposures);
  if (!SampleFilterFromName(f.filter, &opt.unwrap.filter)) {
    throw InputError("--filter must be nearest, bilinear or adaptive (got '" + f.filter + "')");
  }
  if (f.mapping == "exact") {
    opt.unwrap.mapping = BallMapping::kFiniteDistance;
  } else if (f.mapping == "orthographic") {
    opt.unwrap.mapping = BallMapping::kOrthographic;
  } else {
    throw InputError("--mapping must be exact or orthographic (got '" + f.mapping + "')");
  }
  if (!MapFileFormatFromName(f.format, &opt.format)) {
    throw InputError("--format must be exr, exr-float or hdr (got '" + f.format + "')");
  }
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  if (!f.up.empty()) {
    const Eigen::Vector3d v(f.up[0], f.up[1], f.up[2]);
    if (!(v.norm() > 0) || !v.allFinite()) throw InputError("--up must be a non-zero vector");
    rotation = RotationFromUp(v);
  }
  if (!f.rotate.empty()) {
    rotation = RotationFromYawPitchRoll(f.rotate[0], f.rotate[1], f.rotate[2]) * rotation;
  }
  opt.unwrap.rotation = rotation;
  opt.preview = !f.no_preview;
  opt.latlong = !f.no_latlong;
  opt.cube = !f.no_cube;
  ApplyCalibrateFlags(f.calibrate, &opt.calibrate);
  return opt;
}

UnwrapJobOptions ParseUnwrapFlags(const std::vector<std::string>& args) {
  UnwrapFlags flags;
  CLI::App parser{"per-capture unwrap options", "options"};
  AddUnwrapFlags(&parser, &flags);
  RefuseEmptyAndNonFiniteValues(&parser);
  // CLI11 takes a vector of arguments last first.
  std::vector<std::string> reversed(args.rbegin(), args.rend());
  try {
    parser.parse(reversed);
  } catch (const CLI::ParseError& e) {
    throw InputError(e.what());
  }
  return ApplyUnwrapFlags(flags);
}

}  // namespace mb::app
