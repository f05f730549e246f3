#include "core/file_util.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <regex>
#include <sstream>

#include "core/check.h"
#include "core/error.h"

namespace mb {
namespace {

namespace fs = std::filesystem;

// --- The registry of temporaries, readable from a signal handler -----------
//
// A singly linked list that only grows; nodes are reused. A node's path is
// written while its state is kWriting and only read (by the handler) while it
// is kLive, so the handler never sees a half-written path. Everything the
// handler touches is a lock-free atomic or a plain char array; it calls only
// unlink() and _exit(), which are async-signal-safe.
constexpr size_t kMaxTrackedPath = 4096;
enum NodeState : int { kFree = 0, kWriting = 1, kLive = 2 };
struct TempNode {
  std::atomic<int> state{kFree};
  bool folder = false;  // a folder this process made (removed only if empty)
  char path[kMaxTrackedPath];
  TempNode* next = nullptr;
};
std::atomic<TempNode*> g_temp_head{nullptr};
static_assert(std::atomic<int>::is_always_lock_free, "the signal handler needs lock-free atomics");

// The deepest nesting of folders made by one MakeOutputFolder that an
// interrupt removes (each round removes the innermost empty ones).
constexpr int kMaxFolderRounds = 32;

extern "C" void RemoveTempsAndExit(int signal_number) {
  for (TempNode* n = g_temp_head.load(std::memory_order_acquire); n; n = n->next) {
    if (n->state.load(std::memory_order_acquire) == kLive && !n->folder) ::unlink(n->path);
  }
  // Then the folders made for the outputs, if nothing else is in them.
  for (int round = 0; round < kMaxFolderRounds; ++round) {
    for (TempNode* n = g_temp_head.load(std::memory_order_acquire); n; n = n->next) {
      if (n->state.load(std::memory_order_acquire) == kLive && n->folder) ::rmdir(n->path);
    }
  }
  ::_exit(128 + signal_number);
}

std::atomic<unsigned> g_temp_counter{0};

// Test hook (see the header): bytes of outputs finished so far, and the budget.
std::atomic<std::int64_t> g_bytes_written{0};
std::int64_t WriteBudgetBytes() {
  static const std::int64_t budget = [] {
    const char* v = std::getenv("MB_TEST_FAIL_WRITE_AFTER_BYTES");
    if (!v || !*v) return std::int64_t{-1};
    char* end = nullptr;
    const long long n = std::strtoll(v, &end, 10);
    return (end && *end == '\0' && n >= 0) ? static_cast<std::int64_t>(n) : std::int64_t{-1};
  }();
  return budget;
}

thread_local OutputTransaction* t_current = nullptr;

bool StatFile(const std::string& path, std::uint64_t* device, std::uint64_t* inode) {
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) return false;
  *device = static_cast<std::uint64_t>(st.st_dev);
  *inode = static_cast<std::uint64_t>(st.st_ino);
  return true;
}

[[noreturn]] void ThrowOutputError(const std::string& dest, const std::string& why) {
  throw OutputError(dest + ": cannot write: " + why);
}

void RenameOrThrow(const std::string& temp, const std::string& dest) {
  if (std::rename(temp.c_str(), dest.c_str()) != 0) {
    const std::string why = std::strerror(errno);
    DiscardTempFile(temp);
    ThrowOutputError(dest, why);
  }
  UnregisterTempFile(temp);
}

// Blocks the interrupt signals on this thread while it lives.
class BlockInterrupts {
 public:
  BlockInterrupts() {
    sigset_t set;
    sigemptyset(&set);
    for (int s : {SIGINT, SIGTERM, SIGHUP}) sigaddset(&set, s);
    pthread_sigmask(SIG_BLOCK, &set, &old_);
  }
  ~BlockInterrupts() { pthread_sigmask(SIG_SETMASK, &old_, nullptr); }

 private:
  sigset_t old_;
};

}  // namespace

// --- Temporaries -----------------------------------------------------------

namespace {

void RegisterTemp(const std::string& path, bool folder) {
  if (path.size() >= kMaxTrackedPath) return;
  TempNode* node = nullptr;
  for (TempNode* n = g_temp_head.load(std::memory_order_acquire); n; n = n->next) {
    int expected = kFree;
    if (n->state.compare_exchange_strong(expected, kWriting, std::memory_order_acq_rel)) {
      node = n;
      break;
    }
  }
  const bool fresh = node == nullptr;
  if (fresh) {
    node = new TempNode;  // never freed: nodes are reused, and the handler may read them
    node->state.store(kWriting, std::memory_order_relaxed);
  }
  std::memcpy(node->path, path.c_str(), path.size() + 1);
  node->folder = folder;
  node->state.store(kLive, std::memory_order_release);
  if (fresh) {
    TempNode* head = g_temp_head.load(std::memory_order_acquire);
    do {
      node->next = head;
    } while (!g_temp_head.compare_exchange_weak(head, node, std::memory_order_acq_rel));
  }
}

}  // namespace

void RegisterTempFile(const std::string& path) { RegisterTemp(path, false); }

