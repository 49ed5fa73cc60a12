// Internal: the name rules of schemas, features and relations, checked by hand (std::regex
// recurses per character and overflows the stack on a name of a few tens of thousands).
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace qmigrate::detail {

// Longest feature name, schema name or "name@version" id accepted. Real names are short; the
// limit keeps every message that quotes a name readable and bounds the work per name.
inline constexpr size_t kMaxNameLength = 256;

// [A-Za-z_][A-Za-z0-9_]*, at most kMaxNameLength characters.
bool is_identifier(std::string_view text);

// [a-z0-9_-]+, at most kMaxNameLength characters.
bool is_schema_name(std::string_view text);

struct SchemaId {
  std::string name;
  int64_t version = 0;
};

// "name@version": a schema name, '@', a version >= 1 written without leading zeros that fits
// int64; at most kMaxNameLength characters in all. nullopt for anything else.
std::optional<SchemaId> parse_schema_id(std::string_view text);

// The text quoted in a message: `text` itself, or its first 40 characters and the length.
std::string quoted_name(std::string_view text);

}  // namespace qmigrate::detail
