// Predicate compiler, stage 2: tokens -> syntax tree, recursive descent with C precedence
// (the operator table of docs/reference.md). A chain of binary operators of one level is parsed in
// a loop and builds a left spine; every other construct that nests counts against kMaxNesting.
#include <charconv>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "relation/predicate_stages.h"

namespace qmigrate::detail {
namespace {

class Parser {
 public:
  Parser(std::string_view text, const std::vector<Token>& tokens) : text_(text), tokens_(tokens) {}

  NodePtr parse() {
    NodePtr root = parse_ternary(0);
    if (peek().kind != Tok::kEnd) {
      fail(peek().offset, "unexpected " + describe(peek()) + " after the end of the expression");
    }
    return root;
  }

 private:
  [[noreturn]] void fail(size_t offset, std::string message) const {
    fail_at(text_, offset, std::move(message));
  }
  void check_nesting(int depth) const {
    if (depth > kMaxNesting) {
      fail(peek().offset, "the expression is nested too deeply (more than " +
                              std::to_string(kMaxNesting) +
                              " levels of parentheses, unary operators, '?:' and calls)");
    }
  }

  const Token& peek(size_t ahead = 0) const {
    return tokens_[std::min(pos_ + ahead, tokens_.size() - 1)];
  }
  const Token& next() {
    const Token& t = tokens_[pos_];
    if (pos_ + 1 < tokens_.size()) ++pos_;
    return t;
  }
  bool is_op(const Token& t, std::string_view op) const {
    return t.kind == Tok::kOp && t.text == op;
  }
  static std::string describe(const Token& t) {
    switch (t.kind) {
      case Tok::kEnd:
        return "end of the expression";
      case Tok::kEnumLit:
        return "'" + t.text + "'";
      default:
        return "'" + t.text + "'";
    }
  }
  void expect(std::string_view op, std::string_view context) {
    if (!is_op(peek(), op)) {
      fail(peek().offset, "expected '" + std::string(op) + "' " + std::string(context) +
                              ", found " + describe(peek()));
    }
    next();
  }

  // ---- Parser (C precedence, docs/reference.md) ----
  NodePtr parse_ternary(int depth) {
    check_nesting(depth);
    NodePtr cond = parse_binary(0, depth);
    if (!is_op(peek(), "?")) return cond;
    const Token& q = next();
    auto node = std::make_unique<Node>();
    node->kind = Node::Kind::kCond;
    node->offset = q.offset;
    node->start = cond->start;
    node->text = "?:";
    node->kids.push_back(std::move(cond));
    node->kids.push_back(parse_ternary(depth + 1));  // C: the middle operand is an expression
    expect(":", "of '?:'");
    node->kids.push_back(parse_ternary(depth + 1));  // right-associative
    return node;
  }

  static int binary_level(const Token& t) {
    if (t.kind != Tok::kOp) return -1;
    static const std::map<std::string, int, std::less<>> kLevels = {
        {"||", 0}, {"&&", 1}, {"|", 2},  {"^", 3}, {"&", 4},  {"==", 5},
        {"!=", 5}, {"<", 6},  {"<=", 6}, {">", 6}, {">=", 6}, {"<<", 7},
        {">>", 7}, {"+", 8},  {"-", 8},  {"*", 9}, {"/", 9},  {"%", 9}};
    auto it = kLevels.find(t.text);
    return it == kLevels.end() ? -1 : it->second;
  }

  NodePtr parse_binary(int level, int depth) {
    if (level > 9) return parse_unary(depth);
    NodePtr lhs = parse_binary(level + 1, depth);
    while (binary_level(peek()) == level) {
      const Token& op = next();
      NodePtr rhs = parse_binary(level + 1, depth);
      auto node = std::make_unique<Node>();
      node->kind = Node::Kind::kBinary;
      node->offset = op.offset;
      node->start = lhs->start;
      node->text = op.text;
      node->kids.push_back(std::move(lhs));
      node->kids.push_back(std::move(rhs));
      lhs = std::move(node);
    }
    return lhs;
  }

