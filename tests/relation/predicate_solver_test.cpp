// The candidate solver of one-feature `where` rules (relation/predicate_solver.h): tabulate()
// with it gives the sets and the errors of the full enumeration, on random relations and on
// predicates of the shapes it solves, and it is taken where it pays.
#include <gtest/gtest.h>
#include <rapidcheck.h>
#include <rapidcheck/gtest.h>

#include <algorithm>
#include <nlohmann/json.hpp>
#include <span>
#include <string>
#include <tuple>
#include <vector>

#include "common/random_schema.h"
#include "qmigrate/error.h"
#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "relation/predicate.h"
#include "relation/predicate_solver.h"
#include "relation/solver_cases.h"
#include "relation/value_sets.h"

namespace qmigrate {
namespace {

using testing_common::any_in;
using testing_common::gen_features;
using testing_common::make_schema;
using testing_common::RandomFeature;
using testing_relation::expect_same;
using testing_relation::gen_joint_shape;
using testing_relation::gen_large_solvable_feature;
using testing_relation::gen_solvable_feature;
using testing_relation::joint_shape;
using testing_relation::joint_where_relation;
using testing_relation::JointShape;
using testing_relation::Outcome;
using testing_relation::tabulate;

RC_GTEST_PROP(PredicateSolver, EqualsTheFullEnumerationOnRandomRelations, ()) {
  const auto src = gen_features(*any_in<size_t>(2, 4), 6);
  const auto dst = gen_features(*any_in<size_t>(2, 4), 6);
  const Schema source = make_schema("src", "o", src, 1);
  const Schema target = make_schema("dst", "n", dst, 1);
  const std::string text = testing_common::random_relation_json("src@1", "dst@1", src, dst, 2);
  RC_LOG() << text << "\n";
  const Relation rel = Relation::from_json(text, "random.json", source, target);
  expect_same(tabulate(rel, source, target, true), tabulate(rel, source, target, false));
}

// The int features among the new features n0, n1, ..., as the predicate names them ("new.n2").
std::vector<std::string> new_ints(const std::vector<RandomFeature>& features) {
  std::vector<std::string> ints;
  for (size_t g = 0; g < features.size(); ++g)
    if (!features[g].is_enum) ints.push_back("new.n" + std::to_string(g));
  return ints;
}

// Predicates of the shapes the solver reads, over the old features old.o0 .. old.o<n-1> (ints of
// up to 40 values, from -20..20 on, or near INT64_MIN or INT64_MAX so that arithmetic may
// overflow) and the new ints: comparisons of an old feature through + - * / << >> and negation by
// constants (zero among them), + - * / % ^ by new features and hoisted values, % and ^ by
// constants, abs(), and functions of the old value
// alone (% ^ & popcount bit, products with itself), with constants, new features
// and hoisted expressions (which may fault), combined by && || ! ?: and mixed with any other
// predicate.
class SolvableGen {
 public:
  SolvableGen(const std::vector<RandomFeature>& old_features,
              const std::vector<RandomFeature>& new_features, size_t old_count)
      : old_(old_features), new_(new_features), own_(old_count), other_(old_, own_, new_) {
    for (size_t i = 0; i < old_count; ++i) own_[i] = i;
  }
  // Over the old features `own` only.
  SolvableGen(const std::vector<RandomFeature>& old_features,
              const std::vector<RandomFeature>& new_features, std::vector<size_t> own)
      : old_(old_features), new_(new_features), own_(std::move(own)), other_(old_, own_, new_) {}

  std::string boolean(int depth) {
    if (depth <= 0) return *any_in(0, 4) == 0 ? condition() : compare();
    switch (*any_in(0, 9)) {
      case 0:
      case 1:
        return compare();
      case 2:
      case 3:
        return "(" + boolean(depth - 1) + ") && (" + boolean(depth - 1) + ")";
      case 4:
        return "(" + boolean(depth - 1) + ") || (" + boolean(depth - 1) + ")";
      case 5:
        return "(" + boolean(depth - 1) + ") ? (" + boolean(depth - 1) + ") : (" +
               boolean(depth - 1) + ")";
      case 6:
        return "!(" + boolean(depth - 1) + ")";
      case 7:
        return condition();
      default:
        return other_.boolean(1);
    }
  }

 private:
  std::string compare() {
    const std::string op = *rc::gen::element<std::string>("==", "==", "<", "<=", ">", ">=", "!=");
    if (*rc::gen::arbitrary<bool>()) return old_side(*any_in(0, 3)) + " " + op + " " + term();
    return term() + " " + op + " " + old_side(*any_in(0, 3));
  }
  // A condition that reads no free old feature (a mode switch, `new.m == 0 && ...`): on new
  // values, constants, and in a joint rule the other old features, which the solver is given.
  std::string condition() {
    const std::string op = *rc::gen::element<std::string>("==", "<", "<=", ">", ">=", "!=");
    std::string left = term();
    if (own_.size() > 1 && *any_in(0, 3) == 0)
      left = "old.o" + std::to_string(*rc::gen::elementOf(own_));
    return left + " " + op + " " + term();
  }
  std::string old_side(int depth) {
    if (depth == 0) return "old.o" + std::to_string(*rc::gen::elementOf(own_));
    const std::string x = "(" + old_side(depth - 1) + ")";
    const std::string k = std::to_string(*any_in(-3, 4));
    const std::vector<std::string> ints = new_ints(new_);
    // Another old feature of a joint rule, through a constant or a new feature: what the solver
    // reads at each value of the given features (`old.a * 16 + old.b == new.ab`).
    if (own_.size() > 1 && *any_in(0, 4) == 0) {
      std::string other = "old.o" + std::to_string(*rc::gen::elementOf(own_));
      switch (*any_in(0, ints.empty() ? 3 : 4)) {
        case 0:
          other += " * " + k;
          break;
        case 1:
          other = "(" + other + " - " + k + ")";
          break;
        case 3:
          other += " * " + *rc::gen::elementOf(ints);
          break;
        default:
          break;
      }
      return *rc::gen::arbitrary<bool>()
                 ? x + " + " + other
                 : (*rc::gen::arbitrary<bool>() ? other + " + " + x : x + " - " + other);
    }
    if (*any_in(0, 6) == 0) {  // one of two values (a distance written out by hand)
      const std::string other = *rc::gen::arbitrary<bool>() ? old_side(depth - 1) : term();
      const std::string test = *rc::gen::arbitrary<bool>() ? compare() : condition();
      return *rc::gen::arbitrary<bool>() ? "(" + test + " ? " + x + " : " + other + ")"
                                         : "(" + test + " ? " + other + " : " + x + ")";
    }
    if (*any_in(0, 4) == 0) {  // a function of the old value that no step describes
      switch (*any_in(0, 7)) {
        case 0:
          return x + " % " + k;  // faults where k is 0
        case 1:
          return "(" + x + " ^ " + k + ")";
        case 2:
          return "(" + x + " & " + k + ")";
        case 3:
          return "popcount" + x;
        case 4:
          return "bit(" + x + ", " + std::to_string(*any_in(0, 4)) + ")";
        case 5:
          return x + " * " + x;  // may overflow near the ends of int64
        default:
          return "(" + x + " ^ (" + x + " >> 1))";
      }
    }
    switch (*any_in(0, ints.empty() ? 10 : 22)) {
      case 14:  // steps by a new feature or a hoisted value (which may be zero, or fault)
        return "(" + x + " ^ " + *rc::gen::elementOf(ints) + ")";
      case 15:
        return x + " * " + *rc::gen::elementOf(ints);
      case 16:
        return x + (*rc::gen::arbitrary<bool>() ? " / " : " % ") + "(" + *rc::gen::elementOf(ints) +
               " + " + k + ")";
      case 17:
        return x + " % " + k;  // a step when x is no function of the old value alone
      case 18:
        return "(" + x + " ^ " + k + ")";
      case 19:
        return x + " + " + *rc::gen::elementOf(ints) + " % " + std::to_string(*any_in(1, 5));
      case 20:  // a shift by a new feature, which may be negative (a fault)
        return x + (*rc::gen::arbitrary<bool>() ? " >> " : " << ") + *rc::gen::elementOf(ints);
      case 21:  // a bit index or a divisor that bounds nothing, and may fault
        return *rc::gen::arbitrary<bool>()
                   ? "bit(" + x + ", " + *rc::gen::elementOf(ints) + ")"
                   : "(" + x + " * 0 + " + x + " % " + *rc::gen::elementOf(ints) + ")";
      case 8:
        return "abs" + x;
      case 9:
        return (*rc::gen::arbitrary<bool>() ? "min(" : "max(") + x + ", " + k + ")";
      case 12:
        return (*rc::gen::arbitrary<bool>() ? "max(" : "min(") + *rc::gen::elementOf(ints) + ", " +
               x + ")";
      case 13:
        return x + " + " + *rc::gen::elementOf(ints);
      case 10:
        return x + " - " + *rc::gen::elementOf(ints);
      case 11:
        return *rc::gen::elementOf(ints) + " - " + x;
      case 0:
        return x + " + " + k;
      case 1:
        return x + " - " + k;
      case 2:
        return k + " - " + x;
      case 3:
        return x + " * " + k;
      case 4:
        return x + " / " + k;
      case 5:
        return x + (*rc::gen::arbitrary<bool>() ? " >> " : " << ") + std::to_string(*any_in(0, 3));
      case 6:
        return "-" + x;
      default:
        return k + " * " + x;
    }
  }
  std::string term() {
    const std::vector<std::string> ints = new_ints(new_);
    if (ints.empty() || *any_in(0, 5) == 0) return std::to_string(*any_in(-25, 26));
    const std::string n = *rc::gen::elementOf(ints);
    switch (*any_in(0, 4)) {
      case 0:
        return n;
      case 1:
        return n + " / 2 + " + std::to_string(*any_in(-3, 4));
      case 2:
        return n + " * " + std::to_string(*any_in(-3, 4));
      default:  // faults where n == 1: the solver must then enumerate in full
        return "12 / (" + n + " - 1)";
    }
  }

