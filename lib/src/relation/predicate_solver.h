// Internal: candidate values for the old features of a `where` rule, solved from the
// predicate, so that tabulate() evaluates it at a few tuples per projection instead of at every
// tuple of the old domain. `old.b == new.b2 / 2` over 65,536 values of b costs 2 evaluations
// per projection instead of 65,536; without this a refinement of a large feature is quadratic
// in its size.
//
// The solver reads the compiled body (predicate.h): comparisons of an old feature, through
// + - * / << >> by constants, + - * / << >> by new features and hoisted subexpressions (a
// divisor that is never zero, a shift count in 0..63), % by one that is never zero, ^ by any of
// them, min() and max() with either, negation, abs() and squares, with a value that reads no old
// feature (a constant, a new feature, a hoisted subexpression) bound that feature to ranges per
// projection (two through abs, one per period through %, up to 128 aligned blocks through ^); the
// candidates are a union of boxes (a range per old feature): && intersects, || and ?: unite, a
// condition on values known at the projection (new features, hoisted subexpressions, given old
// features) is every box or none there, a value of ?: is one of its branches' (each where its
// path runs: the else branch where a condition that is one comparison fails), and anything else
// bounds nothing. So a mode switch `(new.m
// == 0 && old.b == new.b) || (new.m != 0 && old.b == new.b / 2)` costs one evaluation per
// projection, `abs(old.b - new.b) <= 1` three, and
// `(old.b + new.offset) % 360 == new.b` (a circular scale recalibrated by a new feature) one.
// A hoisted subexpression's range, which the steps' fault and overflow checks need, comes from
// running it at every combination of the new features it reads (up to a budget). A joint rule that
// bounds an old feature only through the others (`old.a * 256 + old.b == new.ab`, two features
// merged into one) is solved for that feature with the others given (inputs like the new
// features) or ranged (any value of their domain, through + - and comparisons), so that
// tabulate() solves such a rule one feature at a time (value_sets.cpp). A value of one free old
// feature alone that no step describes
// (`old.b ^ (old.b >> 1)`, `old.b % 8`, `old.d * old.d`, `popcount(old.b)`) is tabulated over
// the feature's domain once, when the solver is made (up to kMaxIndexedValues values), and
// starts a chain as the feature itself would: the preimage of the chain is a range of its
// results, which an index turns into the feature's values, so a Gray-coded or bit-swapped
// sensor costs one evaluation per projection instead of one per old value. Exact by
// construction:
//  - the boxes are a superset of the tuples for which the predicate holds, and the predicate
//    still decides every candidate, so the set is the one the full enumeration gives;
//  - a solver is made only when no evaluation of the body can fault (every operation that may
//    fault is a step on an old feature by a constant or a new feature, checked over both
//    domains, or % and bit() by a safe constant, or a tabulated value of one old feature, which
//    faulted at none of its values), and a projection where a hoisted subexpression faulted is
//    enumerated in full, so the errors are those of the full enumeration too.
#pragma once

// GCC 12 warns of a memcpy in small_vector's copy that reads past its inline buffer on a path
// that never runs (a false positive of -Wstringop-overread after inlining).
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wstringop-overread"
#endif
#include <boost/container/small_vector.hpp>
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif
#include <cstdint>
#include <optional>
#include <span>
#include <utility>
#include <vector>

#include "relation/predicate.h"

namespace qmigrate::detail {

// Exact arithmetic on int64 bounds (products of two of them, sums of a few).
__extension__ typedef __int128 SolverWide;

class CandidateSolver {
 public:
  // The values [min, max] of an old feature (every value between them is in its domain).
  using Range = std::pair<int64_t, int64_t>;
  // One range per old feature (slot order): the tuples of their Cartesian product. Inline for
  // up to four features: candidates() runs once per projection, so its boxes are not allocated.
  using Box = boost::container::small_vector<Range, 4>;
  // Ranges of a value in 128 bits, while a preimage is computed.
  using WideRange = std::pair<SolverWide, SolverWide>;
  using WideRanges = boost::container::small_vector<WideRange, 8>;

