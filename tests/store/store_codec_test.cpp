// Compressed payload chunks (codec 1 = zstd): round trips bit-exact whatever the codec, the
// codec chosen per chunk, and crafted chunks whose checksum passes but whose zstd data or
// lengths do not fit the schema: all Error(kCorruption) naming the place, never data.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <xxhash.h>
#include <zstd.h>

#include <cinttypes>
#include <cstdio>

#include "common/expect_error.h"
#include "store_chunk_test.h"

namespace qmigrate::store_test {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;

// XXH3-128 over the raw little-endian payload, fields q, lo, hi, sources (the content hash).
std::string raw_content_hash(const QTable& t) {
  XXH3_state_t* state = XXH3_createState();
  XXH3_128bits_reset(state);
  XXH3_128bits_update(state, t.q.data(), t.q.size() * 8);
  XXH3_128bits_update(state, t.lo.data(), t.lo.size() * 8);
  XXH3_128bits_update(state, t.hi.data(), t.hi.size() * 8);
  XXH3_128bits_update(state, t.sources.data(), t.sources.size() * 4);
  const XXH128_hash_t hash = XXH3_128bits_digest(state);
  XXH3_freeState(state);
  return hex64(hash.high64) + hex64(hash.low64);
}

// Like a migrated table: a few hundred distinct values in a pattern that repeats every 3000
// pairs, uncovered pairs (NaN bounds, source count 0) in runs.
QTable pattern_table(const Schema& schema) {
  QTable t{schema, {}, {}, {}, {}};
  const size_t n = schema.pair_count();
  t.q.resize(n);
  t.lo.resize(n);
  t.hi.resize(n);
  t.sources.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const size_t j = i % 3000;
    if (j % 500 < 40) {
      t.q[i] = 0.0;
      t.lo[i] = from_bits(0x7ff8000000000000ULL);
      t.hi[i] = from_bits(0x7ff8000000000000ULL);
      t.sources[i] = 0;
    } else {
      t.lo[i] = static_cast<double>(j % 300) * 0.125 - 10.0;
      t.hi[i] = t.lo[i] + static_cast<double>(j % 7);
      t.q[i] = (t.lo[i] + t.hi[i]) / 2;
      t.sources[i] = 1;
    }
  }
  return t;
}

QTable constant_table(const Schema& schema, double value) {
  const size_t n = schema.pair_count();
  return QTable{schema, std::vector<double>(n, value), std::vector<double>(n, value),
                std::vector<double>(n, value), std::vector<uint32_t>(n, 1)};
}

// Covered by no source: q the default, lo and hi NaN (with a payload), sources 0.
QTable uncovered_table(const Schema& schema) {
  const size_t n = schema.pair_count();
  const double nan = from_bits(0x7ff8000000abcdefULL);
  return QTable{schema, std::vector<double>(n, 0.0), std::vector<double>(n, nan),
                std::vector<double>(n, nan), std::vector<uint32_t>(n, 0)};
}

using testing_common::Failure;
using testing_common::failure_of;

// 600k pairs: 2 chunks per float64 field (4 MiB and 605,696 bytes), 1 of sources.
Schema grid() { return grid_schema("grid", 1, 1000, 300); }

class StoreCodec : public ::testing::Test {
 protected:
  std::filesystem::path path() const { return dir_ / "a.db"; }
  void write(const std::string& name, const QTable& table) {
    Store store = Store::open(path(), Store::Access::kReadWrite);
    store.write(name, table, "{}");
  }
  QTable read(const std::string& name) {
    return Store::open(path(), Store::Access::kReadOnly).read(name);
  }
  std::string codecs(const std::string& name) { return chunk_codecs(path(), name); }
  int64_t rowid(const std::string& field, int chunk) {
    return chunk_rowid(path(), "p", field, chunk);
  }
  Failure read_failure() {
    return failure_of([&] { read("p"); });
  }
  VerifyReport verify() { return Store::open(path(), Store::Access::kReadOnly).verify(); }

  TempDir dir_;
};

