// Internal: a `where` rule that is one equality between a value of its old features and a value of
// its new features, tabulated as a join (value_sets.cpp). `old.a * 2048 + old.b == new.ab` (two
// readings packed into one code), `(old.b ^ (old.b >> 1)) == new.g` (a Gray-coded encoder),
// `old.b == new.b2 / 2`: the old side runs once at every old tuple and the tuples are grouped by
// its value, the new side once per projection, and a projection's set is the group of its value.
// That costs O(old tuples + projections) evaluations, where solving the candidates costs a few
// evaluations per projection and no solver costs old tuples x projections. An old side that also
// reads a few new features (`(old.b & new.mask) == new.x`, `min(old.b, new.cap) == min(new.b,
// new.cap)`) is grouped once per combination of their values: (those combinations x old tuples)
// evaluations.
#pragma once

#include <tbb/task_arena.h>

#include <cstdint>
#include <optional>
#include <span>
#include <vector>

#include "relation/predicate.h"
#include "relation/value_sets.h"

namespace qmigrate::detail {

struct Rule;  // relation/relation_impl.h

// The two operands of a body `X == Y` (either order) in which X reads at least one old feature
// and Y none, with no jump in it (no && || ?:, whose short circuits a join would not keep): each
// as a program of its own over the body's slots (both read hoisted ones after Program::prepare).
struct EqualitySides {
  Program old_side;
  Program new_side;
  // The new features the old side reads, directly or through hoisted values: indices into the
  // rule's new features (slot old_slots + i), ascending.
  std::vector<size_t> old_side_new_features;
};
std::optional<EqualitySides> equality_sides(const Program& program, size_t old_slots);

// The old side's evaluations: old tuples x combinations of old_side_new_features' values
// (saturating at UINT64_MAX).
uint64_t join_evaluations(const Rule& rule, const EqualitySides& sides);

// A join holds a key and a rank per old tuple while it groups them (about 20 bytes each), and
// the groups of every combination of the old side's new features at once (at most 20 bytes a
// tuple and combination): a rule of more is solved per projection instead.
constexpr uint64_t kMaxJoinTuples = uint64_t{1} << 26;
constexpr uint64_t kMaxJoinCombinedTuples = uint64_t{1} << 24;

// Fills vs.set_of_projection and vs.sets for `rule` (vs's projection fields set), with
// old_strides[i] the source pair stride of rule.old_defs[i], exactly as tabulating it per
// projection would: each set ascending, ids in order of first appearance. False, with vs's sets
// unspecified, when a side faults at some old tuple or projection: the caller then tabulates the
// rule per projection, which reports the fault as the full enumeration does.
bool tabulate_by_join(const Rule& rule, const EqualitySides& sides,
                      std::span<const uint64_t> old_strides, std::span<const uint64_t> new_sizes,
                      tbb::task_arena& arena, RuleValueSets& vs);

// Steps mixed-radix digits to the next index (the last fastest); returns the first digit that
// changed (every one after it wrapped to 0), or 0 when they all wrapped.
size_t step_digits(uint64_t* digits, std::span<const uint64_t> sizes);

}  // namespace qmigrate::detail
