// tabulate() against the definition (Relation::accepts), on the bundled crossroad relation, on
// hand-written rules, and on random schemas and relations (rapidcheck).
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <rapidcheck/gtest.h>

#include <algorithm>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "common/random_schema.h"
#include "qmigrate/error.h"
#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "relation/value_sets.h"

namespace qmigrate {
namespace {

using detail::RuleValueSets;
using ::testing::ElementsAre;
using ::testing::ElementsAreArray;
using ::testing::HasSubstr;
using ::testing::IsEmpty;

// The definition, rule by rule: the source pair offsets of the old tuples that
// Relation::accepts takes for each projection. Returns "" when `tab` equals it and keeps the
// table's invariants (sorted distinct sets, ids in order of first use), else what differs.
std::string difference_from_definition(const Relation& rel, const Schema& source,
                                       const Schema& target,
                                       const std::vector<RuleValueSets>& tab) {
  if (tab.size() != rel.rule_count()) return "rule count";
  for (size_t r = 0; r < rel.rule_count(); ++r) {
    const RuleValueSets& vs = tab[r];
    const std::string where = rel.rule_label(r) + ": ";
    if (vs.kind != rel.rule_kind(r)) return where + "kind";
    if (vs.old_features != rel.rule_old_features(r)) return where + "old features";
    if (vs.new_features != rel.rule_new_features(r)) return where + "new features";
    uint64_t projections = 1;
    for (size_t g : vs.new_features) projections *= target.features()[g].size();
    if (vs.projection_count != projections) return where + "projection count";
    if (vs.set_of_projection.size() != projections) return where + "set_of_projection size";
    std::set<std::vector<uint64_t>> distinct;
    for (const auto set : vs.sets) distinct.emplace(set.begin(), set.end());
    if (distinct.size() != vs.sets.size()) return where + "sets are not deduplicated";
    for (const auto& set : vs.sets) {
      if (std::adjacent_find(set.begin(), set.end(), std::greater_equal<>()) != set.end()) {
        return where + "a set is not strictly ascending";
      }
    }
    uint32_t next_new_id = 0;
    for (uint64_t p = 0; p < projections; ++p) {
      const uint32_t id = vs.set_of_projection[p];
      if (id > next_new_id || id >= vs.sets.size())
        return where + "set ids not in order of first use";
      if (id == next_new_id) ++next_new_id;
      // Digits of every target feature (those the rule does not read stay 0).
      std::vector<uint64_t> new_digits(target.features().size(), 0);
      uint64_t rest = p;
      for (size_t i = vs.new_features.size(); i-- > 0;) {
        const uint64_t size = target.features()[vs.new_features[i]].size();
        new_digits[vs.new_features[i]] = rest % size;
        rest /= size;
      }
      if (vs.projection_of(new_digits.data()) != p) return where + "projection_of";
      std::vector<uint64_t> expected;
      std::vector<uint64_t> old_digits(source.features().size(), 0);
      const auto& olds = vs.old_features;
      while (true) {
        if (rel.accepts(r, new_digits, old_digits)) {
          uint64_t offset = 0;
          for (size_t f : olds) offset += old_digits[f] * source.pair_stride(f);
          expected.push_back(offset);
        }
        size_t i = olds.size();
        while (i > 0 && ++old_digits[olds[i - 1]] == source.features()[olds[i - 1]].size()) {
          old_digits[olds[i - 1]] = 0;
          --i;
        }
        if (i == 0) break;
      }
      std::sort(expected.begin(), expected.end());
      if (!std::ranges::equal(vs.sets[id], expected))
        return where + "the set of projection " + std::to_string(p);
    }
  }
  return "";
}

void expect_equals_definition(const Relation& rel, const Schema& source, const Schema& target,
                              const std::vector<RuleValueSets>& tab) {
  EXPECT_EQ(difference_from_definition(rel, source, target, tab), "");
}

void expect_same_tables(const std::vector<RuleValueSets>& a, const std::vector<RuleValueSets>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t r = 0; r < a.size(); ++r) {
    EXPECT_EQ(a[r].set_of_projection, b[r].set_of_projection);
    EXPECT_EQ(a[r].sets, b[r].sets);
    EXPECT_EQ(a[r].projection_strides, b[r].projection_strides);
  }
}

TEST(ValueSetListTest, HoldsSetsEndToEndWithEmptyOnes) {
  detail::ValueSetList list{{3, 5}, {}, {7}};
  list.push_back(std::vector<uint64_t>{});
  list.push_back(std::vector<uint64_t>{1, 2, 4});
  ASSERT_EQ(list.size(), 5u);
  EXPECT_THAT(list[0], ElementsAre(3, 5));
  EXPECT_THAT(list[1], IsEmpty());
  EXPECT_THAT(list[2], ElementsAre(7));
  EXPECT_THAT(list[3], IsEmpty());
  EXPECT_THAT(list[4], ElementsAre(1, 2, 4));
  std::vector<size_t> sizes;
  for (const auto set : list) sizes.push_back(set.size());
  EXPECT_THAT(sizes, ElementsAre(2, 0, 1, 0, 3));
  // Equal lists hold the same sets in the same order; where a set ends matters.
  EXPECT_EQ(list, (detail::ValueSetList{{3, 5}, {}, {7}, {}, {1, 2, 4}}));
  EXPECT_NE(list, (detail::ValueSetList{{3}, {5}, {7}, {}, {1, 2, 4}}));
  EXPECT_TRUE(detail::ValueSetList{}.empty());
}

TEST(TabulateTest, CrossroadEqualsTheDefinition) {
  const Schema v1 = Schema::load_file(QMIGRATE_SOURCE_DIR "/schemas/crossroad-1.json");
  const Schema v2 = Schema::load_file(QMIGRATE_SOURCE_DIR "/schemas/crossroad-2.json");
  const Relation rel =
      Relation::load_file(QMIGRATE_SOURCE_DIR "/migrations/crossroad-1-to-2.json", v1, v2);
  const auto tab = detail::tabulate(rel, v1, v2, 0);
  expect_equals_definition(rel, v1, v2, tab);
  // green: two projections, two singletons.
  EXPECT_EQ(tab[0].projection_count, 2u);
  EXPECT_EQ(tab[0].sets.size(), 2u);
  // dist_v reads occ_v (1024 values) but has only 6 distinct sets: {0} .. {5}, one element each.
  EXPECT_EQ(tab[1].projection_count, 1024u);
  ASSERT_EQ(tab[1].sets.size(), 6u);
  for (const auto& set : tab[1].sets) EXPECT_EQ(set.size(), 1u);
  // cmd reads green and act: 4 projections; act=N accepts two commands, act=C one.
  EXPECT_EQ(tab[3].projection_count, 4u);
  EXPECT_EQ(tab[3].sets.size(), 4u);
  expect_same_tables(tab, detail::tabulate(rel, v1, v2, 1));
}

class HandWrittenTest : public ::testing::Test {
 protected:
  HandWrittenTest()
      : source_(Schema::from_json(R"({"name": "s", "version": 1,
          "state": [{"name": "a", "type": "int", "min": -1, "max": 2},
                    {"name": "c", "type": "enum", "values": ["X", "Y", "Z"]}],
          "action": [{"name": "m", "type": "enum", "values": ["L", "R"]}]})",
                                  "s.json")),
        target_(Schema::from_json(R"({"name": "d", "version": 1,
          "state": [{"name": "x", "type": "int", "min": 0, "max": 29999},
                    {"name": "q", "type": "enum", "values": ["Y", "W", "X"]}],
          "action": [{"name": "n", "type": "enum", "values": ["R", "L"]}]})",
                                  "d.json")) {}

  Relation load(const std::string& rules) {
    return Relation::from_json(R"({"from": "s@1", "to": "d@1", "rules": )" + rules + "}", "m.json",
                               source_, target_);
  }
  Schema source_, target_;
};

