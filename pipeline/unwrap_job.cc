#include "pipeline/unwrap_job.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <memory>
#include <mutex>
#include <optional>
#include <sstream>
#include <vector>

#include <unistd.h>

#include "core/error.h"
#include "core/file_util.h"
#include "core/json_util.h"
#include "pipeline/unwrap_stages.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using unwrap_stages::CubeStems;
using unwrap_stages::kMaxCubeFace;
using unwrap_stages::kMaxDiscMapSize;
using unwrap_stages::kMaxMapSize;

// 0 = not asked for; the smallest map a projection can have is 2 px (a
// lat-long of width 4: its height is width / 2).
std::string SizeError(const char* option, int value, int min_px, int max_px) {
  if (value == 0 || (value >= min_px && value <= max_px)) return "";
  return std::string(option) + " must be between " + std::to_string(min_px) + " and " +
         std::to_string(max_px) + " px (got " + std::to_string(value) + ")";
}

// Fails early, before any work, if nothing can be written in the folder.
void CheckWritable(const std::string& dir) {
  const fs::path probe = fs::path(dir) / (".mirrorball_write_test_" + std::to_string(getpid()));
  // Registered like any temporary, so that an interrupt now removes it too.
  RegisterTempFile(probe.string());
  bool ok;
  {
    std::ofstream out(probe);
    ok = out && (out << "x") && out.flush();
  }
  DiscardTempFile(probe.string());
  if (!ok) throw OutputError(dir + ": cannot write in the output folder");
}

}  // namespace

std::vector<std::string> UnwrapJobOutputs(const UnwrapJobOptions& o) {
  std::vector<std::string> stems;
  if (o.latlong) stems.push_back("latlong");
  if (o.cube) {
    for (const std::string& stem : CubeStems(o.cube_layout)) stems.push_back(stem);
  }
  if (o.angular_size > 0) stems.push_back("angular");
  if (o.sphere_size > 0) stems.push_back("sphere");
  const fs::path dir(o.out_dir);
  std::vector<std::string> out;
  for (const std::string& stem : stems) {
    out.push_back((dir / (stem + MapFileExtension(o.format))).string());
    if (o.preview) out.push_back((dir / (stem + "_preview.png")).string());
  }
  if (o.calib_path.empty()) out.push_back((dir / "overlay.png").string());
  out.push_back((dir / "report.json").string());
  return out;
}

namespace {

// Refuses, before any work, a run that would write over one of its inputs
// (a mask painted on the last run's overlay.png, a calibration kept as the
// output folder's report.json).
void CheckOutputsAreNotInputs(const UnwrapJobOptions& o) {
  std::vector<std::pair<std::string, std::string>> inputs;  // (path, option)
  for (const std::string& p : o.photos) inputs.emplace_back(p, "a photo");
  if (!o.calib_path.empty()) inputs.emplace_back(o.calib_path, "--calib");
  if (!o.mask_path.empty()) inputs.emplace_back(o.mask_path, "--mask");
  std::error_code ec;
  for (const std::string& out : UnwrapJobOutputs(o)) {
    if (!fs::exists(out, ec)) continue;
    for (const auto& [in, what] : inputs) {
      if (fs::equivalent(out, in, ec)) {
        throw OutputError(out + ": refusing to overwrite an input of this command (" + what + " " +
                          in + "); choose another --out or move the input");
      }
    }
  }
}

}  // namespace

