// The equality join (relation/equality_join.h): which predicates it reads, and that tabulate()
// with it gives the sets and the errors of the full enumeration, on random equalities between
// the old and the new features and on rules no solver bounds.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <rapidcheck.h>
#include <rapidcheck/gtest.h>

#include <span>
#include <string>
#include <vector>

#include "common/random_schema.h"
#include "qmigrate/error.h"
#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "relation/equality_join.h"
#include "relation/predicate.h"
#include "relation/relation_impl.h"
#include "relation/solver_cases.h"
#include "relation/value_sets.h"

namespace qmigrate {
namespace {

using testing_common::any_in;
using testing_common::gen_features;
using testing_common::PredicateGen;
using testing_common::RandomFeature;
using testing_relation::expect_same;
using testing_relation::gen_solvable_feature;
using testing_relation::joint_shape;
using testing_relation::joint_where_relation;
using testing_relation::tabulate;

Schema schema_of(const std::string& id, const std::string& states) {
  return Schema::from_json(R"({"name":")" + id + R"(","version":1,"state":[)" + states +
                               R"(],"action":[{"name":"c","type":"int","min":0,"max":1}]})",
                           id + ".json");
}

TEST(EqualityJoinTest, ReadsOneEqualityBetweenOldAndNewValues) {
  const Schema source = schema_of("s", R"({"name":"a","type":"int","min":0,"max":63},
      {"name":"b","type":"int","min":0,"max":255})");
  const Schema target = schema_of("t", R"({"name":"ab","type":"int","min":0,"max":16383},
      {"name":"x","type":"int","min":-3,"max":3})");
  detail::PredicateScope scope;
  scope.old_features = std::span<const Feature>(source.features()).subspan(0, 2);
  scope.new_features = target.features();
  const auto sides = [&](const std::string& where) {
    return detail::equality_sides(detail::compile_predicate(where, scope).program, 2);
  };
  // The old side's new features: none, or those it reads directly or through a hoisted value.
  using Features = std::vector<size_t>;
  for (const auto& [where, over] : std::vector<std::pair<std::string, Features>>{
           {"old.a * 256 + old.b == new.ab", {}},
           {"new.ab == old.a * 256 + old.b", {}},
           {"(old.b ^ (old.b >> 1)) == new.ab", {}},
           {"min(old.b, 40) == min(new.ab, 40)", {}},
           {"old.a == new.ab / 4 + new.x", {}},
           {"(old.a & old.b) == 3", {}},
           {"old.a == 12 / new.x", {}},
           {"old.a + new.x == new.ab", {1}},
           {"new.ab == (old.b & new.x)", {1}},
           {"min(old.b, new.x * 4 + new.ab) == min(new.ab, 40)", {0, 1}}}) {
    const auto found = sides(where);
    ASSERT_TRUE(found) << where;
    EXPECT_EQ(found->old_side_new_features, over) << where;
  }
  for (const std::string where :
       {"old.a + new.x == old.b - new.ab",  // both sides read old features
        "new.x == 2 * new.ab",              // neither does
        "old.a <= new.ab", "old.a != new.ab",
        "(old.a < 3 ? old.a : old.b) == new.ab",  // a jump in a side
        "old.a == new.ab && old.b == new.x", "!(old.a == new.ab)"})
    EXPECT_FALSE(sides(where)) << where;
  // The sides evaluate apart: old.a * 256 + old.b at (a, b) = (5, 20), new.ab at 1300.
  const auto packed = sides("new.ab == old.a * 256 + old.b");
  ASSERT_TRUE(packed);
  std::vector<int64_t> slots(packed->old_side.slot_count(), 0);
  slots[0] = 5, slots[1] = 20, slots[2] = 1300;
  EXPECT_EQ(packed->old_side.run(slots.data(), nullptr), 1300);
  EXPECT_EQ(packed->new_side.run(slots.data(), nullptr), 1300);
}

// `X == Y` with X a random expression of one to three old features (ints, sometimes at an end
// of int64, where arithmetic faults; sometimes of new features too) and Y one of the new
// features (which may fault), in either order; the old tuples sometimes a few per projection (the
// join comes first) and sometimes many (after the solver, when it bounds nothing), their keys dense
// (a packed code) or far apart.
RC_GTEST_PROP(EqualityJoin, EqualsTheFullEnumeration, ()) {
  const size_t old_count = *any_in<size_t>(1, 4);
  std::vector<RandomFeature> src;
  for (size_t i = 0; i < old_count; ++i)
    src.push_back(gen_solvable_feature(old_count == 1 ? 60 : 12));
  const auto shape = joint_shape(src, gen_features(*any_in<size_t>(2, 4), 8));
  std::vector<size_t> own(old_count);
  for (size_t i = 0; i < old_count; ++i) own[i] = i;
  const std::vector<size_t> none;
  const std::vector<RandomFeature> no_features;
  std::string x = PredicateGen(shape.src, own, no_features).integer(*any_in(0, 3));
  if (*any_in(0, 1) == 0) {  // new features too: grouped once per combination of their values
    const std::string n = PredicateGen(shape.src, none, shape.dst).integer(*any_in(0, 2));
    x = *rc::gen::element("(" + x + ") & (" + n + ")", "(" + x + ") + (" + n + ")",
                          "min(" + x + ", " + n + ")", "(" + x + ") % ((" + n + ") | 1)");
  }
  if (old_count > 1 && *any_in(0, 3) == 0)  // a packed code: dense keys
    x = "old.o0 * " + std::to_string(*any_in(1, 40)) + " + old.o1";
  if (*any_in(0, 3) == 0)  // keys spread far apart (sparse), repeated where x repeats
    x = "(" + x + ") * " + *rc::gen::element<std::string>("70001", "8589934592");
  std::string y = PredicateGen(shape.src, none, shape.dst).integer(*any_in(0, 3));
  if (*any_in(0, 4) == 0) y = "12 / (" + y + ")";  // faults where y is 0
  std::string predicate =
      *rc::gen::arbitrary<bool>() ? "(" + x + ") == (" + y + ")" : "(" + y + ") == (" + x + ")";
  if (*any_in(0, 2) == 0) {  // an operand of a conjunction, on either side of other operands
    const std::string o = "old.o" + std::to_string(*any_in<size_t>(0, old_count));
    const std::string k = std::to_string(*any_in(-3, 4));
    // A safe operand, a random one, or one that faults where o is k: the join must not skip
    // a fault that the full enumeration meets before the equality.
    const std::string other = *rc::gen::element(
        o + " != " + k, "(" + PredicateGen(shape.src, own, shape.dst).boolean(*any_in(0, 2)) + ")",
        "12 / (" + o + " - " + k + ") != 5");
    predicate = *rc::gen::arbitrary<bool>() ? "(" + predicate + ") && " + other
                                            : other + " && (" + predicate + ")";
  }
  const Relation rel = joint_where_relation(shape, old_count, predicate);
  RC_CLASSIFY(!rel.impl().rules[0].joined_operand.empty(), "an operand joined");
  detail::PredicateScope scope;
  scope.old_features = std::span<const Feature>(shape.source.features()).subspan(0, old_count);
  scope.new_features = shape.target.features();
  const auto compiled = detail::compile_predicate(predicate, scope);
  const auto sides = detail::equality_sides(compiled.program, old_count);
  RC_CLASSIFY(sides.has_value(), "joinable");
  RC_CLASSIFY(sides && !sides->old_side_new_features.empty(), "per combination of new values");
  const auto with = tabulate(rel, shape.source, shape.target, true);
  RC_CLASSIFY(!with.error.empty(), "error");
  expect_same(with, tabulate(rel, shape.source, shape.target, false));
}

// A conjunction with an equality among its operands: the equality's join gives the tuples where
// the body is evaluated, only where no evaluation of the body can fault. `12 / (old.b - 5)`
// faults at b = 5 before the equality is reached, as the full enumeration finds.
TEST(EqualityJoinTest, BoundsAConjunctionByItsEquality) {
  const Schema source = schema_of("s", R"({"name":"b","type":"int","min":0,"max":999})");
  const Schema target = schema_of("t", R"({"name":"x","type":"int","min":0,"max":999})");
  const auto relation = [&](const std::string& where) {
    return Relation::from_json(R"({"from":"s@1","to":"t@1","rules":[{"old":"b","where":")" + where +
                                   R"("},{"old":"c","same":"c"}]})",
                               "r.json", source, target);
  };
  for (const std::string where :
       {"old.b * 3 % 1000 == new.x && old.b != 7", "old.b < 990 && (old.b ^ 5) == new.x",
        "old.b % 2 == 0 && old.b / 2 == new.x && new.x > 3"}) {
    const Relation rel = relation(where);
    EXPECT_FALSE(rel.impl().rules[0].joined_operand.empty()) << where;
    const auto with = detail::tabulate(rel, source, target, 2, true);
    const auto without = detail::tabulate(rel, source, target, 2, false);
    EXPECT_EQ(with[0].set_of_projection, without[0].set_of_projection) << where;
    EXPECT_EQ(with[0].sets, without[0].sets) << where;
  }
  // The error of the full enumeration: at the first projection (new.x = 0), not at the one
  // whose candidate is b = 5.
  const Relation faulting = relation("12 / (old.b - 5) != 5 && old.b == new.x");
  EXPECT_FALSE(faulting.impl().rules[0].joined_operand.empty());
  for (const bool solve : {true, false}) {
    try {
      detail::tabulate(faulting, source, target, 2, solve);
      ADD_FAILURE() << "no error";
    } catch (const Error& e) {
      EXPECT_THAT(e.what(), testing::HasSubstr("with old.b=5, new.x=0")) << solve;
    }
  }
}