  NodePtr parse_unary(int depth) {
    check_nesting(depth);
    const Token& t = peek();
    if (is_op(t, "-") && peek(1).kind == Tok::kInt) {
      // A negative literal, so that INT64_MIN can be written.
      const Token& minus = next();
      const Token& lit = next();
      auto node = int_literal(lit, true);
      node->start = minus.offset;
      return node;
    }
    if (is_op(t, "-") || is_op(t, "!") || is_op(t, "~")) {
      const Token& op = next();
      auto node = std::make_unique<Node>();
      node->kind = Node::Kind::kUnary;
      node->offset = node->start = op.offset;
      node->text = op.text;
      node->kids.push_back(parse_unary(depth + 1));
      return node;
    }
    return parse_primary(depth);
  }

  NodePtr int_literal(const Token& lit, bool negative) {
    uint64_t magnitude = 0;
    auto [ptr, ec] = std::from_chars(lit.text.data(), lit.text.data() + lit.text.size(), magnitude);
    const uint64_t limit = negative ? uint64_t{1} << 63 : (uint64_t{1} << 63) - 1;
    if (ec != std::errc() || magnitude > limit) {
      fail(lit.offset, "integer literal " + std::string(negative ? "-" : "") + lit.text +
                           " is outside the int64 range");
    }
    auto node = std::make_unique<Node>();
    node->kind = Node::Kind::kInt;
    node->offset = node->start = lit.offset;
    // Two's complement negation of the magnitude; exact for INT64_MIN.
    node->value = negative ? static_cast<int64_t>(~magnitude + 1) : static_cast<int64_t>(magnitude);
    return node;
  }

  NodePtr parse_primary(int depth) {
    const Token& t = next();
    auto node = std::make_unique<Node>();
    node->offset = node->start = t.offset;
    switch (t.kind) {
      case Tok::kInt:
        return int_literal(t, false);
      case Tok::kEnumLit:
        node->kind = Node::Kind::kEnumLit;
        node->text = t.text;
        return node;
      case Tok::kIdent:
        if (t.text == "true" || t.text == "false") {
          node->kind = Node::Kind::kBool;
          node->value = t.text == "true";
          return node;
        }
        if (t.text == "old" || t.text == "new") {
          node->kind = Node::Kind::kRef;
          node->is_old = t.text == "old";
          expect(".", "after '" + t.text + "'");
          const Token& name = next();
          if (name.kind != Tok::kIdent) {
            fail(name.offset,
                 "expected a feature name after '" + t.text + ".', found " + describe(name));
          }
          node->text = name.text;
          return node;
        }
        if (is_op(peek(), "(")) {
          const Function* fn = find_function(t.text);
          if (!fn) {
            fail(t.offset, "unknown function '" + t.text +
                               "' (known: abs, min, max, popcount, bit, lowest_bit, highest_bit)");
          }
          node->kind = Node::Kind::kCall;
          node->text = t.text;
          next();  // (
          if (!is_op(peek(), ")")) {
            while (true) {
              node->kids.push_back(parse_ternary(depth + 1));
              if (!is_op(peek(), ",")) break;
              next();
            }
          }
          expect(")", "to close the arguments of '" + t.text + "'");
          if (node->kids.size() != fn->arity) {
            fail(t.offset, "function '" + t.text + "' takes " + std::to_string(fn->arity) +
                               (fn->arity == 1 ? " argument" : " arguments") + ", got " +
                               std::to_string(node->kids.size()));
          }
          return node;
        }
        fail(t.offset, "unknown name '" + t.text + "'; write old." + t.text + " or new." + t.text);
      case Tok::kOp:
        if (t.text == "(") {
          NodePtr inner = parse_ternary(depth + 1);
          expect(")", "to close '('");
          inner->start = t.offset;
          return inner;
        }
        fail(t.offset, "expected an operand, found " + describe(t));
      case Tok::kEnd:
        fail(t.offset, "unexpected end of the expression");
    }
    fail(t.offset, "unexpected token");
  }

  std::string_view text_;
  const std::vector<Token>& tokens_;
  size_t pos_ = 0;
};

}  // namespace

Node::~Node() {
  // Detach the subtrees and free them from a worklist: each node freed here has no kids left,
  // so destruction never recurses.
  std::vector<NodePtr> pending;
  for (NodePtr& kid : kids) pending.push_back(std::move(kid));
  while (!pending.empty()) {
    NodePtr n = std::move(pending.back());
    pending.pop_back();
    for (NodePtr& kid : n->kids) pending.push_back(std::move(kid));
    n->kids.clear();
  }
}

NodePtr parse(std::string_view text, const std::vector<Token>& tokens) {
  return Parser(text, tokens).parse();
}

}  // namespace qmigrate::detail
