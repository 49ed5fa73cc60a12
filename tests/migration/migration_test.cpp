// qmigrate::migrate, dry_run and explain_pair on a toy: the request is validated before
// anything is read or written, the table and its lineage are stored in one transaction, and
// the output rules (default name and store, no replacing of a source) hold.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <sqlite3.h>

#include <cmath>
#include <cstdlib>

#include "common/expect_error.h"
#include "qmigrate/migration.h"
#include "toy.h"

namespace qmigrate::migration_test {
namespace {

using ::testing::HasSubstr;
using testing_common::failure_of;

class Migration : public ToyDir {
 protected:
  void SetUp() override {
    ToyDir::SetUp();
    store_toy1(dir / "old.db", "toy@1");
  }
  MigrationRequest request() const {
    MigrationRequest r;
    r.target = toy2;
    r.sources.push_back({dir / "old.db", std::nullopt, {dir / "half.json"}});
    return r;
  }
};

TEST_F(Migration, WritesTheTableAndItsLineageNextToTheSource) {
  MigrationRequest kept = request();
  kept.keep_table = true;
  const MigrationReport report = migrate(kept);
  EXPECT_EQ(report.table, "toy@2");  // NAME@VERSION of the target
  EXPECT_EQ(report.store.string(), (dir / "old.db").string());
  EXPECT_EQ(report.stats.pairs, 16u);
  EXPECT_EQ(report.stats.covered, 16u);
  ASSERT_TRUE(report.written.has_value());
  ASSERT_EQ(report.sources.size(), 1u);
  EXPECT_EQ(report.sources[0].table.name, "toy@1");
  ASSERT_EQ(report.sources[0].relation_files.size(), 1u);
  EXPECT_EQ(report.sources[0].relation_files[0].string(), (dir / "half.json").string());

  const Store store = Store::open(dir / "old.db", Store::Access::kReadOnly);
  const auto info = store.find("toy@2");
  ASSERT_TRUE(info.has_value());
  EXPECT_EQ(info->content_hash, report.written->content_hash);
  const QTable t = store.read("toy@2");
  EXPECT_EQ(t.q, report.table_data.q);
  EXPECT_EQ(t.q[5 * 2 + 1], 2 * 2 + 1);  // new x 5 -> old x 2, act b

  const Lineage lineage = parse_lineage(info->lineage_json);
  EXPECT_EQ(lineage.format_version, kLineageFormatVersion);
  EXPECT_EQ(lineage.target_schema, "toy@2");
  ASSERT_EQ(lineage.sources.size(), 1u);
  EXPECT_EQ(lineage.sources[0].content_hash, store.find("toy@1")->content_hash);
  ASSERT_EQ(lineage.sources[0].relations.size(), 1u);
  EXPECT_EQ(lineage.sources[0].relations[0].text, kHalf);
  EXPECT_EQ(lineage.sources[0].relations[0].file, lineage_path(dir / "half.json"));
  EXPECT_EQ(lineage.options.on_conflict, ConflictPolicy::kNarrowest);
  EXPECT_EQ(lineage.stats.covered, 16u);
}

TEST_F(Migration, InvalidRequestsFailBeforeAnythingIsWritten) {
  MigrationRequest r = request();
  r.output.store = dir / "out.db";
  MigrationRequest none = r;
  none.sources.clear();
  EXPECT_EQ(failure_of([&] { migrate(none); }).kind, Error::Kind::kInvalid);

  MigrationRequest chain = r;
  chain.sources[0].relations.push_back(dir / "half.json");
  const auto f = failure_of([&] { migrate(chain); });
  EXPECT_EQ(f.kind, Error::Kind::kInvalid);
  EXPECT_THAT(f.message, HasSubstr("the chain does not connect"));
  EXPECT_THAT(f.message, HasSubstr("half.json"));
  EXPECT_FALSE(fs::exists(dir / "out.db"));

  MigrationRequest nan = r;
  nan.options.default_value = std::nan("");
  EXPECT_EQ(failure_of([&] { migrate(nan); }).kind, Error::Kind::kInvalid);
  MigrationRequest threads = r;
  threads.options.threads = -1;
  EXPECT_EQ(failure_of([&] { migrate(threads); }).kind, Error::Kind::kInvalid);
  MigrationRequest unnamed = r;
  unnamed.sources[0].store.clear();
  EXPECT_EQ(failure_of([&] { migrate(unnamed); }).kind, Error::Kind::kInvalid);
  MigrationRequest missing = r;
  missing.sources[0].store = dir / "nope.db";
  EXPECT_EQ(failure_of([&] { migrate(missing); }).kind, Error::Kind::kNotFound);
  MigrationRequest no_table = r;
  no_table.sources[0].table = "nope";
  const auto t = failure_of([&] { migrate(no_table); });
  EXPECT_EQ(t.kind, Error::Kind::kNotFound);
  EXPECT_THAT(t.message, HasSubstr("toy@1 (toy@1)"));  // lists the tables

  EXPECT_FALSE(fs::exists(dir / "out.db"));
}

TEST_F(Migration, RefusesAnExistingNameUnlessReplaceAndNeverASourceTable) {
  migrate(request());
  const auto exists = failure_of([&] { migrate(request()); });
  EXPECT_EQ(exists.kind, Error::Kind::kExists);
  EXPECT_THAT(exists.message, HasSubstr("exists already"));
  MigrationRequest r = request();
  r.output.write.replace = true;
  EXPECT_NO_THROW(migrate(r));

  r.output.table = "toy@1";  // the source itself
  EXPECT_EQ(failure_of([&] { migrate(r); }).kind, Error::Kind::kExists);
  const Store store = Store::open(dir / "old.db", Store::Access::kReadOnly);
  EXPECT_EQ(store.tables().size(), 2u);
  EXPECT_FALSE(store.read("toy@1").migrated());
}

// A faulting predicate is reported naming its file, by migrate and by the dry run; a damaged
// source's error comes first when both fail (the payloads are read before the relations are
// tabulated). Nothing is written.
TEST_F(Migration, ARelationsFaultAndADamagedSourceAreReportedInOrder) {
  write_text(dir / "fault.json", R"js({"from": "toy@1", "to": "toy@2", "rules": [
    {"old": "x", "where": "old.x == 8 / (new.x - 3)"}, {"old": "act", "same": "act"}]})js");
  MigrationRequest r = request();
  r.sources[0].relations = {dir / "fault.json"};
  r.output.store = dir / "out.db";
  for (const bool dry : {false, true}) {
    const auto f = failure_of([&] { dry ? (void)dry_run(r) : (void)migrate(r); });
    EXPECT_EQ(f.kind, Error::Kind::kEvaluation) << f.message;
    EXPECT_THAT(f.message, HasSubstr("fault.json"));
    EXPECT_THAT(f.message, HasSubstr("division by zero"));
  }
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((dir / "old.db").c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "UPDATE chunks SET data = zeroblob(length(data))", nullptr, nullptr,
                         nullptr),
            SQLITE_OK);
  sqlite3_close(db);
  for (const bool dry : {false, true}) {
    const auto f = failure_of([&] { dry ? (void)dry_run(r) : (void)migrate(r); });
    EXPECT_EQ(f.kind, Error::Kind::kCorruption) << f.message;
    EXPECT_THAT(f.message, HasSubstr("old.db"));
  }
  EXPECT_FALSE(fs::exists(dir / "out.db"));
}

