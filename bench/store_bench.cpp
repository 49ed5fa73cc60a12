// Store throughput on the reference migration's size: a migrated crossroad@2 table, 4,194,304
// pairs (q, lo, hi float64 + sources uint32 = 117 MB of payload).
//
//   cmake -S . -B build-rel -G Ninja -DCMAKE_BUILD_TYPE=Release && ninja -C build-rel store_bench
//   build-rel/bench/store_bench --benchmark_repetitions=3
//
// Content: random:0 is like a migrated table (few distinct values in a repeating pattern: its
// chunks are stored zstd-compressed), random:1 random doubles (stored raw).
// BM_StoreWrite: Store::write() of the table into a new file (one BEGIN IMMEDIATE transaction),
//   with and without closing the store (closing checkpoints the WAL into the database file);
//   file_MB is the size of the closed file.
// BM_StoreRead: Store::read() of the table (every chunk verified), file in the page cache.
// BM_StoreVerify: Store::verify() of the whole file (chunk checksums plus integrity_check).
// BM_StoreJournal: write plus close of the random table (117 MB stored raw) with the rollback
//   journal (0, the default) or WAL (1, which writes every page twice: log, then checkpoint).
// BM_StoreSaveChanged: a replace of the realistic table with only_changed_chunks, after
//   changing one value in `changed` of its chunks (0 to all 15 of q) - the agent's save.
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>
#include <string>

#include "qmigrate/schema.h"
#include "qmigrate/store.h"
#include "qmigrate/table.h"

