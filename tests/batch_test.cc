// Batch processing (pipeline/batch.h): manifests, idempotent re-runs, shards,
// failures and --jobs, on small renders with known truth (synth/) whose truth
// files serve as the rig calibration. Options are parsed by the CLI's own
// code (app/unwrap_flags.h), as `mirrorball batch` does.

#include "pipeline/batch.h"

#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "app/unwrap_flags.h"
#include "core/error.h"
#include "core/file_util.h"
#include "synth/render.h"
#include "synth/scene.h"
#include "tests/cli_runner.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using ::mb::testing::FreshTempDir;
using nlohmann::json;

bool Contains(const std::string& haystack, const std::string& needle) {
  return haystack.find(needle) != std::string::npos;
}

void WriteFile(const fs::path& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
}

// A 160 x 160 photo of a ball 32 px in radius, and its truth file (the
// calibration). `variant` changes the environment and the ball's place.
void RenderCapture(const fs::path& photo, int variant) {
  synth::Scene s;
  s.image = {160, 160};
  s.camera.fx_px = s.camera.fy_px = 320.0;
  s.camera.cx_px = s.camera.cy_px = 79.5;
  s.ball.center_in_cam = Eigen::Vector3d(0.05 * variant, -0.03 * variant, 10.0);
  s.env.source = variant % 3 == 0   ? synth::EnvSource::kChecker
                 : variant % 3 == 1 ? synth::EnvSource::kDirection
                                    : synth::EnvSource::kSky;
  s.background.kind = synth::BackgroundKind::kConstant;
  s.background.rgb = Eigen::Vector3d(0.05, 0.05, 0.05);
  s.render.supersample = 2;
  synth::RenderOptions ro;
  ro.threads = 1;
  synth::WriteRender(s, synth::Render(s, ro), photo.string());
}

// Small maps keep every capture well under a tenth of a second.
constexpr const char* kManifest =
    R"({"id": "a", "photos": ["a.png"], "calib": "a.json", "options": {"latlong": 64, "cube": 16}}
{"id": "b", "photos": "b.png", "calib": "b.json", "options": {"latlong": 64, "cube": 16, "rotate": [90, 0, 0]}}
{"id": "c", "photos": ["c.png"], "calib": "c.json", "options": {"latlong": 64, "cube_layout": "hcross", "cube": 16, "angular": 32}}
{"id": "d", "photos": ["a.png"], "calib": "a.json", "options": {"latlong": 48, "no-cube": true, "filter": "bilinear"}}
)";

class BatchTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = FreshTempDir("batch");
    for (int i = 0; i < 3; ++i) RenderCapture(dir_ / (std::string(1, char('a' + i)) + ".png"), i);
    manifest_ = (dir_ / "captures.jsonl").string();
    WriteFile(manifest_, kManifest);
  }

  BatchResult Run(const std::string& out, int shard_index = 0, int shard_count = 1, int jobs = 1,
                  double budget_mb = 0.0) {
    const Manifest m = ReadManifest(manifest_);
    BatchOptions o;
    o.out_dir = (dir_ / out).string();
    o.shard_index = shard_index;
    o.shard_count = shard_count;
    o.jobs = jobs;
    o.threads = 2;
    o.memory_budget_mb = budget_mb;
    return RunBatch(m, PrepareCaptures(m, app::ParseUnwrapFlags), o);
  }

  static std::map<std::string, std::string> Statuses(const BatchResult& r) {
    std::map<std::string, std::string> s;
    for (const CaptureOutcome& o : r.captures) s[o.id] = CaptureStatusName(o.status);
    return s;
  }

  fs::path dir_;
  std::string manifest_;
};

// Everything a run left in `out`, by relative path (summaries excluded),
// with the only two fields that record when the work was done blanked:
// report.json's "timings" (the job's own) and the EXR capDate attribute
// that OpenImageIO sets to the time of writing. Everything else must match
// byte for byte.
std::string MaskExrCapDate(std::string bytes) {
  const std::string key("capDate\0string\0", 15);
  const size_t at = bytes.find(key);
  if (at == std::string::npos || at + key.size() + 4 > bytes.size()) return bytes;
  std::uint32_t size = 0;
  std::memcpy(&size, bytes.data() + at + key.size(), 4);  // little-endian, as EXR stores it
  const size_t value = at + key.size() + 4;
  if (value + size <= bytes.size()) bytes.replace(value, size, std::string(size, '#'));
  return bytes;
}

std::map<std::string, std::string> ReadTree(const fs::path& out) {
  std::map<std::string, std::string> tree;
  for (const auto& e : fs::recursive_directory_iterator(out)) {
    if (!e.is_regular_file()) continue;
    const std::string rel = fs::relative(e.path(), out).string();
    if (rel.rfind("batch_summary", 0) == 0) continue;
    std::string bytes = ReadTextFile(e.path().string());
    if (e.path().filename() == "report.json") {
      json report = json::parse(bytes);
      EXPECT_TRUE(report.contains("timings")) << rel;
      report.erase("timings");
      bytes = report.dump(2);
    } else if (e.path().extension() == ".exr") {
      bytes = MaskExrCapDate(bytes);
    }
    tree[rel] = bytes;
  }
  return tree;
}