TEST_F(HandWrittenTest, SameAnyAndJointRules) {
  const Relation rel = load(R"js([{"old": "c", "same": "q"},
      {"old": ["a", "m"], "where": "old.a == (new.x % 3) - 1 && (old.m == new.n || old.a < 0)"}])js");
  const auto tab = detail::tabulate(rel, source_, target_, 2);
  expect_equals_definition(rel, source_, target_, tab);
  // same: Y and X have equal old values, W relates to nothing (an empty set).
  ASSERT_EQ(tab[0].sets.size(), 3u);
  EXPECT_THAT(tab[0].sets[tab[0].set_of_projection[1]], IsEmpty());
  EXPECT_THAT(tab[0].sets[tab[0].set_of_projection[0]], ElementsAre(1 * source_.pair_stride(1)));
  // The joint rule reads x (30000 values) and n: 60000 projections, tabulated in many chunks
  // and waves, and 5 distinct sets: a = -1 with either m (for both n), a = 0 or 1 with m = n.
  EXPECT_EQ(tab[1].projection_count, 60000u);
  EXPECT_EQ(tab[1].sets.size(), 5u);
  expect_same_tables(tab, detail::tabulate(rel, source_, target_, 1));
}

// split_rules: a separable joint rule comes back as its parts, whose sets' product (one offset
// from each, summed) is the whole rule's set at every projection.
TEST_F(HandWrittenTest, SeparableRuleSplitsIntoPartsWhoseProductIsTheRule) {
  const Relation rel = load(R"js([{"old": "c", "same": "q"},
      {"old": ["a", "m"], "where": "old.m == new.n && old.a >= (new.x % 5) - 2 && old.a < 2"}])js");
  const auto whole = detail::tabulate(rel, source_, target_, 2);
  const auto split = detail::tabulate(rel, source_, target_, 2, true, true);
  ASSERT_EQ(whole.size(), 2u);
  ASSERT_EQ(split.size(), 3u);
  EXPECT_EQ(split[0].set_of_projection, whole[0].set_of_projection);
  const RuleValueSets& joint = whole[1];
  const RuleValueSets& a_part = split[1];  // old a: reads x
  const RuleValueSets& m_part = split[2];  // old m: reads n
  EXPECT_EQ(a_part.old_features, std::vector<size_t>{0});
  EXPECT_EQ(a_part.new_features, std::vector<size_t>{0});
  EXPECT_EQ(m_part.old_features, std::vector<size_t>{2});
  EXPECT_EQ(m_part.new_features, std::vector<size_t>{2});
  for (uint64_t x = 0; x < 30000; ++x)
    for (uint64_t n = 0; n < 2; ++n) {
      std::vector<uint64_t> product;
      for (uint64_t a : a_part.sets[a_part.set_of_projection[x]])
        for (uint64_t m : m_part.sets[m_part.set_of_projection[n]]) product.push_back(a + m);
      std::sort(product.begin(), product.end());
      const auto expected = joint.sets[joint.set_of_projection[x * 2 + n]];
      ASSERT_TRUE(std::ranges::equal(product, expected)) << "x=" << x << " n=" << n;
    }
}

