// qmigrate relation init|test|fit through the real binary: the crossroad upgrade end to end, the
// output channels (-o, stdout, --json, --replace), and bad input for each format (exit 1 or 2,
// one sentence naming the file and the place, nothing written).
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <random>

#include "cli_test_util.h"

namespace qmigrate::cli_test {
namespace {

using nlohmann::json;

int lowest_bit(int x) { return x == 0 ? 0 : __builtin_ctz(unsigned(x)) + 1; }

// A paired log agreeing with the bundled crossroad relation.
std::string crossroad_log(int rows, uint32_t seed) {
  std::mt19937 rng(seed);
  std::string out =
      "time,old.dist_v,old.dist_h,old.green,old.cmd,new.occ_v,new.occ_h,new.green,new.act\n";
  for (int i = 0; i < rows; ++i) {
    const int occ_v = int(rng() % 32), occ_h = int(rng() % 32);
    const bool v = rng() % 2, change = rng() % 2;
    out += std::to_string(i) + "," + std::to_string(lowest_bit(occ_v)) + "," +
           std::to_string(lowest_bit(occ_h)) + "," + (v ? "V" : "H") + "," +
           (change ? (v ? "GH" : "GV") : "N") + "," + std::to_string(occ_v) + "," +
           std::to_string(occ_h) + "," + (v ? "V" : "H") + "," + (change ? "C" : "N") + "\n";
  }
  return out;
}

class RelationCli : public ::testing::Test {
 protected:
  void SetUp() override { write_bytes(dir.path() / "log.csv", crossroad_log(2000, 7)); }
  TempDir dir;
  const std::string old_schema = (kSourceDir / "schemas/crossroad-1.json").string();
  const std::string new_schema = (kSourceDir / "schemas/crossroad-2.json").string();
  const std::string bundled = (kSourceDir / "migrations/crossroad-1-to-2.json").string();
  // Schemas are found by identity from the repository's schemas/ directory.
  RunOptions env{{}, {{"QMIGRATE_SCHEMAS", (kSourceDir / "schemas").string()}}};
};

TEST_F(RelationCli, InitWritesAScaffoldThatCheckAccepts) {
  auto r = run({"relation", "init", old_schema, new_schema});
  ASSERT_EQ(r.code, 0) << r;
  const json doc = json::parse(r.out);
  EXPECT_EQ(doc["from"], "crossroad@1");
  EXPECT_EQ(doc["rules"].size(), 4u);
  r = run({"relation", "init", old_schema, new_schema, "-o", dir.str("r.json")});
  ASSERT_EQ(r.code, 0) << r;
  r = run({"check", new_schema, "--old-schema", old_schema, "--relation", dir.str("r.json")});
  EXPECT_EQ(r.code, 0) << r;
  // An existing -o is refused unless --replace.
  write_bytes(dir.path() / "r.json", "keep");
  r = run({"relation", "init", old_schema, new_schema, "-o", dir.str("r.json")});
  EXPECT_EQ(r.code, 1) << r;
  EXPECT_NE(r.err.find(dir.str("r.json") + ": exists already"), std::string::npos) << r;
  EXPECT_EQ(read_bytes(dir.path() / "r.json"), "keep");
  r = run({"relation", "init", old_schema, new_schema, "-o", dir.str("r.json"), "--replace"});
  EXPECT_EQ(r.code, 0) << r;
  EXPECT_NE(read_bytes(dir.path() / "r.json"), "keep");
}

TEST_F(RelationCli, TestPassesTheBundledRelationAndReportsJson) {
  auto r = run({"relation", "test", bundled, "--log", dir.str("log.csv")}, env);
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("(2000 rows): passed"), std::string::npos) << r;
  r = run({"relation", "test", bundled, "--log", dir.str("log.csv"), "--json", "--old-schema",
           old_schema, "--new-schema", new_schema});
  ASSERT_EQ(r.code, 0) << r;
  const json doc = json::parse(r.out);
  EXPECT_TRUE(doc["passed"].get<bool>());
  EXPECT_EQ(doc["rules"][1]["rows_checked"], 2000);
}

TEST_F(RelationCli, TestFailsOnViolationsAndListsThem) {
  write_bytes(dir.path() / "bad.csv", "old.dist_v,new.occ_v\n1,1\n3,1\n3,1\n2,2\n");
  auto r = run({"relation", "test", bundled, "--log", dir.str("bad.csv")}, env);
  EXPECT_EQ(r.code, 1) << r;
  EXPECT_NE(r.out.find("4 rows checked, 2 violating"), std::string::npos) << r;
  EXPECT_NE(r.out.find("new occ_v=1 -> old dist_v=3: 2 rows, first at line 3"), std::string::npos)
      << r;
  EXPECT_NE(r.out.find("untested"), std::string::npos) << r;
  r = run({"relation", "test", bundled, "--log", dir.str("bad.csv"), "--max-violations", "0.5"},
          env);
  EXPECT_EQ(r.code, 0) << r;
}

TEST_F(RelationCli, FitLearnsRulesThatPassTheTest) {
  auto r = run({"relation", "fit", old_schema, new_schema, "--log", dir.str("log.csv"), "--fit",
                "dist_v:occ_v", "--fit", "dist_h:occ_h", "--fit", "cmd:green,act", "-o",
                dir.str("fitted.json")});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.err.find("dist_v <- occ_v: "), std::string::npos) << r;
  const json doc = json::parse(read_bytes(dir.path() / "fitted.json"));
  EXPECT_NE(doc["description"].get<std::string>().find("log.csv (2000 rows"), std::string::npos);
  r = run({"relation", "test", dir.str("fitted.json"), "--log", dir.str("log.csv")}, env);
  EXPECT_EQ(r.code, 0) << r;
  // Automatic choice with held-out evidence, report as JSON (then -o is required).
  r = run({"relation", "fit", old_schema, new_schema, "--log", dir.str("log.csv"), "--holdout",
           "0.25", "--json", "-o", dir.str("auto.json")});
  ASSERT_EQ(r.code, 0) << r;
  const json report = json::parse(r.out);
  ASSERT_EQ(report["rules"].size(), 3u);
  EXPECT_EQ(report["rules"][0]["new"], json::array({"occ_v"}));
  EXPECT_EQ(report["rules"][0]["holdout_violations"], 0);
  r = run({"relation", "fit", old_schema, new_schema, "--log", dir.str("log.csv"), "--json"});
  EXPECT_EQ(r.code, 2) << r;
  // Deterministic: the same bytes twice.
  r = run({"relation", "fit", old_schema, new_schema, "--log", dir.str("log.csv"), "--holdout",
           "0.25"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(r.out, read_bytes(dir.path() / "auto.json"));
}

TEST_F(RelationCli, MigratesThroughAFittedTableRule) {
  // A table relation is a relation like any other: migrate with it.
  std::string csv = "dist_v,dist_h,green,cmd,q\n";
  const char* greens[] = {"V", "H"};
  const char* cmds[] = {"GV", "GH", "N"};
  for (int v = 0; v <= 5; ++v)
    for (int h = 0; h <= 5; ++h)
      for (int g = 0; g < 2; ++g)
        for (int c = 0; c < 3; ++c)
          csv += std::to_string(v) + "," + std::to_string(h) + "," + greens[g] + "," + cmds[c] +
                 "," + std::to_string(v * 10 + h + c) + "\n";
  write_bytes(dir.path() / "q.csv", csv);
  auto r = run({"import", dir.str("old.db"), "--schema", old_schema, "--csv", dir.str("q.csv")});
  ASSERT_EQ(r.code, 0) << r;
  r = run({"relation", "fit", old_schema, new_schema, "--log", dir.str("log.csv"), "--base",
           bundled, "--fit", "dist_v:occ_v", "-o", dir.str("fitted.json")});
  ASSERT_EQ(r.code, 0) << r;
  r = run({"migrate", new_schema, "--from", dir.str("old.db"), "--relation", dir.str("fitted.json"),
           "-o", dir.str("new.db"), "--json"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_GT(json::parse(r.out)["stats"]["covered"].get<uint64_t>(), 0u) << r.out;
}

TEST_F(RelationCli, BadInputIsOneSentenceAndWritesNothing) {
  struct Case {
    std::string log;
    std::string place;
  };
  const std::vector<Case> logs = {
      {"old.dist_v,new.occ_v\n1,1\n7,1\n", "line 3, column 1 (old.dist_v)"},
      {"old.dist_v,new.occ_v\n1,1,1\n", "line 2, column 3"},
      {"old.speed,new.occ_v\n", "line 1, column 1: 'old.speed' is not a feature"},
      {"", "the log is empty"},
  };
  for (const Case& c : logs) {
    write_bytes(dir.path() / "in.csv", c.log);
    auto r = run({"relation", "fit", old_schema, new_schema, "--log", dir.str("in.csv"), "-o",
                  dir.str("out.json")});
    EXPECT_EQ(r.code, 1) << r;
    EXPECT_EQ(r.err_lines().size(), 1u) << r;
    EXPECT_NE(r.err.find(dir.str("in.csv") + ": " + c.place), std::string::npos) << r;
    EXPECT_FALSE(fs::exists(dir.path() / "out.json"));
    r = run({"relation", "test", bundled, "--log", dir.str("in.csv")}, env);
    EXPECT_EQ(r.code, 1) << r;
    EXPECT_NE(r.err.find(dir.str("in.csv") + ": " + c.place), std::string::npos) << r;
  }
  // A bad table rule in --base names the rule and the row.
  write_bytes(dir.path() / "base.json", R"({"from":"crossroad@1","to":"crossroad@2","rules":[
    {"old":"green","same":"green"},{"old":"dist_v","table":{"new":["occ_v"],"rows":[[1,1],[1,1]]}},
    {"old":"dist_h","any":true},{"old":"cmd","any":true}]})");
  auto r = run({"relation", "fit", old_schema, new_schema, "--log", dir.str("log.csv"), "--base",
                dir.str("base.json"), "-o", dir.str("out.json")});
  EXPECT_EQ(r.code, 1) << r;
  EXPECT_NE(r.err.find("base.json: $.rules[1].table.rows[1]: repeats rows[0]"), std::string::npos)
      << r;
  EXPECT_FALSE(fs::exists(dir.path() / "out.json"));
  // Missing schemas, a bad --fit, a missing log.
  // (run in the temporary directory, which has no ./schemas)
  r = run({"relation", "test", bundled, "--log", dir.str("log.csv")},
          {dir.path(), {{"QMIGRATE_SCHEMAS", dir.str("nowhere")}}});
  EXPECT_EQ(r.code, 1) << r;
  EXPECT_NE(r.err.find("no schema crossroad@1 found"), std::string::npos) << r;
  r = run(
      {"relation", "fit", old_schema, new_schema, "--log", dir.str("log.csv"), "--fit", "dist_v"});
  EXPECT_EQ(r.code, 2) << r;
  r = run({"relation", "fit", old_schema, new_schema, "--log", dir.str("log.csv"), "--fit",
           "speed:occ_v"});
  EXPECT_EQ(r.code, 1) << r;
  EXPECT_NE(r.err.find("--fit speed:occ_v: 'speed' is not a feature of crossroad@1"),
            std::string::npos)
      << r;
  r = run({"relation", "test", bundled, "--log", dir.str("missing.csv")}, env);
  EXPECT_EQ(r.code, 1) << r;
  EXPECT_NE(r.err.find("missing.csv: cannot read the log"), std::string::npos) << r;
  r = run({"relation"});
  EXPECT_EQ(r.code, 2) << r;
}

}  // namespace
}  // namespace qmigrate::cli_test
