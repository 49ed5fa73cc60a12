// The public transfer API: validates the inputs, tabulates each relation (relation module),
// runs the engine (transfer/engine.h) and explains single pairs with the same fusion and
// estimate functions (transfer/fusion.h).
#include "qmigrate/transfer.h"

#include <tbb/task_arena.h>

#include <algorithm>
#include <cassert>
#include <cmath>
#include <string>

#include "common/huge_pages.h"
#include "qmigrate/error.h"
#include "relation/value_sets.h"
#include "transfer/engine.h"
#include "transfer/fusion.h"
#include "transfer/transfer_stream.h"

namespace qmigrate {

namespace {

std::string source_label(size_t index, const Schema& schema) {
  return "source " + std::to_string(index + 1) + " (" + schema.id() + ")";
}

void validate_options(size_t sources, const TransferOptions& options) {
  if (sources == 0)
    throw Error(Error::Kind::kInvalid, "a migration needs at least one source table");
  if (!std::isfinite(options.default_value))
    throw Error(Error::Kind::kInvalid,
                "the default value for uncovered pairs must be a finite number");
  if (options.threads < 0)
    throw Error(Error::Kind::kInvalid, "the thread count must be 0 (all cores) or positive, not " +
                                           std::to_string(options.threads));
}

// The relation of source `index` maps its schema to the target.
void validate_relation(const Schema& target, size_t index, const Schema& schema,
                       const Relation& relation) {
  if (relation.from_id() != schema.id())
    throw Error(Error::Kind::kInvalid,
                "the relation " + relation.origin() + " maps from " + relation.from_id() +
                    ", but " + source_label(index, schema) + " has schema " + schema.id());
  if (relation.to_id() != target.id())
    throw Error(Error::Kind::kInvalid, "the relation " + relation.origin() + " maps to " +
                                           relation.to_id() + ", but the target schema is " +
                                           target.id());
}

void validate(const Schema& target, std::span<const TransferSource> sources,
              const TransferOptions& options) {
  validate_options(sources.size(), options);
  for (size_t i = 0; i < sources.size(); ++i) {
    const TransferSource& source = sources[i];
    assert(source.table != nullptr && source.relation != nullptr);
    validate_relation(target, i, source.table->schema, *source.relation);
    validate(*source.table, source_label(i, source.table->schema));
  }
}

// Sizes `v` to n zeros, first touched on the arena's threads. In 2 MiB pages the first touch of
// a 32 MiB array costs about 20 ms on the 2-core VM, against about 250 ms in 4 KiB pages.
template <class T>
void resize_fresh(std::vector<T>& v, size_t n, tbb::task_arena& arena) {
  arena.execute([&] { detail::resize_fresh(v, n); });
}

// The tabulated relations and layouts the engine borrows.
struct Prepared {
  detail::PairLayout target;
  std::vector<detail::PairLayout> layouts;
  std::vector<std::vector<detail::RuleValueSets>> rules;
  std::vector<detail::EngineSource> engine_sources;
};

Prepared prepare(const Schema& target, std::span<const TransferSource> sources,
                 const TransferOptions& options) {
  validate(target, sources, options);
  if (options.progress) options.progress("compute", 0.0);
  Prepared prepared;
  prepared.target = detail::PairLayout::of(target);
  for (const TransferSource& source : sources) {
    prepared.layouts.push_back(detail::PairLayout::of(source.table->schema));
    prepared.rules.push_back(detail::tabulate(*source.relation, source.table->schema, target,
                                              options.threads,
                                              /*solve_predicates=*/true, /*split_rules=*/true));
  }
  for (size_t i = 0; i < sources.size(); ++i)
    prepared.engine_sources.push_back(
        detail::EngineSource{prepared.rules[i], sources[i].table->q, &prepared.layouts[i]});
  return prepared;
}

}  // namespace

TransferResult transfer(const Schema& target, std::span<const TransferSource> sources,
                        const TransferOptions& options) {
  Prepared prepared = prepare(target, sources, options);
  TransferResult result{QTable{target, {}, {}, {}, {}, 0}, {}};
  QTable& table = result.table;
  const uint64_t pairs = target.pair_count();
  tbb::task_arena arena(options.threads > 0 ? options.threads : tbb::task_arena::automatic);
  resize_fresh(table.q, pairs, arena);
  const auto full = [&] {
    resize_fresh(table.lo, pairs, arena);
    resize_fresh(table.hi, pairs, arena);
    resize_fresh(table.sources, pairs, arena);
    return detail::EngineOutput{
        table.q.data(), table.lo.data(), table.hi.data(), table.sources.data(), 0, {}};
  };
  if (!options.exact_only) {
    result.stats = detail::run_engine(prepared.target, prepared.engine_sources, options, full());
    return result;
  }
  bool exact = false;
  result.stats = detail::run_engine(
      prepared.target, prepared.engine_sources, options,
      detail::EngineOutput{table.q.data(), nullptr, nullptr, nullptr, 0, full}, {}, &exact);
  if (exact) table.exact_sources = static_cast<uint32_t>(sources.size());
  return result;
}

namespace detail {

struct TransferStream::Impl {
  Prepared prepared;
  std::unique_ptr<EngineStream> engine;
};

TransferStream::TransferStream(const Schema& target, std::span<const TransferSource> sources,
                               const TransferOptions& options)
    : impl_(std::make_unique<Impl>()) {
  TransferOptions quiet = options;
  quiet.progress = nullptr;
  impl_->prepared = prepare(target, sources, quiet);
  impl_->engine =
      std::make_unique<EngineStream>(impl_->prepared.target, impl_->prepared.engine_sources, quiet);
}

TransferStream::~TransferStream() = default;

uint32_t TransferStream::fill(uint64_t first, std::span<double> q, std::span<double> lo,
                              std::span<double> hi, std::span<uint32_t> sources) {
  assert(lo.size() == q.size() && hi.size() == q.size() && sources.size() == q.size());
  const auto full = [&] {
    return EngineOutput{q.data(), lo.data(), hi.data(), sources.data(), 0, {}};
  };
  return impl_->engine->fill(first, q.size(),
                             EngineOutput{q.data(), nullptr, nullptr, nullptr, 0, full});
}

TransferStats TransferStream::stats() const { return impl_->engine->stats(); }

}  // namespace detail

TransferStats transfer_stats(const Schema& target, std::span<const TransferSource> sources,
                             const TransferOptions& options) {
  Prepared prepared = prepare(target, sources, options);
  return detail::run_engine(prepared.target, prepared.engine_sources, options,
                            detail::EngineOutput{});
}

PairExplanation explain(const Schema& target, std::span<const TransferSource> sources,
                        uint64_t pair, const TransferOptions& options) {
  validate(target, sources, options);
  std::vector<ExplainSource> readers;
  for (const TransferSource& source : sources) {
    const std::vector<double>& q = source.table->q;
    readers.push_back({&source.table->schema, source.relation, [&q](std::span<const uint64_t> at) {
                         std::vector<double> values;
                         values.reserve(at.size());
                         for (uint64_t index : at) values.push_back(q[index]);
                         return values;
                       }});
  }
  return explain(target, readers, pair, options);
}

PairExplanation explain(const Schema& target, std::span<const ExplainSource> sources, uint64_t pair,
                        const TransferOptions& options) {
  validate_options(sources.size(), options);
  for (size_t i = 0; i < sources.size(); ++i) {
    assert(sources[i].schema != nullptr && sources[i].relation != nullptr && sources[i].values);
    validate_relation(target, i, *sources[i].schema, *sources[i].relation);
  }
  if (pair >= target.pair_count())
    throw Error(Error::Kind::kInvalid, "pair " + std::to_string(pair) + " is outside the " +
                                           std::to_string(target.pair_count()) + " pairs of " +
                                           target.id());
  PairExplanation explanation;
  explanation.pair = pair;
  std::vector<uint64_t> new_digits(target.features().size());
  target.decode_pair(pair, new_digits);

  std::vector<detail::SourceInterval> intervals;
  std::vector<double> all_values;
  for (size_t i = 0; i < sources.size(); ++i) {
    const ExplainSource& source = sources[i];
    const Relation& relation = *source.relation;
    const Schema& schema = *source.schema;
    // Each rule's value set by the definition (Relation::accepts), as source pair-index offsets.
    std::vector<std::vector<uint64_t>> sets(relation.rule_count());
    std::vector<uint64_t> old_digits(schema.features().size(), 0);
    for (size_t r = 0; r < relation.rule_count(); ++r) {
      const std::vector<size_t>& features = relation.rule_old_features(r);
      for (size_t f : features) old_digits[f] = 0;
      for (bool done = false; !done;) {
        if (relation.accepts(r, new_digits, old_digits)) {
          uint64_t offset = 0;
          for (size_t f : features) offset += old_digits[f] * schema.pair_stride(f);
          sets[r].push_back(offset);
        }
        // Odometer over the rule's old features, the last fastest.
        for (size_t k = features.size();;) {
          if (k == 0) {
            done = true;
            break;
          }
          const size_t f = features[--k];
          if (++old_digits[f] < schema.features()[f].size()) break;
          old_digits[f] = 0;
        }
      }
    }
    SourceExplanation& out = explanation.sources.emplace_back();
    // The image: the Cartesian product of the sets (docs/reference.md, "Relations").
    std::vector<uint64_t> image{0};
    for (const auto& set : sets) {
      std::vector<uint64_t> next;
      next.reserve(image.size() * set.size());
      for (uint64_t base : image)
        for (uint64_t offset : set) next.push_back(base + offset);
      image = std::move(next);
    }
    std::sort(image.begin(), image.end());
    out.image = image;
    if (!image.empty()) out.values = source.values(out.image);
    if (out.values.size() != image.size())
      throw Error(Error::Kind::kInvalid, source_label(i, schema) + ": " +
                                             std::to_string(out.values.size()) + " values for " +
                                             std::to_string(image.size()) + " pairs");
    detail::SourceInterval interval;
    if (!out.values.empty()) {
      out.covers = true;
      interval.lo = interval.hi = out.values[0];
      for (double v : out.values) {
        interval.lo = detail::total_min(interval.lo, v);
        interval.hi = detail::total_max(interval.hi, v);
      }
      out.lo = interval.lo;
      out.hi = interval.hi;
      all_values.insert(all_values.end(), out.values.begin(), out.values.end());
    }
    intervals.push_back(interval);
  }

  const detail::FusedInterval fused = detail::fuse(intervals, options.fuse, options.on_conflict);
  explanation.covering = fused.sources;
  explanation.conflict = fused.conflict;
  explanation.lo = fused.lo;
  explanation.hi = fused.hi;
  if (fused.sources == 0) {
    explanation.q = options.default_value;
  } else if (detail::estimate_from_interval_only(options.estimate)) {
    explanation.q = detail::estimate_from_interval(options.estimate, fused.lo, fused.hi);
  } else {
    explanation.q = detail::estimate_from_values(options.estimate, all_values, fused.lo, fused.hi);
  }
  return explanation;
}

}  // namespace qmigrate
