#include "tests/cli_runner.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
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

// Starts the binary with stdout and stderr going to files in `dir`, or, with
// `pipes` (two pipe pairs, {read, write} each), to the pipes' write ends: a
// file size limit (RLIMIT_FSIZE) applies to every regular file the process
// writes, its captured stderr too, but not to pipes.
pid_t Spawn(const std::vector<std::string>& args, const RunOptions& options, const std::string& dir,
            const int (*pipes)[2] = nullptr) {
  const std::string out_path = dir + "/stdout", err_path = dir + "/stderr";
  const pid_t pid = fork();
  if (pid == 0) {
    const int out_fd =
        pipes ? pipes[0][1] : open(out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int err_fd =
        pipes ? pipes[1][1] : open(err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (pipes) {
      close(pipes[0][0]);
      close(pipes[1][0]);
    }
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
  int pipes[2][2];
  if (pipe(pipes[0]) != 0 || pipe(pipes[1]) != 0) {
    ADD_FAILURE() << "pipe: " << std::strerror(errno);
    return {};
  }
  const pid_t pid = Spawn(args, options, dir, pipes);
  close(pipes[0][1]);
  close(pipes[1][1]);
  // Both streams drained as they come (a full pipe would stall the child).
  std::string captured[2];
  pollfd fds[2] = {{pipes[0][0], POLLIN, 0}, {pipes[1][0], POLLIN, 0}};
  int open_streams = 2;
  char buffer[65536];
  while (open_streams > 0) {
    if (poll(fds, 2, -1) < 0) {
      if (errno == EINTR) continue;
      break;
    }
    for (int k = 0; k < 2; ++k) {
      if (fds[k].fd < 0 || fds[k].revents == 0) continue;
      const ssize_t n = read(fds[k].fd, buffer, sizeof buffer);
      if (n > 0) {
        captured[k].append(buffer, static_cast<size_t>(n));
      } else if (n == 0 || errno != EINTR) {
        close(fds[k].fd);
        fds[k].fd = -1;
        --open_streams;
      }
    }
  }
  int status = 0;
  waitpid(pid, &status, 0);
  RunResult result = Collect(status, dir);
  result.out = captured[0];
  result.err = captured[1];
  return result;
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
