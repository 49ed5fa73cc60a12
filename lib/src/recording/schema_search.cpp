// Schema discovery by identity (qmigrate/schema_search.h).
#include "qmigrate/schema_search.h"

#include <algorithm>
#include <cstdlib>
#include <optional>
#include <string>

#include "qmigrate/error.h"

namespace qmigrate {

namespace fs = std::filesystem;

SchemaSearch default_schema_search(const fs::path& share_schemas) {
  SchemaSearch out;
  out.directories.emplace_back("./schemas");
  if (const char* env = std::getenv("QMIGRATE_SCHEMAS")) {
    std::string_view rest(env);
    while (!rest.empty()) {
      const size_t colon = rest.find(':');
      const std::string_view item = rest.substr(0, colon);
      if (!item.empty()) out.directories.emplace_back(std::string(item));
      if (colon == std::string_view::npos) break;
      rest.remove_prefix(colon + 1);
    }
  }
  if (!share_schemas.empty()) out.directories.push_back(share_schemas);
  return out;
}

Schema find_schema(std::string_view id, const SchemaSearch& search) {
  std::string looked;
  for (const fs::path& dir : search.directories) {
    looked += (looked.empty() ? "" : ", ") + dir.string();
    std::error_code ec;
    if (!fs::is_directory(dir, ec)) continue;
    std::vector<fs::path> files;
    for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
      if (it->path().extension() == ".json" && it->is_regular_file(ec)) files.push_back(it->path());
    }
    std::sort(files.begin(), files.end());
    std::optional<Schema> found;
    fs::path found_path;
    for (const fs::path& file : files) {
      std::optional<Schema> schema;
      try {
        schema = Schema::load_file(file);
      } catch (const Error&) {
        continue;  // not a schema (a relation, or broken): not a candidate
      }
      if (schema->id() != id) continue;
      if (found) {
        throw Error(Error::Kind::kInvalid, "two schemas " + std::string(id) + " in " +
                                               dir.string() + ": " + found_path.string() + " and " +
                                               file.string() +
                                               "; name one with --old-schema/--new-schema/--via");
      }
      found = std::move(schema);
      found_path = file;
    }
    if (found) return std::move(*found);
  }
  throw Error(Error::Kind::kNotFound, "no schema " + std::string(id) + " found (looked in " +
                                          (looked.empty() ? "no directory" : looked) +
                                          "); name it with --old-schema or --new-schema");
}

}  // namespace qmigrate
