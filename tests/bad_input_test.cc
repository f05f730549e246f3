// The catalogue of bad input (docs/robustness.md): every command as a user
// runs it, fed what real users and hostile files throw at it. Each case checks
// the exit status (core/error.h), that the message names the file and the
// problem, and that nothing is left behind: no output, no temporary, no
// change to an input.
//
// Table-driven: a new command (e.g. `merge`) joins the catalogue by adding a
// row to kCommands; a new kind of bad file by adding a row to kBadFiles. All
// bad files are made at run time in the test's own folder.

#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include <OpenImageIO/imageio.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/image_io.h"
#include "synth/render.h"
#include "synth/scene.h"
#include "tests/cli_runner.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using ::mb::testing::FreshTempDir;
using ::mb::testing::RunMirrorball;
using ::mb::testing::RunOptions;
using ::mb::testing::RunResult;

// --- Files -----------------------------------------------------------------

bool Contains(const std::string& haystack, const std::string& needle) {
  return haystack.find(needle) != std::string::npos;
}

std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream os;
  os << in.rdbuf();
  return os.str();
}

void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << bytes;
  ASSERT_TRUE(out.good()) << path;
}

// Every file and folder under `dir`, relative to it ("" if dir is missing).
std::set<std::string> Tree(const std::string& dir) {
  std::set<std::string> out;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    out.insert(fs::relative(e.path(), dir).string());
  }
  return out;
}

std::string Join(const std::set<std::string>& names) {
  std::string s;
  for (const auto& n : names) s += (s.empty() ? "" : ", ") + n;
  return s;
}

// The chrome ball of every photo here: a Fresnel ball reflecting a sky with a
// sun, in front of a dark wall, centred, at 8 radii (59 px radius at 240 x
// 180). Detectable, and small enough to keep each run fast.
synth::Scene BallScene(int width, int height) {
  synth::Scene s;
  s.image.width_px = width;
  s.image.height_px = height;
  s.camera.fx_px = s.camera.fy_px = synth::kDefaultFocalPerWidth * width;
  s.camera.cx_px = 0.5 * (width - 1);
  s.camera.cy_px = 0.5 * (height - 1);
  s.ball.radius = 1.0;
  s.ball.center_in_cam = synth::BallCenterFromPixel(
      s, Eigen::Vector2d(0.5 * (width - 1), 0.5 * (height - 1)), 8.0, 1.0);
  s.reflectance.model = synth::ReflectanceModel::kFresnel;
  s.env.source = synth::EnvSource::kSky;
  s.background.kind = synth::BackgroundKind::kConstant;
  s.background.rgb = Eigen::Vector3d::Constant(0.05);
  s.render.supersample = 1;
  return s;
}

// Renders the ball to `path` (format from the extension; .exr is float) with
// its truth JSON beside it; returns the truth's path.
std::string RenderBall(const std::string& path, int width = 240, int height = 180) {
  const synth::Scene scene = BallScene(width, height);
  synth::RenderOptions ro;
  ro.threads = 2;
  return synth::WriteRender(scene, synth::Render(scene, ro), path).truth_path;
}

// The linear RGB frame of the ball photo, for writing variants of it.
Image BallFrame(int width = 240, int height = 180) {
  const synth::Scene scene = BallScene(width, height);
  synth::RenderOptions ro;
  ro.threads = 2;
  return synth::Render(scene, ro).linear_frames[0];
}

// The ball photo `dir`/good<ext> (with good.json, its truth), rendered once.
std::string Good(const std::string& dir, const std::string& ext) {
  const std::string path = dir + "/good" + ext;
  if (!fs::exists(path)) RenderBall(path);
  return path;
}

std::string Truncated(const std::string& source, const std::string& dest) {
  const std::string bytes = ReadBytes(source);
  WriteBytes(dest, bytes.substr(0, bytes.size() / 2));
  return dest;
}

uint32_t Crc32(const std::string& bytes) {
  uint32_t crc = 0xffffffffu;
  for (unsigned char b : bytes) {
    crc ^= b;
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xedb88320u & (0u - (crc & 1u)));
  }
  return ~crc;
}

std::string BigEndian32(uint32_t v) {
  return std::string{static_cast<char>(v >> 24), static_cast<char>(v >> 16),
                     static_cast<char>(v >> 8), static_cast<char>(v)};
}

std::string PngChunk(const std::string& type, const std::string& data) {
  return BigEndian32(static_cast<uint32_t>(data.size())) + type + data +
         BigEndian32(Crc32(type + data));
}

// A 67-byte PNG that declares 100000 x 100000 RGB pixels (a decompression
// bomb: 30 GB of pixels, or 120 GB as floats).
std::string PngBomb(const std::string& path) {
  const std::string ihdr =
      BigEndian32(100000) + BigEndian32(100000) + std::string("\x08\x02\0\0\0", 5);
  const std::string idat("\x78\x9c\x03\x00\x00\x00\x00\x01", 8);  // zlib of nothing
  WriteBytes(path, std::string("\x89PNG\r\n\x1a\n", 8) + PngChunk("IHDR", ihdr) +
                       PngChunk("IDAT", idat) + PngChunk("IEND", ""));
  return path;
}

// A small valid EXR whose header is then made to declare 100000 x 100000
// pixels (the dataWindow attribute: box2i xMin, yMin, xMax, yMax).
// DWAB compression keeps the table of line offsets small (one per 256 lines),
// so the header is complete in a 5 KB file.
std::string ExrBomb(const std::string& path) {
  WriteOptions wo;
  wo.attributes["compression"] = "dwab";
  WriteImage(path, Image(8, 8, 3), wo);
  std::string bytes = ReadBytes(path);
  const std::string key("dataWindow\0box2i\0", 17);
  const size_t at = bytes.find(key);
  EXPECT_NE(at, std::string::npos);
  const int32_t window[4] = {0, 0, 99999, 99999};  // little-endian on every Linux we run
  bytes.replace(at + key.size() + 4, 16, reinterpret_cast<const char*>(window), 16);
  WriteBytes(path, bytes + std::string(4096, '\0'));
  return path;
}

std::string CmykTiff(const std::string& path) {
  WriteOptions wo;
  wo.format = PixelFormat::kUint8;
  wo.channel_names = {"C", "M", "Y", "K"};
  wo.attributes["tiff:ColorSpace"] = "CMYK";
  Image img(16, 16, 4, Encoding::kSrgb);
  for (float& v : img.pixels) v = 0.5f;
  WriteImage(path, img, wo);
  return path;
}

// One frame of a bracket: a ramp of radiance 0.35 to 26 (with a vertical
// ripple, so that alignment has texture in both directions) taken at
// `exposure_s` by an sRGB camera (8-bit; TIFF keeps the EXIF exposure time
// when `exif`).
std::string BracketFrame(const std::string& path, double exposure_s, bool exif = false,
                         int width = 240, int height = 180) {
  Image img(width, height, 3);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      const double radiance =
          0.5 * std::pow(40.0, x / (width - 1.0)) * (1.0 + 0.3 * std::sin(0.15 * y));
      for (int c = 0; c < 3; ++c) {
        img.at(x, y, c) = static_cast<float>(std::min(1.0, radiance * exposure_s));
      }
    }
  }
  WriteOptions wo;
  wo.format = PixelFormat::kUint8;
  if (exif) wo.exposure_time_s = exposure_s;
  WriteImage(path, img, wo);
  return path;
}

// --- The commands ----------------------------------------------------------

// Each command reading `input` (a photo, or a map / environment where the
// command reads those), with every output under `out_dir`. `good_truth` is a
// valid render truth for commands that need one.
struct Command {
  const char* name;
  bool has_pixel_limit_flag;  // --max-megapixels
  bool needs_truth;
  std::function<std::vector<std::string>(const std::string& input, const std::string& out_dir,
                                         const std::string& good_truth)>
      args;
};

const std::vector<Command>& Commands() {
  static const std::vector<Command> commands = {
      {"detect", true, false,
       [](const std::string& in, const std::string& out, const std::string&) {
         return std::vector<std::string>{
             "detect", in, "--json", out + "/balls.json", "--overlay", out + "/overlay.png"};
       }},
      {"calibrate", true, false,
       [](const std::string& in, const std::string& out, const std::string&) {
         return std::vector<std::string>{"calibrate",         in,          "--json",
                                         out + "/calib.json", "--overlay", out + "/overlay.png"};
       }},
      {"unwrap", true, false,
       [](const std::string& in, const std::string& out, const std::string&) {
         return std::vector<std::string>{"unwrap", in, "--out", out + "/maps", "--latlong", "64"};
       }},
      {"convert", true, false,
       [](const std::string& in, const std::string& out, const std::string&) {
         return std::vector<std::string>{"convert", in, "--out", out, "--latlong", "64"};
       }},
      {"validate", true, true,
       [](const std::string& in, const std::string& out, const std::string& truth) {
         return std::vector<std::string>{"validate", "--truth",           truth, "--map", in,
                                         "--json",   out + "/errors.json"};
       }},
      {"render", false, false,
       [](const std::string& in, const std::string& out, const std::string&) {
         return std::vector<std::string>{"render", "--env",         in,
                                         "--out",  out + "/r.png",  "--size",
                                         "64x48",  "--supersample", "1"};
       }},
      // `in` as the first frame of a two-photo bracket; the other frame is
      // good (made beside the input and output folders).
      {"merge", true, false,
       [](const std::string& in, const std::string& out, const std::string&) {
         const std::string other =
             BracketFrame(fs::path(out).parent_path().string() + "/other_frame.png", 0.1);
         return std::vector<std::string>{"merge",
                                         in,
                                         other,
                                         "--exposures",
                                         "0.01,0.1",
                                         "--out",
                                         out + "/hdr.exr",
                                         "--mask",
                                         out + "/mask.png",
                                         "--json",
                                         out + "/merge.json"};
       }},
  };
  return commands;
}

// --- The bad files ---------------------------------------------------------

struct BadFile {
  const char* name;
  // Makes the file in `dir` from the good photos there; returns its path.
  std::function<std::string(const std::string& dir)> make;
  // The message must contain one of these.
  std::vector<std::string> problems;
  std::vector<std::string> extra_args;  // e.g. a pixel limit
  bool everywhere;                      // run with every command, not only detect and unwrap
};

