// The library's migration call (qmigrate/migration.h) in-process against the qmigrate binary:
// from the same inputs with the default options both produce the same table, byte for byte
// (content hash and every exported field), and lineages that read back alike.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli_test_util.h"
#include "qmigrate/lineage.h"
#include "qmigrate/migration.h"
#include "qmigrate/store.h"

namespace qmigrate::cli_test {
namespace {

// The stored table `name` of `db`: its info, and its export in every format and field.
struct Exported {
  TableInfo info;
  std::vector<std::string> files;
};

Exported exported(const TempDir& dir, const std::string& db, const std::string& name) {
  Exported e;
  e.info = *Store::open(dir / db, Store::Access::kReadOnly).find(name);
  const auto out = [&](const std::string& what) { return dir.str(db + "." + what); };
  EXPECT_EQ(run({"export", dir.str(db), name, "--csv", out("csv")}).code, 0);
  e.files.push_back(read_bytes(out("csv")));
  for (const char* field : {"q", "lo", "hi", "sources"}) {
    const auto r = run({"export", dir.str(db), name, "--npy", out(field), "--field", field});
    EXPECT_EQ(r.code, 0) << r;
    e.files.push_back(read_bytes(out(field)));
  }
  return e;
}

void expect_same(const Exported& cli, const Exported& lib) {
  EXPECT_FALSE(cli.info.content_hash.empty());
  EXPECT_EQ(cli.info.content_hash, lib.info.content_hash);
  ASSERT_EQ(cli.files.size(), lib.files.size());
  for (size_t i = 0; i < cli.files.size(); ++i) {
    EXPECT_FALSE(cli.files[i].empty());
    EXPECT_TRUE(cli.files[i] == lib.files[i]) << "export " << i << " differs";
  }
}

TEST(LibraryMigration, TheCrossroadUpgradeIsByteForByteTheCommandLines) {
  TempDir dir;
  write_crossroad1_csv(dir / "q1.csv", 7);
  for (const char* db : {"cli.db", "lib.db"}) {
    const auto r =
        run({"import", dir.str(db), "--schema", (kSourceDir / "schemas/crossroad-1.json").string(),
             "--csv", dir.str("q1.csv")});
    ASSERT_EQ(r.code, 0) << r;
  }
  // The short form, with the relation found in the repository's ./migrations.
  const auto r = run({dir.str("cli.db"), "schemas/crossroad-2.json"}, {kSourceDir, {}});
  ASSERT_EQ(r.code, 0) << r;

  MigrationRequest request;
  request.target = Schema::load_file(kSourceDir / "schemas/crossroad-2.json");
  request.sources.push_back(
      {dir / "lib.db", std::nullopt, {kSourceDir / "migrations/crossroad-1-to-2.json"}});
  const MigrationReport report = migrate(request);
  EXPECT_EQ(report.table, "crossroad@2");
  EXPECT_EQ(report.stats.covered, 4194304u);

  const Exported cli = exported(dir, "cli.db", "crossroad@2");
  const Exported lib = exported(dir, "lib.db", "crossroad@2");
  expect_same(cli, lib);
  const Lineage a = parse_lineage(cli.info.lineage_json);
  const Lineage b = parse_lineage(lib.info.lineage_json);
  ASSERT_EQ(a.sources.size(), 1u);
  ASSERT_EQ(b.sources.size(), 1u);
  EXPECT_EQ(a.sources[0].content_hash, b.sources[0].content_hash);
  EXPECT_EQ(a.sources[0].relations.at(0).text, b.sources[0].relations.at(0).text);
  EXPECT_EQ(a.sources[0].relations.at(0).file, b.sources[0].relations.at(0).file);
}

TEST(LibraryMigration, ConflictingSourcesWithDefaultOptionsAgreeWithTheCommandLine) {
  // Two sources that conflict on half the pairs: the conflict policy decides those values,
  // so the command line's default must be the library's.
  TempDir dir;
  const Toy toy = write_toy(dir.path());
  std::vector<double> qa, qb;
  for (int i = 0; i < 8; ++i) qa.push_back(i), qb.push_back(10 + i * 0.5);
  write_toy1_csv(dir / "a.csv", qa);
  write_toy1_csv(dir / "b.csv", qb);
  for (const char* db : {"cli.db", "lib.db"}) {
    for (const char* src : {"a", "b"}) {
      const auto r = run({"import", dir.str(db), "--schema", toy.schema1.string(), "--csv",
                          dir.str(std::string(src) + ".csv"), "--name", src});
      ASSERT_EQ(r.code, 0) << r;
    }
  }
  const auto r = run({"migrate", toy.schema2.string(), "--from", dir.str("cli.db:a"), "--relation",
                      toy.half.string(), "--from", dir.str("cli.db:b"), "--relation",
                      toy.upper.string(), "--json"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_GT(nlohmann::json::parse(r.out)["stats"]["conflicts"].get<int>(), 0);

  MigrationRequest request;
  request.target = Schema::load_file(toy.schema2);
  request.sources.push_back({dir / "lib.db", std::string("a"), {toy.half}});
  request.sources.push_back({dir / "lib.db", std::string("b"), {toy.upper}});
  migrate(request);
  expect_same(exported(dir, "cli.db", "toy@2"), exported(dir, "lib.db", "toy@2"));
}

TEST(LibraryMigration, ChainsThatDoNotConnectAreRefused) {
  TempDir dir;
  const Toy toy = write_toy(dir.path());
  write_toy1_csv(dir / "a.csv", {0, 1, 2, 3, 4, 5, 6, 7});
  ASSERT_EQ(
      run({"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv", dir.str("a.csv")})
          .code,
      0);
  const std::string before = snapshot(dir / "a.db");
  const auto r = run({"migrate", toy.schema2.string(), "--from", dir.str("a.db"), "--relation",
                      toy.half.string(), "--relation", toy.upper.string()});
  EXPECT_ONE_LINE_ERROR(r, 1, toy.upper.string());
  EXPECT_NE(r.err.find("the chain does not connect"), std::string::npos) << r;
  EXPECT_NE(r.err.find(toy.half.string()), std::string::npos) << r;
  EXPECT_EQ(snapshot(dir / "a.db"), before);
}

}  // namespace
}  // namespace qmigrate::cli_test
