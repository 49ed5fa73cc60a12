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

#include <cassert>
#include <cstdint>
#include <initializer_list>
#include <span>
#include <vector>

#include "qmigrate/relation.h"
#include "qmigrate/schema.h"

namespace qmigrate::detail {

struct Rule;  // relation/relation_impl.h

// A list of value sets in two arrays, the offsets of every set end to end and where each set
// begins, so that a rule with millions of sets (`same` over a large feature) costs two
// allocations instead of one per set. Set i is (*this)[i].
class ValueSetList {
 public:
  ValueSetList() = default;
  ValueSetList(std::initializer_list<std::vector<uint64_t>> sets) {
    for (const auto& set : sets) push_back(set);
  }

  size_t size() const { return begin_.size() - 1; }
  bool empty() const { return size() == 0; }
  std::span<const uint64_t> operator[](size_t i) const {
    return {offsets_.data() + begin_[i], offsets_.data() + begin_[i + 1]};
  }
  void push_back(std::span<const uint64_t> set) {
    offsets_.insert(offsets_.end(), set.begin(), set.end());
    begin_.push_back(offsets_.size());
  }
  // The list whose set i is offsets[begin[i] .. begin[i + 1]) (begin: ascending, from 0 to
  // offsets.size()), built elsewhere (in parallel).
  static ValueSetList from_arrays(std::vector<uint64_t> offsets, std::vector<uint64_t> begin) {
    assert(!begin.empty() && begin.front() == 0 && begin.back() == offsets.size());
    ValueSetList list;
    list.offsets_ = std::move(offsets);
    list.begin_ = std::move(begin);
    return list;
  }
  void reserve(size_t sets, size_t offsets) {
    begin_.reserve(sets + 1);
    offsets_.reserve(offsets);
  }
  // The offsets of every set together.
  size_t offset_count() const { return offsets_.size(); }
  bool operator==(const ValueSetList&) const = default;

  // Iterates the sets (each a span), for range-for.
  class Iterator {
   public:
    using value_type = std::span<const uint64_t>;
    using difference_type = std::ptrdiff_t;
    Iterator() = default;
    Iterator(const ValueSetList* list, size_t i) : list_(list), i_(i) {}
    value_type operator*() const { return (*list_)[i_]; }
    Iterator& operator++() {
      ++i_;
      return *this;
    }
    Iterator operator++(int) {
      Iterator before = *this;
      ++i_;
      return before;
    }
    bool operator==(const Iterator& other) const { return i_ == other.i_; }

   private:
    const ValueSetList* list_ = nullptr;
    size_t i_ = 0;
  };
  Iterator begin() const { return {this, 0}; }
  Iterator end() const { return {this, size()}; }

 private:
  std::vector<uint64_t> offsets_;
  std::vector<uint64_t> begin_{0};
};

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
  ValueSetList sets;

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
// the candidate tuples its predicate allows (relation/predicate_solver.h), or as a join when it
// is one equality between old and new values (relation/equality_join.h), unless
// `solve_predicates` is false (for tests: the result is the same).
//
// With `split_rules` (the transfer engine's input), a `where` rule whose predicate is a
// conjunction of parts over disjoint old features (Rule::parts) is tabulated as those parts,
// several RuleValueSets in its place, when that gives the same sets: the engine takes an image
// as the product of its rules' sets, so its result is the same. Other callers index the result
// by rule and leave it false.
std::vector<RuleValueSets> tabulate(const Relation& relation, const Schema& source,
                                    const Schema& target, int threads, bool solve_predicates = true,
                                    bool split_rules = false);

// The most old-tuple offsets one rule's distinct value sets may hold together: 1/20 of the
// machine's physical memory (an offset costs 8 bytes here and up to 8 more in the transfer
// engine), at least 2^26. Each chunk of projections computed in parallel may hold its share of
// it (the budget over the chunks of a wave, distinct within the chunk) before it is merged.
// Beyond either, tabulate() throws Error(kUnsupported) naming the rule, instead of exhausting
// memory.
uint64_t image_offset_budget();
// For tests: replaces image_offset_budget() (0 restores the machine's).
void set_image_offset_budget(uint64_t offsets);

// The predicate evaluations of the parts of a `where` rule that the solver does not bound, as
// tabulate() with split_rules runs them: (combinations of the new values a part reads) x (its
// old tuples), summed over such parts (at most UINT64_MAX); 0 when every part is solved, and
// for the other kinds of rule.
uint64_t unsolved_evaluations(const Rule& rule);

}  // namespace qmigrate::detail
