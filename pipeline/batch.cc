#include "pipeline/batch.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <memory>
#include <mutex>
#include <optional>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include <openssl/evp.h>
#include <nlohmann/json.hpp>

#include "core/check.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/image_io.h"
#include "core/parallel.h"
#include "core/progress.h"
#include "core/timer.h"
#include "mb/version.h"
#include "pipeline/unwrap_stages.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr int kMaxJobs = 64;
constexpr const char* kBatchFile = "batch.json";
constexpr const char* kReportFile = "report.json";
// Part of every hash: bump it when what the hash covers changes.
constexpr const char* kHashFormat = "mirrorball-batch-hash 1";

std::string Where(const std::string& path, int line) {
  return path + ":" + std::to_string(line) + ": ";
}

// ------------------------------------------------------------------ hashing

class Sha256 {
 public:
  Sha256() : ctx_(EVP_MD_CTX_new(), EVP_MD_CTX_free) {
    MB_CHECK(ctx_ != nullptr);
    MB_CHECK(EVP_DigestInit_ex(ctx_.get(), EVP_sha256(), nullptr) == 1);
  }
  void Update(const void* data, size_t size) {
    MB_CHECK(EVP_DigestUpdate(ctx_.get(), data, size) == 1);
  }
  void Update(const std::string& text) { Update(text.data(), text.size()); }
  // A length-prefixed field, so that no two sequences of fields hash alike.
  void Field(const std::string& text) {
    Update(std::to_string(text.size()) + ":");
    Update(text);
  }
  void FileContents(const std::string& path, const std::string& what) {
    std::error_code ec;
    if (!fs::exists(path, ec)) throw InputError(path + ": the " + what + " does not exist");
    std::ifstream in(path, std::ios::binary);
    const auto size = fs::file_size(path, ec);
    if (!in || ec) throw InputError(path + ": cannot read the " + what);
    Update(std::to_string(size) + ":");
    std::vector<char> buffer(1 << 20);
    std::uintmax_t total = 0;
    while (in) {
      in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
      const std::streamsize n = in.gcount();
      if (n > 0) Update(buffer.data(), static_cast<size_t>(n));
      total += static_cast<std::uintmax_t>(n);
    }
    if (in.bad() || total != size) throw InputError(path + ": cannot read the " + what);
  }
  std::string HexDigest() {
    unsigned char digest[EVP_MAX_MD_SIZE];
    unsigned int length = 0;
    MB_CHECK(EVP_DigestFinal_ex(ctx_.get(), digest, &length) == 1);
    std::ostringstream os;
    for (unsigned int i = 0; i < length; ++i) {
      os << std::hex << std::setw(2) << std::setfill('0') << static_cast<int>(digest[i]);
    }
    return os.str();
  }

 private:
  std::unique_ptr<EVP_MD_CTX, void (*)(EVP_MD_CTX*)> ctx_;
};

// ----------------------------------------------------------------- outputs

// What a completed capture's batch.json says. Deterministic (no times, no
// output folder) so that equal work gives equal bytes.
std::string BatchRecordText(const ManifestEntry& entry, const std::string& hash,
                            const fs::path& folder) {
  json outputs = json::array();
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(folder)) {
    if (e.is_regular_file()) names.push_back(e.path().filename().string());
  }
  std::sort(names.begin(), names.end());
  for (const std::string& name : names) {
    // The report's size varies with the timings it records; it is checked
    // by parsing it instead.
    if (name == kReportFile) {
      outputs.push_back({{"file", name}});
    } else {
      outputs.push_back({{"file", name}, {"bytes", fs::file_size(folder / name)}});
    }
  }
  json record;
  record["id"] = entry.id;
  record["hash"] = hash;
  record["tool"] = std::string("mirrorball ") + kVersion;
  record["photos"] = entry.photos;
  record["calib"] = entry.calib;
  record["options"] = entry.options;
  record["outputs"] = outputs;
  return record.dump(2) + "\n";
}

