// `mirrorball batch` as a user runs it: the table on stdout, the exit
// statuses, a bad manifest refused before any work, --shard and --quiet.
// The inputs are small renders (synth/) with their truth files as the
// calibration.

#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/file_util.h"
#include "synth/render.h"
#include "synth/scene.h"
#include "tests/cli_runner.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using ::mb::testing::FreshTempDir;
using ::mb::testing::RunMirrorball;

bool Contains(const std::string& haystack, const std::string& needle) {
  return haystack.find(needle) != std::string::npos;
}

class CliBatchTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = FreshTempDir("cli_batch");
    synth::Scene s;
    s.image = {160, 160};
    s.camera.fx_px = s.camera.fy_px = 320.0;
    s.camera.cx_px = s.camera.cy_px = 79.5;
    s.env.source = synth::EnvSource::kChecker;
    s.background.kind = synth::BackgroundKind::kConstant;
    s.render.supersample = 2;
    synth::WriteRender(s, synth::Render(s), (dir_ / "p.png").string());
    // CSV, with a quoted options field (it holds commas).
    Write("m.csv",
          "id,photos,calib,options\n"
          "one,p.png,p.json,\"latlong=64;cube=16;rotate=0,0,90\"\n"
          "two,p.png,p.json,latlong=32;no-cube;no-preview\n");
  }
  void Write(const std::string& name, const std::string& text) {
    std::ofstream(dir_ / name) << text;
  }
  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

  fs::path dir_;
};

TEST_F(CliBatchTest, RunsPrintsATableAndSkipsOnTheSecondRun) {
  const auto r = RunMirrorball({"batch", Path("m.csv"), "--out", Path("out"), "--jobs", "2"});
  EXPECT_EQ(r.exit_status, kExitOk) << r.err;
  EXPECT_TRUE(Contains(r.out, "one ")) << r.out;
  EXPECT_TRUE(Contains(r.out, "2 captures: 2 done, 0 skipped, 0 failed")) << r.out;
  EXPECT_TRUE(r.err.empty()) << r.err;  // stderr is not a terminal: no progress
  EXPECT_TRUE(fs::exists(dir_ / "out/one/latlong.exr"));
  EXPECT_TRUE(fs::exists(dir_ / "out/one/report.json"));
  EXPECT_TRUE(fs::exists(dir_ / "out/two/batch.json"));
  EXPECT_FALSE(fs::exists(dir_ / "out/two/cube.exr"));
  EXPECT_TRUE(fs::exists(dir_ / "out/batch_summary.json"));

  const auto again = RunMirrorball({"batch", Path("m.csv"), "--out", Path("out")});
  EXPECT_EQ(again.exit_status, kExitOk) << again.err;
  EXPECT_TRUE(Contains(again.out, "0 done, 2 skipped, 0 failed")) << again.out;
}

TEST_F(CliBatchTest, AFailedCaptureGivesStatusOneAndTheOthersAreDone) {
  Write("m.csv",
        "id,photos,calib,options\n"
        "one,p.png,p.json,latlong=64;cube=16\n"
        "gone,missing.png,p.json,latlong=64;cube=16\n");
  const auto r = RunMirrorball({"batch", Path("m.csv"), "--out", Path("out")});
  EXPECT_EQ(r.exit_status, kExitFailure);
  EXPECT_TRUE(Contains(r.out, "1 done, 0 skipped, 1 failed")) << r.out;
  EXPECT_TRUE(Contains(r.out, "missing.png")) << r.out;
  EXPECT_TRUE(Contains(r.err, "1 of 2 captures failed (gone)")) << r.err;
  EXPECT_TRUE(fs::exists(dir_ / "out/one/latlong.exr"));
  const auto summary =
      nlohmann::json::parse(ReadTextFile((dir_ / "out/batch_summary.json").string()));
  EXPECT_EQ(summary["captures"][1]["status"], "failed");

  // --quiet: no table, but the failure still on stderr.
  const auto quiet = RunMirrorball({"batch", Path("m.csv"), "--out", Path("out"), "--quiet"});
  EXPECT_EQ(quiet.exit_status, kExitFailure);
  EXPECT_TRUE(quiet.out.empty()) << quiet.out;
  EXPECT_TRUE(Contains(quiet.err, "gone: ")) << quiet.err;
}

TEST_F(CliBatchTest, ABadManifestIsRefusedBeforeAnyWork) {
  Write("bad.csv",
        "id,photos,calib,options\n"
        "one,p.png,p.json,latlong=64\n"
        "two,p.png,p.json,latlong=64;frobnicate=3\n");
  const auto r = RunMirrorball({"batch", Path("bad.csv"), "--out", Path("out")});
  EXPECT_EQ(r.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(r.err, "bad.csv:3: capture 'two'")) << r.err;
  EXPECT_TRUE(Contains(r.err, "frobnicate")) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "out"));

  const auto missing = RunMirrorball({"batch", Path("nope.jsonl"), "--out", Path("out")});
  EXPECT_EQ(missing.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(missing.err, "nope.jsonl")) << missing.err;
}

TEST_F(CliBatchTest, ShardsWriteTheirOwnSummaries) {
  for (const char* shard : {"0/2", "1/2"}) {
    const auto r =
        RunMirrorball({"batch", Path("m.csv"), "--out", Path("out"), "--shard", shard, "--quiet"});
    EXPECT_EQ(r.exit_status, kExitOk) << r.err;
  }
  EXPECT_TRUE(fs::exists(dir_ / "out/batch_summary.shard-0-of-2.json"));
  EXPECT_TRUE(fs::exists(dir_ / "out/batch_summary.shard-1-of-2.json"));
  EXPECT_FALSE(fs::exists(dir_ / "out/batch_summary.json"));
  EXPECT_TRUE(fs::exists(dir_ / "out/one/batch.json"));
  EXPECT_TRUE(fs::exists(dir_ / "out/two/batch.json"));

  // (ParseShard's cases are in batch_test.)
  const auto bad = RunMirrorball({"batch", Path("m.csv"), "--out", Path("out"), "--shard", "2/2"});
  EXPECT_EQ(bad.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(bad.err, "--shard must be I/N")) << bad.err;
}

TEST(CliBatchHelpTest, HelpListsTheOptions) {
  const auto r = RunMirrorball({"batch", "--help"});
  EXPECT_EQ(r.exit_status, 0);
  for (const char* flag : {"--shard", "--jobs", "--memory-budget-mb", "--quiet", "--out"}) {
    EXPECT_TRUE(Contains(r.out, flag)) << flag << "\n" << r.out;
  }
}

}  // namespace
}  // namespace mb
