#pragma once
// Writing outputs so that nothing half-done is ever left behind, and reading
// small text inputs.
//
// Every output is written to a temporary file in the destination folder
// (same file system, so the final rename is atomic) and renamed over the
// destination only when complete:
//  - a failed write removes its temporary;
//  - an interrupt (SIGINT, SIGTERM, SIGHUP; after InstallInterruptCleanup())
//    removes every temporary that exists at that moment and exits with
//    128 + the signal number (130 for Ctrl-C);
//  - inside an OutputTransaction, completed temporaries are only staged, and
//    renamed all together by Commit(): a job that fails half-way (bad input
//    found late, a full disk on its third file) leaves none of its outputs.
//    Without a transaction each file is renamed as soon as it is complete.
// Inputs are never overwritten: inside a transaction every file read through
// NoteInputFile (ReadImage, ReadTextFile do it) is protected, and writing over
// it is refused (InputError naming the file, kExitOutputError).
//
// Test hook: the environment variable MB_TEST_FAIL_WRITE_AFTER_BYTES=N makes
// the process behave as if the disk filled up after N bytes of outputs: the
// output that would cross N fails as a full disk does (its temporary removed,
// OutputError). It exists to test the clean-up paths.

#include <cstddef>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace mb {

// Writes `size` bytes to `path` (temporary file, every write checked, then
// FinishTempFile). Throws OutputError naming the file when
// it cannot write; nothing is left behind then.
void WriteFileAtomic(const std::string& path, const void* data, std::size_t size);
void WriteTextFileAtomic(const std::string& path, const std::string& contents);

// The whole file; throws InputError naming the file when it cannot be read.
// The file counts as an input (NoteInputFile).
std::string ReadTextFile(const std::string& path);

// --- Temporary files -------------------------------------------------------

// Throws OutputError naming dest_path when it cannot be an
// output: its folder does not exist, is not a folder or is not writable, it
// is a folder itself, or it is an input (see above). For checking outputs
// before a long computation; the writers check again.
void CheckOutputPath(const std::string& dest_path);

// A fresh temporary name beside `dest_path`: ".<stem>.tmp<pid>-<n><ext>" in
// the same folder (hidden; the extension kept so that image libraries pick
// the format from it), after CheckOutputPath(dest_path).
std::string MakeTempPath(const std::string& dest_path);

// Temporaries that may exist on disk now. An interrupt removes them. Both are
// cheap and thread-safe; paths longer than 4095 bytes are not tracked.
void RegisterTempFile(const std::string& path);
void UnregisterTempFile(const std::string& path);
// Removes a temporary (if it exists) and unregisters it.
void DiscardTempFile(const std::string& path);

// A complete temporary becomes `dest_path`: renamed now, or staged in the
// current OutputTransaction of this thread. Throws OutputError
// naming dest_path (and removes the temporary) when that fails.
void FinishTempFile(const std::string& temp_path, const std::string& dest_path);

// Installs the handlers of SIGINT, SIGTERM and SIGHUP that remove every
// registered temporary and _exit(128 + signal), and ignores SIGXFSZ (so that
// a file size limit fails a write instead of killing the process). Idempotent.
void InstallInterruptCleanup();

// --- All-or-nothing outputs ------------------------------------------------

// While it lives, it is the current transaction of the thread that made it:
// outputs finished on that thread are staged, files read are protected.
// Transactions nest: the innermost one is current; each commits its own
// files (a batch can commit each photo's outputs while its whole run is
// protected by an outer one).
class OutputTransaction {
 public:
  OutputTransaction();
  // Not committed: removes every staged temporary.
  ~OutputTransaction();
  OutputTransaction(const OutputTransaction&) = delete;
  OutputTransaction& operator=(const OutputTransaction&) = delete;

  // Renames every staged temporary over its destination (interrupts blocked
  // meanwhile). Throws OutputError if a rename fails (the
  // remaining temporaries are removed).
  void Commit();
  // Destinations staged so far, in order.
  std::vector<std::string> staged() const;

 private:
  friend void FinishTempFile(const std::string&, const std::string&);
  friend std::vector<std::string> MakeOutputFolder(const std::string&);
  friend void NoteInputFile(const std::string&);
  friend bool IsInputFile(const std::string&);
  OutputTransaction* parent_;
  std::vector<std::pair<std::string, std::string>> staged_;      // (temp, dest)
  std::vector<std::pair<std::uint64_t, std::uint64_t>> inputs_;  // (device, inode)
  std::vector<std::string> made_folders_;                        // outermost first
  bool committed_ = false;
};

// Whether this thread has a current transaction (outputs are staged).
bool InOutputTransaction();

// Makes the output folder `dir` and any missing folders above it (like
// mkdir -p); returns the folders it made, outermost first (none if `dir`
// exists). They are removed again, if empty, when the current transaction is
// not committed, and by an interrupt. Throws OutputError
// naming `dir` when a part of the path is a file or a folder cannot be made.
std::vector<std::string> MakeOutputFolder(const std::string& dir);

// Claims the existing folder `dir` while it lives (flock on the folder
// itself, so nothing is added to it): another claim of it meanwhile, by
// another process or thread, throws OutputError "... is in use by another
// mirrorball run" instead of mixing the two runs' outputs. Then removes the
// temporaries of dead processes (".<stem>.tmp<pid>-<n><ext>" of a pid that
// no longer runs, left by kill -9); removed() lists them.
class OutputFolderClaim {
 public:
  explicit OutputFolderClaim(const std::string& dir);
  ~OutputFolderClaim();
  OutputFolderClaim(const OutputFolderClaim&) = delete;
  OutputFolderClaim& operator=(const OutputFolderClaim&) = delete;
  const std::vector<std::string>& removed() const { return removed_; }

 private:
  int fd_ = -1;
  std::vector<std::string> removed_;
};

// Records that the current transaction (if any) read this file.
void NoteInputFile(const std::string& path);
// Whether an existing file at `path` is one of the inputs of the current
// transaction or an enclosing one (same device and inode: symbolic links and
// other spellings of the path are caught).
bool IsInputFile(const std::string& path);

}  // namespace mb
