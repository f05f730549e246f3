#pragma once
// Reading and writing the JSON files mirrorball exchanges (calibrations,
// reports, manifests, detections), with messages that name the file and the
// field, as bad input must (core/error.h). Each format's own reader and
// writer lives beside its type (to_json / from_json); these are the pieces
// they share.

#include <string>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

namespace mb {

using Json = nlohmann::json;  // insertion order is not kept (sorted keys)

// The document in `text`; throws InputError "<where>: not valid JSON: ..."
// (without "<where>: " when `where` is empty)
// (numbers out of range, such as 1e999, and a key given twice in one object
// included).
Json ParseJson(const std::string& text, const std::string& where);
// The same, keeping the keys' order.
nlohmann::ordered_json ParseOrderedJson(const std::string& text, const std::string& where);
// ReadTextFile (core/file_util.h: the file counts as an input) and ParseJson.
Json ReadJsonFile(const std::string& path);

// Field `key` of object `j`; throws InputError "<where>: missing field 'key'"
// (also when `j` is not an object).
const Json& JsonField(const Json& j, const char* key, const std::string& where);
// A finite number; InputError "<where>: field 'key' must be a number" or
// "... is not finite".
double JsonNumber(const Json& j, const char* key, const std::string& where);
// Arrays of 2 or 3 finite numbers; InputError "<where>: field 'key' must be
// an array of N numbers" or "... is not finite".
Eigen::Vector2d JsonVector2(const Json& j, const char* key, const std::string& where);
Eigen::Vector3d JsonVector3(const Json& j, const char* key, const std::string& where);

// [x, y] and [x, y, z].
Json ToJson(const Eigen::Vector2d& v);
Json ToJson(const Eigen::Vector3d& v);
// The number, or null when it is NaN or infinite (JSON has neither).
Json FiniteOrNull(double v);

// The JSON pointer ("/balls/0/center_in_cam/2") of the first NaN or infinite
// number in `j`, or "" when every number is finite. Such a number would be
// written as null, which no reader of our files expects.
std::string NonFiniteField(const Json& j);
// `j` as text (indented by 2, newline-terminated) for the file `path`;
// throws OutcomeError naming the file and the field when NonFiniteField finds
// one, so that a file we write never holds a silent null.
std::string FiniteJsonText(const Json& j, const std::string& path);

}  // namespace mb