void UnregisterTempFile(const std::string& path) {
  for (TempNode* n = g_temp_head.load(std::memory_order_acquire); n; n = n->next) {
    if (n->state.load(std::memory_order_acquire) == kLive && path == n->path) {
      int expected = kLive;
      if (n->state.compare_exchange_strong(expected, kFree, std::memory_order_acq_rel)) return;
    }
  }
}

void DiscardTempFile(const std::string& path) {
  std::error_code ec;
  fs::remove(path, ec);
  UnregisterTempFile(path);
}

void InstallInterruptCleanup() {
  static std::once_flag once;
  std::call_once(once, [] {
    struct sigaction sa;
    std::memset(&sa, 0, sizeof(sa));
    sa.sa_handler = RemoveTempsAndExit;
    sigemptyset(&sa.sa_mask);
    for (int s : {SIGINT, SIGTERM, SIGHUP}) sigaddset(&sa.sa_mask, s);
    for (int s : {SIGINT, SIGTERM, SIGHUP}) sigaction(s, &sa, nullptr);
    // Beyond a file size limit (ulimit -f) a write should fail (EFBIG) and be
    // cleaned up like any failed write, not kill the process.
    std::signal(SIGXFSZ, SIG_IGN);
  });
}

void CheckOutputPath(const std::string& dest_path) {
  const fs::path dest(dest_path);
  const fs::path dir = dest.has_parent_path() ? dest.parent_path() : fs::path(".");
  std::error_code ec;
  if (!fs::exists(dir, ec))
    ThrowOutputError(dest_path, "folder " + dir.string() + " does not exist");
  if (!fs::is_directory(dir, ec)) ThrowOutputError(dest_path, dir.string() + " is not a folder");
  if (::access(dir.c_str(), W_OK) != 0) {
    ThrowOutputError(dest_path, "folder " + dir.string() + " is not writable");
  }
  if (fs::is_directory(dest, ec)) ThrowOutputError(dest_path, "it is a folder");
  if (IsInputFile(dest_path)) {
    throw OutputError(dest_path + ": refusing to overwrite an input of this command");
  }
}

std::string MakeTempPath(const std::string& dest_path) {
  CheckOutputPath(dest_path);
  const fs::path dest(dest_path);
  const fs::path dir = dest.has_parent_path() ? dest.parent_path() : fs::path(".");
  const unsigned n = g_temp_counter.fetch_add(1);
  return (dir / ("." + dest.stem().string() + ".tmp" + std::to_string(::getpid()) + "-" +
                 std::to_string(n) + dest.extension().string()))
      .string();
}

void FinishTempFile(const std::string& temp, const std::string& dest) {
  const std::int64_t budget = WriteBudgetBytes();
  if (budget >= 0) {
    std::error_code ec;
    const auto size = static_cast<std::int64_t>(fs::file_size(temp, ec));
    if (g_bytes_written.fetch_add(size) + size > budget) {
      DiscardTempFile(temp);
      ThrowOutputError(dest, std::string(std::strerror(ENOSPC)) +
                                 " (simulated: MB_TEST_FAIL_WRITE_AFTER_BYTES)");
    }
  }
  OutputTransaction* tx = t_current;
  if (!tx) {
    RenameOrThrow(temp, dest);
    return;
  }
  for (auto& [staged_temp, staged_dest] : tx->staged_) {
    if (staged_dest == dest) {  // written twice: the last one wins
      DiscardTempFile(staged_temp);
      staged_temp = temp;
      return;
    }
  }
  tx->staged_.emplace_back(temp, dest);
}

// --- Transactions ----------------------------------------------------------

OutputTransaction::OutputTransaction() : parent_(t_current) { t_current = this; }

OutputTransaction::~OutputTransaction() {
  if (!committed_) {
    for (const auto& staged : staged_) DiscardTempFile(staged.first);
    // Innermost first; a folder that holds anything else stays.
    for (auto it = made_folders_.rbegin(); it != made_folders_.rend(); ++it) {
      std::error_code ec;
      fs::remove(*it, ec);
      UnregisterTempFile(*it);
    }
  }
  t_current = parent_;
}

void OutputTransaction::Commit() {
  MB_CHECK(!committed_);
  committed_ = true;
  BlockInterrupts block;
  for (size_t i = 0; i < staged_.size(); ++i) {
    if (std::rename(staged_[i].first.c_str(), staged_[i].second.c_str()) != 0) {
      const std::string why = std::strerror(errno);
      for (size_t j = i; j < staged_.size(); ++j) DiscardTempFile(staged_[j].first);
      const std::string dest = staged_[i].second;
      staged_.clear();
      ThrowOutputError(dest, why);
    }
    UnregisterTempFile(staged_[i].first);
  }
  staged_.clear();
  for (const std::string& folder : made_folders_) UnregisterTempFile(folder);
  made_folders_.clear();
}

std::vector<std::string> OutputTransaction::staged() const {
  std::vector<std::string> out;
  for (const auto& s : staged_) out.push_back(s.second);
  return out;
}

bool InOutputTransaction() { return t_current != nullptr; }

