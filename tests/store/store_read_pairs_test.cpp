// Store::read_pairs: the values of chosen pairs, reading only the chunks that hold them, each
// verified like a whole read.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "common/expect_error.h"
#include "store_test_util.h"

namespace qmigrate::store_test {
namespace {

using ::testing::HasSubstr;
using testing_common::failure_of;

constexpr uint64_t kFloatChunk = uint64_t{1} << 19;  // float64 values per chunk
constexpr uint64_t kBlock = uint64_t{1} << 20;       // pairs per block (one uint32 chunk)

// 2.4M pairs: q chunks 0 to 4 (the last one partial), sources chunks 0 to 2.
Schema five_chunks() { return grid_schema("grid", 1, 2000, 600); }

int64_t rowid_of(const std::filesystem::path& db, const std::string& field, int chunk) {
  RawDb raw(db);
  return raw.query_int("SELECT rowid FROM chunks WHERE field = '" + field +
                       "' AND chunk = " + std::to_string(chunk));
}

uint64_t bits(double v) { return std::bit_cast<uint64_t>(v); }

TEST(StoreReadPairs, GivesTheValuesOfThePairsAskedForInTheirOrder) {
  TempDir dir;
  const auto path = dir / "a.db";
  const QTable table = migrated_table(grid_schema("grid", 1, 1000, 1100));  // 2.2M pairs
  { Store::open(path, Store::Access::kReadWrite).write("t", table, "{}"); }
  const Store store = Store::open(path, Store::Access::kReadOnly);
  // Both ends, both sides of a chunk's and of a block's boundary, a repeat, the last pair.
  const uint64_t n = table.schema.pair_count();
  const std::vector<uint64_t> pairs{0,      1,      kFloatChunk - 1, kFloatChunk, kBlock - 1,
                                    kBlock, kBlock, kBlock + 7,      n - 1};
  const PairValues all = store.read_pairs("t", pairs);
  ASSERT_EQ(all.q.size(), pairs.size());
  ASSERT_EQ(all.lo.size(), pairs.size());
  ASSERT_EQ(all.hi.size(), pairs.size());
  ASSERT_EQ(all.sources.size(), pairs.size());
  for (size_t i = 0; i < pairs.size(); ++i) {
    EXPECT_EQ(bits(all.q[i]), bits(table.q[pairs[i]])) << i;
    EXPECT_EQ(bits(all.lo[i]), bits(table.lo[pairs[i]])) << i;  // NaN payloads too
    EXPECT_EQ(bits(all.hi[i]), bits(table.hi[pairs[i]])) << i;
    EXPECT_EQ(all.sources[i], table.sources[pairs[i]]) << i;
  }
  // Only the fields asked for.
  const PairValues hi_only = store.read_pairs(
      "t", pairs, ReadOptions{.q = false, .lo = false, .sources = false, .pairs = {}});
  EXPECT_TRUE(hi_only.q.empty() && hi_only.lo.empty() && hi_only.sources.empty());
  ASSERT_EQ(hi_only.hi.size(), pairs.size());
  for (size_t i = 0; i < pairs.size(); ++i)
    EXPECT_EQ(bits(hi_only.hi[i]), bits(table.hi[pairs[i]]));
  // No pairs: nothing read.
  const PairValues none = store.read_pairs("t", {});
  EXPECT_TRUE(none.q.empty() && none.sources.empty());
}

TEST(StoreReadPairs, PlainTableHasOnlyQ) {
  TempDir dir;
  const auto path = dir / "a.db";
  const QTable table = plain_table(grid_schema("grid", 1, 10, 10));
  { Store::open(path, Store::Access::kReadWrite).write("t", table, "{}"); }
  const PairValues values =
      Store::open(path, Store::Access::kReadOnly).read_pairs("t", std::vector<uint64_t>{3, 199});
  ASSERT_EQ(values.q.size(), 2u);
  EXPECT_EQ(bits(values.q[0]), bits(table.q[3]));
  EXPECT_EQ(bits(values.q[1]), bits(table.q[199]));
  EXPECT_TRUE(values.lo.empty() && values.hi.empty() && values.sources.empty());
}

TEST(StoreReadPairs, RefusesUnorderedOrOutOfRangePairs) {
  TempDir dir;
  const auto path = dir / "a.db";
  { Store::open(path, Store::Access::kReadWrite).write("t", plain_table(five_chunks()), "{}"); }
  const Store store = Store::open(path, Store::Access::kReadOnly);
  const auto unordered = failure_of([&] { store.read_pairs("t", std::vector<uint64_t>{5, 4}); });
  EXPECT_EQ(unordered.kind, Error::Kind::kInvalid);
  EXPECT_EQ(unordered.message, path.string() +
                                   ": table 't': pair 4 is below the pair before it (pairs must "
                                   "be ascending)");
  const auto beyond = failure_of([&] { store.read_pairs("t", std::vector<uint64_t>{0, 2400000}); });
  EXPECT_EQ(beyond.kind, Error::Kind::kInvalid);
  EXPECT_EQ(beyond.message,
            path.string() + ": table 't': pair 2400000 is beyond its 2400000 pairs");
  EXPECT_EQ(failure_of([&] {
              store.read_pairs("t", std::vector<uint64_t>{1}, ReadOptions{.pairs = PairRange{}});
            }).kind,
            Error::Kind::kInvalid);
  EXPECT_EQ(failure_of([&] { store.read_pairs("nope", std::vector<uint64_t>{1}); }).kind,
            Error::Kind::kNotFound);
}

// A damaged chunk: read_pairs fails on it exactly as read() does when it needs it, and does not
// notice it (does not read it) when it does not.
TEST(StoreReadPairs, ReadsOnlyTheChunksOfThePairsAskedFor) {
  TempDir dir;
  const auto path = dir / "a.db";
  const QTable table = plain_table(five_chunks());
  { Store::open(path, Store::Access::kReadWrite).write("t", table, "{}"); }
  {
    RawDb raw(path);
    raw.flip_blob_byte("chunks", "data", rowid_of(path, "q", 2), 1000);
  }
  const Store store = Store::open(path, Store::Access::kReadOnly);
  const auto whole = failure_of([&] { store.read("t"); });
  EXPECT_EQ(whole.kind, Error::Kind::kCorruption);
  EXPECT_THAT(whole.message, HasSubstr("field q, chunk 2: checksum mismatch"));

  // Chunks 0, 1, 3 and 4 (chunk 1 and 3 are in the blocks of chunk 2: the block does not
  // decide, the chunk does).
  const std::vector<uint64_t> around{5, 2 * kFloatChunk - 1, 3 * kFloatChunk, 4 * kFloatChunk + 9};
  const PairValues values = store.read_pairs("t", around);
  ASSERT_EQ(values.q.size(), around.size());
  for (size_t i = 0; i < around.size(); ++i) EXPECT_EQ(bits(values.q[i]), bits(table.q[around[i]]));

  // A pair in chunk 2: the error of the whole read, word for word.
  const auto one = failure_of([&] {
    store.read_pairs("t", std::vector<uint64_t>{5, 2 * kFloatChunk + 1});
  });
  EXPECT_EQ(one.kind, whole.kind);
  EXPECT_EQ(one.message, whole.message);
}

TEST(StoreReadPairs, OtherFieldsAreNotRead) {
  TempDir dir;
  const auto path = dir / "a.db";
  const QTable table = migrated_table(grid_schema("grid", 1, 1000, 300));  // 600k pairs
  { Store::open(path, Store::Access::kReadWrite).write("t", table, "{}"); }
  {
    RawDb raw(path);
    raw.flip_blob_byte("chunks", "data", rowid_of(path, "lo", 0), 77);
    raw.flip_blob_byte("chunks", "data", rowid_of(path, "sources", 0), 77);
  }
  const Store store = Store::open(path, Store::Access::kReadOnly);
  const std::vector<uint64_t> pairs{10, 599999};
  const PairValues values = store.read_pairs(
      "t", pairs, ReadOptions{.lo = false, .hi = true, .sources = false, .pairs = {}});
  ASSERT_EQ(values.hi.size(), 2u);
  EXPECT_EQ(bits(values.hi[1]), bits(table.hi[599999]));
  const auto lo = failure_of([&] {
    store.read_pairs("t", pairs,
                     ReadOptions{.q = false, .hi = false, .sources = false, .pairs = {}});
  });
  EXPECT_EQ(lo.kind, Error::Kind::kCorruption);
  EXPECT_THAT(lo.message, HasSubstr("field lo, chunk 0: checksum mismatch"));
}

// Values that pass the checksum (a crafted file) are still checked like every read's.
TEST(StoreReadPairs, ChecksTheValuesItReads) {
  TempDir dir;
  const auto path = dir / "a.db";
  QTable table = plain_table(five_chunks());
  { Store::open(path, Store::Access::kReadWrite).write("t", table, "{}"); }
  {
    RawDb raw(path);
    auto data = raw.query_blob("SELECT data FROM chunks WHERE rowid = " +
                               std::to_string(rowid_of(path, "q", 3)));
    ASSERT_EQ(data.size(), size_t{4} << 20);
    const double nan = std::nan("");
    std::memcpy(data.data() + 8 * 100, &nan, 8);  // pair 3 * kFloatChunk + 100
    raw.set_chunk_data(rowid_of(path, "q", 3), data, [&] {
      char hex[17];
      std::snprintf(hex, sizeof hex, "%016llx",
                    static_cast<unsigned long long>(XXH3_64bits(data.data(), data.size())));
      return std::string(hex);
    }());
  }
  const Store store = Store::open(path, Store::Access::kReadOnly);
  EXPECT_EQ(store.read_pairs("t", std::vector<uint64_t>{3 * kFloatChunk + 99}).q.size(), 1u);
  const auto failure = failure_of([&] {
    store.read_pairs("t", std::vector<uint64_t>{3 * kFloatChunk + 50, 3 * kFloatChunk + 150});
  });
  EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
  EXPECT_THAT(failure.message, HasSubstr(path.string() + ": table 't': "));
}

}  // namespace
}  // namespace qmigrate::store_test
