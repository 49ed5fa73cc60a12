// Chains of relations against their definition (docs/reference.md, "Chains"): on random small
// schemas and relations (where, same, any, table; joint rules), two- and three-step chains
// composed by the library give, for every fusion, conflict policy and estimate, the same table
// bit for bit as one relation written out by brute force (every intermediate pair enumerated);
// a chain with identity relations gives the table of its other relation.
#include <gtest/gtest.h>
#include <rapidcheck/gtest.h>

#include <cstring>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "common/random_schema.h"
#include "qmigrate/error.h"
#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "qmigrate/table.h"
#include "qmigrate/transfer.h"
#include "relation/compose.h"

namespace qmigrate {
namespace {

using nlohmann::json;

using testing_common::cell;
using testing_common::RandomFeature;

struct RandomSchema {
  std::vector<RandomFeature> features;
  Schema schema;
};

// One or two state and one or two action features of up to three values, named f<i> on both
// sides of every relation (the middle schemas of a chain are old and new).
RandomSchema gen_schema(const std::string& name) {
  const size_t state = *rc::gen::inRange<size_t>(1, 3);
  const size_t action = *rc::gen::inRange<size_t>(1, 3);
  std::vector<RandomFeature> features = testing_common::gen_features(state + action, 3);
  Schema schema = testing_common::make_schema(name, "f", features, state);
  return {std::move(features), std::move(schema)};
}

std::string literal(const RandomFeature& f) {
  const json value = testing_common::random_cell(f);
  return f.is_enum ? "'" + value.get<std::string>() + "'" : value.dump();
}

// A random boolean predicate over the rule's old features and every new feature.
std::string predicate(const RandomSchema& from, const std::vector<size_t>& own,
                      const RandomSchema& to, int depth) {
  const int choice = *rc::gen::inRange(0, depth > 0 ? 6 : 3);
  const size_t o = *rc::gen::elementOf(own);
  const size_t n = *rc::gen::inRange<size_t>(0, to.features.size());
  const RandomFeature& of = from.features[o];
  const RandomFeature& nf = to.features[n];
  const std::string old_ref = "old.f" + std::to_string(o), new_ref = "new.f" + std::to_string(n);
  switch (choice) {
    case 0:
      if (of.is_enum == nf.is_enum) {
        if (of.is_enum) return old_ref + " == " + new_ref;
        return old_ref + *rc::gen::element<std::string>(" == ", " <= ", " != ") + new_ref;
      }
      return old_ref + " == " + literal(of);
    case 1:
      return old_ref + (*rc::gen::arbitrary<bool>() ? " == " : " != ") + literal(of);
    case 2:
      if (!of.is_enum && !nf.is_enum) return "(" + old_ref + " + " + new_ref + ") % 2 == 0";
      return new_ref + " == " + literal(nf);
    case 3:
      return "(" + predicate(from, own, to, depth - 1) + ") && (" +
             predicate(from, own, to, depth - 1) + ")";
    case 4:
      return "(" + predicate(from, own, to, depth - 1) + ") || !(" +
             predicate(from, own, to, depth - 1) + ")";
    default:
      return "(" + predicate(from, own, to, depth - 1) + ") ? (" +
             predicate(from, own, to, depth - 1) + ") : (" + predicate(from, own, to, depth - 1) +
             ")";
  }
}

// Every digit combination of `features` (sizes), the last fastest.
std::vector<std::vector<uint64_t>> combinations(const std::vector<uint64_t>& sizes) {
  std::vector<std::vector<uint64_t>> out{{}};
  for (uint64_t size : sizes) {
    std::vector<std::vector<uint64_t>> next;
    for (const auto& prefix : out) {
      for (uint64_t d = 0; d < size; ++d) {
        next.push_back(prefix);
        next.back().push_back(d);
      }
    }
    out = std::move(next);
  }
  return out;
}

// A random relation from `from` to `to`: the old features in rules of one or two, each any,
// same, where or table.
std::string gen_relation(const RandomSchema& from, const RandomSchema& to) {
  json rules = json::array();
  for (const std::vector<size_t>& own :
       testing_common::random_rule_groups(from.features.size(), 2)) {
    json rule;
    json old = json::array();
    for (size_t f : own) old.push_back("f" + std::to_string(f));
    rule["old"] = old;
    const std::vector<size_t> same =
        testing_common::same_candidates(from.features, own, to.features);
    const int kind = *rc::gen::inRange(0, 8);
    if (kind == 0) {
      rule["any"] = true;
    } else if (kind <= 2 && !same.empty()) {
      rule["same"] = "f" + std::to_string(*rc::gen::elementOf(same));
    } else if (kind <= 4) {
      // A table over a random subset of the new features, rows with probability 1/3.
      std::vector<size_t> news;
      for (size_t g = 0; g < to.features.size(); ++g) {
        if (*rc::gen::inRange(0, 3) == 0) news.push_back(g);
      }
      std::vector<uint64_t> sizes;
      json new_names = json::array();
      for (size_t g : news) {
        sizes.push_back(uint64_t(to.features[g].size));
        new_names.push_back("f" + std::to_string(g));
      }
      for (size_t f : own) sizes.push_back(uint64_t(from.features[f].size));
      json rows = json::array();
      for (const auto& combo : combinations(sizes)) {
        if (*rc::gen::inRange(0, 3) != 0) continue;
        json row = json::array();
        for (size_t k = 0; k < news.size(); ++k)
          row.push_back(cell(to.features[news[k]], combo[k]));
        for (size_t k = 0; k < own.size(); ++k)
          row.push_back(cell(from.features[own[k]], combo[news.size() + k]));
        rows.push_back(row);
      }
      rule["table"] = {{"new", new_names},
                       {"rows", rows},
                       {"otherwise", *rc::gen::arbitrary<bool>() ? "any" : "none"}};
    } else {
      rule["where"] = predicate(from, own, to, *rc::gen::inRange(0, 3));
    }
    rules.push_back(rule);
  }
  return json{{"from", from.schema.id()}, {"to", to.schema.id()}, {"rules", rules}}.dump();
}

std::vector<uint64_t> digits_of(const Schema& s, uint64_t pair) {
  std::vector<uint64_t> d(s.features().size());
  s.decode_pair(pair, d);
  return d;
}

// The image of target pair t under r (from `from` to `to`) by the definition: every pair of
// `from` that every rule accepts.
std::set<uint64_t> image(const Relation& r, const Schema& from, const Schema& to, uint64_t t) {
  const auto new_digits = digits_of(to, t);
  std::set<uint64_t> out;
  for (uint64_t o = 0; o < from.pair_count(); ++o) {
    const auto old_digits = digits_of(from, o);
    bool all = true;
    for (size_t rule = 0; rule < r.rule_count() && all; ++rule)
      all = r.accepts(rule, new_digits, old_digits);
    if (all) out.insert(o);
  }
  return out;
}

// The brute-force composition of the chain (schemas[k] -> schemas[k+1] by steps[k]) written as
// one relation: a single joint table rule over every old and every new feature.
std::string brute_force_relation(const std::vector<const Relation*>& steps,
                                 const std::vector<const RandomSchema*>& schemas) {
  const Schema& old = schemas.front()->schema;
  const Schema& target = schemas.back()->schema;
  json old_names = json::array(), new_names = json::array();
  for (const Feature& f : old.features()) old_names.push_back(f.name);
  for (const Feature& f : target.features()) new_names.push_back(f.name);
  json rows = json::array();
  for (uint64_t t = 0; t < target.pair_count(); ++t) {
    std::set<uint64_t> level{t};
    for (size_t k = steps.size(); k-- > 0;) {
      std::set<uint64_t> next;
      for (uint64_t m : level) {
        const auto im = image(*steps[k], schemas[k]->schema, schemas[k + 1]->schema, m);
        next.insert(im.begin(), im.end());  // each pair once, however many paths reach it
      }
      level = std::move(next);
    }
    const auto td = digits_of(target, t);
    for (uint64_t o : level) {
      const auto od = digits_of(old, o);
      json row = json::array();
      for (size_t f = 0; f < td.size(); ++f)
        row.push_back(cell(schemas.back()->features[f], td[f]));
      for (size_t f = 0; f < od.size(); ++f)
        row.push_back(cell(schemas.front()->features[f], od[f]));
      rows.push_back(row);
    }
  }
  json rule = {{"old", old_names}, {"table", {{"new", new_names}, {"rows", rows}}}};
  return json{{"from", old.id()}, {"to", target.id()}, {"rules", json::array({rule})}}.dump();
}

QTable random_table(const Schema& s) {
  QTable t{s, {}, {}, {}, {}};
  for (uint64_t i = 0; i < s.pair_count(); ++i)
    t.q.push_back(double(*rc::gen::inRange(-8, 9)) / 4.0);  // repeated values: median ties
  return t;
}

bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

bool same_double(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

// transfer() with `a` and with `b` as the relations of the sources, for every option: equal bit
// for bit (q, lo, hi, sources and the statistics).
void assert_same_tables(const Schema& target, const std::vector<const QTable*>& tables,
                        const std::vector<const Relation*>& a,
                        const std::vector<const Relation*>& b) {
  std::vector<TransferSource> sa, sb;
  for (size_t i = 0; i < tables.size(); ++i) {
    sa.push_back({tables[i], a[i]});
    sb.push_back({tables[i], b[i]});
  }
  for (Fusion fuse : {Fusion::kIntersect, Fusion::kHull}) {
    for (ConflictPolicy policy : {ConflictPolicy::kNarrowest, ConflictPolicy::kHull}) {
      for (Estimate estimate : {Estimate::kMidrange, Estimate::kMin, Estimate::kMax,
                                Estimate::kMean, Estimate::kMedian}) {
        TransferOptions options;
        options.fuse = fuse;
        options.on_conflict = policy;
        options.estimate = estimate;
        options.default_value = -3.5;
        options.threads = 1;
        const TransferResult ra = transfer(target, sa, options);
        const TransferResult rb = transfer(target, sb, options);
        RC_ASSERT(same_bits(ra.table.q, rb.table.q));
        RC_ASSERT(same_bits(ra.table.lo, rb.table.lo));
        RC_ASSERT(same_bits(ra.table.hi, rb.table.hi));
        RC_ASSERT(ra.table.sources == rb.table.sources);
        RC_ASSERT(ra.stats.covered == rb.stats.covered);
        RC_ASSERT(ra.stats.conflicts == rb.stats.conflicts);
        RC_ASSERT(same_double(ra.stats.uncertainty_mean, rb.stats.uncertainty_mean));
        RC_ASSERT(same_double(ra.stats.uncertainty_max, rb.stats.uncertainty_max));
        RC_ASSERT(ra.stats.covered_by_source == rb.stats.covered_by_source);
      }
    }
  }
}

RC_GTEST_PROP(ChainProperty, EqualsTheBruteForceCompositionForEveryEstimateAndFusion, ()) {
  const size_t steps = *rc::gen::inRange<size_t>(2, 4);  // two- and three-step chains
  std::vector<RandomSchema> schemas;
  for (size_t k = 0; k <= steps; ++k) schemas.push_back(gen_schema("s" + std::to_string(k)));
  std::vector<Relation> relations;
  for (size_t k = 0; k < steps; ++k) {
    const std::string text = gen_relation(schemas[k], schemas[k + 1]);
    RC_LOG() << "step " << k << ": " << text << "\n";
    relations.push_back(Relation::from_json(text, "r" + std::to_string(k) + ".json",
                                            schemas[k].schema, schemas[k + 1].schema));
  }
  const int threads = *rc::gen::inRange(0, 3);
  Relation composed = detail::compose(relations[0], schemas[0].schema, schemas[1].schema,
                                      relations[1], schemas[2].schema, threads);
  for (size_t k = 2; k < steps; ++k) {
    composed = detail::compose(composed, schemas[0].schema, schemas[k].schema, relations[k],
                               schemas[k + 1].schema, threads);
  }
  std::vector<const Relation*> chain;
  std::vector<const RandomSchema*> along;
  for (const auto& r : relations) chain.push_back(&r);
  for (const auto& s : schemas) along.push_back(&s);
  const Relation brute = Relation::from_json(brute_force_relation(chain, along), "brute.json",
                                             schemas.front().schema, schemas.back().schema);
  const Schema& old = schemas.front().schema;
  const Schema& target = schemas.back().schema;
  // The composed relation's images, by its own definition, are the brute-force ones.
  for (uint64_t t = 0; t < target.pair_count(); ++t)
    RC_ASSERT(image(composed, old, target, t) == image(brute, old, target, t));

  // A second source (another table, a direct random relation) so that fusion has work to do.
  const QTable first = random_table(old);
  const QTable second = random_table(old);
  const Relation direct = Relation::from_json(gen_relation(schemas.front(), schemas.back()),
                                              "direct.json", old, target);
  assert_same_tables(target, {&first, &second}, {&composed, &direct}, {&brute, &direct});
  assert_same_tables(target, {&first}, {&composed}, {&brute});
}

// The identity relation of a schema: every feature `same` itself.
std::string identity(const Schema& s) {
  json rules = json::array();
  for (const Feature& f : s.features()) rules.push_back({{"old", f.name}, {"same", f.name}});
  return json{{"from", s.id()}, {"to", s.id()}, {"rules", rules}}.dump();
}

RC_GTEST_PROP(ChainProperty, IdentityStepsChangeNothing, ()) {
  const RandomSchema old = gen_schema("s0");
  const RandomSchema target = gen_schema("s1");
  const Relation r =
      Relation::from_json(gen_relation(old, target), "r.json", old.schema, target.schema);
  const Relation id_old =
      Relation::from_json(identity(old.schema), "id0.json", old.schema, old.schema);
  const Relation id_new =
      Relation::from_json(identity(target.schema), "id1.json", target.schema, target.schema);
  const Relation before =
      detail::compose(id_old, old.schema, old.schema, r, target.schema, 1);  // id then r
  const Relation after =
      detail::compose(r, old.schema, target.schema, id_new, target.schema, 1);  // r then id
  const QTable table = random_table(old.schema);
  assert_same_tables(target.schema, {&table}, {&before}, {&r});
  assert_same_tables(target.schema, {&table}, {&after}, {&r});
}

TEST(Compose, ChainsThatDoNotConnectAndTooLargeCompositionsAreRefused) {
  const Schema a = Schema::from_json(
      R"({"name": "a", "version": 1, "state": [{"name": "x", "type": "int", "min": 0, "max": 99}],
          "action": [{"name": "u", "type": "int", "min": 0, "max": 9}]})",
      "a.json");
  const Schema b = Schema::from_json(
      R"({"name": "b", "version": 1, "state": [{"name": "y", "type": "int", "min": 0, "max": 99}],
          "action": [{"name": "v", "type": "int", "min": 0, "max": 9}]})",
      "b.json");
  const std::string ab = R"({"from": "a@1", "to": "b@1", "rules": [
      {"old": ["x", "u"], "any": true}]})";
  const std::string bb = R"({"from": "b@1", "to": "b@1", "rules": [
      {"old": ["y", "v"], "where": "old.y == new.y"}]})";
  const Relation r1 = Relation::from_json(ab, "ab.json", a, b);
  const Relation r2 = Relation::from_json(bb, "bb.json", b, b);
  try {
    detail::compose(r2, b, b, r1, b, 1);
    FAIL() << "a chain b -> b then a -> b was composed";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), Error::Kind::kInvalid);
    EXPECT_NE(std::string(e.what()).find("does not connect"), std::string::npos) << e.what();
  }
  // 100 projections (new.y) of 990 old tuples each: 99000 rows, beyond a limit of 50000; a
  // rule that relates everything needs no rows (it becomes `any`).
  const Relation r3 = Relation::from_json(R"({"from": "a@1", "to": "b@1", "rules": [
      {"old": ["x", "u"], "where": "old.x != new.y"}]})",
                                          "ab2.json", a, b);
  detail::ComposeLimits limits;
  limits.max_rows = 50000;
  try {
    detail::compose(r3, a, b, r2, b, 1, limits);
    FAIL() << "a composition of 99000 rows was built under a limit of 50000";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), Error::Kind::kUnsupported);
    EXPECT_NE(std::string(e.what()).find("too large"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("ab2.json"), std::string::npos) << e.what();
  }
  limits.max_rows = 100000;
  const Relation fits = detail::compose(r3, a, b, r2, b, 1, limits);
  EXPECT_EQ(fits.rule_kind(0), Relation::RuleKind::kTable);
  EXPECT_EQ(fits.table_row_count(0), 99000u);
  const Relation everything = detail::compose(r1, a, b, r2, b, 1, limits);
  ASSERT_EQ(everything.rule_count(), 1u);  // r2's rule is read by no r1 rule and covers all
  EXPECT_EQ(everything.rule_kind(0), Relation::RuleKind::kAny);
}

}  // namespace
}  // namespace qmigrate