TEST_F(StoreCodec, CompressibleTablesRoundTripBitExactAndAreStoredCompressed) {
  const QTable pattern = pattern_table(grid());
  const QTable zeros = constant_table(grid(), 0.0);
  const QTable nans = uncovered_table(grid());
  write("pattern", pattern);
  write("zeros", zeros);
  write("nans", nans);
  EXPECT_TRUE(same_table(read("pattern"), pattern));
  EXPECT_TRUE(same_table(read("zeros"), zeros));
  EXPECT_TRUE(same_table(read("nans"), nans));
  EXPECT_EQ(codecs("pattern"), "q0:1 q1:1 lo0:1 lo1:1 hi0:1 hi1:1 sources0:1");
  // Uncovered everywhere: lo and hi (NaN) against q (the default) XOR to a constant.
  EXPECT_EQ(codecs("nans"), "q0:1 q1:1 lo0:4 lo1:4 hi0:4 hi1:4 sources0:1");
  // lo and hi equal to q bit for bit are stored as references to q's chunks.
  EXPECT_EQ(codecs("zeros"), "q0:1 q1:1 lo0:2 lo1:2 hi0:2 hi1:2 sources0:1");
  // The content hash is over the raw bytes, whatever the codec.
  Store store = Store::open(path(), Store::Access::kReadOnly);
  EXPECT_EQ(store.find("pattern")->content_hash, raw_content_hash(pattern));
  EXPECT_EQ(store.find("nans")->content_hash, raw_content_hash(nans));
  const VerifyReport report = store.verify();
  EXPECT_TRUE(report.ok()) << report.problems.front();
  EXPECT_EQ(report.chunks_checked, 17u);  // the 4 references are checked through q's chunks
  // And the file is small: 600k pairs are 16.8 MB of payload.
  EXPECT_LT(std::filesystem::file_size(path()), uint64_t{4} << 20);
}

TEST_F(StoreCodec, RandomContentIsStoredRaw) {
  QTable random = plain_table(grid(), 7);
  write("random", random);
  EXPECT_EQ(codecs("random"), "q0:0 q1:0");
  EXPECT_TRUE(same_table(read("random"), random));
  EXPECT_EQ(Store::open(path(), Store::Access::kReadOnly).find("random")->content_hash,
            raw_content_hash(QTable{random.schema, random.q, {}, {}, {}}));
  // A tiny table is kept raw too: a zstd frame would not save anything.
  write("tiny", constant_table(grid_schema("tiny", 1, 2, 2), 1.0));
  EXPECT_EQ(codecs("tiny"), "q0:0 lo0:2 hi0:2 sources0:0");  // lo, hi: references to q
  EXPECT_TRUE(verify().ok());
}

// A compact (exact) migrated table is stored as its full form: the same file content, lo and hi
// as references to q, the constant sources compressed; reads give the full form.
TEST_F(StoreCodec, CompactTableIsStoredAsItsFullForm) {
  QTable random = plain_table(grid(), 11);
  QTable compact{random.schema, random.q, {}, {}, {}, 2};
  ASSERT_TRUE(compact.migrated() && compact.compact());
  QTable full = compact;
  expand(full);
  ASSERT_FALSE(full.compact());
  EXPECT_EQ(full.sources, std::vector<uint32_t>(full.q.size(), 2u));
  WriteReport report;
  {
    Store store = Store::open(path(), Store::Access::kReadWrite);
    report = store.write("compact", compact, "{}");
    store.write("full", full, "{}");
  }
  EXPECT_EQ(report.chunks_shared, 4u);
  EXPECT_EQ(report.chunks_written, 3u);  // q's 2 chunks raw, one of sources compressed
  EXPECT_EQ(codecs("compact"), "q0:0 q1:0 lo0:2 lo1:2 hi0:2 hi1:2 sources0:1");
  EXPECT_EQ(codecs("compact"), codecs("full"));
  const QTable back = read("compact");
  EXPECT_FALSE(back.compact());
  EXPECT_TRUE(same_table(back, full));
  Store store = Store::open(path(), Store::Access::kReadOnly);
  EXPECT_EQ(store.find("compact")->content_hash, raw_content_hash(full));
  EXPECT_EQ(store.find("compact")->content_hash, store.find("full")->content_hash);
  EXPECT_TRUE(store.verify().ok());
}

// A compact table whose source count the lineage does not allow is refused like a full one.
TEST_F(StoreCodec, CompactTableWithTooManySourcesIsRefused) {
  QTable compact{grid(), std::vector<double>(grid().pair_count(), 1.0), {}, {}, {}, 3};
  Store store = Store::open(path(), Store::Access::kReadWrite);
  const Failure failure = failure_of(
      [&] { store.write("c", compact, R"({"kind": "migration", "sources": [{}, {}]})"); });
  EXPECT_EQ(failure.kind, Error::Kind::kInvalid);
  EXPECT_THAT(
      failure.message,
      HasSubstr("not written: every pair has a source count of 3, more than the 2 sources"));
  EXPECT_FALSE(store.find("c"));
}

