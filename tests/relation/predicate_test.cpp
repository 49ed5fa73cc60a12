// The predicate language (docs/reference.md, "Predicate language") in isolation: parsing with C
// precedence, every operator and function, type errors with their columns, evaluation errors, short
// circuits.
#include "relation/predicate.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <limits>
#include <string>
#include <vector>

namespace qmigrate::detail {
namespace {

using ::testing::HasSubstr;

Feature int_feature(std::string name, int64_t min, int64_t max) {
  Feature f;
  f.name = std::move(name);
  f.type = FeatureType::kInt;
  f.min = min;
  f.max = max;
  return f;
}

Feature enum_feature(std::string name, std::vector<std::string> values) {
  Feature f;
  f.name = std::move(name);
  f.type = FeatureType::kEnum;
  f.values = std::move(values);
  return f;
}

// A rule owning old.a (int) and old.e (enum X, Y, Z); the target has x (int), g (V, H),
// h (H, V: the same names in another order) and k (X, Q).
class PredicateTest : public ::testing::Test {
 protected:
  PredicateTest() {
    old_ = {int_feature("a", -100, 100), enum_feature("e", {"X", "Y", "Z"})};
    new_ = {int_feature("x", 0, 1023), enum_feature("g", {"V", "H"}), enum_feature("h", {"H", "V"}),
            enum_feature("k", {"X", "Q"})};
    scope_.old_features = old_;
    scope_.new_features = new_;
    scope_.source_id = "src@1";
    scope_.target_id = "dst@1";
    scope_.other_rule_of = [](std::string_view name) -> std::string {
      return name == "other" ? "rules[4]" : "";
    };
  }

  // Evaluates `text` (of any type) with old values {a, e} and new values {x, g, h, k}.
  int64_t eval(const std::string& text, std::vector<int64_t> old_values = {0, 0},
               std::vector<int64_t> new_values = {0, 0, 0, 0}) {
    CompiledPredicate c = compile_expression(text, scope_);
    std::vector<int64_t> slots = old_values;
    for (size_t g : c.new_features) slots.push_back(new_values[g]);
    return (slots.resize(c.program.slot_count()), c.program.run_all(slots.data()));
  }

  PredicateError load_error(const std::string& text) {
    try {
      compile_predicate(text, scope_);
    } catch (const PredicateError& e) {
      return e;
    }
    ADD_FAILURE() << "no error for: " << text;
    return {};
  }

  EvalFault eval_error(const std::string& text) {
    try {
      eval(text);
    } catch (const EvalFault& e) {
      return e;
    }
    ADD_FAILURE() << "no evaluation error for: " << text;
    return {};
  }

