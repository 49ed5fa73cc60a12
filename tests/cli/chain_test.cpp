// Chains of relations through the real binary (docs/reference.md, "Chains"): explicit chains
// (also in the short form) equal the direct relation that is their composition, intermediate
// schemas named with --via or found by identity, discovered chains (shortest, ties refused,
// cycles harmless), check and explain on chains, the lineage of every step, explain's table
// rows, and the bad inputs: one sentence naming the file, exit 1, nothing written.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "cli_test_util.h"

namespace qmigrate::cli_test {
namespace {

// v1 (x 0..3, act a|b) -> v2 (x 0..7) -> v3 (y 0..7, move a|b|c).
const char* kV1 = R"({"name": "chain-a", "version": 1,
  "state": [{"name": "x", "type": "int", "min": 0, "max": 3}],
  "action": [{"name": "act", "type": "enum", "values": ["a", "b"]}]})";
const char* kV2 = R"({"name": "chain-a", "version": 2,
  "state": [{"name": "x", "type": "int", "min": 0, "max": 7}],
  "action": [{"name": "act", "type": "enum", "values": ["a", "b"]}]})";
const char* kV3 = R"({"name": "chain-a", "version": 3,
  "state": [{"name": "y", "type": "int", "min": 0, "max": 7}],
  "action": [{"name": "move", "type": "enum", "values": ["a", "b", "c"]}]})";
const char* kR12 = R"({"from": "chain-a@1", "to": "chain-a@2", "rules": [
  {"old": "x", "where": "old.x == new.x / 2"}, {"old": "act", "same": "act"}]})";
const char* kR23 = R"({"from": "chain-a@2", "to": "chain-a@3", "rules": [
  {"old": "x", "same": "y"}, {"old": "act", "where": "new.move == 'c' || old.act == new.move"}]})";
const char* kR21 = R"({"from": "chain-a@2", "to": "chain-a@1", "rules": [
  {"old": "x", "where": "old.x == 2 * new.x"}, {"old": "act", "same": "act"}]})";
// The composition of kR12 and kR23, written by hand.
const char* kR13 = R"({"from": "chain-a@1", "to": "chain-a@3", "rules": [
  {"old": "x", "where": "old.x == new.y / 2"},
  {"old": "act", "where": "new.move == 'c' || old.act == new.move"}]})";

class Chain : public ::testing::Test {
 protected:
  void SetUp() override {
    for (const char* sub : {"s", "m", "work", "work/schemas", "work/migrations"})
      fs::create_directories(dir / sub);
    write_bytes(dir / "s/v1.json", kV1);
    write_bytes(dir / "s/v2.json", kV2);
    write_bytes(dir / "s/v3.json", kV3);
    write_bytes(dir / "m/r12.json", kR12);
    write_bytes(dir / "m/r23.json", kR23);
    write_bytes(dir / "m/r13.json", kR13);
    std::string csv = "x,act,q\n";
    for (int x = 0; x < 4; ++x)
      for (const char* a : {"a", "b"})
        csv += std::to_string(x) + "," + a + "," + std::to_string(x * 1.5 - (a[0] == 'b' ? 2 : 0)) +
               "\n";
    write_bytes(dir / "q.csv", csv);
    ASSERT_EQ(run({"import", db(), "--schema", path("s/v1.json"), "--csv", path("q.csv")}).code, 0);
  }

  std::string path(const std::string& name) const { return dir.str(name); }
  std::string db() const { return dir.str("a.db"); }
  std::string exported(const std::string& db_path, const std::string& table) {
    const std::string csv = dir.str("export-" + table + ".csv");
    const auto r = run({"export", db_path, table, "--csv", csv});
    EXPECT_EQ(r.code, 0) << r;
    return read_bytes(csv);
  }

  TempDir dir;
};

