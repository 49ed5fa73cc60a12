// Internal: the predicate language of "where" rules (docs/reference.md, "Predicate language").
//
// Text -> tokens -> AST -> static type check -> flat postfix bytecode for a small stack machine.
// Checking happens once when a relation is loaded; the bytecode is what runs 1e7+ times while a
// relation is tabulated, so it has no allocation and no virtual dispatch per evaluation.
//
// Semantics in the details (also in docs/reference.md, "Predicate language"):
// - Values are int64; booleans are 0/1 on the stack; an enum value is a digit of its feature
//   (or, when features with different domains meet in one comparison, the id of its value name).
// - `/` and `%` truncate toward zero as in C; `%` takes the sign of the dividend.
// - Overflow of unary `-`, `+`, `-`, `*`, `/` (INT64_MIN / -1), `abs(INT64_MIN)` is an error.
// - `x << n` is x * 2^n: an error when the result does not fit in int64 (also for negative x);
//   `x >> n` is arithmetic (floor(x / 2^n)). A shift count outside 0..63 is an error, and so is
//   the bit index of `bit(x, i)`, which is defined as `(x >> i) & 1`.
// - `popcount`, `lowest_bit`, `highest_bit` of a negative x look at its 64-bit two's complement
//   (highest_bit(-1) == 64).
// - A literal written directly after a unary minus is negative, so -9223372036854775808 is valid;
//   any other integer literal beyond INT64_MAX is an error. Literals are decimal without
//   leading zeros (C would read 010 as octal).
// - Enum literals are quoted with single quotes and cannot contain a quote. An enum literal must be
//   a value of an enum feature it is compared with: of a feature on the other side of the
//   `==`/`!=` (through any `?:`), or, when the other side holds literals only, of a feature on
//   its own side. A comparison of enum literals alone is an error.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "qmigrate/schema.h"

namespace qmigrate::detail {

// A load-time error in a predicate: 1-based column (in code points) and the message.
struct PredicateError {
  int column = 1;
  std::string message;
};

// An evaluation error: the column of the failing operation and what failed ("division by
// zero in 7 / 0"). Thrown by Program::run; the relation adds the rule and the feature values.
struct EvalFault {
  int column = 1;
  std::string message;
};

enum class ValueType { kInt, kBool, kEnum };

// What a predicate may reference.
struct PredicateScope {
  // The rule's own old features; old.X of the i-th is slot i.
  std::span<const Feature> old_features;
  // Every target feature; new.X may name any of them.
  std::span<const Feature> new_features;
  // For old.X that is not among old_features: where X is instead ("rules[2]"), or "" when the
  // source schema has no such feature. May be empty: then every such X is unknown.
  std::function<std::string(std::string_view)> other_rule_of;
  // Names of the schemas, for messages ("crossroad@2"); may be empty.
  std::string source_id;
  std::string target_id;
};

enum class OpCode : uint8_t {
  kConst,        // push arg
  kLoad,         // push slots[arg]
  kLoadHoisted,  // push slots[hoisted_base + arg], or raise the fault recorded by prepare()
  kMapEnum,      // top = tables[arg][top]
  kNeg,
  kNot,
  kBitNot,
  kMul,
  kDiv,
  kMod,
  kAdd,
  kSub,
  kShl,
  kShr,
  kLt,
  kLe,
  kGt,
  kGe,
  kEq,
  kNe,
  kBitAnd,
  kBitXor,
  kBitOr,
  kAbs,
  kMin,
  kMax,
  kPopcount,
  kBit,
  kLowestBit,
  kHighestBit,
  kJump,             // pc = arg
  kJumpIfFalsePop,   // pop; if 0: pc = arg
  kJumpIfFalseKeep,  // if top == 0: pc = arg (keep it) else pop      (for &&)
  kJumpIfTrueKeep,   // if top != 0: pc = arg (keep it) else pop      (for ||)
};

struct Instr {
  OpCode op;
  int32_t column;  // 1-based column of the operator, for evaluation errors
  int64_t arg;
};

// Faults of hoisted subexpressions, by hoisted index (see Program::prepare).
struct HoistFaults {
  std::vector<std::optional<EvalFault>> faults;
};

// Compiled bytecode. Slots: the rule's old features first (in scope order), then the new
// features it reads (in the order of CompiledPredicate::new_features), then one per hoisted
// subexpression. The value of an int feature is its number (min + digit), of an enum feature
// its digit.
//
// Subexpressions that read no old feature are hoisted: prepare() evaluates them once per
// combination of new values, and run() is then called once per old tuple. A hoisted
// subexpression that fails is recorded and raised only when run() reaches it, so short
// circuits keep their meaning. Thread-safe: const, no shared mutable state.
class Program {
 public:
  // Fills the hoisted slots from the old/new slots of `slots` (size slot_count()).
  void prepare(int64_t* slots, std::optional<HoistFaults>& faults) const;
  // Runs the body; `faults` as left by prepare() (nullptr: none). Throws EvalFault.
  int64_t run(const int64_t* slots, const HoistFaults* faults) const;
  // prepare() and run() in one.
  int64_t run_all(int64_t* slots) const;
  size_t slot_count() const { return hoisted_base + hoisted.size(); }

  std::vector<Instr> code;
  std::vector<std::vector<int64_t>> tables;  // enum digit -> value-name id, for kMapEnum
  size_t max_stack = 1;
  std::vector<Program> hoisted;  // each reads only old/new slots, never hoisted ones
  size_t hoisted_base = 0;
};

struct CompiledPredicate {
  Program program;
  ValueType type = ValueType::kBool;
  // Indices into scope.new_features that the expression reads, ascending; their slots follow
  // the old features' slots in this order.
  std::vector<size_t> new_features;
  // Indices into scope.old_features that the expression reads, ascending.
  std::vector<size_t> old_features_read;
};

// Parses and type-checks an expression of any type. Throws PredicateError.
CompiledPredicate compile_expression(std::string_view text, const PredicateScope& scope);
// The same, and the expression must be boolean (a "where"). Throws PredicateError.
CompiledPredicate compile_predicate(std::string_view text, const PredicateScope& scope);

// One part of a predicate split by split_conjunction(): some of its top-level `&&` operands,
// compiled as their conjunction over the old features they read.
struct PredicatePart {
  std::vector<size_t> old_features;  // indices into scope.old_features, ascending
  CompiledPredicate predicate;       // its slots: these old features, then its new features
};

// The boolean predicate `text` as the conjunction of parts over disjoint old features, when its
// top-level `&&` operands fall into two or more groups that share no old feature and together
// read every one of scope.old_features (an operand that reads none joins the first part); else
// empty. Each part keeps its operands in their order. The parts hold where the predicate holds,
// but not its short circuits across parts: a caller uses them only where no evaluation faults.
// Throws PredicateError as compile_predicate does.
std::vector<PredicatePart> split_conjunction(std::string_view text, const PredicateScope& scope);

// The top-level `&&` operands of the boolean predicate `text`, each compiled alone over the whole
// scope (its slots: every old feature, then the new features it reads), when there are two or
// more; else empty. Throws PredicateError as compile_predicate does.
std::vector<CompiledPredicate> conjunction_operands(std::string_view text,
                                                    const PredicateScope& scope);

// 1-based column of byte offset `offset` in `text`, counting UTF-8 code points.
int column_of(std::string_view text, size_t offset);

}  // namespace qmigrate::detail
