// `mirrorball detect` as a user runs it: options, the JSON fields the issue
// lists, and the exit status when there is no ball (core/error.h).

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/image_io.h"
#include "tests/cli_runner.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using testing::FreshTempDir;
using testing::RunMirrorball;

const std::string kLamp = (fs::path(MB_TEST_DATA_DIR) / "photos" / "lamp.jpg").string();

nlohmann::json ReadJson(const std::string& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in);
}

TEST(DetectCliTest, WritesTheFieldsOfTheIssue) {
  const std::string dir = FreshTempDir("detect_cli_fields");
  const std::string json = dir + "/ball.json";
  const auto r = RunMirrorball({"detect", kLamp, "--json", json, "--max-balls", "1", "-q"});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  const nlohmann::json j = ReadJson(json);
  ASSERT_EQ(j["balls"].size(), 1u);
  const auto& b = j["balls"][0];
  EXPECT_EQ(b["ellipse"]["center"].size(), 2u);
  EXPECT_EQ(b["ellipse"]["axes"].size(), 2u);
  EXPECT_GE(b["ellipse"]["axes"][0].get<double>(), b["ellipse"]["axes"][1].get<double>());
  for (const char* key : {"angle_deg"}) EXPECT_TRUE(b["ellipse"].contains(key)) << key;
  for (const char* key : {"rms_px", "visible_fraction", "confidence", "circle", "edge_points_px",
                          "rejected_points_px", "num_edge_points", "num_rejected_points"}) {
    EXPECT_TRUE(b.contains(key)) << key;
  }
  EXPECT_EQ(b["edge_points_px"].size(), b["num_edge_points"].get<size_t>());
}

TEST(DetectCliTest, HintAndRegionSelectTheBall) {
  const std::string dir = FreshTempDir("detect_cli_hint");
  // The lamp's ball: centre near (385, 383), radius about 358 (768 px photo).
  const std::string hinted = dir + "/hint.json";
  auto r = RunMirrorball({"detect", kLamp, "--hint", "380,380,340", "--json", hinted, "-q"});
  ASSERT_EQ(r.exit_status, 0) << r.err;
  const auto c = ReadJson(hinted)["balls"][0]["ellipse"]["center"];
  EXPECT_NEAR(c[0].get<double>(), 385.0, 5.0);
  EXPECT_NEAR(c[1].get<double>(), 383.0, 5.0);
  r = RunMirrorball({"detect", kLamp, "--region", "300,300,160,160", "-q"});
  EXPECT_EQ(r.exit_status, 0) << r.err;
  // A region in a corner, where no ball is centred: no ball.
  const std::string none = dir + "/none.json";
  r = RunMirrorball({"detect", kLamp, "--region", "0,0,40,40", "--json", none, "-q"});
  EXPECT_EQ(r.exit_status, kExitNoBall) << r.err;
  EXPECT_FALSE(fs::exists(none));
}

TEST(DetectCliTest, NoBallIsADistinctExitStatusAndWritesNothing) {
  const std::string dir = FreshTempDir("detect_cli_none");
  const std::string photo = dir + "/flat.png";
  Image flat(200, 150, 3, Encoding::kLinear);
  for (float& v : flat.pixels) v = 0.4f;
  WriteImage(photo, flat, WriteOptions{});
  const std::string json = dir + "/out.json";
  const auto r = RunMirrorball({"detect", photo, "--json", json});
  EXPECT_EQ(r.exit_status, kExitNoBall);
  EXPECT_NE(r.err.find("no mirror ball found"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("flat.png"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(json));
}

TEST(DetectCliTest, BadOptionsAreRejected) {
  const auto r = RunMirrorball({"detect", kLamp, "--max-balls", "0"});
  EXPECT_NE(r.exit_status, 0);
  EXPECT_NE(r.err.find("max_balls"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace mb