TEST_F(Chain, AnExplicitChainGivesTheTableOfItsComposition) {
  auto r = run({"migrate", path("s/v3.json"), "--from", db(), "--relation", path("m/r12.json"),
                "--relation", path("m/r23.json"), "--via", path("s/v2.json"), "--name", "chain",
                "--json"});
  ASSERT_EQ(r.code, 0) << r;
  const auto doc = nlohmann::json::parse(r.out);
  ASSERT_EQ(doc["sources"][0]["relations"].size(), 2u);
  EXPECT_EQ(doc["sources"][0]["via"][0]["schema"], "chain-a@2");
  EXPECT_EQ(doc["sources"][0]["via"][0]["file"], path("s/v2.json"));
  r = run({"migrate", path("s/v3.json"), "--from", db() + ":chain-a@1", "--relation",
           path("m/r13.json"), "--name", "direct"});
  ASSERT_EQ(r.code, 0) << r;
  const std::string chain = exported(db(), "chain");
  EXPECT_EQ(chain, exported(db(), "direct"));
  EXPECT_NE(chain.find(",2,"), std::string::npos);  // pairs covered by two old pairs exist

  // The short form takes the chain too; its text report names every step.
  r = run({db(), path("s/v3.json"), "--relation", path("m/r12.json"), "--relation",
           path("m/r23.json"), "--via", path("s/v2.json"), "-o", path("short.db")});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("chain of 2 relations"), std::string::npos) << r;
  EXPECT_NE(r.out.find("(chain-a@1 -> chain-a@2), then"), std::string::npos) << r;
  EXPECT_EQ(exported(path("short.db"), "chain-a@3"), chain);

  // The lineage names every step: both relations with their schemas, the intermediate schema.
  r = run({"inspect", path("short.db"), "chain-a@3", "--json"});
  ASSERT_EQ(r.code, 0) << r;
  const auto lineage = nlohmann::json::parse(r.out)["lineage"];
  const auto& source = lineage["sources"][0];
  ASSERT_EQ(source["relations"].size(), 2u);
  EXPECT_EQ(source["relations"][0]["from"], "chain-a@1");
  EXPECT_EQ(source["relations"][0]["to"], "chain-a@2");
  EXPECT_EQ(source["relations"][1]["text"], kR23);
  ASSERT_EQ(source["via"].size(), 1u);
  EXPECT_EQ(source["via"][0]["id"], "chain-a@2");
  EXPECT_EQ(source["via"][0]["file"], path("s/v2.json"));
  EXPECT_NE(source["via"][0]["text"].get<std::string>().find("\"max\":7"), std::string::npos);
}

TEST_F(Chain, IntermediateSchemasAreFoundByIdentity) {
  // Neither --via nor ./schemas: the error names the step's file and says what to do.
  const std::string before = snapshot(dir / "a.db");
  auto r = run({"migrate", path("s/v3.json"), "--from", db(), "--relation", path("m/r12.json"),
                "--relation", path("m/r23.json")},
               {dir / "work", {}});
  EXPECT_ONE_LINE_ERROR(r, 1, path("m/r12.json"));
  EXPECT_NE(r.err.find("intermediate schema chain-a@2"), std::string::npos) << r;
  EXPECT_NE(r.err.find("--via"), std::string::npos) << r;
  EXPECT_EQ(snapshot(dir / "a.db"), before);

  // $QMIGRATE_SCHEMAS, then ./schemas.
  r = run({"migrate", path("s/v3.json"), "--from", db(), "--relation", path("m/r12.json"),
           "--relation", path("m/r23.json"), "-o", path("env.db")},
          {dir / "work", {{"QMIGRATE_SCHEMAS", path("s")}}});
  ASSERT_EQ(r.code, 0) << r;
  write_bytes(dir / "work/schemas/middle.json", kV2);
  r = run({"migrate", path("s/v3.json"), "--from", db(), "--relation", path("m/r12.json"),
           "--relation", path("m/r23.json"), "-o", path("cwd.db")},
          {dir / "work", {}});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(exported(path("env.db"), "chain-a@3"), exported(path("cwd.db"), "chain-a@3"));
}

TEST_F(Chain, DiscoveredChainsAreTheShortestAndTiesAreRefused) {
  const RunOptions in_work{dir / "work", {{"QMIGRATE_SCHEMAS", path("s")}}};
  write_bytes(dir / "work/migrations/r12.json", kR12);
  write_bytes(dir / "work/migrations/r23.json", kR23);
  write_bytes(dir / "work/migrations/r21.json", kR21);  // a cycle: chain-a@1 <-> chain-a@2
  auto r = run({db(), path("s/v3.json"), "-o", path("found.db"), "--json"}, in_work);
  ASSERT_EQ(r.code, 0) << r;
  const auto relations = nlohmann::json::parse(r.out)["sources"][0]["relations"];
  ASSERT_EQ(relations.size(), 2u);
  EXPECT_EQ(fs::path(relations[0].get<std::string>()).filename(), "r12.json");
  EXPECT_EQ(fs::path(relations[1].get<std::string>()).filename(), "r23.json");
  r = run({"migrate", path("s/v3.json"), "--from", db(), "--relation", path("m/r13.json"), "-o",
           path("direct.db")});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(exported(path("found.db"), "chain-a@3"), exported(path("direct.db"), "chain-a@3"));

  // A direct relation wins over a chain.
  write_bytes(dir / "work/migrations/r13.json", kR13);
  r = run({"check", path("s/v3.json"), "--from", db(), "--json"}, in_work);
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(nlohmann::json::parse(r.out)["relations"].size(), 1u);
  fs::remove(dir / "work/migrations/r13.json");

  // Two shortest chains: an error listing both, nothing written.
  write_bytes(dir / "work/migrations/r12-again.json", kR12);
  const std::string before = snapshot(dir / "a.db");
  r = run({db(), path("s/v3.json")}, in_work);
  EXPECT_ONE_LINE_ERROR(r, 1, "two shortest chains");
  EXPECT_NE(r.err.find("r12.json then r23.json"), std::string::npos) << r;
  EXPECT_NE(r.err.find("r12-again.json then r23.json"), std::string::npos) << r;
  EXPECT_EQ(snapshot(dir / "a.db"), before);

  // No chain at all: where it looked.
  fs::remove_all(dir / "work/migrations");
  r = run({db(), path("s/v3.json")}, in_work);
  EXPECT_ONE_LINE_ERROR(r, 1, "no relation and no chain of relations from chain-a@1");
  EXPECT_NE(r.err.find("./migrations (no such directory)"), std::string::npos) << r;
  EXPECT_EQ(snapshot(dir / "a.db"), before);
}

