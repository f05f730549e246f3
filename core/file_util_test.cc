#include "core/file_util.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include <gtest/gtest.h>

#include "core/error.h"
#include "tests/scratch_dir.h"

namespace mb {
namespace {

namespace fs = std::filesystem;

class FileUtilTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = ::mb::testing::FreshTempDir("file_util"); }
  std::string Path(const std::string& name) const { return dir_ + "/" + name; }
  std::set<std::string> Files() const {
    std::set<std::string> out;
    for (const auto& e : fs::directory_iterator(dir_)) out.insert(e.path().filename().string());
    return out;
  }
  static std::string Read(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    std::ostringstream os;
    os << in.rdbuf();
    return os.str();
  }
  std::string dir_;
};

TEST_F(FileUtilTest, WithoutATransactionEachFileAppearsWhenComplete) {
  WriteTextFileAtomic(Path("a.json"), "{}\n");
  EXPECT_EQ(Files(), (std::set<std::string>{"a.json"}));
  EXPECT_EQ(Read(Path("a.json")), "{}\n");
}

TEST_F(FileUtilTest, ATransactionRenamesEverythingOnCommitOnly) {
  {
    OutputTransaction tx;
    WriteTextFileAtomic(Path("a.json"), "a");
    WriteTextFileAtomic(Path("b.json"), "b");
    EXPECT_EQ(tx.staged(), (std::vector<std::string>{Path("a.json"), Path("b.json")}));
    for (const std::string& f : Files()) EXPECT_EQ(f[0], '.') << f << " visible before commit";
    tx.Commit();
    EXPECT_TRUE(tx.staged().empty());
  }
  EXPECT_EQ(Files(), (std::set<std::string>{"a.json", "b.json"}));
  EXPECT_EQ(Read(Path("b.json")), "b");
}

TEST_F(FileUtilTest, AnUncommittedTransactionLeavesNothingAndKeepsOldFiles) {
  WriteTextFileAtomic(Path("a.json"), "old");
  {
    OutputTransaction tx;
    WriteTextFileAtomic(Path("a.json"), "new");
    WriteTextFileAtomic(Path("b.json"), "b");
  }  // e.g. an exception unwinding through the job
  EXPECT_EQ(Files(), (std::set<std::string>{"a.json"}));
  EXPECT_EQ(Read(Path("a.json")), "old");
}

TEST_F(FileUtilTest, OutputFoldersAreMadeAndRemovedIfTheTransactionFails) {
  const std::string deep = Path("a/b/c");
  {
    OutputTransaction tx;
    const std::vector<std::string> made = MakeOutputFolder(deep);
    EXPECT_EQ(made.size(), 3u);
    EXPECT_TRUE(fs::is_directory(deep));
    WriteTextFileAtomic(deep + "/x.json", "x");
  }  // not committed
  EXPECT_FALSE(fs::exists(Path("a")));
  {
    OutputTransaction tx;
    MakeOutputFolder(deep);
    WriteTextFileAtomic(deep + "/x.json", "x");
    tx.Commit();
  }
  EXPECT_EQ(Read(deep + "/x.json"), "x");
  // An existing folder is not made again, and not removed by a failure.
  {
    OutputTransaction tx;
    EXPECT_TRUE(MakeOutputFolder(deep).empty());
    EXPECT_EQ(MakeOutputFolder(Path("a/d")), (std::vector<std::string>{Path("a/d")}));
  }
  EXPECT_TRUE(fs::is_directory(deep));
  EXPECT_FALSE(fs::exists(Path("a/d")));
  // A made folder that holds something else by then stays.
  {
    OutputTransaction tx;
    MakeOutputFolder(Path("e"));
    std::ofstream(Path("e/someone_elses")) << "y";
  }
  EXPECT_TRUE(fs::exists(Path("e/someone_elses")));
  // A file in the way is named.
  std::ofstream(Path("file")) << "z";
  try {
    MakeOutputFolder(Path("file/maps"));
    ADD_FAILURE() << "no error";
  } catch (const OutputError& e) {
    EXPECT_NE(std::string(e.what()).find(Path("file") + " is not a folder"), std::string::npos)
        << e.what();
    EXPECT_EQ(e.exit_status(), kExitOutputError);
  }
}

TEST_F(FileUtilTest, WritingTheSameOutputTwiceKeepsTheLast) {
  OutputTransaction tx;
  WriteTextFileAtomic(Path("a.json"), "first");
  WriteTextFileAtomic(Path("a.json"), "second");
  tx.Commit();
  EXPECT_EQ(Files(), (std::set<std::string>{"a.json"}));
  EXPECT_EQ(Read(Path("a.json")), "second");
}