std::string UnwrapJobOptions::ValidationError() const {
  if (photos.empty()) return "no photo given";
  if (!bracket.exposures_s.empty() && bracket.exposures_s.size() != photos.size()) {
    return "--exposures gives " + std::to_string(bracket.exposures_s.size()) +
           " exposure times for " + std::to_string(photos.size()) + " photos";
  }
  if (photos.size() > 1) {
    const std::string e = bracket.ValidationError();
    if (!e.empty()) return e;
  } else {
    // One photo is no bracket: what would change the result must not be
    // silently ignored (--response linear / srgb say how it is encoded).
    if (!bracket.exposures_s.empty()) {
      return "--exposures is for a bracket (several photos); one photo's maps are in its own "
             "linear units";
    }
    if (bracket.response == ResponseMethod::kDebevec ||
        bracket.response == ResponseMethod::kRobertson) {
      return "--response " + ResponseMethodName(bracket.response) +
             " recovers a camera curve from a bracket (several photos); for one photo give "
             "--response linear or srgb";
    }
  }
  if (calib_path.empty()) {
    const std::string e = calibrate.ValidationError();
    if (!e.empty()) return e;
  } else {
    // The calibration gives the camera and the ball: options for finding
    // and fitting them would be silently ignored.
    const IntrinsicsOptions& in = calibrate.intrinsics;
    std::vector<std::string> unused;
    if (in.focal_px) unused.push_back("--focal-px");
    if (in.focal_mm) unused.push_back("--focal-mm");
    if (in.sensor_width_mm) unused.push_back("--sensor-mm");
    if (in.fov_deg) unused.push_back("--fov-deg");
    if (in.principal_px) unused.push_back("--principal");
    if (in.distortion) unused.push_back("--distortion");
    if (!in.camera_file.empty()) unused.push_back("--camera");
    if (calibrate.model != ModelChoice::kAuto) unused.push_back("--model");
    // (A bracket's frames are aligned on the ball the hint, region and
    // confidence find: used then.)
    if (photos.size() == 1) {
      if (calibrate.detect.hint) unused.push_back("--hint");
      if (calibrate.detect.region) unused.push_back("--region");
      if (calibrate.detect.min_confidence != DetectOptions{}.min_confidence) {
        unused.push_back("--min-confidence");
      }
    }
    if (calibrate.ball_radius_mm) unused.push_back("--ball-radius-mm");
    if (!unused.empty()) {
      std::string names;
      for (const std::string& n : unused) names += (names.empty() ? "" : ", ") + n;
      return "--calib gives the camera and the ball; " + names +
             (unused.size() == 1 ? " is" : " are") +
             " for finding and fitting them and would be ignored (calibrate again with " +
             (unused.size() == 1 ? "it" : "them") + ", or leave out --calib)";
    }
  }
  if (out_dir.empty()) return "no output folder given (--out)";
  for (const std::string& e : {SizeError("--latlong", latlong_width, 4, kMaxMapSize),
                               SizeError("--cube", cube_size, 2, kMaxCubeFace),
                               SizeError("--angular", angular_size, 2, kMaxDiscMapSize),
                               SizeError("--spheremap", sphere_size, 2, kMaxDiscMapSize)}) {
    if (!e.empty()) return e;
  }
  if (latlong_width % 2 != 0) return "--latlong width must be even (the height is width / 2)";
  if (cube_layout != "strip" && cube_layout != "hcross" && cube_layout != "vcross" &&
      cube_layout != "faces") {
    return "--cube-layout must be strip, hcross, vcross or faces (got '" + cube_layout + "')";
  }
  if (cube_round != "even" && cube_round != "pow2") {
    return "--cube-round must be even or pow2 (got '" + cube_round + "')";
  }
  if (cube_size != 0 && cube_round != "even") {
    return "--cube-round rounds the default cube face size; with --cube " +
           std::to_string(cube_size) + " it would be ignored (give one of them)";
  }
  if (!latlong && !cube && angular_size == 0 && sphere_size == 0) return "no map requested";
  if (!std::isfinite(preview_exposure)) return "--preview-exposure must be a number of stops";
  if (const std::string e = ExrCompressionError("--compression", compression); !e.empty()) return e;
  if (!(mask_camera_deg >= 0.0 && mask_camera_deg <= 90.0)) {
    return "--mask-camera must be an angle in degrees from 0 to 90";
  }
  return unwrap.ValidationError();
}