TEST_F(Chain, ChainsThatDoNotFitAreRefusedBeforeAnythingIsWritten) {
  const std::string before = snapshot(dir / "a.db");
  const auto expect_refused = [&](std::vector<std::string> extra, const std::string& needle,
                                  const std::string& what) {
    std::vector<std::string> args{"migrate", path("s/v3.json"), "--from", db()};
    args.insert(args.end(), extra.begin(), extra.end());
    const auto r = run(args);
    EXPECT_ONE_LINE_ERROR(r, 1, needle);
    EXPECT_NE(r.err.find(what), std::string::npos) << r;
    EXPECT_EQ(snapshot(dir / "a.db"), before);
  };
  // R12 then R12: chain-a@2 is not chain-a@1.
  expect_refused({"--relation", path("m/r12.json"), "--relation", path("m/r12.json"), "--via",
                  path("s/v2.json")},
                 path("m/r12.json"), "the chain does not connect");
  // The last step ends elsewhere.
  write_bytes(dir / "m/r21.json", kR21);
  expect_refused({"--relation", path("m/r12.json"), "--relation", path("m/r21.json"), "--via",
                  path("s/v2.json")},
                 path("m/r21.json"), "maps to chain-a@1, but the new schema is chain-a@3");
  // A --via schema that no step goes through.
  write_bytes(dir / "s/other.json", R"({"name": "other", "version": 1,
    "state": [{"name": "z", "type": "int", "min": 0, "max": 1}],
    "action": [{"name": "u", "type": "enum", "values": ["a"]}]})");
  expect_refused({"--relation", path("m/r12.json"), "--relation", path("m/r23.json"), "--via",
                  path("s/v2.json"), "--via", path("s/other.json")},
                 path("s/other.json"), "which no step of the chain goes through");
  // Two --via schemas of one identity, and one that conflicts with the new schema.
  write_bytes(dir / "s/v2-other.json", R"({"name": "chain-a", "version": 2,
    "state": [{"name": "x", "type": "int", "min": 0, "max": 6}],
    "action": [{"name": "act", "type": "enum", "values": ["a", "b"]}]})");
  expect_refused({"--relation", path("m/r12.json"), "--relation", path("m/r23.json"), "--via",
                  path("s/v2.json"), "--via", path("s/v2-other.json")},
                 path("s/v2-other.json"), "are both schema chain-a@2");
  write_bytes(dir / "s/v3-other.json", R"({"name": "chain-a", "version": 3,
    "state": [{"name": "y", "type": "int", "min": 0, "max": 6}],
    "action": [{"name": "move", "type": "enum", "values": ["a", "b", "c"]}]})");
  expect_refused({"--relation", path("m/r12.json"), "--relation", path("m/r23.json"), "--via",
                  path("s/v2.json"), "--via", path("s/v3-other.json")},
                 path("s/v3-other.json"), "conflicts with the new schema");
  // A --via file that is not a schema, and a missing one.
  expect_refused({"--relation", path("m/r12.json"), "--relation", path("m/r23.json"), "--via",
                  path("m/r12.json")},
                 path("m/r12.json"), "");
  expect_refused({"--relation", path("m/r12.json"), "--relation", path("m/r23.json"), "--via",
                  path("s/none.json")},
                 path("s/none.json"), "");
  // A broken intermediate relation names its file and rule.
  write_bytes(dir / "m/bad.json", R"({"from": "chain-a@2", "to": "chain-a@3", "rules": [
    {"old": "x", "same": "y"}, {"old": "act", "where": "old.nope == 1"}]})");
  expect_refused({"--relation", path("m/r12.json"), "--relation", path("m/bad.json"), "--via",
                  path("s/v2.json")},
                 path("m/bad.json"), "rules[1]");
  // --relation before any --from is a usage error.
  const auto r = run({"migrate", path("s/v3.json"), "--relation", path("m/r12.json"), "--from",
                      db(), "--relation", path("m/r23.json")});
  EXPECT_EQ(r.code, 2) << r;
}

