// check, explain, inspect, verify and the general command line (--help, --version, usage errors).
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "cli_test_util.h"

namespace qmigrate::cli_test {
namespace {

using nlohmann::json;

class Commands : public ::testing::Test {
 protected:
  void SetUp() override {
    for (int i = 0; i < 8; ++i) q.push_back(0.5 * i - 1);
    write_toy1_csv(dir / "a.csv", q);
    const auto r = run(
        {"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv", dir.str("a.csv")});
    ASSERT_EQ(r.code, 0) << r;
  }
  TempDir dir;
  Toy toy = write_toy(dir.path());
  std::vector<double> q;
};

TEST_F(Commands, CheckValidatesSchemaAndRelation) {
  auto r = run({"check", toy.schema2.string()});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("schema toy@2 is valid"), std::string::npos) << r;
  r = run({"check", toy.schema2.string(), "--old-schema", toy.schema1.string(), "--relation",
           toy.half.string(), "--json"});
  ASSERT_EQ(r.code, 0) << r;
  const json doc = json::parse(r.out);
  EXPECT_EQ(doc["relations"][0]["from"], "toy@1");
  EXPECT_EQ(doc["relations"][0]["rules"], 2);
  EXPECT_TRUE(doc["dry_run"].is_null());
}

TEST_F(Commands, CheckDryRunWritesNothing) {
  const std::string before = snapshot(dir / "a.db");
  auto r = run(
      {"check", toy.schema2.string(), "--from", dir.str("a.db"), "--relation", toy.upper.string()});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("dry run: 16 pairs, 50.0% covered, 0 conflicts"), std::string::npos) << r;
  EXPECT_NE(r.out.find("nothing was written"), std::string::npos) << r;
  r = run({"check", toy.schema2.string(), "--from", dir.str("a.db"), "--relation",
           toy.half.string(), "--json"});
  ASSERT_EQ(r.code, 0) << r;
  const json doc = json::parse(r.out);
  EXPECT_EQ(doc["dry_run"]["pairs"], 16);
  EXPECT_EQ(doc["dry_run"]["covered"], 16);
  EXPECT_EQ(doc["dry_run"]["uncertainty_max"], 0.0);
  EXPECT_EQ(snapshot(dir / "a.db"), before);
  r = run({"inspect", dir.str("a.db"), "--json"});
  EXPECT_EQ(json::parse(r.out)["tables"].size(), 1u);
}

// A rule whose predicate the solver cannot bound is tried at every old value: check says so
// when that is slow, with the count, and --json lists every such rule; a solved one is not
// listed.
TEST_F(Commands, CheckNamesTheRulesTriedAtEveryOldValue) {
  write_bytes(dir / "o.json", R"({"name": "o", "version": 1,
    "state": [{"name": "b", "type": "int", "min": 0, "max": 16383}],
    "action": [{"name": "c", "type": "int", "min": 0, "max": 1}]})");
  write_bytes(dir / "n.json", R"({"name": "n", "version": 1,
    "state": [{"name": "b", "type": "int", "min": 0, "max": 16383}],
    "action": [{"name": "c", "type": "int", "min": 0, "max": 1}]})");
  const auto relation = [&](const std::string& where) {
    write_bytes(dir / "r.json", R"({"from": "o@1", "to": "n@1", "rules": [
      {"old": "b", "where": ")" + where +
                                    R"("}, {"old": "c", "same": "c"}]})");
    return std::vector<std::string>{"check",           dir.str("n.json"), "--old-schema",
                                    dir.str("o.json"), "--relation",      dir.str("r.json")};
  };
  auto args = relation("(old.b & new.b) == 1");  // & with a new feature: not solved
  auto r = run(args);
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("rules[0] (old: b) is tried at every old value: 268435456 evaluations"),
            std::string::npos)
      << r;
  args.push_back("--json");
  r = run(args);
  ASSERT_EQ(r.code, 0) << r;
  const json unsolved = json::parse(r.out)["relations"][0]["unsolved_rules"];
  ASSERT_EQ(unsolved.size(), 1u) << r;
  EXPECT_EQ(unsolved[0]["rule"], "rules[0] (old: b)");
  EXPECT_EQ(unsolved[0]["evaluations"], 268435456u);
  for (const std::string solved :
       {"(old.b ^ 1) == new.b", "old.b == new.b + 3", "(old.b ^ new.b) == 1"}) {
    args = relation(solved);
    r = run(args);
    ASSERT_EQ(r.code, 0) << r;
    EXPECT_EQ(r.out.find("tried at every old value"), std::string::npos) << solved << r;
    args.push_back("--json");
    r = run(args);
    EXPECT_TRUE(json::parse(r.out)["relations"][0]["unsolved_rules"].empty()) << solved << r;
  }
}