// True when `folder` holds a batch.json with this hash and all the outputs it
// lists, with their sizes.
bool IsComplete(const fs::path& folder, const std::string& hash) {
  std::error_code ec;
  const fs::path record_path = folder / kBatchFile;
  if (!fs::is_regular_file(record_path, ec)) return false;
  try {
    const json record = json::parse(ReadTextFile(record_path.string()));
    if (record.value("hash", "") != hash) return false;
    const json& outputs = record.at("outputs");
    if (!outputs.is_array() || outputs.empty()) return false;
    bool has_report = false;
    for (const json& o : outputs) {
      const std::string name = o.at("file").get<std::string>();
      const fs::path file = folder / name;
      if (name == kReportFile) {
        has_report = true;
        // Parsing throws when it is truncated.
        if (!json::parse(ReadTextFile(file.string())).is_object()) return false;
        continue;
      }
      const auto size = fs::file_size(file, ec);
      if (ec || size != o.at("bytes").get<std::uintmax_t>()) return false;
    }
    if (!has_report) return false;
  } catch (const std::exception&) {
    return false;  // unreadable or malformed: not complete, redo
  }
  return true;
}

// A new folder `parent`/`prefix`XXXXXX (random letters and digits, which
// never hold a '-'), made with the process's umask like any other output.
fs::path MakeTempDir(const fs::path& parent, const std::string& prefix) {
  static const char kChars[] = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789";
  thread_local std::mt19937_64 rng(std::random_device{}());
  std::uniform_int_distribution<int> pick(0, static_cast<int>(sizeof(kChars)) - 2);
  std::error_code ec;
  for (int attempt = 0; attempt < 100; ++attempt) {
    std::string name = prefix;
    for (int i = 0; i < 6; ++i) name += kChars[pick(rng)];
    const fs::path path = parent / name;
    if (fs::create_directory(path, ec)) return path;
    if (ec) break;  // not "already exists": a real error
  }
  throw OutputError((parent / prefix).string() + "...: cannot create a temporary folder" +
                    (ec ? ": " + ec.message() : ""));
}

std::string TempPrefix(const std::string& id) { return "." + id + ".tmp-"; }
std::string OldPrefix(const std::string& id) { return "." + id + ".old-"; }

// Every input of the manifest's captures (photos, calibrations, masks), as
// canonical paths.
std::vector<fs::path> ManifestInputs(const std::vector<BatchCapture>& captures) {
  std::error_code ec;
  std::vector<fs::path> inputs;
  for (const BatchCapture& c : captures) {
    for (const std::string& p : c.job.photos) inputs.push_back(fs::weakly_canonical(p, ec));
    if (!c.job.calib_path.empty()) inputs.push_back(fs::weakly_canonical(c.job.calib_path, ec));
    if (!c.job.mask_path.empty()) inputs.push_back(fs::weakly_canonical(c.job.mask_path, ec));
  }
  return inputs;
}