const std::vector<BadFile>& BadFiles() {
  static const std::vector<BadFile> files = {
      {"Missing",
       [](const std::string& d) { return d + "/missing.png"; },
       {"no such file"},
       {},
       true},
      {"Empty",
       [](const std::string& d) {
         WriteBytes(d + "/empty.png", "");
         return d + "/empty.png";
       },
       {"the file is empty"},
       {},
       false},
      {"Folder",
       [](const std::string& d) {
         fs::create_directory(d + "/folder.png");
         return d + "/folder.png";
       },
       {"is a folder"},
       {},
       false},
      {"TextFile",
       [](const std::string& d) {
         WriteBytes(d + "/notes.png", "these are my notes, not an image\n");
         return d + "/notes.png";
       },
       {"cannot read image"},
       {},
       false},
      {"TruncatedJpeg",
       [](const std::string& d) { return Truncated(Good(d, ".jpg"), d + "/cut.jpg"); },
       {"damaged or truncated", "cannot read image"},
       {},
       false},
      {"TruncatedPng",
       [](const std::string& d) { return Truncated(Good(d, ".png"), d + "/cut.png"); },
       {"damaged or truncated", "cannot read image"},
       {},
       true},
      {"TruncatedExr",
       [](const std::string& d) { return Truncated(Good(d, ".exr"), d + "/cut.exr"); },
       {"damaged or truncated", "cannot read image"},
       {},
       false},
      {"TruncatedHdr",
       [](const std::string& d) { return Truncated(Good(d, ".hdr"), d + "/cut.hdr"); },
       {"damaged or truncated", "cannot read image"},
       {},
       false},
      {"PngBomb",
       [](const std::string& d) { return PngBomb(d + "/bomb.png"); },
       {"100000 x 100000", "above the limit"},
       {},
       true},
      {"ExrBomb",
       [](const std::string& d) { return ExrBomb(d + "/bomb.exr"); },
       {"100000 x 100000", "above the limit"},
       {},
       false},
      {"OverPixelLimit",
       [](const std::string& d) { return Good(d, ".png"); },
       {"above the limit of 0.01 megapixels"},
       {"--max-megapixels", "0.01"},
       true},
      {"CmykTiff",
       [](const std::string& d) { return CmykTiff(d + "/cmyk.tif"); },
       {"CMYK"},
       {},
       false},
  };
  return files;
}

// Runs one command on one bad file and checks the outcome.
void ExpectRefused(const Command& command, const BadFile& bad) {
  const std::string dir = FreshTempDir(std::string(command.name) + "_" + bad.name);
  const std::string in_dir = dir + "/in", out_dir = dir + "/out";
  fs::create_directories(in_dir);
  fs::create_directories(out_dir);
  const std::string input = bad.make(in_dir);
  // The truth of a good render, for the commands that need one.
  const std::string truth = command.needs_truth ? Good(in_dir, ".png") : "";
  const std::set<std::string> inputs_before = Tree(in_dir);
  std::string input_bytes_before;
  if (fs::is_regular_file(input)) input_bytes_before = ReadBytes(input);

  std::vector<std::string> args =
      command.args(input, out_dir, fs::path(truth).replace_extension(".json").string());
  args.insert(args.end(), bad.extra_args.begin(), bad.extra_args.end());
  const RunResult r = RunMirrorball(args);

  EXPECT_EQ(r.exit_status, kExitUsage) << r.err;
  EXPECT_TRUE(Contains(r.err, input)) << "the message does not name " << input << ":\n" << r.err;
  bool named_problem = false;
  for (const std::string& p : bad.problems) named_problem |= Contains(r.err, p);
  EXPECT_TRUE(named_problem) << "the message does not say what is wrong:\n" << r.err;
  EXPECT_TRUE(Tree(out_dir).empty()) << "left behind: " << Join(Tree(out_dir));
  EXPECT_EQ(Tree(in_dir), inputs_before) << "the input folder changed";
  if (!input_bytes_before.empty()) {
    EXPECT_TRUE(ReadBytes(input) == input_bytes_before) << input << " was changed";
  }
}

struct Case {
  size_t command;
  size_t bad_file;
};

void PrintTo(const Case& c, std::ostream* os) {
  *os << Commands()[c.command].name << " on " << BadFiles()[c.bad_file].name;
}

std::vector<Case> AllCases() {
  std::vector<Case> cases;
  for (size_t b = 0; b < BadFiles().size(); ++b) {
    for (size_t c = 0; c < Commands().size(); ++c) {
      const Command& cmd = Commands()[c];
      const BadFile& bad = BadFiles()[b];
      const std::string name = cmd.name;
      // Every kind of bad file for the commands that read photos in their own
      // ways (merge reads 8/16-bit files without the conversion to float).
      if (!bad.everywhere && name != "detect" && name != "unwrap" && name != "merge") continue;
      if (!bad.extra_args.empty() && !cmd.has_pixel_limit_flag) continue;
      cases.push_back({c, b});
    }
  }
  return cases;
}

class BadFileTest : public ::testing::TestWithParam<Case> {};

TEST_P(BadFileTest, IsRefusedWithItsNameAndNothingIsWritten) {
  ExpectRefused(Commands()[GetParam().command], BadFiles()[GetParam().bad_file]);
}

INSTANTIATE_TEST_SUITE_P(Catalogue, BadFileTest, ::testing::ValuesIn(AllCases()),
                         [](const ::testing::TestParamInfo<Case>& param_info) {
                           const Case& c = param_info.param;
                           return std::string(Commands()[c.command].name) + "_" +
                                  BadFiles()[c.bad_file].name;
                         });

// --- Scenarios: one command line each, checked the same way ----------------------

// "@" in a message or argument stands for the test's folder.
std::string Expand(const std::string& text, const std::string& dir) {
  std::string out;
  for (char c : text) out += c == '@' ? dir : std::string(1, c);
  return out;
}

// The truth JSON beside a rendered photo.
std::string TruthOf(const std::string& photo) {
  return fs::path(photo).replace_extension(".json").string();
}

struct Scenario {
  std::string name;
  // Makes the inputs in the folder (argument) and returns the command line.
  std::function<std::vector<std::string>(const std::string& dir)> make;
  int exit_status;
  std::vector<std::string> messages;  // each must appear on stderr or stdout ("@" = the folder)
  RunOptions options = {};
};

void PrintTo(const Scenario& s, std::ostream* os) { *os << s.name; }

// Runs the scenario in a fresh folder: outputs go under @/out (made before the
// run, may be asked for in a sub-folder). Afterwards every file outside @/out
// must be exactly as before, and, unless the run is to succeed, no regular
// file may exist under @/out.
void RunScenario(const Scenario& s) {
  const std::string dir = FreshTempDir(s.name);
  fs::create_directories(dir + "/out");
  const std::vector<std::string> args = s.make(dir);
  std::map<std::string, std::string> before;
  for (const std::string& f : Tree(dir)) {
    if (fs::is_regular_file(dir + "/" + f)) before[f] = ReadBytes(dir + "/" + f);
  }
  const RunResult r = RunMirrorball(args, s.options);
  EXPECT_EQ(r.exit_status, s.exit_status) << r.err;
  EXPECT_EQ(r.term_signal, 0) << "killed by a signal";
  for (const std::string& m : s.messages) {
    EXPECT_TRUE(Contains(r.err + r.out, Expand(m, dir)))
        << "missing '" << Expand(m, dir) << "' in:\n"
        << r.err << r.out;
  }
  std::map<std::string, std::string> after;
  for (const std::string& f : Tree(dir)) {
    if (!fs::is_regular_file(dir + "/" + f)) continue;
    if (f.rfind("out/", 0) == 0) {
      if (s.exit_status != kExitOk) ADD_FAILURE() << "left behind: " << f;
      continue;
    }
    after[f] = ReadBytes(dir + "/" + f);
  }
  for (const auto& [name, bytes] : before) {
    EXPECT_TRUE(after.count(name) && after[name] == bytes) << name << " was changed or removed";
  }
  EXPECT_EQ(after.size(), before.size()) << "files appeared or vanished";
}

class ScenarioTest : public ::testing::TestWithParam<Scenario> {};

TEST_P(ScenarioTest, EndsAsDocumented) { RunScenario(GetParam()); }

std::string ScenarioName(const ::testing::TestParamInfo<Scenario>& param_info) {
  return param_info.param.name;
}

// Grey images for the no-ball cases.
std::string Flat(const std::string& path, float value) {
  WriteOptions byte;
  byte.format = PixelFormat::kUint8;
  Image img(240, 180, 3);
  for (float& v : img.pixels) v = value;
  WriteImage(path, img, byte);
  return path;
}

std::string Texture(const std::string& path) {
  WriteOptions byte;
  byte.format = PixelFormat::kUint8;
  Image img(240, 180, 3);
  uint32_t state = 12345;
  for (float& v : img.pixels) {  // noise: many weak edges, no ball
    state = state * 1664525u + 1013904223u;
    v = 0.2f + 0.1f * static_cast<float>(state >> 8) / 16777216.0f;
  }
  WriteImage(path, img, byte);
  return path;
}

std::vector<Scenario> NoBallScenarios() {
  return {
      {"DetectAllBlack",
       [](const std::string& d) {
         return std::vector<std::string>{"detect", Flat(d + "/black.png", 0.0f), "--json",
                                         d + "/out/b.json"};
       },
       kExitNoBall,
       {"@/black.png", "no mirror ball found"}},
      {"DetectAllWhite",
       [](const std::string& d) {
         return std::vector<std::string>{"detect", Flat(d + "/white.png", 1.0f), "--overlay",
                                         d + "/out/o.png"};
       },
       kExitNoBall,
       {"@/white.png", "no mirror ball found"}},
      {"DetectNoBall",
       [](const std::string& d) {
         return std::vector<std::string>{"detect", Texture(d + "/texture.png"), "--json",
                                         d + "/out/b.json"};
       },
       kExitNoBall,
       {"@/texture.png", "no mirror ball found (try --hint X,Y,R"}},
      // With a hint, the message says to check it, not to give one.
      {"DetectNothingAtTheHint",
       [](const std::string& d) {
         return std::vector<std::string>{"detect", Texture(d + "/texture.png"), "--hint",
                                         "5000,5000,50"};
       },
       kExitNoBall,
       {"@/texture.png: no mirror ball found (none near the hint (centre 5000, 5000, radius 50 px: "
        "a circle wholly outside the"}},
      {"CalibrateAllWhite",
       [](const std::string& d) {
         return std::vector<std::string>{"calibrate", Flat(d + "/white.png", 1.0f), "--json",
                                         d + "/out/c.json"};
       },
       kExitNoBall,
       {"@/white.png", "no mirror ball found"}},
      {"UnwrapAllBlack",
       [](const std::string& d) {
         return std::vector<std::string>{"unwrap", Flat(d + "/black.png", 0.0f), "--out",
                                         d + "/out/maps"};
       },
       kExitNoBall,
       {"@/black.png", "no mirror ball found"}},
      {"DetectOnePixel",
       [](const std::string& d) {
         WriteOptions byte;
         byte.format = PixelFormat::kUint8;
         WriteImage(d + "/one.png", Image(1, 1, 3), byte);
         return std::vector<std::string>{"detect", d + "/one.png", "--json", d + "/out/b.json"};
       },
       kExitUsage,
       {"@/one.png", "smaller than"}},
      {"ConvertOnePixel",
       [](const std::string& d) {
         WriteOptions byte;
         byte.format = PixelFormat::kUint8;
         WriteImage(d + "/one.png", Image(1, 1, 3), byte);
         return std::vector<std::string>{"convert",  d + "/one.png", "--out",
                                         d + "/out", "--latlong",    "64"};
       },
       kExitUsage,
       {"@/one.png", "too small"}},
      {"ConvertNotALatLong",
       [](const std::string& d) {
         WriteImage(d + "/square.exr", Image(64, 64, 3));
         return std::vector<std::string>{"convert",  d + "/square.exr", "--out",
                                         d + "/out", "--latlong",       "64"};
       },
       kExitUsage,
       {"@/square.exr", "is 64 x 64, not a lat-long environment"}},
  };
}