// A part whose hoisted subexpression faults where the whole rule never evaluates it (its first
// operand holds nowhere): the rule is tabulated whole, without an error, as without split_rules.
TEST_F(HandWrittenTest, SplitFallsBackToTheWholeRuleWhenAPartFaults) {
  const Relation rel = load(R"js([{"old": "c", "same": "q"},
      {"old": ["a", "m"], "where": "old.a == new.x + 100 && old.m == (10 / (new.x - 5) > 0 ? 'L' : 'R')"}])js");
  const auto split = detail::tabulate(rel, source_, target_, 2, true, true);
  ASSERT_EQ(split.size(), 2u);
  expect_same_tables(split, detail::tabulate(rel, source_, target_, 2));
  for (const auto set : split[1].sets) EXPECT_THAT(set, IsEmpty());
}

// `same` over a feature of many tabulation blocks (2^16 projections each), with the unmatched
// values before the matched ones and after them, starting inside a block: each matched value's
// singleton, one shared empty set, ids in order of first use, whatever the thread count.
TEST(TabulateTest, SameOverAFeatureOfManyBlocksEqualsItsDefinition) {
  struct Case {
    int64_t old_min, old_max;
  };
  for (const Case c : {Case{70000, 399999}, Case{-5, 100000}, Case{0, 299999}}) {
    SCOPED_TRACE(c.old_min);
    const Schema source = Schema::from_json(
        R"({"name": "s", "version": 1, "state": [{"name": "a", "type": "int", "min": )" +
            std::to_string(c.old_min) + R"(, "max": )" + std::to_string(c.old_max) +
            R"(}], "action": [{"name": "m", "type": "int", "min": 0, "max": 2}]})",
        "s.json");
    const Schema target = Schema::from_json(
        R"({"name": "d", "version": 1, "state": [{"name": "b", "type": "int", "min": 0, "max": 299999}],
            "action": [{"name": "n", "type": "int", "min": 0, "max": 2}]})",
        "d.json");
    const Relation rel = Relation::from_json(
        R"({"from": "s@1", "to": "d@1", "rules": [{"old": "a", "same": "b"}, {"old": "m", "same": "n"}]})",
        "r.json", source, target);
    const auto tab = detail::tabulate(rel, source, target, 2);
    const RuleValueSets& vs = tab[0];
    ASSERT_EQ(vs.set_of_projection.size(), 300000u);
    uint32_t next_id = 0;
    std::optional<uint32_t> empty_id;
    for (uint64_t b = 0; b < 300000; ++b) {
      const uint32_t id = vs.set_of_projection[b];
      ASSERT_LE(id, next_id) << "b=" << b;
      if (id == next_id) ++next_id;
      const auto value = static_cast<int64_t>(b);
      if (value < c.old_min || value > c.old_max) {
        if (!empty_id) empty_id = id;
        ASSERT_EQ(id, *empty_id) << "b=" << b;
        ASSERT_THAT(vs.sets[id], IsEmpty()) << "b=" << b;
      } else {
        ASSERT_THAT(vs.sets[id],
                    ElementsAre(static_cast<uint64_t>(value - c.old_min) * source.pair_stride(0)))
            << "b=" << b;
      }
    }
    EXPECT_EQ(vs.sets.size(), next_id);
    expect_same_tables(tab, detail::tabulate(rel, source, target, 1));
  }
}

