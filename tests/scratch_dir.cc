#include "tests/scratch_dir.h"

#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <iostream>

#include <gtest/gtest.h>

namespace mb::testing {

void ScratchDirs::Add(const std::string& dir) {
  if (std::find(dirs_.begin(), dirs_.end(), dir) == dirs_.end()) dirs_.push_back(dir);
}

void ScratchDirs::Finish(bool failed, std::ostream& log) {
  for (const std::string& dir : dirs_) {
    std::error_code ec;
    if (!std::filesystem::exists(dir, ec)) continue;
    if (failed) {
      log << "kept for inspection: " << dir << "\n";
    } else {
      std::filesystem::remove_all(dir, ec);
      if (ec) log << "could not remove " << dir << ": " << ec.message() << "\n";
    }
  }
  dirs_.clear();
}

namespace {

// Ends the ScratchDirs of each test, suite and run (googletest calls it after
// the test's own TearDown, so the test's files are closed by then).
class ScratchDirListener : public ::testing::EmptyTestEventListener {
 public:
  ScratchDirs test, suite, run;

 private:
  void OnTestEnd(const ::testing::TestInfo& info) override {
    test.Finish(info.result()->Failed(), std::cerr);
  }
  void OnTestSuiteEnd(const ::testing::TestSuite& s) override {
    suite.Finish(s.Failed(), std::cerr);
  }
  void OnTestProgramEnd(const ::testing::UnitTest& unit) override {
    run.Finish(unit.Failed(), std::cerr);
  }
};

ScratchDirListener& Listener() {
  // Owned by googletest once appended.
  static ScratchDirListener* listener = [] {
    auto* l = new ScratchDirListener;
    ::testing::UnitTest::GetInstance()->listeners().Append(l);
    return l;
  }();
  return *listener;
}

}  // namespace

std::string FreshTempDir(const std::string& name) {
  const ::testing::UnitTest* unit = ::testing::UnitTest::GetInstance();
  const ::testing::TestInfo* info = unit->current_test_info();
  const ::testing::TestSuite* suite = unit->current_test_suite();
  std::string owner = info    ? std::string(info->test_suite_name()) + "." + info->name()
                      : suite ? std::string(suite->name())
                              : "global";
  for (char& c : owner)
    if (c == '/') c = '_';
  const std::filesystem::path dir = std::filesystem::path(::testing::TempDir()) /
                                    ("mb_" + owner + "_" + name + "_" + std::to_string(getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  ScratchDirListener& listener = Listener();
  (info ? listener.test : suite ? listener.suite : listener.run).Add(dir.string());
  return dir.string();
}

}  // namespace mb::testing
