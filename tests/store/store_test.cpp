// The store's API: round trips, listing, replace, records, transactions, progress, file format.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <regex>
#include <stdexcept>

#include "store_test_util.h"

namespace qmigrate::store_test {
namespace {

using ::testing::HasSubstr;

Error::Kind kind_of_failure(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& error) {
    return error.kind();
  }
  ADD_FAILURE() << "no Error thrown";
  return Error::Kind::kInvalid;
}

std::string message_of_failure(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& error) {
    return error.what();
  }
  ADD_FAILURE() << "no Error thrown";
  return {};
}

TEST(Store, PlainTableRoundTripIsBitExact) {
  TempDir dir;
  const Schema schema = grid_schema("grid", 1, 3, 4);
  const QTable table = plain_table(schema);
  {
    Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
    store.write("grid@1", table, "{}");
  }
  Store store = Store::open(dir / "a.db", Store::Access::kReadOnly);
  const QTable back = store.read("grid@1");
  EXPECT_TRUE(same_table(table, back));
  EXPECT_FALSE(back.migrated());
  EXPECT_EQ(std::bit_cast<uint64_t>(back.q[0]), std::bit_cast<uint64_t>(-0.0));
  EXPECT_EQ(std::bit_cast<uint64_t>(back.q[3]), 0x8000000000000001ULL);  // -denorm_min
}

