// Internal: the four stages of the predicate compiler (predicate.h), one unit each:
//   predicate_lexer.cpp    text -> tokens
//   predicate_parser.cpp   tokens -> syntax tree (C precedence)
//   predicate_checker.cpp  names resolved, types checked (docs/reference.md's typing rules)
//   predicate_codegen.cpp  tree -> bytecode for the stack machine (predicate_vm.cpp)
//
// Depth: every stage but the parser's binary loop recurses on the tree. Parentheses, unary
// operators, `?:` and function calls each count one level, limited to kMaxNesting; a chain of
// binary operators (`1+1+...+1`, `a || b || ...`) is a left spine of any length that the
// checker, the code generator and the destructor walk in a loop. So native stack use is bounded
// by kMaxNesting times the 10 precedence levels, whatever the length of the text.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "relation/predicate.h"

namespace qmigrate::detail {

// Levels of parentheses, unary operators, `?:` and function calls an expression may nest.
inline constexpr int kMaxNesting = 200;

enum class Tok { kInt, kIdent, kEnumLit, kOp, kEnd };

struct Token {
  Tok kind;
  std::string text;  // digits, identifier, literal without quotes, or operator
  size_t offset;     // byte offset in the expression
};

struct Node {
  enum class Kind { kInt, kBool, kEnumLit, kRef, kUnary, kBinary, kCond, kCall };
  Kind kind = Kind::kInt;
  size_t offset = 0;  // the operator, function name, literal or reference
  size_t start = 0;   // the leftmost character of the whole node
  int64_t value = 0;  // kInt, kBool
  std::string text;   // operator, function or feature name, enum literal
  bool is_old = false;
  size_t feature = 0;  // kRef: index into scope.old_features or scope.new_features
  ValueType type = ValueType::kInt;
  bool reads_old = false;  // the node or a descendant is an old.X
  std::vector<std::unique_ptr<Node>> kids;

  Node() = default;
  Node(const Node&) = delete;
  Node& operator=(const Node&) = delete;
  // Iterative, so that a long binary chain does not recurse once per operator.
  ~Node();
};
using NodePtr = std::unique_ptr<Node>;

// A built-in function of the language.
struct Function {
  std::string_view name;
  size_t arity;
  OpCode op;
};
const Function* find_function(std::string_view name);

// Throws PredicateError at byte `offset` of `text` (column in code points).
[[noreturn]] void fail_at(std::string_view text, size_t offset, std::string message);

const char* type_phrase(ValueType t);

// The feature an old.X/new.X node refers to (after check()).
inline const Feature& referenced_feature(const Node& ref, const PredicateScope& scope) {
  return ref.is_old ? scope.old_features[ref.feature] : scope.new_features[ref.feature];
}

// The leaves of an enum-typed expression: references and literals, through any `?:`.
void enum_leaves(const Node& n, std::vector<const Node*>& features,
                 std::vector<const Node*>& literals);

// The stages. Each throws PredicateError.
std::vector<Token> lex(std::string_view text);
NodePtr parse(std::string_view text, const std::vector<Token>& tokens);

struct CheckedNames {
  std::vector<size_t> new_read;  // indices into scope.new_features, ascending, unique
  std::vector<size_t> old_read;  // indices into scope.old_features, ascending, unique
};
// Resolves references and sets every node's type and reads_old.
CheckedNames check(std::string_view text, Node& root, const PredicateScope& scope);

// Bytecode for a checked tree; slots as documented on Program.
Program generate(std::string_view text, const Node& root, const PredicateScope& scope,
                 const std::vector<size_t>& new_read);

}  // namespace qmigrate::detail