// kManifest's four captures write 6, 6, 8 and 4 files (batch.json included).
constexpr size_t kManifestFiles = 24;

void ExpectSameTrees(const fs::path& a, const fs::path& b, size_t files = kManifestFiles) {
  const auto ta = ReadTree(a), tb = ReadTree(b);
  EXPECT_EQ(ta.size(), files);
  std::vector<std::string> na, nb;
  for (const auto& [k, v] : ta) na.push_back(k);
  for (const auto& [k, v] : tb) nb.push_back(k);
  ASSERT_EQ(na, nb);
  for (const auto& [k, v] : ta) EXPECT_TRUE(v == tb.at(k)) << k << " differs";
}

// ------------------------------------------------------------- manifests

TEST(ManifestTest, ParsesJsonLines) {
  const std::string text =
      "# a comment, then a blank line\n"
      "\n"
      R"({"id": "p1", "photos": ["x/a.jpg", "/abs/b.jpg"], "calib": "rig.json",)"
      R"( "options": {"latlong": 1024, "cube_layout": "hcross", "--no-preview": true,)"
      R"( "rotate": [90, 0, 12.5], "rim-band-deg": 0.5}})"
      "\r\n"
      R"({"id": "p2", "photos": "c.jpg"})"
      "\n";
  const Manifest m = ParseManifest(text, "/data/set/m.jsonl");
  EXPECT_EQ(m.base_dir, "/data/set");
  ASSERT_EQ(m.entries.size(), 2u);
  const ManifestEntry& e = m.entries[0];
  EXPECT_EQ(e.line, 3);
  EXPECT_EQ(e.id, "p1");
  EXPECT_EQ(e.photos, (std::vector<std::string>{"x/a.jpg", "/abs/b.jpg"}));
  EXPECT_EQ(e.calib, "rig.json");
  const std::map<std::string, std::string> options = {{"latlong", "1024"},
                                                      {"cube-layout", "hcross"},
                                                      {"no-preview", "true"},
                                                      {"rotate", "90,0,12.5"},
                                                      {"rim-band-deg", "0.5"}};
  EXPECT_EQ(e.options, options);
  EXPECT_EQ(m.entries[1].line, 4);
  EXPECT_EQ(m.entries[1].photos, std::vector<std::string>{"c.jpg"});
  EXPECT_TRUE(m.entries[1].calib.empty());
  EXPECT_TRUE(m.entries[1].options.empty());
  EXPECT_EQ(ResolveManifestPath(m, "x/a.jpg"), "/data/set/x/a.jpg");
  EXPECT_EQ(ResolveManifestPath(m, "../b.jpg"), "/data/b.jpg");
  EXPECT_EQ(ResolveManifestPath(m, "/abs/b.jpg"), "/abs/b.jpg");
  EXPECT_EQ(UnwrapFlagArgs(m, e),
            (std::vector<std::string>{"--cube-layout=hcross", "--latlong=1024", "--no-preview=true",
                                      "--rim-band-deg=0.5", "--rotate=90,0,12.5"}));
}

TEST(ManifestTest, ParsesCsv) {
  const std::string text =
      "\xEF\xBB\xBFid, photos ,calib,options\n"
      "# comment\n"
      "p1,a.jpg;b.jpg;c.jpg,rig.json,\"latlong=512;rotate=90,0,0;no-preview\"\n"
      "p2,d.jpg,,\n"
      "\"p3\",\"e, f.jpg\",,camera=cam.yml\n";
  const Manifest m = ParseManifest(text, "/data/m.csv");
  ASSERT_EQ(m.entries.size(), 3u);
  EXPECT_EQ(m.entries[0].id, "p1");
  EXPECT_EQ(m.entries[0].line, 3);
  EXPECT_EQ(m.entries[0].photos, (std::vector<std::string>{"a.jpg", "b.jpg", "c.jpg"}));
  EXPECT_EQ(m.entries[0].calib, "rig.json");
  const std::map<std::string, std::string> options = {
      {"latlong", "512"}, {"rotate", "90,0,0"}, {"no-preview", "true"}};
  EXPECT_EQ(m.entries[0].options, options);
  EXPECT_TRUE(m.entries[1].calib.empty());
  EXPECT_TRUE(m.entries[1].options.empty());
  EXPECT_EQ(m.entries[2].photos, std::vector<std::string>{"e, f.jpg"});
  // A file-valued option resolves like the photos.
  EXPECT_EQ(UnwrapFlagArgs(m, m.entries[2]), std::vector<std::string>{"--camera=/data/cam.yml"});
}

