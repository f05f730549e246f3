// Replays the kept fuzz corpus (fuzz/corpus/<target>/) and every input that
// once crashed a target (fuzz/regressions/<target>/) through the fuzz
// targets, in the normal build: a regression fails (or crashes) this test.

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "fuzz/fuzz_targets.h"

namespace mb::fuzz {
namespace {

namespace fs = std::filesystem;

// Every file in fuzz/corpus/<target> and fuzz/regressions/<target>.
std::vector<fs::path> Inputs(const std::string& target) {
  std::vector<fs::path> files;
  for (const char* kind : {"corpus", "regressions"}) {
    const fs::path dir = fs::path(MB_FUZZ_DIR) / kind / target;
    if (!fs::is_directory(dir)) continue;
    for (const auto& e : fs::directory_iterator(dir)) {
      if (e.is_regular_file() && e.path().filename() != "README.md") files.push_back(e.path());
    }
  }
  return files;
}

void Replay(const std::string& target, int (*function)(const std::uint8_t*, std::size_t)) {
  const std::vector<fs::path> files = Inputs(target);
  ASSERT_FALSE(files.empty()) << "no corpus for " << target;
  for (const fs::path& file : files) {
    SCOPED_TRACE(file.string());
    std::ifstream in(file, std::ios::binary);
    const std::vector<char> bytes((std::istreambuf_iterator<char>(in)),
                                  std::istreambuf_iterator<char>());
    EXPECT_EQ(function(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size()), 0);
  }
}

TEST(FuzzReplayTest, ImageDetect) { Replay("image_detect", FuzzImageDetect); }
TEST(FuzzReplayTest, Json) { Replay("json", FuzzJson); }
TEST(FuzzReplayTest, Geometry) { Replay("geometry", FuzzGeometry); }

}  // namespace
}  // namespace mb::fuzz
