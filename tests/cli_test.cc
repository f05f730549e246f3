// The command line as a user meets it: help, version, errors and exit statuses.

#include <filesystem>
#include <fstream>
#include <sstream>

#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfInputFile.h>
#include <gtest/gtest.h>

#include "core/error.h"
#include "tests/cli_runner.h"

namespace mb {
namespace {

using ::mb::testing::RunMirrorball;

bool Contains(const std::string& haystack, const std::string& needle) {
  return haystack.find(needle) != std::string::npos;
}

TEST(CliTest, HelpGoesToStdoutWithStatusZero) {
  const auto r = RunMirrorball({"--help"});
  EXPECT_EQ(r.exit_status, 0);
  EXPECT_TRUE(Contains(r.out, "mirrorball")) << r.out;
  EXPECT_TRUE(Contains(r.out, "convert")) << r.out;
  EXPECT_TRUE(r.err.empty()) << r.err;
}

TEST(CliTest, SubcommandHelp) {
  const auto r = RunMirrorball({"convert", "--help"});
  EXPECT_EQ(r.exit_status, 0);
  EXPECT_TRUE(Contains(r.out, "--latlong")) << r.out;
}

TEST(CliTest, VersionPrintsTheVersion) {
  const auto r = RunMirrorball({"--version"});
  EXPECT_EQ(r.exit_status, 0);
  EXPECT_TRUE(Contains(r.out, "mirrorball 0.")) << r.out;
}

TEST(CliTest, UnknownCommandIsAUsageError) {
  const auto r = RunMirrorball({"frobnicate"});
  EXPECT_EQ(r.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(r.err, "frobnicate")) << r.err;
  EXPECT_TRUE(r.out.empty());
}

TEST(CliTest, BadFlagIsAUsageError) {
  const auto r = RunMirrorball({"convert", "--no-such-flag"});
  EXPECT_EQ(r.exit_status, kExitUsage);
  EXPECT_TRUE(Contains(r.err, "--no-such-flag")) << r.err;
}

TEST(CliTest, NoCommandIsAUsageError) {
  const auto r = RunMirrorball({});
  EXPECT_EQ(r.exit_status, kExitUsage);
  EXPECT_FALSE(r.err.empty());
}

// --compression picks the OpenEXR compression of every EXR a command writes;
// a name OpenEXR does not have is a usage error naming the option, before any
// work, and nothing is written.
TEST(CliTest, CompressionIsChosenOrRefused) {
  const std::string dir = ::mb::testing::FreshTempDir("cli_compression");
  const std::string env = std::string(MB_TEST_DATA_DIR) + "/hdri/studio.exr";
  const auto zip = RunMirrorball(
      {"convert", env, "--out", dir + "/zip", "--cube", "16", "--compression", "zip"});
  ASSERT_EQ(zip.exit_status, 0) << zip.err;
  EXPECT_EQ(Imf::InputFile((dir + "/zip/cube.exr").c_str()).header().compression(),
            Imf::ZIP_COMPRESSION);
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{"convert", env, "--out", dir + "/bad", "--cube", "16"},
        std::vector<std::string>{"unwrap", env, "--out", dir + "/bad"},
        std::vector<std::string>{"merge", env, "--out", dir + "/bad.exr"}}) {
    std::vector<std::string> bad = args;
    bad.insert(bad.end(), {"--compression", "zip9"});
    const auto r = RunMirrorball(bad);
    EXPECT_EQ(r.exit_status, kExitUsage) << args[0] << ": " << r.err;
    EXPECT_TRUE(Contains(r.err, "--compression")) << r.err;
    EXPECT_TRUE(Contains(r.err, "zip9")) << r.err;
  }
  EXPECT_FALSE(std::filesystem::exists(dir + "/bad"));
  EXPECT_FALSE(std::filesystem::exists(dir + "/bad.exr"));
}

// The smallest maps are refused or made, never an internal check failure:
// a lat-long of width 2 would be 1 px high.
TEST(CliTest, TheSmallestMapSizes) {
  const std::string dir = ::mb::testing::FreshTempDir("cli_small_maps");
  const std::string env = std::string(MB_TEST_DATA_DIR) + "/hdri/studio.exr";
  const auto two = RunMirrorball({"convert", env, "--out", dir + "/two", "--latlong", "2"});
  EXPECT_EQ(two.exit_status, kExitUsage) << two.err;
  EXPECT_TRUE(Contains(two.err, "--latlong must be between 4 and")) << two.err;
  EXPECT_FALSE(std::filesystem::exists(dir + "/two"));
  const auto four = RunMirrorball({"convert", env, "--out", dir + "/four", "--latlong", "4",
                                   "--cube", "2", "--angular", "2", "--spheremap", "2", "-q"});
  EXPECT_EQ(four.exit_status, 0) << four.err;
  EXPECT_EQ(four.out, "");  // -q: no list of the files written
  EXPECT_TRUE(std::filesystem::exists(dir + "/four/latlong.exr"));
}

// The folders the tests make (FreshTempDir) do not pile up in TempDir.
TEST(ScratchDirsTest, RemovedWhenTheTestPassesKeptAndNamedWhenItFails) {
  namespace fs = std::filesystem;
  const std::string passed = testing::FreshTempDir("scratch_passed");
  const std::string failed = testing::FreshTempDir("scratch_failed");
  ASSERT_TRUE(fs::is_directory(passed) && fs::is_empty(passed));
  fs::create_directories(passed + "/sub");
  std::ofstream(passed + "/sub/file.txt") << "x";
  std::ofstream(failed + "/file.txt") << "x";

  testing::ScratchDirs pass, fail;
  pass.Add(passed);
  fail.Add(failed);
  std::ostringstream pass_log, fail_log;
  pass.Finish(/*failed=*/false, pass_log);
  fail.Finish(/*failed=*/true, fail_log);
  EXPECT_FALSE(fs::exists(passed));
  EXPECT_TRUE(pass_log.str().empty()) << pass_log.str();
  EXPECT_TRUE(fs::exists(failed + "/file.txt"));
  EXPECT_TRUE(Contains(fail_log.str(), failed)) << fail_log.str();
  EXPECT_TRUE(pass.empty() && fail.empty());

  // A fresh folder of the same name is emptied again.
  EXPECT_EQ(testing::FreshTempDir("scratch_failed"), failed);
  EXPECT_TRUE(fs::is_empty(failed));
}

}  // namespace
}  // namespace mb
