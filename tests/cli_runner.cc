#include "tests/cli_runner.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

namespace mb::testing {

std::string MirrorballPath() { return std::string(MB_BINARY_DIR) + "/mirrorball"; }

namespace {

std::string Slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream os;
  os << in.rdbuf();
  return os.str();
}

pid_t Spawn(const std::vector<std::string>& args, const RunOptions& options,
            const std::string& dir) {
  const std::string out_path = dir + "/stdout", err_path = dir + "/stderr";
  const pid_t pid = fork();
  if (pid == 0) {
    const int out_fd = open(out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int err_fd = open(err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int null_fd = open("/dev/null", O_RDONLY);
    dup2(out_fd, 1);
    dup2(err_fd, 2);
    dup2(null_fd, 0);
    for (const std::string& e : options.env) putenv(strdup(e.c_str()));
    if (options.file_size_limit_bytes >= 0) {
      const rlimit limit{static_cast<rlim_t>(options.file_size_limit_bytes),
                         static_cast<rlim_t>(options.file_size_limit_bytes)};
      setrlimit(RLIMIT_FSIZE, &limit);
    }
    if (options.as_nobody_if_root && geteuid() == 0) {
      constexpr uid_t kNobody = 65534;
      if (setgid(kNobody) != 0 || setuid(kNobody) != 0) _exit(126);
    }
    // The test runner may have blocked or ignored signals; the child starts clean.
    sigset_t none;
    sigemptyset(&none);
    sigprocmask(SIG_SETMASK, &none, nullptr);
    for (int s : {SIGINT, SIGTERM, SIGXFSZ}) signal(s, SIG_DFL);
    std::vector<std::string> argv_s = {MirrorballPath()};
    argv_s.insert(argv_s.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (auto& s : argv_s) argv.push_back(s.data());
    argv.push_back(nullptr);
    execv(argv[0], argv.data());
    _exit(127);
  }
  return pid;
}

RunResult Collect(int status, const std::string& dir) {
  RunResult result;
  if (WIFEXITED(status)) {
    result.exit_status = WEXITSTATUS(status);
  } else if (WIFSIGNALED(status)) {
    result.term_signal = WTERMSIG(status);
    result.exit_status = 128 + result.term_signal;
  }
  result.out = Slurp(dir + "/stdout");
  result.err = Slurp(dir + "/stderr");
  std::filesystem::remove_all(dir);
  return result;
}

}  // namespace

RunResult RunMirrorball(const std::vector<std::string>& args, const RunOptions& options) {
  const std::string dir = FreshTempDir("run_capture");
  const pid_t pid = Spawn(args, options, dir);
  int status = 0;
  waitpid(pid, &status, 0);
  return Collect(status, dir);
}

RunningMirrorball::RunningMirrorball(const std::vector<std::string>& args,
                                     const RunOptions& options)
    : dir_(FreshTempDir("run_background")) {
  pid_ = Spawn(args, options, dir_);
}

RunningMirrorball::~RunningMirrorball() {
  if (!reaped_ && pid_ > 0) {
    kill(pid_, SIGKILL);
    waitpid(pid_, &status_, 0);
  }
  std::error_code ec;
  std::filesystem::remove_all(dir_, ec);
}

bool RunningMirrorball::Finished() {
  if (reaped_) return true;
  reaped_ = waitpid(pid_, &status_, WNOHANG) == pid_;
  return reaped_;
}

RunResult RunningMirrorball::Wait() {
  if (!reaped_) {
    waitpid(pid_, &status_, 0);
    reaped_ = true;
  }
  return Collect(status_, dir_);
}

}  // namespace mb::testing