INSTANTIATE_TEST_SUITE_P(NoBall, ScenarioTest, ::testing::ValuesIn(NoBallScenarios()),
                         ScenarioName);

// A calibration for the ball photo, as `calibrate` writes it; `edit` breaks it.
std::vector<std::string> UnwrapWithCalibration(const std::string& d,
                                               const std::function<void(nlohmann::json*)>& edit,
                                               const std::string& text = "") {
  const std::string photo = Good(d, ".exr");
  const auto truth = nlohmann::json::parse(ReadBytes(TruthOf(photo)));
  nlohmann::json calib = {
      {"image", {{"width", 240}, {"height", 180}}},
      {"camera",
       {{"fx", truth["camera"]["fx"]},
        {"fy", truth["camera"]["fy"]},
        {"cx", truth["camera"]["cx"]},
        {"cy", truth["camera"]["cy"]},
        {"distortion", {0, 0, 0, 0, 0}}}},
      {"balls", {{{"axis_in_cam", truth["ball"]["axis_in_cam"]}, {"eps", truth["ball"]["eps"]}}}}};
  if (edit) edit(&calib);
  WriteBytes(d + "/calib.json", text.empty() ? calib.dump() : text);
  return {"unwrap",        photo,       "--calib", d + "/calib.json", "--out",
          d + "/out/maps", "--latlong", "64",      "--no-preview"};
}

std::vector<Scenario> CalibrationScenarios() {
  using nlohmann::json;
  return {
      // The unbroken file works (so that each broken one fails for its own reason).
      {"Unbroken",
       [](const std::string& d) { return UnwrapWithCalibration(d, nullptr); },
       kExitOk,
       {"wrote @/out/maps/latlong.exr"}},
      // Options for finding and fitting the ball, which a calibration makes
      // moot, are refused rather than ignored.
      {"WithFittingOptions",
       [](const std::string& d) {
         std::vector<std::string> args = UnwrapWithCalibration(d, nullptr);
         args.insert(args.end(), {"--focal-px", "2000", "--hint", "120,90,40"});
         return args;
       },
       kExitUsage,
       {"--calib gives the camera and the ball; --focal-px, --hint are for finding"}},
      {"Malformed",
       [](const std::string& d) {
         return UnwrapWithCalibration(d, nullptr, "{\"image\": {\"width\": 240,");
       },
       kExitUsage,
       {"@/calib.json", "not valid JSON"}},
      {"MaskMissing",
       [](const std::string& d) {
         auto args = UnwrapWithCalibration(d, nullptr);
         args.insert(args.end(), {"--mask", d + "/nomask.png"});
         return args;
       },
       kExitUsage,
       {"@/nomask.png", "no such file"}},
      {"MaskOfAnotherSize",
       [](const std::string& d) {
         WriteOptions byte;
         byte.format = PixelFormat::kUint8;
         WriteImage(d + "/mask.png", Image(24, 18, 1), byte);
         auto args = UnwrapWithCalibration(d, nullptr);
         args.insert(args.end(), {"--mask", d + "/mask.png"});
         return args;
       },
       kExitUsage,
       {"@/mask.png: the mask is 24 x 18"}},
      {"MaskCameraAbsurd",
       [](const std::string& d) {
         auto args = UnwrapWithCalibration(d, nullptr);
         args.insert(args.end(), {"--mask-camera", "400"});
         return args;
       },
       kExitUsage,
       {"--mask-camera must be an angle"}},
      {"NotAnObject",
       [](const std::string& d) { return UnwrapWithCalibration(d, nullptr, "[1, 2, 3]"); },
       kExitUsage,
       {"@/calib.json", "not a JSON object"}},
      // Another aspect ratio: refused; another size of the same picture: scaled.
      {"OtherAspectRatio",
       [](const std::string& d) {
         return UnwrapWithCalibration(d, [](json* j) {
           (*j)["image"] = {{"width", 480}, {"height", 300}};
           (*j)["camera"]["cx"] = 239.5;
           (*j)["camera"]["cy"] = 149.5;
         });
       },
       kExitUsage,
       {"@/calib.json: the calibration is for 480 x 300 photos, but @/good.exr is 240 x 180: "
        "another aspect ratio"}},
      {"TurnedImageSize",
       [](const std::string& d) {
         return UnwrapWithCalibration(d, [](json* j) {
           (*j)["image"] = {{"width", 180}, {"height", 240}};
           (*j)["camera"]["cx"] = 89.5;
           (*j)["camera"]["cy"] = 119.5;
         });
       },
       kExitUsage,
       {"@/calib.json", "turned by 90 degrees"}},
      {"TwiceTheImageSize",
       [](const std::string& d) {
         return UnwrapWithCalibration(d, [](json* j) {
           (*j)["image"] = {{"width", 480}, {"height", 360}};
           for (const char* f : {"fx", "fy"})
             (*j)["camera"][f] = 2 * (*j)["camera"][f].get<double>();
           for (const char* c : {"cx", "cy"}) {
             (*j)["camera"][c] = 2 * (*j)["camera"][c].get<double>() + 0.5;
           }
         });
       },
       kExitOk,
       {"@/calib.json: made for 480 x 360 photos; scaled to this 240 x 180 one",
        "wrote @/out/maps/latlong.exr"}},
      {"EpsAboveOne",
       [](const std::string& d) {
         return UnwrapWithCalibration(d, [](json* j) { (*j)["balls"][0]["eps"] = 2.5; });
       },
       kExitUsage,
       {"@/calib.json", "eps must be in"}},
      {"NegativeFocalLength",
       [](const std::string& d) {
         return UnwrapWithCalibration(d, [](json* j) { (*j)["camera"]["fx"] = -100; });
       },
       kExitUsage,
       {"@/calib.json", "fx"}},
      {"AbsurdImageSize",
       [](const std::string& d) {
         return UnwrapWithCalibration(d, [](json* j) { (*j)["image"]["width"] = 1e12; });
       },
       kExitUsage,
       {"@/calib.json", "image size"}},
      {"BallBehindTheCamera",
       [](const std::string& d) {
         return UnwrapWithCalibration(d, [](json* j) {
           (*j)["balls"][0]["axis_in_cam"] = {0, 0, -1};
         });
       },
       kExitUsage,
       {"@/calib.json", "in front of the camera"}},
      {"ValidateMalformed",
       [](const std::string& d) {
         WriteBytes(d + "/calib.json", "{\"balls\": [");
         return std::vector<std::string>{
             "validate",        "--truth", TruthOf(Good(d, ".png")), "--calib",
             d + "/calib.json", "--json",  d + "/out/v.json"};
       },
       kExitUsage,
       {"@/calib.json", "not valid JSON"}},
  };
}

INSTANTIATE_TEST_SUITE_P(Calibration, ScenarioTest, ::testing::ValuesIn(CalibrationScenarios()),
                         ScenarioName);

// `calibrate --camera` with a ROS camera_info file of the ball photo's
// camera (scaled by `scale`), as `cameracalibrator` writes it; `edit`
// breaks it.
std::vector<std::string> CalibrateWithCameraFile(
    const std::string& d, double scale = 1.0,
    const std::function<std::string(std::string)>& edit = nullptr) {
  const std::string photo = Good(d, ".png");
  const auto truth = nlohmann::json::parse(ReadBytes(TruthOf(photo)));
  std::ostringstream os;
  const double f = scale * truth["camera"]["fx"].get<double>();
  const double cx = (truth["camera"]["cx"].get<double>() + 0.5) * scale - 0.5;
  const double cy = (truth["camera"]["cy"].get<double>() + 0.5) * scale - 0.5;
  os << "image_width: " << std::lround(240 * scale)
     << "\nimage_height: " << std::lround(180 * scale)
     << "\ncamera_name: ball_cam\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
     << "  data: [" << f << ", 0, " << cx << ", 0, " << f << ", " << cy << ", 0, 0, 1]\n"
     << "distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n"
     << "  data: [0, 0, 0, 0, 0]\nrectification_matrix:\n  rows: 3\n  cols: 3\n"
     << "  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\nprojection_matrix:\n  rows: 3\n  cols: 4\n"
     << "  data: [" << f << ", 0, " << cx << ", 0, 0, " << f << ", " << cy << ", 0, 0, 0, 1, 0]\n";
  WriteBytes(d + "/camera.yaml", edit ? edit(os.str()) : os.str());
  return {"calibrate", photo, "--camera", d + "/camera.yaml", "--json", d + "/out/c.json"};
}

std::string Replace(std::string text, const std::string& from, const std::string& to) {
  const size_t at = text.find(from);
  return at == std::string::npos ? text : text.replace(at, from.size(), to);
}

std::vector<Scenario> CameraFileScenarios() {
  return {
      {"RosCameraInfo",
       [](const std::string& d) { return CalibrateWithCameraFile(d); },
       kExitOk,
       {}},
      {"RosCameraInfoAtTwiceTheSize",
       [](const std::string& d) { return CalibrateWithCameraFile(d, 2.0); },
       kExitOk,
       {"@/camera.yaml: made for 480 x 360 photos; scaled to this 240 x 180 one"}},
      {"RosCameraInfoOtherAspectRatio",
       [](const std::string& d) {
         return CalibrateWithCameraFile(d, 1.0, [](std::string t) {
           return Replace(t, "image_height: 180", "image_height: 200");
         });
       },
       kExitUsage,
       {"@/camera.yaml: calibrated for 240 x 200 images, but the photo is 240 x 180: another "
        "aspect ratio"}},
      {"RosCameraInfoFisheye",
       [](const std::string& d) {
         return CalibrateWithCameraFile(
             d, 1.0, [](std::string t) { return Replace(t, "plumb_bob", "equidistant"); });
       },
       kExitUsage,
       {"@/camera.yaml: distortion_model equidistant (a fisheye model) is not supported"}},
      {"RosCameraInfoBroken",
       [](const std::string& d) {
         return CalibrateWithCameraFile(d, 1.0, [](std::string t) {
           return Replace(t, "model: plumb_bob", "model: [plumb_bob");
         });
       },
       kExitUsage,
       {"@/camera.yaml: not a camera file: not valid YAML (line 9: end of sequence flow not "
        "found)"}},
      {"OpenCvFileBroken",
       [](const std::string& d) {
         std::vector<std::string> args = CalibrateWithCameraFile(d);
         WriteBytes(d + "/camera.yaml", "%YAML:1.0\ncamera_matrix: [1, 2\n");
         return args;
       },
       kExitUsage,
       {"@/camera.yaml: cannot parse the OpenCV calibration file: line 2: Missing , between the "
        "elements"}},
      {"RosCameraInfoTruncated",
       [](const std::string& d) {
         return CalibrateWithCameraFile(d, 1.0, [](std::string t) { return t.substr(0, 60); });
       },
       kExitUsage,
       {"@/camera.yaml: not a camera file: expected an OpenCV calibration"}},
      {"CameraFileNotYaml",
       [](const std::string& d) {
         std::vector<std::string> args = CalibrateWithCameraFile(d);
         WriteBytes(d + "/camera.yaml", std::string("\x89PNG\r\n\x1a\n\0\0\0\rIHDR", 16));
         return args;
       },
       kExitUsage,
       {"@/camera.yaml: not a camera file: not valid YAML (line 3: unknown escape character: ?)"}},
  };
}