// Old (b: 0..999 | m: 0..1) and new (x: 0..2999 | n: 0..1): a rule over b that reads x sees
// each old value's neighbourhood three times.
Schema thousand_source() {
  return Schema::from_json(
      R"({"name": "s", "version": 1, "state": [{"name": "b", "type": "int", "min": 0, "max": 999}],
          "action": [{"name": "m", "type": "int", "min": 0, "max": 1}]})",
      "s.json");
}
Schema three_thousand_target() {
  return Schema::from_json(
      R"({"name": "d", "version": 1, "state": [{"name": "x", "type": "int", "min": 0, "max": 2999}],
          "action": [{"name": "n", "type": "int", "min": 0, "max": 1}]})",
      "d.json");
}

// Sets that repeat far apart (projections x and x + 1000 share one), so that the rule's index
// of distinct sets grows many times while it merges the chunks: each set is stored once, ids in
// order of first use, on one thread and on two.
TEST(TabulateTest, SetsRepeatedAcrossChunksAreStoredOnce) {
  const Schema source = thousand_source();
  const Schema target = three_thousand_target();
  for (const std::string where : {"old.b == new.x % 1000", "abs(old.b - new.x % 1000) <= 1"}) {
    const Relation rel =
        Relation::from_json(R"({"from": "s@1", "to": "d@1", "rules": [{"old": "b", "where": ")" +
                                where + R"("}, {"old": "m", "same": "n"}]})",
                            "r.json", source, target);
    for (const int threads : {1, 2}) {
      const auto tab = detail::tabulate(rel, source, target, threads);
      EXPECT_EQ(tab[0].sets.size(), 1000u) << where;
      expect_equals_definition(rel, source, target, tab);
    }
  }
}