  // A solver for `program`, whose slots 0..domains.size()-1 are the rule's old features with
  // these domains, and the next new_domains.size() its new features with those; nullopt when the
  // body may fault or the predicate bounds no old feature. With `free_slot`, every other old
  // feature is given: an input like the new ones (its slot filled before candidates(), the
  // boxes holding its value), and a step on the free feature may then be by a sum, difference
  // or product of given features, new features and constants, so that `old.a * 16 + old.b ==
  // new.ab` is solved for b at each value of a (free_slot 1), or for a at each value of b
  // (free_slot 0). The old features in `ranged` (with free_slot, none of them it) are neither
  // solved nor given: any value of their domain, so that a step by one (+ and - only) or a
  // comparison with one bounds the free feature for all of them at once (`old.a * 256 + old.b
  // == new.ab` bounds a to one value whatever b is). Solving the features one at a time, each
  // given the ones before and with the ones after ranged, costs a few candidates per feature
  // where giving every other feature costs all of their tuples.
  static std::optional<CandidateSolver> make(const Program& program, std::span<const Range> domains,
                                             std::span<const Range> new_domains = {},
                                             std::optional<size_t> free_slot = std::nullopt,
                                             std::span<const size_t> ranged = {});

  // The candidates at the projection whose new and hoisted slots are filled (prepare() without
  // a fault): boxes within the domains, or false when there would be more than kMaxBoxes of
  // them (kMaxRuns for a rule over one old feature; then every tuple is a candidate). With one
  // old feature, the boxes are disjoint and ascending; with more they may overlap.
  bool candidates(const int64_t* slots, std::vector<Box>& out) const;
  // Whether every box bounds every free old feature (each is compared on every path of ||, ?:),
  // so that no candidate box is a whole domain.
  bool bounds_every_feature() const;
  static constexpr size_t kMaxBoxes = 64;
  // Over one old feature the boxes are ranges, intersected by a sweep instead of pairwise, so
  // more of them pay: `old.b % 1024 == new.a` over 2^18 values of b selects 256 runs.
  static constexpr size_t kMaxRuns = 4096;
  // The most values tabulated for the functions of one old feature alone in a predicate, in
  // all (a feature of more values is not tabulated; each index costs at most 20 bytes a value).
  static constexpr uint64_t kMaxIndexedValues = uint64_t{1} << 22;

  // The values of a feature's slot, digit 0's and the last digit's (Feature::value_of is
  // increasing), one range per feature.
  static std::vector<Range> domains_of(std::span<const Feature> features) {
    std::vector<Range> box;
    for (const Feature& f : features) box.emplace_back(f.value_of(0), f.value_of(f.size() - 1));
    return box;
  }