  const std::vector<RandomFeature>& old_;
  const std::vector<RandomFeature>& new_;
  std::vector<size_t> own_;
  testing_common::PredicateGen other_;
};

// A `where` over one or two old features (a joint rule) of solvable shape, with and without the
// solver.
RC_GTEST_PROP(PredicateSolver, EqualsTheFullEnumerationOnSolvableShapes, ()) {
  const size_t old_count = *rc::gen::element<size_t>(1, 1, 2);
  // Joint: the last feature may have enough values to be solved at each value of the first.
  const JointShape shape = gen_joint_shape(old_count, old_count == 1 ? 40 : 24);
  const auto& [src, dst, source, target] = shape;
  const std::string predicate = SolvableGen(src, dst, old_count).boolean(*any_in(0, 3));
  const Relation rel = joint_where_relation(shape, old_count, predicate);

  const std::span<const Feature> olds_defs =
      std::span<const Feature>(source.features()).subspan(0, old_count);
  detail::PredicateScope scope;
  scope.old_features = olds_defs;
  scope.new_features = target.features();
  const auto compiled = detail::compile_predicate(predicate, scope);
  std::vector<detail::CandidateSolver::Range> domains;
  for (const Feature& f : olds_defs) domains.emplace_back(f.value_of(0), f.value_of(f.size() - 1));
  const bool solved = detail::CandidateSolver::make(compiled.program, domains).has_value();
  RC_CLASSIFY(solved, "solved");
  RC_CLASSIFY(!solved && old_count == 2 &&
                  detail::CandidateSolver::make(compiled.program, domains, {}, 1).has_value(),
              "solved at each value of the first");
  RC_CLASSIFY(old_count == 2, "joint");
  const Outcome with = tabulate(rel, source, target, true);
  RC_CLASSIFY(!with.error.empty(), "error");
  expect_same(with, tabulate(rel, source, target, false));
}

// A joint rule over o0 and o1, one of them of 16-56 values and the other of up to 12, whose
// predicate bounds the large one only through the small one, `old.o1 + old.o0 * k OP term` and
// its variants (with o0 and o1 in either role), with a random solvable predicate beside it: the
// sets and errors of the full enumeration.
RC_GTEST_PROP(PredicateSolver, SolvesOneFeatureAtEachValueOfTheOthers, ()) {
  // The large feature (16-56 values), solved at each value of the small one, is o1 or o0.
  const size_t big = *rc::gen::element<size_t>(0, 1);
  std::vector<RandomFeature> src{gen_solvable_feature(12), gen_solvable_feature(12)};
  src[big] = gen_large_solvable_feature(40);
  const std::string b = "old.o" + std::to_string(big), s = "old.o" + std::to_string(1 - big);
  const JointShape shape = joint_shape(src, gen_features(*any_in<size_t>(2, 4), 8));
  const auto& dst = shape.dst;
  SolvableGen gen(shape.src, shape.dst, 2);
  const std::vector<std::string> ints = new_ints(dst);
  const std::string k = std::to_string(*any_in(-20, 21));
  const std::string term = ints.empty() || *any_in(0, 4) == 0
                               ? std::to_string(*any_in(-25, 26))
                               : *rc::gen::elementOf(ints) + " * " + k;
  const std::string op = *rc::gen::element<std::string>("==", "==", "<=", ">", "!=");
  std::string combo;
  switch (*any_in(0, ints.empty() ? 5 : 7)) {
    case 6:
      combo =
          b + " - (" + s + " * " + k + " + " + *rc::gen::elementOf(ints) + ") " + op + " " + term;
      break;
    case 4:
      combo = b + " + (" + k + " - " + s + ") " + op + " " + term;
      break;
    case 5:
      combo = b + " - (" + s + " - " + *rc::gen::elementOf(ints) + ") " + op + " " + term;
      break;
    case 0:
      combo = b + " + " + s + " * " + k + " " + op + " " + term;
      break;
    case 1:
      combo = s + " * " + k + " + " + b + " " + op + " " + term;
      break;
    case 2:
      combo = b + " * 3 - " + s + " " + op + " " + term;
      break;
    default:
      combo = term + " " + op + " " + b + " - (" + s + " - " + k + ")";
      break;
  }
  const std::string predicate = *rc::gen::arbitrary<bool>()
                                    ? combo
                                    : "(" + combo + ") && (" + gen.boolean(*any_in(0, 2)) + ")";
  const Relation rel = joint_where_relation(shape, 2, predicate);
  detail::PredicateScope scope;
  scope.old_features = std::span<const Feature>(shape.source.features()).subspan(0, 2);
  scope.new_features = shape.target.features();
  const auto compiled = detail::compile_predicate(predicate, scope);
  const auto domains = detail::CandidateSolver::domains_of(scope.old_features);
  const auto new_domains = detail::CandidateSolver::domains_of(scope.new_features);
  RC_CLASSIFY(!detail::CandidateSolver::make(compiled.program, domains, new_domains) &&
                  detail::CandidateSolver::make(compiled.program, domains, new_domains, big),
              "solved at each value of the other");
  RC_CLASSIFY(big == 0, "the first solved");
  const Outcome with = tabulate(rel, shape.source, shape.target, true);
  RC_CLASSIFY(!with.error.empty(), "error");
  expect_same(with, tabulate(rel, shape.source, shape.target, false));
}

// A joint rule over three old features, one of 16-40 values and two of up to 6, packed into one
// value (`old.oX * k1 + old.oY * k2 + old.oZ OP term`, the features in a random order) or
// compared with each other, with a random solvable predicate beside it: solved one feature at a
// time (the small ones each given the ones before it and with the others ranged, the large one
// last), and the sets and errors of the full enumeration.
RC_GTEST_PROP(PredicateSolver, SolvesFeaturesOneAtATime, ()) {
  std::vector<RandomFeature> src{gen_solvable_feature(6), gen_solvable_feature(6),
                                 gen_solvable_feature(6)};
  const size_t big = *rc::gen::element<size_t>(0, 1, 2);
  src[big] = gen_large_solvable_feature(24);
  for (RandomFeature& f : src)  // mostly near zero: a product at an end of int64 overflows
    if (*any_in(0, 4) != 0) f.min = *any_in<int64_t>(-20, 21);
  const JointShape shape = joint_shape(src, gen_features(*any_in<size_t>(2, 3), 8));
  const auto& dst = shape.dst;
  SolvableGen gen(shape.src, shape.dst, 3);
  const std::vector<std::string> ints = new_ints(dst);
  std::vector<std::string> olds{"old.o0", "old.o1", "old.o2"};
  std::vector<size_t> order{0, 1, 2};
  std::swap(order[0], order[size_t(*any_in(0, 3))]);
  std::swap(order[1], order[size_t(*any_in(1, 3))]);
  const std::string x = olds[order[0]], y = olds[order[1]], z = olds[order[2]];
  const std::string k1 = std::to_string(*any_in(-40, 41)), k2 = std::to_string(*any_in(-8, 9));
  const std::string term = ints.empty() || *any_in(0, 4) == 0 ? std::to_string(*any_in(-25, 26))
                                                              : *rc::gen::elementOf(ints) + " * " +
                                                                    std::to_string(*any_in(-9, 10));
  const std::string op = *rc::gen::element<std::string>("==", "==", "<=", ">", "!=");
  std::string combo;
  switch (*any_in(0, 4)) {
    case 0:
      combo = x + " * " + k1 + " + " + y + " * " + k2 + " + " + z + " " + op + " " + term;
      break;
    case 1:
      combo = term + " " + op + " " + z + " - " + x + " + " + y + " * " + k2;
      break;
    case 2:  // two features compared, the third bounded by a term
      combo = x + " " + *rc::gen::element<std::string>("<", "<=", ">", ">=", "==") + " " + y +
              " + " + k2 + " && " + z + " " + op + " " + term;
      break;
    default:
      combo = "(" + x + " + " + y + " - " + z + ") % 7 == " + term + " % 7";
      break;
  }
  const std::string predicate = *rc::gen::arbitrary<bool>()
                                    ? combo
                                    : "(" + combo + ") && (" + gen.boolean(*any_in(0, 2)) + ")";
  const Relation rel = joint_where_relation(shape, 3, predicate);
  const Outcome with = tabulate(rel, shape.source, shape.target, true);
  RC_CLASSIFY(rel.rule_unsolved_evaluations(0) == 0, "solved");
  RC_CLASSIFY(!with.error.empty(), "error");
  expect_same(with, tabulate(rel, shape.source, shape.target, false));
}

// A joint rule whose predicate is a conjunction of solvable predicates, each over one old feature,
// maybe with one over new features only, in random order. Tabulated for the engine
// (split_rules), it comes back as one part per old feature whose product (one offset from each,
// summed) is the whole rule's set at every projection, or whole and as without split_rules; the
// error, if any, is the same.
RC_GTEST_PROP(PredicateSolver, SplitRulesMultiplyToTheWholeRule, ()) {
  const size_t old_count = *rc::gen::element<size_t>(2, 2, 3);
  const JointShape shape = gen_joint_shape(old_count, 8);
  const auto& [src, dst, source, target] = shape;
  std::vector<std::string> operands;
  for (size_t i = 0; i < old_count; ++i)
    operands.push_back(SolvableGen(src, dst, std::vector<size_t>{i}).boolean(*any_in(0, 2)));
  if (*rc::gen::arbitrary<bool>())
    operands.push_back(testing_common::PredicateGen(src, {}, dst).boolean(1));
  const size_t rotation = *any_in<size_t>(0, operands.size());
  std::rotate(operands.begin(), operands.begin() + ptrdiff_t(rotation), operands.end());
  if (*rc::gen::arbitrary<bool>()) std::reverse(operands.begin(), operands.end());
  std::string predicate;
  for (const std::string& operand : operands)
    predicate += (predicate.empty() ? "(" : " && (") + operand + ")";
  const Relation rel = joint_where_relation(shape, old_count, predicate);

  const Outcome whole = tabulate(rel, source, target, true);
  Outcome split;
  try {
    split.tables = detail::tabulate(rel, source, target, *rc::gen::inRange(0, 3), true, true);
  } catch (const Error& e) {
    split.error = e.what();
  }
  RC_ASSERT(split.error == whole.error);
  RC_CLASSIFY(!whole.error.empty(), "error");
  if (!whole.error.empty()) return;
  RC_CLASSIFY(split.tables.size() > whole.tables.size(), "split");
  if (split.tables.size() == whole.tables.size()) {
    expect_same(split, whole);
    return;
  }
  RC_ASSERT(split.tables.size() == whole.tables.size() + old_count - 1);
  const detail::RuleValueSets& joint = whole.tables[0];
  const std::span<const detail::RuleValueSets> parts(split.tables.data(), old_count);
  std::vector<uint64_t> digits(target.features().size());
  for (uint64_t p = 0; p < joint.projection_count; ++p) {
    for (size_t i = 0; i < joint.new_features.size(); ++i)
      digits[joint.new_features[i]] =
          p / joint.projection_strides[i] % target.features()[joint.new_features[i]].size();
    std::vector<uint64_t> product{0};
    for (const detail::RuleValueSets& part : parts) {
      std::vector<uint64_t> next;
      for (uint64_t base : product)
        for (uint64_t offset : part.sets[part.set_of_projection[part.projection_of(digits.data())]])
          next.push_back(base + offset);
      product = std::move(next);
    }
    std::sort(product.begin(), product.end());
    RC_ASSERT(std::ranges::equal(product, joint.sets[joint.set_of_projection[p]]));
  }
  RC_ASSERT(split.tables.back().sets == whole.tables.back().sets);
}

// A schema `id` ("s" or "t") with one int state feature `name` in [min, max] and an action c.
Schema one_state_schema(const std::string& id, const std::string& name, int64_t min, int64_t max) {
  return Schema::from_json(R"({"name":")" + id + R"(","version":1,"state":[{"name":")" + name +
                               R"(","type":"int","min":)" + std::to_string(min) + R"(,"max":)" +
                               std::to_string(max) +
                               R"(}],"action":[{"name":"c","type":"int","min":0,"max":1}]})",
                           id + ".json");
}

