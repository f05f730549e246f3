#include "capture/bracket.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "capture/bracket_internal.h"
#include "core/check.h"
#include "core/error.h"
#include "core/image_io.h"
#include "core/json_util.h"
#include "core/timer.h"

namespace mb {
namespace bracket_internal {

SampleTables MakeTables(const Frame& f, const Linearization& lin, const MergeParams& p) {
  SampleTables t;
  if (f.data.depth() == CV_32F) return t;
  t.integer = true;
  const int n = f.data.depth() == CV_8U ? 256 : 65536;
  const double scale = 1.0 / (n - 1);
  t.clip.resize(n);
  for (int c = 0; c < 3; ++c) {
    t.value[c].resize(n);
    t.weight[c].resize(n);
  }
  for (int z = 0; z < n; ++z) {
    const double x = z * scale;
    const bool clipped = x >= p.clip_level;
    t.clip[z] = clipped ? 1 : 0;
    for (int c = 0; c < 3; ++c) {
      const double v = lin(x, c);
      t.value[c][z] = static_cast<float>(v);
      t.weight[c][z] = (clipped || v <= p.noise_floor) ? 0.0f : static_cast<float>(Hat(x));
    }
  }
  return t;
}

}  // namespace bracket_internal

namespace {

using namespace bracket_internal;  // NOLINT: the stages of the merge

// ----------------------------------------------------------------- input

cv::Mat ToMat3(const Image& image, int depth, const std::string& name) {
  if (image.channels < 1 || image.channels > 4) {
    throw InputError(name + ": has " + std::to_string(image.channels) +
                     " channels (a bracket needs grey, RGB or RGBA frames)");
  }
  // Grey (and grey + alpha) is repeated into R, G, B; alpha is ignored.
  const int src_c = image.channels;
  const int map[3] = {0, src_c >= 3 ? 1 : 0, src_c >= 3 ? 2 : 0};
  cv::Mat out(image.height, image.width, CV_MAKETYPE(depth, 3));
  const double scale = FullScale(depth);
  for (int y = 0; y < image.height; ++y) {
    const float* in = image.row(y);
    for (int x = 0; x < image.width; ++x) {
      for (int c = 0; c < 3; ++c) {
        const float v = in[x * src_c + map[c]];
        if (depth == CV_32F) {
          out.ptr<float>(y)[x * 3 + c] = v;
        } else {
          const double q = std::round(std::clamp(static_cast<double>(v), 0.0, 1.0) * scale);
          if (depth == CV_8U) {
            out.ptr<std::uint8_t>(y)[x * 3 + c] = static_cast<std::uint8_t>(q);
          } else {
            out.ptr<std::uint16_t>(y)[x * 3 + c] = static_cast<std::uint16_t>(q);
          }
        }
      }
    }
  }
  return out;
}

// Where an 8/16-bit file's alpha channel is 0 or it stores no pixel (outside
// its data window) (CV_8U, 1 there), or empty when there is none.
cv::Mat TransparentPixels(const IntegerPixels& px) {
  const int a = px.metadata.alpha_channel;
  const bool has_alpha = a >= 0 && a < px.channels;
  const Image& outside = px.outside_data_window;
  if (!has_alpha && outside.empty()) return {};
  cv::Mat out(px.height, px.width, CV_8U);
  bool any = false;
  const size_t n = static_cast<size_t>(px.width) * px.height;
  for (size_t i = 0; i < n; ++i) {
    const size_t k = i * px.channels + a;
    const bool clear = (has_alpha && (px.bits == 8 ? px.bytes[k] == 0 : px.words[k] == 0)) ||
                       (!outside.empty() && outside.pixels[i] > 0.0f);
    out.data[i] = clear ? 1 : 0;
    any = any || clear;
  }
  return any ? out : cv::Mat();
}

// 8/16-bit pixels as a 3-channel Mat (grey repeated, alpha dropped).
cv::Mat IntegerToMat3(const IntegerPixels& px, const std::string& name) {
  const int depth = px.bits == 8 ? CV_8U : CV_16U;
  void* data = px.bits == 8 ? static_cast<void*>(const_cast<std::uint8_t*>(px.bytes.data()))
                            : static_cast<void*>(const_cast<std::uint16_t*>(px.words.data()));
  const cv::Mat in(px.height, px.width, CV_MAKETYPE(depth, px.channels), data);
  cv::Mat out;
  switch (px.channels) {
    case 1:
      cv::cvtColor(in, out, cv::COLOR_GRAY2RGB);
      break;
    case 2: {
      cv::Mat grey;
      cv::extractChannel(in, grey, 0);
      cv::cvtColor(grey, out, cv::COLOR_GRAY2RGB);
      break;
    }
    case 3:
      out = in.clone();
      break;
    case 4:
      cv::cvtColor(in, out, cv::COLOR_RGBA2RGB);
      break;
    default:
      throw InputError(name + ": has " + std::to_string(px.channels) +
                       " channels (a bracket needs grey, RGB or RGBA frames)");
  }
  return out;
}

void CheckExposures(const std::vector<Frame>& frames) {
  for (const Frame& f : frames) {
    if (!std::isfinite(f.exposure_s) || f.exposure_s <= 0.0) {
      throw InputError(f.name + ": exposure time " + Num(f.exposure_s) + " s is not positive");
    }
  }
  for (size_t i = 0; i < frames.size(); ++i) {
    for (size_t k = i + 1; k < frames.size(); ++k) {
      const double a = frames[i].exposure_s, b = frames[k].exposure_s;
      if (std::abs(a - b) <= kSameExposureRel * std::max(a, b)) {
        throw InputError(frames[k].name + ": has the same exposure time (" + Num(b) + " s) as " +
                         frames[i].name +
                         "; a bracket needs distinct exposures (give the right ones with "
                         "--exposures, or leave the duplicate out)");
      }
    }
  }
}

// The frame the others are aligned to: the middle exposure (the lower
// middle of an even count), as Merge orders them.
int ReferenceIndex(const std::vector<Frame>& frames) {
  std::vector<int> order(frames.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(),
            [&](int a, int b) { return frames[a].exposure_s < frames[b].exposure_s; });
  return order[(frames.size() - 1) / 2];
}

// `f` cut or padded to width x height, centred on that grid (a frame's
// centre at the grid's centre, to the pixel); padded pixels hold no data
// (NaN in a float frame, transparent in an 8/16-bit one).
void PlaceCentred(int width, int height, Frame* f) {
  const int dx = (width - f->data.cols) / 2, dy = (height - f->data.rows) / 2;
  cv::Mat data(height, width, f->data.type(), cv::Scalar::all(0));
  cv::Mat clear(height, width, CV_8U, cv::Scalar(1));
  if (f->data.depth() == CV_32F) data.setTo(cv::Scalar::all(kNaN));
  // The overlap, in the grid's pixels and in the frame's.
  const cv::Rect grid(0, 0, width, height);
  const cv::Rect placed = cv::Rect(dx, dy, f->data.cols, f->data.rows) & grid;
  const cv::Rect source(placed.x - dx, placed.y - dy, placed.width, placed.height);
  f->data(source).copyTo(data(placed));
  if (f->transparent.empty()) {
    clear(placed).setTo(0);
  } else {
    f->transparent(source).copyTo(clear(placed));
  }
  f->data = data;
  if (f->data.depth() != CV_32F) f->transparent = clear;
}

// Frames cut by hand to slightly different sizes (382 x 381, 380 x 377: as
// course material ships them) are placed centred on the reference frame's
// grid; the alignment (on the ball) finds what remains of their offsets.
// Sizes that differ by more than kMaxSizeDifference are no such crops.
void PlaceOnReferenceGrid(std::vector<Frame>* frames, std::vector<std::string>* warnings) {
  const Frame& ref = (*frames)[ReferenceIndex(*frames)];
  const int w = ref.data.cols, h = ref.data.rows;
  for (Frame& f : *frames) {
    if (f.data.cols == w && f.data.rows == h) continue;
    const std::string size = f.name + ": is " + std::to_string(f.data.cols) + " x " +
                             std::to_string(f.data.rows) + " but ";
    const std::string ref_size = ref.name + " is " + std::to_string(w) + " x " + std::to_string(h);
    if (std::abs(f.data.cols - w) > kMaxSizeDifference * w ||
        std::abs(f.data.rows - h) > kMaxSizeDifference * h) {
      throw InputError(size + ref_size +
                       " (the frames of a bracket must have the same size; frames cut by hand "
                       "may differ by up to 10 %)");
    }
    warnings->push_back(size + "the reference frame " + ref_size +
                        ": placed centred on the reference's pixels and aligned from there "
                        "(pixels outside it hold no data)");
    PlaceCentred(w, h, &f);
  }
}

void CheckSameFormat(const std::vector<Frame>& frames) {
  const Frame& a = frames[0];
  for (const Frame& f : frames) {
    if (f.data.depth() != a.data.depth() || f.linear != a.linear) {
      auto describe = [](const Frame& x) {
        return std::to_string(Bits(x)) + "-bit " + (x.linear ? "linear" : "display-encoded");
      };
      throw InputError(f.name + ": is " + describe(f) + " but " + a.name + " is " + describe(a) +
                       " (the frames of a bracket must have the same bit depth and encoding)");
    }
  }
}

// ------------------------------------------------------------ statistics

struct FrameStats {
  double clipped = 0, dark = 0, invalid = 0;
};

FrameStats ComputeStats(const Frame& f, const SampleTables& tables, const Linearization& lin,
                        const MergeParams& p) {
  const double n = 3.0 * f.data.total();
  FrameStats st;
  if (tables.integer) {
    const int codes = f.data.depth() == CV_8U ? 256 : 65536;
    std::vector<std::array<double, 3>> hist(codes, {0, 0, 0});
    for (int y = 0; y < f.data.rows; ++y) {
      const std::uint8_t* clear = f.transparent.empty() ? nullptr : f.transparent.ptr(y);
      for (int i = 0; i < f.data.cols * 3; ++i) {
        if (clear && clear[i / 3]) {
          st.invalid += 1;
          continue;
        }
        const int z = f.data.depth() == CV_8U ? f.data.ptr<std::uint8_t>(y)[i]
                                              : f.data.ptr<std::uint16_t>(y)[i];
        hist[z][i % 3] += 1;
      }
    }
    for (int z = 0; z < codes; ++z) {
      for (int c = 0; c < 3; ++c) {
        if (tables.clip[z]) {
          st.clipped += hist[z][c];
        } else if (tables.value[c][z] <= p.noise_floor) {
          st.dark += hist[z][c];
        }
      }
    }
  } else {
    for (int y = 0; y < f.data.rows; ++y) {
      const float* in = f.data.ptr<float>(y);
      for (int i = 0; i < f.data.cols * 3; ++i) {
        const float x = in[i];
        if (!std::isfinite(x) || x < 0.0f) {
          st.invalid += 1;
        } else if (!f.linear) {
          if (x >= p.clip_level) {
            st.clipped += 1;
          } else if (lin(x, i % 3) <= p.noise_floor) {
            st.dark += 1;
          }
        }
      }
    }
  }
  st.clipped /= n;
  st.dark /= n;
  st.invalid /= n;
  return st;
}

struct Plan {
  Clock::time_point start = Clock::now();    // when reading began
  std::vector<Frame> frames;                 // input order
  std::vector<std::string> exposure_source;  // per frame
  std::vector<std::string> warnings;
};

// How the response is chosen from the options and the files, and the
// provisional decoding (*lin, *response_used) that statistics, alignment and
// the choice of samples use. Throws InputError for a --response that does not
// apply to the files.
ResponseChoice ChooseResponse(const std::vector<Frame>& frames, const std::vector<int>& order,
                              ResponseMethod method, Linearization* lin,
                              std::string* response_used) {
  ResponseChoice choice;
  choice.method = method;
  choice.linear_input = frames[0].linear;
  choice.float_input = frames[0].data.depth() == CV_32F && choice.linear_input;
  if (choice.linear_input && method != ResponseMethod::kAuto && method != ResponseMethod::kLinear) {
    throw InputError(frames[0].name + ": is " + (choice.float_input ? "float" : "declared") +
                     " linear data; --response " + ResponseMethodName(method) +
                     " applies to 8/16-bit display-encoded input (use linear or auto)");
  }
  const bool recovery_asked =
      method == ResponseMethod::kDebevec || method == ResponseMethod::kRobertson;
  choice.recover = recovery_asked || (method == ResponseMethod::kAuto && !choice.linear_input);
  choice.ratio = frames[order.back()].exposure_s / frames[order.front()].exposure_s;
  if (recovery_asked && frames.size() < 2) {
    throw InputError(frames[0].name + ": --response " + ResponseMethodName(method) +
                     " recovers the camera response from at least 2 exposures; got 1 photo "
                     "(use --response srgb or linear for a single photo)");
  }
  lin->kind = choice.linear_input || method == ResponseMethod::kLinear ? Linearization::kIdentity
                                                                       : Linearization::kSrgb;
  if (choice.linear_input) {
    *response_used = choice.float_input ? "linear (float input)" : "linear (the files say linear)";
  } else if (method == ResponseMethod::kLinear) {
    *response_used = "linear (requested)";
  } else {
    *response_used = "srgb" + std::string(method == ResponseMethod::kSrgb ? " (requested)" : "");
  }
  return choice;
}

// Each frame's statistics (clipped, dark, invalid) in out->frames; throws
// InputError when no frame has usable pixels.
void TakeFrameStats(const Plan& plan, const std::vector<SampleTables>& tables,
                    const Linearization& lin, const MergeParams& params, MergedBracket* out) {
  const std::vector<Frame>& frames = plan.frames;
  out->frames.resize(frames.size());
  bool any_usable = false;
  std::string list;
  for (size_t i = 0; i < frames.size(); ++i) {
    const FrameStats stats = ComputeStats(frames[i], tables[i], lin, params);
    BracketFrameInfo& info = out->frames[i];
    info.path = frames[i].name;
    info.exposure_s = frames[i].exposure_s;
    info.exposure_source = plan.exposure_source[i];
    info.clipped_fraction = stats.clipped;
    info.dark_fraction = stats.dark;
    info.invalid_fraction = stats.invalid;
    const double unusable = stats.clipped + stats.dark + stats.invalid;
    any_usable = any_usable || unusable < 0.999;
    list += "\n  " + frames[i].name + ": " + Num(100 * stats.clipped, 4) + " % clipped, " +
            Num(100 * stats.dark, 4) + " % dark, " + Num(100 * stats.invalid, 4) + " % invalid";
  }
  if (!any_usable) {
    throw InputError(
        "no frame of the bracket has usable pixels (every one is clipped, dark "
        "or invalid):" +
        list);
  }
}

// The stages (bracket_internal.h): response choice, statistics, alignment,
// response, merge.
MergedBracket Merge(Plan plan, const BracketOptions& options) {
  auto stage = Clock::now();
  MergedBracket out;
  out.timings.read_s = std::chrono::duration<double>(stage - plan.start).count();
  const std::vector<Frame>& frames = plan.frames;
  const int count = static_cast<int>(frames.size());
  MergeParams params;
  params.clip_level = options.clip_level;
  params.noise_floor = options.noise_floor;
  params.clip_grow_px = options.clip_grow_px;

  out.warnings = plan.warnings;
  std::vector<int> order(count);  // by exposure, shortest first
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(),
            [&](int a, int b) { return frames[a].exposure_s < frames[b].exposure_s; });
  out.reference_index = order[(count - 1) / 2];

