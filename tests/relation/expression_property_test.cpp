// Random expression trees, printed once fully parenthesized and once with the fewest
// parentheses C precedence allows: both must parse to what an independent reference evaluator
// of the language's semantics (docs/reference.md, "Predicate language") computes (same value, or
// both an evaluation error). Boolean subtrees (comparisons, ! && || ?: and literals, with the
// short circuits) check the code generator's negations pushed inward too.
#include <gtest/gtest.h>
#include <rapidcheck/gtest.h>

#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "relation/predicate.h"

namespace qmigrate::detail {
namespace {

struct Tree {
  enum class Kind { kLiteral, kBoolLiteral, kVar, kUnary, kBinary, kTernary };
  Kind kind = Kind::kLiteral;
  int64_t value = 0;  // kLiteral, kBoolLiteral (0 or 1); kVar: slot
  std::string op;     // kUnary: - ~ !; kBinary: arithmetic, bitwise, a comparison, && or ||
  std::vector<std::shared_ptr<Tree>> kids;
};
using TreePtr = std::shared_ptr<Tree>;

// C precedence, higher binds tighter.
int level(const Tree& t) {
  switch (t.kind) {
    case Tree::Kind::kLiteral:
    case Tree::Kind::kBoolLiteral:
    case Tree::Kind::kVar:
      return 12;
    case Tree::Kind::kUnary:
      return 11;
    case Tree::Kind::kTernary:
      return 0;
    case Tree::Kind::kBinary:
      break;
  }
  const std::string& op = t.op;
  if (op == "*" || op == "/" || op == "%") return 10;
  if (op == "+" || op == "-") return 9;
  if (op == "<<" || op == ">>") return 8;
  if (op == "<" || op == "<=" || op == ">" || op == ">=") return 7;
  if (op == "==" || op == "!=") return 6;
  if (op == "&") return 5;
  if (op == "^") return 4;
  if (op == "|") return 3;
  if (op == "&&") return 2;
  return 1;  // ||
}

const std::vector<std::string> kIntOps = {"*", "/", "%", "+", "-", "<<", ">>", "&", "^", "|"};
const std::vector<std::string> kCmpOps = {"<", "<=", ">", ">=", "==", "!="};

TreePtr gen_int(int depth);

TreePtr gen_cmp(int depth) {
  auto t = std::make_shared<Tree>();
  t->kind = Tree::Kind::kBinary;
  t->op = *rc::gen::elementOf(kCmpOps);
  t->kids = {gen_int(depth - 1), gen_int(depth - 1)};
  return t;
}

// A boolean: a comparison, a literal, !, && or ||, or ?: of booleans.
TreePtr gen_bool(int depth) {
  auto t = std::make_shared<Tree>();
  switch (*rc::gen::inRange(0, depth > 0 ? 7 : 2)) {
    case 0:
      return gen_cmp(depth);
    case 1:
      t->kind = Tree::Kind::kBoolLiteral;
      t->value = *rc::gen::inRange(0, 2);
      return t;
    case 2:
    case 3:
      t->kind = Tree::Kind::kUnary;
      t->op = "!";
      t->kids = {gen_bool(depth - 1)};
      return t;
    case 4:
    case 5:
      t->kind = Tree::Kind::kBinary;
      t->op = *rc::gen::element<std::string>("&&", "||");
      t->kids = {gen_bool(depth - 1), gen_bool(depth - 1)};
      return t;
    default:
      t->kind = Tree::Kind::kTernary;
      t->kids = {gen_bool(depth - 1), gen_bool(depth - 1), gen_bool(depth - 1)};
      return t;
  }
}

TreePtr gen_int(int depth) {
  auto t = std::make_shared<Tree>();
  const int choice = *rc::gen::inRange(0, depth > 0 ? 10 : 2);
  if (choice == 0) {
    t->kind = Tree::Kind::kLiteral;
    t->value =
        *rc::gen::oneOf(rc::gen::inRange<int64_t>(-9, 10),
                        rc::gen::element<int64_t>(std::numeric_limits<int64_t>::max(),
                                                  std::numeric_limits<int64_t>::min(), 63, 64));
  } else if (choice == 1) {
    t->kind = Tree::Kind::kVar;
    t->value = *rc::gen::inRange<int64_t>(0, 2);
  } else if (choice == 2) {
    t->kind = Tree::Kind::kUnary;
    t->op = *rc::gen::element<std::string>("-", "~");
    t->kids = {gen_int(depth - 1)};
  } else if (choice == 3) {
    t->kind = Tree::Kind::kTernary;
    t->kids = {gen_bool(depth - 1), gen_int(depth - 1), gen_int(depth - 1)};
  } else {
    t->kind = Tree::Kind::kBinary;
    t->op = *rc::gen::elementOf(kIntOps);
    t->kids = {gen_int(depth - 1), gen_int(depth - 1)};
  }
  return t;
}

std::string literal(int64_t v) {
  // "-9223372036854775808" is a valid literal after a minus (predicate.h).
  return std::to_string(v);
}

// Variable 1 is an old feature, so that subexpressions without it are hoisted (computed once
// per projection) and the others are not, as in a `where`.
std::string var_name(int64_t slot) {
  return (slot == 1 ? "old.v" : "new.v") + std::to_string(slot);
}

std::string print_full(const Tree& t) {
  switch (t.kind) {
    case Tree::Kind::kLiteral:
      return "(" + literal(t.value) + ")";
    case Tree::Kind::kBoolLiteral:
      return t.value ? "true" : "false";
    case Tree::Kind::kVar:
      return var_name(t.value);
    case Tree::Kind::kUnary:
      return "(" + t.op + print_full(*t.kids[0]) + ")";
    case Tree::Kind::kBinary:
      return "(" + print_full(*t.kids[0]) + " " + t.op + " " + print_full(*t.kids[1]) + ")";
    case Tree::Kind::kTernary:
      return "(" + print_full(*t.kids[0]) + " ? " + print_full(*t.kids[1]) + " : " +
             print_full(*t.kids[2]) + ")";
  }
  return "";
}

std::string print_min(const Tree& t) {
  auto wrap = [](const Tree& kid, bool parens) {
    return parens ? "(" + print_min(kid) + ")" : print_min(kid);
  };
  switch (t.kind) {
    case Tree::Kind::kLiteral:
      return literal(t.value);
    case Tree::Kind::kBoolLiteral:
      return t.value ? "true" : "false";
    case Tree::Kind::kVar:
      return var_name(t.value);
    case Tree::Kind::kUnary: {
      const Tree& kid = *t.kids[0];
      // "- -5" must not become "--5"... which is fine too, but "-5" after "-" folds into a
      // literal: keep a space so both spellings are exercised.
      return t.op + (kid.kind == Tree::Kind::kLiteral ? " " : "") + wrap(kid, level(kid) < 11);
    }
    case Tree::Kind::kBinary: {
      const int l = level(t);
      return wrap(*t.kids[0], level(*t.kids[0]) < l) + " " + t.op + " " +
             wrap(*t.kids[1], level(*t.kids[1]) <= l);  // left-associative
    }
    case Tree::Kind::kTernary:
      // cond ? expression : conditional-expression (right-associative).
      return wrap(*t.kids[0], level(*t.kids[0]) < 1) + " ? " + print_min(*t.kids[1]) + " : " +
             print_min(*t.kids[2]);
  }
  return "";
}

// The reference: the documented semantics written independently of the VM. nullopt is an
// evaluation error.
std::optional<int64_t> reference(const Tree& t, const int64_t* vars) {
  constexpr int64_t kMin = std::numeric_limits<int64_t>::min();
  switch (t.kind) {
    case Tree::Kind::kLiteral:
    case Tree::Kind::kBoolLiteral:
      return t.value;
    case Tree::Kind::kVar:
      return vars[t.value];
    case Tree::Kind::kUnary: {
      auto a = reference(*t.kids[0], vars);
      if (!a) return std::nullopt;
      if (t.op == "!") return *a == 0 ? 1 : 0;
      if (t.op == "~") return ~*a;
      if (*a == kMin) return std::nullopt;
      return -*a;
    }
    case Tree::Kind::kTernary: {
      auto c = reference(*t.kids[0], vars);
      if (!c) return std::nullopt;
      return reference(*t.kids[*c ? 1 : 2], vars);
    }
    case Tree::Kind::kBinary:
      break;
  }
  auto a = reference(*t.kids[0], vars);
  if (!a) return std::nullopt;
  if (t.op == "&&" && *a == 0) return 0;  // short circuits: the right side is not evaluated
  if (t.op == "||" && *a != 0) return 1;
  if (t.op == "&&" || t.op == "||") {
    auto b = reference(*t.kids[1], vars);
    if (!b) return std::nullopt;
    return *b != 0 ? 1 : 0;
  }
  auto b = reference(*t.kids[1], vars);
  if (!b) return std::nullopt;
  const int64_t x = *a, y = *b;
  const std::string& op = t.op;
  int64_t r = 0;
  if (op == "+") return __builtin_add_overflow(x, y, &r) ? std::nullopt : std::optional(r);
  if (op == "-") return __builtin_sub_overflow(x, y, &r) ? std::nullopt : std::optional(r);
  if (op == "*") return __builtin_mul_overflow(x, y, &r) ? std::nullopt : std::optional(r);
  if (op == "/") {
    if (y == 0 || (x == kMin && y == -1)) return std::nullopt;
    return x / y;
  }
  if (op == "%") {
    if (y == 0) return std::nullopt;
    if (y == -1) return 0;
    return x % y;
  }
  if (op == "<<" || op == ">>") {
    if (y < 0 || y > 63) return std::nullopt;
    if (op == ">>") return x >> y;
    // x * 2^y must fit.
    int64_t v = x;
    for (int64_t i = 0; i < y; ++i) {
      if (__builtin_mul_overflow(v, int64_t{2}, &v)) return std::nullopt;
    }
    return v;
  }
  if (op == "&") return x & y;
  if (op == "^") return x ^ y;
  if (op == "|") return x | y;
  if (op == "<") return x < y;
  if (op == "<=") return x <= y;
  if (op == ">") return x > y;
  if (op == ">=") return x >= y;
  if (op == "==") return x == y;
  return x != y;
}

std::optional<int64_t> run(const std::string& text, const int64_t* vars) {
  static const std::vector<Feature> kNew = [] {
    std::vector<Feature> f(3);
    for (int i = 0; i < 3; ++i) {
      f[size_t(i)].name = "v" + std::to_string(i);
      f[size_t(i)].min = -1000;
      f[size_t(i)].max = 1000;
    }
    return f;
  }();
  static const std::vector<Feature> kOld = {kNew[1]};
  PredicateScope scope;
  scope.new_features = kNew;
  scope.old_features = kOld;
  CompiledPredicate c = compile_expression(text, scope);
  std::vector<int64_t> slots = {vars[1]};  // old.v1, then the new features read
  for (size_t g : c.new_features) slots.push_back(vars[g]);
  try {
    return (slots.resize(c.program.slot_count()), c.program.run_all(slots.data()));
  } catch (const EvalFault&) {
    return std::nullopt;
  }
}

// Each case checks a batch of trees from `gen`: the cases are cheap, and operator pairs whose
// precedence matters for the value (a ^ b & c) need many trees to show up.
void check_batch(TreePtr (*gen)(int)) {
  for (int i = 0; i < 30; ++i) {
    const TreePtr tree = gen(*rc::gen::inRange(0, 6));
    const int64_t vars[3] = {*rc::gen::inRange<int64_t>(-1000, 1001),
                             *rc::gen::inRange<int64_t>(-1000, 1001),
                             *rc::gen::inRange<int64_t>(-1000, 1001)};
    const std::string full = print_full(*tree);
    const std::string minimal = print_min(*tree);
    const auto expected = reference(*tree, vars);
    RC_ASSERT(run(full, vars) == expected);
    if (run(minimal, vars) != expected) {
      RC_FAIL("minimal: " + minimal + "\nfull: " + full);
    }
  }
}

RC_GTEST_PROP(ExpressionProperty, PrecedenceAndSemanticsMatchTheReference, ()) {
  check_batch(gen_int);
}

// The same for boolean expressions at the root (what a `where` is), negations among them.
RC_GTEST_PROP(ExpressionProperty, BooleanSemanticsMatchTheReference, ()) { check_batch(gen_bool); }

}  // namespace
}  // namespace qmigrate::detail