// A schema `id`@1 of two int state features from 0 to their maxima, and c of two values.
Schema two_state_schema(const std::string& id, const std::string& a, int64_t a_max,
                        const std::string& b, int64_t b_max) {
  const auto feature = [](const std::string& name, int64_t max) {
    return R"({"name":")" + name + R"(","type":"int","min":0,"max":)" + std::to_string(max) + "}";
  };
  return Schema::from_json(R"({"name":")" + id + R"(","version":1,"state":[)" + feature(a, a_max) +
                               "," + feature(b, b_max) + R"(],"action":[)" + feature("c", 1) + "]}",
                           id + ".json");
}

// tabulate() with the solver gives the sets of the full enumeration, on `threads` threads.
void expect_solver_agrees(const Relation& rel, const Schema& source, const Schema& target,
                          int threads, const std::string& where) {
  const auto with = detail::tabulate(rel, source, target, threads, true);
  const auto without = detail::tabulate(rel, source, target, threads, false);
  EXPECT_EQ(with[0].set_of_projection, without[0].set_of_projection) << where;
  EXPECT_EQ(with[0].sets, without[0].sets) << where;
}

// A solver is made for `where` over the old features of `scope` with these domains (and the new
// features' own).
void expect_solved(const std::string& where, const detail::PredicateScope& scope,
                   const std::vector<detail::CandidateSolver::Range>& domains) {
  EXPECT_TRUE(
      detail::CandidateSolver::make(detail::compile_predicate(where, scope).program, domains,
                                    detail::CandidateSolver::domains_of(scope.new_features)))
      << where;
}