// A rule whose images hold more old tuples in all than the budget allows (a predicate that
// relates each new value to almost every old one) is refused with an error naming it, on one
// thread and on two, instead of exhausting memory; under a larger budget it is tabulated.
TEST(TabulateTest, ImagesBeyondTheMemoryBudgetAreAnError) {
  const Schema source = thousand_source();
  const Schema target = three_thousand_target();
  const Relation rel = Relation::from_json(
      R"({"from": "s@1", "to": "d@1", "rules": [{"old": "b", "where": "old.b != new.x % 1000"},
          {"old": "m", "same": "n"}]})",
      "r.json", source, target);
  struct Restore {
    ~Restore() { detail::set_image_offset_budget(0); }
  } restore;
  // 1000 distinct sets of 999 old tuples each.
  detail::set_image_offset_budget(500'000);
  for (const int threads : {1, 2}) {
    try {
      detail::tabulate(rel, source, target, threads);
      FAIL() << "no error";
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), Error::Kind::kUnsupported);
      EXPECT_THAT(std::string(e.what()),
                  testing::StartsWith("r.json: rules[0] (old: b): its images hold more than "
                                      "500000 old tuples in all"));
    }
  }
  detail::set_image_offset_budget(8'000'000);
  for (const int threads : {1, 2}) {
    const auto tab = detail::tabulate(rel, source, target, threads);
    EXPECT_EQ(tab[0].sets.size(), 1000u);
    EXPECT_EQ(tab[0].sets.offset_count(), 999'000u);
    expect_equals_definition(rel, source, target, tab);
  }
  detail::set_image_offset_budget(0);
  EXPECT_GE(detail::image_offset_budget(), uint64_t{1} << 26);
}

TEST_F(HandWrittenTest, AnyRuleHoldsEveryTuple) {
  const Relation rel = load(R"([{"old": ["a", "c", "m"], "any": true}])");
  const auto tab = detail::tabulate(rel, source_, target_, 0);
  ASSERT_EQ(tab[0].projection_count, 1u);
  ASSERT_EQ(tab[0].sets.size(), 1u);
  std::vector<uint64_t> all(source_.pair_count());
  for (uint64_t i = 0; i < all.size(); ++i) all[i] = i;
  EXPECT_THAT(tab[0].sets[0], ElementsAreArray(all));
}

TEST_F(HandWrittenTest, PredicateWithoutNewFeaturesHasOneProjection) {
  const Relation rel = load(R"([{"old": ["a", "c", "m"], "where": "old.a > 0 && old.c != 'Y'"}])");
  const auto tab = detail::tabulate(rel, source_, target_, 0);
  EXPECT_EQ(tab[0].projection_count, 1u);
  EXPECT_EQ(tab[0].sets[0].size(), 2u * 2u * 2u);
  expect_equals_definition(rel, source_, target_, tab);
}

TEST_F(HandWrittenTest, EmptySetsForUncoveredProjections) {
  const Relation rel = load(R"([{"old": ["a", "c", "m"], "where": "new.x < 10 && old.a == 2"}])");
  const auto tab = detail::tabulate(rel, source_, target_, 0);
  ASSERT_EQ(tab[0].sets.size(), 2u);
  EXPECT_THAT(tab[0].sets[tab[0].set_of_projection[10]], IsEmpty());
  EXPECT_EQ(tab[0].sets[tab[0].set_of_projection[9]].size(), 6u);
}

