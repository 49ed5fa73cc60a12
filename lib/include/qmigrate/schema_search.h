// Finding a schema by its identity ("name@version" in the file's own fields, not its file
// name): the schemas a relation names (from, to, and the steps of a chain) are looked up in
// ./schemas, then the directories of $QMIGRATE_SCHEMAS (colon-separated), then the installed
// share directory's schemas/.
#pragma once

#include <filesystem>
#include <string_view>
#include <vector>

#include "qmigrate/schema.h"

namespace qmigrate {

struct SchemaSearch {
  // Searched in order; the first directory holding a match is used.
  std::vector<std::filesystem::path> directories;
};

// ./schemas, then $QMIGRATE_SCHEMAS, then `share_schemas` (skipped when empty).
SchemaSearch default_schema_search(const std::filesystem::path& share_schemas);

// The schema whose id is `id`, from the first directory with a *.json file of that identity.
// Files that are not valid schemas are skipped. Throws Error(kNotFound) saying where it looked,
// or Error(kInvalid) when one directory holds two files of that identity (naming both).
Schema find_schema(std::string_view id, const SchemaSearch& search);

}  // namespace qmigrate
