// Damaged, foreign and crafted files: every one is refused with Error and one sentence naming
// the file and the place; damaged bytes are never returned as data.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string.h>  // memmem

#include <algorithm>

#include "common/expect_error.h"
#include "store_test_util.h"

namespace qmigrate::store_test {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;

using testing_common::Failure;
using testing_common::failure_of;

// One sentence: no line breaks, no trailing period.
void expect_sentence(const std::string& message) {
  EXPECT_EQ(message.find('\n'), std::string::npos) << message;
  EXPECT_FALSE(message.empty());
  if (!message.empty()) {
    EXPECT_NE(message.back(), '.') << message;
  }
}

class StoreDamage : public ::testing::Test {
 protected:
  void SetUp() override {
    table_ = migrated_table(
        grid_schema("grid", 1, 1000, 300));  // 600k pairs, 2 chunks per float64 field
    Store store = Store::open(path(), Store::Access::kReadWrite);
    store.write("grid@1", table_, "{}");
    store.write("small", plain_table(grid_schema("small", 1, 3, 3)), "{}");
  }
  std::filesystem::path path() const { return dir_ / "a.db"; }

  Failure read_failure(const std::string& table = "grid@1") {
    return failure_of([&] {
      Store store = Store::open(path(), Store::Access::kReadOnly);
      store.read(table);
    });
  }
  VerifyReport verify_report() {
    Store store = Store::open(path(), Store::Access::kReadOnly);
    return store.verify();
  }