// A rule no solver bounds, over a million old tuples: (old.a & old.b) == new.x costs one
// evaluation per old tuple and one per projection, where the full enumeration would cost 2^30.
// Its sets against the definition at a few projections.
TEST(EqualityJoinTest, TabulatesARuleNoSolverBounds) {
  const Schema source = schema_of("s", R"({"name":"a","type":"int","min":0,"max":1023},
      {"name":"b","type":"int","min":0,"max":1023})");
  const Schema target = schema_of("t", R"({"name":"x","type":"int","min":0,"max":1023})");
  const Relation rel = Relation::from_json(
      R"({"from":"s@1","to":"t@1","rules":[{"old":["a","b"],"where":"(old.a & old.b) == new.x"},
          {"old":"c","same":"c"}]})",
      "r.json", source, target);
  EXPECT_EQ(rel.rule_unsolved_evaluations(0), 0u);
  const auto tables = detail::tabulate(rel, source, target, 2);
  const detail::RuleValueSets& vs = tables[0];
  ASSERT_EQ(vs.set_of_projection.size(), 1024u);
  const uint64_t stride_a = source.pair_stride(0), stride_b = source.pair_stride(1);
  for (const int64_t x : {0, 1, 5, 512, 1000, 1023}) {
    std::vector<uint64_t> expected;
    for (uint64_t a = 0; a < 1024; ++a)
      for (uint64_t b = 0; b < 1024; ++b)
        if ((a & b) == uint64_t(x)) expected.push_back(a * stride_a + b * stride_b);
    const auto set = vs.sets[vs.set_of_projection[size_t(x)]];
    EXPECT_EQ(std::vector<uint64_t>(set.begin(), set.end()), expected) << x;
  }
}

}  // namespace
}  // namespace qmigrate
