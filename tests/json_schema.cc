#include "tests/json_schema.h"

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>

namespace mb::testing {
namespace {

using nlohmann::json;

bool HasType(const json& v, const std::string& type) {
  if (type == "object") return v.is_object();
  if (type == "array") return v.is_array();
  if (type == "string") return v.is_string();
  if (type == "boolean") return v.is_boolean();
  if (type == "null") return v.is_null();
  if (type == "number") return v.is_number();
  if (type == "integer") {
    return v.is_number_integer() ||
           (v.is_number_float() && std::floor(v.get<double>()) == v.get<double>());
  }
  return false;
}

const std::set<std::string>& Supported() {
  static const std::set<std::string> keys = {"$schema",
                                             "$id",
                                             "$defs",
                                             "$ref",
                                             "title",
                                             "description",
                                             "type",
                                             "enum",
                                             "required",
                                             "properties",
                                             "additionalProperties",
                                             "items",
                                             "minItems",
                                             "maxItems",
                                             "minimum",
                                             "maximum",
                                             "exclusiveMinimum"};
  return keys;
}

}  // namespace

SchemaChecker::SchemaChecker(std::string folder) : folder_(std::move(folder)) {}

const json& SchemaChecker::File(const std::string& name) {
  auto it = files_.find(name);
  if (it != files_.end()) return it->second;
  std::ifstream in(folder_ + "/" + name);
  if (!in) throw std::runtime_error("cannot read schema " + folder_ + "/" + name);
  std::stringstream text;
  text << in.rdbuf();
  return files_[name] = json::parse(text.str());
}

const json& SchemaChecker::Resolve(const std::string& ref, std::string* file) {
  const size_t hash = ref.find('#');
  if (hash != 0) *file = ref.substr(0, hash);
  const json* node = &File(*file);
  if (hash == std::string::npos) return *node;
  return node->at(json::json_pointer(ref.substr(hash + 1)));
}

void SchemaChecker::Walk(const json& value, const json& schema, std::string file,
                         const std::string& path, bool unwritten,
                         std::vector<std::string>* problems) {
  const std::string where = path.empty() ? "/" : path;
  auto problem = [&](const std::string& text) { problems->push_back(where + ": " + text); };
  for (const auto& item : schema.items()) {
    if (!Supported().count(item.key())) problem("schema keyword '" + item.key() + "' not checked");
  }
  if (schema.contains("$ref")) {
    const json& target = Resolve(schema.at("$ref").get<std::string>(), &file);
    Walk(value, target, file, path, unwritten, problems);
  }
  if (unwritten) {
    if (!value.is_object() || !schema.contains("properties")) {
      if (value.is_array() && schema.contains("items")) {
        for (size_t i = 0; i < value.size(); ++i) {
          Walk(value[i], schema.at("items"), file, path + "/" + std::to_string(i), true, problems);
        }
      }
      return;
    }
    for (const auto& [key, sub] : schema.at("properties").items()) {
      if (!value.contains(key)) {
        problems->push_back(path + "/" + key);
      } else {
        Walk(value.at(key), sub, file, path + "/" + key, true, problems);
      }
    }
    return;
  }
  if (schema.contains("type")) {
    const json& t = schema.at("type");
    bool ok = false;
    for (const json& name : t.is_array() ? t : json::array({t})) ok |= HasType(value, name);
    if (!ok) problem("is " + std::string(value.type_name()) + ", not " + t.dump());
  }
  if (schema.contains("enum")) {
    bool found = false;
    for (const json& e : schema.at("enum")) found |= e == value;
    if (!found) problem(value.dump() + " is not one of " + schema.at("enum").dump());
  }
  if (value.is_number()) {
    const double x = value.get<double>();
    if (schema.contains("minimum") && x < schema.at("minimum").get<double>()) {
      problem(value.dump() + " < minimum " + schema.at("minimum").dump());
    }
    if (schema.contains("maximum") && x > schema.at("maximum").get<double>()) {
      problem(value.dump() + " > maximum " + schema.at("maximum").dump());
    }
    if (schema.contains("exclusiveMinimum") && !(x > schema.at("exclusiveMinimum").get<double>())) {
      problem(value.dump() + " <= exclusiveMinimum " + schema.at("exclusiveMinimum").dump());
    }
  }
  if (value.is_array()) {
    if (schema.contains("minItems") && value.size() < schema.at("minItems").get<size_t>()) {
      problem("fewer than " + schema.at("minItems").dump() + " items");
    }
    if (schema.contains("maxItems") && value.size() > schema.at("maxItems").get<size_t>()) {
      problem("more than " + schema.at("maxItems").dump() + " items");
    }
    if (schema.contains("items")) {
      for (size_t i = 0; i < value.size(); ++i) {
        Walk(value[i], schema.at("items"), file, path + "/" + std::to_string(i), false, problems);
      }
    }
  }
  if (value.is_object()) {
    if (schema.contains("required")) {
      for (const json& key : schema.at("required")) {
        if (!value.contains(key.get<std::string>())) problem("missing " + key.dump());
      }
    }
    const json properties = schema.value("properties", json::object());
    for (const auto& [key, v] : value.items()) {
      if (properties.contains(key)) {
        Walk(v, properties.at(key), file, path + "/" + key, false, problems);
      } else if (schema.contains("additionalProperties")) {
        const json& extra = schema.at("additionalProperties");
        if (extra.is_boolean()) {
          if (!extra.get<bool>()) problem("unknown field \"" + key + "\"");
        } else {
          Walk(v, extra, file, path + "/" + key, false, problems);
        }
      }
    }
  }
}

std::vector<std::string> SchemaChecker::Check(const json& value, const std::string& schema_file) {
  std::vector<std::string> problems;
  Walk(value, File(schema_file), schema_file, "", false, &problems);
  return problems;
}

std::vector<std::string> SchemaChecker::Unwritten(const json& value,
                                                  const std::string& schema_file) {
  std::vector<std::string> missing;
  Walk(value, File(schema_file), schema_file, "", true, &missing);
  return missing;
}

}  // namespace mb::testing
