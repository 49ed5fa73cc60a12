// Store throughput on the reference migration's size: a migrated crossroad@2 table, 4,194,304
// pairs (q, lo, hi float64 + sources uint32 = 117 MB of payload).
//
//   cmake -S . -B build-rel -G Ninja -DCMAKE_BUILD_TYPE=Release && ninja -C build-rel store_bench
//   build-rel/bench/store_bench --benchmark_repetitions=3
//
// BM_StoreWrite: Store::write() of the table into a new file (one BEGIN IMMEDIATE transaction),
//   with and without closing the store (closing checkpoints the WAL into the database file).
// BM_StoreRead: Store::read() of the table (every chunk verified), file in the page cache.
// BM_StoreVerify: Store::verify() of the whole file (chunk checksums plus integrity_check).
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <filesystem>
#include <random>
#include <string>

#include "qmigrate/schema.h"
#include "qmigrate/store.h"
#include "qmigrate/table.h"

namespace {

using qmigrate::QTable;
using qmigrate::Store;

const QTable& reference_table() {
  static const QTable table = [] {
    QTable t{qmigrate::Schema::load_file(std::filesystem::path(QMIGRATE_SOURCE_DIR) / "schemas/crossroad-2.json"),
             {}, {}, {}, {}};
    const size_t n = t.schema.pair_count();
    std::mt19937_64 random(42);
    std::uniform_real_distribution<double> value(-10.0, 10.0);
    t.q.resize(n);
    t.lo.resize(n);
    t.hi.resize(n);
    t.sources.resize(n);
    for (size_t i = 0; i < n; ++i) {
      t.lo[i] = value(random);
      t.hi[i] = t.lo[i] + 1.0;
      t.q[i] = t.lo[i] + 0.5;
      t.sources[i] = static_cast<uint32_t>(i % 3);
    }
    return t;
  }();
  return table;
}

std::filesystem::path bench_file(const std::string& name) {
  return std::filesystem::temp_directory_path() / ("qmigrate-store-bench-" + std::to_string(getpid()) + "-" + name);
}

void remove_store(const std::filesystem::path& path) {
  for (const char* suffix : {"", "-wal", "-shm"}) std::filesystem::remove(path.string() + suffix);
}

double payload_bytes(const QTable& t) {
  return static_cast<double>(t.q.size() * 8 * 3 + t.sources.size() * 4);
}

void set_counters(benchmark::State& state, const QTable& t) {
  state.SetBytesProcessed(static_cast<int64_t>(state.iterations()) * static_cast<int64_t>(payload_bytes(t)));
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  state.counters["peak_rss_MB"] = static_cast<double>(usage.ru_maxrss) / 1024.0;
  state.counters["pairs"] = static_cast<double>(t.q.size());
}

void BM_StoreWrite(benchmark::State& state) {
  const bool include_close = state.range(0) != 0;
  const QTable& table = reference_table();
  const auto path = bench_file("write.db");
  for (auto _ : state) {
    state.PauseTiming();
    remove_store(path);
    auto store = std::make_unique<Store>(Store::open(path, Store::Access::kReadWrite));
    state.ResumeTiming();
    store->write("crossroad@2", table, "{}", false);
    if (include_close) store.reset();
    state.PauseTiming();
    store.reset();
    state.ResumeTiming();
  }
  remove_store(path);
  set_counters(state, table);
}
BENCHMARK(BM_StoreWrite)->ArgName("close")->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_StoreRead(benchmark::State& state) {
  const QTable& table = reference_table();
  const auto path = bench_file("read.db");
  remove_store(path);
  { Store::open(path, Store::Access::kReadWrite).write("crossroad@2", table, "{}", false); }
  Store store = Store::open(path, Store::Access::kReadOnly);
  for (auto _ : state) {
    QTable back = store.read("crossroad@2");
    benchmark::DoNotOptimize(back.q.data());
  }
  remove_store(path);
  set_counters(state, table);
}
BENCHMARK(BM_StoreRead)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_StoreVerify(benchmark::State& state) {
  const QTable& table = reference_table();
  const auto path = bench_file("verify.db");
  remove_store(path);
  { Store::open(path, Store::Access::kReadWrite).write("crossroad@2", table, "{}", false); }
  Store store = Store::open(path, Store::Access::kReadOnly);
  for (auto _ : state) {
    auto report = store.verify();
    if (!report.ok()) state.SkipWithError("verify failed");
  }
  remove_store(path);
  set_counters(state, table);
}
BENCHMARK(BM_StoreVerify)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
