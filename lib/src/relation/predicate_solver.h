// Internal: candidate values for the old feature of a one-feature `where` rule, solved from the
// predicate, so that tabulate() evaluates it at a few values per projection instead of at every
// value of the old domain. `old.b == new.b2 / 2` over 65,536 values of b costs 2 evaluations
// per projection instead of 65,536; without this a refinement of a large feature is quadratic
// in its size.
//
// The solver reads the compiled body (predicate.h): comparisons of old.X, through + - * and /
// by constants, with a value that reads no old feature (a constant, a new feature, a hoisted
// subexpression) bound old.X to a range per projection; && intersects, || and ?: unite, and
// anything else bounds nothing. Exact by construction:
//  - the ranges are a superset of the values for which the predicate holds, and the predicate
//    still decides every candidate, so the set is the one the full enumeration gives;
//  - a solver is made only when no evaluation of the body can fault (every operation that may
//    fault is a + - * / % by a constant on old.X, checked over its whole domain), and a
//    projection where a hoisted subexpression faulted is enumerated in full, so the errors are
//    those of the full enumeration too.
#pragma once

#include <cstdint>
#include <optional>
#include <utility>
#include <vector>

#include "relation/predicate.h"

namespace qmigrate::detail {

// Exact arithmetic on int64 bounds (products of two of them, sums of a few).
__extension__ typedef __int128 SolverWide;

class CandidateSolver {
 public:
  // A solver for `program`, whose slot 0 is the rule's only old feature with values
  // [min_value, max_value] (every value between them is in the domain); nullopt when the body
  // may fault or the predicate bounds old.X by nothing.
  static std::optional<CandidateSolver> make(const Program& program, int64_t min_value,
                                             int64_t max_value);

  // The candidates at the projection whose new and hoisted slots are filled (prepare() without
  // a fault): ascending, disjoint, non-adjacent closed ranges within [min_value, max_value].
  void candidates(const int64_t* slots, std::vector<std::pair<int64_t, int64_t>>& out) const;

  // A value that reads no old feature: a constant, a slot, or a hoisted subexpression.
  struct Term {
    enum class Kind { kConst, kSlot, kHoisted } kind = Kind::kConst;
    int64_t value = 0;
  };
  // One operation on old.X's value by a constant: kAdd, kSub, kMul or kDiv of OpCode, with the
  // range of its input over the domain.
  struct Step {
    OpCode op = OpCode::kAdd;
    int64_t constant = 0;
    int64_t in_lo = 0, in_hi = 0;
  };
  // A node of the candidate expression: every value, a comparison `chain(old.X) OP term`, or
  // the intersection or union of two nodes.
  struct Node {
    enum class Kind { kAll, kCompare, kAnd, kOr } kind = Kind::kAll;
    OpCode compare = OpCode::kEq;  // kEq, kLt, kLe, kGt or kGe: chain OP term
    int chain = -1;
    Term term;
    int a = -1, b = -1;
  };
  struct Chain {
    std::vector<Step> steps;
    int64_t out_lo = 0, out_hi = 0;  // the chain's value range over the domain
  };

 private:
  using Ranges = std::vector<std::pair<SolverWide, SolverWide>>;
  Ranges eval(int node, const int64_t* slots) const;
  int64_t term_value(const Term& term, const int64_t* slots) const;

  std::vector<Chain> chains_;
  std::vector<Node> nodes_;
  int root_ = -1;
  int64_t min_value_ = 0, max_value_ = 0;
  size_t hoisted_base_ = 0;

  friend class SolverBuilder;
};

}  // namespace qmigrate::detail
