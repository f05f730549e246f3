#pragma once
// The manifest of a batch (`mirrorball batch`, pipeline/batch.h): the list
// of captures, each with its photos, an optional calibration and its own
// `unwrap` options.
//
// Manifest (one capture per line; blank lines and lines starting with '#'
// are skipped; line numbers in messages are the file's physical lines):
// - JSON Lines (.jsonl, .ndjson, .json, or a first line starting with '{'):
//     {"id": "probe_0001", "photos": ["a.jpg", "b.jpg"], "calib": "rig.json",
//      "options": {"latlong": 1024, "cube-layout": "hcross", "no-preview": true}}
//   "photos" is an array of paths or one path; "calib" and "options" are
//   optional. Option values are strings, numbers, booleans or arrays
//   (joined with ','; "rotate": [90, 0, 0] is --rotate=90,0,0).
// - CSV (RFC 4180 quoting, one record per line) with a header naming the
//   columns id, photos and optionally calib and options, in any order:
//     id,photos,calib,options
//     probe_0001,a.jpg;b.jpg,rig.json,"latlong=1024;rotate=90,0,0;no-preview"
//   photos separated by ';', options as key=value separated by ';' (a bare
//   key is a flag set to true).
// Relative paths (photos, calib, file-valued options) resolve against the
// manifest's folder. Option keys are the `unwrap` command's flags without the
// leading "--" ('_' is read as '-'); they are parsed by the same code as
// `unwrap`'s command line (app/unwrap_flags.h). --out, --calib, --threads and
// --quiet belong to the batch and are refused as options.
//
// Ids: 1 to 128 characters from [A-Za-z0-9._-], starting with a letter or a
// digit, unique in the manifest ignoring case (case-insensitive file
// systems), not starting with "batch_summary" (the summaries' names).

#include <map>
#include <string>
#include <vector>

namespace mb {

enum class ManifestFormat {
  kAuto,  // from the extension (.csv; .jsonl, .ndjson, .json), else the first line
  kJsonLines,
  kCsv,
};

// "auto", "jsonl" or "csv"; false for anything else.
bool ManifestFormatFromName(const std::string& name, ManifestFormat* format);

struct ManifestEntry {
  int line = 0;  // 1-based physical line in the manifest
  std::string id;
  std::vector<std::string> photos;  // as written: absolute, or relative to the manifest's folder
  std::string calib;                // as written; empty: the ball is fitted in the photo
  // The unwrap flags without "--" ('_' read as '-') -> value as text
  // ("true" / "false" for flags).
  std::map<std::string, std::string> options;
};

struct Manifest {
  std::string path;      // as given
  std::string base_dir;  // absolute folder against which relative paths resolve
  std::vector<ManifestEntry> entries;
};

// Options whose value is a file (`camera`, `mask`): resolved like the photos,
// hashed by content (pipeline/batch.h). A new file-valued `unwrap` flag
// belongs in its list (batch_manifest.cc).
bool IsFileValuedOption(const std::string& key);

// Throws InputError "<path>:<line>: <problem>" for a malformed line, a bad or
// duplicate id, a bad option key or value, and for a manifest without
// captures. `path` names the manifest (messages, base_dir).
Manifest ParseManifest(const std::string& text, const std::string& path,
                       ManifestFormat format = ManifestFormat::kAuto);
// Reads and parses the file; throws InputError naming it when unreadable.
Manifest ReadManifest(const std::string& path, ManifestFormat format = ManifestFormat::kAuto);

// A path as written in the manifest, resolved against its folder.
std::string ResolveManifestPath(const Manifest& manifest, const std::string& path);

// The entry's options as `unwrap` flags ("--latlong=1024"), in key order,
// with file-valued options resolved.
std::vector<std::string> UnwrapFlagArgs(const Manifest& manifest, const ManifestEntry& entry);

}  // namespace mb