TEST_F(HandWrittenTest, FirstEvaluationErrorInProjectionOrderIsReported) {
  // Fails for every x >= 700; chunks after the first failing one may run concurrently, but the
  // error reported is always the one of x = 700.
  const Relation rel =
      load(R"([{"old": ["a", "c", "m"], "where": "new.x < 700 || 100 / (old.a - old.a) == 1"}])");
  for (int threads : {1, 2}) {
    try {
      detail::tabulate(rel, source_, target_, threads);
      FAIL() << "no error";
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), Error::Kind::kEvaluation);
      EXPECT_EQ(std::string(e.what()),
                "m.json: rules[0] \"where\", column 20: division by zero in 100 / 0, with "
                "old.a=-1, old.c=X, old.m=L, new.x=700");
    }
  }
}

// ---- Random schemas and relations ----

using testing_common::cell;
using testing_common::gen_features;
using testing_common::make_schema;
using testing_common::random_cell;

RC_GTEST_PROP(TabulateProperty, EqualsTheDefinitionOnRandomRelations, ()) {
  const size_t src_state = *rc::gen::inRange<size_t>(1, 4);
  const size_t src_action = *rc::gen::inRange<size_t>(1, 3);
  const size_t dst_state = *rc::gen::inRange<size_t>(1, 4);
  const size_t dst_action = *rc::gen::inRange<size_t>(1, 3);
  const auto src = gen_features(src_state + src_action);
  const auto dst = gen_features(dst_state + dst_action);
  const Schema source = make_schema("src", "o", src, src_state);
  const Schema target = make_schema("dst", "n", dst, dst_state);

  // The source features in rules of one to three.
  const std::string text = testing_common::random_relation_json("src@1", "dst@1", src, dst, 3);
  RC_LOG() << text << "\n";
  const Relation rel = Relation::from_json(text, "random.json", source, target);
  const auto tab = detail::tabulate(rel, source, target, *rc::gen::inRange(0, 3));
  RC_ASSERT(difference_from_definition(rel, source, target, tab) == "");
}

