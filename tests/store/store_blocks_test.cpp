// Tables written block by block (Store::write of TableBlocks, what a migration does): the same
// chunks as a whole write, exact blocks stored as references to q, the chunked content hash as
// its definition gives it (format 4), and a failing or invalid block leaving nothing written.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <xxhash.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "common/expect_error.h"
#include "store_test_util.h"

namespace qmigrate::store_test {
namespace {

using ::testing::HasSubstr;
using testing_common::Failure;
using testing_common::failure_of;

constexpr uint64_t kBlockPairs = uint64_t{1} << 20;
const std::string kMigration = R"({"kind": "migration", "sources": [{}, {}]})";

// 2,500,000 pairs: three blocks of the write, the last partial; five chunks per float64 field.
Schema big_grid() { return grid_schema("grid", 1, 2500, 500); }

// A migrated table of two sources: random intervals with q their midrange, uncovered pairs,
// and pairs with lo = hi = q covered by both sources; the second block (pairs 1Mi..2Mi) is
// exact throughout.
QTable two_source_table(const Schema& schema) {
  const size_t n = schema.pair_count();
  QTable t{schema, std::vector<double>(n), std::vector<double>(n), std::vector<double>(n),
           std::vector<uint32_t>(n)};
  std::mt19937_64 random(11);
  std::uniform_real_distribution<double> value(-50.0, 50.0);
  for (size_t i = 0; i < n; ++i) {
    const bool exact_block = i >= kBlockPairs && i < 2 * kBlockPairs;
    const uint64_t r = random();
    if (exact_block || r % 3 == 0) {
      t.q[i] = t.lo[i] = t.hi[i] = value(random);
      t.sources[i] = 2;
    } else if (r % 3 == 1) {
      t.q[i] = -7.5;
      t.lo[i] = t.hi[i] = std::numeric_limits<double>::quiet_NaN();
      t.sources[i] = 0;
    } else {
      t.lo[i] = value(random);
      t.hi[i] = t.lo[i] + std::abs(value(random));
      t.q[i] = (t.lo[i] + t.hi[i]) / 2;
      t.sources[i] = 1 + static_cast<uint32_t>(r % 2);
    }
  }
  return t;
}

// `table` (borrowed) as blocks: a block whose pairs are all covered by both sources with lo = hi =
// q is handed over as exact (q alone), the others in full. Counts the blocks it filled.
TableBlocks blocks_of(const QTable& table, int* filled = nullptr) {
  TableBlocks blocks{table.schema, table.migrated(), {}, {}};
  blocks.fill = [&table, filled](const PairBlockOut& out) -> uint32_t {
    if (filled) ++*filled;
    const auto first = static_cast<std::ptrdiff_t>(out.first_pair);
    const auto size = static_cast<std::ptrdiff_t>(out.size);
    std::copy_n(table.q.begin() + first, size, out.q.begin());
    if (!table.migrated()) return 0;
    bool exact = true;
    for (uint64_t i = out.first_pair; i < out.first_pair + out.size && exact; ++i)
      exact = table.sources[i] == 2 &&
              std::bit_cast<uint64_t>(table.lo[i]) == std::bit_cast<uint64_t>(table.q[i]) &&
              std::bit_cast<uint64_t>(table.hi[i]) == std::bit_cast<uint64_t>(table.q[i]);
    if (exact) return 2;
    std::copy_n(table.lo.begin() + first, size, out.lo.begin());
    std::copy_n(table.hi.begin() + first, size, out.hi.begin());
    std::copy_n(table.sources.begin() + first, size, out.sources.begin());
    return 0;
  };
  return blocks;
}

// (field, chunk, codec, bytes, checksum) of every chunk of `name`, by field and chunk.
std::string chunk_rows(const std::filesystem::path& db, const std::string& name) {
  RawDb raw(db);
  return raw.query_text(
      "SELECT group_concat(row, ' ') FROM (SELECT field || chunk || ':' || codec || ':' || bytes "
      "|| ':' || checksum AS row FROM chunks c JOIN tables t ON t.id = c.table_id WHERE t.name = "
      "'" +
      name + "' ORDER BY field, chunk)");
}

// The chunked content hash by its definition: XXH3-128 of the canonical XXH3-64 of every 4 MiB
// chunk of each field's little-endian bytes, fields in order q, lo, hi, sources.
std::string chunked_hash(const QTable& t) {
  XXH3_state_t* state = XXH3_createState();
  XXH3_128bits_reset(state);
  const auto add = [&](const void* data, size_t bytes) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (size_t at = 0; at < bytes; at += size_t{4} << 20) {
      XXH64_canonical_t canonical;
      XXH64_canonicalFromHash(&canonical,
                              XXH3_64bits(p + at, std::min(bytes - at, size_t{4} << 20)));
      XXH3_128bits_update(state, canonical.digest, sizeof canonical.digest);
    }
  };
  add(t.q.data(), t.q.size() * sizeof(double));
  add(t.lo.data(), t.lo.size() * sizeof(double));
  add(t.hi.data(), t.hi.size() * sizeof(double));
  add(t.sources.data(), t.sources.size() * sizeof(uint32_t));
  const XXH128_hash_t hash = XXH3_128bits_digest(state);
  XXH3_freeState(state);
  char hex[33];
  std::snprintf(hex, sizeof hex, "%016llx%016llx", static_cast<unsigned long long>(hash.high64),
                static_cast<unsigned long long>(hash.low64));
  return std::string("chunks:") + hex;
}

TEST(StoreBlocks, WriteTheChunksOfAWholeWriteAndTheChunkedHash) {
  TempDir dir;
  const QTable table = two_source_table(big_grid());
  int filled = 0;
  Store blocks = Store::open(dir / "blocks.db", Store::Access::kReadWrite);
  const WriteReport report = blocks.write("t", blocks_of(table, &filled), kMigration);
  Store whole = Store::open(dir / "whole.db", Store::Access::kReadWrite);
  const WriteReport whole_report = whole.write("t", table, kMigration);
  EXPECT_EQ(filled, 3);
  // Chunk by chunk the same (codecs, lengths, stored bytes): the exact block's lo and hi are
  // references to q, the others' q the midrange where it is one.
  EXPECT_EQ(chunk_rows(dir / "blocks.db", "t"), chunk_rows(dir / "whole.db", "t"));
  EXPECT_EQ(report.chunks_written, whole_report.chunks_written);
  EXPECT_EQ(report.chunks_shared, whole_report.chunks_shared);
  EXPECT_EQ(report.chunks_derived, whole_report.chunks_derived);
  EXPECT_EQ(report.bytes_written, whole_report.bytes_written);
  EXPECT_GE(report.chunks_shared, 2u);  // the exact block: lo and hi chunks 2 and 3 at least
  EXPECT_TRUE(same_table(blocks.read("t"), table));
  const TableInfo info = *blocks.find("t");
  EXPECT_EQ(info.content_hash, chunked_hash(table));
  EXPECT_NE(info.content_hash, whole.find("t")->content_hash);
  EXPECT_TRUE(blocks.verify().ok());
  RawDb raw(dir / "blocks.db");
  EXPECT_EQ(raw.query_int("PRAGMA user_version"), 4);
}

TEST(StoreBlocks, TrainedTableAndSmallTable) {
  TempDir dir;
  const QTable trained = plain_table(grid_schema("small", 1, 3, 5), 4);
  Store store = Store::open(dir / "s.db", Store::Access::kReadWrite);
  store.write("trained", blocks_of(trained), "{}");
  EXPECT_TRUE(same_table(store.read("trained"), trained));
  EXPECT_EQ(store.find("trained")->content_hash, chunked_hash(trained));
  EXPECT_TRUE(store.verify().ok());
}

TEST(StoreBlocks, AFillThatThrowsLeavesTheStoreAsItWas) {
  TempDir dir;
  const auto path = dir / "s.db";
  const QTable before = plain_table(big_grid(), 3);
  Store store = Store::open(path, Store::Access::kReadWrite);
  store.write("t", before, "{}");
  const std::vector<char> bytes = file_bytes(path);
  TableBlocks blocks = blocks_of(before);
  const auto copy = blocks.fill;
  blocks.fill = [copy](const PairBlockOut& out) -> uint32_t {
    if (out.first_pair >= kBlockPairs) throw std::runtime_error("the producer failed");
    return copy(out);
  };
  EXPECT_THROW(store.write("t", blocks, "{}", {.replace = true}), std::runtime_error);
  EXPECT_THROW(store.write("u", blocks, "{}"), std::runtime_error);
  EXPECT_TRUE(same_table(store.read("t"), before));
  EXPECT_FALSE(store.find("u").has_value());
  EXPECT_EQ(file_bytes(path), bytes);  // not even the format version moved
}

TEST(StoreBlocks, InvalidValuesAreRefusedWithThePair) {
  TempDir dir;
  QTable table = two_source_table(big_grid());
  const uint64_t bad = 2 * kBlockPairs + 7;  // in the third block
  table.q[bad] = table.hi[bad] + 1;          // q outside its interval
  table.sources[bad] = 1;
  Store store = Store::open(dir / "s.db", Store::Access::kReadWrite);
  const Failure failure = failure_of([&] { store.write("t", blocks_of(table), kMigration); });
  EXPECT_EQ(failure.kind, Error::Kind::kInvalid);
  EXPECT_THAT(failure.message, HasSubstr("table 't': not written: pair"));
  EXPECT_FALSE(store.find("t").has_value());
  // An exact block claims more sources than the lineage has.
  const QTable valid = two_source_table(big_grid());
  TableBlocks too_many = blocks_of(valid);
  const auto copy = too_many.fill;
  too_many.fill = [copy](const PairBlockOut& out) {
    const uint32_t exact = copy(out);
    return exact == 0 ? 0 : exact + 1;
  };
  const Failure sources = failure_of([&] { store.write("t", too_many, kMigration); });
  EXPECT_THAT(sources.message,
              HasSubstr("every pair has a source count of 3, more than the 2 sources"));
}

TEST(StoreBlocks, TheFinalLineageIsStoredAndMustKeepTheRules) {
  TempDir dir;
  const QTable table = two_source_table(grid_schema("g", 1, 10, 10));
  Store store = Store::open(dir / "s.db", Store::Access::kReadWrite);
  TableBlocks blocks = blocks_of(table);
  blocks.final_lineage = [] {
    return std::string(R"({"kind": "migration", "sources": [{}, {}], "stats": {"covered": 1}})");
  };
  store.write("t", blocks, kMigration);
  EXPECT_THAT(store.find("t")->lineage_json, HasSubstr("\"stats\""));
  EXPECT_TRUE(store.verify().ok());
  blocks.final_lineage = [] { return std::string(R"({"kind": "migration", "sources": [{}]})"); };
  const Failure failure = failure_of([&] { store.write("u", blocks, kMigration); });
  EXPECT_THAT(failure.message, HasSubstr("the final lineage has other sources"));
  EXPECT_FALSE(store.find("u").has_value());
}

}  // namespace
}  // namespace qmigrate::store_test
