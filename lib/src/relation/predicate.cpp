// The predicate language (docs/reference.md, "Predicate language"): lexer, recursive-descent parser
// with C precedence, static type checker, and code generator for the stack machine in Program::run.
#include "relation/predicate.h"

#include <algorithm>
#include <bit>
#include <cassert>
#include <charconv>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <unordered_map>
#include <utility>

namespace qmigrate::detail {

int column_of(std::string_view text, size_t offset) {
  int column = 1;
  for (size_t i = 0; i < offset && i < text.size(); ++i) {
    // Count code points: skip UTF-8 continuation bytes.
    if ((static_cast<unsigned char>(text[i]) & 0xC0) != 0x80) ++column;
  }
  return column;
}

namespace {

// Deep nesting would exhaust the native stack of the recursive parser; no sane predicate
// comes near this.
constexpr int kMaxNesting = 200;

enum class Tok { kInt, kIdent, kEnumLit, kOp, kEnd };

struct Token {
  Tok kind;
  std::string text;  // digits, identifier, literal without quotes, or operator
  size_t offset;     // byte offset in the expression
};

bool is_ident_start(char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_'; }
bool is_ident_char(char c) { return is_ident_start(c) || (c >= '0' && c <= '9'); }
bool is_digit(char c) { return c >= '0' && c <= '9'; }

struct Function {
  std::string_view name;
  size_t arity;
  OpCode op;
};
constexpr Function kFunctions[] = {
    {"abs", 1, OpCode::kAbs},
    {"min", 2, OpCode::kMin},
    {"max", 2, OpCode::kMax},
    {"popcount", 1, OpCode::kPopcount},
    {"bit", 2, OpCode::kBit},
    {"lowest_bit", 1, OpCode::kLowestBit},
    {"highest_bit", 1, OpCode::kHighestBit},
};

const Function* find_function(std::string_view name) {
  for (const Function& f : kFunctions) {
    if (f.name == name) return &f;
  }
  return nullptr;
}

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
};
using NodePtr = std::unique_ptr<Node>;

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

std::string domain_text(const Feature& f) {
  std::string out;
  for (size_t i = 0; i < f.values.size(); ++i) {
    if (i) out += ", ";
    out += f.values[i];
  }
  return out;
}

class Compiler {
 public:
  Compiler(std::string_view text, const PredicateScope& scope) : text_(text), scope_(scope) {}

  CompiledPredicate compile(bool require_boolean) {
    lex();
    NodePtr root = parse_ternary(0);
    if (peek().kind != Tok::kEnd) {
      fail(peek().offset, "unexpected " + describe(peek()) + " after the end of the expression");
    }
    check(*root);
    if (require_boolean && root->type != ValueType::kBool) {
      fail(root->start, std::string("a \"where\" predicate must be boolean, but this one is ") +
                            type_phrase(root->type));
    }
    if (root->type == ValueType::kEnum) {
      fail(root->start, "the expression is an enum; compare it with '==' or '!='");
    }
    CompiledPredicate out;
    out.type = root->type;
    // Slots: the rule's old features, then the new features read, ascending.
    std::sort(new_read_.begin(), new_read_.end());
    new_read_.erase(std::unique(new_read_.begin(), new_read_.end()), new_read_.end());
    std::sort(old_read_.begin(), old_read_.end());
    old_read_.erase(std::unique(old_read_.begin(), old_read_.end()), old_read_.end());
    out.new_features = new_read_;
    out.old_features_read = old_read_;
    gen(*root);
    assert(depth_ == 1);
    program_.max_stack = std::max<size_t>(max_depth_, 1);
    program_.hoisted_base = scope_.old_features.size() + new_read_.size();
    out.program = std::move(program_);
    return out;
  }

 private:
  [[noreturn]] void fail(size_t offset, std::string message) {
    throw PredicateError{column_of(text_, offset), std::move(message)};
  }

