// mirrorball detect: find the mirror ball(s) in a photo (capture/detect.h).

#include <filesystem>
#include <iomanip>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "app/commands.h"
#include "app/common_options.h"
#include "capture/detect.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/image_io.h"

namespace mb::app {
void AddDetectCommand(CLI::App& app) {
  struct Args {
    std::string photo;
    std::string json_path;
    std::string overlay_path;
    std::vector<double> hint;
    std::vector<int> region;
    bool quiet = false;
    bool no_points = false;
    DetectOptions options;
    ReadOptions read;
  };
  auto args = std::make_shared<Args>();
  CLI::App* cmd = app.add_subcommand(
      "detect",
      "Find the mirror ball(s) in a photo to sub-pixel accuracy: the outline as an ellipse\n"
      "(OpenCV pixel convention), the edge points used and rejected, the RMS residual,\n"
      "the visible fraction of the outline and a confidence. Example:\n"
      "  mirrorball detect photo.jpg --json ball.json --overlay check.png\n"
      "Exit status 3 when no ball is found (nothing is written).");
  cmd->add_option("photo", args->photo, "Photo (JPEG, PNG, TIFF, EXR, HDR, ...)")->required();
  cmd->add_option("--json", args->json_path, "Write the detections as JSON to this file");
  cmd->add_option("--overlay", args->overlay_path,
                  "Write a PNG of the photo with the fitted outline (green), accepted edge\n"
                  "points (yellow) and rejected ones (red)");
  cmd->add_option("--hint", args->hint, "Approximate ball: X,Y,R in photo pixels")
      ->delimiter(',')
      ->expected(3);
  cmd->add_option("--region", args->region,
                  "Search only for balls centred in this rectangle: X,Y,W,H in photo pixels")
      ->delimiter(',')
      ->expected(4);
  cmd->add_option("--max-balls", args->options.max_balls, "Report at most N balls (default 4)");
  cmd->add_option("--min-radius", args->options.min_radius_px,
                  "Smallest ball radius searched for, px (default 16)");
  cmd->add_option("--max-radius", args->options.max_radius_px,
                  "Largest ball radius searched for, px (default: no limit)");
  cmd->add_option("--min-confidence", args->options.min_confidence,
                  "Drop balls below this confidence, 0..1 (default 0.35)");
  cmd->add_option("--edge-sigma", args->options.edge_sigma_px,
                  "Smoothing of the edge profiles, px (default 1)");
  cmd->add_flag("--circle", args->options.circle_only,
                "Fit a circle instead of an ellipse (orthographic or centred view)");
  cmd->add_flag("--no-points", args->no_points, "Leave the edge points out of the JSON");
  AddReadFlags(cmd, &args->read);
  cmd->add_flag("-q,--quiet", args->quiet, "No summary on stdout");
  SetAction(cmd, [args]() {
    DetectOptions& opt = args->options;
    if (!args->hint.empty()) {
      CircleHint h;
      h.center_px = Eigen::Vector2d(args->hint[0], args->hint[1]);
      h.radius_px = args->hint[2];
      opt.hint = h;
    }
    if (!args->region.empty()) {
      opt.region = PixelRegion{args->region[0], args->region[1], args->region[2], args->region[3]};
    }
    const std::string problem = opt.ValidationError();
    if (!problem.empty()) throw InputError("detect: " + problem);
    std::error_code ec;
    if (!args->json_path.empty() && !args->overlay_path.empty() &&
        std::filesystem::weakly_canonical(args->json_path, ec) ==
            std::filesystem::weakly_canonical(args->overlay_path, ec)) {
      throw InputError("--json and --overlay are the same file (" + args->json_path +
                       "): one would be lost");
    }

    const LoadedImage loaded = ReadPhoto(args->photo, args->read);
    const std::string repaired = loaded.repair.Summary(args->photo);
    if (!repaired.empty()) std::cerr << "mirrorball: warning: " << repaired << "\n";
    for (const std::string* out : {&args->json_path, &args->overlay_path}) {
      if (!out->empty()) CheckOutputPath(*out);
    }
    DetectResult result;
    try {
      result = DetectBalls(loaded.image, opt);
    } catch (const InputError& e) {  // e.g. a photo too small to search
      throw InputError(args->photo + ": " + e.what(), e.exit_status());
    }
    if (result.balls.empty()) {
      if (!args->overlay_path.empty() && !result.alternatives.empty()) {
        WriteOptions wo;
        wo.format = PixelFormat::kUint8;
        WriteImage(args->overlay_path, DrawDetectOverlay(loaded.image, result), wo);
      }
      throw InputError(args->photo + ": no mirror ball found (" + NoBallAdvice(opt, result) + ")",
                       kExitNoBall);
    }
    if (!args->json_path.empty()) {
      DetectJsonOptions jo;
      jo.photo_path = args->photo;
      jo.include_points = !args->no_points;
      WriteTextFileAtomic(args->json_path, DetectResultToJson(result, jo));
    }
    if (!args->overlay_path.empty()) {
      WriteOptions wo;
      wo.format = PixelFormat::kUint8;
      WriteImage(args->overlay_path, DrawDetectOverlay(loaded.image, result), wo);
    }
    if (!args->quiet) {
      std::cout << std::fixed << std::setprecision(3);
      for (size_t i = 0; i < result.balls.size(); ++i) {
        const DetectedBall& b = result.balls[i];
        std::cout << "ball " << i << ": center (" << b.ellipse.center_px.x() << ", "
                  << b.ellipse.center_px.y() << ") px, axes " << b.ellipse.semi_major_px << " x "
                  << b.ellipse.semi_minor_px << " px, angle " << b.ellipse.angle_deg
                  << " deg, radius " << b.equivalent_radius_px << " px, rms " << b.rms_px
                  << " px, visible " << b.visible_fraction << ", confidence " << b.confidence
                  << (b.is_chrome ? ", chrome" : ", smooth") << "\n";
      }
      std::cout << std::setprecision(1) << "time " << result.timings.total_ms << " ms\n";
      if (!args->json_path.empty()) std::cout << "wrote " << args->json_path << "\n";
      if (!args->overlay_path.empty()) std::cout << "wrote " << args->overlay_path << "\n";
    }
  });
}

}  // namespace mb::app