  // A value that reads no free old feature: a constant, a slot (a new or given feature), a
  // hoisted subexpression, an expression of terms (exprs_[value]), or a ranged old feature
  // (slot value), which has no value, only its domain.
  struct Term {
    enum class Kind { kConst, kSlot, kHoisted, kExpr, kRanged } kind = Kind::kConst;
    int64_t value = 0;
    bool operator==(const Term&) const = default;
  };
  // a op b for op kAdd, kSub or kMul, with its range (no value of its terms overflows it);
  // ranged when a term is, and then only its range is known.
  struct Expr {
    OpCode op = OpCode::kAdd;
    Term a, b;
    int64_t lo = 0, hi = 0;
    bool ranged = false;
  };
  // One operation on an old feature's value x by a term c: kAdd (x + c), kSub (x - c), kNeg
  // (c - x), kMin, kMax, and by a constant c also kMul, kDiv, kShl or kShr of OpCode; or kAbs
  // (|x|, c unused), or kMul with `square` (x * x, c unused: a distance squared). With the range
  // of its input over the domain.
  struct Step {
    OpCode op = OpCode::kAdd;
    Term by;
    int64_t in_lo = 0, in_hi = 0;
    bool square = false;
    bool operator==(const Step&) const = default;
  };
  // A node of the candidate expression: every value, a comparison `chain(old.X) OP term`, a
  // test `term OP other` of values known at the projection (every value where it holds, none
  // where it does not: `new.mode == 0 && old.b == new.b` has no candidates at the other
  // modes), or the intersection or union of two nodes.
  struct Node {
    enum class Kind { kAll, kCompare, kTest, kAnd, kOr } kind = Kind::kAll;
    OpCode compare = OpCode::kEq;  // kEq, kLt, kLe, kGt or kGe: chain OP term; kTest also kNe
    int chain = -1;
    Term term;
    int a = -1, b = -1;
    Term other;  // kTest: the right-hand side
  };
  // A function of one old feature's value, tabulated over its domain: the distinct results in
  // ascending order, and for each the ascending, disjoint runs of the values that give it
  // (runs[group_begin[k] .. group_begin[k + 1]) for keys[k]), as offsets from the domain's first
  // value.
  struct Index {
    int64_t first = 0;
    std::vector<int64_t> keys;
    std::vector<uint32_t> group_begin;
    std::vector<std::pair<uint32_t, uint32_t>> runs;
  };
  struct Chain {
    size_t slot = 0;  // the old feature it starts from
    int index = -1;   // or, from a function of it: indexes_[index]
    std::vector<Step> steps;
    int64_t out_lo = 0, out_hi = 0;  // the chain's value range over the domain
  };

 private:
  using WideBox = boost::container::small_vector<WideRange, 4>;
  using WideBoxes = boost::container::small_vector<WideBox, 4>;
  // The boxes of `node` into `out` (empty on entry); false when they would be more than
  // box_limit().
  bool eval(int node, const int64_t* slots, WideBoxes& out) const;
  // A side of && or ||: a fixed node's boxes in place, else eval() into `own`.
  bool side(int node, const int64_t* slots, WideBoxes& own, const WideBoxes*& boxes) const;
  bool reads_slots(int node) const;
  bool term_reads_slots(const Term& term) const;
  void fix_nodes();
  // The boxes of the values of old feature `slot` whose function `index` has a result in one
  // of `results`, into `out` (empty on entry); false when they would be more than box_limit()
  // (or the runs collected before they are merged more than kMaxRuns).
  bool from_index(const Index& index, size_t slot, const WideRanges& results, WideBoxes& out) const;
  size_t box_limit() const { return domains_.size() == 1 ? kMaxRuns : kMaxBoxes; }
  int64_t term_value(const Term& term, const int64_t* slots) const;
  // The values a term may have at `slots`: its value twice, or a ranged term's range.
  std::pair<SolverWide, SolverWide> term_interval(const Term& term, const int64_t* slots) const;
  const WideBox& whole() const { return whole_; }

  std::vector<Chain> chains_;
  std::vector<Node> nodes_;
  std::vector<Expr> exprs_;
  std::vector<Index> indexes_;
  std::optional<size_t> free_slot_;  // when set, every other old slot is an input or ranged
  std::vector<bool> ranged_;         // per old slot
  bool is_ranged(size_t slot) const { return ranged_[slot]; }
  bool is_input(size_t slot) const { return free_slot_ && slot != *free_slot_ && !is_ranged(slot); }
  int root_ = -1;
  std::vector<Range> domains_;
  WideBox whole_;                   // every value: the box of domains_
  std::vector<Range> new_domains_;  // of slots domains_.size() .. (the rule's new features)
  size_t hoisted_base_ = 0;
  // Per node, when it reads no slot (a condition on old features alone, such as old.b % 2 ==
  // 0, whose thousands of runs would otherwise be made again at every projection): eval()'s
  // result, made once by make(); for one feature sorted and disjoint.
  struct Fixed {
    bool ok = false;
    WideBoxes boxes;
  };
  std::vector<std::optional<Fixed>> fixed_;

  friend class SolverBuilder;
};

}  // namespace qmigrate::detail
