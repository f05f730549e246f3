#include "pipeline/batch_manifest.h"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <optional>
#include <sstream>

#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/file_util.h"
#include "core/json_util.h"

namespace mb {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr size_t kMaxIdLength = 128;
// Summaries are OUT/batch_summary*.json: no capture folder may take the name.
constexpr const char* kReservedIdPrefix = "batch_summary";

std::string Where(const std::string& path, int line) {
  return path + ":" + std::to_string(line) + ": ";
}

std::string IdError(const std::string& id) {
  if (id.empty()) return "the id is empty";
  if (id.size() > kMaxIdLength) {
    return "the id '" + id + "' is longer than " + std::to_string(kMaxIdLength) + " characters";
  }
  if (!std::isalnum(static_cast<unsigned char>(id[0]))) {
    return "the id '" + id + "' must start with a letter or a digit";
  }
  for (const char c : id) {
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '_' && c != '-') {
      return "the id '" + id +
             "' may only hold letters, digits, '.', '_' and '-' (it names a folder)";
    }
  }
  if (id.rfind(kReservedIdPrefix, 0) == 0) {
    return "the id '" + id + "' is reserved (it would clash with the batch summaries)";
  }
  return "";
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string Trim(const std::string& s) {
  const size_t b = s.find_first_not_of(" \t");
  if (b == std::string::npos) return "";
  const size_t e = s.find_last_not_of(" \t");
  return s.substr(b, e - b + 1);
}

// Option keys as `unwrap` flags: "--cube_layout" and "cube-layout" are the
// same key. Empty when the key cannot be a flag; the error says why.
std::string NormaliseOptionKey(const std::string& key, std::string* error) {
  std::string k = key;
  while (!k.empty() && k[0] == '-') k.erase(0, 1);
  std::replace(k.begin(), k.end(), '_', '-');
  bool ok = !k.empty() && std::isalnum(static_cast<unsigned char>(k[0]));
  for (const char c : k) {
    ok &= (std::islower(static_cast<unsigned char>(c)) ||
           std::isdigit(static_cast<unsigned char>(c)) || c == '-');
  }
  if (!ok) {
    *error = "option '" + key + "' is not a flag name (lower-case letters, digits and '-')";
    return "";
  }
  static const std::map<std::string, std::string> kReserved = {
      {"out", "the output folder is OUT/<id>, from the batch's --out"},
      {"calib", "give the calibration in the calib field"},
      {"photos", "give the photos in the photos field"},
      {"threads", "the batch shares its --threads between its --jobs"},
      {"quiet", "the batch runs its captures quietly"},
      {"help", "not an option"}};
  const auto it = kReserved.find(k);
  if (it != kReserved.end()) {
    *error = "option '" + key + "' cannot be set per capture: " + it->second;
    return "";
  }
  return k;
}

void AddOption(const std::string& key, const std::string& value, ManifestEntry* entry) {
  std::string error;
  const std::string k = NormaliseOptionKey(key, &error);
  if (k.empty()) throw InputError(error);
  if (!entry->options.emplace(k, value).second) {
    throw InputError("option '" + k + "' is given twice");
  }
}

std::string JsonValueText(const json& v, const std::string& key) {
  if (v.is_string()) return v.get<std::string>();
  if (v.is_boolean()) return v.get<bool>() ? "true" : "false";
  if (v.is_number()) return v.dump();
  if (v.is_array()) {
    std::string text;
    for (const json& e : v) {
      if (!e.is_number() && !e.is_string()) {
        throw InputError("options." + key + ": array elements must be numbers or strings");
      }
      text += (text.empty() ? "" : ",") + (e.is_string() ? e.get<std::string>() : e.dump());
    }
    return text;
  }
  throw InputError("options." + key + ": must be a string, number, boolean or array");
}

ManifestEntry ParseJsonLine(const std::string& line_text) {
  const json j = ParseJson(line_text, "");  // the caller names the line; duplicates refused
  if (!j.is_object()) throw InputError("a line must be a JSON object");
  ManifestEntry entry;
  for (const auto& [key, value] : j.items()) {
    if (key == "id") {
      if (!value.is_string()) throw InputError("id must be a string");
      entry.id = value.get<std::string>();
    } else if (key == "photos") {
      if (value.is_string()) {
        entry.photos.push_back(value.get<std::string>());
      } else if (value.is_array()) {
        for (const json& p : value) {
          if (!p.is_string()) throw InputError("photos must be strings");
          entry.photos.push_back(p.get<std::string>());
        }
      } else {
        throw InputError("photos must be an array of paths (or one path)");
      }
    } else if (key == "calib") {
      if (!value.is_string() && !value.is_null()) throw InputError("calib must be a path");
      if (value.is_string()) entry.calib = value.get<std::string>();
    } else if (key == "options") {
      if (!value.is_object()) throw InputError("options must be an object");
      for (const auto& [k, v] : value.items()) AddOption(k, JsonValueText(v, k), &entry);
    } else {
      throw InputError("unknown field '" + key + "' (fields: id, photos, calib, options)");
    }
  }
  if (!j.contains("id")) throw InputError("no id");
  return entry;
}

// One CSV record (RFC 4180 quoting within a line).
std::vector<std::string> SplitCsvLine(const std::string& line) {
  std::vector<std::string> fields;
  std::string field;
  bool quoted = false, was_quoted = false;
  for (size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (quoted) {
      if (c == '"' && i + 1 < line.size() && line[i + 1] == '"') {
        field += '"';
        ++i;
      } else if (c == '"') {
        quoted = false;
      } else {
        field += c;
      }
    } else if (c == '"' && Trim(field).empty() && !was_quoted) {
      field.clear();
      quoted = was_quoted = true;
    } else if (c == ',') {
      fields.push_back(was_quoted ? field : Trim(field));
      field.clear();
      was_quoted = false;
    } else if (was_quoted && c != ' ' && c != '\t') {
      throw InputError("text after a closing quote");
    } else if (!was_quoted) {
      field += c;
    }
  }
  if (quoted) throw InputError("unterminated quote");
  fields.push_back(was_quoted ? field : Trim(field));
  return fields;
}

std::vector<std::string> SplitList(const std::string& text, char sep) {
  std::vector<std::string> items;
  std::string item;
  std::istringstream is(text);
  while (std::getline(is, item, sep)) {
    item = Trim(item);
    if (!item.empty()) items.push_back(item);
  }
  return items;
}

struct CsvColumns {
  int id = -1, photos = -1, calib = -1, options = -1;
  size_t count = 0;
};

CsvColumns ParseCsvHeader(const std::vector<std::string>& fields) {
  CsvColumns cols;
  cols.count = fields.size();
  for (size_t i = 0; i < fields.size(); ++i) {
    const std::string name = Lower(fields[i]);
    int* col = name == "id"        ? &cols.id
               : name == "photos"  ? &cols.photos
               : name == "calib"   ? &cols.calib
               : name == "options" ? &cols.options
                                   : nullptr;
    if (!col) {
      throw InputError("unknown column '" + fields[i] +
                       "' in the header (columns: id, photos, calib, options)");
    }
    if (*col >= 0) throw InputError("column '" + fields[i] + "' is named twice in the header");
    *col = static_cast<int>(i);
  }
  if (cols.id < 0 || cols.photos < 0) {
    throw InputError("the first line must be a header naming the columns, at least id,photos");
  }
  return cols;
}

ManifestEntry ParseCsvRecord(const std::vector<std::string>& fields, const CsvColumns& cols) {
  if (fields.size() != cols.count) {
    throw InputError(std::to_string(fields.size()) + " fields, but the header has " +
                     std::to_string(cols.count) + " (quote fields that hold commas)");
  }
  ManifestEntry entry;
  entry.id = fields[cols.id];
  entry.photos = SplitList(fields[cols.photos], ';');
  if (cols.calib >= 0) entry.calib = fields[cols.calib];
  if (cols.options >= 0) {
    for (const std::string& item : SplitList(fields[cols.options], ';')) {
      const size_t eq = item.find('=');
      if (eq == std::string::npos) {
        AddOption(item, "true", &entry);
      } else {
        AddOption(Trim(item.substr(0, eq)), Trim(item.substr(eq + 1)), &entry);
      }
    }
  }
  return entry;
}

bool IsSkippedLine(const std::string& line) {
  const std::string t = Trim(line);
  return t.empty() || t[0] == '#';
}

}  // namespace

