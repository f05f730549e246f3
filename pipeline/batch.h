#pragma once
// Batch processing (`mirrorball batch`): the captures listed in a manifest,
// each through the main job (pipeline/unwrap_job.h) into a folder of its own,
//   OUT/<id>/  maps, previews, report.json (the job's) and batch.json (ours),
// with idempotent re-runs, shards for any scheduler, and several captures at
// once within a memory budget. docs/commands/batch.md is the user's
// view; this header states the rules.
//
// The manifest's format: pipeline/batch_manifest.h.
//
// Sharding: with --shard I/N, this run takes the captures whose 0-based index
// among the manifest's captures (comment and blank lines not counted) k
// satisfies k % N == I. Every shard reads and checks the whole manifest, so
// all shards agree on the indices and on what is an error.
//
// Idempotence: the hash of a capture is SHA-256 (OpenSSL EVP) over a format
// tag, the tool version (mb/version.h), the bytes of each photo, of the
// calibration file and of file-valued options, the photo and calibration
// paths as written in the manifest, and the options (keys sorted, values as
// text). OUT/<id>/batch.json records the hash and every output file with its
// size (report.json: that it parses; its size varies with its timings), and
// is written last. A capture whose batch.json has the same hash
// and whose listed outputs all exist with those sizes is skipped; any other
// is (re)done. Outputs are written into a hidden temporary folder
// OUT/.<id>.tmp-XXXXXX which is renamed to OUT/<id> when complete (an older
// OUT/<id> is first moved aside and removed after), so an interrupted run
// never looks complete. Temporary folders of this run's captures left by an
// interrupted run are removed at the start. Two runs must not process the
// same captures into the same OUT at the same time.
//
// Failures: a capture that fails (unreadable photo, no ball, ...) does not
// stop the batch; its error and exit status go into the summary, its older
// outputs (if any) are left as they were, and a re-run retries it. The
// summary OUT/batch_summary.json (OUT/batch_summary.shard-I-of-N.json for a
// shard, so that shards never write the same file) lists this run's
// captures in manifest order: id, line, status (done, skipped, failed),
// seconds, error and exit status.
//
// Concurrency: `jobs` captures run at once in threads; the threads are split
// evenly between them. A capture starts only when its estimated peak memory
// (EstimateCapturePeakMb) fits beside the running ones within the budget; one
// that does not fit even alone runs alone. Captures start in manifest order.
// The outputs do not depend on `jobs` or `threads` (the job is deterministic
// for any thread count).

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "pipeline/batch_manifest.h"
#include "pipeline/unwrap_job.h"

namespace mb {

// "I/N" with 0 <= I < N; false otherwise.
bool ParseShard(const std::string& text, int* index, int* count);

struct BatchCapture {
  ManifestEntry entry;
  // Photos and calibration resolved; out_dir, threads and quiet are set by
  // RunBatch.
  UnwrapJobOptions job;
};

// Turns `unwrap` flags into the job's options (the CLI passes
// app::ParseUnwrapFlags); throws InputError.
using UnwrapFlagParser = std::function<UnwrapJobOptions(const std::vector<std::string>& args)>;

// Every entry's job options, checked (UnwrapJobOptions::ValidationError).
// Throws InputError "<manifest>:<line>: capture '<id>': <problem>".
std::vector<BatchCapture> PrepareCaptures(const Manifest& manifest,
                                          const UnwrapFlagParser& parse_flags);

struct BatchOptions {
  std::string out_dir;  // created if missing, with any missing folders above it
  int shard_index = 0;  // in [0, shard_count). Default 0.
  int shard_count = 1;  // >= 1. Default 1 (no sharding).
  int jobs = 1;         // captures at once, in [1, 64]. Default 1.
  // Threads in total, split between the jobs; 0: std::thread::hardware_concurrency().
  int threads = 0;
  // Memory budget for the captures running at once, MB, >= 0; 0: the
  // default, DefaultMemoryBudgetMb().
  double memory_budget_mb = 0.0;
  // Draw a progress line on stderr (the CLI: when stderr is a terminal and
  // not --quiet). Default false.
  bool progress = false;

  std::string ValidationError() const;
};

enum class CaptureStatus { kDone, kSkipped, kFailed };
const char* CaptureStatusName(CaptureStatus status);  // "done", "skipped", "failed"

struct CaptureOutcome {
  std::string id;
  int line = 0;
  CaptureStatus status = CaptureStatus::kFailed;
  double seconds = 0.0;
  std::string error;    // kFailed: the message
  int exit_status = 0;  // kFailed: what `mirrorball unwrap` would exit with (core/error.h)
  std::string hash;     // "sha256:<hex>"; empty when the inputs could not be read
  double memory_estimate_mb = 0.0;  // 0 when the capture was skipped or failed early
};

struct BatchResult {
  std::vector<CaptureOutcome> captures;  // this shard's, in manifest order
  int done = 0, skipped = 0, failed = 0;
  double seconds = 0.0;
  double memory_budget_mb = 0.0;  // the budget used
  int threads_per_capture = 0;
  std::string summary_path;
  // kExitOk when nothing failed, kExitFailure when any capture failed.
  int ExitStatus() const;
};

// Runs this shard's captures and writes the summary. `captures` are all of
// the manifest's (PrepareCaptures). Throws InputError for bad options or an
// output folder that cannot be made (before any work), and
// OutputError when the summary cannot be written.
BatchResult RunBatch(const Manifest& manifest, const std::vector<BatchCapture>& captures,
                     const BatchOptions& options);

// The table printed on stdout: one row per capture, then the totals.
std::string FormatBatchTable(const BatchResult& result);

// "batch_summary.json", or "batch_summary.shard-I-of-N.json" when N > 1.
std::string BatchSummaryFileName(int shard_index, int shard_count);

// The capture's hash (see above), "sha256:<hex>". Throws InputError naming a
// file that cannot be read.
std::string CaptureHash(const Manifest& manifest, const BatchCapture& capture);

// Peak memory of one capture, MB, estimated from the photos' headers and the
// requested map sizes (the constants in batch.cc say how they were
// measured). Throws InputError naming a photo that cannot be read.
double EstimateCapturePeakMb(const UnwrapJobOptions& job);

// Half of the physical memory, or of the cgroup's limit (containers) when
// that is lower, MB.
double DefaultMemoryBudgetMb();

}  // namespace mb