  Linearization lin;
  const ResponseChoice choice =
      ChooseResponse(frames, order, options.response, &lin, &out.response_used);
  // Provisional tables (the final response may differ): statistics,
  // alignment and the choice of samples use them.
  std::vector<SampleTables> tables(count);
  for (int i = 0; i < count; ++i) tables[i] = MakeTables(frames[i], lin, params);
  TakeFrameStats(plan, tables, lin, params, &out);

  // Alignment, chained from the reference outwards in exposure order.
  const std::vector<Eigen::Vector2d> shifts =
      options.align && count > 1 ? AlignFrames(frames, tables, lin, params, order, options, &out)
                                 : std::vector<Eigen::Vector2d>(count, Eigen::Vector2d::Zero());
  out.timings.align_s = SecondsSince(stage);
  stage = Clock::now();
  DecideResponse(frames, order, shifts, params, choice, &lin, &tables, &out);
  out.timings.response_s = SecondsSince(stage);
  stage = Clock::now();
  MergeBands(frames, tables, lin, params, order, shifts, options.threads, &out);
  out.timings.merge_s = SecondsSince(stage);
  out.seconds = SecondsSince(plan.start);
  return out;
}

}  // namespace

bool ResponseMethodFromName(const std::string& name, ResponseMethod* method) {
  for (ResponseMethod m : {ResponseMethod::kAuto, ResponseMethod::kLinear, ResponseMethod::kSrgb,
                           ResponseMethod::kDebevec, ResponseMethod::kRobertson}) {
    if (name == ResponseMethodName(m)) {
      *method = m;
      return true;
    }
  }
  return false;
}