INSTANTIATE_TEST_SUITE_P(CameraFile, ScenarioTest, ::testing::ValuesIn(CameraFileScenarios()),
                         ScenarioName);

// --- Outputs that cannot be written ---------------------------------------------

// Each command writing into folder `f` (its inputs made in `d`).
struct OutputCommand {
  const char* name;
  std::function<std::vector<std::string>(const std::string& d, const std::string& f)> args;
  // Its output is a folder (--out), made with any missing folders above it.
  bool makes_folder = false;
};

// A small lat-long environment in `d`.
std::string LatLongEnv(const std::string& d) {
  const std::string path = d + "/env.exr";
  if (!fs::exists(path)) WriteImage(path, Image(64, 32, 3));
  return path;
}

const std::vector<OutputCommand>& OutputCommands() {
  static const std::vector<OutputCommand> commands = {
      {"Detect",
       [](const std::string& d, const std::string& f) {
         return std::vector<std::string>{"detect", Good(d, ".png"), "--json", f + "/balls.json"};
       }},
      {"Calibrate",
       [](const std::string& d, const std::string& f) {
         return std::vector<std::string>{"calibrate", Good(d, ".png"), "--json", f + "/calib.json"};
       }},
      {"Unwrap",
       [](const std::string& d, const std::string& f) {
         const std::string photo = Good(d, ".exr");
         return std::vector<std::string>{"unwrap",       photo,   "--calib",
                                         TruthOf(photo), "--out", f + "/maps"};
       },
       true},
      {"Convert",
       [](const std::string& d, const std::string& f) {
         return std::vector<std::string>{"convert", LatLongEnv(d), "--out", f, "--latlong", "256"};
       },
       true},
      {"Render",
       [](const std::string&, const std::string& f) {
         return std::vector<std::string>{"render", "--out",         f + "/r.png", "--size",
                                         "64x48",  "--supersample", "1"};
       }},
      {"Validate",
       [](const std::string& d, const std::string& f) {
         const std::string truth = TruthOf(Good(d, ".png"));
         return std::vector<std::string>{"validate", "--truth",         truth, "--calib", truth,
                                         "--json",   f + "/errors.json"};
       }},
      {"Merge",
       [](const std::string& d, const std::string& f) {
         return std::vector<std::string>{"merge",
                                         BracketFrame(d + "/a.png", 0.01),
                                         BracketFrame(d + "/b.png", 0.1),
                                         "--exposures",
                                         "0.01,0.1",
                                         "--out",
                                         f + "/hdr.exr",
                                         "--json",
                                         f + "/merge.json"};
       }},
  };
  return commands;
}

// A folder nobody can write into. chmod does not stop root, so as root a
// path under a regular file is used: a folder that cannot exist.
std::pair<std::string, std::string> UnwritableFolder(const std::string& d) {
  if (geteuid() != 0) {
    fs::create_directory(d + "/locked");
    fs::permissions(d + "/locked", fs::perms::owner_read | fs::perms::owner_exec);
    return {d + "/locked", "not writable"};
  }
  WriteBytes(d + "/a_file", "x");
  return {d + "/a_file", "not a folder"};
}

std::vector<Scenario> OutputScenarios() {
  std::vector<Scenario> out;
  for (const OutputCommand& c : OutputCommands()) {
    const auto args = c.args;
    if (c.makes_folder) {
      out.push_back({std::string(c.name) + "MakesMissingFolders",
                     [args](const std::string& d) { return args(d, d + "/out/no/such"); },
                     kExitOk,
                     {}});
    } else {
      out.push_back({std::string(c.name) + "IntoMissingFolder",
                     [args](const std::string& d) { return args(d, d + "/out/no/such"); },
                     kExitOutputError,
                     {"@/out/no/such", "does not exist"}});
    }
    const std::string problem = geteuid() != 0 ? "not writable" : "not a folder";
    out.push_back({std::string(c.name) + "IntoUnwritableFolder",
                   [args](const std::string& d) { return args(d, UnwritableFolder(d).first); },
                   kExitOutputError,
                   {"@/", problem}});
    // A file size limit (ulimit -f) makes the first write past 500 bytes
    // fail inside the writer, as a full disk does.
    Scenario full{std::string(c.name) + "OntoAFullDisk",
                  [args](const std::string& d) { return args(d, d + "/out"); },
                  kExitOutputError,
                  {"@/out/", "cannot write"}};
    full.options.file_size_limit_bytes = 500;
    out.push_back(full);
  }
  return out;
}

INSTANTIATE_TEST_SUITE_P(Outputs, ScenarioTest, ::testing::ValuesIn(OutputScenarios()),
                         ScenarioName);

std::vector<Scenario> OverwriteScenarios() {
  return {
      {"DetectOverlayOverThePhoto",
       [](const std::string& d) {
         const std::string photo = Good(d, ".png");
         return std::vector<std::string>{"detect", photo, "--overlay", photo};
       },
       kExitOutputError,
       {"@/good.png", "overwrite"}},
      {"CalibrateJsonOverThePhoto",
       [](const std::string& d) {
         const std::string photo = Good(d, ".png");
         return std::vector<std::string>{"calibrate", photo, "--json", photo};
       },
       kExitOutputError,
       {"@/good.png", "overwrite"}},
      {"UnwrapMapOverThePhoto",
       [](const std::string& d) {
         fs::create_directory(d + "/maps");
         RenderBall(d + "/maps/latlong.exr");  // a photo named like unwrap's output
         return std::vector<std::string>{"unwrap",  d + "/maps/latlong.exr",
                                         "--calib", d + "/maps/latlong.json",
                                         "--out",   d + "/maps"};
       },
       kExitOutputError,
       {"@/maps/latlong.exr", "overwrite"}},
      {"ConvertMapOverTheInput",
       [](const std::string& d) {
         WriteImage(d + "/latlong.exr", Image(64, 32, 3));
         return std::vector<std::string>{"convert", d + "/latlong.exr", "--out",
                                         d,         "--latlong",        "64"};
       },
       kExitOutputError,
       {"@/latlong.exr", "overwrite"}},
      {"RenderOverTheEnvironment",
       [](const std::string& d) {
         WriteImage(d + "/env.exr", Image(64, 32, 3));
         return std::vector<std::string>{"render",       "--env",  d + "/env.exr", "--out",
                                         d + "/env.exr", "--size", "64x48"};
       },
       kExitOutputError,
       {"@/env.exr", "overwrite"}},
      {"ValidateJsonOverTheTruth",
       [](const std::string& d) {
         const std::string truth = TruthOf(Good(d, ".png"));
         return std::vector<std::string>{"validate", "--truth", truth, "--calib",
                                         truth,      "--json",  truth};
       },
       kExitOutputError,
       {"@/good.json", "overwrite"}},
      {"MergeOverAPhoto",
       [](const std::string& d) {
         // EXR frames: --out must be an HDR format.
         for (const char* name : {"a", "b"}) {
           Image frame(64, 48, 3);
           for (float& v : frame.pixels) v = name[0] == 'a' ? 0.1f : 0.9f;
           WriteImage(d + "/" + name + ".exr", frame);
         }
         return std::vector<std::string>{"merge",    d + "/a.exr", d + "/b.exr", "--exposures",
                                         "0.01,0.1", "--out",      d + "/b.exr"};
       },
       kExitOutputError,
       {"@/b.exr", "refusing to overwrite"}},
      {"MergeJsonOverAPhotoByAnotherName",
       [](const std::string& d) {
         const std::string a = BracketFrame(d + "/a.png", 0.01);
         const std::string b = BracketFrame(d + "/b.png", 0.1);
         fs::create_directory(d + "/sub");
         return std::vector<std::string>{"merge",
                                         a,
                                         b,
                                         "--exposures",
                                         "0.01,0.1",
                                         "--out",
                                         d + "/out/hdr.exr",
                                         "--json",
                                         d + "/sub/../a.png"};
       },
       kExitOutputError,
       {"@/sub/../a.png", "refusing to overwrite"}},
  };
}

INSTANTIATE_TEST_SUITE_P(Overwrite, ScenarioTest, ::testing::ValuesIn(OverwriteScenarios()),
                         ScenarioName);

// --- Bad brackets (merge) ---------------------------------------------------------

std::vector<Scenario> BracketScenarios() {
  return {
      // The unbroken bracket works (so that each broken one fails for its own reason).
      {"MergeUnbroken",
       [](const std::string& d) {
         return std::vector<std::string>{"merge",
                                         BracketFrame(d + "/a.tif", 0.01, true),
                                         BracketFrame(d + "/b.tif", 0.1, true),
                                         "--out",
                                         d + "/out/hdr.exr",
                                         "--mask",
                                         d + "/out/mask.png"};
       },
       kExitOk,
       {}},
      {"MergeMixedSizes",
       [](const std::string& d) {
         return std::vector<std::string>{"merge",
                                         BracketFrame(d + "/a.png", 0.01),
                                         BracketFrame(d + "/b.png", 0.1, false, 240, 160),
                                         "--exposures",
                                         "0.01,0.1",
                                         "--out",
                                         d + "/out/hdr.exr"};
       },
       kExitUsage,
       {"@/b.png: is 240 x 160 but @/a.png is 240 x 180", "same size"}},
      {"MergeDuplicateExifExposures",
       [](const std::string& d) {
         return std::vector<std::string>{"merge", BracketFrame(d + "/a.tif", 0.01, true),
                                         BracketFrame(d + "/b.tif", 0.01, true), "--out",
                                         d + "/out/hdr.exr"};
       },
       kExitUsage,
       {"@/b.tif: has the same exposure time", "@/a.tif"}},
      {"MergeDuplicateGivenExposures",
       [](const std::string& d) {
         return std::vector<std::string>{"merge",
                                         BracketFrame(d + "/a.png", 0.01),
                                         BracketFrame(d + "/b.png", 0.1),
                                         "--exposures",
                                         "0.1,1/10",
                                         "--out",
                                         d + "/out/hdr.exr"};
       },
       kExitUsage,
       {"@/b.png: has the same exposure time", "@/a.png"}},
      {"MergeMissingExposureTimes",
       [](const std::string& d) {
         return std::vector<std::string>{"merge", BracketFrame(d + "/a.png", 0.01),
                                         BracketFrame(d + "/b.png", 0.1), "--out",
                                         d + "/out/hdr.exr"};
       },
       kExitUsage,
       {"@/a.png: has no exposure time", "--exposures"}},
      {"MergeWrongNumberOfExposures",
       [](const std::string& d) {
         return std::vector<std::string>{"merge",
                                         BracketFrame(d + "/a.png", 0.01),
                                         BracketFrame(d + "/b.png", 0.1),
                                         "--exposures",
                                         "0.01",
                                         "--out",
                                         d + "/out/hdr.exr"};
       },
       kExitUsage,
       {"--exposures", "1 exposure times for 2 photos"}},
      {"MergeMixedBitDepths",
       [](const std::string& d) {
         const std::string b = BracketFrame(d + "/b.png", 0.1);
         Image wide = ReadImage(b).image;
         WriteOptions w16;
         w16.format = PixelFormat::kUint16;
         WriteImage(d + "/b16.png", wide, w16);
         fs::remove(b);
         return std::vector<std::string>{"merge",           BracketFrame(d + "/a.png", 0.01),
                                         d + "/b16.png",    "--exposures",
                                         "0.01,0.1",        "--out",
                                         d + "/out/hdr.exr"};
       },
       kExitUsage,
       {"@/b16.png: is 16-bit", "same bit depth"}},
  };
}