class StoreCodecDamage : public StoreCodec {
 protected:
  void SetUp() override {
    write("p", pattern_table(grid()));
    write("other", constant_table(grid_schema("other", 1, 3, 3), 2.0));
  }
  void expect_corruption(const std::string& place, const std::string& problem) {
    const Failure failure = read_failure();
    EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
    EXPECT_THAT(failure.message,
                StartsWith(path().string() + ": table 'p', " + place + ": " + problem));
    EXPECT_EQ(failure.message.find('\n'), std::string::npos);
    const VerifyReport report = verify();
    ASSERT_EQ(report.problems.size(), 1u);
    EXPECT_THAT(report.problems[0], HasSubstr(place + ": " + problem));
    EXPECT_NO_THROW(Store::open(path(), Store::Access::kReadOnly).read("other"));
  }
};

TEST_F(StoreCodecDamage, FlippedByteInACompressedChunkIsCaughtByTheChecksum) {
  {
    RawDb raw(path());
    ASSERT_GT(raw.query_int("SELECT length(data) FROM chunks WHERE rowid = " +
                            std::to_string(rowid("lo", 0))),
              100);
    raw.flip_blob_byte("chunks", "data", rowid("lo", 0), 50);
  }
  expect_corruption("field lo, chunk 0", "checksum mismatch (stored ");
}

TEST_F(StoreCodecDamage, FrameClaimingAnotherContentSizeIsCorruption) {
  set_short_frame(path(), rowid("hi", 0));
  expect_corruption("field hi, chunk 0", "zstd frame content size 4194296, expected 4194304");
}

TEST_F(StoreCodecDamage, TruncatedFrameWithAValidChecksumIsCorruption) {
  {
    RawDb raw(path());
    auto data =
        raw.query_blob("SELECT data FROM chunks WHERE rowid = " + std::to_string(rowid("q", 1)));
    ASSERT_GT(data.size(), 20u);
    data.resize(data.size() - 5);
    raw.set_chunk_data(rowid("q", 1), data, checksum_of(data));
  }
  expect_corruption("field q, chunk 1", "invalid zstd frame");
}

TEST_F(StoreCodecDamage, TrailingBytesAfterTheFrameAreCorruption) {
  {
    RawDb raw(path());
    auto data =
        raw.query_blob("SELECT data FROM chunks WHERE rowid = " + std::to_string(rowid("q", 1)));
    data.insert(data.end(), 16, 0);
    raw.set_chunk_data(rowid("q", 1), data, checksum_of(data));
  }
  expect_corruption("field q, chunk 1", "zstd frame of ");
}

TEST_F(StoreCodecDamage, UnknownCodecIsCorruption) {
  {
    RawDb raw(path());
    raw.exec("UPDATE chunks SET codec = 2 WHERE rowid = " + std::to_string(rowid("sources", 0)));
  }
  expect_corruption("field sources, chunk 0", "unknown codec 2");
}

TEST_F(StoreCodecDamage, RawLengthMismatchIsCorruption) {
  {
    RawDb raw(path());
    raw.exec("UPDATE chunks SET bytes = bytes - 8 WHERE rowid = " + std::to_string(rowid("lo", 1)));
  }
  expect_corruption("field lo, chunk 1", "length ");
  const Failure failure = read_failure();
  EXPECT_THAT(failure.message, HasSubstr(" (zstd), recorded 605688, expected 605696"));
}

TEST_F(StoreCodecDamage, CompressedChunkMarkedRawIsCorruption) {
  {
    RawDb raw(path());
    raw.exec("UPDATE chunks SET codec = 0 WHERE rowid = " + std::to_string(rowid("q", 0)));
  }
  expect_corruption("field q, chunk 0", "length ");
}

TEST_F(StoreCodecDamage, RawChunkMarkedCompressedIsCorruption) {
  {
    // A raw chunk of random bytes, then claimed to be zstd: its checksum passes, the frame does
    // not.
    Store store = Store::open(path(), Store::Access::kReadWrite);
    store.write("p", plain_table(grid(), 3), "{}", {.replace = true});
  }
  {
    RawDb raw(path());
    raw.exec("UPDATE chunks SET codec = 1 WHERE rowid = " + std::to_string(rowid("q", 0)));
  }
  expect_corruption("field q, chunk 0", "invalid zstd frame");
}

TEST_F(StoreCodecDamage, LongerThanRawCompressedChunkIsRefusedBeforeReading) {
  {
    RawDb raw(path());
    raw.exec("UPDATE chunks SET data = data || zeroblob(700000) WHERE rowid = " +
             std::to_string(rowid("hi", 1)));
  }
  expect_corruption("field hi, chunk 1", "length ");
}

}  // namespace
}  // namespace qmigrate::store_test