// docs/batch/'s two sample manifests (JSON Lines, CSV) say the same thing.
TEST(ManifestTest, DocumentedSamplesParseAlike) {
  const std::string docs = std::string(MB_TEST_DATA_DIR) + "/../../docs/batch/";
  const Manifest jsonl = ReadManifest(docs + "captures.jsonl");
  const Manifest csv = ReadManifest(docs + "captures.csv");
  ASSERT_EQ(jsonl.entries.size(), 3u);
  ASSERT_EQ(csv.entries.size(), jsonl.entries.size());
  for (size_t i = 0; i < jsonl.entries.size(); ++i) {
    const ManifestEntry &a = jsonl.entries[i], &b = csv.entries[i];
    EXPECT_EQ(a.id, b.id);
    EXPECT_EQ(a.photos, b.photos);
    EXPECT_EQ(a.calib, b.calib);
    EXPECT_EQ(a.options, b.options) << a.id;
  }
  EXPECT_EQ(jsonl.entries[2].options.at("hint"), "1510,980,420");
}

TEST(ManifestTest, FormatFromTheFirstLineWithoutAKnownExtension) {
  EXPECT_EQ(ParseManifest("{\"id\": \"a\", \"photos\": \"a.jpg\"}\n", "list.txt").entries.size(),
            1u);
  EXPECT_EQ(ParseManifest("id,photos\na,a.jpg\n", "list.txt").entries.size(), 1u);
  // An explicit format wins over the extension.
  EXPECT_EQ(
      ParseManifest("id,photos\na,a.jpg\n", "list.jsonl", ManifestFormat::kCsv).entries.size(), 1u);
}

TEST(ManifestTest, BadLinesAreRejectedNamingTheLine) {
  struct Case {
    std::string name, text, expected;
  };
  const std::string ok = "{\"id\": \"ok\", \"photos\": \"a.jpg\"}\n";
  const std::vector<Case> cases = {
      {"m.jsonl", ok + "{\"id\": \"x\", \"photos\": \n", "m.jsonl:2: not valid JSON"},
      {"m.jsonl",
       ok + "{\"id\": \"x\", \"photos\": \"a.jpg\", \"options\": {\"exposure\": 1e999}}\n",
       "m.jsonl:2: not valid JSON"},
      {"m.jsonl", ok + "[1, 2]\n", "m.jsonl:2: a line must be a JSON object"},
      {"m.jsonl", ok + "{\"photos\": \"a.jpg\"}\n", "m.jsonl:2: no id"},
      {"m.jsonl", ok + "{\"id\": \"x\"}\n", "m.jsonl:2: capture 'x' has no photos"},
      {"m.jsonl", ok + "{\"id\": \"x\", \"photos\": []}\n", "has no photos"},
      {"m.jsonl", ok + "{\"id\": \"x\", \"photos\": [3]}\n", "photos must be strings"},
      {"m.jsonl", ok + "\n{\"id\": \"OK\", \"photos\": \"b.jpg\"}\n",
       "m.jsonl:3: the id 'OK' is already used on line 1"},
      {"m.jsonl", ok + "{\"id\": \"a/b\", \"photos\": \"a.jpg\"}\n", "m.jsonl:2: the id 'a/b' may"},
      {"m.jsonl", ok + "{\"id\": \"..\", \"photos\": \"a.jpg\"}\n", "must start with a letter"},
      {"m.jsonl", ok + "{\"id\": \".hidden\", \"photos\": \"a.jpg\"}\n", "must start with a"},
      {"m.jsonl", ok + "{\"id\": \"\", \"photos\": \"a.jpg\"}\n", "m.jsonl:2: the id is empty"},
      {"m.jsonl", ok + "{\"id\": \"" + std::string(129, 'x') + "\", \"photos\": \"a.jpg\"}\n",
       "longer than 128"},
      {"m.jsonl", ok + "{\"id\": \"batch_summary.json\", \"photos\": \"a.jpg\"}\n", "reserved"},
      {"m.jsonl", ok + "{\"id\": \"x\", \"photo\": \"a.jpg\"}\n",
       "m.jsonl:2: unknown field 'photo'"},
      {"m.jsonl", ok + "{\"id\": \"x\", \"photos\": \"a\", \"options\": {\"out\": \"o\"}}\n",
       "m.jsonl:2: option 'out' cannot be set per capture"},
      {"m.jsonl", ok + "{\"id\": \"x\", \"photos\": \"a\", \"options\": {\"threads\": 4}}\n",
       "option 'threads' cannot be set per capture"},
      {"m.jsonl", ok + "{\"id\": \"x\", \"photos\": \"a\", \"options\": {\"Lat Long\": 4}}\n",
       "is not a flag name"},
      {"m.jsonl",
       ok + "{\"id\": \"x\", \"photos\": \"a\", \"options\": {\"cube_layout\": \"a\", "
            "\"cube-layout\": \"b\"}}\n",
       "option 'cube-layout' is given twice"},
      {"m.jsonl", ok + "{\"id\": \"x\", \"photos\": \"a\", \"options\": {\"rotate\": {}}}\n",
       "options.rotate: must be a string"},
      {"m.csv", "id,photos\nok,a.jpg\nx,a.jpg,extra\n", "m.csv:3: 3 fields, but the header has 2"},
      {"m.csv", "photos\na.jpg\n", "m.csv:1: the first line must be a header"},
      {"m.csv", "id,photos,colour\n", "m.csv:1: unknown column 'colour'"},
      {"m.csv", "id,photos\nx,\"a.jpg\n", "m.csv:2: unterminated quote"},
      {"m.csv", "id,photos\nx,\n", "m.csv:2: capture 'x' has no photos"},
      {"m.csv", "id,photos,options\nx,a.jpg,out=o\n", "m.csv:2: option 'out' cannot be set"},
      {"m.csv", "# nothing but comments\n\n", "m.csv: the manifest lists no captures"},
      {"m.csv", "id,photos\n", "m.csv: the manifest lists no captures"},
  };
  for (const Case& c : cases) {
    try {
      ParseManifest(c.text, c.name);
      ADD_FAILURE() << "accepted: " << c.text;
    } catch (const InputError& e) {
      EXPECT_TRUE(Contains(e.what(), c.expected)) << e.what() << "\nexpected: " << c.expected;
      EXPECT_EQ(e.exit_status(), kExitUsage);
    }
  }
}