INSTANTIATE_TEST_SUITE_P(Bracket, ScenarioTest, ::testing::ValuesIn(BracketScenarios()),
                         ScenarioName);

// --- Inputs that are unusual but valid -------------------------------------------

class UnusualInputTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = FreshTempDir("unusual"); }
  std::string dir_;
};

// Photos that must be read and searched (exit 0, a ball found).
struct AcceptedPhoto {
  const char* name;
  std::function<std::string(const std::string& dir)> make;
};

void PrintTo(const AcceptedPhoto& p, std::ostream* os) { *os << p.name; }

std::string WriteVariant(const std::string& path, int channels, PixelFormat format,
                         const std::vector<std::string>& names = {}) {
  const Image rgb = BallFrame();
  Image img(rgb.width, rgb.height, channels);
  for (int y = 0; y < rgb.height; ++y) {
    for (int x = 0; x < rgb.width; ++x) {
      const float luma = (rgb.at(x, y, 0) + rgb.at(x, y, 1) + rgb.at(x, y, 2)) / 3.0f;
      const float alpha = x < 8 ? 0.0f : 1.0f;  // a transparent strip at the left
      if (channels <= 2) img.at(x, y, 0) = luma;
      if (channels >= 3) {
        for (int c = 0; c < 3; ++c) img.at(x, y, c) = rgb.at(x, y, c);
      }
      if (channels == 2 || channels == 4) img.at(x, y, channels - 1) = alpha;
    }
  }
  WriteOptions wo;
  wo.format = format;
  wo.channel_names = names;
  WriteImage(path, img, wo);
  return path;
}

const std::vector<AcceptedPhoto>& AcceptedPhotos() {
  static const std::vector<AcceptedPhoto> photos = {
      {"PngNamedJpg",
       [](const std::string& d) {
         fs::copy_file(Good(d, ".png"), d + "/really_a_png.jpg");
         return d + "/really_a_png.jpg";
       }},
      {"ExrNamedPng",
       [](const std::string& d) {
         fs::copy_file(Good(d, ".exr"), d + "/really_an_exr.png");
         return d + "/really_an_exr.png";
       }},
      {"Grey",
       [](const std::string& d) { return WriteVariant(d + "/g.png", 1, PixelFormat::kUint8); }},
      {"GreyAlpha",
       [](const std::string& d) {
         return WriteVariant(d + "/ga.png", 2, PixelFormat::kUint8, {"Y", "A"});
       }},
      {"Rgba",
       [](const std::string& d) {
         return WriteVariant(d + "/rgba.png", 4, PixelFormat::kUint8, {"R", "G", "B", "A"});
       }},
      {"SixteenBit",
       [](const std::string& d) {
         return WriteVariant(d + "/rgb16.png", 3, PixelFormat::kUint16);
       }},
  };
  return photos;
}

class AcceptedPhotoTest : public ::testing::TestWithParam<AcceptedPhoto> {};

TEST_P(AcceptedPhotoTest, IsReadAndTheBallFound) {
  const std::string dir = FreshTempDir(GetParam().name);
  const std::string photo = GetParam().make(dir);
  const RunResult r = RunMirrorball({"detect", photo});
  EXPECT_EQ(r.exit_status, kExitOk) << r.err;
  EXPECT_TRUE(Contains(r.out, "ball 0")) << r.out;
}

INSTANTIATE_TEST_SUITE_P(Photos, AcceptedPhotoTest, ::testing::ValuesIn(AcceptedPhotos()),
                         [](const ::testing::TestParamInfo<AcceptedPhoto>& param_info) {
                           return std::string(param_info.param.name);
                         });

TEST_F(UnusualInputTest, GreyPhotoGivesRgbaMapsAndTransparentPixelsAreMasked) {
  // Not a grey channel that a reader would take for red, and an alpha taken
  // for green.
  const std::string photo = WriteVariant(dir_ + "/ga.png", 2, PixelFormat::kUint8, {"Y", "A"});
  const RunResult r = RunMirrorball(
      {"unwrap", photo, "--out", dir_ + "/maps", "--latlong", "64", "--no-cube", "--no-preview"});
  ASSERT_EQ(r.exit_status, kExitOk) << r.err;
  EXPECT_TRUE(Contains(r.err, "grey-scale")) << r.err;
  EXPECT_TRUE(Contains(r.err, std::to_string(8 * 180) + " pixels are transparent")) << r.err;
  const LoadedImage map = ReadImage(dir_ + "/maps/latlong.exr");
  EXPECT_EQ(map.metadata.channels, 4);
  EXPECT_EQ(map.metadata.alpha_channel, 3);
}

TEST_F(UnusualInputTest, CmykJpegIsConvertedToRgb) {
  // 64 x 32 Adobe CMYK JPEG (tests/data/bad_input): left half cyan, right
  // half yellow.
  const std::string cmyk = std::string(MB_TEST_DATA_DIR) + "/bad_input/cmyk_cyan_yellow.jpg";
  const RunResult r = RunMirrorball({"convert", cmyk, "--out", dir_, "--latlong", "64"});
  ASSERT_EQ(r.exit_status, kExitOk) << r.err;
  const Image map = ReadImage(dir_ + "/latlong.exr").image;
  const int y = map.height / 2;
  EXPECT_LT(map.at(8, y, 0), 0.1f);  // cyan: no red
  EXPECT_GT(map.at(8, y, 2), 0.5f);
  EXPECT_LT(map.at(56, y, 2), 0.1f);  // yellow: no blue
  EXPECT_GT(map.at(56, y, 0), 0.5f);
}

// --- OpenEXR windows and channels ---------------------------------------------

// `source`'s pixels from (x0, y0), w x h, written as the data window of an
// EXR whose display window is the whole of `source` (a render region).
void WriteRenderRegion(const Image& source, int x0, int y0, int w, int h, const std::string& path) {
  OIIO::ImageSpec spec(w, h, 3, OIIO::TypeDesc::FLOAT);
  spec.x = x0;
  spec.y = y0;
  spec.full_x = spec.full_y = 0;
  spec.full_width = source.width;
  spec.full_height = source.height;
  std::vector<float> pixels;
  for (int y = y0; y < y0 + h; ++y) {
    for (int x = x0; x < x0 + w; ++x) {
      for (int c = 0; c < 3; ++c) pixels.push_back(source.at(x, y, c));
    }
  }
  auto out = OIIO::ImageOutput::create(path);
  ASSERT_TRUE(out && out->open(path, spec) &&
              out->write_image(OIIO::TypeDesc::FLOAT, pixels.data()) && out->close());
}

// A render region (the data window inside the display window) is a part of
// the whole frame, not a smaller photo: the ball is found at the frame's
// pixel coordinates, a calibration of the whole frame applies, and the maps
// are those of the whole frame (the pixels outside hold only background).
TEST_F(UnusualInputTest, AnExrRenderRegionKeepsTheFramesPixelCoordinates) {
  const std::string truth = RenderBall(dir_ + "/full.exr");  // ball at (119.5, 89.5), r 59
  const Image full = ReadImage(dir_ + "/full.exr").image;
  WriteRenderRegion(full, 40, 20, 160, 145, dir_ + "/region.exr");

  const RunResult found = RunMirrorball({"detect", dir_ + "/region.exr"});
  ASSERT_EQ(found.exit_status, kExitOk) << found.err;
  double cx = 0, cy = 0;
  const size_t at = found.out.find("center (");
  ASSERT_NE(at, std::string::npos) << found.out;
  ASSERT_EQ(std::sscanf(found.out.c_str() + at, "center (%lf, %lf)", &cx, &cy), 2) << found.out;
  // The detector's error on this render, well under the window's offset.
  constexpr double kCentreTolPx = 1.0;
  EXPECT_NEAR(cx, 119.5, kCentreTolPx) << found.out;
  EXPECT_NEAR(cy, 89.5, kCentreTolPx) << found.out;

  for (const char* name : {"full", "region"}) {
    const RunResult r =
        RunMirrorball({"unwrap", dir_ + "/" + name + ".exr", "--calib", truth, "--out",
                       dir_ + "/" + name, "--latlong", "64", "--no-cube", "--no-preview"});
    ASSERT_EQ(r.exit_status, kExitOk) << r.err;
    if (std::string(name) == "region") {
      EXPECT_TRUE(Contains(r.err, std::to_string(240 * 180 - 160 * 145) +
                                      " pixels of the display window are outside the data "
                                      "window"))
          << r.err;
    }
  }
  const auto report =
      nlohmann::json::parse(ReadBytes(dir_ + "/region/report.json"))["photo"]["repair"];
  EXPECT_EQ(report["outside_data_window_pixels_masked"], 240 * 180 - 160 * 145);
  // The same texels: equal where they hold data (A > 0; texels with A = 0
  // hold no data, their colour may differ by a half-float step).
  const Image region = ReadImage(dir_ + "/region/latlong.exr").image;
  const Image whole = ReadImage(dir_ + "/full/latlong.exr").image;
  ASSERT_EQ(region.pixels.size(), whole.pixels.size());
  ASSERT_EQ(region.channels, 4);
  int compared = 0;
  for (size_t i = 0; i < whole.pixels.size(); i += 4) {
    ASSERT_EQ(region.pixels[i + 3], whole.pixels[i + 3]) << "texel " << i / 4;
    if (whole.pixels[i + 3] == 0.0f) continue;
    ++compared;
    for (int c = 0; c < 3; ++c) {
      ASSERT_EQ(region.pixels[i + c], whole.pixels[i + c]) << "texel " << i / 4;
    }
  }
  EXPECT_GT(compared, 64 * 32 / 2);
}