namespace {

// A map with no valid texel is not a result (a calibration whose ball lies
// outside the photo, a mask that covers the whole ball): an error, and the
// staged files are dropped with the transaction.
void CheckMapsNotEmpty(const std::vector<UnwrapReport::Map>& maps,
                       const UnwrapJobOptions& options) {
  for (const UnwrapReport::Map& m : maps) {
    if (m.coverage.valid_fraction > 0.0) return;
  }
  if (maps.empty()) return;
  const UnwrapStats& s = maps[0].coverage;
  std::ostringstream os;
  os << "the maps would be empty: no direction has data (masked by --mask or --mask-camera: "
     << std::setprecision(3) << 100.0 * s.masked_fraction
     << " %, outside the photo: " << 100.0 * s.outside_photo_fraction
     << " %, rim band: " << 100.0 * s.rim_band_fraction
     << " %, blind cone: " << 100.0 * s.blind_cone_fraction << " %)"
     << (options.mask_path.empty() ? "" : "; check --mask " + options.mask_path)
     << (options.calib_path.empty() ? "" : "; check --calib " + options.calib_path);
  throw OutcomeError(os.str(), kExitFailure);
}

}  // namespace

UnwrapJobResult RunUnwrapJob(const UnwrapJobOptions& options) {
  namespace st = unwrap_stages;
  const int num_maps = (options.latlong ? 1 : 0) + (options.cube ? 1 : 0) +
                       (options.angular_size > 0 ? 1 : 0) + (options.sphere_size > 0 ? 1 : 0);
  st::JobContext ctx(options, 2 + num_maps);
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  CheckOutputsAreNotInputs(options);
  if (options.format == MapFileFormat::kHdr) {
    ctx.diagnostics.Warn(
        "--format hdr: Radiance HDR holds RGB only; the maps' alpha (where the ball shows a "
        "direction), the other channels and the mirrorball:* header are left out (validate "
        "needs --projection)");
  }

  // Everything that can be wrong with the inputs is found before anything is
  // written.
  const st::UnwrapInput input = st::ReadUnwrapInput(ctx);
  const st::UnwrapCalibration cal = st::CalibrateUnwrap(ctx, input);
  const st::ClippedOnBall clipped = st::CountClippedOnBall(ctx, input, cal);
  const st::PhotoMasks masks = st::BuildPhotoMasks(ctx, input, cal);
  st::MapPlan plan = st::PlanMaps(ctx, input, cal, masks);

  // All or nothing: inside the caller's transaction (the CLI's, a batch's)
  // the files are staged there; otherwise in the job's own, committed when
  // the report is written. Missing folders are made, and removed again if
  // the job fails.
  std::optional<OutputTransaction> own_transaction;
  if (!InOutputTransaction()) own_transaction.emplace();
  MakeOutputFolder(options.out_dir);
  CheckWritable(options.out_dir);
  // One run at a time in a folder, or report.json of one run could sit
  // beside latlong.exr of another. The claim must last until the files are
  // renamed into place: with the job's own transaction that is here; the
  // caller's (the CLI's) commits after the return, so the claim then lasts
  // as long as the process.
  auto claim = std::make_unique<OutputFolderClaim>(options.out_dir);
  for (const std::string& stale : claim->removed()) {
    ctx.diagnostics.Note("removed " + stale + ", a temporary file left by a run that was killed");
  }
  if (!own_transaction) {
    static std::vector<std::unique_ptr<OutputFolderClaim>>* held =
        new std::vector<std::unique_ptr<OutputFolderClaim>>;  // never freed: until exit
    static std::mutex held_mutex;
    std::lock_guard<std::mutex> lock(held_mutex);
    held->push_back(std::move(claim));
  }

  st::MapWriter maps(ctx, input, cal, plan);
  maps.WriteAll();
  CheckMapsNotEmpty(maps.maps(), options);
  UnwrapJobResult result;
  result.written = maps.written();
  if (cal.fitted) result.written.push_back(st::WriteOverlay(ctx, input, cal.fitted->detection));
  const UnwrapReport report =
      st::BuildUnwrapReport(ctx, st::ReportInputs{input, cal, clipped, masks, plan, maps});
  result.report_path = (fs::path(options.out_dir) / "report.json").string();
  WriteTextFileAtomic(result.report_path, FiniteJsonText(report.ToJson(), result.report_path));
  result.written.push_back(result.report_path);
  if (own_transaction) own_transaction->Commit();
  ctx.progress.Finish();
  std::ostringstream os;
  os << result.written.size() << " files in " << options.out_dir << " (" << ctx.times.Summary()
     << ", total " << std::setprecision(3) << ctx.total.Seconds() << " s)";
  result.summary = os.str();
  return result;
}

}  // namespace mb
