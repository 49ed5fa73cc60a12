// A fixture for the tests of how one table's chunks are stored (codecs, format versions): a
// store file in a fresh directory, its chunks' codecs, and crafted damage expected as
// corruption.
#pragma once

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <zstd.h>

#include <string>
#include <vector>

#include "common/expect_error.h"
#include "store_test_util.h"

namespace qmigrate::store_test {

class StoreChunkTest : public ::testing::Test {
 protected:
  std::filesystem::path path() const { return dir_ / "a.db"; }
  // Writes a migrated table with the lineage of a two-source migration.
  WriteReport write(const std::string& name, const QTable& table, WriteOptions options = {}) {
    Store store = Store::open(path(), Store::Access::kReadWrite);
    return store.write(name, table, R"({"kind": "migration", "sources": [{}, {}]})", options);
  }
  Store reader() const { return Store::open(path(), Store::Access::kReadOnly); }
  std::string codecs(const std::string& name) const { return chunk_codecs(path(), name); }
  int64_t version() const { return RawDb(path()).query_int("PRAGMA user_version"); }

  // Reading `table` (with `options`) fails as corruption at `place` ("field lo, chunk 1") with
  // `problem` in one line, and verify() reports `count` problems, that one first.
  void expect_corruption_of(const std::string& table, const std::string& place,
                            const std::string& problem, const ReadOptions& options = {},
                            size_t count = 1) const {
    const testing_common::Failure failure =
        testing_common::failure_of([&] { reader().read(table, options); });
    EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
    EXPECT_THAT(failure.message, ::testing::StartsWith(path().string() + ": table '" + table +
                                                       "', " + place + ": " + problem));
    EXPECT_EQ(failure.message.find('\n'), std::string::npos);
    const VerifyReport report = reader().verify();
    ASSERT_EQ(report.problems.size(), count) << report.problems.back();
    EXPECT_THAT(report.problems[0], ::testing::HasSubstr(place + ": " + problem));
  }

  TempDir dir_;
};

// Replaces the data of a 4 MiB chunk of `db` by a valid zstd frame of 8 bytes fewer zeros,
// with a valid checksum: only its content size is wrong.
inline void set_short_frame(const std::filesystem::path& db, int64_t rowid) {
  const std::vector<unsigned char> zeros((uint64_t{4} << 20) - 8);
  std::vector<unsigned char> frame(ZSTD_compressBound(zeros.size()));
  frame.resize(ZSTD_compress(frame.data(), frame.size(), zeros.data(), zeros.size(), 1));
  RawDb(db).set_chunk_data(rowid, frame, checksum_of(frame));
}

}  // namespace qmigrate::store_test