TEST_F(Commands, CheckReportsRelationErrorsWithFileAndRule) {
  write_bytes(dir / "bad.json", R"({"from": "toy@1", "to": "toy@2", "rules": [
    {"old": "x", "where": "old.x == new.nope"}, {"old": "act", "same": "act"}]})");
  auto r = run({"check", toy.schema2.string(), "--old-schema", toy.schema1.string(), "--relation",
                dir.str("bad.json")});
  EXPECT_ONE_LINE_ERROR(r, 1, "bad.json");
  EXPECT_NE(r.err.find("rules[0]"), std::string::npos) << r;
  write_bytes(dir / "missing.json",
              R"({"from": "toy@1", "to": "toy@2", "rules": [{"old": "act", "same": "act"}]})");
  r = run({"check", toy.schema2.string(), "--old-schema", toy.schema1.string(), "--relation",
           dir.str("missing.json")});
  EXPECT_ONE_LINE_ERROR(r, 1, "missing.json");
  EXPECT_NE(r.err.find("x"), std::string::npos) << r;
  // A relation between other schemas is refused.
  r = run({"check", toy.schema1.string(), "--old-schema", toy.schema1.string(), "--relation",
           toy.half.string()});
  EXPECT_ONE_LINE_ERROR(r, 1, "half.json");
}