// A relation from s@1 to t@1: old b by `where`, c the same.
Relation b_relation(const std::string& where, const Schema& source, const Schema& target) {
  const std::string text = R"({"from":"s@1","to":"t@1","rules":[{"old":"b","where":")" + where +
                           R"("},{"old":"c","same":"c"}]})";
  return Relation::from_json(text, "r.json", source, target);
}

// A refinement and a coarsening of a large feature: solved, and equal to the definition.
TEST(PredicateSolverTest, SolvesRefinementsOfALargeFeature) {
  const Schema source = one_state_schema("s", "b", -5, 65530);
  const Schema target = one_state_schema("t", "b2", 0, 131071);
  for (const std::string where :
       {"old.b == new.b2 / 2", "old.b / 2 == new.b2 % 1000", "old.b >> 1 == new.b2 / 4",
        "old.b >= new.b2 - 1 && old.b <= new.b2 + 1", "2 * old.b + 3 == new.b2 || old.b == -5"}) {
    const Relation rel = b_relation(where, source, target);
    const Feature& f = source.features()[0];
    detail::PredicateScope scope;
    scope.old_features = std::span<const Feature>(&f, 1);
    scope.new_features = target.features();
    const std::vector<detail::CandidateSolver::Range> domains = {
        {f.value_of(0), f.value_of(f.size() - 1)}};
    EXPECT_TRUE(
        detail::CandidateSolver::make(detail::compile_predicate(where, scope).program, domains))
        << where;
    const auto tables = detail::tabulate(rel, source, target, 0);
    // Every projection's set against the definition, at every old value near it and at the ends.
    const auto& rule = tables[0];
    for (uint64_t p = 0; p < rule.projection_count; p += 97) {
      const auto& set = rule.sets[rule.set_of_projection[p]];
      for (uint64_t d : {uint64_t{0}, uint64_t{1}, p / 2, p / 2 + 1, p / 2 + 2, p / 4, p / 4 + 3,
                         (p % 1000) * 2 + 5, (p - 3) / 2 + 5, uint64_t{65535}}) {
        if (d >= f.size()) continue;
        const bool in_set = std::binary_search(set.begin(), set.end(), d * source.pair_stride(0));
        const std::vector<uint64_t> new_digits = {p, 0}, old_digits = {d, 0};
        EXPECT_EQ(in_set, rel.accepts(0, new_digits, old_digits)) << where << " at new " << p;
      }
    }
  }
}

// Short circuits and conditionals whose jumps meet at one place, where a bound may hold on
// some paths and not on others.
TEST(PredicateSolverTest, KeepsEveryPathOfAShortCircuit) {
  const Schema source = one_state_schema("s", "b", -3, 12);
  const Schema target = one_state_schema("t", "x", 0, 9);
  for (const std::string where : {
           "old.b == new.x || (old.b == 5 && old.b > 0)",
           "(old.b == new.x && old.b > 2) || old.b == 7",
           "new.x > 3 ? old.b == new.x : old.b == 2",
           "(new.x > 3 ? old.b == 1 : old.b == 2) && old.b >= 0",
           "old.b > 2 && (old.b == new.x || old.b == 9)",
           "!(old.b == new.x) && old.b <= 4 && old.b >= 2",
           "old.b == (new.x > 3 ? 4 : 6)",
           "old.b == 1 || old.b == 2 && old.b == 3 || old.b == new.x",
           "(old.b == 5 || old.b == 6) && (old.b == 6 || old.b == new.x)",
           "new.x == 2 && old.b == 3 || old.b == 4",
           "old.b == new.x ? old.b == 2 : old.b == 3",
           "old.b == new.x ? true : old.b == 3 && old.b < new.x",
           "new.x == 2 && old.b == 3",
           "new.x > 3 || old.b == new.x",
           "(new.x == 0 && old.b == new.x) || (new.x != 0 && old.b == new.x / 2)",
           "!(new.x < 5) && old.b == new.x || old.b == 9 && new.x % 2 == 1",
           "new.x > 3 ? old.b == new.x : new.x == 1",
           "new.x == 1",
           "(old.b > new.x ? old.b - new.x : new.x - old.b) <= 1",
           // The else branch where a comparison through rounding steps fails, and where a
           // condition whose values are a superset (`old.b != new.x - 1` bounds nothing) fails.
           "(old.b / 4 == 1 ? 100 : old.b) == new.x",
           "(old.b * 3 > 7 ? 100 : old.b) == new.x",
           "((old.b > 3 && old.b != new.x - 1) ? 100 : old.b) == new.x - 1",
           "old.b == (old.b > 4 ? new.x : new.x + 1)",
           "(new.x > 3 ? old.b : old.b / 2) == new.x",
           "(old.b < new.x ? old.b : new.x) == 2 || (old.b > 9 ? old.b : 0) == new.x + 5",
           "(old.b < 2 || old.b > 8) && (old.b == new.x || old.b == new.x + 5)",
       }) {
    const Relation rel = b_relation(where, source, target);
    expect_solver_agrees(rel, source, target, 1, where);
  }
}