std::string ResponseMethodName(ResponseMethod method) {
  switch (method) {
    case ResponseMethod::kAuto:
      return "auto";
    case ResponseMethod::kLinear:
      return "linear";
    case ResponseMethod::kSrgb:
      return "srgb";
    case ResponseMethod::kDebevec:
      return "debevec";
    case ResponseMethod::kRobertson:
      return "robertson";
  }
  return "";
}

// Exposure times a camera can take (a nanosecond to 11 days). Outside them
// the radiance pixel / time leaves the float range of the merged map
// (1e-40 s gave an all-zero HDR), and such a time is a typo.
constexpr double kMinExposureS = 1e-9;
constexpr double kMaxExposureS = 1e6;

std::string BracketOptions::ValidationError() const {
  for (double t : exposures_s) {
    if (!std::isfinite(t) || t <= 0.0) {
      return "--exposures: every exposure time must be a positive number of seconds (got " +
             Num(t) + ")";
    }
    if (t < kMinExposureS || t > kMaxExposureS) {
      return "--exposures: " + Num(t) + " s is not an exposure time a camera takes (" +
             Num(kMinExposureS) + " to " + Num(kMaxExposureS) + " s)";
    }
  }
  if (align_region) {
    const Eigen::Vector3d& d = *align_region;
    if (!d.allFinite() || !(d.z() > 0.0)) {
      return "align region (" + Num(d.x()) + ", " + Num(d.y()) + ", " + Num(d.z()) +
             "): needs a finite centre and a positive radius";
    }
  }
  if (!std::isfinite(max_shift_px) || max_shift_px <= 0.0) {
    return "max_shift_px must be positive (got " + Num(max_shift_px) + ")";
  }
  if (!std::isfinite(max_megapixels) || max_megapixels <= 0.0) {
    return "--max-megapixels must be positive (got " + Num(max_megapixels) + ")";
  }
  if (!(clip_level > 0.5 && clip_level <= 1.0)) {
    return "clip_level must be in (0.5, 1] (got " + Num(clip_level) + ")";
  }
  if (!(noise_floor >= 0.0 && noise_floor <= 0.1)) {
    return "noise_floor must be in [0, 0.1] (got " + Num(noise_floor) + ")";
  }
  if (clip_grow_px < 0 || clip_grow_px > 16) {
    return "clip_grow_px must be in [0, 16] (got " + std::to_string(clip_grow_px) + ")";
  }
  return "";
}

