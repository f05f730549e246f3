#pragma once
// Scratch folders for tests: made fresh, removed when the test passes, kept
// for inspection when it fails, so that test runs do not fill TempDir.

#include <ostream>
#include <string>
#include <vector>

namespace mb::testing {

// A fresh, empty folder under TempDir for the running test (or test suite,
// when made in SetUpTestSuite). It is removed when that test or suite ends
// without a failure, and kept, its path printed, when it fails.
std::string FreshTempDir(const std::string& name);

// The folders made for one test or suite, removed when it ends (FreshTempDir
// keeps one for each test, one for each suite and one for the whole run).
class ScratchDirs {
 public:
  void Add(const std::string& dir);
  // Removes the folders if `failed` is false, else names them on `log`;
  // forgets them either way.
  void Finish(bool failed, std::ostream& log);
  bool empty() const { return dirs_.empty(); }

 private:
  std::vector<std::string> dirs_;
};

}  // namespace mb::testing
