// The public API on the bundled crossroad migration (4,194,304 target pairs) and its errors.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <random>
#include <span>
#include <string>
#include <vector>

#include "qmigrate/error.h"
#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "qmigrate/transfer.h"
#include "reference.h"

namespace qmigrate {
namespace {

using ::testing::HasSubstr;

const std::string kRoot = QMIGRATE_SOURCE_DIR;

struct Crossroad {
  Schema old_schema = Schema::load_file(kRoot + "/schemas/crossroad-1.json");
  Schema new_schema = Schema::load_file(kRoot + "/schemas/crossroad-2.json");
  Relation relation =
      Relation::load_file(kRoot + "/migrations/crossroad-1-to-2.json", old_schema, new_schema);
  QTable table{old_schema, {}, {}, {}, {}};

  Crossroad() {
    std::mt19937_64 rng(7);
    std::uniform_int_distribution<int> q(-40, 40);  // quarters: many ties, both signs
    for (uint64_t i = 0; i < old_schema.pair_count(); ++i) table.q.push_back(q(rng) / 4.0);
    table.q[5] = -0.0;
  }
};

const Crossroad& crossroad() {
  static const Crossroad c;
  return c;
}

// The image of one target pair by the definition: every source pair, every rule.
std::vector<uint64_t> brute_force_image(const Crossroad& c, uint64_t pair) {
  std::vector<uint64_t> new_digits(c.new_schema.features().size()),
      old_digits(c.old_schema.features().size());
  c.new_schema.decode_pair(pair, new_digits);
  std::vector<uint64_t> image;
  for (uint64_t j = 0; j < c.old_schema.pair_count(); ++j) {
    c.old_schema.decode_pair(j, old_digits);
    bool accepted = true;
    for (size_t r = 0; r < c.relation.rule_count(); ++r)
      accepted = accepted && c.relation.accepts(r, new_digits, old_digits);
    if (accepted) image.push_back(j);
  }
  return image;
}

TEST(CrossroadMigration, EqualsBruteForceOnSampledPairs) {
  const Crossroad& c = crossroad();
  const TransferSource sources[] = {{&c.table, &c.relation}};
  for (Estimate estimate : {Estimate::kMidrange, Estimate::kMean}) {
    TransferOptions options;
    options.estimate = estimate;
    const TransferResult result = transfer(c.new_schema, sources, options);
    ASSERT_EQ(result.table.q.size(), c.new_schema.pair_count());
    EXPECT_EQ(result.stats.pairs, 4194304u);
    EXPECT_EQ(result.stats.covered, 4194304u);  // every camera reading has a distance reading
    EXPECT_EQ(result.stats.conflicts, 0u);
    EXPECT_EQ(result.stats.covered_by_source, std::vector<uint64_t>{4194304u});

    std::mt19937_64 rng(11);
    std::vector<uint64_t> probes{0, c.new_schema.pair_count() - 1};
    for (int i = 0; i < 400; ++i) probes.push_back(rng() % c.new_schema.pair_count());
    for (uint64_t pair : probes) {
      const auto image = brute_force_image(c, pair);
      ASSERT_FALSE(image.empty());
      std::vector<std::vector<std::vector<uint64_t>>> images{{image}};
      const auto want = test::reference_transfer(images, {c.table.q}, 1, options);
      EXPECT_TRUE(test::same_bits(result.table.q[pair], want.q[0]))
          << c.new_schema.format_pair(pair);
      EXPECT_TRUE(test::same_bits(result.table.lo[pair], want.lo[0]))
          << c.new_schema.format_pair(pair);
      EXPECT_TRUE(test::same_bits(result.table.hi[pair], want.hi[0]))
          << c.new_schema.format_pair(pair);
      EXPECT_EQ(result.table.sources[pair], 1u);
    }
  }
}

TEST(CrossroadMigration, ExplainsOnePair) {
  const Crossroad& c = crossroad();
  const TransferSource sources[] = {{&c.table, &c.relation}};
  const auto digits =
      c.new_schema.parse_assignment("occ_v=3,occ_h=0,green=V,act=N", true, "--pair");
  const uint64_t pair = c.new_schema.encode_pair(digits);
  const PairExplanation e = explain(c.new_schema, sources, pair, TransferOptions{});
  ASSERT_EQ(e.sources.size(), 1u);
  // dist_v = lowest_bit(3 & 31) = 1, dist_h = 0, green = V; "no action" keeps N or GV.
  ASSERT_EQ(e.sources[0].image.size(), 2u);
  EXPECT_EQ(c.old_schema.format_pair(e.sources[0].image[0]), "dist_v=1,dist_h=0,green=V,cmd=GV");
  EXPECT_EQ(c.old_schema.format_pair(e.sources[0].image[1]), "dist_v=1,dist_h=0,green=V,cmd=N");
  const double a = c.table.q[e.sources[0].image[0]], b = c.table.q[e.sources[0].image[1]];
  EXPECT_EQ(e.lo, std::min(a, b));
  EXPECT_EQ(e.hi, std::max(a, b));
  EXPECT_EQ(e.q, (a + b) / 2);
  EXPECT_EQ(e.covering, 1u);
  EXPECT_FALSE(e.conflict);
  const TransferResult result = transfer(c.new_schema, sources, TransferOptions{});
  EXPECT_TRUE(test::same_bits(result.table.q[pair], e.q));
}

// A source read on demand (ExplainSource) gives the same explanation, and is asked once, for
// exactly its image.
TEST(CrossroadMigration, ExplainsOnePairFromValuesReadOnDemand) {
  const Crossroad& c = crossroad();
  const TransferSource in_memory[] = {{&c.table, &c.relation}};
  std::vector<std::vector<uint64_t>> asked;
  const auto reader = [&](std::span<const uint64_t> pairs) {
    asked.emplace_back(pairs.begin(), pairs.end());
    std::vector<double> values;
    for (uint64_t p : pairs) values.push_back(c.table.q[p]);
    return values;
  };
  const ExplainSource on_demand[] = {{&c.old_schema, &c.relation, reader}};
  for (const char* text : {"occ_v=3,occ_h=0,green=V,act=N", "occ_v=0,occ_h=31,green=H,act=C"}) {
    const uint64_t pair =
        c.new_schema.encode_pair(c.new_schema.parse_assignment(text, true, "--pair"));
    asked.clear();
    const PairExplanation a = explain(c.new_schema, in_memory, pair, TransferOptions{});
    const PairExplanation b = explain(c.new_schema, on_demand, pair, TransferOptions{});
    ASSERT_EQ(asked.size(), 1u) << text;
    EXPECT_EQ(asked[0], b.sources[0].image) << text;
    EXPECT_EQ(a.sources[0].image, b.sources[0].image) << text;
    EXPECT_EQ(a.sources[0].values, b.sources[0].values) << text;
    EXPECT_TRUE(test::same_bits(a.lo, b.lo) && test::same_bits(a.hi, b.hi) &&
                test::same_bits(a.q, b.q))
        << text;
  }
  // A reader that answers with another number of values is refused.
  const ExplainSource short_reader[] = {{&c.old_schema, &c.relation, [](std::span<const uint64_t>) {
                                           return std::vector<double>{};
                                         }}};
  const uint64_t pair = c.new_schema.encode_pair(
      c.new_schema.parse_assignment("occ_v=3,occ_h=0,green=V,act=N", true, "--pair"));
  try {
    (void)explain(c.new_schema, short_reader, pair, TransferOptions{});
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), Error::Kind::kInvalid);
    EXPECT_THAT(e.what(), HasSubstr("0 values for 2 pairs"));
  }
}

