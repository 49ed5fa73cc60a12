// Bad input through the real binary: each case exits 1 (or 2), prints one sentence on stderr
// that names the file, and leaves every DB file byte for byte as it was.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "cli_test_util.h"

namespace qmigrate::cli_test {
namespace {

class BadInput : public ::testing::Test {
 protected:
  void SetUp() override {
    std::vector<double> q;
    for (int i = 0; i < 8; ++i) q.push_back(i);
    write_toy1_csv(dir / "good.csv", q);
    const auto r = run({"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv",
                        dir.str("good.csv")});
    ASSERT_EQ(r.code, 0) << r;
    before = snapshot(dir / "a.db");
  }
  void TearDown() override { EXPECT_EQ(snapshot(dir / "a.db"), before) << "a.db changed"; }

  RunResult import_csv(const std::string& text) {
    write_bytes(dir / "bad.csv", text);
    return run({"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv",
                dir.str("bad.csv"), "--name", "new"});
  }
  RunResult import_npy(const std::string& bytes) {
    write_bytes(dir / "bad.npy", bytes);
    return run({"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--npy",
                dir.str("bad.npy"), "--name", "new"});
  }

  TempDir dir;
  Toy toy = write_toy(dir.path());
  std::string before;
};

TEST_F(BadInput, CsvMissingRow) {
  const auto r = import_csv("x,act,q\n0,a,1\n0,b,1\n1,a,1\n1,b,1\n2,a,1\n2,b,1\n3,a,1\n");
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("bad.csv"));
  EXPECT_NE(r.err.find("no row for pair x=3,act=b"), std::string::npos) << r;
}

TEST_F(BadInput, CsvRepeatedRow) {
  const auto r =
      import_csv("x,act,q\n0,a,1\n0,b,1\n1,a,1\n1,b,1\n2,a,1\n0,b,5\n2,b,1\n3,a,1\n3,b,1\n");
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("bad.csv") + ":7: repeated pair x=0,act=b (first at line 3)");
}

TEST_F(BadInput, CsvOutOfDomainRow) {
  auto r = import_csv("x,act,q\n0,a,1\n0,b,1\n1,a,1\n1,b,1\n4,a,1\n2,b,1\n3,a,1\n3,b,1\n");
  EXPECT_ONE_LINE_ERROR(r, 1,
                        dir.str("bad.csv") + ":6: column 1 (x): '4' is not in the domain 0..3");
  r = import_csv("x,act,q\n0,a,1\n0,c,1\n");
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("bad.csv") + ":3: column 2 (act)");
  r = import_csv("x,act,q\n0,a,NaN\n");
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("bad.csv") + ":2: column 3 (q)");
  r = import_csv("x,act,q,extra\n");
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("bad.csv") + ":1: unknown column 'extra'");
}

TEST_F(BadInput, NpyWrongShapeOrDtype) {
  std::vector<double> v(8, 1.0);
  auto r = import_npy(npy_bytes("<f8", "(2, 4)", f8_bytes(v)));
  EXPECT_ONE_LINE_ERROR(
      r, 1, dir.str("bad.npy") + ": shape (2, 4) does not match toy@1, which needs (4, 2)");
  r = import_npy(npy_bytes("<i8", "(4, 2)", f8_bytes(v)));
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("bad.npy") + ": dtype '<i8' is not supported");
  r = import_npy(npy_bytes("<f8", "(4, 2)", f8_bytes(v).substr(0, 60)));
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("bad.npy"));
  r = import_npy("PK\x03\x04 a zip file");
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("bad.npy") + ": not an npy file");
}

TEST_F(BadInput, MissingFiles) {
  auto r = run(
      {"import", dir.str("a.db"), "--schema", dir.str("nope.json"), "--csv", dir.str("good.csv")});
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("nope.json"));
  r = run({"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv",
           dir.str("nope.csv"), "--name", "n"});
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("nope.csv"));
  r = run({"inspect", dir.str("nope.db")});
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("nope.db"));
  EXPECT_FALSE(fs::exists(dir / "nope.db"));
  r = run({"migrate", toy.schema2.string(), "--from", dir.str("a.db"), "--relation",
           dir.str("nope.json")});
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("nope.json"));
}

TEST_F(BadInput, BadSchemaFile) {
  write_bytes(
      dir / "s.json",
      R"({"name": "toy", "version": 3, "state": [], "action": [{"name": "a", "type": "int", "min": 0, "max": 1}]})");
  auto r = run({"check", dir.str("s.json")});
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("s.json"));
  r = run(
      {"migrate", dir.str("s.json"), "--from", dir.str("a.db"), "--relation", toy.half.string()});
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("s.json"));
  write_bytes(dir / "t.json", "{not json");
  r = run({"import", dir.str("a.db"), "--schema", dir.str("t.json"), "--csv", dir.str("good.csv")});
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("t.json"));
}