// Table rules against the brute-force definition read straight from the JSON rows: a new pair
// relates to the old tuples of the rows whose new part equals its values; with no such row, to
// nothing ("none") or to everything ("any"). Checks both Relation::accepts and tabulate().
RC_GTEST_PROP(TableRuleProperty, EqualsTheRowsByBruteForce, ()) {
  const auto src = gen_features(*rc::gen::inRange<size_t>(2, 4));
  const auto dst = gen_features(*rc::gen::inRange<size_t>(2, 4));
  const Schema source = make_schema("src", "o", src, 1);
  const Schema target = make_schema("dst", "n", dst, 1);
  // One table rule over a random non-empty subset of the old features (listed in a random
  // order), an "any" rule for the rest.
  std::vector<size_t> order(src.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), std::mt19937(*rc::gen::arbitrary<uint32_t>()));
  const size_t n_old = *rc::gen::inRange<size_t>(1, src.size() + 1);
  const std::vector<size_t> olds(order.begin(), order.begin() + long(n_old));
  std::vector<size_t> news(dst.size());
  for (size_t i = 0; i < news.size(); ++i) news[i] = i;
  std::shuffle(news.begin(), news.end(), std::mt19937(*rc::gen::arbitrary<uint32_t>()));
  news.resize(*rc::gen::inRange<size_t>(0, dst.size() + 1));

  nlohmann::json rows = nlohmann::json::array();
  const size_t row_count = *rc::gen::inRange<size_t>(0, 12);
  for (size_t k = 0; k < row_count; ++k) {
    nlohmann::json row = nlohmann::json::array();
    for (size_t g : news) row.push_back(random_cell(dst[g]));
    for (size_t f : olds) row.push_back(random_cell(src[f]));
    if (std::find(rows.begin(), rows.end(), row) == rows.end()) rows.push_back(row);
  }
  const bool otherwise_any = *rc::gen::arbitrary<bool>();
  nlohmann::json table = {{"rows", rows}};
  table["new"] = nlohmann::json::array();
  for (size_t g : news) table["new"].push_back("n" + std::to_string(g));
  if (otherwise_any || *rc::gen::arbitrary<bool>())
    table["otherwise"] = otherwise_any ? "any" : "none";
  nlohmann::json old_names = nlohmann::json::array();
  for (size_t f : olds) old_names.push_back("o" + std::to_string(f));
  nlohmann::json rules = nlohmann::json::array({{{"old", old_names}, {"table", table}}});
  if (n_old < src.size()) {
    nlohmann::json rest = nlohmann::json::array();
    for (size_t i = n_old; i < order.size(); ++i) rest.push_back("o" + std::to_string(order[i]));
    rules.push_back({{"old", rest}, {"any", true}});
  }
  const nlohmann::json doc = {{"from", "src@1"}, {"to", "dst@1"}, {"rules", rules}};
  RC_LOG() << doc.dump() << "\n";
  const Relation rel = Relation::from_json(doc.dump(), "table.json", source, target);
  RC_ASSERT(rel.rule_kind(0) == Relation::RuleKind::kTable);

  // Every target digit combination x every old digit combination.
  std::vector<uint64_t> new_digits(dst.size(), 0);
  while (true) {
    bool any_row = false;
    for (const auto& row : rows) {
      bool match = true;
      for (size_t i = 0; i < news.size(); ++i) {
        match = match && row[i] == cell(dst[news[i]], new_digits[news[i]]);
      }
      any_row = any_row || match;
    }
    std::vector<uint64_t> old_digits(src.size(), 0);
    while (true) {
      bool expected = !any_row && otherwise_any;
      for (const auto& row : rows) {
        bool match = true;
        for (size_t i = 0; i < news.size(); ++i) {
          match = match && row[i] == cell(dst[news[i]], new_digits[news[i]]);
        }
        for (size_t i = 0; i < olds.size(); ++i) {
          match = match && row[news.size() + i] == cell(src[olds[i]], old_digits[olds[i]]);
        }
        expected = expected || match;
      }
      RC_ASSERT(rel.accepts(0, new_digits, old_digits) == expected);
      size_t i = 0;
      while (i < src.size() && ++old_digits[i] == uint64_t(src[i].size)) old_digits[i++] = 0;
      if (i == src.size()) break;
    }
    // The rows shown for this pair are exactly the matching ones.
    size_t matching = 0;
    for (size_t row : rel.table_rows_matching(0, new_digits)) {
      ++matching;
      for (size_t i = 0; i < news.size(); ++i) {
        RC_ASSERT(rows[row][i] == cell(dst[news[i]], new_digits[news[i]]));
      }
    }
    RC_ASSERT((matching > 0) == any_row);
    size_t i = 0;
    while (i < dst.size() && ++new_digits[i] == uint64_t(dst[i].size)) new_digits[i++] = 0;
    if (i == dst.size()) break;
  }
  const auto tab = detail::tabulate(rel, source, target, *rc::gen::inRange(0, 3));
  RC_ASSERT(difference_from_definition(rel, source, target, tab) == "");
}