bool IsFileValuedOption(const std::string& key) {
  static const char* const kKeys[] = {"camera", "mask"};
  return std::find(std::begin(kKeys), std::end(kKeys), key) != std::end(kKeys);
}

bool ManifestFormatFromName(const std::string& name, ManifestFormat* format) {
  if (name == "auto") {
    *format = ManifestFormat::kAuto;
  } else if (name == "jsonl") {
    *format = ManifestFormat::kJsonLines;
  } else if (name == "csv") {
    *format = ManifestFormat::kCsv;
  } else {
    return false;
  }
  return true;
}

Manifest ParseManifest(const std::string& text, const std::string& path, ManifestFormat format) {
  Manifest manifest;
  manifest.path = path;
  std::error_code ec;
  manifest.base_dir = fs::absolute(fs::path(path), ec).parent_path().lexically_normal().string();

  std::vector<std::string> lines;
  {
    std::istringstream is(text);
    std::string line;
    while (std::getline(is, line)) {
      if (!line.empty() && line.back() == '\r') line.pop_back();
      lines.push_back(line);
    }
    // A UTF-8 byte order mark (spreadsheet exports).
    if (!lines.empty() && lines[0].rfind("\xEF\xBB\xBF", 0) == 0) lines[0].erase(0, 3);
  }
  if (format == ManifestFormat::kAuto) {
    const std::string ext = Lower(fs::path(path).extension().string());
    if (ext == ".csv") {
      format = ManifestFormat::kCsv;
    } else if (ext == ".jsonl" || ext == ".ndjson" || ext == ".json") {
      format = ManifestFormat::kJsonLines;
    } else {
      format = ManifestFormat::kCsv;
      for (const std::string& line : lines) {
        if (IsSkippedLine(line)) continue;
        if (Trim(line)[0] == '{') format = ManifestFormat::kJsonLines;
        break;
      }
    }
  }

  std::optional<CsvColumns> columns;
  std::map<std::string, int> id_lines;  // lower-case id -> line
  for (size_t i = 0; i < lines.size(); ++i) {
    const int line_number = static_cast<int>(i) + 1;
    if (IsSkippedLine(lines[i])) continue;
    ManifestEntry entry;
    try {
      if (format == ManifestFormat::kJsonLines) {
        entry = ParseJsonLine(lines[i]);
      } else if (!columns) {
        columns = ParseCsvHeader(SplitCsvLine(lines[i]));
        continue;
      } else {
        entry = ParseCsvRecord(SplitCsvLine(lines[i]), *columns);
      }
      const std::string id_error = IdError(entry.id);
      if (!id_error.empty()) throw InputError(id_error);
      if (entry.photos.empty()) throw InputError("capture '" + entry.id + "' has no photos");
      for (const std::string& p : entry.photos) {
        if (p.empty()) throw InputError("capture '" + entry.id + "' has an empty photo path");
      }
      const auto [it, inserted] = id_lines.emplace(Lower(entry.id), line_number);
      if (!inserted) {
        throw InputError("the id '" + entry.id + "' is already used on line " +
                         std::to_string(it->second) + " (ids must be unique, ignoring case)");
      }
    } catch (const InputError& e) {
      throw InputError(Where(path, line_number) + e.what());
    }
    entry.line = line_number;
    manifest.entries.push_back(std::move(entry));
  }
  if (manifest.entries.empty()) throw InputError(path + ": the manifest lists no captures");
  return manifest;
}

Manifest ReadManifest(const std::string& path, ManifestFormat format) {
  return ParseManifest(ReadTextFile(path), path, format);
}

std::string ResolveManifestPath(const Manifest& manifest, const std::string& path) {
  const fs::path p(path);
  if (p.is_absolute()) return p.lexically_normal().string();
  return (fs::path(manifest.base_dir) / p).lexically_normal().string();
}

std::vector<std::string> UnwrapFlagArgs(const Manifest& manifest, const ManifestEntry& entry) {
  std::vector<std::string> args;
  for (const auto& [key, value] : entry.options) {
    const std::string v = IsFileValuedOption(key) ? ResolveManifestPath(manifest, value) : value;
    args.push_back("--" + key + "=" + v);
  }
  return args;
}

}  // namespace mb