TEST(ManifestTest, OptionsAreCheckedByTheUnwrapFlagParserNamingTheLine) {
  struct Case {
    std::string options, expected;
  };
  const std::vector<Case> cases = {
      {R"({"frobnicate": 1})", "frobnicate"},
      {R"({"latlong": "wide"})", "latlong"},
      {R"({"latlong": 63})", "even"},
      {R"({"filter": "sinc"})", "--filter must be nearest, bilinear or adaptive"},
      {R"({"rotate": [1, 2]})", "rotate"},
      {R"({"no-latlong": true, "no-cube": true})", "no map requested"},
      {R"({"exposures": "1/0"})", "'1/0' is not a positive time"},
      {R"({"exposures": "1/x"})", "'1/x' is not a time in seconds"},
      {R"({"min-confidence": 1.5})", "--min-confidence must be a number from 0 to 1 (got 1.5)"},
      {R"({"min-confidence": "nan"})", "--min-confidence: 'nan' is not a finite number"},
      {R"({"region": [0, 0, 0, 5]})", "--region X,Y,W,H: the width and height must be > 0"},
  };
  for (const Case& c : cases) {
    const std::string text =
        "{\"id\": \"fine\", \"photos\": \"a.jpg\"}\n"
        "{\"id\": \"bad\", \"photos\": \"a.jpg\", \"options\": " +
        c.options + "}\n";
    const Manifest m = ParseManifest(text, "/d/m.jsonl");
    try {
      PrepareCaptures(m, app::ParseUnwrapFlags);
      ADD_FAILURE() << "accepted: " << c.options;
    } catch (const InputError& e) {
      EXPECT_TRUE(Contains(e.what(), "/d/m.jsonl:2: capture 'bad': ")) << e.what();
      EXPECT_TRUE(Contains(e.what(), c.expected)) << e.what() << "\nexpected: " << c.expected;
    }
  }
  // Good options reach the job, paths resolved against the manifest's folder.
  const Manifest m =
      ParseManifest(R"({"id": "x", "photos": ["p/a.jpg"], "calib": "rig.json", )"
                    R"("options": {"latlong": 512, "no-preview": true, "filter": "bilinear"}})",
                    "/d/m.jsonl");
  const std::vector<BatchCapture> captures = PrepareCaptures(m, app::ParseUnwrapFlags);
  ASSERT_EQ(captures.size(), 1u);
  const UnwrapJobOptions& job = captures[0].job;
  EXPECT_EQ(job.photos, std::vector<std::string>{"/d/p/a.jpg"});
  EXPECT_EQ(job.calib_path, "/d/rig.json");
  EXPECT_EQ(job.latlong_width, 512);
  EXPECT_FALSE(job.preview);
  EXPECT_EQ(job.unwrap.filter, SampleFilter::kBilinear);
  const Manifest fitted = ParseManifest(
      R"({"id": "f", "photos": "a.jpg", "options": {"focal-px": 2400}})", "/d/m.jsonl");
  const std::vector<BatchCapture> fitted_captures = PrepareCaptures(fitted, app::ParseUnwrapFlags);
  const IntrinsicsOptions& intrinsics = fitted_captures[0].job.calibrate.intrinsics;
  ASSERT_TRUE(intrinsics.focal_px.has_value());
  EXPECT_EQ(*intrinsics.focal_px, 2400.0);
  // With a calibration, a fitting option would be ignored: refused.
  const Manifest both = ParseManifest(
      R"({"id": "c", "photos": "a.jpg", "calib": "rig.json", "options": {"focal-px": 2400}})",
      "/d/m.jsonl");
  try {
    PrepareCaptures(both, app::ParseUnwrapFlags);
    ADD_FAILURE() << "accepted --focal-px with a calibration";
  } catch (const InputError& e) {
    EXPECT_TRUE(Contains(e.what(), "/d/m.jsonl:1: capture 'c': --calib gives the camera"))
        << e.what();
  }
  // The detection's options, as `detect` takes them.
  const Manifest detect =
      ParseManifest(R"({"id": "d", "photos": "a.jpg", "options": {"region": [10, 20, 300, 200], )"
                    R"("min-confidence": 0.2}})",
                    "/d/m.jsonl");
  const DetectOptions d = PrepareCaptures(detect, app::ParseUnwrapFlags)[0].job.calibrate.detect;
  ASSERT_TRUE(d.region.has_value());
  EXPECT_EQ(d.region->x, 10);
  EXPECT_EQ(d.region->height, 200);
  EXPECT_EQ(d.min_confidence, 0.2);
  // A mask is a file: resolved against the manifest's folder like the photos.
  const Manifest masked = ParseManifest(
      R"({"id": "m", "photos": "a.jpg", "options": {"mask": "masks/a.png"}})", "/d/m.jsonl");
  EXPECT_EQ(PrepareCaptures(masked, app::ParseUnwrapFlags)[0].job.mask_path, "/d/masks/a.png");
  // Exposure times as fractions, as `merge` takes them.
  const Manifest bracket = ParseManifest(
      R"({"id": "b", "photos": ["a.jpg", "b.jpg"], "options": {"exposures": "1/250,0.01"}})",
      "/d/m.jsonl");
  EXPECT_EQ(PrepareCaptures(bracket, app::ParseUnwrapFlags)[0].job.bracket.exposures_s,
            (std::vector<double>{1.0 / 250, 0.01}));
  // "--flag=false" is a flag left off.
  const Manifest off = ParseManifest(
      R"({"id": "x", "photos": "a.jpg", "options": {"no-preview": false}})", "/d/m.jsonl");
  EXPECT_TRUE(PrepareCaptures(off, app::ParseUnwrapFlags)[0].job.preview);
}