TEST(TableRuleTest, ErrorsNameTheRuleAndTheRow) {
  const Schema source = Schema::from_json(
      R"({"name":"s","version":1,"state":[{"name":"a","type":"int","min":0,"max":3},)"
      R"({"name":"e","type":"enum","values":["X","Y"]}],)"
      R"("action":[{"name":"u","type":"enum","values":["L","R"]}]})",
      "s.json");
  const Schema target = Schema::from_json(
      R"({"name":"t","version":1,"state":[{"name":"p","type":"int","min":1,"max":4}],)"
      R"("action":[{"name":"v","type":"enum","values":["L","R"]}]})",
      "t.json");
  auto error_of = [&](const std::string& table) -> std::string {
    const std::string text = R"({"from":"s@1","to":"t@1","rules":[{"old":"u","same":"v"},)"
                             R"({"old":["e","a"],"doc":"learned","table":)" +
                             table + "}]}";
    try {
      Relation::from_json(text, "m.json", source, target);
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), Error::Kind::kInvalid);
      return e.what();
    }
    return "";
  };
  EXPECT_EQ(error_of(R"({"new":["p"],"rows":[[1,"X",0],[4,"Y",3]],"otherwise":"any"})"), "");
  EXPECT_THAT(error_of(R"({"new":["p"],"rows":[[1,"X",0],[4,"Y"]]})"),
              HasSubstr("m.json: $.rules[1].table.rows[1]: expected a list of 3 values (1 new, "
                        "then 2 old), got 2"));
  EXPECT_THAT(error_of(R"({"new":["p"],"rows":[[1,"X",0],[0,"Y",3]]})"),
              HasSubstr("$.rules[1].table.rows[1][0]: new.p = 0 is outside its domain 1..4"));
  EXPECT_THAT(error_of(R"({"new":["p"],"rows":[[1,"Z",0]]})"),
              HasSubstr("$.rules[1].table.rows[0][1]: old.e = \"Z\" is not one of its values"));
  EXPECT_THAT(error_of(R"({"new":["p"],"rows":[[1,"X",0],[2,"X",0],[1,"X",0]]})"),
              HasSubstr("$.rules[1].table.rows[2]: repeats rows[0]"));
  EXPECT_THAT(error_of(R"({"new":["q"],"rows":[]})"),
              HasSubstr("$.rules[1].table.new[0]: 'q' is not a feature of the target schema t@1"));
  EXPECT_THAT(error_of(R"({"new":["p","p"],"rows":[]})"),
              HasSubstr("$.rules[1].table.new[1]: target feature 'p' is listed twice"));
  EXPECT_THAT(error_of(R"({"new":["p"],"rows":[],"otherwise":"all"})"),
              HasSubstr("$.rules[1].table.otherwise: expected \"none\" or \"any\""));
  EXPECT_THAT(error_of(R"({"new":["p"],"rows":[["1","X",0]]})"),
              HasSubstr("$.rules[1].table.rows[0][0]: new.p: expected an integer"));
  EXPECT_THAT(error_of(R"({"new":["p"]})"), HasSubstr("$.rules[1].table: missing key \"rows\""));
  EXPECT_THAT(error_of(R"({"new":["p"],"rows":[],"extra":1})"),
              HasSubstr("$.rules[1].table: unknown key \"extra\""));
}

TEST(TableRuleTest, DocAndRowsAreExposed) {
  const Schema source = Schema::from_json(
      R"({"name":"s","version":1,"state":[{"name":"a","type":"int","min":0,"max":3}],)"
      R"("action":[{"name":"u","type":"enum","values":["L","R"]}]})",
      "s.json");
  const Schema target = Schema::from_json(
      R"({"name":"t","version":1,"state":[{"name":"p","type":"int","min":1,"max":4}],)"
      R"("action":[{"name":"v","type":"enum","values":["L","R"]}]})",
      "t.json");
  const Relation rel = Relation::from_json(
      R"({"from":"s@1","to":"t@1","rules":[{"old":"u","same":"v","doc":"same actuator"},)"
      R"({"old":"a","table":{"new":["p"],"rows":[[2,0],[3,1],[2,3]]}}]})",
      "m.json", source, target);
  EXPECT_EQ(rel.rule_doc(0), "same actuator");
  EXPECT_EQ(rel.rule_doc(1), "");
  EXPECT_EQ(rel.table_row_count(1), 3u);
  EXPECT_FALSE(rel.table_otherwise_any(1));
  const std::vector<uint64_t> p2 = {1, 0};  // p = 2, v = L
  EXPECT_EQ(rel.table_rows_matching(1, p2), (std::vector<size_t>{0, 2}));
  EXPECT_EQ(rel.table_row_text(1, 2), "p=2 -> a=3");
  EXPECT_TRUE(rel.table_rows_matching(1, std::vector<uint64_t>{0, 0}).empty());
  EXPECT_THROW(rel.table_row_count(0), Error);
}

}  // namespace
}  // namespace qmigrate