TEST(PredicateSolverTest, GivesUpWhereItCannotBoundOrProve) {
  const Feature b{"b", FeatureType::kInt, -5, 100, {}, "", true};
  const Feature x{"x", FeatureType::kInt, 0, 9, {}, "", true};
  const std::vector<Feature> news = {x};
  detail::PredicateScope scope;
  scope.old_features = std::span<const Feature>(&b, 1);
  scope.new_features = news;
  auto solves = [&](const std::string& where, int64_t x_max = 9) {
    const std::vector<detail::CandidateSolver::Range> domains = {{-5, 100}},
                                                      x_domain = {{0, x_max}};
    return detail::CandidateSolver::make(detail::compile_predicate(where, scope).program, domains,
                                         x_domain)
        .has_value();
  };
  EXPECT_TRUE(solves("old.b == new.x"));
  // A condition on new features alone decides at each projection whether the rest applies.
  EXPECT_TRUE(solves("new.x == 0 && old.b == 3"));
  EXPECT_TRUE(solves("old.b == 3 && new.x != 0"));
  EXPECT_TRUE(solves("(new.x == 0 && old.b == new.x) || (new.x > 0 && old.b == new.x / 2)"));
  EXPECT_TRUE(solves("new.x < 5 || old.b == new.x"));  // every value where new.x < 5
  // A value of ?: is one of its branches: a comparison of it holds where one of theirs does.
  EXPECT_TRUE(solves("(old.b > new.x ? old.b - new.x : new.x - old.b) <= 1"));
  EXPECT_TRUE(solves("old.b == (old.b > 4 ? new.x : new.x + 1)"));
  EXPECT_FALSE(solves("(old.b > new.x ? old.b : new.x + 1) != 3"));  // != bounds nothing
  // Its range is that of all branches: either one may overflow a step after it.
  EXPECT_FALSE(solves("(new.x > 3 ? old.b : 9223372036854775807) + 1 == 5 || old.b == new.x"));
  EXPECT_FALSE(solves("(new.x > 3 ? 9223372036854775807 : old.b) + 1 == 5 || old.b == new.x"));
  EXPECT_TRUE(solves("new.x < old.b && old.b <= new.x + 3"));
  EXPECT_TRUE(solves("abs(old.b - new.x) <= 1"));  // a sum by a new feature, and abs
  EXPECT_TRUE(solves("new.x - old.b == 1"));
  EXPECT_FALSE(solves("old.b != new.x"));                        // bounds nothing
  EXPECT_FALSE(solves("old.b == new.x || old.b != new.x + 1"));  // one side bounds nothing
  EXPECT_TRUE(solves("old.b == new.x || old.b % 3 == 1"));       // a condition on old.b alone
  EXPECT_TRUE(solves("(old.b ^ 3) == new.x"));                   // a function of old.b alone
  EXPECT_TRUE(solves("old.b * old.b == new.x"));
  EXPECT_TRUE(solves("(old.b ^ 3) + new.x == 1"));  // a step on a function of old.b
  EXPECT_TRUE(solves("(old.b ^ new.x) == 1"));      // a step by a new feature
  EXPECT_FALSE(solves("(old.b & new.x) == 1"));     // a function of old.b and new.x, no step
  EXPECT_TRUE(solves("old.b * new.x == 1"));
  EXPECT_FALSE(solves("old.b / new.x == 1"));  // may divide by zero
  EXPECT_FALSE(solves("old.b % new.x == 1"));
  // A % or bit() that bounds nothing does not keep the rest from being solved when it cannot
  // fault: a divisor that is never zero, an index in 0..63.
  EXPECT_TRUE(solves("old.b % (new.x + 1) == (old.b ^ 1) % (new.x + 1) && old.b == new.x"));
  EXPECT_TRUE(solves("bit(old.b, new.x) == (old.b ^ 1) % 2 && old.b == new.x"));
  EXPECT_FALSE(solves("bit(old.b, new.x) == (old.b ^ 1) % 2 && old.b == new.x", 64));
  // So does an operation that is no step, when its operands' ranges show that it cannot fault.
  EXPECT_TRUE(solves("new.x / (old.b + 6) == 1 && old.b < 50"));   // old.b + 6 >= 1
  EXPECT_FALSE(solves("new.x / (old.b + 5) == 1 && old.b < 50"));  // 0 at old.b == -5
  EXPECT_TRUE(solves("(new.x + 1) * (old.b * 2) == 8 && old.b < 50"));
  EXPECT_FALSE(solves("(new.x + 1) * (old.b * 2) == 8 && old.b < 50",
                      std::numeric_limits<int64_t>::max() / 2));  // x + 1 of unknown range
  EXPECT_TRUE(solves("old.b / (new.x + 1) == 1"));                // by a hoisted value, never zero
  EXPECT_TRUE(solves("(old.b + new.x) % (new.x - 10) == 1"));
  EXPECT_TRUE(solves("old.b + (new.x + 1) == 1"));
  // A hoisted value's range is found by running it at every value of the new features it reads,
  // up to a budget; beyond it, the range is unknown.
  EXPECT_FALSE(solves("old.b + (new.x + 1) == 1", int64_t{1} << 20));
  EXPECT_TRUE(solves("old.b + new.x == 1", int64_t{1} << 20));  // a feature's range is its domain
  EXPECT_FALSE(solves("old.b + new.x == 1", std::numeric_limits<int64_t>::max()));  // overflows
  EXPECT_FALSE(solves("old.b / 0 == new.x"));  // faults everywhere
  EXPECT_FALSE(solves("old.b % 0 == new.x"));
  // Functions of an old feature are tabulated only for kMaxIndexedValues values in all, and
  // only when they fault at none of them.
  auto solves_over = [&](const std::string& where, int64_t lo, int64_t hi) {
    const Feature wide{"b", FeatureType::kInt, lo, hi, {}, "", true};
    detail::PredicateScope over = scope;
    over.old_features = std::span<const Feature>(&wide, 1);
    const std::vector<detail::CandidateSolver::Range> domains = {{lo, hi}}, x_domain = {{0, 9}};
    return detail::CandidateSolver::make(detail::compile_predicate(where, over).program, domains,
                                         x_domain)
        .has_value();
  };
  const auto most = int64_t(detail::CandidateSolver::kMaxIndexedValues);
  EXPECT_TRUE(solves_over("(old.b & 6) == new.x", 0, most - 1));
  EXPECT_FALSE(solves_over("(old.b & 6) == new.x", 0, most));
  EXPECT_TRUE(solves_over("((old.b & 7) | 2) == new.x", 0, most / 2 - 1));  // in all
  EXPECT_FALSE(solves_over("((old.b & 7) | 2) == new.x", 0, most / 2));
  EXPECT_TRUE(solves_over("(old.b ^ 1) == new.x", 0, most));  // ^ by a constant is also a step
  EXPECT_TRUE(solves_over("old.b * old.b == new.x", 3037000400, 3037000499));
  EXPECT_FALSE(solves_over("old.b * old.b == new.x", 3037000400, 3037000500));  // overflows
}

// Each `where` over old b (0..4095) and new x (-3..4100): solved, and its table by the solver
// equal to the full enumeration's, on two threads.
void expect_solved_over_b(std::initializer_list<const char*> wheres) {
  const Schema source = one_state_schema("s", "b", 0, 4095);
  const Schema target = one_state_schema("t", "x", -3, 4100);
  const Feature& f = source.features()[0];
  detail::PredicateScope scope;
  scope.old_features = std::span<const Feature>(&f, 1);
  scope.new_features = target.features();
  const std::vector<detail::CandidateSolver::Range> domains = {{0, 4095}};
  for (const std::string where : wheres) {
    expect_solved(where, scope, domains);
    const Relation rel = b_relation(where, source, target);
    expect_solver_agrees(rel, source, target, 2, where);
  }
}

// Functions of one old feature that no step describes (a Gray code, bits swapped, squares, a
// feature split by % and bit operations): solved by a lookup in their tabulation, and equal to
// the definition (the full enumeration) at every projection.
TEST(PredicateSolverTest, SolvesFunctionsOfOneOldFeature) {
  expect_solved_over_b({
      "(old.b ^ (old.b >> 1)) == new.x",
      "(old.b ^ 1) == new.x",
      "((old.b & 15) << 8 | old.b >> 8 & 15 | old.b & 240) == new.x",
      "old.b * old.b == new.x",
      "old.b * old.b <= new.x && new.x < (old.b + 1) * (old.b + 1)",
      "old.b % 64 == new.x % 64 && old.b / 64 == new.x / 64",
      "bit(old.b, 0) == 1 && old.b / 2 == new.x / 2",
      "highest_bit(old.b) == new.x % 13",
      "popcount(old.b) == 1 && old.b != new.x",
      "!(old.b % 4 != 0) && (old.b ^ 2) == new.x",
      "(old.b ^ 5) == new.x || old.b + 0 == new.x - 7",
      "old.b % 64 * 64 + old.b / 64 == new.x",
      "old.b * old.b <= new.x * 1000",
      "abs(old.b * old.b - new.x) <= 3000",
      "(old.b ^ 1) + new.x == 4000",
      "max(old.b % 100, 50) == new.x % 100",
      "old.b % 32 == new.x % 32",
      "old.b % 32 == new.x % 32 && old.b >= new.x / 2",
      "(old.b % 64 == new.x % 64 || old.b % 64 == (new.x + 1) % 64) && old.b % 3 != 0",
  });
}