TEST_F(Commands, ExplainShowsImageIntervalsFusionAndEstimate) {
  auto r = run({"explain", toy.schema2.string(), "--from", dir.str("a.db"), "--relation",
                toy.half.string(), "--pair", "x=5,act=b"});
  ASSERT_EQ(r.code, 0) << r;
  // new x = 5 relates to old x = 2: the old pair x=2,act=b, index 5, q = 1.5.
  EXPECT_NE(r.out.find("pair x=5,act=b of toy@2"), std::string::npos) << r;
  EXPECT_NE(r.out.find("x=2,act=b  q 1.5"), std::string::npos) << r;
  EXPECT_NE(r.out.find("interval [1.5, 1.5]"), std::string::npos) << r;
  EXPECT_NE(r.out.find("estimate (midrange): q = 1.5"), std::string::npos) << r;

  // An "any" rule makes a large image: the human listing is capped, --json has all of it.
  write_bytes(dir / "wide-1.json", R"({"name": "wide", "version": 1,
    "state": [{"name": "w", "type": "int", "min": 0, "max": 29}],
    "action": [{"name": "act", "type": "enum", "values": ["a"]}]})");
  std::string csv = "w,act,q\n";
  for (int w = 0; w < 30; ++w) csv += std::to_string(w) + ",a," + std::to_string(w) + "\n";
  write_bytes(dir / "wide.csv", csv);
  ASSERT_EQ(run({"import", dir.str("w.db"), "--schema", dir.str("wide-1.json"), "--csv",
                 dir.str("wide.csv")})
                .code,
            0);
  write_bytes(dir / "any.json", R"({"from": "wide@1", "to": "toy@2", "rules": [
    {"old": "w", "any": true}, {"old": "act", "where": "new.act == 'a'"}]})");
  r = run({"explain", toy.schema2.string(), "--from", dir.str("w.db"), "--relation",
           dir.str("any.json"), "--pair", "x=0,act=a", "--estimate", "median"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("30 old pairs"), std::string::npos) << r;
  EXPECT_NE(r.out.find("... 10 more"), std::string::npos) << r;
  EXPECT_NE(r.out.find("interval [0, 29]"), std::string::npos) << r;
  EXPECT_NE(r.out.find("estimate (median): q = 14.5"), std::string::npos) << r;
  r = run({"explain", toy.schema2.string(), "--from", dir.str("w.db"), "--relation",
           dir.str("any.json"), "--pair", "x=0,act=a", "--json"});
  ASSERT_EQ(r.code, 0) << r;
  const json doc = json::parse(r.out);
  EXPECT_EQ(doc["sources"][0]["image"].size(), 30u);
  EXPECT_EQ(doc["sources"][0]["image"][29]["pair"], "w=29,act=a");
  EXPECT_EQ(doc["q"], 14.5);
  // act = b relates to nothing: not covered, q = --default.
  r = run({"explain", toy.schema2.string(), "--from", dir.str("w.db"), "--relation",
           dir.str("any.json"), "--pair", "x=0,act=b", "--default", "7"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("not covered by any source: q = 7"), std::string::npos) << r;
  // A bad --pair names the option.
  r = run({"explain", toy.schema2.string(), "--from", dir.str("a.db"), "--relation",
           toy.half.string(), "--pair", "x=9,act=b"});
  EXPECT_ONE_LINE_ERROR(r, 1, "--pair");
}

TEST_F(Commands, InspectListsTablesDetailAndState) {
  ASSERT_EQ(run({"migrate", toy.schema2.string(), "--from", dir.str("a.db"), "--relation",
                 toy.upper.string()})
                .code,
            0);
  auto r = run({"inspect", dir.str("a.db")});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("toy@1  "), std::string::npos) << r;
  EXPECT_NE(r.out.find("imported from a.csv"), std::string::npos) << r;
  EXPECT_NE(r.out.find("migrated from a.db:toy@1"), std::string::npos) << r;
  r = run({"inspect", dir.str("a.db"), "toy@2"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("coverage  8 of 16 pairs (50.0%) covered"), std::string::npos) << r;
  EXPECT_NE(r.out.find("min -1  max 2.5"), std::string::npos) << r;
  r = run({"inspect", dir.str("a.db"), "toy@1", "--json"});
  ASSERT_EQ(r.code, 0) << r;
  json doc = json::parse(r.out);
  EXPECT_EQ(doc["q"]["min"], -1.0);
  EXPECT_EQ(doc["q"]["max"], 2.5);
  EXPECT_EQ(doc["lineage"]["kind"], "import");
  EXPECT_EQ(doc["lineage"]["format"], "csv");
  EXPECT_FALSE(doc.contains("coverage"));
  r = run({"inspect", dir.str("a.db"), "toy@2", "--state", "x=6"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("act=a  q 1  lo 1  hi 1  sources 1"), std::string::npos)
      << r;  // old x = 2, act a
  r = run({"inspect", dir.str("a.db"), "toy@2", "--state", "x=0", "--json"});
  doc = json::parse(r.out);
  EXPECT_EQ(doc["actions"][1]["action"], "act=b");
  EXPECT_TRUE(doc["actions"][1]["lo"].is_null());
  EXPECT_EQ(doc["actions"][1]["sources"], 0);
  r = run({"inspect", dir.str("a.db"), "nope"});
  EXPECT_ONE_LINE_ERROR(r, 1, "no table 'nope'");
}

TEST_F(Commands, ExportFieldsNeedAMigratedTable) {
  auto r = run({"export", dir.str("a.db"), "--npy", dir.str("lo.npy"), "--field", "lo"});
  EXPECT_ONE_LINE_ERROR(r, 1, "a.db");
  EXPECT_NE(r.err.find("not migrated"), std::string::npos) << r;
  EXPECT_FALSE(fs::exists(dir / "lo.npy"));
  r = run({"export", dir.str("a.db"), "--csv", dir.str("x.csv"), "--field", "lo"});
  EXPECT_EQ(r.code, 2) << r;  // --field goes with --npy
  r = run({"export", dir.str("a.db")});
  EXPECT_EQ(r.code, 2) << r;
  // "-" writes the CSV to standard output, and nothing else.
  r = run({"export", dir.str("a.db"), "--csv", "-"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(r.out.substr(0, 18), "x,act,q\n0,a,-1\n0,b");
  EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 9);
}

TEST_F(Commands, VerifyFindsAFlippedPayloadByte) {
  auto r = run({"verify", dir.str("a.db")});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("intact"), std::string::npos) << r;
  r = run({"verify", dir.str("a.db"), "--json"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(json::parse(r.out)["ok"], true);

  // The payload is little-endian float64: find q[5] = 1.5 followed by q[6] = 2 and flip a bit.
  std::string bytes = read_bytes(dir / "a.db");
  const std::string needle = f8_bytes({1.5, 2.0});
  const size_t at = bytes.find(needle);
  ASSERT_NE(at, std::string::npos) << "payload not found in the main DB file";
  bytes[at + 3] = static_cast<char>(bytes[at + 3] ^ 0x10);
  write_bytes(dir / "a.db", bytes);
  r = run({"verify", dir.str("a.db")});
  EXPECT_EQ(r.code, 1) << r;
  ASSERT_FALSE(r.err_lines().empty()) << r;
  for (const auto& line : r.err_lines()) EXPECT_EQ(line.rfind("qmigrate: ", 0), 0u) << line;
  EXPECT_NE(r.err.find("a.db"), std::string::npos) << r;
  // Reading the damaged table is refused, never returned as data.
  r = run({"export", dir.str("a.db"), "--csv", dir.str("x.csv")});
  EXPECT_ONE_LINE_ERROR(r, 1, "a.db");
  EXPECT_FALSE(fs::exists(dir / "x.csv"));
}

TEST(CommandLine, HelpAndVersion) {
  auto r = run({"--version"});
  EXPECT_EQ(r.code, 0) << r;
  EXPECT_EQ(r.out.rfind("qmigrate ", 0), 0u) << r;
  r = run({"--help"});
  EXPECT_EQ(r.code, 0) << r;
  for (const char* cmd : {"migrate", "check", "explain", "import", "export", "inspect", "verify"}) {
    EXPECT_NE(r.out.find(cmd), std::string::npos) << cmd;
    const auto sub = run({cmd, "--help"});
    EXPECT_EQ(sub.code, 0) << sub;
    EXPECT_NE(sub.out.find("Example"), std::string::npos) << cmd << ": " << sub;
  }
}

TEST(CommandLine, UsageErrorsExitWith2) {
  const TempDir dir;
  const Toy toy = write_toy(dir.path());
  const std::vector<std::vector<std::string>> cases = {
      {},                                                                      // no arguments
      {"frobnicate"},                                                          // unknown command
      {"inspect", dir.str("a.db"), "--bogus"},                                 // unknown option
      {"migrate", toy.schema2.string(), "--from"},                             // missing value
      {"migrate", toy.schema2.string()},                                       // missing --from
      {"migrate", toy.schema2.string(), "--from", "a.db", "--fuse", "union"},  // bad enum value
      {"migrate", toy.schema2.string(), "--from", "a.db", "--on-conflict", "x"},
      {"migrate", toy.schema2.string(), "--from", "a.db", "--estimate", "mode"},
      {"migrate", toy.schema2.string(), "--from", "a.db", "--default", "nan"},
      {"migrate", toy.schema2.string(), "--from", "a.db", "--default", "1e999"},
      {"migrate", toy.schema2.string(), "--from", "a.db", "--default", "abc"},
      {"migrate", toy.schema2.string(), "--relation", "r.json", "--from",
       "a.db"},                                                       // --relation first
      {"import", dir.str("a.db"), "--schema", toy.schema1.string()},  // neither --csv nor --npy
      {"import", dir.str("a.db")},                                    // missing --schema
      {"export", dir.str("a.db"), "--csv", "a", "--npy", "b"},
      {"verify"},
      {"check", toy.schema2.string(), "--relation",
       toy.half.string()},  // relation without the old schema
  };
  for (const auto& args : cases) {
    const auto r = run(args);
    std::string joined;
    for (const auto& a : args) joined += a + " ";
    EXPECT_EQ(r.code, 2) << joined << "\n" << r;
    ASSERT_FALSE(r.err_lines().empty()) << joined;
    EXPECT_EQ(r.err_lines()[0].rfind("qmigrate: ", 0), 0u) << joined << "\n" << r;
    EXPECT_NE(r.err.find("usage:"), std::string::npos) << joined << "\n" << r;
    EXPECT_TRUE(r.out.empty()) << joined << "\n" << r;
  }
  EXPECT_FALSE(fs::exists(dir / "a.db"));
  const auto r = run({"migrate", toy.schema2.string(), "--from", "a.db", "--default", "nan"});
  EXPECT_NE(r.err.find("--default"), std::string::npos) << r;
}

}  // namespace
}  // namespace qmigrate::cli_test
