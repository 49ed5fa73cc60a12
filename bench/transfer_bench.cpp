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

// The scaling shapes of bench/scale_case.py (same schemas and relations), built in-process:
// 0 refine (old.a == new.a2 / 2, a broadcast feature), 1 refine-any (plus an `any` feature),
// 2 identity.
struct ScaleCase {
  Schema old_schema, new_schema;
  Relation relation;
  QTable table;
};

std::string int_feature(const std::string& name, uint64_t size) {
  return R"({"name": ")" + name + R"(", "type": "int", "min": 0, "max": )" +
         std::to_string(size - 1) + "}";
}

ScaleCase make_scale_case(int shape, int log2_pairs) {
  const uint64_t pairs = uint64_t{1} << log2_pairs;
  std::string old_state, new_state, rules;
  if (shape < 2) {
    const uint64_t b = pairs / 1024;
    old_state = int_feature("a", 64) + "," + int_feature("b", b) +
                (shape == 1 ? "," + int_feature("d", 4) : "");
    new_state = int_feature("a2", 128) + "," + int_feature("b", b) + "," + int_feature("x", 2);
    rules = R"({"old": "a", "where": "old.a == new.a2 / 2"}, {"old": "b", "same": "b"},
               {"old": "c", "same": "c"})";
    if (shape == 1) rules += R"(, {"old": "d", "any": true})";
  } else {
    old_state = new_state = int_feature("s", pairs / 256) + "," + int_feature("t", 64);
    rules = R"({"old": "s", "same": "s"}, {"old": "t", "same": "t"}, {"old": "c", "same": "c"})";
  }
  auto schema = [](const std::string& name, const std::string& state) {
    return R"({"name": ")" + name + R"(", "version": 1, "state": [)" + state + R"(], "action": [)" +
           int_feature("c", 4) + "]}";
  };
  Schema old_schema = Schema::from_json(schema("scale_old", old_state), "old.json");
  Schema new_schema = Schema::from_json(schema("scale_new", new_state), "new.json");
  Relation relation = Relation::from_json(
      R"({"from": "scale_old@1", "to": "scale_new@1", "rules": [)" + rules + "]}", "relation.json",
      old_schema, new_schema);
  std::mt19937_64 rng(20261216);
  std::uniform_real_distribution<double> q(-10.0, 10.0);
  QTable table{old_schema, {}, {}, {}, {}};
  table.q.resize(old_schema.pair_count());
  for (double& v : table.q) v = q(rng);
  return ScaleCase{old_schema, new_schema, std::move(relation), std::move(table)};
}

const char* const kShapeNames[] = {"refine", "refine-any", "identity"};

// The engine alone (tabulation before, output arrays allocated and touched before): what the
// per-pair pass and the per-key tables cost. Args: shape, log2 pairs, block reduction (Eigen).
void BM_ScaleCompute(benchmark::State& state) {
  const ScaleCase c = make_scale_case(int(state.range(0)), int(state.range(1)));
  const auto sets = detail::tabulate(c.relation, c.old_schema, c.new_schema, 0);
  const detail::PairLayout target = detail::PairLayout::of(c.new_schema);
  const detail::PairLayout source = detail::PairLayout::of(c.old_schema);
  const detail::EngineSource sources[] = {{sets, c.table.q, &source}};
  const uint64_t n = c.new_schema.pair_count();
  std::vector<double> q(n), lo(n), hi(n);
  std::vector<uint32_t> covering(n);
  detail::EngineTuning tuning;
  tuning.block_reduction = state.range(2) != 0;
  for (auto _ : state) {
    auto stats = detail::run_engine(
        target, sources, TransferOptions{},
        detail::EngineOutput{q.data(), lo.data(), hi.data(), covering.data()}, tuning);
    benchmark::DoNotOptimize(stats);
    benchmark::ClobberMemory();
  }
  state.SetLabel(std::string(kShapeNames[state.range(0)]) +
                 (state.range(2) ? "" : ", reduction by gather"));
  state.counters["pairs/s"] =
      benchmark::Counter(double(n), benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_ScaleCompute)
    ->ArgsProduct({{0, 1, 2}, {22, 24}, {1}})
    ->Args({1, 22, 0})
    ->Args({1, 24, 0})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// transfer(): tabulation, the four fresh output arrays (page faults), compute.
void BM_ScaleTransfer(benchmark::State& state) {
  const ScaleCase c = make_scale_case(int(state.range(0)), int(state.range(1)));
  const TransferSource sources[] = {{&c.table, &c.relation}};
  for (auto _ : state) {
    auto result = transfer(c.new_schema, sources, TransferOptions{});
    benchmark::DoNotOptimize(result.table.q.data());
  }
  state.SetLabel(kShapeNames[state.range(0)]);
  state.counters["pairs/s"] = benchmark::Counter(double(c.new_schema.pair_count()),
                                                 benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_ScaleTransfer)
    ->ArgsProduct({{0, 1, 2}, {22, 24}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
