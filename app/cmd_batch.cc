// mirrorball batch: a manifest of captures -> one folder of maps per capture,
// a summary and a table (pipeline/batch.h). Each capture's options are
// `unwrap`'s flags, parsed by the same code (app/unwrap_flags.h).

#include <unistd.h>

#include <iostream>

#include "app/commands.h"
#include "app/unwrap_flags.h"
#include "core/error.h"
#include "core/file_util.h"
#include "pipeline/batch.h"

namespace mb::app {

void AddBatchCommand(CLI::App& app) {
  auto opt = std::make_shared<BatchOptions>();
  auto manifest_path = std::make_shared<std::string>();
  auto shard = std::make_shared<std::string>("0/1");
  auto manifest_format = std::make_shared<std::string>("auto");
  auto quiet = std::make_shared<bool>(false);
  CLI::App* cmd = app.add_subcommand(
      "batch", "Many captures from a manifest: one folder of maps each, idempotent, shardable");
  cmd->footer(
      "Manifest: JSON Lines ({\"id\": ..., \"photos\": [...], \"calib\": ..., \"options\": "
      "{...}})\n"
      "or CSV (id,photos,calib,options); options are unwrap's flags without '--'.\n"
      "Outputs: OUT/<id>/ (maps, report.json, batch.json) and OUT/batch_summary.json\n"
      "(OUT/batch_summary.shard-I-of-N.json with --shard). Captures whose inputs, options\n"
      "and outputs are unchanged are skipped; failed ones are retried on the next run.\n"
      "Exit status: 0 if every capture is done or skipped, 1 if any failed, 2 for a bad\n"
      "manifest or option (nothing is run), 4 if the output folder or the summary cannot\n"
      "be written.\n"
      "Examples:\n"
      "  mirrorball batch captures.jsonl --out maps --jobs 2\n"
      "  mirrorball batch captures.csv --out maps \\\n"
      "      --shard $((SLURM_ARRAY_TASK_ID - SLURM_ARRAY_TASK_MIN))/$SLURM_ARRAY_TASK_COUNT");
  cmd->add_option("manifest", *manifest_path, "The manifest (.jsonl or .csv)")->required();
  cmd->add_option("--out", opt->out_dir, "Output folder (created if missing)")->required();
  cmd->add_option("--shard", *shard,
                  "I/N: process every N-th capture starting at the I-th (0-based; default 0/1)");
  cmd->add_option("--jobs", opt->jobs, "Captures processed at once (default 1)");
  cmd->add_option("--threads", opt->threads,
                  "Threads in total, shared between the jobs (0 = all cores, default)");
  cmd->add_option("--memory-budget-mb", opt->memory_budget_mb,
                  "Memory for the captures running at once, MB (default half of the RAM or of "
                  "the container's limit)");
  cmd->add_option("--manifest-format", *manifest_format,
                  "auto (default: from the extension), jsonl or csv");
  cmd->add_flag("-q,--quiet", *quiet, "No progress and no table; errors only");
  SetAction(cmd, [=]() {
    if (!ParseShard(*shard, &opt->shard_index, &opt->shard_count)) {
      throw InputError("--shard must be I/N with 0 <= I < N, e.g. 0/4 (got '" + *shard + "')");
    }
    ManifestFormat format = ManifestFormat::kAuto;
    if (!ManifestFormatFromName(*manifest_format, &format)) {
      throw InputError("--manifest-format must be auto, jsonl or csv (got '" + *manifest_format +
                       "')");
    }
    const std::string error = opt->ValidationError();
    if (!error.empty()) throw InputError(error);
    const Manifest manifest = ReadManifest(*manifest_path, format);
    const std::vector<BatchCapture> captures = PrepareCaptures(manifest, ParseUnwrapFlags);
    opt->progress = !*quiet && ::isatty(STDERR_FILENO);
    // A failed capture must not discard the others' results or the summary:
    // they are committed here, before the failure is reported (the outer
    // transaction of main() would drop them).
    OutputTransaction outputs;
    const BatchResult result = RunBatch(manifest, captures, *opt);
    outputs.Commit();
    if (!*quiet) std::cout << FormatBatchTable(result) << std::flush;
    if (result.failed > 0) {
      std::string ids;
      for (const CaptureOutcome& o : result.captures) {
        if (o.status == CaptureStatus::kFailed) {
          if (*quiet) std::cerr << "mirrorball: " << o.id << ": " << o.error << "\n";
          ids += (ids.empty() ? "" : ", ") + o.id;
        }
      }
      throw OutcomeError(std::to_string(result.failed) + " of " +
                             std::to_string(result.captures.size()) + " captures failed (" + ids +
                             "); see " + result.summary_path + "; re-running retries them",
                         result.ExitStatus());
    }
  });
}

}  // namespace mb::app
