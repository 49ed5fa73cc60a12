// Internal: the "table" rule (docs/reference.md): an explicit relation given as rows of
// new values and old values, typically learned from a recorded log.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "qmigrate/schema.h"
#include "relation/relation_impl.h"

namespace qmigrate::detail {

// Parses the body of "table" at JSON path `path` ("$.rules[3].table") into `rule`, whose old
// features are `old_listed` in the order of its "old" (rows list old values in that order).
// Sets rule.new_features/new_defs (ascending), table_rows, table_lookup, table_otherwise_any.
// Throws Error(kInvalid) naming `origin`, the rule and the row index.
void parse_table(const nlohmann::json& body, const std::string& path,
                 const std::vector<size_t>& old_listed, const Schema& to, Rule& rule,
                 const std::string& origin);

}  // namespace qmigrate::detail
