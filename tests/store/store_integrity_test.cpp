// Integrity (the checksum over metadata, lineage and schema; the values' invariants on every
// read), format version 1 files, selective and streaming reads, changed-chunk writes, removal,
// and the options of opening (busy timeout, threads, immutable, only regular files).
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <chrono>
#include <cmath>
#include <limits>
#include <random>
#include <span>

#include "common/expect_error.h"
#include "store/values.h"
#include "store_test_util.h"

namespace qmigrate::store_test {
namespace {

using ::testing::HasSubstr;
using testing_common::failure_of;

// 600k pairs: 2 chunks per float64 field, 1 of sources.
Schema big() { return grid_schema("grid", 1, 1000, 300); }

// A table as a migration writes it: q the midrange, full intervals, one source.
QTable exact_migration(const Schema& schema) {
  QTable t = plain_table(schema, 5);
  t.lo = t.q;
  t.hi = t.q;
  t.sources.assign(schema.pair_count(), 1);
  return t;
}

constexpr const char* kMigrationLineage = R"({"kind": "migration", "sources": [{"table": "a"}]})";

TEST(StoreIntegrity, TamperedEnumOrderOfTheStoredSchemaFailsReadAndVerify) {
  TempDir dir;
  const auto path = dir / "a.db";
  { Store::open(path, Store::Access::kReadWrite).write("t", plain_table(big()), "{}"); }
  {
    RawDb raw(path);
    raw.exec(R"(UPDATE schemas SET json = replace(json, '["C","N"]', '["N","C"]'))");
    ASSERT_EQ(raw.query_int(R"(SELECT count(*) FROM schemas WHERE json LIKE '%["N","C"]%')"), 1);
  }
  const auto failure = failure_of([&] { Store::open(path, Store::Access::kReadOnly).read("t"); });
  EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
  EXPECT_THAT(failure.message, HasSubstr("its metadata, lineage or stored schema were changed"));
  const VerifyReport report = Store::open(path, Store::Access::kReadOnly).verify();
  ASSERT_FALSE(report.ok());
  EXPECT_THAT(report.problems.front(), HasSubstr("were changed"));
}

TEST(StoreIntegrity, ValueRulesFindEachViolation) {
  const Schema schema = grid_schema("g", 1, 2, 2);  // 8 pairs
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::vector<double> q(8, 1.0), lo(8, 0.0), hi(8, 2.0);
  std::vector<uint32_t> sources(8, 1);
  const detail::ValueRules rules{2, true};
  const auto check = [&] {
    return detail::check_values({0, 8, q, lo, hi, sources}, rules, schema);
  };
  EXPECT_FALSE(check());
  q[3] = std::numeric_limits<double>::infinity();
  EXPECT_THAT(check().value_or(""), HasSubstr("(x=0,y=2,act=N) has a non-finite q value (inf)"));
  q[3] = 1.0;
  sources[2] = 3;
  EXPECT_THAT(check().value_or(""), HasSubstr("a source count of 3, more than the 2 sources"));
  sources[2] = 0;  // uncovered but with an interval
  EXPECT_THAT(check().value_or(""), HasSubstr("no covering source"));
  lo[2] = hi[2] = nan;
  EXPECT_FALSE(check());
  sources[2] = 1;  // covered but NaN
  EXPECT_THAT(check().value_or(""), HasSubstr("NaN interval bound although 1 sources"));
  sources[2] = 0;
  q[5] = 3.0;  // outside [0, 2]
  EXPECT_THAT(check().value_or(""), HasSubstr("q 3 outside its interval [0, 2]"));
  EXPECT_FALSE(detail::check_values({0, 8, q, lo, hi, sources}, {2, false}, schema));
  q[5] = 1.0;
  lo[6] = 5.0;
  EXPECT_THAT(check().value_or(""), HasSubstr("an invalid interval [5, 2]"));
}

// The rules of values.h, pair by pair, written out plainly: the oracle for check_values, whose
// scan first tests whole runs of pairs without branches.
bool keeps_rules(const detail::ValueBlock& b, const detail::ValueRules& rules, size_t i) {
  const bool has_q = !b.q.empty(), has_lo = !b.lo.empty(), has_hi = !b.hi.empty();
  if (has_q && !std::isfinite(b.q[i])) return false;
  const bool lo_nan = has_lo && std::isnan(b.lo[i]);
  const bool hi_nan = has_hi && std::isnan(b.hi[i]);
  if (!b.sources.empty()) {
    if (b.sources[i] > rules.max_sources) return false;
    if (b.sources[i] == 0 && ((has_lo && !lo_nan) || (has_hi && !hi_nan))) return false;
    if (b.sources[i] > 0 && (lo_nan || hi_nan)) return false;
  }
  if (has_lo && has_hi) {
    if (lo_nan != hi_nan) return false;
    if (lo_nan) return true;
    if (!std::isfinite(b.lo[i]) || !std::isfinite(b.hi[i]) || b.lo[i] > b.hi[i]) return false;
    if (has_q && rules.q_within_interval && (b.q[i] < b.lo[i] || b.q[i] > b.hi[i])) return false;
  }
  return true;
}

TEST(StoreIntegrity, ValueCheckFindsTheFirstViolationOfAnyFieldSet) {
  const Schema schema = grid_schema("g", 1, 300, 500);  // 300k pairs: several TBB ranges
  const size_t n = schema.pair_count();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  const double specials[] = {nan, -nan, inf, -inf, 7.0, -7.0, 0.0, -0.0, 1e308};
  std::mt19937_64 random(11);
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<double> q(n, 0.5), lo(n, 0.0), hi(n, 1.0);
    std::vector<uint32_t> sources(n, 1);
    std::vector<size_t> uncovered;
    for (size_t i = 0; i < n; i += 1 + random() % 5000) {  // uncovered pairs, kept valid
      sources[i] = 0;
      lo[i] = hi[i] = nan;
      uncovered.push_back(i);
    }
    const int faults = static_cast<int>(random() % 4);
    for (int f = 0; f < faults; ++f) {  // half of them at uncovered pairs
      const size_t i = random() % 2 ? uncovered[random() % uncovered.size()] : random() % n;
      const double v = specials[random() % std::size(specials)];
      switch (random() % 4) {
        case 0:
          q[i] = v;
          break;
        case 1:
          lo[i] = v;
          break;
        case 2:
          hi[i] = v;
          break;
        default:
          sources[i] = static_cast<uint32_t>(random() % 4);
          break;
      }
    }
    // Fields 1, 2, 4, 8: q, lo, hi, sources (20-23: all four, a migration's block); 16: lo and hi
    // are q itself (a compact table).
    const auto drawn = static_cast<unsigned>(random() % 24);
    const unsigned mask = drawn >= 20 ? 15 : drawn;
    const auto field = [&](unsigned bit, const std::vector<double>& values) {
      if (mask >= 16) return std::span<const double>(q);
      return (mask & bit) ? std::span<const double>(values) : std::span<const double>();
    };
    const detail::ValueBlock block{0,
                                   n,
                                   field(1, q),
                                   field(2, lo),
                                   field(4, hi),
                                   (mask < 16 && (mask & 8)) ? std::span<const uint32_t>(sources)
                                                             : std::span<const uint32_t>()};
    const detail::ValueRules rules{static_cast<uint32_t>(1 + random() % 2), random() % 2 == 0};
    size_t first = n;
    for (size_t i = 0; i < n && first == n; ++i) {
      if (!keeps_rules(block, rules, i)) first = i;
    }
    const auto problem = detail::check_values(block, rules, schema);
    SCOPED_TRACE("trial " + std::to_string(trial) + ", fields " + std::to_string(mask));
    if (first == n) {
      EXPECT_FALSE(problem) << *problem;
    } else {
      ASSERT_TRUE(problem) << "pair " << first;
      EXPECT_THAT(*problem, HasSubstr("pair (" + schema.format_pair(first) + ") has"));
    }
  }
}

TEST(StoreIntegrity, WriterRefusesWhatReadsWouldRefuse) {
  TempDir dir;
  Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
  QTable table = plain_table(grid_schema("g", 1, 2, 2));
  table.q[1] = std::numeric_limits<double>::quiet_NaN();
  const auto failure = failure_of([&] { store.write("t", table, "{}"); });
  EXPECT_EQ(failure.kind, Error::Kind::kInvalid);
  EXPECT_THAT(failure.message, HasSubstr("table 't': not written: pair (x=0,y=1,act=N) has a "
                                         "non-finite q value (nan)"));
  EXPECT_FALSE(store.find("t"));
  // A lineage nested deeper than the limit is refused without recursing on it.
  const std::string deep = "{\"a\":" + std::string(70000, '[') + std::string(70000, ']') + "}";
  EXPECT_EQ(
      failure_of([&] { store.write("t", plain_table(grid_schema("g", 1, 2, 2)), deep); }).kind,
      Error::Kind::kInvalid);
}

TEST(StoreIntegrity, SourceCountBeyondTheLineageFailsReadWithChecksumsRecomputed) {
  TempDir dir;
  const auto path = dir / "a.db";
  {
    Store::open(path, Store::Access::kReadWrite)
        .write("t", exact_migration(grid_schema("g", 1, 2, 2)), kMigrationLineage);
  }
  // The lineage now says no sources; everything else (checksums) is consistent.
  {
    RawDb raw(path);
    raw.exec(R"(UPDATE tables SET lineage = '{"kind": "migration", "sources": []}')");
  }
  recompute_table_checksum(path, "t");
  const auto failure = failure_of([&] { Store::open(path, Store::Access::kReadOnly).read("t"); });
  EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
  EXPECT_THAT(failure.message, HasSubstr("has a source count of 1, more than the 0 sources"));
  EXPECT_FALSE(Store::open(path, Store::Access::kReadOnly).verify().ok());
}

TEST(StoreIntegrity, ExactMigrationStoresOneArray) {
  TempDir dir;
  const auto path = dir / "a.db";
  const QTable table = exact_migration(big());
  WriteReport report;
  { report = Store::open(path, Store::Access::kReadWrite).write("t", table, kMigrationLineage); }
  EXPECT_EQ(report.chunks_shared, 4u);   // lo and hi: 2 chunks each
  EXPECT_EQ(report.chunks_written, 3u);  // q (2), sources (1)
  Store store = Store::open(path, Store::Access::kReadOnly);
  EXPECT_TRUE(same_table(store.read("t"), table));
  EXPECT_TRUE(store.verify().ok());
}

TEST(StoreIntegrity, VersionOneFilesAreReadAndUpgradedByTheFirstWrite) {
  TempDir dir;
  const auto path = dir / "a.db";
  const QTable table = migrated_table(grid_schema("g", 1, 20, 20));
  { Store::open(path, Store::Access::kReadWrite).write("old", table, "{}"); }
  {  // what format 1 wrote: no table_checks, every chunk stored
    RawDb raw(path);
    raw.exec("DROP TABLE table_checks; PRAGMA user_version = 1");
  }
  {
    Store store = Store::open(path, Store::Access::kReadOnly);
    EXPECT_TRUE(same_table(store.read("old"), table));
    const VerifyReport report = store.verify();
    EXPECT_TRUE(report.ok());
    ASSERT_EQ(report.notes.size(), 1u);
    EXPECT_THAT(report.notes.front(), HasSubstr("format version 1"));
  }
  { Store::open(path, Store::Access::kReadWrite).write("new", table, "{}"); }
  RawDb raw(path);
  EXPECT_EQ(raw.query_int("PRAGMA user_version"), 2);
  EXPECT_EQ(raw.query_int("SELECT count(*) FROM table_checks"), 2);
  Store store = Store::open(path, Store::Access::kReadOnly);
  EXPECT_TRUE(store.verify().notes.empty());
  EXPECT_TRUE(same_table(store.read("old"), table));
}

TEST(StoreIntegrity, SelectiveAndStreamingReadsReadWhatTheyAreAskedFor) {
  TempDir dir;
  const auto path = dir / "a.db";
  const QTable table = migrated_table(grid_schema("grid", 1, 2000, 300));  // 1.2M pairs
  { Store::open(path, Store::Access::kReadWrite).write("t", table, "{}"); }
  Store store = Store::open(path, Store::Access::kReadOnly);
  const QTable q_only =
      store.read("t", ReadOptions{.lo = false, .hi = false, .sources = false, .pairs = {}});
  EXPECT_TRUE(same_bits(q_only.q, table.q));
  EXPECT_TRUE(q_only.lo.empty() && q_only.hi.empty() && q_only.sources.empty());
  // A range across the boundary of two blocks (1Mi pairs).
  const uint64_t first = (uint64_t{1} << 20) - 5;
  std::vector<double> seen;
  std::vector<uint32_t> sources;
  uint64_t next = first;
  store.for_each_block("t", ReadOptions{.lo = false, .pairs = PairRange{first, 10}},
                       [&](const PairBlock& block) {
                         EXPECT_EQ(block.first_pair, next);
                         EXPECT_TRUE(block.lo.empty());
                         next += block.size;
                         seen.insert(seen.end(), block.q.begin(), block.q.end());
                         sources.insert(sources.end(), block.sources.begin(), block.sources.end());
                       });
  ASSERT_EQ(seen.size(), 10u);
  for (size_t i = 0; i < 10; ++i) {
    EXPECT_EQ(std::bit_cast<uint64_t>(seen[i]), std::bit_cast<uint64_t>(table.q[first + i]));
    EXPECT_EQ(sources[i], table.sources[first + i]);
  }
  EXPECT_EQ(failure_of([&] {
              store.for_each_block("t", ReadOptions{.pairs = PairRange{first, 1u << 20}},
                                   [](const PairBlock&) {});
            }).kind,
            Error::Kind::kInvalid);
}

TEST(StoreIntegrity, OnlyChangedChunksAreRewritten) {
  TempDir dir;
  const auto path = dir / "a.db";
  QTable table = plain_table(big(), 3);
  Store store = Store::open(path, Store::Access::kReadWrite);
  EXPECT_EQ(store.write("t", table, "{}").chunks_written, 2u);
  table.q[600000 - 7] += 1.0;  // in chunk 1 of q
  const WriteReport report =
      store.write("t", table, "{}", {.replace = true, .only_changed_chunks = true});
  EXPECT_EQ(report.chunks_written, 1u);
  EXPECT_EQ(report.chunks_unchanged, 1u);
  EXPECT_TRUE(same_table(store.read("t"), table));
  EXPECT_TRUE(store.verify().ok());
  // Without the option every chunk is written again.
  EXPECT_EQ(store.write("t", table, "{}", {.replace = true}).chunks_written, 2u);
}

// A raw chunk is compared by the checksum of its raw bytes before any compression is tried; a
// chunk whose new content compresses is stored compressed, and a compressed chunk that did not
// change is kept too.
TEST(StoreIntegrity, OnlyChangedChunksAcrossCodecs) {
  TempDir dir;
  Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
  QTable table = plain_table(big(), 4);  // random bits: both q chunks stored raw
  store.write("t", table, "{}");
  WriteReport report =
      store.write("t", table, "{}", {.replace = true, .only_changed_chunks = true});
  EXPECT_EQ(report.chunks_written, 0u);
  EXPECT_EQ(report.chunks_unchanged, 2u);
  std::fill(table.q.begin() + (1 << 19), table.q.end(), 0.5);  // chunk 1 now compresses
  report = store.write("t", table, "{}", {.replace = true, .only_changed_chunks = true});
  EXPECT_EQ(report.chunks_written, 1u);
  EXPECT_EQ(report.chunks_unchanged, 1u);
  EXPECT_LT(report.bytes_written, 10000u);
  EXPECT_TRUE(same_table(store.read("t"), table));
  report = store.write("t", table, "{}", {.replace = true, .only_changed_chunks = true});
  EXPECT_EQ(report.chunks_written, 0u);
  EXPECT_EQ(report.chunks_unchanged, 2u);
  EXPECT_TRUE(store.verify().ok());
}

// Compressed chunks on both sides of a rewritten one: every unchanged one is found by decoding
// the stored frame (read while the same transaction updates other chunks), the changed ones
// are written, and the result reads back whole.
TEST(StoreIntegrity, OnlyChangedCompressedChunksAreRewritten) {
  TempDir dir;
  Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
  QTable table = migrated_table(big(), 6);
  for (size_t i = 0; i < table.q.size(); ++i) {
    table.q[i] = static_cast<double>(i % 97);
    table.lo[i] = table.q[i] - 1.0;
    table.hi[i] = table.q[i] + static_cast<double>(i % 3);
    table.sources[i] = 1;
  }
  WriteReport report = store.write("t", table, "{}");
  EXPECT_EQ(report.chunks_written, 7u);  // q, lo, hi 2 chunks each, sources 1
  EXPECT_LT(report.bytes_written, 8000000u);
  table.q[3] = 0.25;           // q chunk 0
  table.lo[600000 - 1] = 7.5;  // lo chunk 1
  report = store.write("t", table, "{}", {.replace = true, .only_changed_chunks = true});
  EXPECT_EQ(report.chunks_written, 2u);
  EXPECT_EQ(report.chunks_unchanged, 5u);
  EXPECT_TRUE(same_table(store.read("t"), table));
  EXPECT_TRUE(store.verify().ok());
  report = store.write("t", table, "{}", {.replace = true, .only_changed_chunks = true});
  EXPECT_EQ(report.chunks_written, 0u);
  EXPECT_EQ(report.chunks_unchanged, 7u);
}

TEST(StoreIntegrity, RemoveTakesAllNamesOrNone) {
  TempDir dir;
  Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
  for (const char* name : {"a", "b", "c"}) store.write(name, plain_table(big()), "{}");
  EXPECT_EQ(failure_of([&] { store.remove({"a", "nope"}); }).kind, Error::Kind::kNotFound);
  EXPECT_EQ(store.tables().size(), 3u);
  const auto before = std::filesystem::file_size(dir / "a.db");
  store.remove({"a", "b"});
  ASSERT_EQ(store.tables().size(), 1u);
  EXPECT_EQ(store.tables().front().name, "c");
  // Freed pages are reused: a new table of the same size does not grow the file.
  store.write("d", plain_table(big()), "{}");
  EXPECT_LE(std::filesystem::file_size(dir / "a.db"), before);
  EXPECT_TRUE(store.verify().ok());
  // A table of a learner record needs force.
  store.put_record("learner", StoredRecord{"k", 1, {std::byte{1}}});
  store.write("saved", plain_table(big()), R"({"learner_record": "learner"})");
  const auto refused = failure_of([&] { store.remove({"c", "saved"}); });
  EXPECT_EQ(refused.kind, Error::Kind::kExists);
  EXPECT_THAT(refused.message, HasSubstr("learner record 'learner'"));
  EXPECT_TRUE(store.find("c"));
  store.remove({"saved"}, /*force=*/true);
  EXPECT_FALSE(store.find("saved"));
  ASSERT_EQ(store.records().size(), 1u);
  EXPECT_EQ(store.records().front().key, "learner");
  EXPECT_EQ(failure_of([&] {
              store.remove_records({"learner", "x"});
            }).kind,
            Error::Kind::kNotFound);
  store.remove_records({"learner"});
  EXPECT_TRUE(store.records().empty());
}

TEST(StoreOpen, FifoIsRefusedAtOnce) {
  TempDir dir;
  const auto path = dir / "pipe.db";
  ASSERT_EQ(mkfifo(path.c_str(), 0600), 0);
  for (const auto access : {Store::Access::kReadOnly, Store::Access::kReadWrite}) {
    const auto failure = failure_of([&] { Store::open(path, access); });
    EXPECT_EQ(failure.kind, Error::Kind::kInvalid);
    EXPECT_EQ(failure.message, path.string() + ": is a named pipe (FIFO), not a qmigrate store");
  }
}

TEST(StoreOpen, BusyStoreWaitsTheConfiguredTimeAndSaysWhatToDo) {
  TempDir dir;
  const auto path = dir / "a.db";
  { Store::open(path, Store::Access::kReadWrite); }
  RawDb holder(path);
  holder.exec("BEGIN IMMEDIATE");
  Store store = Store::open(path, Store::Access::kReadWrite,
                            {.busy_timeout = std::chrono::milliseconds(200)});
  const auto start = std::chrono::steady_clock::now();
  const auto failure =
      failure_of([&] { store.write("t", plain_table(grid_schema("g", 1, 2, 2)), "{}"); });
  const auto waited = std::chrono::steady_clock::now() - start;
  EXPECT_GE(waited, std::chrono::milliseconds(150));
  EXPECT_LT(waited, std::chrono::seconds(5));
  EXPECT_EQ(failure.kind, Error::Kind::kBusy);
  EXPECT_THAT(failure.message, HasSubstr("the store is busy (another process holds its lock; "
                                         "waited 200 ms)"));
  holder.exec("ROLLBACK");
}

TEST(StoreOpen, ThreadsAndImmutableOptions) {
  TempDir dir;
  const auto path = dir / "a.db";
  const QTable table = migrated_table(big());
  {
    Store::open(path, Store::Access::kReadWrite,
                {.threads = 1, .journal = StoreOptions::Journal::kWal})
        .write("t", table, "{}");
  }
  EXPECT_FALSE(std::filesystem::exists(path.string() + "-wal"));  // truncated on close
  RawDb(path).exec("SELECT 1");
  {
    // A WAL-mode file read as on read-only media: no side files at all.
    Store store = Store::open(path, Store::Access::kReadOnly, {.threads = 1, .immutable = true});
    EXPECT_TRUE(same_table(store.read("t"), table));
  }
  EXPECT_FALSE(std::filesystem::exists(path.string() + "-shm"));
  EXPECT_FALSE(std::filesystem::exists(path.string() + "-wal"));
  EXPECT_EQ(failure_of([&] { Store::open(path, Store::Access::kReadOnly, {.threads = -1}); }).kind,
            Error::Kind::kInvalid);
}

}  // namespace
}  // namespace qmigrate::store_test