// A condition on old values alone (`old.b % 2 == 0`, thousands of runs) is solved once and
// intersected with the rest at each projection: in either order of its runs (`||` lists them as
// written), few against many (a window against every other value) and many against many.
TEST(PredicateSolverTest, SolvesAConditionOnOldValuesOnce) {
  expect_solved_over_b({
      "old.b - new.x >= -2 && old.b - new.x <= 2 && old.b % 2 == 0",
      "old.b % 2 == 0 && abs(old.b - new.x) <= 2",
      "(old.b > 3000 || old.b < 100) && abs(old.b - new.x) <= 2",
      "(old.b > 3000 || old.b < 100 || old.b % 500 == 7) && old.b >= new.x",
      "abs(old.b - new.x) <= 3 && (old.b & 3) != 1",
      "old.b % 3 != 0 && old.b % 5 != 0 && old.b <= new.x",
      "(old.b % 7 == 0 || old.b % 11 == 0) && old.b / 8 == new.x / 8",
      "old.b % 2 == 0 && old.b % 3 == 0 && old.b >= 4200",
  });
}

// Over one old feature, a lookup may select more runs than kMaxBoxes (a multi-turn encoder
// read modulo one turn): they are the candidates, intersected with the other bounds by a sweep,
// up to kMaxRuns.
TEST(PredicateSolverTest, TakesManyRunsOfOneFeature) {
  const Feature b{"b", FeatureType::kInt, 0, 4095, {}, "", true};
  const Feature x{"x", FeatureType::kInt, 0, 31, {}, "", true};
  const std::vector<Feature> news = {x};
  detail::PredicateScope scope;
  scope.old_features = std::span<const Feature>(&b, 1);
  scope.new_features = news;
  const std::vector<detail::CandidateSolver::Range> domains = {{0, 4095}}, x_domain = {{0, 31}};
  const auto boxes_at = [&](const std::string& where, int64_t x_value) {
    const auto compiled = detail::compile_predicate(where, scope);
    const auto solver = detail::CandidateSolver::make(compiled.program, domains, x_domain);
    EXPECT_TRUE(solver) << where;
    std::vector<int64_t> slots(compiled.program.slot_count(), 0);
    slots[1] = x_value;
    std::optional<detail::HoistFaults> faults;
    compiled.program.prepare(slots.data(), faults);
    std::vector<detail::CandidateSolver::Box> boxes;
    EXPECT_TRUE(solver && solver->candidates(slots.data(), boxes)) << where;
    return boxes;
  };
  auto boxes = boxes_at("old.b % 32 == new.x", 5);
  ASSERT_EQ(boxes.size(), 128u);
  for (size_t k = 0; k < boxes.size(); ++k)
    EXPECT_EQ(boxes[k], (detail::CandidateSolver::Box{{int64_t(5 + 32 * k), int64_t(5 + 32 * k)}}));
  boxes = boxes_at("old.b % 32 == new.x && old.b >= 2000 && old.b < 2100", 7);
  EXPECT_EQ(boxes, (std::vector<detail::CandidateSolver::Box>{
                       {{2023, 2023}}, {{2055, 2055}}, {{2087, 2087}}}));
  // Ranges that nest (an || of a range and one inside it) are merged before the sweep.
  boxes = boxes_at("(old.b <= 100 || old.b >= 20 && old.b <= 30) && old.b % 32 == new.x", 5);
  EXPECT_EQ(boxes, (std::vector<detail::CandidateSolver::Box>{{{5, 5}}, {{37, 37}}, {{69, 69}}}));
  boxes = boxes_at("(old.b % 32 == new.x || old.b % 32 == new.x + 1) && old.b < 100", 3);
  EXPECT_EQ(boxes, (std::vector<detail::CandidateSolver::Box>{
                       {{3, 4}}, {{35, 36}}, {{67, 68}}, {{99, 99}}}));
}

// The cost a rule reports: the evaluations of trying every old value where the solver does not
// bound the predicate, 0 where it does and for rules without a predicate; a separable rule
// counts only its unsolved parts.
TEST(PredicateSolverTest, ReportsTheEvaluationsOfUnsolvedRules) {
  const Schema source = two_state_schema("s", "a", 99, "b", 999);
  const Schema target = two_state_schema("t", "a", 199, "b", 999);
  const auto cost = [&](const std::string& rule_ab) {
    const Relation rel = Relation::from_json(
        R"({"from":"s@1","to":"t@1","rules":[)" + rule_ab + R"(,{"old":"c","same":"c"}]})",
        "r.json", source, target);
    return std::pair{rel.rule_unsolved_evaluations(0), rel.rule_unsolved_evaluations(1)};
  };
  using Costs = std::pair<uint64_t, uint64_t>;
  EXPECT_EQ(cost(R"({"old":["a","b"],"any":true})"), Costs(0, 0));
  EXPECT_EQ(cost(R"({"old":"a","where":"old.a == new.a / 2"},{"old":"b","same":"b"})"),
            Costs(0, 0));
  // Not solved: 200 values of new.a x 100 of old.a.
  EXPECT_EQ(cost(R"({"old":"a","where":"(old.a & new.a) > 3"},{"old":"b","same":"b"})"),
            Costs(20000, 0));
  // An equality is joined instead (equality_join.h): 200 x 100 evaluations of its old side,
  // none per projection and old value.
  EXPECT_EQ(cost(R"({"old":"a","where":"(old.a & new.a) == 3"},{"old":"b","same":"b"})"),
            Costs(0, 0));
  // A separable joint rule: its unsolved part over a (200 x 100), its solved part over b.
  EXPECT_EQ(cost(R"({"old":["a","b"],"where":"(old.a & new.a) > 3 && old.b == new.b"})"),
            Costs(20000, 0));
  // A joint rule that is not separable and not solved: every tuple at every projection.
  EXPECT_EQ(cost(R"({"old":["a","b"],"where":"(old.a & old.b & new.a & new.b) == 0"})"),
            Costs(uint64_t{200} * 1000 * 100 * 1000, 0));
  // Solved at each value of a: b ^ a ^ new.a ^ new.b is a step on b by a given term.
  EXPECT_EQ(cost(R"({"old":["a","b"],"where":"(old.a ^ old.b ^ new.a ^ new.b) == 0"})"),
            Costs(0, 0));
}

