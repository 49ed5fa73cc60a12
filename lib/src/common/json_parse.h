// Internal: parsing JSON a user or another program wrote. Refuses what nlohmann alone would
// accept or report badly: nesting deeper than a limit (refused as soon as it is reached, so no
// recursion ever sees it), a key given twice in one object (nlohmann keeps the last one
// silently), numbers beyond float64 (1e400). Every failure is one Error(kInvalid) sentence that
// names the origin and the place (line and column, or a JSON path); no nlohmann exception
// escapes.
#pragma once

#include <cstddef>
#include <string_view>

#include <nlohmann/json.hpp>

namespace qmigrate::detail {

struct JsonLimits {
  // Deepest nesting of arrays and objects accepted. The documents qmigrate reads (schemas,
  // relations, lineage) nest at most 5 levels. Default: 64.
  size_t max_depth = 64;
};

// `origin` names the document in messages (a file name, "table 't' lineage").
nlohmann::json parse_json(std::string_view text, std::string_view origin,
                          const JsonLimits& limits = {});

// "$", "$.state[2].name", "$[\"odd key\"]": the path text of JSON paths in messages.
std::string json_path_key(const std::string& parent, std::string_view key);
std::string json_path_index(const std::string& parent, size_t index);

}  // namespace qmigrate::detail