// Why `dest` (OUT/<id>) must not be replaced, or "" when it may. Publishing
// replaces the folder as a whole, so it may only hold what batch writes
// there: the files this capture's job writes, those an earlier run recorded
// in its batch.json, and batch.json itself (a damaged or interrupted earlier
// run is redone). Anything else (a user's folder that happens to have the
// capture's name, photos kept in it, a note added) would be deleted, so the
// capture fails instead and the folder stays as it is.
std::string ForeignDestinationError(const fs::path& dest, const std::string& id,
                                    const UnwrapJobOptions& job,
                                    const std::vector<fs::path>& inputs) {
  std::error_code ec;
  const fs::file_status status = fs::symlink_status(dest, ec);
  if (!fs::exists(status)) return "";
  const std::string keep =
      ": it is left as it is (batch replaces a capture's folder as a whole); move it away or "
      "choose another --out";
  if (!fs::is_directory(status)) return dest.string() + " exists and is not a folder" + keep;
  std::set<std::string> ours = {kBatchFile};
  UnwrapJobOptions here = job;
  here.out_dir = dest.string();
  for (const std::string& p : UnwrapJobOutputs(here)) ours.insert(fs::path(p).filename().string());
  bool recorded = false;
  try {
    const json record = json::parse(ReadTextFile((dest / kBatchFile).string()));
    recorded = record.at("id").get<std::string>() == id;
    for (const json& o : record.at("outputs")) ours.insert(o.at("file").get<std::string>());
  } catch (const std::exception&) {
    // No record, or a damaged one: batch cannot show that it wrote the folder.
  }
  const fs::path inside = fs::weakly_canonical(dest, ec);
  for (const fs::path& input : inputs) {
    const auto mismatch = std::mismatch(inside.begin(), inside.end(), input.begin(), input.end());
    if (mismatch.first == inside.end()) {
      return dest.string() + " holds an input of the manifest (" + input.string() + ")" + keep;
    }
  }
  for (const auto& e : fs::directory_iterator(dest, ec)) {
    const std::string name = e.path().filename().string();
    if (!e.is_regular_file(ec) || e.is_symlink(ec) || ours.count(name) == 0) {
      return dest.string() + " holds '" + name + "', which batch did not write" + keep;
    }
  }
  if (ec) return dest.string() + ": cannot list it: " + ec.message() + keep;
  // A folder batch published always holds this capture's record (it is
  // renamed into place whole), so one without it is somebody else's, even if
  // its files have the names batch would write.
  if (!recorded && !fs::is_empty(dest, ec)) {
    return dest.string() + " holds no batch.json of capture '" + id +
           "', so batch did not write it" + keep;
  }
  return "";
}

// Moves the finished folder into place. An older folder is moved aside
// first (a directory can only be renamed onto an empty one) and removed
// after; in between OUT/<id> is absent, which reads as "not done".
void Publish(const fs::path& tmp, const fs::path& dest, const std::string& id) {
  std::error_code ec;
  const fs::path out = dest.parent_path();
  if (fs::exists(fs::symlink_status(dest, ec))) {
    const fs::path old = MakeTempDir(out, OldPrefix(id));
    if (std::rename(dest.c_str(), old.c_str()) != 0) {
      const std::string why = std::strerror(errno);
      fs::remove(old, ec);
      throw OutputError(dest.string() + ": cannot replace the older outputs: " + why);
    }
    if (std::rename(tmp.c_str(), dest.c_str()) != 0) {
      throw OutputError(dest.string() +
                        ": cannot move the outputs into place: " + std::strerror(errno));
    }
    fs::remove_all(old, ec);
    return;
  }
  if (std::rename(tmp.c_str(), dest.c_str()) != 0) {
    throw OutputError(dest.string() +
                      ": cannot move the outputs into place: " + std::strerror(errno));
  }
}

// ------------------------------------------------------------- scheduling