TEST_F(Chain, CheckAndExplainAcceptChains) {
  auto r = run({"check", path("s/v3.json"), "--old-schema", path("s/v1.json"), "--relation",
                path("m/r12.json"), "--relation", path("m/r23.json"), "--via", path("s/v2.json")});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(
      r.out.find("chain chain-a@1 -> chain-a@2 (" + path("s/v2.json") + ") -> chain-a@3 connects"),
      std::string::npos)
      << r;
  r = run({"check", path("s/v3.json"), "--old-schema", path("s/v1.json"), "--relation",
           path("m/r12.json"), "--relation", path("m/r12.json"), "--via", path("s/v2.json")});
  EXPECT_ONE_LINE_ERROR(r, 1, "the chain does not connect");
  r = run({"check", path("s/v3.json"), "--from", db(), "--relation", path("m/r12.json"),
           "--relation", path("m/r23.json"), "--via", path("s/v2.json"), "--json"});
  ASSERT_EQ(r.code, 0) << r;
  const auto check = nlohmann::json::parse(r.out);
  EXPECT_EQ(check["relations"].size(), 2u);
  EXPECT_EQ(check["chains"][0]["steps"], 2);
  EXPECT_EQ(check["dry_run"]["pairs"], 24);

  // y=5, move=c: x = 5 at v2 with act a or b, then x = 2 at v1.
  r = run({"explain", path("s/v3.json"), "--from", db(), "--relation", path("m/r12.json"),
           "--relation", path("m/r23.json"), "--via", path("s/v2.json"), "--pair", "y=5,move=c"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("via chain-a@2: 2 intermediate pairs"), std::string::npos) << r;
  EXPECT_NE(r.out.find("    x=5,act=a\n    x=5,act=b\n"), std::string::npos) << r;
  EXPECT_NE(r.out.find("2 old pairs"), std::string::npos) << r;
  EXPECT_NE(r.out.find("x=2,act=b"), std::string::npos) << r;
  r = run({"explain", path("s/v3.json"), "--from", db(), "--relation", path("m/r12.json"),
           "--relation", path("m/r23.json"), "--via", path("s/v2.json"), "--pair", "y=5,move=a",
           "--json"});
  ASSERT_EQ(r.code, 0) << r;
  const auto e = nlohmann::json::parse(r.out);
  const auto& via = e["sources"][0]["intermediate"][0];
  EXPECT_EQ(via["schema"], "chain-a@2");
  EXPECT_EQ(via["count"], 1);
  EXPECT_EQ(via["pairs"][0]["pair"], "x=5,act=a");
  EXPECT_EQ(e["sources"][0]["image"].size(), 1u);
}

TEST_F(Chain, ExplainShowsTheMatchingRowsOfTableRules) {
  write_bytes(dir / "m/t12.json", R"({"from": "chain-a@1", "to": "chain-a@2", "rules": [
    {"old": "x", "table": {"new": ["x"], "rows": [[4, 2], [5, 2], [5, 3], [6, 3]]}},
    {"old": "act", "same": "act"}]})");
  auto r = run({"explain", path("s/v2.json"), "--from", db(), "--relation", path("m/t12.json"),
                "--pair", "x=5,act=a"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(
      r.out.find("rules[0] (old: x): 2 matching table rows\n    x=5 -> x=2\n    x=5 -> x=3\n"),
      std::string::npos)
      << r;
  r = run({"explain", path("s/v2.json"), "--from", db(), "--relation", path("m/t12.json"), "--pair",
           "x=0,act=a"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("0 matching table rows, otherwise none"), std::string::npos) << r;
  EXPECT_NE(r.out.find("not covered"), std::string::npos) << r;
  // In a chain, the rows matched by the intermediate pairs.
  r = run({"explain", path("s/v3.json"), "--from", db(), "--relation", path("m/t12.json"),
           "--relation", path("m/r23.json"), "--via", path("s/v2.json"), "--pair", "y=6,move=b",
           "--json"});
  ASSERT_EQ(r.code, 0) << r;
  const auto rows = nlohmann::json::parse(r.out)["sources"][0]["table_rows"];
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0]["rows"], nlohmann::json::array({"x=6 -> x=3"}));
  EXPECT_EQ(rows[0]["otherwise"], "none");
}

}  // namespace
}  // namespace qmigrate::cli_test
