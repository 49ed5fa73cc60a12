// Internal: a relation's rules tabulated once per migration, so that the transfer engine never
// re-evaluates a predicate per target pair (docs/reference.md, "Relations"
// and "Transfer semantics").
//
// A rule's value set depends only on the digits of the new features it reads, so it is
// evaluated once per distinct combination of those digits (a "projection"), and equal sets
// are stored once. A set is given as the source pair-index offsets of its old tuples:
// sum over the rule's old features f of digit_f * source.pair_stride(f). Because every
// source feature belongs to exactly one rule, a source pair index of the image is the sum of
// one offset from each rule's set.
#pragma once

#include <cstdint>
#include <vector>

#include "qmigrate/relation.h"
#include "qmigrate/schema.h"

namespace qmigrate::detail {

struct RuleValueSets {
  Relation::RuleKind kind = Relation::RuleKind::kAny;
  std::vector<size_t> new_features;  // = relation.rule_new_features(rule)
  std::vector<size_t> old_features;  // = relation.rule_old_features(rule)
  // Digit weights of new_features in the projection index (mixed radix, first most
  // significant), and the number of projections (product of their domain sizes; 1 if none).
  std::vector<uint64_t> projection_strides;
  uint64_t projection_count = 1;
  // set_of_projection[p] indexes `sets`; size projection_count.
  std::vector<uint32_t> set_of_projection;
  // Distinct value sets, each ascending and duplicate-free; a set may be empty (uncovered).
  std::vector<std::vector<uint64_t>> sets;

  // The projection index of a target pair given the digits of all target features.
  uint64_t projection_of(const uint64_t* target_digits) const {
    uint64_t p = 0;
    for (size_t i = 0; i < new_features.size(); ++i)
      p += target_digits[new_features[i]] * projection_strides[i];
    return p;
  }
};

// Tabulates every rule of `relation` (from `source` to `target`, which must be the schemas it
// was loaded with). Uses up to `threads` threads (0: all cores). Throws Error(kEvaluation)
// from a failing predicate, naming the rule and the values. A `where` rule is evaluated only at
// the candidate tuples its predicate allows (relation/predicate_solver.h) unless
// `solve_predicates` is false (for tests: the result is the same).
std::vector<RuleValueSets> tabulate(const Relation& relation, const Schema& source,
                                    const Schema& target, int threads,
                                    bool solve_predicates = true);

}  // namespace qmigrate::detail
