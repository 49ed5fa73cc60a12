// lo and hi chunks stored as the XOR of q's chunk (codec 4, format version 5): chosen where they
// differ from q in a few values or in constant stretches (a migration's uncovered pairs), read
// back bit-exact through every reader, never combined with a q computed from them, the file's
// version raised only when one is written, and crafted chunks refused as corruption.
#include <cmath>
#include <limits>
#include <random>

#include "store_chunk_test.h"

namespace qmigrate::store_test {
namespace {

// 600k pairs: chunks 0 (524,288 pairs) and 1 of each float64 field, one chunk of sources.
Schema grid() { return grid_schema("grid", 1, 1000, 300); }
constexpr size_t kChunkPairs = size_t{1} << 19;
const double kNan = std::numeric_limits<double>::quiet_NaN();

void uncover(QTable& t, size_t i) {
  t.q[i] = 0.0;  // the default start value
  t.lo[i] = t.hi[i] = kNan;
  t.sources[i] = 0;
}

// An exact migration (lo = hi = q) with random q and an uncovered pair every `gap` pairs.
QTable exact_table(uint32_t seed, size_t gap) {
  QTable t = plain_table(grid(), seed);
  t.lo = t.q;
  t.hi = t.q;
  t.sources.assign(t.q.size(), 1);
  for (size_t i = gap - 1; i < t.q.size(); i += gap) uncover(t, i);
  return t;
}

class StoreXor : public StoreChunkTest {
 protected:
  int64_t rowid(const std::string& field, int chunk) {
    return chunk_rowid(path(), "x", field, chunk);
  }
  int64_t stored_bytes(const std::string& field) {
    return RawDb(path()).query_int("SELECT sum(length(data)) FROM chunks WHERE field = '" + field +
                                   "'");
  }
};

TEST_F(StoreXor, ChunksNearQAreStoredAsTheirXorAndEveryReaderGivesTheSameBits) {
  const QTable table = exact_table(1, 997);
  write("x", table);
  EXPECT_EQ(codecs("x"), "q0:0 q1:0 lo0:4 lo1:4 hi0:4 hi1:4 sources0:1");
  EXPECT_EQ(version(), 5);
  EXPECT_LT(stored_bytes("lo"), 20000);  // 601 uncovered pairs, against 4.8 MB raw

  Store store = reader();
  EXPECT_TRUE(same_table(store.read("x"), table));
  const ReadOptions lo_only{.q = false, .lo = true, .hi = false, .sources = false, .pairs = {}};
  const QTable lo = store.read("x", lo_only);
  EXPECT_TRUE(same_bits(lo.lo, table.lo));
  EXPECT_TRUE(lo.q.empty());
  const std::vector<uint64_t> pairs = {
      0, 995, 996, 997, kChunkPairs - 1, kChunkPairs, table.q.size() - 1};
  const PairValues values = store.read_pairs("x", pairs, {});
  ASSERT_EQ(values.lo.size(), pairs.size());
  for (size_t i = 0; i < pairs.size(); ++i) {
    EXPECT_EQ(std::bit_cast<uint64_t>(values.lo[i]), std::bit_cast<uint64_t>(table.lo[pairs[i]]));
    EXPECT_EQ(std::bit_cast<uint64_t>(values.hi[i]), std::bit_cast<uint64_t>(table.hi[pairs[i]]));
  }
  std::vector<double> streamed;
  store.for_each_block("x", lo_only, [&](const PairBlock& block) {
    streamed.insert(streamed.end(), block.lo.begin(), block.lo.end());
  });
  EXPECT_TRUE(same_bits(streamed, table.lo));
  const VerifyReport verified = store.verify();
  EXPECT_TRUE(verified.ok()) << verified.problems.front();
  EXPECT_EQ(verified.chunks_checked, 7u);
}

TEST_F(StoreXor, OnlyChunksNearQAreStoredSo) {
  QTable table = exact_table(2, 997);
  // Chunk 0 of lo: every third value differs from q (each run of 4,096 values has more than
  // 1,024 changes of the XOR): stored as it is. Chunk 0 of hi: a stretch of 100,000 uncovered
  // pairs, NaN against 0.0, is one constant XOR: still near.
  for (size_t i = 0; i < kChunkPairs; i += 3)
    if (table.sources[i] != 0) table.lo[i] = std::nextafter(table.q[i], -1e300);
  for (size_t i = 200000; i < 300000; ++i) uncover(table, i);
  write("x", table);
  EXPECT_EQ(codecs("x"), "q0:0 q1:0 lo0:0 lo1:4 hi0:4 hi1:4 sources0:1");
  EXPECT_TRUE(same_table(reader().read("x"), table));

  // Uncovered in its first half: q is mostly the default there (compressed), lo and hi XOR to
  // a constant.
  QTable half = exact_table(3, 997);
  for (size_t i = 0; i < 300000; ++i) uncover(half, i);
  write("half", half);
  EXPECT_EQ(codecs("half"), "q0:1 q1:0 lo0:4 lo1:4 hi0:4 hi1:4 sources0:1");
  EXPECT_TRUE(same_table(reader().read("half"), half));
  EXPECT_TRUE(reader().verify().ok());
}

TEST_F(StoreXor, QNearItsIntervalIsStoredNotComputedFromIt) {
  // q is the midrange of lo and hi everywhere, and lo and hi equal q but at a few pairs: q is
  // stored and they are its XOR (cheaper than two arrays, and q cannot depend on them).
  QTable table = exact_table(4, size_t{1} << 30);  // covered everywhere
  for (size_t i = 7; i < table.q.size(); i += 1009) {
    table.lo[i] = table.q[i] - 1;
    table.hi[i] = table.q[i] + 1;
    const double sum = table.lo[i] + table.hi[i];
    table.q[i] = std::isfinite(sum) ? sum / 2 : table.lo[i] / 2 + table.hi[i] / 2;
  }
  write("x", table);
  EXPECT_EQ(codecs("x"), "q0:0 q1:0 lo0:4 lo1:4 hi0:4 hi1:4 sources0:1");
  EXPECT_TRUE(same_table(reader().read("x"), table));
  EXPECT_TRUE(reader().verify().ok());
}

TEST_F(StoreXor, OtherTablesKeepTheFileBelowVersion5AndAFailedWriteKeepsIt) {
  const QTable table = exact_table(5, 997);
  QTable exact{table.schema, table.q, table.q, table.q, std::vector<uint32_t>(table.q.size(), 1)};
  write("exact", exact);
  write("plain", plain_table(grid(), 3));
  EXPECT_EQ(version(), 2);
  QTable bad = table;
  bad.sources[5] = 7;  // more than its lineage's 2 sources
  EXPECT_THROW(write("bad", bad), Error);
  EXPECT_EQ(version(), 2);
  write("x", table);
  EXPECT_EQ(version(), 5);
  EXPECT_TRUE(reader().verify().ok());
}

// An agent's save rewrites only the chunks that changed: when learning moves q, the XOR of a lo
// chunk that did not move changes with it.
TEST_F(StoreXor, RewritingOnlyChangedChunksFollowsQ) {
  QTable table = exact_table(6, 997);
  write("x", table);
  const size_t moved = kChunkPairs + 5;  // covered
  table.q[moved] += 0.25;
  table.hi[moved] = table.q[moved];  // hi follows q (its XOR stays), lo does not (its XOR moves)
  const WriteReport report = write("x", table, {.replace = true, .only_changed_chunks = true});
  EXPECT_EQ(codecs("x"), "q0:0 q1:0 lo0:4 lo1:4 hi0:4 hi1:4 sources0:1");
  EXPECT_EQ(report.chunks_unchanged, 5u);  // q0, lo0, hi0, hi1, sources0
  EXPECT_EQ(report.chunks_written, 2u);    // q1 and lo1
  EXPECT_TRUE(same_table(reader().read("x"), table));
}

class StoreXorDamage : public StoreXor {
 protected:
  void SetUp() override { write("x", exact_table(8, 997)); }
  void expect_corruption(const std::string& place, const std::string& problem,
                         const ReadOptions& options = {}, size_t count = 1) {
    expect_corruption_of("x", place, problem, options, count);
  }
  const ReadOptions lo_only{.q = false, .lo = true, .hi = false, .sources = false, .pairs = {}};
};

TEST_F(StoreXorDamage, DamagedFrameIsCaughtByItsChecksum) {
  RawDb(path()).flip_blob_byte("chunks", "data", rowid("lo", 0), 20);
  expect_corruption("field lo, chunk 0", "checksum mismatch (stored ", lo_only);
}

TEST_F(StoreXorDamage, DamagedQChunkIsNamedWhenOnlyLoIsRead) {
  RawDb(path()).flip_blob_byte("chunks", "data", rowid("q", 1), 40);
  expect_corruption("field q, chunk 1", "checksum mismatch (stored ", lo_only);
}

TEST_F(StoreXorDamage, FrameOfAnotherLengthIsCorruption) {
  set_short_frame(path(), rowid("hi", 0));
  expect_corruption("field hi, chunk 0", "zstd frame content size 4194296, expected 4194304");
}

TEST_F(StoreXorDamage, XorOutsideLoAndHiIsUnknown) {
  RawDb(path()).exec("UPDATE chunks SET codec = 4 WHERE rowid = " +
                     std::to_string(rowid("sources", 0)));
  expect_corruption("field sources, chunk 0", "unknown codec 4");
}

TEST_F(StoreXorDamage, XorInAVersion4FileIsUnknown) {
  RawDb(path()).exec("PRAGMA user_version = 4");
  expect_corruption("field lo, chunk 0", "unknown codec 4", {}, 2);  // and hi's
}

TEST_F(StoreXorDamage, XorLongerThanItsChunkIsRefusedBeforeReading) {
  RawDb(path()).exec("UPDATE chunks SET data = data || zeroblob(5000000) WHERE rowid = " +
                     std::to_string(rowid("lo", 0)));
  expect_corruption("field lo, chunk 0", "length ");
}

TEST_F(StoreXorDamage, XorWithAComputedQIsCorruption) {
  // q computed from lo, and lo from q: a cycle, refused before anything is read.
  RawDb(path()).exec("UPDATE chunks SET codec = 3, data = x'', checksum = '' WHERE rowid = " +
                     std::to_string(rowid("q", 1)));
  expect_corruption("field lo, chunk 1", "invalid XOR with field q's chunk", {}, 2);  // and hi's
}

}  // namespace
}  // namespace qmigrate::store_test
