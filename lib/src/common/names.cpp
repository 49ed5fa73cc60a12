#include "common/names.h"

#include <charconv>

namespace qmigrate::detail {
namespace {

bool is_ascii_letter(char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z'); }
bool is_digit(char c) { return c >= '0' && c <= '9'; }

}  // namespace

bool is_identifier(std::string_view text) {
  if (text.empty() || text.size() > kMaxNameLength) return false;
  if (!is_ascii_letter(text[0]) && text[0] != '_') return false;
  for (char c : text)
    if (!is_ascii_letter(c) && !is_digit(c) && c != '_') return false;
  return true;
}

bool is_schema_name(std::string_view text) {
  if (text.empty() || text.size() > kMaxNameLength) return false;
  for (char c : text)
    if (!(c >= 'a' && c <= 'z') && !is_digit(c) && c != '_' && c != '-') return false;
  return true;
}

std::optional<SchemaId> parse_schema_id(std::string_view text) {
  if (text.size() > kMaxNameLength) return std::nullopt;
  const size_t at = text.find('@');
  if (at == std::string_view::npos) return std::nullopt;
  const std::string_view name = text.substr(0, at);
  const std::string_view version = text.substr(at + 1);
  if (!is_schema_name(name) || version.empty() || version[0] == '0') return std::nullopt;
  for (char c : version)
    if (!is_digit(c)) return std::nullopt;
  SchemaId id{std::string(name), 0};
  const auto [end, ec] =
      std::from_chars(version.data(), version.data() + version.size(), id.version);
  if (ec != std::errc() || end != version.data() + version.size()) return std::nullopt;
  return id;
}

std::string quoted_name(std::string_view text) {
  constexpr size_t kShown = 40;
  if (text.size() <= kShown) return std::string(text);
  return std::string(text.substr(0, kShown)) + "... (" + std::to_string(text.size()) +
         " characters)";
}

}  // namespace qmigrate::detail
