// mirrorball merge: the photos of an exposure bracket -> one linear HDR image
// (pipeline/merge_job.h over capture/bracket.h).

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <iostream>
#include <sstream>

#include "app/commands.h"
#include "app/common_options.h"
#include "core/error.h"
#include "pipeline/merge_job.h"

namespace mb::app {
namespace {}  // namespace

void AddMergeCommand(CLI::App& app) {
  auto opt = std::make_shared<MergeJobOptions>();
  auto exposures = std::make_shared<std::string>();
  auto response = std::make_shared<std::string>("auto");
  auto no_align = std::make_shared<bool>(false);
  auto region = std::make_shared<std::vector<double>>();
  CLI::App* cmd = app.add_subcommand(
      "merge", "Exposure bracket -> one linear HDR image (EXR/HDR), with a validity mask");
  cmd->footer(
      "Exposure times come from EXIF (ExposureTime) unless --exposures gives them.\n"
      "8/16-bit photos: the camera response is recovered (Debevec) or given; EXR/HDR\n"
      "photos are taken as linear. Frames are aligned to the middle exposure.\n"
      "Example:\n"
      "  mirrorball merge ball_*.jpg --out ball.exr --mask ball_mask.png --json ball.json");
  cmd->add_option("photos", opt->photos, "The photos of one bracket, any order (required)")
      ->required();
  cmd->add_option("--out", opt->out_path, "Output HDR image: .exr (float) or .hdr (required)")
      ->required();
  cmd->add_option("--exposures", *exposures,
                  "Exposure times T1,T2,... in seconds (0.004 or 1/250), one per photo in "
                  "order; overrides EXIF");
  cmd->add_option("--response", *response,
                  "auto (default: linear for EXR/HDR, else recovered by Debevec with an sRGB "
                  "fallback), linear, srgb, debevec or robertson");
  cmd->add_flag("--no-align", *no_align, "Do not estimate and undo camera shake");
  cmd->add_option("--align-region", *region,
                  "Align on this disc only: X,Y,R in pixels of the reference photo (e.g. the "
                  "ball)")
      ->delimiter(',')
      ->expected(3);
  cmd->add_option("--max-shift", opt->bracket.max_shift_px,
                  "Largest believable shift between frames, px (default 16)");
  cmd->add_option("--threads", opt->bracket.threads,
                  "Worker threads (0 = all cores; the result does not depend on it)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--max-megapixels", opt->bracket.max_megapixels,
                  "Refuse photos above this many megapixels (default 200)");
  cmd->add_option("--mask", opt->mask_path,
                  "Also write the validity mask as a PNG: 0 ok, 255 clipped in every frame "
                  "(value is a lower bound), 128 no usable sample");
  cmd->add_option("--json", opt->json_path, "Also write the merge report (JSON)");
  cmd->add_option("--compression", opt->compression, kExrCompressionHelp);
  auto quiet = std::make_shared<bool>(false);
  cmd->add_flag("-q,--quiet", *quiet, "No summary on stdout (warnings still go to stderr)");
  SetAction(cmd, [opt, exposures, response, no_align, region, quiet]() {
    if (!exposures->empty()) opt->bracket.exposures_s = ParseExposures(*exposures);
    if (!ResponseMethodFromName(*response, &opt->bracket.response)) {
      throw InputError("--response must be auto, linear, srgb, debevec or robertson (got '" +
                       *response + "')");
    }
    opt->bracket.align = !*no_align;
    if (!region->empty()) {
      opt->bracket.align_region = Eigen::Vector3d((*region)[0], (*region)[1], (*region)[2]);
    }
    const MergedBracket m = RunMergeJob(*opt);
    for (const std::string& w : m.warnings) std::cerr << "mirrorball: warning: " << w << "\n";
    if (*quiet) return;
    std::cout << "merge: " << m.frames.size() << " photo(s), " << m.radiance.width << " x "
              << m.radiance.height << ", response " << m.response_used << ", reference "
              << m.frames[m.reference_index].path << "\n";
    for (const BracketFrameInfo& f : m.frames) {
      std::cout << "  " << f.path << ": " << f.exposure_s << " s (" << f.exposure_source
                << "), shift " << f.shift_px.x() << ", " << f.shift_px.y() << " px"
                << (f.aligned ? "" : " (not estimated)") << ", " << 100 * f.clipped_fraction
                << " % clipped, " << 100 * f.dark_fraction << " % dark\n";
    }
    std::cout << "  clipped in every frame: " << 100 * m.clipped_fraction
              << " % of the pixels; no usable sample: " << 100 * m.invalid_fraction << " %; "
              << m.seconds << " s\n";
    std::cout << "wrote " << opt->out_path << "\n";
    if (!opt->mask_path.empty()) std::cout << "wrote " << opt->mask_path << "\n";
    if (!opt->json_path.empty()) std::cout << "wrote " << opt->json_path << "\n";
  });
}

}  // namespace mb::app
