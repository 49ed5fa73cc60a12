// Internal: the loaded form of a relation (docs/reference.md, "Relations"), shared by relation.cpp
// (loading, accepts) and value_sets.cpp (tabulate).
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "relation/predicate.h"

namespace qmigrate::detail {

struct Rule {
  Relation::RuleKind kind = Relation::RuleKind::kAny;
  size_t index = 0;                  // position in "rules"
  std::vector<size_t> old_features;  // source feature indices, ascending (= slot order)
  std::vector<size_t> new_features;  // target feature indices read, ascending
  std::string label;                 // "rules[2] (old: dist_v)"
  // Copies of the features involved (same order as the index vectors), so that a rule can
  // evaluate and describe values without the schemas.
  std::vector<Feature> old_defs;
  std::vector<Feature> new_defs;

  // kSame: for an enum, new digit -> the old digit of the same value name, or -1.
  // (Ints are matched arithmetically, without a table: the domain may be huge.)
  std::vector<int64_t> same_enum_old_digit;
  // kWhere
  std::string where_text;
  Program program;
  // kWhere over several old features whose body cannot fault: the rule as parts over disjoint
  // old features (each a kWhere rule of its own; split_conjunction), or empty. The product of
  // the parts' value sets is the rule's wherever no hoisted subexpression faults (tabulate
  // checks that).
  std::vector<Rule> parts;
  // kWhere that is a conjunction, not one equality: its operands that are one equality each
  // (equality_join.h), in order, each as a rule of its own over the same old features. Where one
  // is joined and the body cannot fault, its set at a projection holds every tuple at which the
  // body may hold, so tabulate evaluates the body there only.
  std::vector<Rule> joined_operand;
  // kTable: each row as (projection, old tuple). The projection is the mixed-radix index of the
  // row's new digits over new_features (first most significant, as RuleValueSets numbers
  // projections); the old tuple the mixed-radix index of its old digits over old_features.
  std::vector<std::pair<uint64_t, uint64_t>> table_rows;    // in file order
  std::vector<std::pair<uint64_t, uint64_t>> table_lookup;  // the same, sorted
  bool table_otherwise_any = false;
  // The rule's "doc", or "".
  std::string doc;

  // kTable: the projection of these digits of every target feature / old tuple of these digits
  // of every source feature.
  uint64_t table_projection(std::span<const uint64_t> new_digits) const;
  uint64_t table_old_tuple(std::span<const uint64_t> old_digits) const;
  // The rows of table_lookup with this projection.
  std::span<const std::pair<uint64_t, uint64_t>> table_rows_of(uint64_t projection) const;

  // kSame: the old digit equal to this new digit, if any.
  std::optional<uint64_t> same_old_digit(uint64_t new_digit) const;

  // kWhere, in two steps: prepare() once per combination of new values, then evaluate() per
  // old tuple. `slots` has program.slot_count() entries: old features, then new features (as
  // numbers for ints and digits for enums), then hoisted values (filled by prepare).
  // evaluate() throws Error(kEvaluation) with `origin`, the rule, the column and the values of
  // the rule's features.
  void prepare(int64_t* slots, std::optional<HoistFaults>& faults) const {
    program.prepare(slots, faults);
  }
  bool evaluate(const int64_t* slots, const HoistFaults* faults, const std::string& origin) const;
  // Slot value of a digit of old_defs[i] / new_defs[i].
  static int64_t slot_value(const Feature& f, uint64_t digit) { return f.value_of(digit); }
};

}  // namespace qmigrate::detail

namespace qmigrate {

struct Relation::Impl {
  std::string from_id;
  std::string to_id;
  std::string description;
  std::string origin;
  std::string text;
  std::vector<detail::Rule> rules;
};

}  // namespace qmigrate
