// The transfer engine on the bundled crossroad@1 -> crossroad@2 migration (4,194,304 target
// pairs), with a seeded random source table. Reports the tabulation of the relation and the
// compute pass separately (the target: compute < 0.3 s on a 2-core machine, docs/performance.md).
//
//   ninja -C build bench/transfer_bench && build/bench/transfer_bench --benchmark_min_time=1
#include <benchmark/benchmark.h>

#include <random>
#include <string>

#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "qmigrate/transfer.h"
#include "relation/value_sets.h"
#include "transfer/engine.h"

namespace {

using namespace qmigrate;

struct Crossroad {
  Schema old_schema =
      Schema::load_file(std::string(QMIGRATE_SOURCE_DIR) + "/schemas/crossroad-1.json");
  Schema new_schema =
      Schema::load_file(std::string(QMIGRATE_SOURCE_DIR) + "/schemas/crossroad-2.json");
  Relation relation =
      Relation::load_file(std::string(QMIGRATE_SOURCE_DIR) + "/migrations/crossroad-1-to-2.json",
                          old_schema, new_schema);
  QTable table = make_table(old_schema);

  static QTable make_table(const Schema& schema) {
    std::mt19937_64 rng(20240607);
    std::uniform_real_distribution<double> q(-10.0, 10.0);
    QTable t{schema, {}, {}, {}, {}};
    for (uint64_t i = 0; i < schema.pair_count(); ++i) t.q.push_back(q(rng));
    return t;
  }
};

const Crossroad& crossroad() {
  static const Crossroad c;
  return c;
}

TransferOptions options_for(const benchmark::State& state) {
  TransferOptions options;
  options.threads = int(state.range(0));
  options.estimate = Estimate(state.range(1));
  return options;
}

void set_label(benchmark::State& state) {
  state.SetLabel(std::string(to_string(Estimate(state.range(1)))) + ", threads=" +
                 (state.range(0) == 0 ? std::string("all") : std::to_string(state.range(0))));
  state.counters["pairs"] = double(crossroad().new_schema.pair_count());
}

// The relation's value sets (relation module), once per migration.
void BM_Tabulate(benchmark::State& state) {
  const Crossroad& c = crossroad();
  for (auto _ : state) {
    auto sets = detail::tabulate(c.relation, c.old_schema, c.new_schema, int(state.range(0)));
    benchmark::DoNotOptimize(sets);
  }
  state.SetLabel(state.range(0) == 0 ? "threads=all" : "threads=" + std::to_string(state.range(0)));
}
BENCHMARK(BM_Tabulate)->Arg(1)->Arg(0)->Unit(benchmark::kMillisecond)->UseRealTime();

// The compute pass alone, into preallocated arrays (tabulation done before).
void BM_Compute(benchmark::State& state) {
  const Crossroad& c = crossroad();
  const auto sets = detail::tabulate(c.relation, c.old_schema, c.new_schema, 0);
  const detail::PairLayout target = detail::PairLayout::of(c.new_schema);
  const detail::PairLayout source = detail::PairLayout::of(c.old_schema);
  const detail::EngineSource sources[] = {{sets, c.table.q, &source}};
  const uint64_t n = c.new_schema.pair_count();
  std::vector<double> q(n), lo(n), hi(n);
  std::vector<uint32_t> covering(n);
  const TransferOptions options = options_for(state);
  for (auto _ : state) {
    auto stats =
        detail::run_engine(target, sources, options,
                           detail::EngineOutput{q.data(), lo.data(), hi.data(), covering.data()});
    benchmark::DoNotOptimize(stats);
    benchmark::ClobberMemory();
  }
  set_label(state);
}
BENCHMARK(BM_Compute)
    ->Args({1, int(Estimate::kMidrange)})
    ->Args({0, int(Estimate::kMidrange)})
    ->Args({0, int(Estimate::kMean)})
    ->Args({0, int(Estimate::kMedian)})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// The public transfer(): validation, tabulation, allocation of the four per-pair arrays, compute.
void BM_Transfer(benchmark::State& state) {
  const Crossroad& c = crossroad();
  const TransferSource sources[] = {{&c.table, &c.relation}};
  const TransferOptions options = options_for(state);
  for (auto _ : state) {
    auto result = transfer(c.new_schema, sources, options);
    benchmark::DoNotOptimize(result.table.q.data());
  }
  set_label(state);
}
BENCHMARK(BM_Transfer)
    ->Args({1, int(Estimate::kMidrange)})
    ->Args({0, int(Estimate::kMidrange)})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// Two sources (the same table twice, intersect fusion): the per-pair fusion of several sources.
void BM_TransferTwoSources(benchmark::State& state) {
  const Crossroad& c = crossroad();
  const TransferSource sources[] = {{&c.table, &c.relation}, {&c.table, &c.relation}};
  const TransferOptions options = options_for(state);
  for (auto _ : state) {
    auto result = transfer(c.new_schema, sources, options);
    benchmark::DoNotOptimize(result.table.q.data());
  }
  set_label(state);
}
BENCHMARK(BM_TransferTwoSources)
    ->Args({0, int(Estimate::kMidrange)})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// The dry run of `check --from`: statistics without the per-pair arrays.
void BM_TransferStats(benchmark::State& state) {
  const Crossroad& c = crossroad();
  const TransferSource sources[] = {{&c.table, &c.relation}};
  const TransferOptions options = options_for(state);
  for (auto _ : state) {
    auto stats = transfer_stats(c.new_schema, sources, options);
    benchmark::DoNotOptimize(stats);
  }
  set_label(state);
}
BENCHMARK(BM_TransferStats)
    ->Args({0, int(Estimate::kMidrange)})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