  // ---- Lexer ----
  void lex() {
    size_t i = 0;
    while (true) {
      while (i < text_.size() &&
             (text_[i] == ' ' || text_[i] == '\t' || text_[i] == '\n' || text_[i] == '\r')) {
        ++i;
      }
      if (i >= text_.size()) break;
      const char c = text_[i];
      const size_t start = i;
      if (is_digit(c)) {
        while (i < text_.size() && is_digit(text_[i])) ++i;
        if (i < text_.size() && is_ident_char(text_[i])) {
          fail(start, "malformed number '" + std::string(text_.substr(start, i + 1 - start)) +
                          "' (integer literals are decimal)");
        }
        if (text_[start] == '0' && i - start > 1) {
          fail(start, "integer literal '" + std::string(text_.substr(start, i - start)) +
                          "' has a leading zero (literals are decimal)");
        }
        tokens_.push_back({Tok::kInt, std::string(text_.substr(start, i - start)), start});
      } else if (is_ident_start(c)) {
        while (i < text_.size() && is_ident_char(text_[i])) ++i;
        tokens_.push_back({Tok::kIdent, std::string(text_.substr(start, i - start)), start});
      } else if (c == '\'') {
        const size_t close = text_.find('\'', i + 1);
        if (close == std::string_view::npos) fail(start, "unterminated enum literal");
        tokens_.push_back({Tok::kEnumLit, std::string(text_.substr(i + 1, close - i - 1)), start});
        i = close + 1;
      } else if (c == '"') {
        fail(start, "enum literals are written in single quotes ('V')");
      } else {
        static constexpr std::string_view kTwo[] = {"<<", ">>", "<=", ">=", "==", "!=", "&&", "||"};
        std::string_view op;
        for (std::string_view two : kTwo) {
          if (text_.substr(i, 2) == two) op = two;
        }
        if (op.empty() &&
            std::string_view("+-*/%<>!~&^|?:(),.").find(c) != std::string_view::npos) {
          op = text_.substr(i, 1);
        }
        if (op.empty()) {
          if (c == '=') fail(start, "'=' is not an operator; write '==' to compare");
          std::string shown =
              (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7F)
                  ? "character"
                  : "character '" + std::string(1, c) + "'";
          fail(start, "unexpected " + shown);
        }
        tokens_.push_back({Tok::kOp, std::string(op), start});
        i += op.size();
      }
    }
    tokens_.push_back({Tok::kEnd, "", text_.size()});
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

  // ---- Parser (C precedence) ----
  NodePtr parse_ternary(int depth) {
    if (depth > kMaxNesting) fail(peek().offset, "the expression is nested too deeply");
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
    if (depth > kMaxNesting) fail(peek().offset, "the expression is nested too deeply");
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

  // ---- Type checker ----
  static std::string operand_name(const Node& n, std::string_view fallback) {
    switch (n.kind) {
      case Node::Kind::kRef:
        return std::string(n.is_old ? "old." : "new.") + n.text;
      case Node::Kind::kEnumLit:
        return "'" + n.text + "'";
      default:
        return std::string(fallback);
    }
  }

  void need(const Node& operand, ValueType want, const std::string& what,
            std::string_view fallback) {
    if (operand.type == want) return;
    std::string msg = what + " needs " + (want == ValueType::kInt ? "integers" : "booleans") +
                      ", but " + operand_name(operand, fallback) + " is " +
                      type_phrase(operand.type);
    if (operand.type == ValueType::kEnum) msg += "; enums compare only with '==' and '!='";
    fail(operand.start, msg);
  }

  const Feature& feature_of(const Node& ref) const {
    return ref.is_old ? scope_.old_features[ref.feature] : scope_.new_features[ref.feature];
  }

  void resolve(Node& n) {
    if (n.is_old) {
      for (size_t i = 0; i < scope_.old_features.size(); ++i) {
        if (scope_.old_features[i].name == n.text) {
          n.feature = i;
          old_read_.push_back(i);
          return;
        }
      }
      std::string other = scope_.other_rule_of ? scope_.other_rule_of(n.text) : std::string();
      if (!other.empty()) {
        fail(n.start, "old." + n.text + " belongs to another rule (" + other +
                          "); a rule reads only its own old features");
      }
      fail(n.start, "unknown feature '" + n.text + "' in the source schema" +
                        (scope_.source_id.empty() ? "" : " " + scope_.source_id));
    }
    for (size_t i = 0; i < scope_.new_features.size(); ++i) {
      if (scope_.new_features[i].name == n.text) {
        n.feature = i;
        new_read_.push_back(i);
        return;
      }
    }
    fail(n.start, "unknown feature '" + n.text + "' in the target schema" +
                      (scope_.target_id.empty() ? "" : " " + scope_.target_id));
  }

  void check(Node& n) {
    for (auto& kid : n.kids) {
      check(*kid);
      n.reads_old = n.reads_old || kid->reads_old;
    }
    n.reads_old = n.reads_old || (n.kind == Node::Kind::kRef && n.is_old);
    switch (n.kind) {
      case Node::Kind::kInt:
        n.type = ValueType::kInt;
        return;
      case Node::Kind::kBool:
        n.type = ValueType::kBool;
        return;
      case Node::Kind::kEnumLit:
        n.type = ValueType::kEnum;
        return;
      case Node::Kind::kRef:
        resolve(n);
        n.type = feature_of(n).type == FeatureType::kEnum ? ValueType::kEnum : ValueType::kInt;
        return;
      case Node::Kind::kUnary:
        need(*n.kids[0], n.text == "!" ? ValueType::kBool : ValueType::kInt, "'" + n.text + "'",
             "its operand");
        n.type = n.kids[0]->type;
        return;
      case Node::Kind::kCall:
        for (size_t i = 0; i < n.kids.size(); ++i) {
          need(*n.kids[i], ValueType::kInt, "'" + n.text + "'",
               "argument " + std::to_string(i + 1));
        }
        n.type = ValueType::kInt;
        return;
      case Node::Kind::kCond: {
        const Node& c = *n.kids[0];
        if (c.type != ValueType::kBool) {
          fail(c.start, std::string("the condition of '?:' must be a boolean, but it is ") +
                            type_phrase(c.type));
        }
        const ValueType a = n.kids[1]->type, b = n.kids[2]->type;
        if (a != b) {
          fail(n.offset, std::string("the branches of '?:' differ in type: ") + type_phrase(a) +
                             " and " + type_phrase(b));
        }
        n.type = a;
        return;
      }
      case Node::Kind::kBinary:
        check_binary(n);
        return;
    }
  }

  void check_binary(Node& n) {
    const Node& l = *n.kids[0];
    const Node& r = *n.kids[1];
    const std::string op = "'" + n.text + "'";
    if (n.text == "&&" || n.text == "||") {
      need(l, ValueType::kBool, op, "the left operand");
      need(r, ValueType::kBool, op, "the right operand");
      n.type = ValueType::kBool;
    } else if (n.text == "==" || n.text == "!=") {
      if (l.type != r.type) {
        fail(n.offset, op + " compares two integers, two booleans or two enums, got " +
                           type_phrase(l.type) + " and " + type_phrase(r.type));
      }
      if (l.type == ValueType::kEnum) check_enum_comparison(n);
      n.type = ValueType::kBool;
    } else if (n.text == "<" || n.text == "<=" || n.text == ">" || n.text == ">=") {
      need(l, ValueType::kInt, op, "the left operand");
      need(r, ValueType::kInt, op, "the right operand");
      n.type = ValueType::kBool;
    } else {
      need(l, ValueType::kInt, op, "the left operand");
      need(r, ValueType::kInt, op, "the right operand");
      n.type = ValueType::kInt;
    }
  }

  // The leaves of an enum-typed expression: references and literals, through any ?:.
  static void enum_leaves(const Node& n, std::vector<const Node*>& features,
                          std::vector<const Node*>& literals) {
    if (n.kind == Node::Kind::kCond) {
      enum_leaves(*n.kids[1], features, literals);
      enum_leaves(*n.kids[2], features, literals);
    } else if (n.kind == Node::Kind::kRef) {
      features.push_back(&n);
    } else {
      assert(n.kind == Node::Kind::kEnumLit);
      literals.push_back(&n);
    }
  }

  // An enum literal must be a value of the feature it is compared with.
  void check_enum_comparison(const Node& n) {
    std::vector<const Node*> features[2], literals[2];
    enum_leaves(*n.kids[0], features[0], literals[0]);
    enum_leaves(*n.kids[1], features[1], literals[1]);
    if (features[0].empty() && features[1].empty()) {
      fail(n.offset,
           "'" + n.text + "' compares enum literals only; one side must be an enum feature");
    }
    for (int side = 0; side < 2; ++side) {
      const auto& candidates = features[1 - side].empty() ? features[side] : features[1 - side];
      for (const Node* lit : literals[side]) {
        bool found = false;
        for (const Node* f : candidates) {
          const auto& values = feature_of(*f).values;
          if (std::find(values.begin(), values.end(), lit->text) != values.end()) found = true;
        }
        if (found) continue;
        std::string msg = "'" + lit->text + "' is not a value of ";
        for (size_t i = 0; i < candidates.size(); ++i) {
          if (i) msg += " or ";
          msg += operand_name(*candidates[i], "") + " (" + domain_text(feature_of(*candidates[i])) +
                 ")";
        }
        fail(lit->offset, msg);
      }
    }
  }

  // ---- Code generation ----
  void emit(OpCode op, const Node& n, int64_t arg, int stack_effect) {
    out_->code.push_back({op, column_of(text_, n.offset), arg});
    depth_ += stack_effect;
    max_depth_ = std::max(max_depth_, depth_);
  }
  size_t here() const { return out_->code.size(); }
  void patch(size_t at) { out_->code[at].arg = static_cast<int64_t>(here()); }

  // Loop-invariant code motion: a subexpression that reads no old.X has the same value for
  // every old tuple of a projection, so it is compiled into a program of its own that runs
  // once per projection (Program::prepare); the body only loads its value.
  static bool worth_hoisting(const Node& n) {
    return !n.reads_old && n.kind != Node::Kind::kInt && n.kind != Node::Kind::kBool &&
           n.kind != Node::Kind::kRef && n.kind != Node::Kind::kEnumLit;
  }
  void hoist(const Node& n) {
    Program sub;
    Program* const saved_out = out_;
    const int saved_depth = depth_, saved_max = max_depth_;
    out_ = &sub;
    depth_ = max_depth_ = 0;
    hoisting_ = true;
    gen(n);
    assert(depth_ == 1);
    sub.max_stack = std::max<size_t>(max_depth_, 1);
    hoisting_ = false;
    out_ = saved_out;
    depth_ = saved_depth;
    max_depth_ = saved_max;
    program_.hoisted.push_back(std::move(sub));
    emit(OpCode::kLoadHoisted, n, int64_t(program_.hoisted.size() - 1), +1);
  }

  int64_t slot_of(const Node& ref) const {
    if (ref.is_old) return static_cast<int64_t>(ref.feature);
    auto it = std::lower_bound(new_read_.begin(), new_read_.end(), ref.feature);
    return static_cast<int64_t>(scope_.old_features.size() + size_t(it - new_read_.begin()));
  }

  void gen(const Node& n) {
    if (!hoisting_ && worth_hoisting(n)) {
      hoist(n);
      return;
    }
    switch (n.kind) {
      case Node::Kind::kInt:
      case Node::Kind::kBool:
        emit(OpCode::kConst, n, n.value, +1);
        return;
      case Node::Kind::kRef:
        emit(OpCode::kLoad, n, slot_of(n), +1);
        return;
      case Node::Kind::kEnumLit:
        assert(false && "enum literals are generated by gen_enum");
        return;
      case Node::Kind::kUnary:
        gen(*n.kids[0]);
        emit(n.text == "-"   ? OpCode::kNeg
             : n.text == "!" ? OpCode::kNot
                             : OpCode::kBitNot,
             n, 0, 0);
        return;
      case Node::Kind::kCall: {
        for (const auto& kid : n.kids) gen(*kid);
        const Function* fn = find_function(n.text);
        emit(fn->op, n, 0, 1 - static_cast<int>(fn->arity));
        return;
      }
      case Node::Kind::kCond: {
        gen(*n.kids[0]);
        const size_t to_else = here();
        emit(OpCode::kJumpIfFalsePop, n, 0, -1);
        gen(*n.kids[1]);
        const size_t to_end = here();
        emit(OpCode::kJump, n, 0, -1);  // the else branch pushes its value instead
        patch(to_else);
        gen(*n.kids[2]);
        patch(to_end);
        return;
      }
      case Node::Kind::kBinary:
        gen_binary(n);
        return;
    }
  }

  void gen_binary(const Node& n) {
    const std::string& op = n.text;
    if (op == "&&" || op == "||") {
      gen(*n.kids[0]);
      const size_t jump = here();
      // Short circuit: keep the deciding value, else pop it and evaluate the right side.
      emit(op == "&&" ? OpCode::kJumpIfFalseKeep : OpCode::kJumpIfTrueKeep, n, 0, -1);
      gen(*n.kids[1]);
      patch(jump);
      return;
    }
    if ((op == "==" || op == "!=") && n.kids[0]->type == ValueType::kEnum) {
      gen_enum_comparison(n);
      return;
    }
    static const std::map<std::string, OpCode, std::less<>> kOps = {
        {"*", OpCode::kMul}, {"/", OpCode::kDiv},    {"%", OpCode::kMod},    {"+", OpCode::kAdd},
        {"-", OpCode::kSub}, {"<<", OpCode::kShl},   {">>", OpCode::kShr},   {"<", OpCode::kLt},
        {"<=", OpCode::kLe}, {">", OpCode::kGt},     {">=", OpCode::kGe},    {"==", OpCode::kEq},
        {"!=", OpCode::kNe}, {"&", OpCode::kBitAnd}, {"^", OpCode::kBitXor}, {"|", OpCode::kBitOr}};
    gen(*n.kids[0]);
    gen(*n.kids[1]);
    emit(kOps.at(op), n, 0, -1);
  }

  // Enum comparisons become integer comparisons (by value name). When every
  // feature involved has the same domain, digits are compared directly; otherwise each digit
  // is mapped to the id of its value name within this comparison.
  struct EnumMode {
    std::unordered_map<std::string, int64_t> name_ids;
    bool mapped = false;
    std::vector<std::pair<const Feature*, int64_t>> tables;  // feature -> table index
  };

  void gen_enum_comparison(const Node& n) {
    std::vector<const Node*> features, literals;
    enum_leaves(*n.kids[0], features, literals);
    enum_leaves(*n.kids[1], features, literals);
    EnumMode mode;
    const auto& domain = feature_of(*features.front()).values;
    for (const Node* f : features) {
      if (feature_of(*f).values != domain) mode.mapped = true;
    }
    if (!mode.mapped) {
      for (size_t i = 0; i < domain.size(); ++i) mode.name_ids[domain[i]] = int64_t(i);
    } else {
      for (const Node* f : features) {
        for (const std::string& v : feature_of(*f).values) {
          mode.name_ids.emplace(v, int64_t(mode.name_ids.size()));
        }
      }
    }
    gen_enum(*n.kids[0], mode);
    gen_enum(*n.kids[1], mode);
    emit(n.text == "==" ? OpCode::kEq : OpCode::kNe, n, 0, -1);
  }

  void gen_enum(const Node& n, EnumMode& mode) {
    if (n.kind == Node::Kind::kCond) {
      gen(*n.kids[0]);
      const size_t to_else = here();
      emit(OpCode::kJumpIfFalsePop, n, 0, -1);
      gen_enum(*n.kids[1], mode);
      const size_t to_end = here();
      emit(OpCode::kJump, n, 0, -1);
      patch(to_else);
      gen_enum(*n.kids[2], mode);
      patch(to_end);
    } else if (n.kind == Node::Kind::kEnumLit) {
      auto it = mode.name_ids.find(n.text);
      // Checked: the literal is a value of some feature in the comparison.
      assert(it != mode.name_ids.end());
      emit(OpCode::kConst, n, it->second, +1);
    } else {
      emit(OpCode::kLoad, n, slot_of(n), +1);
      if (mode.mapped) {
        const Feature* f = &feature_of(n);
        auto it = std::find_if(mode.tables.begin(), mode.tables.end(),
                               [&](const auto& e) { return e.first == f; });
        int64_t table;
        if (it != mode.tables.end()) {
          table = it->second;
        } else {
          std::vector<int64_t> ids;
          for (const std::string& v : f->values) ids.push_back(mode.name_ids.at(v));
          table = int64_t(out_->tables.size());
          out_->tables.push_back(std::move(ids));
          mode.tables.emplace_back(f, table);
        }
        emit(OpCode::kMapEnum, n, table, 0);
      }
    }
  }

  std::string_view text_;
  const PredicateScope& scope_;
  std::vector<Token> tokens_;
  size_t pos_ = 0;
  std::vector<size_t> new_read_;
  std::vector<size_t> old_read_;
  Program program_;
  Program* out_ = &program_;  // where code is emitted: program_ or a hoisted subprogram
  bool hoisting_ = false;
  int depth_ = 0;
  int max_depth_ = 0;
};

[[noreturn]] void fault(const Instr& in, std::string message) {
  throw EvalFault{in.column, std::move(message)};
}

std::string binary_text(int64_t a, std::string_view op, int64_t b) {
  return std::to_string(a) + " " + std::string(op) + " " + std::to_string(b);
}

}  // namespace

CompiledPredicate compile_expression(std::string_view text, const PredicateScope& scope) {
  return Compiler(text, scope).compile(false);
}

CompiledPredicate compile_predicate(std::string_view text, const PredicateScope& scope) {
  return Compiler(text, scope).compile(true);
}

void Program::prepare(int64_t* slots, std::optional<HoistFaults>& faults) const {
  faults.reset();
  for (size_t i = 0; i < hoisted.size(); ++i) {
    try {
      slots[hoisted_base + i] = hoisted[i].run(slots, nullptr);
    } catch (const EvalFault& fault) {
      // Raised only if the body reaches this value: it may be short-circuited away.
      if (!faults) faults.emplace().faults.resize(hoisted.size());
      faults->faults[i] = fault;
      slots[hoisted_base + i] = 0;
    }
  }
}

int64_t Program::run_all(int64_t* slots) const {
  std::optional<HoistFaults> faults;
  prepare(slots, faults);
  return run(slots, faults ? &*faults : nullptr);
}

int64_t Program::run(const int64_t* slots, const HoistFaults* faults) const {
  constexpr size_t kInlineStack = 64;
  // Not zeroed: this is the hot loop. Every slot is written before it is read (the compiler
  // checked max_stack), which GCC's -Wmaybe-uninitialized cannot see through the VM.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
  int64_t inline_stack[kInlineStack];
  std::vector<int64_t> heap_stack;
  int64_t* stack = inline_stack;
  if (max_stack > kInlineStack) {
    heap_stack.resize(max_stack);
    stack = heap_stack.data();
  }
  int64_t* sp = stack;  // one past the top
  const Instr* const begin = code.data();
  const Instr* const end = begin + code.size();
  constexpr int64_t kMin = std::numeric_limits<int64_t>::min();
  for (const Instr* pc = begin; pc != end; ++pc) {
    switch (pc->op) {
      case OpCode::kConst:
        *sp++ = pc->arg;
        break;
      case OpCode::kLoad:
        *sp++ = slots[pc->arg];
        break;
      case OpCode::kLoadHoisted:
        if (faults && faults->faults[size_t(pc->arg)]) throw *faults->faults[size_t(pc->arg)];
        *sp++ = slots[hoisted_base + size_t(pc->arg)];
        break;
      case OpCode::kMapEnum:
        sp[-1] = tables[size_t(pc->arg)][size_t(sp[-1])];
        break;
      case OpCode::kNeg:
        if (sp[-1] == kMin) fault(*pc, "integer overflow in -(" + std::to_string(kMin) + ")");
        sp[-1] = -sp[-1];
        break;
      case OpCode::kNot:
        sp[-1] = !sp[-1];
        break;
      case OpCode::kBitNot:
        sp[-1] = ~sp[-1];
        break;
      case OpCode::kAbs:
        if (sp[-1] == kMin) fault(*pc, "integer overflow in abs(" + std::to_string(kMin) + ")");
        sp[-1] = sp[-1] < 0 ? -sp[-1] : sp[-1];
        break;
      case OpCode::kPopcount:
        sp[-1] = std::popcount(static_cast<uint64_t>(sp[-1]));
        break;
      case OpCode::kLowestBit:
        sp[-1] = sp[-1] == 0 ? 0 : std::countr_zero(static_cast<uint64_t>(sp[-1])) + 1;
        break;
      case OpCode::kHighestBit:
        sp[-1] = 64 - std::countl_zero(static_cast<uint64_t>(sp[-1]));
        break;
      case OpCode::kJump:
        pc = begin + pc->arg - 1;
        break;
      case OpCode::kJumpIfFalsePop:
        if (*--sp == 0) pc = begin + pc->arg - 1;
        break;
      case OpCode::kJumpIfFalseKeep:
        if (sp[-1] == 0) {
          pc = begin + pc->arg - 1;
        } else {
          --sp;
        }
        break;
      case OpCode::kJumpIfTrueKeep:
        if (sp[-1] != 0) {
          pc = begin + pc->arg - 1;
        } else {
          --sp;
        }
        break;
      default: {
        // Binary operations: a (below) op b (top).
        const int64_t b = *--sp;
        const int64_t a = sp[-1];
        int64_t r = 0;
        switch (pc->op) {
          case OpCode::kMul:
            if (__builtin_mul_overflow(a, b, &r))
              fault(*pc, "integer overflow in " + binary_text(a, "*", b));
            break;
          case OpCode::kAdd:
            if (__builtin_add_overflow(a, b, &r))
              fault(*pc, "integer overflow in " + binary_text(a, "+", b));
            break;
          case OpCode::kSub:
            if (__builtin_sub_overflow(a, b, &r))
              fault(*pc, "integer overflow in " + binary_text(a, "-", b));
            break;
          case OpCode::kDiv:
            if (b == 0) fault(*pc, "division by zero in " + binary_text(a, "/", b));
            if (a == kMin && b == -1) fault(*pc, "integer overflow in " + binary_text(a, "/", b));
            r = a / b;
            break;
          case OpCode::kMod:
            if (b == 0) fault(*pc, "modulo by zero in " + binary_text(a, "%", b));
            r = (b == -1) ? 0 : a % b;  // INT64_MIN % -1 is 0 (and UB in C++)
            break;
          case OpCode::kShl:
            if (b < 0 || b > 63)
              fault(*pc, "shift count outside 0..63 in " + binary_text(a, "<<", b));
            r = static_cast<int64_t>(static_cast<uint64_t>(a) << b);
            if ((r >> b) != a) fault(*pc, "integer overflow in " + binary_text(a, "<<", b));
            break;
          case OpCode::kShr:
            if (b < 0 || b > 63)
              fault(*pc, "shift count outside 0..63 in " + binary_text(a, ">>", b));
            r = a >> b;
            break;
          case OpCode::kBit:
            if (b < 0 || b > 63) {
              fault(*pc, "bit index outside 0..63 in bit(" + std::to_string(a) + ", " +
                             std::to_string(b) + ")");
            }
            r = (a >> b) & 1;
            break;
          case OpCode::kMin:
            r = std::min(a, b);
            break;
          case OpCode::kMax:
            r = std::max(a, b);
            break;
          case OpCode::kLt:
            r = a < b;
            break;
          case OpCode::kLe:
            r = a <= b;
            break;
          case OpCode::kGt:
            r = a > b;
            break;
          case OpCode::kGe:
            r = a >= b;
            break;
          case OpCode::kEq:
            r = a == b;
            break;
          case OpCode::kNe:
            r = a != b;
            break;
          case OpCode::kBitAnd:
            r = a & b;
            break;
          case OpCode::kBitXor:
            r = a ^ b;
            break;
          case OpCode::kBitOr:
            r = a | b;
            break;
          default:
            assert(false && "unknown opcode");
        }
        sp[-1] = r;
      }
    }
  }
  assert(sp == stack + 1);
  return stack[0];
#pragma GCC diagnostic pop
}

}  // namespace qmigrate::detail