// Memory for the captures that run at once, granted first come first served
// (a big capture is not starved by small ones behind it). A request that
// does not fit even alone is granted when nothing else runs.
class MemoryBudget {
 public:
  explicit MemoryBudget(double budget_mb) : budget_mb_(budget_mb) {}
  void Acquire(double mb) {
    std::unique_lock<std::mutex> lock(mutex_);
    const std::uint64_t ticket = next_ticket_++;
    cv_.wait(lock,
             [&] { return ticket == serving_ && (running_ == 0 || used_mb_ + mb <= budget_mb_); });
    ++serving_;
    ++running_;
    used_mb_ += mb;
    cv_.notify_all();
  }
  void Release(double mb) {
    std::lock_guard<std::mutex> lock(mutex_);
    --running_;
    used_mb_ -= mb;
    cv_.notify_all();
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  const double budget_mb_;
  double used_mb_ = 0.0;
  int running_ = 0;
  std::uint64_t next_ticket_ = 0, serving_ = 0;
};

class BatchProgress {
 public:
  BatchProgress(bool enabled, int total) : enabled_(enabled), total_(total), start_(Clock::now()) {}
  void Started() {
    std::lock_guard<std::mutex> lock(mutex_);
    ++running_;
  }
  void Finished(CaptureStatus status, bool was_running) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (was_running) --running_;
    (status == CaptureStatus::kDone      ? done_
     : status == CaptureStatus::kSkipped ? skipped_
                                         : failed_)++;
    ++finished_;
    changed_.notify_all();
  }
  // Redraws about once a second until every capture has finished.
  void WaitAndDraw() {
    std::unique_lock<std::mutex> lock(mutex_);
    Clock::time_point drawn = Clock::now() - std::chrono::seconds(1);
    while (finished_ < total_) {
      // At most five times a second (thousands of skips take no time).
      if (enabled_ && SecondsSince(drawn) > 0.2) {
        Draw();
        drawn = Clock::now();
      }
      changed_.wait_for(lock, std::chrono::milliseconds(250));
    }
    if (enabled_) {
      Draw();
      EndStatusLine();
    }
  }

 private:
  void Draw() const {
    const double elapsed_s = SecondsSince(start_);
    const int worked = done_ + failed_;  // skips take no time: not in the rate
    const int remaining = total_ - finished_;
    std::ostringstream os;
    os << "batch: " << finished_ << "/" << total_ << "  done " << done_ << ", skipped " << skipped_
       << ", failed " << failed_ << ", running " << running_ << ", remaining " << remaining;
    if (worked > 0 && elapsed_s > 0) {
      const double per_min = 60.0 * worked / elapsed_s;
      os << std::fixed << std::setprecision(1) << "  |  " << per_min << " captures/min";
      if (remaining > 0) {
        const double eta_s = remaining * elapsed_s / worked;
        if (eta_s < 120) {
          os << ", about " << std::lround(eta_s) << " s left";
        } else if (eta_s < 7200) {
          os << ", about " << std::lround(eta_s / 60) << " min left";
        } else {
          os << ", about " << std::setprecision(1) << eta_s / 3600 << " h left";
        }
      }
    }
    DrawStatusLine(os.str());
  }

  std::mutex mutex_;
  std::condition_variable changed_;
  const bool enabled_;
  const int total_;
  const Clock::time_point start_;
  int done_ = 0, skipped_ = 0, failed_ = 0, running_ = 0, finished_ = 0;
};

std::optional<double> ReadNumberFile(const char* path) {
  std::ifstream in(path);
  std::string text;
  if (!(in >> text) || text == "max") return std::nullopt;
  try {
    return std::stod(text);
  } catch (const std::exception&) {
    return std::nullopt;
  }
}

}  // namespace

// ------------------------------------------------------------------ public

bool ParseShard(const std::string& text, int* index, int* count) {
  const size_t slash = text.find('/');
  if (slash == std::string::npos || slash == 0 || slash + 1 == text.size()) return false;
  const std::string a = text.substr(0, slash), b = text.substr(slash + 1);
  auto digits = [](const std::string& s) {
    return s.size() <= 9 &&
           std::all_of(s.begin(), s.end(), [](unsigned char c) { return std::isdigit(c) != 0; });
  };
  if (!digits(a) || !digits(b)) return false;
  const int i = std::stoi(a), n = std::stoi(b);
  if (n < 1 || i >= n) return false;
  *index = i;
  *count = n;
  return true;
}