// An EXR of two colour channels (R, G) is neither grey nor RGB: refused,
// naming the file and the channels (not read as grey with G dropped).
TEST_F(UnusualInputTest, ATwoChannelRgExrIsRefused) {
  const Image rgb = BallFrame();
  Image rg(rgb.width, rgb.height, 2);
  for (int y = 0; y < rgb.height; ++y) {
    for (int x = 0; x < rgb.width; ++x) {
      for (int c = 0; c < 2; ++c) rg.at(x, y, c) = rgb.at(x, y, c);
    }
  }
  WriteOptions wo;
  wo.format = PixelFormat::kFloat;
  wo.channel_names = {"R", "G"};
  const std::string path = dir_ + "/rg.exr";
  WriteImage(path, rg, wo);
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{"detect", path},
        std::vector<std::string>{"unwrap", path, "--out", dir_ + "/maps"}}) {
    const RunResult r = RunMirrorball(args);
    EXPECT_EQ(r.exit_status, 2) << args[0] << ": " << r.err;
    EXPECT_TRUE(Contains(r.err, path + ": has 2 colour channels (R, G)")) << r.err;
  }
  EXPECT_FALSE(fs::exists(dir_ + "/maps"));
}

// A JPEG with a Lightroom crop of 1e-7 of its frame's width in its XMP (as
// the attributes of an empty rdf:Description, as Lightroom writes them):
// not a real crop (the frame would be 2.4e9 px wide): ignored with a
// warning, the photo taken as the whole frame.
TEST_F(UnusualInputTest, ADegenerateXmpCropIsIgnoredWithAWarning) {
  WriteOptions jpeg;
  jpeg.format = PixelFormat::kUint8;
  const std::string photo = dir_ + "/crop.jpg";
  WriteImage(photo, BallFrame(), jpeg);
  const std::string packet =
      "<x:xmpmeta xmlns:x=\"adobe:ns:meta/\"><rdf:RDF "
      "xmlns:rdf=\"http://www.w3.org/1999/02/22-rdf-syntax-ns#\"><rdf:Description rdf:about=\"\" "
      "xmlns:crs=\"http://ns.adobe.com/camera-raw-settings/1.0/\" crs:CropTop=\"0\" "
      "crs:CropLeft=\"0.5\" crs:CropBottom=\"1\" crs:CropRight=\"0.5000001\" crs:CropAngle=\"0\" "
      "crs:HasCrop=\"True\"/></rdf:RDF></x:xmpmeta>";
  const std::string payload = std::string("http://ns.adobe.com/xap/1.0/") + '\0' + packet;
  std::string bytes = ReadBytes(photo);
  const std::string segment = std::string("\xFF\xE1") +
                              static_cast<char>((payload.size() + 2) >> 8) +
                              static_cast<char>((payload.size() + 2) & 0xFF) + payload;
  bytes.insert(2, segment);
  WriteBytes(photo, bytes);

  const RunResult r = RunMirrorball({"unwrap", photo, "--focal-px", "400", "--out", dir_ + "/maps",
                                     "--latlong", "64", "--no-cube", "--no-preview"});
  ASSERT_EQ(r.exit_status, kExitOk) << r.err;
  EXPECT_TRUE(Contains(r.err, "not a real crop")) << r.err;
  const auto camera =
      nlohmann::json::parse(ReadBytes(dir_ + "/maps/report.json"))["calibration"]["camera"];
  // The photo's centre, not that of a 2.4e9 px frame.
  EXPECT_NEAR(camera["cx"].get<double>(), 119.5, 1e-9) << camera;
  EXPECT_NEAR(camera["cy"].get<double>(), 89.5, 1e-9) << camera;
}

// --- NaN, infinite and negative pixels ---------------------------------------

TEST_F(UnusualInputTest, NonFiniteAndNegativePixelsAreMaskedAndReported) {
  const std::string truth = RenderBall(dir_ + "/clean.exr");
  Image photo = ReadImage(dir_ + "/clean.exr").image;
  // On the ball (centre (119.5, 89.5), radius 59): a 6 x 6 block of NaN and a
  // row of infinities; negative values in a corner.
  int nonfinite = 0, negative = 0;
  for (int y = 80; y < 86; ++y) {
    for (int x = 100; x < 106; ++x, ++nonfinite) photo.at(x, y, 1) = NAN;
  }
  for (int x = 130; x < 140; ++x, ++nonfinite) photo.at(x, 95, 0) = INFINITY;
  for (int x = 0; x < 5; ++x, ++negative) photo.at(x, 0, 2) = -0.01f;
  WriteOptions flt;
  flt.format = PixelFormat::kFloat;
  WriteImage(dir_ + "/dirty.exr", photo, flt);
  // The same pixels made transparent instead (alpha 0) with a huge finite
  // value, and the negative ones at 0: if a masked pixel had any weight in a
  // map, the two maps would differ.
  Image masked(photo.width, photo.height, 4);
  for (int y = 0; y < photo.height; ++y) {
    for (int x = 0; x < photo.width; ++x) {
      bool bad = false;
      for (int c = 0; c < 3; ++c) bad = bad || !std::isfinite(photo.at(x, y, c));
      for (int c = 0; c < 3; ++c) {
        masked.at(x, y, c) = bad ? 1000.0f : std::max(photo.at(x, y, c), 0.0f);
      }
      masked.at(x, y, 3) = bad ? 0.0f : 1.0f;
    }
  }
  flt.channel_names = {"R", "G", "B", "A"};
  WriteImage(dir_ + "/masked.exr", masked, flt);

  for (const char* name : {"clean", "dirty", "masked"}) {
    const RunResult r =
        RunMirrorball({"unwrap", dir_ + "/" + name + ".exr", "--calib", truth, "--out",
                       dir_ + "/" + name, "--latlong", "128", "--cube", "32", "--no-preview"});
    ASSERT_EQ(r.exit_status, kExitOk) << r.err;
    if (std::string(name) == "dirty") {
      EXPECT_TRUE(Contains(r.err, dir_ + "/dirty.exr")) << r.err;
      EXPECT_TRUE(
          Contains(r.err, std::to_string(nonfinite) + " pixels are NaN or infinite: masked"))
          << r.err;
      EXPECT_TRUE(Contains(r.err, std::to_string(negative) + " negative values clamped")) << r.err;
    }
  }
  const auto report =
      nlohmann::json::parse(ReadBytes(dir_ + "/dirty/report.json"))["photo"]["repair"];
  EXPECT_EQ(report["nonfinite_pixels_masked"], nonfinite);
  EXPECT_EQ(report["negative_values_clamped"], negative);
  EXPECT_GT(report["map_pixels_masked"].get<int>(), 0);

  // A masked pixel gets no weight: a texel whose footprint holds valid
  // pixels too is their weighted mean (so it may differ from the clean map
  // next to the masked block), one with none gets A = 0.
  for (const char* map : {"latlong.exr", "cube.exr"}) {
    const Image clean = ReadImage(dir_ + "/clean/" + map).image;
    const Image dirty = ReadImage(dir_ + "/dirty/" + map).image;
    const Image other = ReadImage(dir_ + "/masked/" + map).image;
    ASSERT_EQ(dirty.channels, 4);
    ASSERT_EQ(other.pixels.size(), dirty.pixels.size());
    int valid_clean = 0, valid_dirty = 0;
    for (size_t i = 0; i < dirty.pixels.size(); ++i) {
      ASSERT_TRUE(std::isfinite(dirty.pixels[i])) << map << " value " << i;
      ASSERT_EQ(dirty.pixels[i], other.pixels[i]) << map << " value " << i;
      if (i % 4 != 3) continue;
      valid_clean += clean.pixels[i] > 0.5f;
      valid_dirty += dirty.pixels[i] > 0.5f;
    }
    EXPECT_LT(valid_dirty, valid_clean) << map << ": the bad pixels were not masked";
  }
}

// --- A photo the user may not read -----------------------------------------------

TEST_F(UnusualInputTest, AnUnreadablePhotoSaysPermissionDenied) {
  // Root may read any file: the run is then made as "nobody".
  RenderBall(dir_ + "/ball.exr");
  fs::permissions(dir_ + "/ball.exr", fs::perms::none);
  fs::permissions(dir_, fs::perms::owner_all | fs::perms::group_exec | fs::perms::others_exec);
  RunOptions nobody;
  nobody.as_nobody_if_root = true;
  const RunResult r = RunMirrorball({"detect", dir_ + "/ball.exr"}, nobody);
  fs::permissions(dir_ + "/ball.exr", fs::perms::owner_read | fs::perms::owner_write);
  if (r.exit_status == 126 || r.exit_status == 127) {
    GTEST_SKIP() << "cannot run the binary as nobody here (" << r.exit_status << ")";
  }
  EXPECT_EQ(r.exit_status, kExitUsage) << r.err;
  EXPECT_TRUE(Contains(r.err, dir_ + "/ball.exr: cannot read the file: permission denied"))
      << r.err;
}

// --- A disk that fills up half-way -----------------------------------------------

TEST_F(UnusualInputTest, ADiskThatFillsUpAfterTheFirstMapLeavesNothing) {
  // The first map is complete when the disk fills up: it is discarded too (a
  // job's outputs are all or nothing).
  const std::string truth = RenderBall(dir_ + "/ball.exr");
  const RunResult whole = RunMirrorball(
      {"unwrap", dir_ + "/ball.exr", "--calib", truth, "--out", dir_ + "/whole", "--no-preview"});
  ASSERT_EQ(whole.exit_status, kExitOk) << whole.err;
  const auto first_map_bytes = fs::file_size(dir_ + "/whole/latlong.exr");
  RunOptions fills_up;
  fills_up.env = {"MB_TEST_FAIL_WRITE_AFTER_BYTES=" + std::to_string(first_map_bytes + 10)};
  const RunResult r = RunMirrorball(
      {"unwrap", dir_ + "/ball.exr", "--calib", truth, "--out", dir_ + "/part", "--no-preview"},
      fills_up);
  EXPECT_EQ(r.exit_status, kExitOutputError) << r.err;
  EXPECT_TRUE(Contains(r.err, dir_ + "/part/cube.exr")) << r.err;
  EXPECT_TRUE(Contains(r.err, "No space left on device")) << r.err;
  EXPECT_TRUE(Contains(r.err, "nothing was written")) << r.err;
  EXPECT_TRUE(Tree(dir_ + "/part").empty()) << "left behind: " << Join(Tree(dir_ + "/part"));
}

// The bytes of every file under `dir`, by relative path.
std::map<std::string, std::string> Contents(const std::string& dir) {
  std::map<std::string, std::string> out;
  for (const std::string& f : Tree(dir)) {
    if (fs::is_regular_file(dir + "/" + f)) out[f] = ReadBytes(dir + "/" + f);
  }
  return out;
}