TEST_F(BadInput, RelationErrorsBeforeAnyWrite) {
  write_bytes(
      dir / "r1.json",
      R"({"from": "toy@1", "to": "toy@2", "rules": [{"old": "x", "where": "old.x == new.act + 1"},
    {"old": "act", "same": "act"}]})");
  auto r = run({"migrate", toy.schema2.string(), "--from", dir.str("a.db"), "--relation",
                dir.str("r1.json")});
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("r1.json"));
  write_bytes(dir / "r2.json",
              R"({"from": "toy@1", "to": "toy@2", "rules": [{"old": "x", "where": "old.x == new.x"},
    {"old": "x", "any": true}, {"old": "act", "same": "act"}]})");
  r = run({"migrate", toy.schema2.string(), "--from", dir.str("a.db"), "--relation",
           dir.str("r2.json")});
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("r2.json"));
  // A relation from another schema than the table's.
  r = run({"migrate", toy.schema1.string(), "--from", dir.str("a.db"), "--relation",
           toy.half.string()});
  EXPECT_ONE_LINE_ERROR(r, 1, "half.json");
  // Division by zero while evaluating: an error naming the rule, and no table is written.
  write_bytes(
      dir / "r3.json",
      R"J({"from": "toy@1", "to": "toy@2", "rules": [{"old": "x", "where": "old.x == 6 / (new.x - 3)"},
    {"old": "act", "same": "act"}]})J");
  r = run({"migrate", toy.schema2.string(), "--from", dir.str("a.db"), "--relation",
           dir.str("r3.json")});
  EXPECT_ONE_LINE_ERROR(r, 1, "rules[0]");
  r = run(
      {"check", toy.schema2.string(), "--from", dir.str("a.db"), "--relation", dir.str("r3.json")});
  EXPECT_ONE_LINE_ERROR(r, 1, "rules[0]");
}

TEST_F(BadInput, ReplacingTheSourceTableIsRefused) {
  const auto r = run({"migrate", toy.schema2.string(), "--from", dir.str("a.db"), "--relation",
                      toy.half.string(), "--name", "toy@1", "--replace"});
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("a.db"));
  EXPECT_NE(r.err.find("source table"), std::string::npos) << r;
}

TEST(BadDb, NonSqliteFile) {
  const TempDir dir;
  const Toy toy = write_toy(dir.path());
  write_bytes(dir / "x.db",
              std::string("this is not a database, just some text\n") + std::string(5000, 'x'));
  const std::string before = snapshot(dir / "x.db");
  for (const auto& args : std::vector<std::vector<std::string>>{
           {"inspect", dir.str("x.db")},
           {"verify", dir.str("x.db")},
           {"export", dir.str("x.db"), "--csv", dir.str("o.csv")},
           {"migrate", toy.schema2.string(), "--from", dir.str("x.db"), "--relation",
            toy.half.string()},
           {"import", dir.str("x.db"), "--schema", toy.schema1.string(), "--npy",
            (dir / "none.npy").string()}}) {
    const auto r = run(args);
    EXPECT_ONE_LINE_ERROR(r, 1, dir.str("x.db"));
    EXPECT_EQ(snapshot(dir / "x.db"), before);
  }
  // Importing into a foreign file is refused even with a good input.
  std::vector<double> q(8, 0.0);
  write_toy1_csv(dir / "q.csv", q);
  const auto r =
      run({"import", dir.str("x.db"), "--schema", toy.schema1.string(), "--csv", dir.str("q.csv")});
  EXPECT_ONE_LINE_ERROR(r, 1, dir.str("x.db"));
  EXPECT_EQ(snapshot(dir / "x.db"), before);
}

TEST(BadDb, TruncatedDb) {
  const TempDir dir;
  const Toy toy = write_toy(dir.path());
  // A table large enough to span several pages.
  write_bytes(dir / "big-1.json", R"({"name": "big", "version": 1,
    "state": [{"name": "s", "type": "int", "min": 0, "max": 19999}],
    "action": [{"name": "act", "type": "enum", "values": ["a", "b"]}]})");
  std::string csv = "s,act,q\n";
  for (int s = 0; s < 20000; ++s)
    csv += std::to_string(s) + ",a," + std::to_string(s) + "\n" + std::to_string(s) + ",b,-1\n";
  write_bytes(dir / "big.csv", csv);
  auto r = run(
      {"import", dir.str("t.db"), "--schema", dir.str("big-1.json"), "--csv", dir.str("big.csv")});
  ASSERT_EQ(r.code, 0) << r;
  ASSERT_FALSE(fs::exists(dir / "t.db-wal") && fs::file_size(dir / "t.db-wal") > 0)
      << "WAL not checkpointed";
  const std::string full = read_bytes(dir / "t.db");
  write_bytes(dir / "t.db", full.substr(0, full.size() / 2));
  const std::string before = snapshot(dir / "t.db");
  for (const auto& args :
       std::vector<std::vector<std::string>>{{"verify", dir.str("t.db")},
                                             {"export", dir.str("t.db"), "--csv", dir.str("o.csv")},
                                             {"inspect", dir.str("t.db"), "big@1"}}) {
    r = run(args);
    EXPECT_EQ(r.code, 1) << r;
    ASSERT_FALSE(r.err_lines().empty()) << r;
    EXPECT_NE(r.err_lines()[0].find(dir.str("t.db")), std::string::npos) << r;
    EXPECT_EQ(snapshot(dir / "t.db"), before);
  }
  EXPECT_FALSE(fs::exists(dir / "o.csv"));
}

}  // namespace
}  // namespace qmigrate::cli_test
