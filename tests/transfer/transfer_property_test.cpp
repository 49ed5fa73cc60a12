// transfer(), transfer_stats() and explain() through the public API on random schemas and
// relations (JSON text), against the brute-force definition: for every target pair and every
// source pair, every rule asked with Relation::accepts().
#include <gtest/gtest.h>
#include <rapidcheck/gtest.h>

#include <algorithm>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "common/random_schema.h"
#include "qmigrate/error.h"
#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "qmigrate/transfer.h"
#include "reference.h"

namespace qmigrate {
namespace {

using test::full_range;
using testing_common::gen_features;
using testing_common::random_relation_json;
using testing_common::schema_json;

rc::Gen<double> gen_q_value() {
  return rc::gen::oneOf(
      rc::gen::element(0.0, -0.0, 1.0, -1.0, 2.5, -3.75),
      rc::gen::map(full_range(-64, 64), [](int v) { return v / 4.0; }),
      rc::gen::map(full_range(-1000000, 1000000), [](int v) { return v * 1.0000001234567; }),
      rc::gen::element(1.5e308, -1.7976931348623157e308));
}

struct Case {
  Schema target;
  std::vector<QTable> tables;
  std::vector<Relation> relations;
  std::vector<std::string> texts;
  std::vector<TransferSource> sources() const {
    std::vector<TransferSource> out;
    for (size_t i = 0; i < tables.size(); ++i)
      out.push_back(TransferSource{&tables[i], &relations[i]});
    return out;
  }
};

Case gen_case(int min_sources, int max_sources, bool narrow) {
  const size_t target_state = *full_range<size_t>(1, 4);
  const auto new_features = gen_features(target_state + *full_range<size_t>(1, 3));
  Case c{Schema::from_json(schema_json("dst", "n", new_features, target_state), "dst.json"),
         {},
         {},
         {}};
  const int source_count = *full_range(min_sources, max_sources + 1);
  c.tables.reserve(size_t(source_count));
  for (int s = 0; s < source_count; ++s) {
    // Narrow sources have the target's features (so "same" rules match them), wide ones their own.
    const size_t state = narrow ? target_state : *full_range<size_t>(1, 4);
    const auto old_features =
        narrow ? new_features : gen_features(state + *full_range<size_t>(1, 3));
    const std::string name = "src" + std::to_string(s);
    Schema schema = Schema::from_json(schema_json(name, "o", old_features, state), name + ".json");
    const std::string text =
        random_relation_json(name + "@1", "dst@1", old_features, new_features, 2, narrow);
    RC_LOG() << text << "\n";
    c.relations.push_back(Relation::from_json(text, name + "-to-dst.json", schema, c.target));
    QTable table{schema,
                 *rc::gen::container<std::vector<double>>(schema.pair_count(), gen_q_value()),
                 {},
                 {},
                 {}};
    c.tables.push_back(std::move(table));
    c.texts.push_back(text);
  }
  return c;
}

// images[s][t] by the definition. Returns false when a predicate fails while evaluating.
bool brute_force_images(const Case& c, std::vector<std::vector<std::vector<uint64_t>>>& images) {
  images.assign(c.tables.size(), {});
  std::vector<uint64_t> new_digits(c.target.features().size());
  for (size_t s = 0; s < c.tables.size(); ++s) {
    const Schema& schema = c.tables[s].schema;
    std::vector<uint64_t> old_digits(schema.features().size());
    images[s].resize(c.target.pair_count());
    for (uint64_t t = 0; t < c.target.pair_count(); ++t) {
      c.target.decode_pair(t, new_digits);
      for (uint64_t j = 0; j < schema.pair_count(); ++j) {
        schema.decode_pair(j, old_digits);
        bool accepted = true;
        try {
          for (size_t r = 0; r < c.relations[s].rule_count(); ++r)
            accepted = c.relations[s].accepts(r, new_digits, old_digits) && accepted;
        } catch (const Error& e) {
          RC_ASSERT(e.kind() == Error::Kind::kEvaluation);
          return false;
        }
        if (accepted) images[s][t].push_back(j);
      }
    }
  }
  return true;
}

void check_against_brute_force(const Case& c) {
  const auto sources = c.sources();
  std::vector<std::vector<std::vector<uint64_t>>> images;
  if (!brute_force_images(c, images)) {
    // A predicate fails for some pair: the migration must fail with an evaluation error too.
    try {
      (void)transfer(c.target, sources, TransferOptions{});
      RC_FAIL("transfer() did not report the evaluation error");
    } catch (const Error& e) {
      RC_ASSERT(e.kind() == Error::Kind::kEvaluation);
    }
    RC_TAG("evaluation error");
    return;
  }
  std::vector<std::vector<double>> values;
  for (const auto& table : c.tables) values.push_back(table.q);
  RC_CLASSIFY(c.tables.size() > 1, "several sources");
  RC_CLASSIFY(c.target.pair_count() >= 16, "16+ target pairs");
  {
    const test::RefResult r =
        test::reference_transfer(images, values, c.target.pair_count(), TransferOptions{});
    RC_CLASSIFY(r.stats.conflicts > 0, "conflicts");
    RC_CLASSIFY(r.stats.covered < r.stats.pairs, "uncovered pairs");
    RC_CLASSIFY(r.stats.covered > 0, "covered pairs");
  }
  const double default_value = *rc::gen::element(0.0, -0.0, -7.5, 42.0);
  const uint64_t probe = *full_range<uint64_t>(0, c.target.pair_count());
  for (TransferOptions options : test::all_option_combinations(default_value)) {
    const test::RefResult want =
        test::reference_transfer(images, values, c.target.pair_count(), options);
    for (int threads : {1, 2}) {
      options.threads = threads;
      const TransferResult got = transfer(c.target, sources, options);
      RC_ASSERT(got.table.schema == c.target);
      RC_ASSERT(test::first_difference(got.table.q, want.q) == -1);
      RC_ASSERT(test::first_difference(got.table.lo, want.lo) == -1);
      RC_ASSERT(test::first_difference(got.table.hi, want.hi) == -1);
      RC_ASSERT(got.table.sources == want.sources);
      RC_ASSERT(got.stats.pairs == want.stats.pairs);
      RC_ASSERT(got.stats.covered == want.stats.covered);
      RC_ASSERT(got.stats.conflicts == want.stats.conflicts);
      RC_ASSERT(got.stats.covered_by_source == want.stats.covered_by_source);
      RC_ASSERT(test::same_bits(got.stats.uncertainty_mean, want.stats.uncertainty_mean));
      RC_ASSERT(test::same_bits(got.stats.uncertainty_max, want.stats.uncertainty_max));
      for (size_t t = 0; t < got.table.q.size(); ++t)
        if (got.table.sources[t] > 0)
          RC_ASSERT(got.table.lo[t] <= got.table.q[t] && got.table.q[t] <= got.table.hi[t]);
      // The compact form when exact: the same table once expanded, compact only when exact.
      TransferOptions compact_options = options;
      compact_options.exact_only = true;
      TransferResult compact = transfer(c.target, sources, compact_options);
      RC_ASSERT(!compact.table.compact() || test::is_exact(want, c.tables.size()));
      RC_CLASSIFY(compact.table.compact(), "compact");
      if (compact.table.compact()) {
        RC_ASSERT(compact.table.lo.empty() && compact.table.sources.empty());
        for (size_t t = 0; t < want.q.size(); ++t) {
          RC_ASSERT(test::same_bits(compact.table.lo_at(t), want.lo[t]));
          RC_ASSERT(compact.table.sources_at(t) == want.sources[t]);
        }
      }
      expand(compact.table);
      RC_ASSERT(!compact.table.compact());
      RC_ASSERT(test::first_difference(compact.table.q, want.q) == -1);
      RC_ASSERT(test::first_difference(compact.table.lo, want.lo) == -1);
      RC_ASSERT(test::first_difference(compact.table.hi, want.hi) == -1);
      RC_ASSERT(compact.table.sources == want.sources);
      RC_ASSERT(compact.stats.covered == want.stats.covered);
      RC_ASSERT(compact.stats.covered_by_source == want.stats.covered_by_source);
    }
    const TransferStats stats = transfer_stats(c.target, sources, options);
    RC_ASSERT(stats.covered == want.stats.covered);
    RC_ASSERT(stats.conflicts == want.stats.conflicts);
    RC_ASSERT(test::same_bits(stats.uncertainty_mean, want.stats.uncertainty_mean));

    const PairExplanation e = explain(c.target, sources, probe, options);
    RC_ASSERT(e.pair == probe);
    RC_ASSERT(e.sources.size() == c.tables.size());
    for (size_t s = 0; s < c.tables.size(); ++s) {
      RC_ASSERT(e.sources[s].image == images[s][probe]);
      RC_ASSERT(e.sources[s].covers == !images[s][probe].empty());
      for (size_t k = 0; k < e.sources[s].image.size(); ++k)
        RC_ASSERT(test::same_bits(e.sources[s].values[k], c.tables[s].q[e.sources[s].image[k]]));
    }
    RC_ASSERT(e.covering == want.sources[probe]);
    RC_ASSERT(test::same_bits(e.q, want.q[probe]));
    RC_ASSERT(test::same_bits(e.lo, want.lo[probe]));
    RC_ASSERT(test::same_bits(e.hi, want.hi[probe]));
  }
}

RC_GTEST_PROP(Transfer, EqualsBruteForceOnRandomRelations, ()) {
  check_against_brute_force(gen_case(1, 3, false));
}

// Several sources with small images: conflicts are frequent.
RC_GTEST_PROP(Transfer, EqualsBruteForceWithSeveralNarrowSources, ()) {
  check_against_brute_force(gen_case(2, 3, true));
}

// The identity relation ("same" for every feature) reproduces the table bit for bit.
RC_GTEST_PROP(Transfer, IdentityRelationReproducesTheTable, ()) {
  const size_t state = *full_range<size_t>(1, 4);
  const auto features = gen_features(state + *full_range<size_t>(1, 3));
  const Schema source = Schema::from_json(schema_json("src", "o", features, state), "src.json");
  const Schema target = Schema::from_json(schema_json("dst", "o", features, state), "dst.json");
  nlohmann::json rules = nlohmann::json::array();
  for (size_t f = 0; f < features.size(); ++f)
    rules.push_back({{"old", "o" + std::to_string(f)}, {"same", "o" + std::to_string(f)}});
  const Relation relation = Relation::from_json(
      nlohmann::json{{"from", "src@1"}, {"to", "dst@1"}, {"rules", rules}}.dump(), "identity.json",
      source, target);
  const QTable table{source,
                     *rc::gen::container<std::vector<double>>(source.pair_count(), gen_q_value()),
                     {},
                     {},
                     {}};
  const TransferSource sources[] = {{&table, &relation}};
  for (const TransferOptions& options : test::all_option_combinations(3.0)) {
    const TransferResult got = transfer(target, sources, options);
    RC_ASSERT(test::first_difference(got.table.q, table.q) == -1);
    RC_ASSERT(test::first_difference(got.table.lo, table.q) == -1);
    RC_ASSERT(test::first_difference(got.table.hi, table.q) == -1);
    RC_ASSERT(std::all_of(got.table.sources.begin(), got.table.sources.end(),
                          [](uint32_t n) { return n == 1; }));
    RC_ASSERT(got.stats.covered == source.pair_count());
    RC_ASSERT(got.stats.uncertainty_max == 0.0);
    TransferOptions compact_options = options;
    compact_options.exact_only = true;
    const TransferResult compact = transfer(target, sources, compact_options);
    RC_ASSERT(compact.table.compact() && compact.table.exact_sources == 1);
    RC_ASSERT(test::first_difference(compact.table.q, table.q) == -1);
  }
}

}  // namespace
}  // namespace qmigrate
