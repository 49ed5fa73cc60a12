// q chunks stored as the midrange of their lo and hi chunks (codec 3, format version 3): chosen
// only where they reproduce q bit for bit, read back bit-exact through every reader, the file's
// version raised only when one is written, and crafted references refused as corruption.
#include <cmath>
#include <limits>
#include <random>

#include "store_chunk_test.h"

namespace qmigrate::store_test {
namespace {

using testing_common::Failure;
using testing_common::failure_of;

// The format's midrange, written out again: (lo + hi) / 2, or lo/2 + hi/2 when the sum overflows.
double midrange(double lo, double hi) {
  const double sum = lo + hi;
  return std::isfinite(sum) ? sum / 2 : lo / 2 + hi / 2;
}

// 600k pairs: chunks 0 (524,288 pairs) and 1 of each float64 field, one chunk of sources.
Schema grid() { return grid_schema("grid", 1, 1000, 300); }
constexpr size_t kChunkPairs = size_t{1} << 19;
const ReadOptions kQOnly{.q = true, .lo = false, .hi = false, .sources = false, .pairs = {}};

// A migrated table whose q is the midrange of random intervals, including the extremes where
// lo + hi overflows, signed zeros, denormals and one-valued intervals.
QTable midrange_table(uint32_t seed) {
  const Schema schema = grid();
  const size_t n = schema.pair_count();
  QTable t{schema, std::vector<double>(n), std::vector<double>(n), std::vector<double>(n),
           std::vector<uint32_t>(n)};
  std::mt19937_64 random(seed);
  std::uniform_real_distribution<double> value(-100.0, 100.0);
  const double max = std::numeric_limits<double>::max();
  const double denormal = std::numeric_limits<double>::denorm_min();
  const double special[][2] = {
      {max, max},  {-max, -max}, {max / 2, max},  {-0.0, -0.0},
      {-0.0, 0.0}, {0.0, 0.0},   {0.0, denormal}, {-denormal, 3 * denormal},
      {-max, max}, {1.5, 1.5}};
  for (size_t i = 0; i < n; ++i) {
    double lo = value(random);
    double hi = lo + std::abs(value(random));
    if (i % 1001 < std::size(special)) {
      lo = special[i % 1001][0];
      hi = special[i % 1001][1];
    }
    t.lo[i] = lo;
    t.hi[i] = hi;
    t.q[i] = midrange(lo, hi);
    t.sources[i] = 1 + static_cast<uint32_t>(i % 2);
  }
  return t;
}

class StoreMidrange : public StoreChunkTest {
 protected:
  int64_t rowid(const std::string& field, int chunk) {
    return chunk_rowid(path(), "m", field, chunk);
  }
};

TEST_F(StoreMidrange, MidrangeChunksAreNotStoredAndEveryReaderGivesTheSameBits) {
  QTable table = midrange_table(1);
  // Chunk 1 of q is no midrange at one pair (one ulp off): it is stored.
  table.q[kChunkPairs + 77] = std::nextafter(table.q[kChunkPairs + 77], 1e300);
  const WriteReport report = write("m", table);
  EXPECT_EQ(report.chunks_derived, 1u);
  EXPECT_EQ(codecs("m"), "q0:3 q1:0 lo0:0 lo1:0 hi0:0 hi1:0 sources0:1");
  EXPECT_EQ(version(), 3);

  Store store = reader();
  EXPECT_TRUE(same_table(store.read("m"), table));
  const QTable q_only = store.read("m", kQOnly);
  EXPECT_TRUE(same_bits(q_only.q, table.q));
  EXPECT_TRUE(q_only.lo.empty());
  const std::vector<uint64_t> pairs = {0,
                                       1000,
                                       1001,
                                       1005,
                                       1009,
                                       kChunkPairs - 1,
                                       kChunkPairs,
                                       kChunkPairs + 77,
                                       table.q.size() - 1};
  const PairValues values = store.read_pairs("m", pairs, kQOnly);
  ASSERT_EQ(values.q.size(), pairs.size());
  for (size_t i = 0; i < pairs.size(); ++i)
    EXPECT_EQ(std::bit_cast<uint64_t>(values.q[i]), std::bit_cast<uint64_t>(table.q[pairs[i]]));
  std::vector<double> streamed;
  store.for_each_block("m", kQOnly, [&](const PairBlock& block) {
    streamed.insert(streamed.end(), block.q.begin(), block.q.end());
  });
  EXPECT_TRUE(same_bits(streamed, table.q));
  const VerifyReport verified = store.verify();
  EXPECT_TRUE(verified.ok()) << verified.problems.front();
  EXPECT_EQ(verified.chunks_checked, 6u);  // q's chunk 0 is checked through lo's and hi's
}

TEST_F(StoreMidrange, OtherTablesKeepTheFileAtVersion2) {
  QTable table = midrange_table(2);
  QTable exact{table.schema, table.q, table.q, table.q, table.sources};  // lo = hi = q
  QTable max_estimate = table;
  max_estimate.q = table.hi;  // hi chunks are references to q's
  write("exact", exact);
  write("max", max_estimate);
  write("plain", plain_table(grid(), 3));
  EXPECT_EQ(version(), 2);
  EXPECT_EQ(codecs("exact"), "q0:0 q1:0 lo0:2 lo1:2 hi0:2 hi1:2 sources0:1");
  EXPECT_EQ(codecs("max"), "q0:0 q1:0 lo0:0 lo1:0 hi0:2 hi1:2 sources0:1");
  EXPECT_TRUE(same_table(reader().read("max"), max_estimate));
  // A write that fails keeps the version: the raise is part of its transaction.
  QTable bad = table;
  bad.sources[5] = 7;  // more than its lineage's 2 sources
  EXPECT_THROW(write("bad", bad), Error);
  EXPECT_EQ(version(), 2);
  write("m", table);
  EXPECT_EQ(version(), 3);
  EXPECT_EQ(codecs("m"), "q0:3 q1:3 lo0:0 lo1:0 hi0:0 hi1:0 sources0:1");
  EXPECT_TRUE(reader().verify().ok());
}

// An agent's save rewrites only the chunks that changed: a chunk of q that learning moved off
// the midrange is stored again, the one still on it stays a reference.
TEST_F(StoreMidrange, RewritingOnlyChangedChunksKeepsOrStoresQ) {
  QTable table = midrange_table(4);
  write("m", table);
  table.q[kChunkPairs + 5] += 0.25;
  const WriteReport report = write("m", table, {.replace = true, .only_changed_chunks = true});
  EXPECT_EQ(codecs("m"), "q0:3 q1:0 lo0:0 lo1:0 hi0:0 hi1:0 sources0:1");
  EXPECT_EQ(report.chunks_unchanged, 6u);
  EXPECT_EQ(report.chunks_written, 1u);
  EXPECT_TRUE(same_table(reader().read("m"), table));
  table.q[kChunkPairs + 5] -= 0.25;  // back on the midrange
  write("m", table, {.replace = true, .only_changed_chunks = true});
  EXPECT_EQ(codecs("m"), "q0:3 q1:3 lo0:0 lo1:0 hi0:0 hi1:0 sources0:1");
  EXPECT_TRUE(same_table(reader().read("m"), table));
}

class StoreMidrangeDamage : public StoreMidrange {
 protected:
  void SetUp() override { write("m", midrange_table(5)); }
  void expect_corruption(const std::string& place, const std::string& problem,
                         const ReadOptions& options = {}) {
    expect_corruption_of("m", place, problem, options);
  }
};

TEST_F(StoreMidrangeDamage, DamagedLoChunkIsNamedWhenOnlyQIsRead) {
  RawDb(path()).flip_blob_byte("chunks", "data", rowid("hi", 0), 40);
  expect_corruption("field hi, chunk 0", "checksum mismatch (stored ", kQOnly);
  RawDb(path()).flip_blob_byte("chunks", "data", rowid("hi", 0), 40);  // repaired
  RawDb(path()).flip_blob_byte("chunks", "data", rowid("lo", 1), 40);
  expect_corruption("field lo, chunk 1", "checksum mismatch (stored ");
}

TEST_F(StoreMidrangeDamage, MidrangeCodecOutsideQIsUnknown) {
  RawDb(path()).exec("UPDATE chunks SET codec = 3 WHERE rowid = " + std::to_string(rowid("lo", 1)));
  expect_corruption("field lo, chunk 1", "unknown codec 3");
}

TEST_F(StoreMidrangeDamage, MidrangeCodecInATrainedTableIsUnknown) {
  // A trained table has no lo and hi to compute q from.
  write("trained", plain_table(grid(), 9));
  RawDb(path()).exec("UPDATE chunks SET codec = 3, data = x'', checksum = '' WHERE rowid = " +
                     std::to_string(chunk_rowid(path(), "trained", "q", 0)));
  const Failure failure = failure_of([&] { reader().read("trained"); });
  EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
  EXPECT_EQ(failure.message,
            path().string() + ": table 'trained', field q, chunk 0: unknown codec 3");
  EXPECT_TRUE(same_table(reader().read("m"), midrange_table(5)));  // the other table reads
}

TEST_F(StoreMidrangeDamage, MidrangeCodecInAVersion2FileIsUnknown) {
  RawDb(path()).exec("PRAGMA user_version = 2");
  expect_corruption("field q, chunk 0", "unknown codec 3");
}

TEST_F(StoreMidrangeDamage, MidrangeChunkWithDataIsCorruption) {
  RawDb(path()).exec("UPDATE chunks SET data = x'00' WHERE rowid = " +
                     std::to_string(rowid("q", 1)));
  expect_corruption("field q, chunk 1",
                    "invalid midrange chunk (data of length 1, checksum '', recorded 605696; "
                    "expected 0, '' and 605696)");
}

TEST_F(StoreMidrangeDamage, MidrangeChunkWhoseLoRefersToItIsCorruption) {
  // lo would be q's chunk, and q the midrange of lo: a cycle, refused before anything is read.
  RawDb(path()).exec("UPDATE chunks SET codec = 2, data = x'', checksum = '' WHERE rowid = " +
                     std::to_string(rowid("lo", 0)));
  expect_corruption("field q, chunk 0", "invalid midrange chunk (its lo or hi chunk refers to it)");
}

}  // namespace
}  // namespace qmigrate::store_test