std::vector<BatchCapture> PrepareCaptures(const Manifest& manifest,
                                          const UnwrapFlagParser& parse_flags) {
  std::vector<BatchCapture> captures;
  captures.reserve(manifest.entries.size());
  for (const ManifestEntry& entry : manifest.entries) {
    BatchCapture capture;
    capture.entry = entry;
    try {
      capture.job = parse_flags(UnwrapFlagArgs(manifest, entry));
      capture.job.photos.clear();
      for (const std::string& p : entry.photos) {
        capture.job.photos.push_back(ResolveManifestPath(manifest, p));
      }
      capture.job.calib_path =
          entry.calib.empty() ? "" : ResolveManifestPath(manifest, entry.calib);
      capture.job.out_dir = entry.id;  // for the check only; RunBatch sets the real one
      const std::string error = capture.job.ValidationError();
      if (!error.empty()) throw InputError(error);
    } catch (const InputError& e) {
      throw InputError(Where(manifest.path, entry.line) + "capture '" + entry.id +
                       "': " + e.what());
    }
    captures.push_back(std::move(capture));
  }
  return captures;
}

std::string BatchOptions::ValidationError() const {
  if (out_dir.empty()) return "no output folder given (--out)";
  if (shard_count < 1 || shard_index < 0 || shard_index >= shard_count) {
    return "--shard must be I/N with 0 <= I < N (got " + std::to_string(shard_index) + "/" +
           std::to_string(shard_count) + ")";
  }
  if (jobs < 1 || jobs > kMaxJobs) {
    return "--jobs must be between 1 and " + std::to_string(kMaxJobs) + " (got " +
           std::to_string(jobs) + ")";
  }
  if (threads < 0 || threads > 1024) return "--threads must be between 0 and 1024";
  if (!(memory_budget_mb >= 0) || !std::isfinite(memory_budget_mb)) {
    return "--memory-budget-mb must be positive";
  }
  return "";
}

const char* CaptureStatusName(CaptureStatus status) {
  switch (status) {
    case CaptureStatus::kDone:
      return "done";
    case CaptureStatus::kSkipped:
      return "skipped";
    case CaptureStatus::kFailed:
      return "failed";
  }
  return "?";
}

int BatchResult::ExitStatus() const { return failed > 0 ? kExitFailure : kExitOk; }

std::string BatchSummaryFileName(int shard_index, int shard_count) {
  if (shard_count <= 1) return "batch_summary.json";
  return "batch_summary.shard-" + std::to_string(shard_index) + "-of-" +
         std::to_string(shard_count) + ".json";
}

std::string CaptureHash(const Manifest& manifest, const BatchCapture& capture) {
  const ManifestEntry& entry = capture.entry;
  Sha256 sha;
  sha.Field(kHashFormat);
  sha.Field(kVersion);
  sha.Field("photos " + std::to_string(entry.photos.size()));
  for (const std::string& p : entry.photos) {
    sha.Field(p);
    sha.FileContents(ResolveManifestPath(manifest, p), "photo");
  }
  sha.Field("calib");
  sha.Field(entry.calib);
  if (!entry.calib.empty()) {
    sha.FileContents(ResolveManifestPath(manifest, entry.calib), "calibration");
  }
  sha.Field("options " + std::to_string(entry.options.size()));
  for (const auto& [key, value] : entry.options) {  // std::map: sorted by key
    sha.Field(key);
    sha.Field(value);
    if (IsFileValuedOption(key))
      sha.FileContents(ResolveManifestPath(manifest, value), key + " file");
  }
  return "sha256:" + sha.HexDigest();
}