TEST_F(UnusualInputTest, AFailedRunLeavesThePreviousRunsMapsInPlace) {
  // Staged outputs replace nothing until the run succeeds: a rerun into the
  // same folder that fails keeps the last good maps, byte for byte.
  RenderBall(dir_ + "/ball.exr");
  const std::string out = dir_ + "/maps";
  const std::vector<std::string> unwrap = {"unwrap", dir_ + "/ball.exr", "--out", out, "--latlong",
                                           "256",    "--cube",           "64"};
  const RunResult first = RunMirrorball(unwrap);
  ASSERT_EQ(first.exit_status, kExitOk) << first.err;
  const std::map<std::string, std::string> before = Contents(out);
  ASSERT_TRUE(before.count("overlay.png") && before.count("latlong.exr")) << Join(Tree(out));

  // The disk fills up after the first map.
  RunOptions fills_up;
  fills_up.env = {"MB_TEST_FAIL_WRITE_AFTER_BYTES=" +
                  std::to_string(fs::file_size(out + "/latlong.exr") + 10)};
  const RunResult full = RunMirrorball(unwrap, fills_up);
  EXPECT_EQ(full.exit_status, kExitOutputError) << full.err;
  EXPECT_TRUE(Contents(out) == before) << "changed: " << Join(Tree(out));

  // A mask painted on the last run's overlay, which the run would write
  // again: refused before any work.
  std::vector<std::string> masked = unwrap;
  masked.insert(masked.end(), {"--mask", out + "/overlay.png"});
  const RunResult own_output = RunMirrorball(masked);
  EXPECT_EQ(own_output.exit_status, kExitOutputError) << own_output.err;
  EXPECT_TRUE(Contains(own_output.err, out + "/overlay.png: refusing to overwrite an input"))
      << own_output.err;
  EXPECT_TRUE(Contains(own_output.err, "--mask")) << own_output.err;
  EXPECT_FALSE(Contains(own_output.err + own_output.out, "wrote")) << "work was done first";
  EXPECT_TRUE(Contents(out) == before) << "changed: " << Join(Tree(out));
}

TEST_F(UnusualInputTest, MissingOutputFoldersAreMadeAndRemovedAgainOnFailure) {
  const std::string truth = RenderBall(dir_ + "/ball.exr");
  const std::vector<std::string> unwrap = {
      "unwrap", dir_ + "/ball.exr", "--calib", truth, "--latlong", "128", "--cube", "32", "--out"};
  std::vector<std::string> deep = unwrap;
  deep.push_back(dir_ + "/new/a/b");
  RunOptions fills_up;
  fills_up.env = {"MB_TEST_FAIL_WRITE_AFTER_BYTES=10"};
  const RunResult failed = RunMirrorball(deep, fills_up);
  EXPECT_EQ(failed.exit_status, kExitOutputError) << failed.err;
  EXPECT_FALSE(fs::exists(dir_ + "/new")) << "left behind: " << Join(Tree(dir_ + "/new"));

  const RunResult made = RunMirrorball(deep);
  ASSERT_EQ(made.exit_status, kExitOk) << made.err;
  EXPECT_TRUE(fs::is_regular_file(dir_ + "/new/a/b/latlong.exr")) << Join(Tree(dir_));

  // A file where a folder should be is named.
  WriteBytes(dir_ + "/file", "x");
  std::vector<std::string> under_file = unwrap;
  under_file.push_back(dir_ + "/file/maps");
  const RunResult not_folder = RunMirrorball(under_file);
  EXPECT_EQ(not_folder.exit_status, kExitOutputError) << not_folder.err;
  EXPECT_TRUE(Contains(not_folder.err, dir_ + "/file is not a folder")) << not_folder.err;
}

// --- Interrupts -------------------------------------------------------------------