nlohmann::json MergedBracket::ToJson() const {
  nlohmann::json j;
  j["width"] = radiance.width;
  j["height"] = radiance.height;
  j["reference_index"] = reference_index;
  j["response_used"] = response_used;
  j["clipped_fraction"] = clipped_fraction;
  j["invalid_fraction"] = invalid_fraction;
  nlohmann::json fr = nlohmann::json::array();
  for (const BracketFrameInfo& f : frames) {
    fr.push_back({{"path", f.path},
                  {"exposure_s", f.exposure_s},
                  {"exposure_source", f.exposure_source},
                  {"shift_px", {f.shift_px.x(), f.shift_px.y()}},
                  {"aligned", f.aligned},
                  {"align_correlation", f.align_correlation},
                  {"align_pixels", f.align_pixels},
                  {"clipped_fraction", f.clipped_fraction},
                  {"dark_fraction", f.dark_fraction},
                  {"invalid_fraction", f.invalid_fraction}});
  }
  j["frames"] = fr;
  nlohmann::json curve = nlohmann::json::array();
  for (const auto& rgb : response_curve) curve.push_back({rgb[0], rgb[1], rgb[2]});
  j["response_curve"] = curve;
  auto number = [](double v) { return FiniteOrNull(v); };
  j["response_check"] = {{"misfit_srgb", number(response_check.misfit_srgb)},
                         {"misfit_linear", number(response_check.misfit_linear)},
                         {"misfit_recovered", number(response_check.misfit_recovered)},
                         {"shape_to_srgb", number(response_check.shape_to_srgb)},
                         {"shape_to_linear", number(response_check.shape_to_linear)},
                         {"looks_like", response_check.looks_like}};
  nlohmann::json disagreement = nlohmann::json::array();
  for (double v : exposure_disagreement_stops) disagreement.push_back(number(v));
  j["exposure_disagreement_stops"] = disagreement;
  j["warnings"] = warnings;
  j["seconds"] = seconds;
  j["timings_s"] = {{"read", timings.read_s},
                    {"align", timings.align_s},
                    {"response", timings.response_s},
                    {"merge", timings.merge_s}};
  return j;
}