// Peak memory of one capture. Measured (GNU time's maximum resident set
// size of `mirrorball unwrap`, minus the 133 MB of a process that only
// prints its version: code and libraries, paid once per process) on a
// 3000 x 2000 8-bit render with default maps (lat-long 1480 x 740, cube
// 370): 112 MB with a calibration file, 313 MB when the ball is detected and
// fitted. The constants below overestimate both, to be safe: 142 and 346 MB
// with the map sizes given, 227 and 431 MB when the lat-long width is left to
// the job (the estimate then takes the largest ball the photo can hold).
double EstimateCapturePeakMb(const UnwrapJobOptions& job) {
  // Per photo pixel, every photo: the decoded float RGB and the file's buffer.
  constexpr double kBytesPerPhotoPixel = 16.0;
  // Per pixel of the largest photo, once: detection's working images.
  constexpr double kDetectBytesPerPixel = 34.0;
  // Per pixel of the largest photo, once, for several photos: the merged
  // image.
  constexpr double kMergeBytesPerPixel = 16.0;
  // Per map pixel: float RGBA, the layout copy, the preview, the encoder.
  constexpr double kBytesPerMapPixel = 24.0;
  double photos_px = 0.0, largest_px = 0.0;
  int min_side = 0;
  for (const std::string& p : job.photos) {
    int w = 0, h = 0, c = 0;
    ReadImageMetadata(p, &w, &h, &c);
    const double px = static_cast<double>(w) * h;
    photos_px += px;
    largest_px = std::max(largest_px, px);
    min_side = min_side ? std::min({min_side, w, h}) : std::min(w, h);
  }
  double bytes = photos_px * kBytesPerPhotoPixel;
  if (job.calib_path.empty()) bytes += largest_px * kDetectBytesPerPixel;
  if (job.photos.size() > 1) bytes += largest_px * kMergeBytesPerPixel;
  // Without a width, the job makes the lat-long 2.5 x the ball's radius:
  // at most 1.25 x the photo's shorter side.
  const double latlong_w = job.latlong_width > 0 ? job.latlong_width : 1.25 * min_side;
  const double cube_n = job.cube_size > 0 ? job.cube_size
                                          : unwrap_stages::DefaultCubeFaceSize(
                                                static_cast<int>(latlong_w), job.cube_round);
  double map_px = 0.0;
  if (job.latlong) map_px += latlong_w * latlong_w / 2;
  if (job.cube) map_px += 6 * cube_n * cube_n;
  map_px += static_cast<double>(job.angular_size) * job.angular_size;
  map_px += static_cast<double>(job.sphere_size) * job.sphere_size;
  bytes += map_px * kBytesPerMapPixel;
  return bytes / 1e6;
}

double DefaultMemoryBudgetMb() {
  const long pages = ::sysconf(_SC_PHYS_PAGES);
  const long page_size = ::sysconf(_SC_PAGE_SIZE);
  double bytes = pages > 0 && page_size > 0 ? static_cast<double>(pages) * page_size : 4e9;
  // cgroup v2, then v1 (a container's limit; "max" or a huge number: none).
  for (const char* path :
       {"/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"}) {
    const std::optional<double> limit = ReadNumberFile(path);
    if (limit && *limit > 0 && *limit < bytes) bytes = *limit;
  }
  return 0.5 * bytes / 1e6;
}