TEST(CrossroadMigration, StatisticsEqualTheFullRun) {
  const Crossroad& c = crossroad();
  const TransferSource sources[] = {{&c.table, &c.relation}, {&c.table, &c.relation}};
  TransferOptions options;
  options.threads = 1;
  const TransferResult full = transfer(c.new_schema, sources, options);
  options.threads = 2;
  const TransferStats stats = transfer_stats(c.new_schema, sources, options);
  EXPECT_EQ(stats.covered, full.stats.covered);
  EXPECT_EQ(stats.conflicts, 0u);
  EXPECT_TRUE(test::same_bits(stats.uncertainty_mean, full.stats.uncertainty_mean));
  EXPECT_EQ(stats.uncertainty_max, full.stats.uncertainty_max);
  EXPECT_EQ(stats.covered_by_source, (std::vector<uint64_t>{4194304u, 4194304u}));
}

template <class F>
Error error_of(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e;
  }
  ADD_FAILURE() << "no Error thrown";
  return Error(Error::Kind::kIo, "");
}

// A refinement written as one joint rule (the engine takes its parts) and as separate rules:
// the same table bit for bit, under every option.
TEST(JointRule, MigratesAsItsSeparateRules) {
  const Schema old_schema = Schema::from_json(R"({"name": "o", "version": 1,
      "state": [{"name": "a", "type": "int", "min": 0, "max": 15},
                {"name": "b", "type": "int", "min": -3, "max": 40}],
      "action": [{"name": "c", "type": "int", "min": 0, "max": 2}]})",
                                              "o.json");
  const Schema new_schema = Schema::from_json(R"({"name": "n", "version": 1,
      "state": [{"name": "a2", "type": "int", "min": 0, "max": 37},
                {"name": "b", "type": "int", "min": 0, "max": 45},
                {"name": "x", "type": "int", "min": 0, "max": 1}],
      "action": [{"name": "c", "type": "int", "min": 0, "max": 2}]})",
                                              "n.json");
  const auto relation = [&](const std::string& rules) {
    return Relation::from_json(R"({"from": "o@1", "to": "n@1", "rules": )" + rules + "}", "r.json",
                               old_schema, new_schema);
  };
  const Relation joint = relation(R"([{"old": ["a", "b"],
      "where": "old.a == new.a2 / 2 && old.b >= new.b - 1 && old.b <= new.b + new.x"},
      {"old": "c", "same": "c"}])");
  const Relation separate = relation(R"([{"old": "a", "where": "old.a == new.a2 / 2"},
      {"old": "b", "where": "old.b >= new.b - 1 && old.b <= new.b + new.x"},
      {"old": "c", "same": "c"}])");
  QTable table{old_schema, {}, {}, {}, {}};
  std::mt19937_64 rng(11);
  std::uniform_int_distribution<int> q(-40, 40);
  for (uint64_t i = 0; i < old_schema.pair_count(); ++i) table.q.push_back(q(rng) / 4.0);
  for (const TransferOptions& options : test::all_option_combinations(0.0)) {
    const TransferSource a{&table, &joint}, b{&table, &separate};
    const TransferResult got = transfer(new_schema, std::span(&a, 1), options);
    const TransferResult want = transfer(new_schema, std::span(&b, 1), options);
    ASSERT_EQ(got.table.q.size(), want.table.q.size());
    for (uint64_t t = 0; t < want.table.q.size(); ++t) {
      ASSERT_TRUE(test::same_bits(got.table.q[t], want.table.q[t])) << t;
      ASSERT_TRUE(test::same_bits(got.table.lo[t], want.table.lo[t])) << t;
      ASSERT_TRUE(test::same_bits(got.table.hi[t], want.table.hi[t])) << t;
      ASSERT_EQ(got.table.sources[t], want.table.sources[t]) << t;
    }
    EXPECT_EQ(got.stats.covered, want.stats.covered);
  }
}