  std::vector<Feature> old_, new_;
  PredicateScope scope_;
};

constexpr int64_t kMin = std::numeric_limits<int64_t>::min();
constexpr int64_t kMax = std::numeric_limits<int64_t>::max();

TEST_F(PredicateTest, ArithmeticPrecedenceFollowsC) {
  EXPECT_EQ(eval("1 + 2 * 3"), 7);
  EXPECT_EQ(eval("(1 + 2) * 3"), 9);
  EXPECT_EQ(eval("10 - 4 - 3"), 3);  // left-associative
  EXPECT_EQ(eval("100 / 10 / 5"), 2);
  EXPECT_EQ(eval("2 * 3 % 4"), 2);
  EXPECT_EQ(eval("7 - 2 * 3 + 1"), 2);
  EXPECT_EQ(eval("1 << 2 + 1"), 8);     // + binds tighter than <<
  EXPECT_EQ(eval("1 | 2 ^ 3 & 4"), 3);  // & then ^ then |
  EXPECT_EQ(eval("6 ^ 3 | 8"), 13);
  EXPECT_EQ(eval("-2 * 3"), -6);
  EXPECT_EQ(eval("- 2 - 3"), -5);
  EXPECT_EQ(eval("--5"), 5);
  EXPECT_EQ(eval("-(2 + 3)"), -5);
  EXPECT_EQ(eval("~0"), -1);
  EXPECT_EQ(eval("~5 & 7"), 2);
  EXPECT_EQ(eval("1 + 256 >> 4"), 16);  // (1 + 256) >> 4
}

TEST_F(PredicateTest, BooleanPrecedenceFollowsC) {
  EXPECT_EQ(eval("true || false && false"), 1);
  EXPECT_EQ(eval("false && true || true"), 1);
  EXPECT_EQ(eval("!true == false"), 1);  // (!true) == false
  EXPECT_EQ(eval("1 < 2 == true"), 1);   // (1 < 2) == true
  EXPECT_EQ(eval("1 < 2 == 3 < 4"), 1);
  EXPECT_EQ(eval("2 + 1 == 3"), 1);
  EXPECT_EQ(eval("true ? 1 : 0 + 5"), 1);          // ?: is lowest
  EXPECT_EQ(eval("false ? 1 : true ? 2 : 3"), 2);  // right-associative
  EXPECT_EQ(eval("true ? false ? 1 : 2 : 3"), 2);
  EXPECT_EQ(eval("false || true ? 10 : 20"), 10);  // (false || true) ? ...
}

TEST_F(PredicateTest, ComparisonsAndLogic) {
  EXPECT_EQ(eval("3 < 4"), 1);
  EXPECT_EQ(eval("4 < 4"), 0);
  EXPECT_EQ(eval("4 <= 4"), 1);
  EXPECT_EQ(eval("5 > 4"), 1);
  EXPECT_EQ(eval("4 >= 5"), 0);
  EXPECT_EQ(eval("4 == 4"), 1);
  EXPECT_EQ(eval("4 != 4"), 0);
  EXPECT_EQ(eval("-1 < 0"), 1);
  EXPECT_EQ(eval("true == true"), 1);
  EXPECT_EQ(eval("true != false"), 1);
  EXPECT_EQ(eval("!false"), 1);
  EXPECT_EQ(eval("!(1 == 1)"), 0);
  EXPECT_EQ(eval("true && false"), 0);
  EXPECT_EQ(eval("false || false"), 0);
}

TEST_F(PredicateTest, DivisionAndModuloTruncateTowardZero) {
  EXPECT_EQ(eval("7 / 2"), 3);
  EXPECT_EQ(eval("-7 / 2"), -3);
  EXPECT_EQ(eval("7 / -2"), -3);
  EXPECT_EQ(eval("-7 / -2"), 3);
  EXPECT_EQ(eval("7 % 3"), 1);
  EXPECT_EQ(eval("-7 % 2"), -1);  // the sign of the dividend
  EXPECT_EQ(eval("7 % -2"), 1);
  EXPECT_EQ(eval("-7 % -2"), -1);
  EXPECT_EQ(eval("-9223372036854775808 % -1"), 0);
  EXPECT_EQ(eval("-9223372036854775808 / 1"), kMin);
}

TEST_F(PredicateTest, Shifts) {
  EXPECT_EQ(eval("1 << 62"), int64_t{1} << 62);
  EXPECT_EQ(eval("-1 << 63"), kMin);
  EXPECT_EQ(eval("-3 << 2"), -12);  // x * 2^n
  EXPECT_EQ(eval("-8 >> 1"), -4);   // arithmetic
  EXPECT_EQ(eval("-1 >> 63"), -1);
  EXPECT_EQ(eval("-7 >> 1"), -4);  // floor
  EXPECT_EQ(eval("1024 >> 10"), 1);
  EXPECT_EQ(eval("5 << 0"), 5);
}

TEST_F(PredicateTest, Functions) {
  EXPECT_EQ(eval("abs(-5)"), 5);
  EXPECT_EQ(eval("abs(5)"), 5);
  EXPECT_EQ(eval("abs(0)"), 0);
  EXPECT_EQ(eval("abs(9223372036854775807)"), kMax);
  EXPECT_EQ(eval("min(3, -4)"), -4);
  EXPECT_EQ(eval("max(3, -4)"), 3);
  EXPECT_EQ(eval("min(2, 2)"), 2);
  EXPECT_EQ(eval("popcount(0)"), 0);
  EXPECT_EQ(eval("popcount(255)"), 8);
  EXPECT_EQ(eval("popcount(-1)"), 64);
  EXPECT_EQ(eval("bit(5, 0)"), 1);
  EXPECT_EQ(eval("bit(5, 1)"), 0);
  EXPECT_EQ(eval("bit(5, 2)"), 1);
  EXPECT_EQ(eval("bit(-1, 63)"), 1);
  EXPECT_EQ(eval("bit(1, 63)"), 0);
  EXPECT_EQ(eval("lowest_bit(0)"), 0);
  EXPECT_EQ(eval("lowest_bit(1)"), 1);
  EXPECT_EQ(eval("lowest_bit(12)"), 3);
  EXPECT_EQ(eval("lowest_bit(-9223372036854775808)"), 64);
  EXPECT_EQ(eval("highest_bit(0)"), 0);
  EXPECT_EQ(eval("highest_bit(1)"), 1);
  EXPECT_EQ(eval("highest_bit(12)"), 4);
  EXPECT_EQ(eval("highest_bit(1023)"), 10);
  EXPECT_EQ(eval("highest_bit(-1)"), 64);
  EXPECT_EQ(eval("min(max(1, 2), 3) + abs(-1)"), 3);
}

TEST_F(PredicateTest, Literals) {
  EXPECT_EQ(eval("9223372036854775807"), kMax);
  EXPECT_EQ(eval("-9223372036854775808"), kMin);
  EXPECT_EQ(eval("- 9223372036854775808"), kMin);
  EXPECT_EQ(eval("0"), 0);
  EXPECT_EQ(eval("true"), 1);
  EXPECT_EQ(eval("false"), 0);
  EXPECT_EQ(eval("  1\t+\n2 "), 3);
}

TEST_F(PredicateTest, FeatureReferences) {
  EXPECT_EQ(eval("old.a + new.x", {-7, 0}, {100, 0, 0, 0}), 93);
  EXPECT_EQ(eval("old.a * 2 == new.x", {21, 0}, {42, 0, 0, 0}), 1);
  CompiledPredicate c = compile_predicate("new.k == 'X' && new.x > old.a", scope_);
  EXPECT_EQ(c.new_features, (std::vector<size_t>{0, 3}));  // ascending, whatever the text order
  EXPECT_EQ(c.old_features_read, (std::vector<size_t>{0}));
}

TEST_F(PredicateTest, EnumsCompareByValueName) {
  EXPECT_EQ(eval("old.e == 'Y'", {0, 1}), 1);
  EXPECT_EQ(eval("old.e == 'Y'", {0, 2}), 0);
  EXPECT_EQ(eval("old.e != 'Y'", {0, 2}), 1);
  EXPECT_EQ(eval("'Z' == old.e", {0, 2}), 1);
  // g is (V, H), h is (H, V): digit 0 of g and digit 1 of h are both named V.
  EXPECT_EQ(eval("new.g == new.h", {0, 0}, {0, 0, 1, 0}), 1);
  EXPECT_EQ(eval("new.g == new.h", {0, 0}, {0, 0, 0, 0}), 0);
  EXPECT_EQ(eval("new.g != new.h", {0, 0}, {0, 1, 1, 0}), 1);
  // e (X, Y, Z) against k (X, Q): only X is shared.
  EXPECT_EQ(eval("old.e == new.k", {0, 0}, {0, 0, 0, 0}), 1);
  EXPECT_EQ(eval("old.e == new.k", {0, 1}, {0, 0, 0, 1}), 0);
  EXPECT_EQ(eval("old.e == new.k", {0, 0}, {0, 0, 0, 1}), 0);
  EXPECT_EQ(eval("new.g == new.g"), 1);
}

TEST_F(PredicateTest, ConditionalYieldsEnums) {
  const std::string text = "old.e == (new.g == 'V' ? 'X' : 'Z')";
  EXPECT_EQ(eval(text, {0, 0}, {0, 0, 0, 0}), 1);
  EXPECT_EQ(eval(text, {0, 2}, {0, 0, 0, 0}), 0);
  EXPECT_EQ(eval(text, {0, 2}, {0, 1, 0, 0}), 1);
  // A ?: mixing a feature and a literal, compared with a feature of another domain.
  const std::string mixed = "(new.x > 5 ? new.k : 'Y') == old.e";
  EXPECT_EQ(eval(mixed, {0, 0}, {6, 0, 0, 0}), 1);  // k = X, e = X
  EXPECT_EQ(eval(mixed, {0, 1}, {6, 0, 0, 1}), 0);  // k = Q, e = Y
  EXPECT_EQ(eval(mixed, {0, 1}, {5, 0, 0, 1}), 1);  // 'Y' == Y
}

TEST_F(PredicateTest, ShortCircuitSkipsErrors) {
  EXPECT_EQ(eval("false && 1 / 0 == 0"), 0);
  EXPECT_EQ(eval("true || 1 / 0 == 0"), 1);
  EXPECT_EQ(eval("true ? 1 : 1 / 0"), 1);
  EXPECT_EQ(eval("false ? 1 / 0 : 2"), 2);
  EXPECT_EQ(eval("old.a != 0 && 100 / old.a == 50", {2, 0}), 1);
  EXPECT_EQ(eval("old.a != 0 && 100 / old.a == 50", {0, 0}), 0);
  EXPECT_EQ(eval_error("true && 1 / 0 == 0").column, 11);
  EXPECT_EQ(eval_error("false || 1 % 0 == 0").column, 12);
}

TEST_F(PredicateTest, SubexpressionsWithoutOldFeaturesAreHoisted) {
  CompiledPredicate c =
      compile_predicate("old.a == lowest_bit(new.x & 31) + min(new.x, 3)", scope_);
  ASSERT_EQ(c.program.hoisted.size(), 1u);  // the whole right side, computed once per projection
  EXPECT_EQ(c.program.code.size(), 3u);     // load old.a, load hoisted, ==
  EXPECT_EQ(eval("old.a == lowest_bit(new.x & 31) + min(new.x, 3)", {6, 0}, {12, 0, 0, 0}), 1);
  // A hoisted subexpression that fails is an error only where the body evaluates it.
  const std::string guarded = "old.a == 0 || new.x / (new.x - 12) == 1";
  EXPECT_EQ(eval(guarded, {0, 0}, {12, 0, 0, 0}), 1);
  try {
    eval(guarded, {1, 0}, {12, 0, 0, 0});
    FAIL() << "no error";
  } catch (const EvalFault& f) {
    EXPECT_EQ(f.column, 21);
    EXPECT_EQ(f.message, "division by zero in 12 / 0");
  }
  EXPECT_EQ(eval(guarded, {1, 0}, {24, 0, 0, 0}), 0);
  EXPECT_EQ(eval(guarded, {1, 0}, {25, 0, 0, 0}), 1);
}

TEST_F(PredicateTest, EvaluationErrors) {
  auto expect_fault = [&](const std::string& text, int column, const std::string& fragment) {
    EvalFault f = eval_error(text);
    EXPECT_EQ(f.column, column) << text;
    EXPECT_THAT(f.message, HasSubstr(fragment)) << text;
  };
  expect_fault("1 / 0", 3, "division by zero in 1 / 0");
  expect_fault("5 % 0", 3, "modulo by zero in 5 % 0");
  expect_fault("9223372036854775807 + 1", 21, "integer overflow in 9223372036854775807 + 1");
  expect_fault("-9223372036854775808 - 1", 22, "integer overflow");
  expect_fault("4611686018427387904 * 2", 21, "integer overflow");
  expect_fault("-9223372036854775808 / -1", 22, "integer overflow");
  expect_fault("-(-9223372036854775808)", 1, "integer overflow in -(-9223372036854775808)");
  expect_fault("abs(-9223372036854775808)", 1, "integer overflow in abs");
  expect_fault("1 << 63", 3, "integer overflow in 1 << 63");
  expect_fault("3 << 62", 3, "integer overflow");
  expect_fault("1 << 64", 3, "shift count outside 0..63");
  expect_fault("1 << -1", 3, "shift count outside 0..63");
  expect_fault("1 >> 64", 3, "shift count outside 0..63");
  expect_fault("bit(1, 64)", 1, "bit index outside 0..63");
  expect_fault("bit(1, -1)", 1, "bit index outside 0..63");
}

TEST_F(PredicateTest, TypeErrorsWithColumns) {
  struct Case {
    std::string text;
    int column;
    std::string fragment;
  };
  const std::vector<Case> cases = {
      {"1 + 2", 1, "a \"where\" predicate must be boolean, but this one is an integer"},
      {"old.e", 1, "must be boolean, but this one is an enum"},
      {"old.a && true", 1, "'&&' needs booleans, but old.a is an integer"},
      {"true || 0", 9, "'||' needs booleans, but the right operand is an integer"},
      {"!5", 2, "'!' needs booleans"},
      {"-true == 1", 2, "'-' needs integers, but its operand is a boolean"},
      {"~old.e == 1", 2, "'~' needs integers, but old.e is an enum"},
      {"1 ? true : false", 1, "the condition of '?:' must be a boolean, but it is an integer"},
      {"true ? 1 : false", 6, "the branches of '?:' differ in type: an integer and a boolean"},
      {"1 == true", 3,
       "'==' compares two integers, two booleans or two enums, got an integer and a boolean"},
      {"old.e == 1", 7, "got an enum and an integer"},
      {"old.e < 'X'", 1,
       "'<' needs integers, but old.e is an enum; enums compare only with '==' and '!='"},
      {"old.e + 1 == 2", 1, "'+' needs integers, but old.e is an enum"},
      {"new.x * old.e == 0", 9, "'*' needs integers, but old.e is an enum"},
      {"abs(old.e) == 1", 5, "'abs' needs integers, but old.e is an enum"},
      {"abs(true) == 1", 5, "'abs' needs integers, but argument 1 is a boolean"},
      {"6 & 3 == 3", 5, "'&' needs integers, but the right operand is a boolean"},
      {"old.e == 'W'", 10, "'W' is not a value of old.e (X, Y, Z)"},
      {"new.g != 'X'", 10, "'X' is not a value of new.g (V, H)"},
      {"old.e == (new.g == 'V' ? 'X' : 'V')", 32, "'V' is not a value of old.e (X, Y, Z)"},
      {"(new.g == 'V' ? 'Q' : 'Y') == old.e", 17, "'Q' is not a value of old.e"},
      {"'X' == 'Y'", 5, "'==' compares enum literals only"},
      {"(true ? 'X' : 'Y') != 'X'", 20, "'!=' compares enum literals only"},
      {"(new.x > 0 ? new.k : old.e) == 'W'", 32,
       "'W' is not a value of new.k (X, Q) or old.e (X, Y, Z)"},
      {"new.nope == 1", 1, "unknown feature 'nope' in the target schema dst@1"},
      {"old.zzz == 1", 1, "unknown feature 'zzz' in the source schema src@1"},
      {"1 == 1 && old.other == 1", 11, "old.other belongs to another rule (rules[4])"},
      {"lowbit(new.x) == 1", 1, "unknown function 'lowbit'"},
      {"min(1) == 1", 1, "function 'min' takes 2 arguments, got 1"},
      {"1 == abs(1, 2)", 6, "function 'abs' takes 1 argument, got 2"},
      {"popcount() == 0", 1, "function 'popcount' takes 1 argument, got 0"},
      {"9223372036854775808 == 0", 1,
       "integer literal 9223372036854775808 is outside the int64 range"},
      {"1 == -9223372036854775809", 7,
       "integer literal -9223372036854775809 is outside the int64 range"},
      {"99999999999999999999999 == 0", 1, "outside the int64 range"},
      {"1 = 1", 3, "'=' is not an operator; write '=='"},
      {"(1 == 1", 8, "expected ')' to close '('"},
      {"1 == 1)", 7, "unexpected ')' after the end of the expression"},
      {"old.e == \"X\"", 10, "enum literals are written in single quotes"},
      {"010 == 8", 1, "leading zero"},
      {"0x10 == 16", 1, "malformed number"},
      {"x == 1", 1, "unknown name 'x'; write old.x or new.x"},
      {"new.g == 'V", 10, "unterminated enum literal"},
      {"", 1, "unexpected end of the expression"},
      {"1 ==", 5, "unexpected end of the expression"},
      {"old. == 1", 6, "expected a feature name after 'old.'"},
      {"new x == 1", 5, "expected '.' after 'new'"},
      {"true ? 1 == 1", 14, "expected ':' of '?:'"},
      {"1 == 1 # 2", 8, "unexpected character '#'"},
      {"min(1 2) == 1", 7, "expected ')' to close the arguments of 'min'"},
  };
  for (const Case& c : cases) {
    PredicateError e = load_error(c.text);
    EXPECT_EQ(e.column, c.column) << c.text << " -> " << e.message;
    EXPECT_THAT(e.message, HasSubstr(c.fragment)) << c.text;
  }
}

TEST_F(PredicateTest, ColumnsCountCodePoints) {
  // 'é' is two bytes; '!=' is the 5th character.
  PredicateError e = load_error("'\xC3\xA9' != '\xC3\xBC'");
  EXPECT_EQ(e.column, 5);
  EXPECT_EQ(column_of("a\xC3\xA9z", 3), 3);
}

TEST_F(PredicateTest, DeepNestingIsAnErrorNotACrash) {
  std::string text(1000, '(');
  text += "1";
  text += std::string(1000, ')');
  text += " == 1";
  EXPECT_THAT(load_error(text).message, HasSubstr("nested too deeply"));
  std::string ok(100, '(');
  ok += "1" + std::string(100, ')') + " == 1";
  EXPECT_EQ(eval(ok), 1);
}

TEST_F(PredicateTest, DeepRightNestingNeedsABigStack) {
  // 150 nested additions, each waiting for its right operand: exceeds the inline stack.
  std::string text;
  for (int i = 0; i < 150; ++i) text += "1 + (";
  text += "1" + std::string(150, ')');
  EXPECT_EQ(eval(text), 151);
}

}  // namespace
}  // namespace qmigrate::detail