namespace {

using qmigrate::QTable;
using qmigrate::Store;

QTable empty_reference() {
  QTable t{qmigrate::Schema::load_file(std::filesystem::path(QMIGRATE_SOURCE_DIR) /
                                       "schemas/crossroad-2.json"),
           {},
           {},
           {},
           {}};
  const size_t n = t.schema.pair_count();
  t.q.resize(n);
  t.lo.resize(n);
  t.hi.resize(n);
  t.sources.resize(n);
  return t;
}

// Like a migrated crossroad table: q, lo, hi take a few hundred distinct values in a pattern that
// repeats every 4,096 pairs (migrated pairs repeat their source's values along the new
// features), sources all 1.
const QTable& realistic_table() {
  static const QTable table = [] {
    QTable t = empty_reference();
    std::mt19937_64 random(42);
    std::vector<double> levels(300);
    for (auto& v : levels)
      v = std::round(std::uniform_real_distribution<double>(-10.0, 10.0)(random) * 64) / 64;
    std::vector<uint32_t> pattern(4096);
    for (auto& p : pattern) p = static_cast<uint32_t>(random() % levels.size());
    for (size_t i = 0; i < t.q.size(); ++i) {
      const double lo = levels[pattern[i % pattern.size()]];
      t.lo[i] = lo;
      t.hi[i] = lo + 1.0;
      t.q[i] = lo + 0.5;
      t.sources[i] = 1;
    }
    return t;
  }();
  return table;
}

// Random doubles (valid intervals, 1 to 3 sources): nothing to compress, stored raw.
const QTable& random_table() {
  static const QTable table = [] {
    QTable t = empty_reference();
    std::mt19937_64 random(42);
    std::uniform_real_distribution<double> value(-10.0, 10.0);
    for (size_t i = 0; i < t.q.size(); ++i) {
      const double a = value(random);
      const double b = value(random);
      t.lo[i] = std::min(a, b);  // a valid interval: the store refuses lo > hi
      t.hi[i] = std::max(a, b);
      t.q[i] = value(random);
      t.sources[i] = static_cast<uint32_t>(1 + random() % 3);
    }
    return t;
  }();
  return table;
}

const QTable& reference_table(int64_t content) {
  return content == 0 ? realistic_table() : random_table();
}

std::filesystem::path bench_file(const std::string& name) {
  return std::filesystem::temp_directory_path() /
         ("qmigrate-store-bench-" + std::to_string(getpid()) + "-" + name);
}

void remove_store(const std::filesystem::path& path) {
  for (const char* suffix : {"", "-wal", "-shm", "-journal"})
    std::filesystem::remove(path.string() + suffix);
}

double payload_bytes(const QTable& t) {
  return static_cast<double>(t.q.size() * 8 * 3 + t.sources.size() * 4);
}

void set_counters(benchmark::State& state, const QTable& t) {
  state.SetBytesProcessed(static_cast<int64_t>(state.iterations()) *
                          static_cast<int64_t>(payload_bytes(t)));
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  state.counters["peak_rss_MB"] = static_cast<double>(usage.ru_maxrss) / 1024.0;
  state.counters["pairs"] = static_cast<double>(t.q.size());
}

void BM_StoreWrite(benchmark::State& state) {
  const bool include_close = state.range(0) != 0;
  const QTable& table = reference_table(state.range(1));
  const auto path = bench_file("write.db");
  uintmax_t file_size = 0;
  for (auto _ : state) {
    state.PauseTiming();
    remove_store(path);
    auto store = std::make_unique<Store>(Store::open(path, Store::Access::kReadWrite));
    state.ResumeTiming();
    store->write("crossroad@2", table, "{}");
    if (include_close) store.reset();
    state.PauseTiming();
    store.reset();
    file_size = std::filesystem::file_size(path);
    state.ResumeTiming();
  }
  state.counters["file_MB"] = static_cast<double>(file_size) / 1e6;
  remove_store(path);
  set_counters(state, table);
}
BENCHMARK(BM_StoreWrite)
    ->ArgNames({"close", "random"})
    ->ArgsProduct({{0, 1}, {0, 1}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_StoreRead(benchmark::State& state) {
  const QTable& table = reference_table(state.range(0));
  const auto path = bench_file("read.db");
  remove_store(path);
  { Store::open(path, Store::Access::kReadWrite).write("crossroad@2", table, "{}"); }
  Store store = Store::open(path, Store::Access::kReadOnly);
  for (auto _ : state) {
    QTable back = store.read("crossroad@2");
    benchmark::DoNotOptimize(back.q.data());
  }
  remove_store(path);
  set_counters(state, table);
}
BENCHMARK(BM_StoreRead)
    ->ArgName("random")
    ->Arg(0)
    ->Arg(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_StoreVerify(benchmark::State& state) {
  const QTable& table = reference_table(state.range(0));
  const auto path = bench_file("verify.db");
  remove_store(path);
  { Store::open(path, Store::Access::kReadWrite).write("crossroad@2", table, "{}"); }
  Store store = Store::open(path, Store::Access::kReadOnly);
  for (auto _ : state) {
    auto report = store.verify();
    if (!report.ok()) state.SkipWithError("verify failed");
  }
  remove_store(path);
  set_counters(state, table);
}
BENCHMARK(BM_StoreVerify)
    ->ArgName("random")
    ->Arg(0)
    ->Arg(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_StoreJournal(benchmark::State& state) {
  const QTable& table = random_table();
  const auto path = bench_file("journal.db");
  qmigrate::StoreOptions options;
  options.journal = state.range(0) == 0 ? qmigrate::StoreOptions::Journal::kRollback
                                        : qmigrate::StoreOptions::Journal::kWal;
  for (auto _ : state) {
    state.PauseTiming();
    remove_store(path);
    std::filesystem::remove(path.string() + "-journal");
    auto store = std::make_unique<Store>(Store::open(path, Store::Access::kReadWrite, options));
    state.ResumeTiming();
    store->write("crossroad@2", table, "{}");
    store.reset();  // WAL: the checkpoint writes the pages a second time
  }
  remove_store(path);
  set_counters(state, table);
}
BENCHMARK(BM_StoreJournal)
    ->ArgName("wal")
    ->Arg(0)
    ->Arg(1)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_StoreSaveChanged(benchmark::State& state) {
  QTable table = realistic_table();
  const auto path = bench_file("save.db");
  remove_store(path);
  Store store = Store::open(path, Store::Access::kReadWrite);
  store.write("crossroad@2", table, "{}");
  const uint64_t per_chunk = (uint64_t{4} << 20) / 8;
  uint64_t written = 0;
  for (auto _ : state) {
    state.PauseTiming();
    for (int64_t k = 0; k < state.range(0); ++k) table.q[static_cast<size_t>(k) * per_chunk] += 1;
    state.ResumeTiming();
    written =
        store.write("crossroad@2", table, "{}", {.replace = true, .only_changed_chunks = true})
            .chunks_written;
  }
  state.counters["chunks_written"] = static_cast<double>(written);
  remove_store(path);
}
BENCHMARK(BM_StoreSaveChanged)
    ->ArgName("changed")
    ->Arg(0)
    ->Arg(1)
    ->Arg(8)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