MergedBracket MergeFrames(const std::vector<Image>& images, const std::vector<double>& exposures_s,
                          const std::vector<std::string>& names, const BracketOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  if (images.empty()) throw InputError("a bracket needs at least one frame");
  if (!names.empty() && names.size() != images.size()) {
    throw InputError("got " + std::to_string(names.size()) + " names for " +
                     std::to_string(images.size()) + " frames");
  }
  const std::vector<double>& times =
      options.exposures_s.empty() ? exposures_s : options.exposures_s;
  if (times.size() != images.size()) {
    throw InputError("got " + std::to_string(times.size()) + " exposure times for " +
                     std::to_string(images.size()) + " frames");
  }
  Plan plan;
  for (size_t i = 0; i < images.size(); ++i) {
    Frame f;
    f.name = names.empty() ? "frame " + std::to_string(i) : names[i];
    if (images[i].empty()) throw InputError(f.name + ": has no pixels");
    f.linear = images[i].encoding == Encoding::kLinear;
    f.data = ToMat3(images[i], CV_32F, f.name);
    f.exposure_s = times[i];
    plan.frames.push_back(std::move(f));
    plan.exposure_source.push_back("given");
  }
  CheckSameFormat(plan.frames);
  CheckExposures(plan.frames);
  PlaceOnReferenceGrid(&plan.frames, &plan.warnings);
  return Merge(std::move(plan), options);
}