TEST_F(Migration, DryRunComputesTheSameStatisticsAndWritesNothing) {
  MigrationRequest r = request();
  r.output.store = dir / "out.db";
  const MigrationReport dry = dry_run(r);
  EXPECT_FALSE(dry.written.has_value());
  EXPECT_TRUE(dry.table_data.q.empty());
  EXPECT_FALSE(fs::exists(dir / "out.db"));
  const MigrationReport real = migrate(r);
  EXPECT_EQ(dry.stats.pairs, real.stats.pairs);
  EXPECT_EQ(dry.stats.covered, real.stats.covered);
  EXPECT_EQ(dry.stats.uncertainty_max, real.stats.uncertainty_max);
  EXPECT_EQ(dry.stats.covered_by_source, real.stats.covered_by_source);
}

TEST_F(Migration, ExplainPairUsesTheSameSources) {
  const PairReport report = explain_pair(request(), toy2.encode_pair(std::vector<uint64_t>{5, 1}));
  ASSERT_EQ(report.sources.size(), 1u);
  EXPECT_EQ(report.explanation.covering, 1u);
  EXPECT_EQ(report.explanation.q, 5.0);  // old x 2, act b: index 5
}

TEST_F(Migration, SeveralSourcesAndTheOutputStoreAsASourceStore) {
  store_toy1(dir / "b.db", "t", 100);
  MigrationRequest r = request();
  r.sources.push_back({dir / "b.db", std::string("t"), {dir / "half.json"}});
  r.output.store = dir / "b.db";
  r.options.fuse = Fusion::kHull;
  const MigrationReport report = migrate(r);
  EXPECT_EQ(report.stats.covered_by_source, (std::vector<uint64_t>{16, 16}));
  const Store b = Store::open(dir / "b.db", Store::Access::kReadOnly);
  const QTable t = b.read("toy@2");
  EXPECT_EQ(t.lo[0], 0.0);
  EXPECT_EQ(t.hi[0], 100.0);
  EXPECT_EQ(parse_lineage(b.find("toy@2")->lineage_json).sources.size(), 2u);
}