TEST(ManifestTest, ParseShard) {
  int i = -1, n = -1;
  EXPECT_TRUE(ParseShard("0/1", &i, &n));
  EXPECT_EQ(i, 0);
  EXPECT_EQ(n, 1);
  EXPECT_TRUE(ParseShard("3/16", &i, &n));
  EXPECT_EQ(i, 3);
  EXPECT_EQ(n, 16);
  for (const char* bad : {"", "1", "1/1", "4/3", "-1/3", "1/0", "a/b", "1/", "/2", "1/2/3"}) {
    EXPECT_FALSE(ParseShard(bad, &i, &n)) << bad;
  }
}

// ------------------------------------------------------------------ hash

TEST_F(BatchTest, HashFollowsInputsAndOptionsOnly) {
  auto hash_of = [&](const std::string& text) {
    const Manifest m = ParseManifest(text, manifest_);
    return CaptureHash(m, PrepareCaptures(m, app::ParseUnwrapFlags)[0]);
  };
  const std::string base = hash_of(
      R"({"id": "a", "photos": ["a.png"], "calib": "a.json", "options": {"cube_layout": "hcross"}})");
  EXPECT_EQ(base.rfind("sha256:", 0), 0u);
  EXPECT_EQ(base.size(), 7u + 64u);
  // Same inputs and options, spelled differently, on another line, with
  // another id: the same hash.
  EXPECT_EQ(base, hash_of("\n"
                          R"({"id": "z", "calib": "a.json", "photos": "a.png", )"
                          R"("options": {"--cube-layout": "hcross"}})"));
  // Another option value, another photo, no calibration: another hash.
  EXPECT_NE(base, hash_of(R"({"id": "a", "photos": ["a.png"], "calib": "a.json", )"
                          R"("options": {"cube_layout": "vcross"}})"));
  EXPECT_NE(base, hash_of(R"({"id": "a", "photos": ["b.png"], "calib": "a.json", )"
                          R"("options": {"cube_layout": "hcross"}})"));
  EXPECT_NE(base,
            hash_of(R"({"id": "a", "photos": ["a.png"], "options": {"cube_layout": "hcross"}})"));
  // The photo's bytes count, not only its name.
  RenderCapture(dir_ / "a.png", 1);
  EXPECT_NE(base, hash_of(R"({"id": "a", "photos": ["a.png"], "calib": "a.json", )"
                          R"("options": {"cube_layout": "hcross"}})"));
}

TEST_F(BatchTest, MemoryEstimateGrowsWithPhotosAndMaps) {
  UnwrapJobOptions job;
  job.photos = {(dir_ / "a.png").string()};
  job.latlong_width = 64;
  job.cube_size = 16;
  const double small = EstimateCapturePeakMb(job);
  EXPECT_GT(small, 0.0);
  job.latlong_width = 2048;
  const double big_map = EstimateCapturePeakMb(job);
  // 2048 x 1024 px more at >= 16 bytes each (float RGBA).
  EXPECT_GT(big_map - small, 2048.0 * 1024 * 16 / 1e6);
  job.photos.push_back(job.photos[0]);
  EXPECT_GT(EstimateCapturePeakMb(job), big_map);
  job.calib_path = (dir_ / "a.json").string();
  const double with_calib = EstimateCapturePeakMb(job);
  job.calib_path.clear();
  EXPECT_GT(EstimateCapturePeakMb(job), with_calib);  // detection needs its working images
  job.photos = {(dir_ / "missing.png").string()};
  EXPECT_THROW(EstimateCapturePeakMb(job), InputError);
  EXPECT_GT(DefaultMemoryBudgetMb(), 0.0);
}

