#include "core/json_util.h"

#include <cmath>
#include <set>
#include <vector>

#include "core/error.h"
#include "core/file_util.h"

namespace mb {

namespace {

template <typename J>
J ParseJsonAs(const std::string& text, const std::string& where) {
  // The keys seen so far in each object being parsed, innermost last: JSON
  // leaves duplicate keys undefined and nlohmann keeps the last value, so a
  // second "fx" would silently win.
  std::vector<std::set<std::string>> keys;
  std::string duplicate;
  auto track = [&](int /*depth*/, typename J::parse_event_t event, J& parsed) {
    if (event == J::parse_event_t::object_start) keys.emplace_back();
    if (event == J::parse_event_t::object_end && !keys.empty()) keys.pop_back();
    if (event == J::parse_event_t::key && !keys.empty() && duplicate.empty()) {
      const std::string key = parsed.template get<std::string>();
      if (!keys.back().insert(key).second) duplicate = key;
    }
    return true;
  };
  const std::string prefix = where.empty() ? "" : where + ": ";
  J json;
  try {
    json = J::parse(text, track);
  } catch (const typename J::exception& e) {  // parse_error, or out_of_range for 1e999
    throw InputError(prefix + "not valid JSON: " + e.what());
  }
  if (!duplicate.empty()) {
    throw InputError(prefix + "not valid JSON: the key '" + duplicate +
                     "' is given twice in one object");
  }
  return json;
}

}  // namespace

Json ParseJson(const std::string& text, const std::string& where) {
  return ParseJsonAs<Json>(text, where);
}

nlohmann::ordered_json ParseOrderedJson(const std::string& text, const std::string& where) {
  return ParseJsonAs<nlohmann::ordered_json>(text, where);
}

Json ReadJsonFile(const std::string& path) { return ParseJson(ReadTextFile(path), path); }

const Json& JsonField(const Json& j, const char* key, const std::string& where) {
  if (!j.is_object() || !j.contains(key)) {
    throw InputError(where + ": missing field '" + key + "'");
  }
  return j.at(key);
}

double JsonNumber(const Json& j, const char* key, const std::string& where) {
  const Json& v = JsonField(j, key, where);
  if (!v.is_number()) throw InputError(where + ": field '" + key + "' must be a number");
  const double d = v.get<double>();
  if (!std::isfinite(d)) throw InputError(where + ": field '" + key + "' is not finite");
  return d;
}

namespace {

template <int N>
Eigen::Matrix<double, N, 1> JsonVector(const Json& j, const char* key, const std::string& where) {
  const std::string shape = "must be an array of " + std::to_string(N) + " numbers";
  if (!j.is_object() || !j.contains(key) || !j.at(key).is_array() || j.at(key).size() != N) {
    throw InputError(where + ": field '" + key + "' " + shape);
  }
  Eigen::Matrix<double, N, 1> v;
  for (int i = 0; i < N; ++i) {
    if (!j.at(key)[i].is_number()) throw InputError(where + ": field '" + key + "' " + shape);
    v[i] = j.at(key)[i].get<double>();
  }
  if (!v.allFinite()) throw InputError(where + ": field '" + key + "' is not finite");
  return v;
}

}  // namespace

Eigen::Vector2d JsonVector2(const Json& j, const char* key, const std::string& where) {
  return JsonVector<2>(j, key, where);
}

Eigen::Vector3d JsonVector3(const Json& j, const char* key, const std::string& where) {
  return JsonVector<3>(j, key, where);
}

Json ToJson(const Eigen::Vector2d& v) { return Json::array({v.x(), v.y()}); }
Json ToJson(const Eigen::Vector3d& v) { return Json::array({v.x(), v.y(), v.z()}); }
Json FiniteOrNull(double v) { return std::isfinite(v) ? Json(v) : Json(); }

std::string NonFiniteField(const Json& j) {
  if (j.is_number_float()) return std::isfinite(j.get<double>()) ? "" : "/";
  if (j.is_object()) {
    for (auto it = j.begin(); it != j.end(); ++it) {
      const std::string inner = NonFiniteField(it.value());
      if (!inner.empty()) return "/" + it.key() + (inner == "/" ? "" : inner);
    }
  } else if (j.is_array()) {
    for (size_t i = 0; i < j.size(); ++i) {
      const std::string inner = NonFiniteField(j[i]);
      if (!inner.empty()) return "/" + std::to_string(i) + (inner == "/" ? "" : inner);
    }
  }
  return "";
}

std::string FiniteJsonText(const Json& j, const std::string& path) {
  const std::string field = NonFiniteField(j);
  if (!field.empty()) {
    throw OutcomeError(path + ": the value of " + field +
                       " is not a finite number, so the file is not written (this is a bug: "
                       "please report it with the command that led to it)");
  }
  return j.dump(2) + "\n";
}

}  // namespace mb