TEST_F(Migration, DiscoversTheRelationAndChoosesTheTable) {
  fs::create_directories(dir / "m");
  write_text(dir / "m" / "half.json", kHalf);
  write_text(dir / "m" / "junk.json", "not json");  // not a candidate, not an error
  ::setenv("QMIGRATE_MIGRATIONS", (dir / "m").c_str(), 1);
  EXPECT_EQ(discover_relation("toy@1", "toy@2").string(), (dir / "m" / "half.json").string());
  const auto none = failure_of([&] { discover_relation("toy@1", "toy@9"); });
  EXPECT_EQ(none.kind, Error::Kind::kNotFound);
  EXPECT_THAT(none.message, HasSubstr((dir / "m").string() + " (half.json: toy@1 -> toy@2)"));

  // old.db gets a toy@2 table too: the one with a relation to the target is chosen.
  MigrationRequest r = request();
  r.sources[0].relations.clear();
  r.output.table = "first";
  migrate(r);
  r.output.table = "second";
  const MigrationReport report = migrate(r);
  ::unsetenv("QMIGRATE_MIGRATIONS");
  EXPECT_EQ(report.sources[0].table.name, "toy@1");
  EXPECT_EQ(report.sources[0].relation_files.at(0).string(), (dir / "m" / "half.json").string());
}

TEST(TableValidate, NamesTheTableAndTheSizes) {
  const Schema s = Schema::from_json(kToy1, "toy-1.json");
  QTable t{s, std::vector<double>(8, 0.0), {}, {}, {}};
  EXPECT_NO_THROW(validate(t, "t"));
  t.q.pop_back();
  auto f = failure_of([&] { validate(t, "table 't'"); });
  EXPECT_EQ(f.kind, Error::Kind::kInvalid);
  EXPECT_THAT(f.message, HasSubstr("table 't' holds 7 Q-values, but its schema has 8 pairs"));
  t.q.push_back(0);
  t.lo.assign(8, 0.0);
  t.hi.assign(8, 0.0);
  t.sources.assign(7, 1);
  EXPECT_THAT(failure_of([&] { validate(t, "m"); }).message, HasSubstr("wrong size"));
  t.sources.push_back(1);
  EXPECT_NO_THROW(validate(t, "m"));
}

}  // namespace
}  // namespace qmigrate::migration_test