// ------------------------------------------------------------------- runs

TEST_F(BatchTest, TwoShardsTogetherEqualOneUnshardedRun) {
  const BatchResult whole = Run("whole");
  EXPECT_EQ(whole.done, 4);
  EXPECT_EQ(whole.ExitStatus(), kExitOk);
  EXPECT_EQ(fs::path(whole.summary_path).filename(), "batch_summary.json");

  const BatchResult s0 = Run("sharded", 0, 2);
  const BatchResult s1 = Run("sharded", 1, 2);
  // Every other capture, from the first and from the second.
  EXPECT_EQ(Statuses(s0), (std::map<std::string, std::string>{{"a", "done"}, {"c", "done"}}));
  EXPECT_EQ(Statuses(s1), (std::map<std::string, std::string>{{"b", "done"}, {"d", "done"}}));
  EXPECT_EQ(fs::path(s0.summary_path).filename(), "batch_summary.shard-0-of-2.json");
  EXPECT_EQ(fs::path(s1.summary_path).filename(), "batch_summary.shard-1-of-2.json");
  EXPECT_TRUE(fs::exists(s0.summary_path));
  EXPECT_TRUE(fs::exists(s1.summary_path));

  ExpectSameTrees(dir_ / "whole", dir_ / "sharded");
  // The outputs are what the options asked for.
  EXPECT_TRUE(fs::exists(dir_ / "whole/c/cube_hcross.exr"));
  EXPECT_TRUE(fs::exists(dir_ / "whole/c/angular.exr"));
  EXPECT_FALSE(fs::exists(dir_ / "whole/d/cube.exr"));
  const json report_d = json::parse(ReadTextFile((dir_ / "whole/d/report.json").string()));
  EXPECT_EQ(report_d["maps"][0]["width"], 48);
  EXPECT_EQ(report_d["resampling"]["filter"], "bilinear");
}

TEST_F(BatchTest, SecondRunSkipsEverythingAndRewritesNothing) {
  const BatchResult first = Run("out");
  ASSERT_EQ(first.done, 4);
  const auto written = fs::last_write_time(dir_ / "out/b/report.json");
  const auto before = ReadTree(dir_ / "out");
  const BatchResult second = Run("out");
  EXPECT_EQ(second.skipped, 4);
  EXPECT_EQ(second.done, 0);
  EXPECT_EQ(second.ExitStatus(), kExitOk);
  EXPECT_EQ(fs::last_write_time(dir_ / "out/b/report.json"), written);
  EXPECT_EQ(ReadTree(dir_ / "out"), before);
  const json summary = json::parse(ReadTextFile(second.summary_path));
  EXPECT_EQ(summary["counts"]["skipped"], 4);
  for (const json& c : summary["captures"]) EXPECT_EQ(c["status"], "skipped");
}

TEST_F(BatchTest, ChangingAnOptionRerunsOnlyThatCapture) {
  ASSERT_EQ(Run("out").done, 4);
  std::string text = kManifest;
  const std::string from = R"("latlong": 64, "cube": 16, "rotate")";
  text.replace(text.find(from), from.size(), R"("latlong": 96, "cube": 16, "rotate")");
  WriteFile(manifest_, text);
  const BatchResult r = Run("out");
  EXPECT_EQ(Statuses(r), (std::map<std::string, std::string>{
                             {"a", "skipped"}, {"b", "done"}, {"c", "skipped"}, {"d", "skipped"}}));
  const json report = json::parse(ReadTextFile((dir_ / "out/b/report.json").string()));
  EXPECT_EQ(report["maps"][0]["width"], 96);
  // A changed photo re-runs the captures that use it (a and d), and only them.
  RenderCapture(dir_ / "a.png", 2);
  EXPECT_EQ(Statuses(Run("out")),
            (std::map<std::string, std::string>{
                {"a", "done"}, {"b", "skipped"}, {"c", "skipped"}, {"d", "done"}}));
}

