// Parsing JSON that comes from a file or a database row (it may be damaged or hostile): the
// size and the nesting depth are checked before nlohmann::json sees the text, and parse errors
// become one Error sentence instead of the library's exception text.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

namespace qmigrate::migration {

inline constexpr size_t kMaxJsonBytes = size_t{256} << 20;
inline constexpr size_t kMaxJsonDepth = 64;

// The byte offset at which `text` opens its (max_depth + 1)-th nested array or object, or
// npos. Brackets inside strings do not count.
size_t depth_exceeded_at(std::string_view text, size_t max_depth);

// Throws Error (kCorruption) "WHAT: ..." for text over kMaxJsonBytes, deeper than
// kMaxJsonDepth, or not JSON (with the byte offset).
nlohmann::json parse_untrusted_json(std::string_view text, const std::string& what);

}  // namespace qmigrate::migration