  TempDir dir_;
  QTable table_;
};

TEST_F(StoreDamage, FlippedPayloadByteIsCorruptionNamingThePlace) {
  {
    RawDb raw(path());
    const int64_t rowid = raw.query_int(
        "SELECT c.rowid FROM chunks c JOIN tables t ON t.id = c.table_id WHERE t.name = 'grid@1' "
        "AND field = 'hi' "
        "AND chunk = 1");
    raw.flip_blob_byte("chunks", "data", rowid, 12345);
  }
  const Failure failure = read_failure();
  EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
  EXPECT_THAT(failure.message,
              StartsWith(path().string() +
                         ": table 'grid@1', field hi, chunk 1: checksum mismatch (stored "));
  expect_sentence(failure.message);
  // The other table is still readable, and verify reports rather than throws.
  EXPECT_NO_THROW(Store::open(path(), Store::Access::kReadOnly).read("small"));
  const VerifyReport report = verify_report();
  ASSERT_EQ(report.problems.size(), 1u);
  EXPECT_THAT(report.problems[0], HasSubstr("field hi, chunk 1: checksum mismatch"));
  EXPECT_EQ(report.tables_checked, 2u);
  EXPECT_EQ(report.chunks_checked, 7u + 1);
}

TEST_F(StoreDamage, FlippedByteInTheFileIsCorruption) {
  // Find a run of payload bytes in the file itself (checkpointed on close) and flip one.
  auto bytes = file_bytes(path());
  const auto* needle = reinterpret_cast<const char*>(table_.q.data() + 100000);
  auto* at = static_cast<char*>(memmem(bytes.data(), bytes.size(), needle, 64));
  ASSERT_NE(at, nullptr);
  at[3] = static_cast<char>(at[3] ^ 0x01);
  write_bytes(path(), bytes);
  const Failure failure = read_failure();
  EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
  EXPECT_THAT(failure.message, HasSubstr("table 'grid@1', field q, chunk 0: checksum mismatch"));
  EXPECT_FALSE(verify_report().ok());
}

TEST_F(StoreDamage, FlippedRecordByteIsCorruption) {
  {
    Store store = Store::open(path(), Store::Access::kReadWrite);
    store.put_record("agent",
                     StoredRecord{"learner", 1, std::vector<std::byte>(100, std::byte{3})});
  }
  {
    RawDb raw(path());
    raw.flip_blob_byte("records", "data", raw.query_int("SELECT rowid FROM records"), 50);
  }
  const Failure failure =
      failure_of([&] { Store::open(path(), Store::Access::kReadOnly).get_record("agent"); });
  EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
  EXPECT_THAT(failure.message, HasSubstr(": record 'agent': checksum mismatch"));
  const VerifyReport report = verify_report();
  ASSERT_EQ(report.problems.size(), 1u);
}

TEST_F(StoreDamage, MetadataThatDisagreesWithTheSchemaIsRefusedBeforeAllocating) {
  {
    RawDb raw(path());
    raw.exec("UPDATE tables SET states = 4000000000000 WHERE name = 'grid@1'");
  }
  const Failure failure = read_failure();
  EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
  EXPECT_THAT(failure.message, HasSubstr("table 'grid@1': its metadata"));
  expect_sentence(failure.message);
}

TEST_F(StoreDamage, InvalidStoredSchemaIsCorruption) {
  {
    RawDb raw(path());
    raw.exec("UPDATE schemas SET json = '{\"name\": 1}' WHERE schema = 'small@1'");
  }
  const Failure failure =
      failure_of([&] { Store::open(path(), Store::Access::kReadOnly).schema("small"); });
  EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
  EXPECT_THAT(failure.message, StartsWith(path().string() + ": table 'small'"));
}

TEST_F(StoreDamage, WrongChunkLengthIsCorruption) {
  {
    RawDb raw(path());
    // q holds random doubles: stored raw, so its stored length must be the raw length.
    ASSERT_EQ(
        raw.query_int("SELECT codec FROM chunks WHERE field = 'q' AND chunk = 0 AND table_id = "
                      "(SELECT id FROM tables WHERE name = 'grid@1')"),
        0);
    raw.exec(
        "UPDATE chunks SET data = substr(data, 1, 1000) WHERE field = 'q' AND chunk = 0 AND "
        "table_id = "
        "(SELECT id FROM tables WHERE name = 'grid@1')");
  }
  const Failure failure = read_failure();
  EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
  EXPECT_THAT(failure.message, HasSubstr("table 'grid@1', field q, chunk 0: length 1000"));
}

TEST_F(StoreDamage, MissingAndExtraChunksAreCorruption) {
  {
    RawDb raw(path());
    raw.exec(
        "DELETE FROM chunks WHERE field = 'sources' AND table_id = (SELECT id FROM tables WHERE "
        "name = 'grid@1')");
    raw.exec(
        "INSERT INTO chunks SELECT table_id, 'lo', 7, codec, bytes, checksum, data FROM chunks "
        "WHERE field = 'q' "
        "AND chunk = 0 AND table_id = (SELECT id FROM tables WHERE name = 'small')");
  }
  const Failure missing = read_failure();
  EXPECT_EQ(missing.kind, Error::Kind::kCorruption);
  EXPECT_THAT(missing.message, HasSubstr("field sources, chunk 0: missing"));
  const Failure extra = read_failure("small");
  EXPECT_EQ(extra.kind, Error::Kind::kCorruption);
  EXPECT_THAT(extra.message, HasSubstr("unexpected payload field 'lo'"));
  EXPECT_EQ(verify_report().problems.size(), 2u);
}

TEST_F(StoreDamage, TamperedContentHashIsCorruption) {
  {
    RawDb raw(path());
    raw.exec(
        "UPDATE tables SET content_hash = '00000000000000000000000000000000' WHERE name = 'small'");
  }
  const Failure failure = read_failure("small");
  EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
  EXPECT_THAT(failure.message, HasSubstr("table 'small': its metadata, lineage or stored schema "
                                         "were changed"));
  // With the table's checksum recomputed (as a crafted file would), the content hash over the
  // payload still finds it.
  recompute_table_checksum(path(), "small");
  EXPECT_THAT(read_failure("small").message, HasSubstr("table 'small': content hash mismatch"));
}

TEST_F(StoreDamage, TextWhereTheFormatHasIntegersIsCorruption) {
  {
    RawDb raw(path());
    raw.exec("UPDATE tables SET actions = 'two' WHERE name = 'small'");
  }
  const Failure failure =
      failure_of([&] { Store::open(path(), Store::Access::kReadOnly).tables(); });
  EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
  EXPECT_THAT(failure.message, HasSubstr("column 'actions' is not an integer"));
}

TEST_F(StoreDamage, TruncatedFileIsCorruption) {
  auto bytes = file_bytes(path());
  ASSERT_GT(bytes.size(), 1u << 20);
  bytes.resize(bytes.size() / 2);
  write_bytes(path(), bytes);
  const Failure failure = read_failure();
  EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
  EXPECT_THAT(failure.message, StartsWith(path().string() + ": "));
  expect_sentence(failure.message);
}

TEST_F(StoreDamage, ChangedObjectDefinitionIsRefused) {
  {
    RawDb raw(path());
    raw.exec(
        "CREATE TABLE records2 AS SELECT * FROM records; DROP TABLE records; ALTER TABLE records2 "
        "RENAME TO records");
  }
  const Failure failure = failure_of([&] { Store::open(path(), Store::Access::kReadOnly); });
  EXPECT_EQ(failure.kind, Error::Kind::kCorruption);
  EXPECT_THAT(failure.message, HasSubstr("table 'records' has an unexpected definition"));
}

TEST(StoreForeign, NonSqliteFileIsRefused) {
  TempDir dir;
  const auto path = dir / "notes.txt";
  std::vector<char> text(5000, 'x');
  write_bytes(path, text);
  for (auto access : {Store::Access::kReadOnly, Store::Access::kReadWrite}) {
    const Failure failure = failure_of([&] { Store::open(path, access); });
    EXPECT_EQ(failure.kind, Error::Kind::kUnsupported);
    EXPECT_EQ(failure.message, path.string() + ": not a qmigrate store (not an SQLite database)");
  }
  EXPECT_EQ(file_bytes(path), text);
}

TEST(StoreForeign, ShortGarbageFileIsRefused) {
  TempDir dir;
  const auto path = dir / "short.db";
  write_bytes(path, {'S', 'Q', 'L'});
  const Failure failure = failure_of([&] { Store::open(path, Store::Access::kReadWrite); });
  EXPECT_TRUE(failure.kind == Error::Kind::kUnsupported ||
              failure.kind == Error::Kind::kCorruption);
  EXPECT_THAT(failure.message, StartsWith(path.string() + ": "));
  EXPECT_EQ(std::filesystem::file_size(path), 3u);
}

TEST(StoreForeign, OtherApplicationIdIsRefused) {
  TempDir dir;
  const auto path = dir / "other.db";
  {
    RawDb raw(path);
    raw.exec("PRAGMA application_id = 1234; CREATE TABLE t (x)");
  }
  const Failure failure = failure_of([&] { Store::open(path, Store::Access::kReadWrite); });
  EXPECT_EQ(failure.kind, Error::Kind::kUnsupported);
  EXPECT_EQ(failure.message,
            path.string() + ": not a qmigrate store (SQLite application_id 0x000004d2)");
}

TEST(StoreForeign, SqliteDatabaseWithoutOurIdIsRefused) {
  TempDir dir;
  const auto path = dir / "plain.db";
  {
    RawDb raw(path);
    raw.exec("CREATE TABLE tables (x)");
  }
  const auto before = file_bytes(path);
  const Failure failure = failure_of([&] { Store::open(path, Store::Access::kReadWrite); });
  EXPECT_EQ(failure.kind, Error::Kind::kUnsupported);
  EXPECT_THAT(failure.message, HasSubstr("not a qmigrate store"));
  EXPECT_EQ(file_bytes(path), before);
}

TEST(StoreForeign, NewerFormatVersionIsRefused) {
  TempDir dir;
  const auto path = dir / "new.db";
  { Store::open(path, Store::Access::kReadWrite); }
  {
    RawDb raw(path);
    raw.exec("PRAGMA user_version = 6");
  }
  const Failure failure = failure_of([&] { Store::open(path, Store::Access::kReadOnly); });
  EXPECT_EQ(failure.kind, Error::Kind::kUnsupported);
  EXPECT_EQ(failure.message,
            path.string() +
                ": store format version 6 is newer than this qmigrate supports (version 5); use a "
                "newer qmigrate");
}

}  // namespace
}  // namespace qmigrate::store_test