TEST_F(BatchTest, FailedCaptureIsRecordedOthersSucceedAndARerunRetriesOnlyIt) {
  std::string text = kManifest;
  text.replace(text.find("\"c.png\""), 7, "\"late.png\"");
  WriteFile(manifest_, text);
  const BatchResult r = Run("out");
  EXPECT_EQ(Statuses(r), (std::map<std::string, std::string>{
                             {"a", "done"}, {"b", "done"}, {"c", "failed"}, {"d", "done"}}));
  EXPECT_EQ(r.ExitStatus(), kExitFailure);
  const json summary = json::parse(ReadTextFile(r.summary_path));
  EXPECT_EQ(summary["exit_status"], kExitFailure);
  EXPECT_EQ(summary["counts"]["failed"], 1);
  const json& c = summary["captures"][2];
  EXPECT_EQ(c["id"], "c");
  EXPECT_EQ(c["line"], 3);
  EXPECT_EQ(c["status"], "failed");
  EXPECT_EQ(c["exit_status"], kExitUsage);
  EXPECT_TRUE(Contains(c["error"], (dir_ / "late.png").string())) << c["error"];
  EXPECT_TRUE(Contains(FormatBatchTable(r), "failed")) << FormatBatchTable(r);
  // Nothing of the failed capture, no temporary folder left behind.
  for (const auto& e : fs::directory_iterator(dir_ / "out")) {
    const std::string name = e.path().filename().string();
    EXPECT_NE(name, "c");
    EXPECT_NE(name[0], '.') << name;
  }
  // The photo arrives: the re-run does only that capture.
  fs::copy_file(dir_ / "c.png", dir_ / "late.png");
  const BatchResult again = Run("out");
  EXPECT_EQ(Statuses(again),
            (std::map<std::string, std::string>{
                {"a", "skipped"}, {"b", "skipped"}, {"c", "done"}, {"d", "skipped"}}));
  EXPECT_EQ(again.ExitStatus(), kExitOk);
}

TEST_F(BatchTest, FailureInsideTheJobIsRecordedWithItsStatus) {
  // A calibration for another photo size: the job itself refuses it.
  WriteFile(
      manifest_,
      R"({"id": "a", "photos": ["a.png"], "calib": "a.json", "options": {"latlong": 64, "cube": 16}}
{"id": "wrong", "photos": ["a.png"], "calib": "rig.json", "options": {"latlong": 64, "cube": 16}}
)");
  std::string truth = ReadTextFile((dir_ / "b.json").string());
  const std::string from = "\"width\": 160";
  ASSERT_NE(truth.find(from), std::string::npos) << truth;
  truth.replace(truth.find(from), from.size(), "\"width\": 320");
  WriteFile(dir_ / "rig.json", truth);
  const BatchResult r = Run("out");
  EXPECT_EQ(Statuses(r), (std::map<std::string, std::string>{{"a", "done"}, {"wrong", "failed"}}));
  EXPECT_EQ(r.captures[1].exit_status, kExitUsage);
  EXPECT_TRUE(Contains(r.captures[1].error, "320")) << r.captures[1].error;
  EXPECT_FALSE(fs::exists(dir_ / "out/wrong"));
}

// A capture's folder is replaced as a whole, so a folder of that name that
// holds anything batch did not write there, or an input of the manifest, is
// never replaced: the capture fails with an output error and the folder
// stays. (A damaged earlier output is redone: InterruptedOrDamagedOutputs.)
TEST_F(BatchTest, FoldersBatchDidNotMakeAndFoldersHoldingInputsAreLeftAlone) {
  fs::create_directories(dir_ / "out/a");
  WriteFile(dir_ / "out/a/important.txt", "keep me");
  // The photos of capture b kept in its own output folder, from an earlier
  // run (its batch.json is there).
  ASSERT_EQ(Run("first").done, 4);
  fs::copy(dir_ / "first/b", dir_ / "out/b", fs::copy_options::recursive);
  fs::copy_file(dir_ / "b.png", dir_ / "out/b/b.png");
  fs::copy_file(dir_ / "b.json", dir_ / "out/b/b.json");
  std::string text = kManifest;
  text.replace(text.find(R"("photos": "b.png", "calib": "b.json")"), 36,
               R"("photos": "out/b/b.png", "calib": "out/b/b.json")");
  WriteFile(manifest_, text);
  const BatchResult r = Run("out");
  EXPECT_EQ(Statuses(r), (std::map<std::string, std::string>{
                             {"a", "failed"}, {"b", "failed"}, {"c", "done"}, {"d", "done"}}));
  EXPECT_EQ(r.captures[0].exit_status, kExitOutputError);
  EXPECT_TRUE(Contains(r.captures[0].error, "holds 'important.txt', which batch did not write"))
      << r.captures[0].error;
  EXPECT_TRUE(Contains(r.captures[1].error, "holds an input")) << r.captures[1].error;
  EXPECT_EQ(ReadTextFile((dir_ / "out/a/important.txt").string()), "keep me");
  EXPECT_TRUE(fs::exists(dir_ / "out/b/b.png"));
  EXPECT_TRUE(fs::exists(dir_ / "out/b/b.json"));
}