std::vector<std::string> MakeOutputFolder(const std::string& dir) {
  std::error_code ec;
  if (fs::is_directory(dir, ec)) return {};
  // The missing folders, outermost first.
  std::vector<fs::path> missing;
  fs::path p = fs::absolute(dir, ec).lexically_normal();
  if (!p.has_filename()) p = p.parent_path();  // a trailing '/'
  while (!p.empty() && !fs::exists(p, ec)) {
    missing.insert(missing.begin(), p);
    if (p == p.parent_path()) break;
    p = p.parent_path();
  }
  if (!p.empty() && fs::exists(p, ec) && !fs::is_directory(p, ec)) {
    throw OutputError(dir + ": cannot create the output folder: " + p.string() +
                      " is not a folder");
  }
  std::vector<std::string> made;
  for (const fs::path& m : missing) {
    if (!fs::create_directory(m, ec)) {
      const std::string why = ec ? ec.message() : "failed";
      std::error_code ignored;
      if (fs::is_directory(m, ignored)) continue;  // made by someone else meanwhile (a shard)
      for (auto it = made.rbegin(); it != made.rend(); ++it) {
        fs::remove(*it, ec);
        UnregisterTempFile(*it);
      }
      throw OutputError(dir + ": cannot create the output folder " + m.string() + ": " + why);
    }
    made.push_back(m.string());
    RegisterTemp(m.string(), /*folder=*/true);
    if (t_current) t_current->made_folders_.push_back(m.string());
  }
  return made;
}

void NoteInputFile(const std::string& path) {
  if (!t_current) return;
  std::uint64_t device = 0, inode = 0;
  if (StatFile(path, &device, &inode)) t_current->inputs_.emplace_back(device, inode);
}

bool IsInputFile(const std::string& path) {
  if (!t_current) return false;
  std::uint64_t device = 0, inode = 0;
  if (!StatFile(path, &device, &inode)) return false;
  for (const OutputTransaction* tx = t_current; tx; tx = tx->parent_) {
    for (const auto& in : tx->inputs_) {
      if (in.first == device && in.second == inode) return true;
    }
  }
  return false;
}

// --- Text files ------------------------------------------------------------

void WriteTextFileAtomic(const std::string& path, const std::string& contents) {
  WriteFileAtomic(path, contents.data(), contents.size());
}

void WriteFileAtomic(const std::string& path, const void* data, std::size_t size) {
  const char* bytes = static_cast<const char*>(data);
  const std::string tmp = MakeTempPath(path);
  RegisterTempFile(tmp);
  bool ok = false;
  std::string why = "write failed";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) {
    why = std::strerror(errno);
  } else {
    size_t done = 0;
    ok = true;
    while (done < size) {
      const ssize_t n = ::write(fd, bytes + done, size - done);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        why = std::strerror(n < 0 ? errno : EIO);
        ok = false;
        break;
      }
      done += static_cast<size_t>(n);
    }
    if (::close(fd) != 0 && ok) {
      why = std::strerror(errno);
      ok = false;
    }
  }
  if (!ok) {
    DiscardTempFile(tmp);
    ThrowOutputError(path, why);
  }
  FinishTempFile(tmp, path);
}

std::string ReadTextFile(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw InputError(path + ": no such file");
  if (fs::is_directory(path, ec)) throw InputError(path + ": is a folder, not a file");
  // A device or a FIFO would be read forever, or block.
  if (!fs::is_regular_file(path, ec)) {
    throw InputError(path + ": is not a regular file (a device, a pipe or a socket)");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open for reading");
  std::ostringstream os;
  os << in.rdbuf();
  if (in.bad()) throw InputError(path + ": read error");
  NoteInputFile(path);
  return os.str();
}

namespace {

// The pid in a temporary's name (MakeTempPath), or -1 for other names.
long TempFilePid(const std::string& name) {
  static const std::regex kTemp(R"(^\..*\.tmp([0-9]{1,9})-[0-9]+(\.[^.]*)?$)");
  std::smatch m;
  if (!std::regex_match(name, m, kTemp)) return -1;
  return std::stol(m[1].str());
}

bool ProcessRuns(long pid) { return ::kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH; }

}  // namespace

OutputFolderClaim::OutputFolderClaim(const std::string& dir) {
  fd_ = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd_ < 0) ThrowOutputError(dir, std::string("cannot open the folder: ") + strerror(errno));
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    ::close(fd_);
    fd_ = -1;
    if (err == EWOULDBLOCK) {
      throw OutputError(dir +
                        ": the folder is in use by another mirrorball run; wait for it to finish "
                        "or choose another output folder");
    }
    ThrowOutputError(dir, std::string("cannot lock the folder: ") + strerror(err));
  }
  std::error_code ec;
  for (const fs::directory_entry& e : fs::directory_iterator(dir, ec)) {
    const long pid = TempFilePid(e.path().filename().string());
    if (pid <= 0 || pid == ::getpid() || ProcessRuns(pid)) continue;
    std::error_code rm;
    if (e.is_regular_file(rm) && fs::remove(e.path(), rm)) removed_.push_back(e.path().string());
  }
}

OutputFolderClaim::~OutputFolderClaim() {
  if (fd_ >= 0) ::close(fd_);  // releases the lock
}

}  // namespace mb
