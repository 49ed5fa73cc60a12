// Predicate compiler, stage 1: text -> tokens (predicate_stages.h).
#include <string>
#include <string_view>
#include <vector>

#include "relation/predicate_stages.h"

namespace qmigrate::detail {
namespace {

bool is_ident_start(char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_'; }
bool is_ident_char(char c) { return is_ident_start(c) || (c >= '0' && c <= '9'); }
bool is_digit(char c) { return c >= '0' && c <= '9'; }

}  // namespace

std::vector<Token> lex(std::string_view text) {
  std::vector<Token> tokens;
  auto fail = [&](size_t offset, std::string message) {
    fail_at(text, offset, std::move(message));
  };
  size_t i = 0;
  while (true) {
    while (i < text.size() &&
           (text[i] == ' ' || text[i] == '\t' || text[i] == '\n' || text[i] == '\r')) {
      ++i;
    }
    if (i >= text.size()) break;
    const char c = text[i];
    const size_t start = i;
    if (is_digit(c)) {
      while (i < text.size() && is_digit(text[i])) ++i;
      if (i < text.size() && is_ident_char(text[i])) {
        fail(start, "malformed number '" + std::string(text.substr(start, i + 1 - start)) +
                        "' (integer literals are decimal)");
      }
      if (text[start] == '0' && i - start > 1) {
        fail(start, "integer literal '" + std::string(text.substr(start, i - start)) +
                        "' has a leading zero (literals are decimal)");
      }
      tokens.push_back({Tok::kInt, std::string(text.substr(start, i - start)), start});
    } else if (is_ident_start(c)) {
      while (i < text.size() && is_ident_char(text[i])) ++i;
      tokens.push_back({Tok::kIdent, std::string(text.substr(start, i - start)), start});
    } else if (c == '\'') {
      const size_t close = text.find('\'', i + 1);
      if (close == std::string_view::npos) fail(start, "unterminated enum literal");
      tokens.push_back({Tok::kEnumLit, std::string(text.substr(i + 1, close - i - 1)), start});
      i = close + 1;
    } else if (c == '"') {
      fail(start, "enum literals are written in single quotes ('V')");
    } else {
      static constexpr std::string_view kTwo[] = {"<<", ">>", "<=", ">=", "==", "!=", "&&", "||"};
      std::string_view op;
      for (std::string_view two : kTwo) {
        if (text.substr(i, 2) == two) op = two;
      }
      if (op.empty() && std::string_view("+-*/%<>!~&^|?:(),.").find(c) != std::string_view::npos) {
        op = text.substr(i, 1);
      }
      if (op.empty()) {
        if (c == '=') fail(start, "'=' is not an operator; write '==' to compare");
        std::string shown =
            (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7F)
                ? "character"
                : "character '" + std::string(1, c) + "'";
        fail(start, "unexpected " + shown);
      }
      tokens.push_back({Tok::kOp, std::string(op), start});
      i += op.size();
    }
  }
  tokens.push_back({Tok::kEnd, "", text.size()});
  return tokens;
}

}  // namespace qmigrate::detail