TEST_F(FileUtilTest, NestedTransactionsCommitTheirOwnFiles) {
  OutputTransaction outer;
  WriteTextFileAtomic(Path("outer.json"), "o");
  {
    OutputTransaction inner;
    WriteTextFileAtomic(Path("inner.json"), "i");
    inner.Commit();
  }
  EXPECT_TRUE(fs::exists(Path("inner.json")));
  EXPECT_FALSE(fs::exists(Path("outer.json")));
  EXPECT_EQ(outer.staged(), (std::vector<std::string>{Path("outer.json")}));
}

TEST_F(FileUtilTest, InputsOfTheTransactionAreNeverOverwritten) {
  WriteTextFileAtomic(Path("in.json"), "input");
  fs::create_symlink(Path("in.json"), Path("link.json"));
  OutputTransaction tx;
  EXPECT_EQ(ReadTextFile(Path("link.json")), "input");  // read through the link
  for (const char* name : {"in.json", "link.json"}) {
    try {
      WriteTextFileAtomic(Path(name), "output");
      ADD_FAILURE() << name << " was overwritten";
    } catch (const OutputError& e) {
      EXPECT_EQ(e.exit_status(), kExitOutputError);
      EXPECT_NE(std::string(e.what()).find(Path(name)), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("overwrite"), std::string::npos) << e.what();
    }
  }
  EXPECT_EQ(Read(Path("in.json")), "input");
  WriteTextFileAtomic(Path("other.json"), "fine");  // other outputs are fine
  tx.Commit();
  EXPECT_EQ(Read(Path("other.json")), "fine");
}

TEST_F(FileUtilTest, OutputChecksNameTheFileAndTheProblem) {
  std::ofstream(Path("plain")) << "x";
  fs::create_directory(Path("folder"));
  const std::vector<std::pair<std::string, std::string>> cases = {
      {Path("missing/a.json"), "does not exist"},
      {Path("plain/a.json"), "is not a folder"},
      {Path("folder"), "it is a folder"}};
  for (const auto& [path, problem] : cases) {
    try {
      WriteTextFileAtomic(path, "x");
      ADD_FAILURE() << path;
    } catch (const OutputError& e) {
      EXPECT_EQ(e.exit_status(), kExitOutputError);
      EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(problem), std::string::npos) << e.what();
    }
  }
  EXPECT_EQ(Files(), (std::set<std::string>{"plain", "folder"}));
}

TEST_F(FileUtilTest, TempNamesAreHiddenFreshAndBesideTheDestination) {
  const std::string a = MakeTempPath(Path("map.exr")), b = MakeTempPath(Path("map.exr"));
  EXPECT_NE(a, b);
  EXPECT_EQ(fs::path(a).parent_path(), fs::path(dir_));
  EXPECT_EQ(fs::path(a).filename().string()[0], '.');
  EXPECT_EQ(fs::path(a).extension(), ".exr");  // image libraries pick the format from it
}

TEST_F(FileUtilTest, AnInterruptRemovesRegisteredTemporaries) {
  const std::string temp = Path(".x.tmp"), kept = Path("kept");
  std::ofstream(kept) << "done";
  const pid_t pid = fork();
  if (pid == 0) {
    InstallInterruptCleanup();
    RegisterTempFile(temp);
    std::ofstream(temp) << "half";
    RegisterTempFile(Path(".never_created.tmp"));  // unlinking it is harmless
    raise(SIGINT);
    _exit(0);  // not reached
  }
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status)) << "killed by signal " << WTERMSIG(status);
  EXPECT_EQ(WEXITSTATUS(status), 128 + SIGINT);
  EXPECT_EQ(Files(), (std::set<std::string>{"kept"}));
}

TEST_F(FileUtilTest, UnregisteredTemporariesAreLeftAlone) {
  const pid_t pid = fork();
  if (pid == 0) {
    InstallInterruptCleanup();
    RegisterTempFile(Path("finished"));
    std::ofstream(Path("finished")) << "complete";
    UnregisterTempFile(Path("finished"));  // renamed into place, say
    raise(SIGTERM);
    _exit(0);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 128 + SIGTERM);
  EXPECT_EQ(Files(), (std::set<std::string>{"finished"}));
}

}  // namespace
}  // namespace mb
