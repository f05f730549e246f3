// The command line as a user meets it: help, version, errors and exit statuses.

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

}  // namespace
}  // namespace mb