// Two old features merged into one new feature: solved for b at each value of a, 2 evaluations
// of the predicate per value of a where there were |b| (and the same sets).
TEST(PredicateSolverTest, SolvesAMergeOfTwoOldFeatures) {
  const Schema source = two_state_schema("s", "a", 63, "b", 255);
  const Schema target = one_state_schema("t", "ab", 0, 16383);
  detail::PredicateScope scope;
  scope.old_features = std::span<const Feature>(source.features()).subspan(0, 2);
  scope.new_features = target.features();
  const std::vector<detail::CandidateSolver::Range> domains{{0, 63}, {0, 255}};
  const std::vector<detail::CandidateSolver::Range> new_domains{{0, 16383}, {0, 1}};
  for (const std::string where :
       {"old.a * 256 + old.b == new.ab", "old.b == new.ab - old.a * 256",
        "new.ab - 256 * old.a >= old.b && old.b >= new.ab - 256 * old.a"}) {
    const auto compiled = detail::compile_predicate(where, scope);
    EXPECT_FALSE(detail::CandidateSolver::make(compiled.program, domains, new_domains)) << where;
    const auto solver = detail::CandidateSolver::make(compiled.program, domains, new_domains, 1);
    ASSERT_TRUE(solver) << where;
    std::vector<int64_t> slots(compiled.program.slot_count(), 0);
    slots[0] = 5;     // a
    slots[2] = 1300;  // ab = 5 * 256 + 20
    std::vector<detail::CandidateSolver::Box> boxes;
    ASSERT_TRUE(solver->candidates(slots.data(), boxes));
    ASSERT_EQ(boxes.size(), 1u) << where;
    EXPECT_EQ(boxes[0], (detail::CandidateSolver::Box{{5, 5}, {20, 20}})) << where;
    // Or for a at each value of b.
    const auto for_a = detail::CandidateSolver::make(compiled.program, domains, new_domains, 0);
    ASSERT_TRUE(for_a) << where;
    slots[0] = 0, slots[1] = 20;
    ASSERT_TRUE(for_a->candidates(slots.data(), boxes));
    ASSERT_EQ(boxes.size(), 1u) << where;
    EXPECT_EQ(boxes[0], (detail::CandidateSolver::Box{{5, 5}, {20, 20}})) << where;
    // Or for a with b ranged (any value of its domain): a's one value, whatever b is.
    const std::vector<size_t> b_ranged{1};
    const auto a_first =
        detail::CandidateSolver::make(compiled.program, domains, new_domains, 0, b_ranged);
    ASSERT_TRUE(a_first) << where;
    EXPECT_TRUE(a_first->bounds_every_feature()) << where;
    slots[1] = 999;  // not read
    ASSERT_TRUE(a_first->candidates(slots.data(), boxes));
    ASSERT_EQ(boxes.size(), 1u) << where;
    EXPECT_EQ(boxes[0], (detail::CandidateSolver::Box{{5, 5}, {0, 255}})) << where;
    const std::vector<size_t> a_ranged{0};  // the free feature cannot be ranged
    EXPECT_FALSE(
        detail::CandidateSolver::make(compiled.program, domains, new_domains, 0, a_ranged));
    EXPECT_FALSE(
        detail::CandidateSolver::make(compiled.program, domains, new_domains, {}, b_ranged));
    const Relation rel =
        Relation::from_json(R"({"from":"s@1","to":"t@1","rules":[{"old":["a","b"],"where":")" +
                                where + R"("},{"old":"c","same":"c"}]})",
                            "merge.json", source, target);
    expect_solver_agrees(rel, source, target, 1, where);
  }
  // A product of two given values that may overflow is not a term: not solved.
  const auto product = detail::compile_predicate("old.b + old.a * new.ab == 7", scope);
  const std::vector<detail::CandidateSolver::Range> huge{{0, int64_t{1} << 40}, {0, 255}};
  const std::vector<detail::CandidateSolver::Range> huge_new{{0, int64_t{1} << 40}, {0, 1}};
  EXPECT_FALSE(detail::CandidateSolver::make(product.program, huge, huge_new, 1));
  EXPECT_TRUE(detail::CandidateSolver::make(product.program, domains, new_domains, 1));
  // A product by a ranged feature bounds nothing for all of its values at once.
  const auto ranged_product = detail::compile_predicate("old.a * old.b == new.ab", scope);
  const std::vector<size_t> b_ranged{1};
  EXPECT_FALSE(
      detail::CandidateSolver::make(ranged_product.program, domains, new_domains, 0, b_ranged));
}

// A condition that reads no free old feature (new features, constants, the old features a joint
// rule is given) holds or fails at the whole projection: where it fails under &&, there is no
// candidate; where it holds under ||, every value is one.
TEST(PredicateSolverTest, DecidesConditionsOnKnownValuesPerProjection) {
  const Schema source = two_state_schema("s", "a", 7, "b", 63);
  const Schema target = two_state_schema("t", "ab", 511, "m", 3);
  detail::PredicateScope scope;
  scope.old_features = std::span<const Feature>(source.features()).subspan(0, 2);
  scope.new_features = target.features();
  const std::vector<detail::CandidateSolver::Range> domains{{0, 7}, {0, 63}};
  const std::vector<detail::CandidateSolver::Range> new_domains{{0, 511}, {0, 3}, {0, 1}};
  const std::string merge = "old.a * 64 + old.b == new.ab";
  // Each comparison of a given feature (a, when b is solved at each value of a) with a constant.
  for (const std::string op : {"==", "!=", "<", "<=", ">", ">="}) {
    const std::string where = "old.a " + op + " 2 && " + merge;
    const auto compiled = detail::compile_predicate(where, scope);
    const auto solver = detail::CandidateSolver::make(compiled.program, domains, new_domains, 1);
    ASSERT_TRUE(solver) << where;
    std::vector<int64_t> slots(compiled.program.slot_count(), 0);
    std::vector<detail::CandidateSolver::Box> boxes;
    for (int64_t a = 0; a < 8; ++a) {
      slots[0] = a;
      slots[2] = a * 64 + 5;  // ab
      ASSERT_TRUE(solver->candidates(slots.data(), boxes));
      const bool holds = op == "=="   ? a == 2
                         : op == "!=" ? a != 2
                         : op == "<"  ? a < 2
                         : op == "<=" ? a <= 2
                         : op == ">"  ? a > 2
                                      : a >= 2;
      EXPECT_EQ(boxes.size(), holds ? 1u : 0u) << where << " at a = " << a;
    }
  }
  // A condition on new features alone, under && and ||: solved (it is hoisted), and equal to
  // the definition.
  for (const std::string& where :
       {"new.m == 0 && " + merge, "(new.m == 0 && " + merge + ") || (new.m > 0 && old.a == 7)",
        "new.m < 2 || " + merge, "new.m != 3 ? " + merge + " : old.b == 1"}) {
    const Relation rel =
        Relation::from_json(R"({"from":"s@1","to":"t@1","rules":[{"old":["a","b"],"where":")" +
                                where + R"("},{"old":"c","same":"c"}]})",
                            "mode.json", source, target);
    EXPECT_EQ(rel.rule_unsolved_evaluations(0), 0u) << where;
    expect_solver_agrees(rel, source, target, 1, where);
  }
}

// A value of ?: is one of its branches, each where its path runs: the then branch where the
// condition holds, the else branch where one exact comparison fails. So a distance written out by
// hand costs what abs() does.
TEST(PredicateSolverTest, BoundsAValueOfEitherBranch) {
  const Schema source = one_state_schema("s", "b", 0, 99);
  const Schema target = one_state_schema("t", "x", 0, 99);
  detail::PredicateScope scope;
  scope.old_features = std::span<const Feature>(source.features()).subspan(0, 1);
  scope.new_features = std::span<const Feature>(target.features()).subspan(0, 1);
  const std::vector<detail::CandidateSolver::Range> domains{{0, 99}}, x_domain{{0, 99}};
  for (const auto& [where, lo, hi] : std::vector<std::tuple<std::string, int64_t, int64_t>>{
           {"(old.b > new.x ? old.b - new.x : new.x - old.b) <= 1", 49, 51},
           {"(old.b <= new.x ? new.x - old.b : old.b - new.x) < 3", 48, 52},
           {"(old.b == new.x ? 0 : 7) == 0", 50, 50},
           {"(new.x > 3 ? old.b : old.b + 100) == new.x + 1", 51, 51},
           {"old.b == (new.x < 10 ? new.x : new.x - 10)", 40, 40},
           // A step on such a value is the step on each branch.
           {"(old.b > new.x ? old.b - new.x : new.x - old.b) * 2 <= 3", 49, 51},
           {"(new.x > 3 ? old.b : old.b + 100) + 1 == new.x + 2", 51, 51}}) {
    const auto compiled = detail::compile_predicate(where, scope);
    const auto solver = detail::CandidateSolver::make(compiled.program, domains, x_domain);
    ASSERT_TRUE(solver) << where;
    std::vector<int64_t> slots(compiled.program.slot_count(), 0);
    slots[1] = 50;  // new.x
    std::optional<detail::HoistFaults> faults;
    compiled.program.prepare(slots.data(), faults);
    std::vector<detail::CandidateSolver::Box> boxes;
    ASSERT_TRUE(solver->candidates(slots.data(), boxes)) << where;
    ASSERT_EQ(boxes.size(), 1u) << where;
    EXPECT_EQ(boxes[0], (detail::CandidateSolver::Box{{lo, hi}})) << where;
    expect_solver_agrees(b_relation(where, source, target), source, target, 1, where);
  }
}

