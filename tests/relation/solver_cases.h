// Test helpers of the tabulation's fast paths (the candidate solver, the equality join): the
// outcome of tabulate() with or without them, and random joint rules of solvable shape.
#pragma once

#include <rapidcheck.h>

#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "common/random_schema.h"
#include "qmigrate/error.h"
#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "relation/value_sets.h"

namespace qmigrate::testing_relation {

using testing_common::any_in;
using testing_common::gen_features;
using testing_common::make_schema;
using testing_common::RandomFeature;

// The tables, or the error message, of tabulate() with or without the solver.
struct Outcome {
  std::vector<detail::RuleValueSets> tables;
  std::string error;
};
inline Outcome tabulate(const Relation& rel, const Schema& source, const Schema& target,
                        bool solve) {
  Outcome out;
  try {
    out.tables = detail::tabulate(rel, source, target, *rc::gen::inRange(0, 3), solve);
  } catch (const Error& e) {
    out.error = e.what();
  }
  return out;
}

inline void expect_same(const Outcome& a, const Outcome& b) {
  RC_ASSERT(a.error == b.error);
  RC_ASSERT(a.tables.size() == b.tables.size());
  for (size_t r = 0; r < a.tables.size(); ++r) {
    RC_ASSERT(a.tables[r].set_of_projection == b.tables[r].set_of_projection);
    RC_ASSERT(a.tables[r].sets == b.tables[r].sets);
  }
}

// An int old feature for SolvableGen: up to `max_size` values, mostly near zero, sometimes at
// an end of int64.
inline RandomFeature gen_solvable_feature(int64_t max_size) {
  RandomFeature f;
  f.size = *any_in<int64_t>(1, max_size + 1);
  f.min = *rc::gen::weightedOneOf<int64_t>(
      {{6, any_in<int64_t>(-20, 21)},
       {1, rc::gen::just(std::numeric_limits<int64_t>::min())},
       {1, rc::gen::just(std::numeric_limits<int64_t>::max() - f.size + 1)}});
  return f;
}
// The same with at least 16 values, enough to be solved for (still ending at INT64_MAX when it
// did).
inline RandomFeature gen_large_solvable_feature(int64_t max_size) {
  RandomFeature f = gen_solvable_feature(max_size);
  if (f.size < 16) {
    f.size += 16;
    if (f.min > 0) f.min -= 16;
  }
  return f;
}

// Old features o0..o<n-1> of solvable shape (up to max_size values each) and an action, and new
// features of up to 8 values.
struct JointShape {
  std::vector<RandomFeature> src, dst;
  Schema source, target;
};
// The shape of these old state features and new features, with an action of two values.
inline JointShape joint_shape(std::vector<RandomFeature> src, std::vector<RandomFeature> dst) {
  const size_t old_count = src.size();
  RandomFeature action;
  action.size = 2;
  src.push_back(action);
  Schema source = make_schema("src", "o", src, old_count);
  Schema target = make_schema("dst", "n", dst, 1);
  return {std::move(src), std::move(dst), std::move(source), std::move(target)};
}
inline JointShape gen_joint_shape(size_t old_count, int64_t max_size) {
  std::vector<RandomFeature> src;
  for (size_t i = 0; i < old_count; ++i) src.push_back(gen_solvable_feature(max_size));
  return joint_shape(std::move(src), gen_features(*any_in<size_t>(2, 4), 8));
}

// The relation of `shape` whose joint rule over o0..o<n-1> is `where` the predicate, with the
// action under `any`.
inline Relation joint_where_relation(const JointShape& shape, size_t old_count,
                                     const std::string& predicate) {
  nlohmann::json olds = nlohmann::json::array();
  for (size_t i = 0; i < old_count; ++i) olds.push_back("o" + std::to_string(i));
  const nlohmann::json doc = {{"from", "src@1"},
                              {"to", "dst@1"},
                              {"rules",
                               {{{"old", olds}, {"where", predicate}},
                                {{"old", "o" + std::to_string(old_count)}, {"any", true}}}}};
  RC_LOG() << doc.dump() << "\n";
  return Relation::from_json(doc.dump(), "joint.json", shape.source, shape.target);
}

}  // namespace qmigrate::testing_relation