namespace {

// The captures of this shard: every shard_count-th, from shard_index.
std::vector<size_t> ShardCaptures(size_t count, const BatchOptions& options) {
  std::vector<size_t> mine;  // indices into the captures
  for (size_t k = 0; k < count; ++k) {
    if (static_cast<int>(k % options.shard_count) == options.shard_index) mine.push_back(k);
  }
  return mine;
}

// Removes the temporary folders of this shard's captures that an
// interrupted run left in `out`.
void RemoveStaleTemporaries(const fs::path& out, const std::vector<BatchCapture>& captures,
                            const std::vector<size_t>& mine) {
  std::error_code ec;
  std::set<std::string> prefixes;
  for (const size_t k : mine) {
    prefixes.insert(TempPrefix(captures[k].entry.id));
    prefixes.insert(OldPrefix(captures[k].entry.id));
  }
  std::vector<fs::path> stale;
  for (const auto& e : fs::directory_iterator(out, ec)) {
    const std::string name = e.path().filename().string();
    if (name.size() < 2 || name[0] != '.') continue;
    const size_t dash = name.rfind('-');
    if (dash != std::string::npos && prefixes.count(name.substr(0, dash + 1))) {
      stale.push_back(e.path());
    }
  }
  for (const fs::path& p : stale) fs::remove_all(p, ec);
}

// What every capture of a run shares.
struct BatchRun {
  const Manifest& manifest;
  const fs::path& out;
  const std::vector<fs::path>& inputs;
  int threads_per_capture;
  MemoryBudget& budget;
  BatchProgress& progress;
};

// One capture: skipped when its folder is complete for the same inputs,
// else unwrapped into a temporary folder (within the memory budget) that is
// published as its folder. Every failure is recorded in *outcome, never
// thrown.
void ProcessCapture(BatchRun& run, const BatchCapture& capture, CaptureOutcome* outcome) {
  const fs::path& out = run.out;
  MemoryBudget& budget = run.budget;
  BatchProgress& progress = run.progress;
  const Manifest& manifest = run.manifest;
  const std::vector<fs::path>& inputs = run.inputs;
  std::error_code ec;
  const Clock::time_point t0 = Clock::now();
  const fs::path dest = out / capture.entry.id;
  bool running = false;
  fs::path tmp;
  try {
    outcome->hash = CaptureHash(manifest, capture);
    if (const std::string foreign =
            ForeignDestinationError(dest, capture.entry.id, capture.job, inputs);
        !foreign.empty()) {
      throw OutputError(foreign);
    }
    if (IsComplete(dest, outcome->hash)) {
      outcome->status = CaptureStatus::kSkipped;
    } else {
      UnwrapJobOptions job = capture.job;
      outcome->memory_estimate_mb = EstimateCapturePeakMb(job);
      budget.Acquire(outcome->memory_estimate_mb);
      progress.Started();
      running = true;
      tmp = MakeTempDir(out, TempPrefix(capture.entry.id));
      job.out_dir = tmp.string();
      job.quiet = true;
      job.unwrap.threads = run.threads_per_capture;
      job.calibrate.detect.threads = run.threads_per_capture;
      RunUnwrapJob(job);
      WriteTextFileAtomic((tmp / kBatchFile).string(),
                          BatchRecordText(capture.entry, outcome->hash, tmp));
      Publish(tmp, dest, capture.entry.id);
      tmp.clear();
      outcome->status = CaptureStatus::kDone;
    }
  } catch (const Error& e) {
    outcome->status = CaptureStatus::kFailed;
    outcome->error = e.what();
    outcome->exit_status = e.exit_status();
  } catch (const std::exception& e) {
    outcome->status = CaptureStatus::kFailed;
    outcome->error = e.what();
    outcome->exit_status = kExitFailure;
  }
  if (!tmp.empty()) fs::remove_all(tmp, ec);
  if (running) budget.Release(outcome->memory_estimate_mb);
  outcome->seconds = SecondsSince(t0);
  progress.Finished(outcome->status, running);
}

// batch_summary.json: the run's options, counts and each capture's outcome
// (manifest order); counts the outcomes into *result.
json SummaryJson(const Manifest& manifest, const BatchOptions& options, BatchResult* result_io) {
  BatchResult& result = *result_io;
  json list = json::array();
  for (const CaptureOutcome& o : result.captures) {
    (o.status == CaptureStatus::kDone      ? result.done
     : o.status == CaptureStatus::kSkipped ? result.skipped
                                           : result.failed)++;
    json c = {{"id", o.id},
              {"line", o.line},
              {"status", CaptureStatusName(o.status)},
              {"seconds", o.seconds},
              {"hash", o.hash}};
    if (o.status == CaptureStatus::kFailed) {
      c["error"] = o.error;
      c["exit_status"] = o.exit_status;
    }
    if (o.memory_estimate_mb > 0) c["memory_estimate_mb"] = o.memory_estimate_mb;
    list.push_back(c);
  }
  json summary;
  summary["tool"] = std::string("mirrorball ") + kVersion;
  summary["manifest"] = manifest.path;
  summary["shard"] = {{"index", options.shard_index}, {"count", options.shard_count}};
  summary["jobs"] = options.jobs;
  summary["threads_per_capture"] = result.threads_per_capture;
  summary["memory_budget_mb"] = result.memory_budget_mb;
  summary["counts"] = {{"captures", result.captures.size()},
                       {"done", result.done},
                       {"skipped", result.skipped},
                       {"failed", result.failed}};
  summary["seconds"] = result.seconds;
  summary["exit_status"] = result.ExitStatus();
  summary["captures"] = list;
  return summary;
}

}  // namespace