namespace qmigrate::detail {
namespace {

// A flat chain of `terms` copies of `operand` joined by `op`.
std::string chain(const std::string& operand, const std::string& op, int terms) {
  std::string text = operand;
  for (int i = 1; i < terms; ++i) text += " " + op + " " + operand;
  return text;
}

// Long flat chains of binary operators build a left spine of any length; the checker, the code
// generator and the tree's destructor walk it in a loop instead of recursing once per operator
// (10 000 and 200 000 terms overflowed the native stack before).
TEST_F(PredicateTest, LongFlatBinaryChainsCompileAndRun) {
  for (int terms : {10'000, 200'000}) {
    SCOPED_TRACE(terms);
    EXPECT_EQ(eval(chain("1", "+", terms)), terms);
    EXPECT_EQ(eval(chain("1", "*", terms)), 1);
    EXPECT_EQ(eval(chain("1", "|", terms)), 1);
    EXPECT_EQ(eval(chain("old.a", "-", terms), {1, 0}), 1 - (terms - 1));
    EXPECT_EQ(eval(chain("true", "&&", terms)), 1);
    EXPECT_EQ(eval(chain("false", "||", terms) + " || new.x == 3", {0, 0}, {3, 0, 0, 0}), 1);
    EXPECT_EQ(eval(chain("true", "==", terms)), 1);
    // A negated chain is generated as its De Morgan dual, in the same loop.
    EXPECT_EQ(eval("!(" + chain("old.a == 1", "||", terms) + ")", {1, 0}), 0);
    EXPECT_EQ(eval("!(" + chain("old.a == 1", "&&", terms) + ")", {1, 0}), 0);
    EXPECT_EQ(eval("!(" + chain("old.a == 1", "&&", terms) + " && false)", {1, 0}), 1);
  }
}

TEST_F(PredicateTest, LongChainsKeepTheirTypeErrorsAndColumns) {
  // The type error is at the operand that breaks the chain, deep in the spine.
  const std::string text = chain("1", "+", 5000) + " + true + 1";
  const PredicateError e = load_error(text + " == 1");
  EXPECT_THAT(e.message, HasSubstr("'+' needs integers"));
  EXPECT_EQ(e.column, static_cast<int>(text.size() - std::string(" + true + 1").size() + 4));
}

TEST_F(PredicateTest, NestingBeyondTheLimitIsRejectedAtItsColumn) {
  // Each construct that nests counts one level: unary operators, ?:, calls, parentheses.
  for (const std::string& opener :
       {std::string("-"), std::string("!"), std::string("abs("), std::string("(")}) {
    SCOPED_TRACE(opener);
    std::string text;
    for (int i = 0; i < 5000; ++i) text += opener;
    const PredicateError e = load_error(text + "1");
    EXPECT_THAT(e.message, HasSubstr("nested too deeply (more than 200 levels"));
    EXPECT_EQ(e.column, static_cast<int>(201 * opener.size() + 1));
  }
  std::string ternary;
  for (int i = 0; i < 5000; ++i) ternary += "true ? 1 : ";
  EXPECT_THAT(load_error(ternary + "1").message, HasSubstr("nested too deeply"));
}

// The parts of a split predicate hold exactly where it holds (at every value of a, e and x, with
// the enum new features at 0).
void expect_parts_equal_whole(const std::string& text, const PredicateScope& scope,
                              const std::vector<PredicatePart>& parts) {
  const CompiledPredicate whole = compile_predicate(text, scope);
  for (int64_t a = -100; a <= 100; a += 7)
    for (int64_t e = 0; e < 3; ++e)
      for (int64_t x : {0, 1, 2, 3, 4, 5, 40, 41, 1023}) {
        const std::vector<int64_t> old_values = {a, e}, new_values = {x, 0, 0, 0};
        auto run = [&](const CompiledPredicate& c, const std::vector<size_t>& old_features) {
          std::vector<int64_t> slots;
          for (size_t f : old_features) slots.push_back(old_values[f]);
          for (size_t g : c.new_features) slots.push_back(new_values[g]);
          slots.resize(c.program.slot_count());
          return c.program.run_all(slots.data()) != 0;
        };
        bool all = true;
        for (const PredicatePart& part : parts) all = run(part.predicate, part.old_features) && all;
        EXPECT_EQ(run(whole, {0, 1}), all) << text << " at a=" << a << " e=" << e << " x=" << x;
      }
}

TEST_F(PredicateTest, SplitsAConjunctionOverDisjointOldFeatures) {
  const std::string joint = "old.a == new.x / 2 && old.e == new.k";
  const auto parts = split_conjunction(joint, scope_);
  ASSERT_EQ(parts.size(), 2u);
  EXPECT_EQ(parts[0].old_features, std::vector<size_t>{0});
  EXPECT_EQ(parts[0].predicate.new_features, std::vector<size_t>{0});
  EXPECT_EQ(parts[1].old_features, std::vector<size_t>{1});
  EXPECT_EQ(parts[1].predicate.new_features, std::vector<size_t>{3});
  expect_parts_equal_whole(joint, scope_, parts);
  // An operand without old features joins the part of the first one with; operands keep their
  // order; parentheses around the whole do not matter.
  for (const std::string text :
       {"new.x > 3 && old.e != 'Y' && old.a <= new.x - 50 && old.a > -20",
        "(old.e == 'X' || old.e == 'Z') && (abs(old.a) < new.x) && new.x % 2 == 1",
        "(old.a == new.x && old.e == 'Z')"}) {
    const auto split = split_conjunction(text, scope_);
    ASSERT_EQ(split.size(), 2u) << text;
    expect_parts_equal_whole(text, scope_, split);
  }
}

TEST_F(PredicateTest, DoesNotSplitWhatIsNotAConjunctionOverDisjointFeatures) {
  for (const std::string text :
       {"old.a == 1",                                       // e is read by no operand
        "old.a == 1 || old.e == 'X'",                       // not a conjunction
        "old.a > 0 && (old.e == 'X' ? old.a : 0) < new.x",  // the operands share a
        "!(old.a == 1 && old.e == 'X')", "old.a == new.x"}) {
    EXPECT_TRUE(split_conjunction(text, scope_).empty()) << text;
  }
}

}  // namespace
}  // namespace qmigrate::detail