MergedBracket MergeBracket(const std::vector<std::string>& paths, const BracketOptions& options) {
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);
  if (paths.empty()) throw InputError("no photos given");
  if (!options.exposures_s.empty() && options.exposures_s.size() != paths.size()) {
    throw InputError("--exposures: got " + std::to_string(options.exposures_s.size()) +
                     " exposure times for " + std::to_string(paths.size()) +
                     " photos (give one per photo, in the same order)");
  }
  ReadOptions read;
  read.to_linear = false;
  read.max_megapixels = options.max_megapixels;
  Plan plan;
  std::vector<ImageMetadata> metadata;
  for (size_t i = 0; i < paths.size(); ++i) {
    int width = 0, height = 0, channels = 0;
    const ImageMetadata header = ReadImageMetadata(paths[i], &width, &height, &channels);
    if (const std::string why = PhotoChannelsError(paths[i], header); !why.empty()) {
      throw InputError(why);
    }
    Frame f;
    f.name = paths[i];
    ImageMetadata m;
    if (header.is_float_file || header.bits_per_sample > 16) {
      // Float (and 32-bit integer) files: float values, kept as they are.
      LoadedImage loaded = ReadImage(paths[i], read);
      m = loaded.metadata;
      f.linear = loaded.image.encoding == Encoding::kLinear;
      f.data = ToMat3(loaded.image, CV_32F, f.name);
      // Transparent pixels (alpha <= 0) and those outside the data window
      // hold no data, as ReadPhoto masks them: NaN, which the merge gives no
      // weight.
      const Image& outside = loaded.outside_data_window;
      for (size_t i = 0; i < outside.pixels.size(); ++i) {
        if (outside.pixels[i] > 0.0f) {
          for (int c = 0; c < 3; ++c) f.data.ptr<float>()[3 * i + c] = kNaN;
        }
      }
      const int a = m.alpha_channel;
      if (a >= 0 && a < loaded.image.channels) {
        for (int y = 0; y < loaded.image.height; ++y) {
          const float* in = loaded.image.row(y);
          float* rgb = f.data.ptr<float>(y);
          for (int x = 0; x < loaded.image.width; ++x) {
            if (!(in[x * loaded.image.channels + a] > 0.0f)) {
              for (int c = 0; c < 3; ++c) rgb[3 * x + c] = kNaN;
            }
          }
        }
      }
    } else {
      // 8/16-bit files as stored: no float copy of a 24 MP photo.
      IntegerPixels px = ReadIntegerPixels(paths[i], read);
      m = px.metadata;
      f.linear = !px.srgb_encoded;
      f.data = IntegerToMat3(px, f.name);
      f.transparent = TransparentPixels(px);
    }
    if (!options.exposures_s.empty()) {
      f.exposure_s = options.exposures_s[i];
      plan.exposure_source.push_back("given");
    } else if (m.exposure_time_s) {
      f.exposure_s = *m.exposure_time_s;
      plan.exposure_source.push_back("exif");
    } else if (paths.size() == 1) {
      f.exposure_s = 1.0;
      plan.exposure_source.push_back("assumed");
      plan.warnings.push_back(f.name + ": no exposure time in its metadata; assumed 1 s");
    } else if (!m.invalid_exposure_time.empty()) {
      throw InputError(f.name + ": its exposure time in the metadata (EXIF ExposureTime) is " +
                       m.invalid_exposure_time +
                       ", not a positive number of seconds; give the times of all photos with "
                       "--exposures T1,T2,... (seconds, in the order of the photos)");
    } else {
      throw InputError(f.name +
                       ": has no exposure time in its metadata (EXIF ExposureTime); give the "
                       "times of all photos with --exposures T1,T2,... (seconds, in the order "
                       "of the photos)");
    }
    metadata.push_back(m);
    plan.frames.push_back(std::move(f));
  }
  for (size_t i = 1; i < plan.frames.size(); ++i) {
    if (metadata[i].bits_per_sample != metadata[0].bits_per_sample ||
        metadata[i].is_float_file != metadata[0].is_float_file) {
      auto describe = [](const ImageMetadata& m) {
        return std::to_string(m.bits_per_sample) + "-bit" + (m.is_float_file ? " float" : "");
      };
      throw InputError(paths[i] + ": is " + describe(metadata[i]) + " but " + paths[0] + " is " +
                       describe(metadata[0]) +
                       " (the frames of a bracket must have the same bit depth)");
    }
  }
  CheckSameFormat(plan.frames);
  CheckExposures(plan.frames);
  PlaceOnReferenceGrid(&plan.frames, &plan.warnings);
  return Merge(std::move(plan), options);
}

}  // namespace mb