BatchResult RunBatch(const Manifest& manifest, const std::vector<BatchCapture>& captures,
                     const BatchOptions& options) {
  const Clock::time_point start = Clock::now();
  const std::string error = options.ValidationError();
  if (!error.empty()) throw InputError(error);

  const fs::path out(options.out_dir);
  // Another shard may make it at the same moment: that is fine.
  MakeOutputFolder(options.out_dir);
  const std::vector<size_t> mine = ShardCaptures(captures.size(), options);
  RemoveStaleTemporaries(out, captures, mine);

  BatchResult result;
  result.memory_budget_mb =
      options.memory_budget_mb > 0 ? options.memory_budget_mb : DefaultMemoryBudgetMb();
  const int total_threads = ResolveThreads(options.threads);
  result.threads_per_capture = std::max(1, total_threads / options.jobs);
  result.captures.resize(mine.size());

  const std::vector<fs::path> inputs = ManifestInputs(captures);
  MemoryBudget budget(result.memory_budget_mb);
  BatchProgress progress(options.progress, static_cast<int>(mine.size()));
  BatchRun run{manifest, out, inputs, result.threads_per_capture, budget, progress};

  // `jobs` captures at a time, each one its own block, while this thread
  // draws the progress line. The captures run off this thread, outside the
  // caller's OutputTransaction (core/file_util.h: transactions belong to
  // threads): each publishes its own folder. Every outcome lands in its own
  // slot: the summary lists them in manifest order whatever finished first.
  std::thread runner([&] {
    ParallelFor(mine.size(), options.jobs, [&](size_t begin, size_t end) {
      for (size_t i = begin; i < end; ++i) {
        const BatchCapture& capture = captures[mine[i]];
        CaptureOutcome* outcome = &result.captures[i];
        outcome->id = capture.entry.id;
        outcome->line = capture.entry.line;
        ProcessCapture(run, capture, outcome);
      }
    });
  });
  progress.WaitAndDraw();
  runner.join();

  result.seconds = SecondsSince(start);
  const json summary = SummaryJson(manifest, options, &result);
  result.summary_path =
      (out / BatchSummaryFileName(options.shard_index, options.shard_count)).string();
  WriteTextFileAtomic(result.summary_path, summary.dump(2) + "\n");
  return result;
}

std::string FormatBatchTable(const BatchResult& result) {
  size_t id_width = 2;
  for (const CaptureOutcome& o : result.captures) id_width = std::max(id_width, o.id.size());
  std::ostringstream os;
  os << std::left << std::setw(static_cast<int>(id_width)) << "id"
     << "  status   seconds  error\n";
  for (const CaptureOutcome& o : result.captures) {
    os << std::left << std::setw(static_cast<int>(id_width)) << o.id << "  " << std::setw(7)
       << CaptureStatusName(o.status) << "  " << std::right << std::setw(7) << std::fixed
       << std::setprecision(2) << o.seconds;
    if (o.status == CaptureStatus::kFailed) os << "  " << o.error;
    os << "\n";
  }
  os << result.captures.size() << (result.captures.size() == 1 ? " capture: " : " captures: ")
     << result.done << " done, " << result.skipped << " skipped, " << result.failed << " failed in "
     << std::fixed << std::setprecision(1) << result.seconds << " s; summary "
     << result.summary_path << "\n";
  return os.str();
}

}  // namespace mb