// Only a folder holding this capture's own record may be replaced: one whose
// files merely have the names batch writes (a user's own latlong.exr), or
// whose record is damaged or another capture's, is left alone. An empty one
// is used.
TEST_F(BatchTest, FoldersWithoutTheCapturesRecordAreLeftAlone) {
  ASSERT_EQ(Run("first").done, 4);
  fs::create_directories(dir_ / "out/a");
  WriteFile(dir_ / "out/a/latlong.exr", "the user's own map");
  fs::copy(dir_ / "first/b", dir_ / "out/b", fs::copy_options::recursive);
  fs::resize_file(dir_ / "out/b/batch.json", 20);
  fs::copy(dir_ / "first/d", dir_ / "out/c", fs::copy_options::recursive);  // d's record
  fs::create_directories(dir_ / "out/d");
  const BatchResult r = Run("out");
  EXPECT_EQ(Statuses(r), (std::map<std::string, std::string>{
                             {"a", "failed"}, {"b", "failed"}, {"c", "failed"}, {"d", "done"}}));
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(r.captures[i].exit_status, kExitOutputError);
    EXPECT_TRUE(Contains(r.captures[i].error, "holds no batch.json of capture"))
        << r.captures[i].error;
  }
  EXPECT_EQ(ReadTextFile((dir_ / "out/a/latlong.exr").string()), "the user's own map");
  EXPECT_EQ(fs::file_size(dir_ / "out/b/batch.json"), 20u);
}

TEST_F(BatchTest, JobsTwoGivesTheSameBytesAsJobsOne) {
  // With a fifth capture whose ball is detected and fitted (no calibration;
  // it adds overlay.png): detection too must not depend on the threads.
  WriteFile(manifest_, std::string(kManifest) +
                           R"({"id": "e", "photos": ["b.png"], "options": {"latlong": 64}})"
                           "\n");
  const BatchResult one = Run("one", 0, 1, 1);
  const BatchResult two = Run("two", 0, 1, 2);
  EXPECT_EQ(one.done, 5);
  EXPECT_EQ(two.done, 5);
  EXPECT_EQ(one.threads_per_capture, 2);
  EXPECT_EQ(two.threads_per_capture, 1);  // 2 threads shared by 2 jobs
  EXPECT_TRUE(fs::exists(dir_ / "two/e/overlay.png"));
  ExpectSameTrees(dir_ / "one", dir_ / "two", kManifestFiles + 7);
  // A budget too small for two at once serialises them; the bytes stay the same.
  WriteFile(manifest_, kManifest);
  const BatchResult tight = Run("tight", 0, 1, 2, 0.001);
  EXPECT_EQ(tight.done, 4);
  fs::remove_all(dir_ / "one/e");
  ExpectSameTrees(dir_ / "one", dir_ / "tight");
}

TEST_F(BatchTest, InterruptedOrDamagedOutputsAreRedone) {
  ASSERT_EQ(Run("out").done, 4);
  // An interrupted run: a temporary folder (a's own folder is published
  // whole, so it stays as it was).
  fs::create_directory(dir_ / "out/.a.tmp-Xy12ab");
  WriteFile(dir_ / "out/.a.tmp-Xy12ab/latlong.exr", "half");
  fs::remove(dir_ / "out/a/latlong.exr");
  // A damaged output: b's lat-long is gone; c's cube is truncated.
  fs::remove(dir_ / "out/b/latlong.exr");
  fs::resize_file(dir_ / "out/c/cube_hcross.exr", 100);
  const BatchResult r = Run("out");
  EXPECT_EQ(Statuses(r), (std::map<std::string, std::string>{
                             {"a", "done"}, {"b", "done"}, {"c", "done"}, {"d", "skipped"}}));
  // A truncated report (its size is not recorded: it must parse).
  fs::resize_file(dir_ / "out/d/report.json", 10);
  EXPECT_EQ(Statuses(Run("out")),
            (std::map<std::string, std::string>{
                {"a", "skipped"}, {"b", "skipped"}, {"c", "skipped"}, {"d", "done"}}));
  EXPECT_FALSE(fs::exists(dir_ / "out/.a.tmp-Xy12ab"));
  EXPECT_TRUE(fs::exists(dir_ / "out/a/batch.json"));
  EXPECT_TRUE(fs::exists(dir_ / "out/b/latlong.exr"));
  EXPECT_GT(fs::file_size(dir_ / "out/c/cube_hcross.exr"), 100u);
  EXPECT_EQ(Run("out").skipped, 4);
}

TEST_F(BatchTest, BadBatchOptionsAreRejectedBeforeAnyWork) {
  const Manifest m = ReadManifest(manifest_);
  const auto captures = PrepareCaptures(m, app::ParseUnwrapFlags);
  BatchOptions o;
  o.out_dir = (dir_ / "out").string();
  o.jobs = 0;
  EXPECT_THROW(RunBatch(m, captures, o), InputError);
  o.jobs = 1;
  o.shard_index = 2;
  o.shard_count = 2;
  EXPECT_THROW(RunBatch(m, captures, o), InputError);
  o.shard_index = 0;
  std::ofstream(dir_ / "a_file") << "x";
  o.out_dir = (dir_ / "a_file/out").string();
  try {
    RunBatch(m, captures, o);
    ADD_FAILURE() << "accepted a folder under a file";
  } catch (const OutputError& e) {
    EXPECT_EQ(e.exit_status(), kExitOutputError);
    EXPECT_TRUE(std::string(e.what()).find("a_file is not a folder") != std::string::npos)
        << e.what();
  }
  EXPECT_FALSE(fs::exists(dir_ / "out"));
}

}  // namespace
}  // namespace mb