TEST(TransferErrors, RefusesMismatchedOrBadInput) {
  const Crossroad& c = crossroad();
  const TransferSource good[] = {{&c.table, &c.relation}};

  Error e = error_of(
      [&] { (void)transfer(c.new_schema, std::span<const TransferSource>{}, TransferOptions{}); });
  EXPECT_EQ(e.kind(), Error::Kind::kInvalid);
  EXPECT_THAT(e.what(), HasSubstr("at least one source"));

  // The relation maps to crossroad@2, not crossroad@1.
  e = error_of([&] { (void)transfer(c.old_schema, good, TransferOptions{}); });
  EXPECT_EQ(e.kind(), Error::Kind::kInvalid);
  EXPECT_THAT(e.what(), HasSubstr("maps to crossroad@2, but the target schema is crossroad@1"));

  // A table of another schema than the relation's `from`.
  const QTable other{c.new_schema, {}, {}, {}, {}};
  const TransferSource mismatched[] = {{&other, &c.relation}};
  e = error_of([&] { (void)transfer(c.new_schema, mismatched, TransferOptions{}); });
  EXPECT_EQ(e.kind(), Error::Kind::kInvalid);
  EXPECT_THAT(
      e.what(),
      HasSubstr("maps from crossroad@1, but source 1 (crossroad@2) has schema crossroad@2"));
  EXPECT_THAT(e.what(), HasSubstr("crossroad-1-to-2.json"));

  QTable short_table = c.table;
  short_table.q.pop_back();
  const TransferSource truncated[] = {{&short_table, &c.relation}};
  e = error_of([&] { (void)transfer_stats(c.new_schema, truncated, TransferOptions{}); });
  EXPECT_EQ(e.kind(), Error::Kind::kInvalid);
  EXPECT_THAT(e.what(), HasSubstr("holds 215 Q-values, but its schema has 216 pairs"));

  TransferOptions options;
  options.default_value = std::numeric_limits<double>::quiet_NaN();
  e = error_of([&] { (void)transfer(c.new_schema, good, options); });
  EXPECT_THAT(e.what(), HasSubstr("default value"));
  options.default_value = 0;
  options.threads = -1;
  e = error_of([&] { (void)transfer(c.new_schema, good, options); });
  EXPECT_THAT(e.what(), HasSubstr("thread count"));

  e = error_of(
      [&] { (void)explain(c.new_schema, good, c.new_schema.pair_count(), TransferOptions{}); });
  EXPECT_EQ(e.kind(), Error::Kind::kInvalid);
  EXPECT_THAT(e.what(), HasSubstr("outside the 4194304 pairs of crossroad@2"));
}

TEST(TransferErrors, ReportsPredicateEvaluationErrors) {
  const Crossroad& c = crossroad();
  const std::string text = R"json({"from": "crossroad@1", "to": "crossroad@2", "rules": [
    {"old": "green", "same": "green"},
    {"old": "dist_v", "where": "old.dist_v == 6 / (new.occ_v - 1)"},
    {"old": "dist_h", "any": true},
    {"old": "cmd", "any": true}]})json";
  const Relation relation = Relation::from_json(text, "divides.json", c.old_schema, c.new_schema);
  const TransferSource sources[] = {{&c.table, &relation}};
  const Error e = error_of([&] { (void)transfer(c.new_schema, sources, TransferOptions{}); });
  EXPECT_EQ(e.kind(), Error::Kind::kEvaluation);
  EXPECT_THAT(e.what(), HasSubstr("divides.json"));
}

}  // namespace
}  // namespace qmigrate