// A feature read only through a condition of its own beside a large one read through a hoisted
// value of its own (more tuples together than are classed): the sets of the definition.
TEST(PredicateSolverTest, ClassesASmallConditionBesideALargeFeature) {
  const Schema source = one_state_schema("s", "b", 0, 131071);
  const Schema target = two_state_schema("t", "b2", 262143, "m", 3);
  const std::string where = "old.b == new.b2 / 2 && new.m % 2 == 0";
  const Relation rel = b_relation(where, source, target);
  EXPECT_EQ(rel.rule_unsolved_evaluations(0), 0u);
  const auto tables = detail::tabulate(rel, source, target, 0);
  const auto& rule = tables[0];
  ASSERT_EQ(rule.projection_count, uint64_t{262144} * 4);
  for (uint64_t b2 : {uint64_t{0}, uint64_t{1}, uint64_t{77777}, uint64_t{262143}})
    for (uint64_t m = 0; m < 4; ++m) {
      const auto& set = rule.sets[rule.set_of_projection[b2 * 4 + m]];
      const std::vector<uint64_t> expected =
          m % 2 == 0 ? std::vector<uint64_t>{b2 / 2 * source.pair_stride(0)}
                     : std::vector<uint64_t>{};
      EXPECT_EQ(std::vector<uint64_t>(set.begin(), set.end()), expected) << b2 << ", " << m;
    }
  // Ids in order of first appearance: b2 = 0 at m = 0 first, then the empty set at m = 1.
  EXPECT_EQ(rule.set_of_projection[0], 0u);
  EXPECT_EQ(rule.set_of_projection[1], 1u);
  EXPECT_EQ(rule.set_of_projection[2], 0u);
}

// Windows written with abs() or as differences, over a large feature: solved, and equal to the
// definition (the full enumeration) at every projection.
TEST(PredicateSolverTest, SolvesWindowsWrittenAsDistances) {
  const Schema source = one_state_schema("s", "b", -5, 1000);
  const Schema target = one_state_schema("t", "b2", 0, 1200);
  for (const std::string where :
       {"abs(old.b - new.b2) <= 1", "abs(new.b2 - old.b) < 3 && old.b != new.b2",
        "old.b - new.b2 <= 1 && new.b2 - old.b <= 1", "abs(2 * old.b - new.b2) == 4",
        "abs(old.b + new.b2 - 600) >= 590", "-old.b + new.b2 == 3 || abs(old.b) == new.b2",
        "min(old.b, 400) == min(new.b2, 400)", "max(old.b - 1, 0) <= new.b2 && new.b2 <= old.b + 1",
        "max(new.b2, min(old.b, 900)) == 900", "(old.b - new.b2) * (old.b - new.b2) <= 4",
        "(2 * old.b - new.b2) * (2 * old.b - new.b2) < 10 && old.b != 7",
        "(old.b - new.b2) * (old.b - new.b2) >= 1000000 || (old.b + 3) * (old.b + 3) == new.b2"}) {
    const Relation rel = b_relation(where, source, target);
    expect_solver_agrees(rel, source, target, 1, where);
  }
  // A square of one value is a step; a product of two different values is none.
  detail::PredicateScope scope;
  scope.old_features = std::span<const Feature>(source.features()).subspan(0, 1);
  scope.new_features = target.features();
  expect_solved("(old.b - new.b2) * (old.b - new.b2) <= 4", scope, {{-5, 1000}});
  EXPECT_FALSE(detail::CandidateSolver::make(
      detail::compile_predicate("(old.b - new.b2) * (old.b - new.b2 + 1) <= 4", scope).program,
      {{{-5, 1000}}}, detail::CandidateSolver::domains_of(scope.new_features)));
  // A distance squared in two dimensions, solved one feature at a time.
  const Schema plane = two_state_schema("s", "a", 40, "b", 40);
  const Schema grid = two_state_schema("t", "x", 40, "y", 40);
  const std::string disc =
      "(old.a - new.x) * (old.a - new.x) + (old.b - new.y) * (old.b - new.y) <= 9";
  const Relation rel =
      Relation::from_json(R"({"from":"s@1","to":"t@1","rules":[{"old":["a","b"],"where":")" + disc +
                              R"("},{"old":"c","same":"c"}]})",
                          "disc.json", plane, grid);
  EXPECT_EQ(rel.rule_unsolved_evaluations(0), 0u);
  expect_solver_agrees(rel, plane, grid, 1, disc);
}

// Steps on old.b by a new feature or a hoisted value that the solver inverts beside + and -:
// a product, a quotient and a remainder by one that is never zero, a shift, and an exclusive or (a
// sensor's offset on a circular scale, a calibration mask, a gear's ratio). Solved, and equal to
// the definition at every projection, with remainders and quotients of both signs.
TEST(PredicateSolverTest, SolvesStepsByNewFeatures) {
  const Schema source = one_state_schema("s", "b", -300, 2000);
  const Schema target = Schema::from_json(
      R"({"name":"t","version":1,"state":[{"name":"x","type":"int","min":-3,"max":40},
          {"name":"m","type":"int","min":0,"max":15}],
          "action":[{"name":"c","type":"int","min":0,"max":1}]})",
      "t.json");
  const Feature& f = source.features()[0];
  detail::PredicateScope scope;
  scope.old_features = std::span<const Feature>(&f, 1);
  scope.new_features = target.features();
  const std::vector<detail::CandidateSolver::Range> domains = {{-300, 2000}};
  for (const std::string where : {
           "(old.b + new.m) % 36 == new.x",
           "(old.b - new.m) % 7 == new.x % 7 - 3",
           "old.b % (new.m + 1) == new.x % 3",
           "old.b % (new.m - 16) == -new.x",
           "(old.b + new.m * 100) % 64 >= new.x && (old.b + new.m * 100) % 64 <= new.x + 2",
           "(old.b ^ new.m) == new.x",
           "(old.b ^ new.m) >= new.x && (old.b ^ new.m) < new.x + 5",
           "((old.b + new.m) ^ -8) == new.x - 10",
           "(old.b ^ new.x) + new.m == 20 || old.b == -300",
           "old.b * new.m == new.x",
           "old.b * (new.m - 7) <= new.x && old.b > 0 && old.b < 50",
           "old.b / (new.m + 1) == new.x",
           "old.b / (new.m - 20) == new.x",
           "old.b + new.m % 4 == new.x",
           "abs((old.b + new.m) % 64 - new.x) <= 1",
           "((old.b + new.m) % 100 ^ 5) == new.x",
           "old.b >> (new.m % 4) == new.x",
           "(old.b << new.m % 3) / 3 >= new.x && old.b < new.x * 4",
       }) {
    expect_solved(where, scope, domains);
    const Relation rel = b_relation(where, source, target);
    EXPECT_EQ(rel.rule_unsolved_evaluations(0), 0u) << where;
    expect_solver_agrees(rel, source, target, 2, where);
  }
}

}  // namespace
}  // namespace qmigrate