TEST_F(UnusualInputTest, InterruptLeavesNoPartialFile) {
  const std::string truth = RenderBall(dir_ + "/ball.exr");
  const std::string out = dir_ + "/maps";
  // A small lat-long, then a big cube: the lat-long is finished (staged as a
  // temporary) long before the job ends.
  mb::testing::RunningMirrorball run({"unwrap", dir_ + "/ball.exr", "--calib", truth, "--out", out,
                                      "--latlong", "128", "--cube", "1024", "--threads", "1",
                                      "--no-preview"});
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  bool saw_temporary = false;
  while (!saw_temporary && !run.Finished() && std::chrono::steady_clock::now() < deadline) {
    for (const std::string& f : Tree(out)) saw_temporary |= f[0] == '.';
    if (!saw_temporary) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  ASSERT_TRUE(saw_temporary) << "the run ended before it could be interrupted";
  ASSERT_EQ(kill(run.pid(), SIGINT), 0);
  const RunResult r = run.Wait();
  EXPECT_EQ(r.term_signal, 0) << "killed by the signal instead of cleaning up";
  EXPECT_EQ(r.exit_status, kExitInterrupted) << r.err;
  // The run made the folder: it goes too.
  EXPECT_FALSE(fs::exists(out)) << "left behind: " << Join(Tree(out));
}

// --- Determinism ------------------------------------------------------------------

TEST_F(UnusualInputTest, SameInputGivesTheSameBitsAtAnyThreadCount) {
  // The whole job (detection, fit, resampling) on an 8-bit photo with noise.
  synth::Scene scene = BallScene(320, 240);
  scene.sensor.noise.photons_at_full_scale = 2000.0;
  scene.sensor.noise.read_sigma = 0.002;
  scene.sensor.seed = 7;
  synth::RenderOptions ro;
  ro.threads = 2;
  synth::WriteRender(scene, synth::Render(scene, ro), dir_ + "/photo.png");
  const std::vector<std::pair<std::string, std::string>> runs = {
      {"t1", "1"}, {"t2", "2"}, {"t2_again", "2"}};
  for (const auto& [name, threads] : runs) {
    const RunResult r =
        RunMirrorball({"unwrap", dir_ + "/photo.png", "--out", dir_ + "/" + name, "--latlong",
                       "256", "--cube", "64", "--threads", threads, "--no-preview"});
    ASSERT_EQ(r.exit_status, kExitOk) << name << ": " << r.err;
  }
  // The pixels, bit for bit (the files differ only in their capDate).
  for (const char* map : {"latlong.exr", "cube.exr"}) {
    const LoadedImage reference = ReadImage(dir_ + "/t1/" + map);
    for (const char* other : {"t2", "t2_again"}) {
      const LoadedImage again = ReadImage(dir_ + "/" + other + "/" + map);
      ASSERT_EQ(again.image.pixels.size(), reference.image.pixels.size());
      EXPECT_EQ(std::memcmp(again.image.pixels.data(), reference.image.pixels.data(),
                            reference.image.pixels.size() * sizeof(float)),
                0)
          << map << " differs between 1 thread and " << other;
    }
  }
  const auto fit = [&](const std::string& name) {
    auto report = nlohmann::json::parse(ReadBytes(dir_ + "/" + name + "/report.json"));
    return report["calibration"].dump() + report["detection"].dump();
  };
  EXPECT_EQ(fit("t1"), fit("t2"));
  EXPECT_EQ(fit("t2"), fit("t2_again"));
}

// ------------------------------------------------- issue 33: exit 0 means right

// A scene file with the ball's centre at `center` (JSON text of 3 numbers).
std::string SceneWithBall(const std::string& d, const std::string& center) {
  WriteBytes(d + "/scene.json",
             "{\"image\": {\"width\": 64, \"height\": 48}, \"ball\": "
             "{\"center_in_cam\": " +
                 center + ", \"radius\": 1}}");
  return d + "/scene.json";
}

std::vector<std::string> RenderArgs(const std::string& d, std::vector<std::string> extra) {
  std::vector<std::string> args = {"render", "--out", d + "/out/r.png", "--supersample", "1"};
  args.insert(args.end(), extra.begin(), extra.end());
  return args;
}

// A ball behind the camera or absurdly far, from a scene, a truth or a flag:
// an InputError, never an MB_CHECK abort (which was exit 134).
std::vector<Scenario> BallPlacementScenarios() {
  std::vector<Scenario> out;
  const std::vector<std::pair<std::string, std::string>> centres = {
      {"Behind", "[0, 0, -8]"}, {"Far", "[0, 0, 1e300]"}, {"Overflowing", "[1e308, 0, 1e308]"}};
  for (const auto& [name, centre] : centres) {
    const std::string c = centre;
    const std::string problem = name == "Behind" ? "behind the camera" : "absurdly far";
    out.push_back({"RenderScene" + name,
                   [c](const std::string& d) {
                     return RenderArgs(d, {"--scene", SceneWithBall(d, c)});
                   },
                   kExitUsage,
                   {"ball.center_in_cam", problem}});
    out.push_back({"ValidateTruth" + name,
                   [c](const std::string& d) {
                     const std::string truth = SceneWithBall(d, c);
                     return std::vector<std::string>{"validate",       "--truth", truth,
                                                     "--calib",        truth,     "--json",
                                                     d + "/out/e.json"};
                   },
                   kExitUsage,
                   {problem}});
  }
  out.push_back({"RenderBallCenterFar",
                 [](const std::string& d) {
                   return RenderArgs(d, {"--ball-center", "0,0,1e300"});
                 },
                 kExitUsage,
                 {"absurdly far"}});
  out.push_back({"RenderDistanceRatioFar",
                 [](const std::string& d) {
                   return RenderArgs(d, {"--ball-pixel", "256,256", "--distance-ratio", "1e300"});
                 },
                 kExitUsage,
                 {"absurdly far"}});
  out.push_back({"UnwrapTruthFar",
                 [](const std::string& d) {
                   // A render's truth: "ball" with a centre and a radius.
                   return UnwrapWithCalibration(d, [](nlohmann::json* j) {
                     j->erase("balls");
                     (*j)["ball"] = {{"center_in_cam", {0, 0, 1e300}}, {"radius", 1}};
                   });
                 },
                 kExitUsage,
                 {"absurdly far"}});
  for (const char* angle : {"nan", "inf", "1e400"}) {
    out.push_back({std::string("ConvertRotate_") + (angle[0] == '1' ? "1e400" : angle),
                   [angle](const std::string& d) {
                     return std::vector<std::string>{
                         "convert",   LatLongEnv(d), "--out",    d + "/out/maps",
                         "--latlong", "64",          "--rotate", std::string(angle) + ",0,0"};
                   },
                   kExitUsage,
                   {"--rotate", "not a finite number"}});
  }
  return out;
}

INSTANTIATE_TEST_SUITE_P(BallPlacement, ScenarioTest, ::testing::ValuesIn(BallPlacementScenarios()),
                         ScenarioName);

TEST(ConvertRotateTest, ANonFiniteAngleLeavesNoOutputFolder) {
  const std::string d = FreshTempDir("convert_rotate_nan");
  const RunResult r = RunMirrorball(
      {"convert", LatLongEnv(d), "--out", d + "/maps", "--latlong", "64", "--rotate", "nan,0,0"});
  EXPECT_EQ(r.exit_status, kExitUsage) << r.err;
  EXPECT_FALSE(fs::exists(d + "/maps")) << "an empty output folder was left";
}

// A value given explicitly (0, nan, an empty string) is refused, not taken
// for "not given" (which fell back to the defaults with exit 0).
std::vector<Scenario> ExplicitValueScenarios() {
  std::vector<Scenario> out;
  struct FlagCase {
    const char* name;
    std::vector<std::string> flags;
    const char* message;
  };
  const std::vector<FlagCase> cases = {
      {"FocalPxZero", {"--focal-px", "0"}, "--focal-px must be positive"},
      {"FocalPxNan", {"--focal-px", "nan"}, "not a finite number"},
      {"FocalPxEmpty", {"--focal-px", ""}, "empty value"},
      {"FocalMmZero", {"--focal-mm", "0", "--sensor-mm", "36"}, "--focal-mm must be positive"},
      {"FovDegZero", {"--fov-deg", "0"}, "--fov-deg must be positive"},
      {"FovDegNan", {"--fov-deg", "nan"}, "not a finite number"},
      {"BallRadiusMmZero", {"--ball-radius-mm", "0"}, "--ball-radius-mm must be positive"},
      {"BallRadiusMmInf", {"--ball-radius-mm", "inf"}, "not a finite number"},
      {"BallRadiusMmHuge", {"--ball-radius-mm", "1e308"}, "is not a mirror ball's radius"},
      {"LatLongEmpty", {"--latlong", ""}, "empty value"},
  };
  for (const FlagCase& c : cases) {
    const std::vector<std::string> flags = c.flags;
    out.push_back(
        {std::string("Unwrap") + c.name,
         [flags](const std::string& d) {
           std::vector<std::string> args = {"unwrap", Good(d, ".png"), "--out", d + "/out/maps"};
           args.insert(args.end(), flags.begin(), flags.end());
           return args;
         },
         kExitUsage,
         {c.message}});
    if (std::string(c.name).rfind("LatLong", 0) == 0) continue;
    out.push_back({std::string("Calibrate") + c.name,
                   [flags](const std::string& d) {
                     std::vector<std::string> args = {"calibrate", Good(d, ".png"), "--json",
                                                      d + "/out/c.json"};
                     args.insert(args.end(), flags.begin(), flags.end());
                     return args;
                   },
                   kExitUsage,
                   {c.message}});
  }
  return out;
}

INSTANTIATE_TEST_SUITE_P(ExplicitValues, ScenarioTest,
                         ::testing::ValuesIn(ExplicitValueScenarios()), ScenarioName);

// Intrinsics that no camera has are refused before any fit (no Ceres or glog
// lines reach the user); the calibration file's and the flags' alike.
std::vector<Scenario> ImplausibleIntrinsicsScenarios() {
  using nlohmann::json;
  std::vector<Scenario> out;
  const std::vector<std::pair<std::string, std::function<void(json*)>>> edits = {
      {"FxHuge", [](json* j) { (*j)["camera"]["fx"] = 1e308; }},
      {"FxFyTiny",
       [](json* j) {
         (*j)["camera"]["fx"] = 1e-300;
         (*j)["camera"]["fy"] = 1e-300;
       }},
      {"DistortionHuge",
       [](json* j) {
         (*j)["camera"]["distortion"] = {1e10, -1e10, 0, 0, 1e10};
       }},
      {"FyTen", [](json* j) { (*j)["camera"]["fy"] = 10; }},
  };
  const std::vector<std::string> messages = {"impossible", "impossible", "impossible", "fx / fy"};
  for (size_t i = 0; i < edits.size(); ++i) {
    const auto edit = edits[i].second;
    out.push_back({"Calibration" + edits[i].first,
                   [edit](const std::string& d) { return UnwrapWithCalibration(d, edit); },
                   kExitUsage,
                   {"@/calib.json", messages[i]}});
  }
  for (const char* focal : {"2", "1e308"}) {
    const std::string f = focal;
    out.push_back({std::string("FocalPx") + (f == "2" ? "Two" : "Huge"),
                   [f](const std::string& d) {
                     return std::vector<std::string>{"unwrap",        Good(d, ".png"), "--out",
                                                     d + "/out/maps", "--focal-px",    f};
                   },
                   kExitUsage,
                   {"--focal-px", "impossible"}});
  }
  return out;
}

INSTANTIATE_TEST_SUITE_P(ImplausibleIntrinsics, ScenarioTest,
                         ::testing::ValuesIn(ImplausibleIntrinsicsScenarios()), ScenarioName);

TEST(ImplausibleIntrinsicsTest, NoCeresOrGlogOutputReachesTheUser) {
  const std::string d = FreshTempDir("focal_1e308");
  const RunResult r =
      RunMirrorball({"unwrap", Good(d, ".png"), "--out", d + "/maps", "--focal-px", "1e308"});
  EXPECT_EQ(r.exit_status, kExitUsage) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
}

// Results that exit 0 only if they are results; outputs that would lose one
// another; inputs that are not files; duplicate keys.
std::vector<Scenario> Issue33OtherScenarios() {
  std::vector<Scenario> out;
  out.push_back({"MergeExposuresUnderflow",
                 [](const std::string& d) {
                   return std::vector<std::string>{"merge",
                                                   BracketFrame(d + "/a.png", 0.01),
                                                   BracketFrame(d + "/b.png", 0.1),
                                                   "--exposures",
                                                   "1e-40,4e-40",
                                                   "--out",
                                                   d + "/out/hdr.exr"};
                 },
                 kExitUsage,
                 {"not an exposure time a camera takes"}});
  out.push_back({"MergeExposuresOverflow",
                 [](const std::string& d) {
                   return std::vector<std::string>{"merge",
                                                   BracketFrame(d + "/a.png", 0.01),
                                                   BracketFrame(d + "/b.png", 0.1),
                                                   "--exposures",
                                                   "1e300,4e300",
                                                   "--out",
                                                   d + "/out/hdr.exr"};
                 },
                 kExitUsage,
                 {"not an exposure time a camera takes"}});
  out.push_back({"UnwrapAllWhiteMask",
                 [](const std::string& d) {
                   WriteOptions byte;
                   byte.format = PixelFormat::kUint8;
                   Image white(240, 180, 1);
                   for (float& v : white.pixels) v = 1.0f;
                   WriteImage(d + "/mask.png", white, byte);
                   auto args = UnwrapWithCalibration(d, nullptr);
                   args.insert(args.end(), {"--mask", d + "/mask.png"});
                   return args;
                 },
                 kExitFailure,
                 {"the maps would be empty", "--mask"}});
  out.push_back({"DetectJsonAndOverlayOnOnePath",
                 [](const std::string& d) {
                   return std::vector<std::string>{"detect",    Good(d, ".png"),
                                                   "--json",    d + "/out/x.png",
                                                   "--overlay", d + "/out/x.png"};
                 },
                 kExitUsage,
                 {"--json and --overlay are the same file"}});
  out.push_back({"CalibrateJsonAndOverlayOnOnePath",
                 [](const std::string& d) {
                   return std::vector<std::string>{"calibrate", Good(d, ".png"),
                                                   "--json",    d + "/out/x.png",
                                                   "--overlay", d + "/out/./x.png"};
                 },
                 kExitUsage,
                 {"--json and --overlay are the same file"}});
  for (const char* device : {"/dev/zero", "/dev/urandom"}) {
    const std::string dev = device;
    out.push_back({std::string("PhotoIs") + (dev == "/dev/zero" ? "DevZero" : "DevUrandom"),
                   [dev](const std::string& d) {
                     return std::vector<std::string>{"unwrap", dev, "--out", d + "/out/maps"};
                   },
                   kExitUsage,
                   {dev, "not a regular file"}});
  }
  out.push_back({"PhotoIsAFifo",
                 [](const std::string& d) {
                   const std::string fifo = d + "/photo.jpg";
                   EXPECT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
                   return std::vector<std::string>{"detect", fifo};
                 },
                 kExitUsage,
                 {"@/photo.jpg", "not a regular file"}});
  out.push_back({"CalibrationDuplicateKey",
                 [](const std::string& d) {
                   const std::string good =
                       nlohmann::json::parse(ReadBytes(TruthOf(Good(d, ".exr")))).dump();
                   // The same object with "image" given a second time, last.
                   const std::string text = good.substr(0, good.size() - 1) +
                                            ", \"image\": {\"width\": 240, \"height\": 180}}";
                   return UnwrapWithCalibration(d, nullptr, text);
                 },
                 kExitUsage,
                 {"@/calib.json", "'image' is given twice"}});
  out.push_back({"SceneDuplicateKey",
                 [](const std::string& d) {
                   WriteBytes(d + "/scene.json", "{\"ball\": {\"radius\": 1, \"radius\": 2}}");
                   return RenderArgs(d, {"--scene", d + "/scene.json"});
                 },
                 kExitUsage,
                 {"@/scene.json", "'radius' is given twice"}});
  return out;
}

INSTANTIATE_TEST_SUITE_P(Issue33, ScenarioTest, ::testing::ValuesIn(Issue33OtherScenarios()),
                         ScenarioName);

// Two runs into one folder: the second is refused while the first holds it.
TEST(OutputFolderTest, ABusyFolderIsRefused) {
  const std::string d = FreshTempDir("busy_folder");
  fs::create_directories(d + "/maps");
  const int fd = ::open((d + "/maps").c_str(), O_RDONLY | O_DIRECTORY);
  ASSERT_GE(fd, 0);
  ASSERT_EQ(::flock(fd, LOCK_EX), 0);  // as a running unwrap holds it
  const std::string photo = Good(d, ".exr");
  const RunResult r = RunMirrorball({"unwrap", photo, "--calib", TruthOf(photo), "--out",
                                     d + "/maps", "--latlong", "64", "--no-preview"});
  ::close(fd);
  EXPECT_EQ(r.exit_status, kExitOutputError) << r.err;
  EXPECT_NE(r.err.find("in use by another mirrorball run"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(d + "/maps/report.json"));
}

// Temporaries of a killed run (kill -9 leaves them) go on the next run; a
// live process's stay.
TEST(OutputFolderTest, StaleTemporariesOfDeadProcessesAreRemoved) {
  const std::string d = FreshTempDir("stale_temporaries");
  fs::create_directories(d + "/maps");
  const pid_t child = ::fork();
  if (child == 0) ::_exit(0);
  ASSERT_GT(child, 0);
  ::waitpid(child, nullptr, 0);  // a pid that no longer runs
  const std::string stale = d + "/maps/.latlong.tmp" + std::to_string(child) + "-0.exr";
  const std::string live = d + "/maps/.cube.tmp" + std::to_string(::getpid()) + "-0.exr";
  WriteBytes(stale, "half a map");
  WriteBytes(live, "being written");
  const std::string photo = Good(d, ".exr");
  const RunResult r = RunMirrorball({"unwrap", photo, "--calib", TruthOf(photo), "--out",
                                     d + "/maps", "--latlong", "64", "--no-preview"});
  EXPECT_EQ(r.exit_status, kExitOk) << r.err;
  EXPECT_FALSE(fs::exists(stale)) << "the dead run's temporary is still there";
  EXPECT_TRUE(fs::exists(live)) << "a live process's temporary was removed";
}

// -q drops the progress bar and the summary, never a warning (it hid them
// all); here the warning about unusual intrinsics (fy 10 % above fx).
TEST(QuietTest, UnwrapKeepsWarnings) {
  Scenario quiet{"QuietUnwrapKeepsWarnings",
                 [](const std::string& d) {
                   auto args = UnwrapWithCalibration(d, [](nlohmann::json* j) {
                     (*j)["camera"]["fy"] = 1.1 * (*j)["camera"]["fx"].get<double>();
                   });
                   args.push_back("-q");
                   return args;
                 },
                 kExitOk,
                 {"warning", "fx / fy", "unusual"}};
  RunScenario(quiet);
}

}  // namespace
}  // namespace mb