TEST(Store, MigratedTableRoundTripKeepsNanPayloads) {
  TempDir dir;
  const Schema schema = grid_schema("grid", 2, 5, 7);
  const QTable table = migrated_table(schema);
  const std::string lineage =
      R"({"sources": [{"table": "grid@1"}, {"table": "a"}, {"table": "b"}, {"table": "c"},)"
      R"( {"table": "d"}], "options": {"fuse": "intersect"}})";
  Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
  store.write("grid@2", table, lineage);
  const QTable back = store.read("grid@2");
  EXPECT_TRUE(back.migrated());
  EXPECT_TRUE(same_table(table, back));
  const auto info = store.find("grid@2");
  ASSERT_TRUE(info);
  EXPECT_EQ(info->name, "grid@2");
  EXPECT_EQ(info->schema_id, "grid@2");
  EXPECT_EQ(info->states, 35u);
  EXPECT_EQ(info->actions, 2u);
  EXPECT_TRUE(info->migrated);
  EXPECT_EQ(info->lineage_json, lineage);
  EXPECT_TRUE(std::regex_match(info->created, std::regex(R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ)")))
      << info->created;
  EXPECT_TRUE(std::regex_match(info->content_hash, std::regex("[0-9a-f]{32}")))
      << info->content_hash;
}

TEST(Store, ContentHashDependsOnContentOnly) {
  TempDir dir;
  const Schema schema = grid_schema("grid", 1, 3, 3);
  QTable table = plain_table(schema);
  Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
  store.write("a", table, "{}");
  store.write("b", table, "{\"x\": 1}");
  table.q[4] = 1.5;
  store.write("c", table, "{}");
  EXPECT_EQ(store.find("a")->content_hash, store.find("b")->content_hash);
  EXPECT_NE(store.find("a")->content_hash, store.find("c")->content_hash);
}

TEST(Store, ExistingNameNeedsReplace) {
  TempDir dir;
  Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
  const QTable first = plain_table(grid_schema("grid", 1, 3, 4), 1);
  const QTable second = migrated_table(grid_schema("other", 1, 2, 2), 2);
  store.write("t", first, "{}");
  EXPECT_EQ(kind_of_failure([&] { store.write("t", second, "{}"); }), Error::Kind::kExists);
  EXPECT_THAT(message_of_failure([&] { store.write("t", second, "{}"); }),
              HasSubstr((dir / "a.db").string() + ": table 't' exists already"));
  EXPECT_TRUE(same_table(store.read("t"), first));
  store.write("t", second, "{}", {.replace = true});
  EXPECT_TRUE(same_table(store.read("t"), second));
  EXPECT_EQ(store.tables().size(), 1u);
  EXPECT_TRUE(store.verify().ok());

  RawDb raw(dir / "a.db");
  EXPECT_EQ(raw.query_int("SELECT count(*) FROM chunks"), 4);   // the old payload is gone
  EXPECT_EQ(raw.query_int("SELECT count(*) FROM schemas"), 1);  // and its unused schema
}

TEST(Store, ListsTablesByName) {
  TempDir dir;
  Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
  EXPECT_TRUE(store.tables().empty());
  const Schema schema = grid_schema("grid", 1, 2, 2);
  for (const char* name : {"zeta", "alpha", "mid@3"}) store.write(name, plain_table(schema), "{}");
  const auto tables = store.tables();
  ASSERT_EQ(tables.size(), 3u);
  EXPECT_EQ(tables[0].name, "alpha");
  EXPECT_EQ(tables[1].name, "mid@3");
  EXPECT_EQ(tables[2].name, "zeta");
  EXPECT_FALSE(store.find("nope"));
  EXPECT_TRUE(store.find("alpha"));
  RawDb raw(dir / "a.db");
  EXPECT_EQ(raw.query_int("SELECT count(*) FROM schemas"), 1);  // one distinct schema, stored once
}

TEST(Store, SchemaWithoutPayloadAndUnknownTables) {
  TempDir dir;
  Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
  const Schema schema = grid_schema("grid", 4, 3, 5);
  store.write("grid@4", plain_table(schema), "{}");
  store.write("copy", plain_table(schema), "{}");
  EXPECT_EQ(store.schema("grid@4"), schema);
  EXPECT_EQ(kind_of_failure([&] { store.schema("missing"); }), Error::Kind::kNotFound);
  EXPECT_EQ(message_of_failure([&] { store.read("missing"); }),
            (dir / "a.db").string() + ": no table 'missing' (tables: copy, grid@4)");
  EXPECT_EQ(kind_of_failure([&] { store.verify("missing"); }), Error::Kind::kNotFound);

  Store empty = Store::open(dir / "b.db", Store::Access::kReadWrite);
  EXPECT_THAT(message_of_failure([&] { empty.read("x"); }), HasSubstr("the store has no tables"));
}

TEST(Store, RejectsInvalidLineageAndNames) {
  TempDir dir;
  Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
  const QTable table = plain_table(grid_schema("grid", 1, 2, 2));
  EXPECT_EQ(kind_of_failure([&] { store.write("t", table, "[1, 2]"); }), Error::Kind::kInvalid);
  EXPECT_EQ(kind_of_failure([&] { store.write("t", table, "{"); }), Error::Kind::kInvalid);
  EXPECT_EQ(kind_of_failure([&] { store.write("", table, "{}"); }), Error::Kind::kInvalid);
  EXPECT_TRUE(store.tables().empty());
}

TEST(Store, RecordsRoundTripAndReplace) {
  TempDir dir;
  Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
  EXPECT_FALSE(store.get_record("agent/state"));
  StoredRecord record{"learner", 3, {}};
  for (int i = 0; i < 1000; ++i) record.bytes.push_back(static_cast<std::byte>(i * 7));
  store.put_record("agent/state", record);
  auto back = store.get_record("agent/state");
  ASSERT_TRUE(back);
  EXPECT_EQ(back->kind, "learner");
  EXPECT_EQ(back->version, 3u);
  EXPECT_EQ(back->bytes, record.bytes);

  const StoredRecord empty{"marker", 1, {}};
  store.put_record("agent/state", empty);
  back = store.get_record("agent/state");
  ASSERT_TRUE(back);
  EXPECT_EQ(back->kind, "marker");
  EXPECT_TRUE(back->bytes.empty());
  EXPECT_EQ(kind_of_failure([&] { store.put_record("", empty); }), Error::Kind::kInvalid);
  EXPECT_TRUE(store.verify().ok());
}

TEST(Store, ProgressReportsEveryChunkUpToOne) {
  TempDir dir;
  Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
  // 1000 x 600 states x 2 actions = 1.2M pairs: q, lo, hi 3 chunks each, sources 2.
  const QTable table = migrated_table(grid_schema("big", 1, 1000, 600));
  std::vector<double> stored, loaded;
  store.write("big", table, "{}", {}, [&](std::string_view phase, double f) {
    EXPECT_EQ(phase, "store");
    stored.push_back(f);
  });
  const QTable back = store.read("big", [&](std::string_view phase, double f) {
    EXPECT_EQ(phase, "load");
    loaded.push_back(f);
  });
  EXPECT_TRUE(same_table(table, back));
  for (const auto* fractions : {&stored, &loaded}) {
    ASSERT_EQ(fractions->size(), 11u);
    EXPECT_TRUE(std::is_sorted(fractions->begin(), fractions->end()));
    EXPECT_GT(fractions->front(), 0.0);
    EXPECT_DOUBLE_EQ(fractions->back(), 1.0);
  }
  const VerifyReport report = store.verify("big");
  EXPECT_TRUE(report.ok());
  EXPECT_EQ(report.tables_checked, 1u);
  EXPECT_EQ(report.chunks_checked, 11u);
}

TEST(Store, LargeMultiChunkTable) {
  TempDir dir;
  // 1000 x 1000 x 2 = 2M pairs: 16 MB per float64 field in chunks of 4, 4, 4, 3.26 MiB.
  const QTable table = migrated_table(grid_schema("large", 1, 1000, 1000));
  {
    Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
    store.write("large", table, "{}");
  }
  Store store = Store::open(dir / "a.db", Store::Access::kReadOnly);
  EXPECT_TRUE(same_table(table, store.read("large")));
  const VerifyReport report = store.verify();
  EXPECT_TRUE(report.ok()) << report.problems.front();
  EXPECT_EQ(report.chunks_checked, 4u * 3 + 2);
  RawDb raw(dir / "a.db");
  EXPECT_EQ(raw.query_int("SELECT max(bytes) FROM chunks"), 4 << 20);
  EXPECT_EQ(raw.query_int("SELECT bytes FROM chunks WHERE field = 'q' AND chunk = 3"),
            16000000 - 3 * (4 << 20));
}

TEST(Store, AWriteLargerThanTheWritebackStepRoundTripsInBothJournals) {
  // 3000 x 1000 x 2 pairs of random q: 48 MB that do not compress, past the 32 MiB after which
  // a write starts the kernel's writeback of the store (rollback journal) or its log (WAL).
  QTable table{grid_schema("big", 1, 3000, 1000), {}, {}, {}, {}};
  std::mt19937_64 random(7);
  std::uniform_real_distribution<double> value(-100.0, 100.0);
  table.q.resize(table.schema.pair_count());
  for (double& q : table.q) q = value(random);
  for (const auto journal : {StoreOptions::Journal::kRollback, StoreOptions::Journal::kWal}) {
    TempDir dir;
    {
      Store store = Store::open(dir / "a.db", Store::Access::kReadWrite, {.journal = journal});
      const WriteReport report = store.write("big", table, "{}");
      EXPECT_EQ(report.bytes_written, table.q.size() * sizeof(double));  // raw: it did not pack
    }
    Store store = Store::open(dir / "a.db", Store::Access::kReadOnly);
    EXPECT_TRUE(same_table(table, store.read("big")));
    EXPECT_TRUE(store.verify().ok());
  }
}

TEST(Store, ExceptionMidWriteRollsBackAndKeepsOldTables) {
  TempDir dir;
  Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
  const QTable old_table = plain_table(grid_schema("old", 1, 10, 10));
  store.write("old", old_table, "{}");
  const QTable big = migrated_table(grid_schema("big", 1, 1000, 600));
  int calls = 0;
  auto explode = [&](std::string_view, double) {
    if (++calls == 3) throw std::runtime_error("killed");
  };
  EXPECT_THROW(store.write("big", big, "{}", {}, explode), std::runtime_error);
  // Replacing an existing table that fails half-way keeps the old one.
  calls = 0;
  EXPECT_THROW(store.write("old", big, "{}", {.replace = true}, explode), std::runtime_error);

  ASSERT_EQ(store.tables().size(), 1u);
  EXPECT_TRUE(same_table(store.read("old"), old_table));
  EXPECT_TRUE(store.verify().ok());
  RawDb raw(dir / "a.db");
  EXPECT_EQ(raw.query_int("SELECT count(*) FROM chunks"), 1);
  EXPECT_EQ(raw.query_int("SELECT count(*) FROM schemas"), 1);
}

TEST(Store, KilledWriterLeavesOldTablesAndNoPartialTable) {
  TempDir dir;
  const auto path = dir / "a.db";
  const QTable old_table = plain_table(grid_schema("old", 1, 10, 10));
  { Store::open(path, Store::Access::kReadWrite).write("old", old_table, "{}"); }
  const QTable big = migrated_table(grid_schema("big", 1, 1000, 600));
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    // Killed for real half-way through the write: no destructor, no rollback runs.
    Store store = Store::open(path, Store::Access::kReadWrite);
    int chunks = 0;
    store.write("big", big, "{}", {}, [&](std::string_view, double) {
      if (++chunks == 6) raise(SIGKILL);
    });
    _exit(0);
  }
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
  Store store = Store::open(path, Store::Access::kReadWrite);
  ASSERT_EQ(store.tables().size(), 1u);
  EXPECT_TRUE(same_table(store.read("old"), old_table));
  EXPECT_TRUE(store.verify().ok());
  store.write("big", big, "{}");  // and the name is free
  EXPECT_TRUE(same_table(store.read("big"), big));
}

TEST(Store, TransactionGroupsWritesAndRollsBackUnlessCommitted) {
  TempDir dir;
  Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
  const Schema schema = grid_schema("grid", 1, 3, 3);
  {
    Store::Transaction transaction(store);
    store.write("a", plain_table(schema), "{}");
    store.put_record("r", StoredRecord{"k", 1, {std::byte{1}}});
    // A failed write inside the transaction undoes only itself.
    EXPECT_THROW(store.write("b", plain_table(schema), "{}", {},
                             [](std::string_view, double) { throw std::runtime_error("stop"); }),
                 std::runtime_error);
    EXPECT_EQ(kind_of_failure([&] { store.write("a", plain_table(schema), "{}"); }),
              Error::Kind::kExists);
    EXPECT_TRUE(store.find("a"));
    EXPECT_FALSE(store.find("b"));
    // Not committed: rolled back.
  }
  EXPECT_TRUE(store.tables().empty());
  EXPECT_FALSE(store.get_record("r"));
  {
    Store::Transaction transaction(store);
    store.write("a", plain_table(schema), "{}");
    store.write("c", plain_table(schema), "{}");
    transaction.commit();
  }
  EXPECT_EQ(store.tables().size(), 2u);
  EXPECT_TRUE(store.verify().ok());
}

TEST(Store, ReaderSeesLastCommitWhileWriterWorks) {
  TempDir dir;
  Store writer = Store::open(dir / "a.db", Store::Access::kReadWrite);
  const Schema schema = grid_schema("grid", 1, 3, 3);
  writer.write("first", plain_table(schema), "{}");
  Store reader = Store::open(dir / "a.db", Store::Access::kReadOnly);
  {
    Store::Transaction transaction(writer);
    writer.write("second", plain_table(schema), "{}");
    EXPECT_EQ(reader.tables().size(), 1u);  // not blocked, and not seeing the open write
    EXPECT_TRUE(same_table(reader.read("first"), plain_table(schema)));
    transaction.commit();
  }
  EXPECT_EQ(reader.tables().size(), 2u);
}

TEST(Store, WriteOnReadOnlyStoreFails) {
  TempDir dir;
  { Store::open(dir / "a.db", Store::Access::kReadWrite); }
  Store store = Store::open(dir / "a.db", Store::Access::kReadOnly);
  EXPECT_EQ(
      kind_of_failure([&] { store.write("t", plain_table(grid_schema("g", 1, 2, 2)), "{}"); }),
      Error::Kind::kIo);
  EXPECT_EQ(kind_of_failure([&] { store.put_record("k", StoredRecord{}); }), Error::Kind::kIo);
}

TEST(Store, ReadOnlyAccessLeavesTheFileUnchanged) {
  TempDir dir;
  const auto path = dir / "a.db";
  const QTable table = migrated_table(grid_schema("grid", 1, 30, 30));
  {
    Store store = Store::open(path, Store::Access::kReadWrite);
    store.write("t", table, "{}");
    store.put_record("r", StoredRecord{"k", 1, {std::byte{7}}});
  }
  ASSERT_FALSE(std::filesystem::exists(path.string() + "-wal"));  // a rollback journal
  ASSERT_FALSE(std::filesystem::exists(path.string() + "-journal"));
  const auto bytes = file_bytes(path);
  const auto mtime = std::filesystem::last_write_time(path);
  {
    Store store = Store::open(path, Store::Access::kReadOnly);
    EXPECT_EQ(store.tables().size(), 1u);
    EXPECT_TRUE(same_table(store.read("t"), table));
    EXPECT_TRUE(store.get_record("r"));
    EXPECT_TRUE(store.verify().ok());
    EXPECT_EQ(store.schema("t"), table.schema);
  }
  EXPECT_EQ(file_bytes(path), bytes);
  EXPECT_EQ(std::filesystem::last_write_time(path), mtime);
  // A store at rest is one file: reading it makes no side files.
  EXPECT_FALSE(std::filesystem::exists(path.string() + "-wal"));
  EXPECT_FALSE(std::filesystem::exists(path.string() + "-shm"));
  EXPECT_FALSE(std::filesystem::exists(path.string() + "-journal"));
}

TEST(Store, ReadOnlyNeedsAnExistingStore) {
  TempDir dir;
  EXPECT_EQ(kind_of_failure([&] { Store::open(dir / "missing.db", Store::Access::kReadOnly); }),
            Error::Kind::kNotFound);
  EXPECT_FALSE(std::filesystem::exists(dir / "missing.db"));
  write_bytes(dir / "empty.db", {});
  EXPECT_EQ(kind_of_failure([&] { Store::open(dir / "empty.db", Store::Access::kReadOnly); }),
            Error::Kind::kUnsupported);
  EXPECT_EQ(std::filesystem::file_size(dir / "empty.db"), 0u);
  // Read-write initializes an empty file.
  { Store::open(dir / "empty.db", Store::Access::kReadWrite); }
  EXPECT_NO_THROW(Store::open(dir / "empty.db", Store::Access::kReadOnly));
}

TEST(Store, FileFormatIsIdentifiedAndReadableWithSqlite) {
  TempDir dir;
  {
    Store store = Store::open(dir / "a.db", Store::Access::kReadWrite);
    store.write("grid@1", migrated_table(grid_schema("grid", 1, 2, 3)), R"({"tool": "test"})");
  }
  RawDb raw(dir / "a.db");
  EXPECT_EQ(raw.query_int("PRAGMA application_id"), 0x514D4947);
  EXPECT_EQ(raw.query_int("PRAGMA user_version"), 2);
  EXPECT_EQ(raw.query_int("PRAGMA page_size"), 65536);
  EXPECT_EQ(raw.query_text("PRAGMA journal_mode"), "delete");
  EXPECT_EQ(
      raw.query_text(
          "SELECT name || '|' || schema || '|' || states || '|' || actions || '|' || migrated || "
          "'|' || lineage FROM tables"),
      R"(grid@1|grid@1|6|2|1|{"tool": "test"})");
  EXPECT_EQ(raw.query_text("SELECT group_concat(field || chunk || ':' || bytes, ' ') FROM "
                           "(SELECT * FROM chunks ORDER BY rowid)"),
            "q0:96 lo0:96 hi0:96 sources0:48");
  EXPECT_EQ(raw.query_int("SELECT count(*) FROM schemas WHERE json LIKE '{%'"), 1);
}

TEST(Store, StoreObjectsMove) {
  TempDir dir;
  Store a = Store::open(dir / "a.db", Store::Access::kReadWrite);
  Store b = std::move(a);
  b.write("t", plain_table(grid_schema("g", 1, 2, 2)), "{}");
  Store c = Store::open(dir / "c.db", Store::Access::kReadWrite);
  c = std::move(b);
  EXPECT_EQ(c.path(), dir / "a.db");
  EXPECT_EQ(c.tables().size(), 1u);
}

}  // namespace
}  // namespace qmigrate::store_test
