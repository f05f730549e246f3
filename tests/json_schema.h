#pragma once
// A checker for the JSON Schemas in docs/formats/, for tests: the subset of
// draft 2020-12 those schemas use (type, enum, properties, required,
// additionalProperties, items, minItems, maxItems, minimum, maximum,
// exclusiveMinimum, $ref to "#/$defs/..." or to another file of the folder,
// and the annotations $schema, $id, $defs, title, description). A keyword
// outside the subset is reported as a problem, so that a schema cannot state
// something the tests do not check.

#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace mb::testing {

class SchemaChecker {
 public:
  // `folder` holds the schema files.
  explicit SchemaChecker(std::string folder);

  // Every way `value` breaks the schema of `schema_file`, as "<path>: <problem>"
  // (path like "/maps/0/coverage"); empty when it conforms.
  std::vector<std::string> Check(const nlohmann::json& value, const std::string& schema_file);

  // The properties the schema declares (at any depth, through $refs) that
  // `value` does not have: for a value with every optional part filled in,
  // the schema's fields that nothing writes.
  std::vector<std::string> Unwritten(const nlohmann::json& value, const std::string& schema_file);

 private:
  const nlohmann::json& File(const std::string& name);
  // The schema a $ref points to, and the file it is in.
  const nlohmann::json& Resolve(const std::string& ref, std::string* file);
  void Walk(const nlohmann::json& value, const nlohmann::json& schema, std::string file,
            const std::string& path, bool unwritten, std::vector<std::string>* problems);

  std::string folder_;
  std::map<std::string, nlohmann::json> files_;
};

}  // namespace mb::testing
