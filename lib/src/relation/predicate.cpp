// The predicate language (docs/reference.md, "Predicate language"): the compiler's entry points,
// gluing its stages (predicate_stages.h) together, and the helpers they share.
#include "relation/predicate.h"

#include <string>

#include "relation/predicate_stages.h"

namespace qmigrate::detail {

int column_of(std::string_view text, size_t offset) {
  int column = 1;
  for (size_t i = 0; i < offset && i < text.size(); ++i) {
    // Count code points: skip UTF-8 continuation bytes.
    if ((static_cast<unsigned char>(text[i]) & 0xC0) != 0x80) ++column;
  }
  return column;
}

void fail_at(std::string_view text, size_t offset, std::string message) {
  throw PredicateError{column_of(text, offset), std::move(message)};
}

const char* type_phrase(ValueType t) {
  switch (t) {
    case ValueType::kInt:
      return "an integer";
    case ValueType::kBool:
      return "a boolean";
    case ValueType::kEnum:
      return "an enum";
  }
  return "?";
}

namespace {

constexpr Function kFunctions[] = {
    {"abs", 1, OpCode::kAbs},
    {"min", 2, OpCode::kMin},
    {"max", 2, OpCode::kMax},
    {"popcount", 1, OpCode::kPopcount},
    {"bit", 2, OpCode::kBit},
    {"lowest_bit", 1, OpCode::kLowestBit},
    {"highest_bit", 1, OpCode::kHighestBit},
};

CompiledPredicate compile(std::string_view text, const PredicateScope& scope,
                          bool require_boolean) {
  const NodePtr root = parse(text, lex(text));
  CheckedNames names = check(text, *root, scope);
  if (require_boolean && root->type != ValueType::kBool) {
    fail_at(text, root->start,
            std::string("a \"where\" predicate must be boolean, but this one is ") +
                type_phrase(root->type));
  }
  if (root->type == ValueType::kEnum) {
    fail_at(text, root->start, "the expression is an enum; compare it with '==' or '!='");
  }
  CompiledPredicate out;
  out.type = root->type;
  out.program = generate(text, *root, scope, names.new_read);
  out.new_features = std::move(names.new_read);
  out.old_features_read = std::move(names.old_read);
  return out;
}

}  // namespace

const Function* find_function(std::string_view name) {
  for (const Function& f : kFunctions) {
    if (f.name == name) return &f;
  }
  return nullptr;
}

CompiledPredicate compile_expression(std::string_view text, const PredicateScope& scope) {
  return compile(text, scope, false);
}

CompiledPredicate compile_predicate(std::string_view text, const PredicateScope& scope) {
  return compile(text, scope, true);
}

}  // namespace qmigrate::detail
